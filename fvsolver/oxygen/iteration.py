"""The nonlinear iteration of every oxygen path: Newton for red cells, deferred correction
for limited schemes, Newton with pseudo-transient continuation on the limited flux.

One driver, :func:`iterate`, for the serial paths (voxel, axisymmetric, wall layer) and the
PETSc backend.  It is written against two small protocols:

    vector space  ``space.b``, ``space.residual(c)``, ``space.norm(v)``, ``space.lstsq(dF,
                  f)`` (min ||f - dF gamma||_2 over all rows), ``space.jacobian(c)`` (the
                  Jacobian without the limited part, ready for the linear solver; c None:
                  the constant one of a linear problem), ``space.newton_system(c, cfl,
                  form)`` (the Newton step on the limited flux, with the pseudo-time
                  term, in the solver's ``newton_form``), ``space.scheme``, ``space.label``
                  (for the log): :class:`NumpySpace` (numpy vectors of all control volumes)
                  and the PETSc backend's (each rank's own rows, reductions over the ranks)
    linear solver :mod:`.linear`'s interface: :class:`~.linear.LinearSolver`,
                  :class:`~fvsolver.linalg.direct.DirectSolver`, the PETSc backend's

Newton's method with a backtracking line search on ||R||_2,

    J(c^k) dc = -R(c^k),   J = C diag(F'(c)) + L + K,   c^{k+1} = c^k + lambda dc,

stops when ||R||_2 <= rtol ||b||_2 (:mod:`.assembly` for R, J).  With a limited scheme the
limited part of R is lagged (deferred correction: the same step with J of the unlimited
scheme), and the iterates are Anderson-accelerated.  A plasma-only problem with a linear
scheme is one exact step.

A deferred correction that stalls near the solution (||R|| / ||b|| < ``TAIL_BELOW`` and a
plain step whose line search ends below ``STALL_STEP``: the lagged direction is no longer a
descent direction, which happens with the limiter's kink at r = 0, e.g. the Y-vein's
wall_avoid on some grids) continues with Newton steps on the limited flux itself:
J = C diag(F') + L + K + T'(q) diag(F') with the analytic Jacobian T' of the limited part
(:func:`.schemes.limited_jacobian`).  The smooth limiter (``vanalbada_smooth``) takes these
Newton steps from the first one: its flux is smooth in c, so Newton converges there in a
bounded number of steps.

Newton steps on the limited flux are globalised by pseudo-transient continuation (Kelley &
Keyes 1998) besides the line search: the step solves

    (J + diag(J_up) / CFL_k) dc = -R(c^k),

J_up the Jacobian without the limited part, whose diagonal is each cell's outflow rate
(convective and diffusive), so CFL_k is a local pseudo-time step in units of the cells'
residence times.  CFL_0 = ``PTC_CFL0``; CFL grows by ``PTC_GROW`` after a full step and
shrinks by ``PTC_SHRINK`` after one the line search cut below 1/4, so the iteration turns
into Newton's (quadratic) near the solution; a CFL below ``PTC_CFL_MIN`` means every step
is cut short, and the iteration stops with ConvergenceError (before, the pseudo-time
term grew until the preconditioner's single-precision levels overflowed).  Without it,
Newton on the smooth limiter takes damped steps down to 1/128: 28 steps on the 100 um half
Y-vein's fraction from the uniform inlet value, 22 on the 0.3 mm one's wall_avoid from the
upwind solution; with it 11 and 8 (docs/solver-notes.md).

The linear solver of the steps has the interface of :class:`LinearSolver`: ``solver(J, rhs,
changed, rtol)`` for an assembled matrix, and ``solve_preconditioned(J, P, rhs, rtol)`` for
the Newton steps on the limited flux, J an operator that is not assembled and P a
preconditioning matrix.  A solver without ``solve_preconditioned`` (a direct one:
:class:`fvsolver.linalg.direct.DirectSolver`) gets those steps' J = J_up + T assembled.

These steps are solved by BiCGStab on J (with the pseudo-time term) preconditioned by one
multigrid V-cycle of the M-matrix-like

    P = J_up + T'_- + diag(T'_+ 1),

T'_- the limited Jacobian without its positive off-diagonal entries and T'_+ those entries,
moved onto the diagonal of their rows (row sums kept): J itself is no preconditioning
matrix (its off-diagonals outweigh its diagonal 2.3 to 1 in a typical row; Gauss-Seidel on
it diverges), J_up alone misses the limiter's couplings (GMRES needs 37-115 iterations even
with an exact LU of J_up, against 35-63 with one of P on the 100 um half Y-vein).  It
replaced an incomplete LU of J, whose factorisation took 5.4 s of each 5.5 s step there.
Serially P is kept on J_up's sparsity pattern (:func:`newton_operators`: T'_-'s few entries
outside it, the far-upwind couplings, stay out of P), and its AMG hierarchy uses PMIS
coarsening.

Inner accuracy: Newton steps are solved to the forcing term eta = min(0.1, ||R|| / ||b||)
(Eisenstat-Walker type), tight enough to keep Newton's quadratic convergence.
Deferred-correction steps converge only linearly, so each is solved to the fixed relative
accuracy ``DEFERRED_FORCING``; a step that alone reaches rtol is never asked for more than
0.1 rtol / ||R||.  Each linear solve is GMRES (BiCGStab for the Newton steps on the limited
flux) preconditioned by one multigrid V-cycle (:class:`~.linear.LinearSolver`); the
linear solver may scale the forcing of these GMRES steps (``forcing_scale``: PETSc's GMRES
stops at the first iterate below its tolerance, scipy's GMRES, with which the forcing was
chosen, well past it, so PETSc's is asked a tenth).  The steps on the limited flux are not
scaled: BiCGStab (serial) and PETSc's GMRES both stop at their tolerance there.  The
stopping test is always on the true residual R(c).
Measurements: docs/solver-notes.md.
"""

