"""Exception hierarchy.  The CLI maps CaseError/GeometryError to exit 2, ConvergenceError to 3."""


class FVSolverError(Exception):
    """Base class of every error fvsolver raises on purpose."""


class CaseError(FVSolverError, ValueError):
    """Invalid case input.  The message names the dotted key and the problem."""

    def __init__(self, key: str, problem: str):
        self.key = key
        self.problem = problem
        super().__init__(f"{key}: {problem}")


class GeometryError(FVSolverError, ValueError):
    """A geometry that cannot be built (robot outside the vessel, overlap, too coarse a grid)."""

    def __init__(self, key: str, problem: str):
        self.key = key
        self.problem = problem
        super().__init__(f"{key}: {problem}")


class ConvergenceError(FVSolverError, RuntimeError):
    """An iterative solver stopped before meeting its tolerance."""

    def __init__(self, solver: str, iterations: int, residual: float, rtol: float):
        self.solver = solver
        self.iterations = iterations
        self.residual = residual
        self.rtol = rtol
        super().__init__(
            f"{solver} did not converge: relative residual {residual:.3e} > rtol {rtol:.1e} "
            f"after {iterations} iterations"
        )
