"""Exception hierarchy.  The CLI maps CaseError/GeometryError to exit 2, ConvergenceError to 3."""


class FVSolverError(Exception):
    """Base class of every error fvsolver raises on purpose."""

    _fields: tuple = ()

    def __reduce__(self):
        # rebuilt from the constructor's arguments when it crosses a process boundary
        # (forked workers, Dask): Exception's default pickles only the formatted message
        if not self._fields:
            return super().__reduce__()
        return type(self), tuple(getattr(self, f) for f in self._fields)


class CaseError(FVSolverError, ValueError):
    """Invalid case input.  The message names the dotted key and the problem."""

    _fields = ("key", "problem")

    def __init__(self, key: str, problem: str):
        self.key = key
        self.problem = problem
        super().__init__(f"{key}: {problem}")


class GeometryError(FVSolverError, ValueError):
    """A geometry that cannot be built (robot outside the vessel, overlap, too coarse a grid)."""

    _fields = ("key", "problem")

    def __init__(self, key: str, problem: str):
        self.key = key
        self.problem = problem
        super().__init__(f"{key}: {problem}")


class ConvergenceError(FVSolverError, RuntimeError):
    """An iterative solver stopped before meeting its tolerance."""

    _fields = ("solver", "iterations", "residual", "rtol")

    def __init__(self, solver: str, iterations: int, residual: float, rtol: float):
        self.solver = solver
        self.iterations = iterations
        self.residual = residual
        self.rtol = rtol
        super().__init__(
            f"{solver} did not converge: relative residual {residual:.3e} > rtol {rtol:.1e} "
            f"after {iterations} iterations"
        )