from __future__ import annotations

import logging

import numpy as np

from ..errors import ConvergenceError
from .linear import LinearSolver
from .preconditioning import newton_matrices, newton_operators, preconditioning_matrix

__all__ = ["Anderson", "LinearSolver", "NumpySpace", "iterate", "newton_matrices",
           "newton_operators", "preconditioning_matrix"]

log = logging.getLogger(__name__)

ANDERSON_DEPTH = 5  # deferred-correction history kept by the Anderson mixing
DEFERRED_FORCING = 0.1  # relative accuracy of each deferred-correction solve
STALL_STEP = 1.0 / 16  # a deferred step's line search ending below this: Newton from there
TAIL_BELOW = 1e-3  # ... once ||R|| / ||b|| is below this (near the solution)
# pseudo-transient continuation of the Newton steps on the limited flux (module docstring)
PTC_CFL0 = 10.0  # the first step's pseudo-time step, in units of each cell's convective time
PTC_GROW = 4.0  # ... times this after a full step (line-search length 1)
PTC_SHRINK = 0.5  # ... times this after a step shorter than 1/4
PTC_CFL_MIN = 1e-6  # below this the steps are stuck (not converging): say so


class Anderson:
    """Anderson acceleration (type II, Walker & Ni 2011) of the fixed-point map
    G(c) = c + dc(c) that the deferred correction iterates.

    With the last m differences dF_i = f_{i+1} - f_i of the updates f = dc and dG_i of the
    images g = c + dc, the accelerated iterate is g_k - dG gamma, gamma = argmin
    ||f_k - dF gamma||_2 (``lstsq``: numpy's, or one over the ranks' rows).  The solver
    falls back to a plain damped step whenever the accelerated iterate does not lower ||R||.
    """

    def __init__(self, depth: int, lstsq=None):
        self.depth = depth
        self.lstsq = lstsq or (lambda dF, f: np.linalg.lstsq(dF, f, rcond=1e-12)[0])
        self.f: list[np.ndarray] = []
        self.g: list[np.ndarray] = []

    def reset(self):
        self.f.clear()
        self.g.clear()

    def step(self, c: np.ndarray, dc: np.ndarray) -> np.ndarray | None:
        self.f.append(dc.copy())
        self.g.append(c + dc)
        if len(self.f) > self.depth + 1:
            self.f.pop(0)
            self.g.pop(0)
        if len(self.f) < 2:
            return None
        dF = np.column_stack([b - a for a, b in zip(self.f[:-1], self.f[1:])])
        dG = np.column_stack([b - a for a, b in zip(self.g[:-1], self.g[1:])])
        return self.g[-1] - dG @ self.lstsq(dF, self.f[-1])


class NumpySpace:
    """The vector space of the serial paths: numpy vectors of all control volumes of one
    assembled balance (``system`` on ``mesh``, carriage ``blood``)."""

    label = "oxygen"

    def __init__(self, system, mesh, blood):
        self.system, self.mesh, self.blood = system, mesh, blood
        self.scheme = system.scheme
        self.b = system.b

    def residual(self, c: np.ndarray) -> np.ndarray:
        return self.system.residual(self.mesh, self.blood, c)

    @staticmethod
    def norm(v: np.ndarray) -> float:
        return float(np.linalg.norm(v))

    @staticmethod
    def lstsq(dF: np.ndarray, f: np.ndarray) -> np.ndarray:
        return np.linalg.lstsq(dF, f, rcond=1e-12)[0]

    def jacobian(self, c: np.ndarray | None = None):
        return self.system.jacobian(self.blood) if c is None else \
            self.system.jacobian(self.blood, c)

    def newton_system(self, c: np.ndarray, cfl: float, form: str) -> tuple:
        """(J, P) of a Newton step on the limited flux with the pseudo-time term
        diag(J_up) / CFL: J unassembled and P (form "operator", :func:`newton_operators`),
        or J = J_up + T assembled and None ("assembled")."""
        system = self.system
        # T before J_up: T's construction is the step's largest, and J_up is not yet alive
        T = system.limited_jacobian(self.mesh, self.blood, c)
        J_up = system.jacobian(self.blood, c)
        J_up.data[system.diag_pos] *= 1.0 + 1.0 / cfl  # in place on its diagonal entries
        if form == "operator":
            return newton_operators(J_up, T)  # (J_up and T are consumed)
        return (J_up + T).tocsr(), None


def _line_search(space, c, r, rn0: float, dc):
    """Backtracking on ||R||_2 from the full step: (c, R(c), ||R(c)||, step length)."""
    lam = 1.0
    while True:
        c_new = c + lam * dc
        r_new = space.residual(c_new)
        rn = space.norm(r_new)
        if rn <= (1 - 1e-4 * lam) * rn0 or lam < 1e-3:
            return c_new, r_new, rn, lam
        lam *= 0.5


def iterate(space, c0: np.ndarray, solver, *, linear: bool, rtol: float, max_steps: int,
            callback=None) -> tuple[np.ndarray, list[float]]:
    """Newton / deferred-correction steps from c0 until ||R|| <= rtol ||b|| (module
    docstring) in the vector ``space`` with the linear ``solver``.  Returns the solution and
    ||R|| / ||b|| after each step (first: c0); ConvergenceError after ``max_steps`` steps
    short of rtol.  The caller hands c0 over (it is not kept)."""
    scheme, label = space.scheme, space.label
    deferred = scheme.deferred
    scale = getattr(solver, "forcing_scale", 1.0)
    form = getattr(solver, "newton_form", "assembled")
    bnorm = max(space.norm(space.b), 1e-300)
    c = c0
    del c0  # the caller hands the start over: it goes with the first step
    r = space.residual(c)
    rn = space.norm(r)
    history = [rn / bnorm]
    J_lin = space.jacobian() if linear else None
    anderson = Anderson(ANDERSON_DEPTH, space.lstsq)
    name = "deferred-correction" if deferred else "Newton"
    tail = scheme.smooth  # Newton on the limited flux (module docstring)
    cfl = None  # the pseudo-time step of the Newton steps on the limited flux

    def report(step, what):
        log.info("%s: %s, residual %.3e", label, what, history[-1])
        if callback is not None:
            callback(step, history[-1])

    for it in range(max_steps):
        if history[-1] <= rtol:
            break
        floor = 0.1 * rtol / max(history[-1], 1e-300)  # this step alone reaches rtol
        if tail:
            cfl = PTC_CFL0 if cfl is None else cfl
            tol = max(floor, min(0.1, history[-1]))
            J, P = space.newton_system(c, cfl, form)
            solve = getattr(solver, "solve_newton", None)
            dc = solver(J, -r, True, rtol=tol) if solve is None else solve(J, P, -r, tol)
            del J, P  # only the step's own matrices lived through its solve
            c, r, rn, lam = _line_search(space, c, r, rn, dc)
            cfl *= PTC_GROW if lam == 1.0 else (1.0 if lam >= 0.25 else PTC_SHRINK)
            history.append(rn / bnorm)
            if cfl < PTC_CFL_MIN:  # every step cut short: the iteration is stuck
                raise ConvergenceError(f"{label} Newton on the limited flux (its pseudo-time "
                                       f"step fell below {PTC_CFL_MIN:g} cell residence "
                                       "times; try oxygen.scheme = 'vanalbada_smooth')",
                                       it + 1, history[-1], rtol)
            report(it + 1, f"Newton step {it + 1} on the limited flux, step length {lam:.3g}")
            continue
        J, changed = (J_lin, False) if linear else (space.jacobian(c), True)
        if linear and not deferred:
            eta = floor  # one exact step
        else:
            eta = max(floor, scale * (DEFERRED_FORCING if deferred else min(0.1, history[-1])))
        dc = solver(J, -r, changed, rtol=min(eta, 0.1))
        del J
        if deferred:
            c_acc = anderson.step(c, dc)
            if c_acc is not None:
                r_acc = space.residual(c_acc)
                rn_acc = space.norm(r_acc)
                if rn_acc < rn:
                    c, r, rn = c_acc, r_acc, rn_acc
                    history.append(rn / bnorm)
                    report(it + 1, f"step {it + 1} (Anderson-accelerated deferred correction)")
                    continue
                anderson.reset()
        c, r, rn, lam = _line_search(space, c, r, rn, dc)
        history.append(rn / bnorm)
        if deferred and lam < STALL_STEP and history[-1] < TAIL_BELOW \
                and scheme.dlimiter is not None:
            tail = True
            log.info("%s: deferred correction stalled (step length %.3g): Newton on the "
                     "limited flux from here", label, lam)
        report(it + 1, f"{name} step {it + 1}, step length {lam:.3g}")
    if history[-1] > rtol:
        raise ConvergenceError(f"{label} {name}", len(history) - 1, history[-1], rtol)
    return c, history
