"""The nonlinear iteration: Newton for red cells, deferred correction for limited schemes.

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
into Newton's (quadratic) near the solution.  Without it, Newton on the smooth limiter takes
damped steps down to 1/128: 28 steps on the 100 um half Y-vein's fraction from the uniform
inlet value, 22 on the 0.3 mm one's wall_avoid from the upwind solution; with it 11 and 8
(docs/solver-notes.md).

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
flux) preconditioned by one multigrid V-cycle (:class:`LinearSolver`).  The stopping test
is always on the true residual R(c).
Measurements: docs/solver-notes.md.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp

from ..errors import ConvergenceError
from ..linalg import amg_hierarchy, krylov_solve
from .preconditioning import newton_matrices, newton_operators, preconditioning_matrix

__all__ = ["Anderson", "LinearSolver", "iterate", "newton_matrices", "newton_operators",
           "preconditioning_matrix"]

log = logging.getLogger(__name__)

ANDERSON_DEPTH = 5  # deferred-correction history kept by the Anderson mixing
DEFERRED_FORCING = 0.1  # relative accuracy of each deferred-correction solve
STALL_STEP = 1.0 / 16  # a deferred step's line search ending below this: Newton from there
TAIL_BELOW = 1e-3  # ... once ||R|| / ||b|| is below this (near the solution)
# pseudo-transient continuation of the Newton steps on the limited flux (module docstring)
PTC_CFL0 = 10.0  # the first step's pseudo-time step, in units of each cell's convective time
PTC_GROW = 4.0  # ... times this after a full step (line-search length 1)
PTC_SHRINK = 0.5  # ... times this after a step shorter than 1/4


class LinearSolver:
    """GMRES or BiCGStab preconditioned by one multigrid V-cycle.

    Diffusion-dominated operators (max cell Peclet |F| / G <= 2) get the geometric Galerkin
    hierarchy of :mod:`fvsolver.linalg.multigrid` (cheap to build) with symmetric
    Gauss-Seidel; convection-dominated ones classical Ruge-Stueben AMG, which handles the
    upwind M-matrices the Galerkin products of linear interpolation do not (their coarse
    diagonals can vanish), with forward then backward sweeps.  A hierarchy is kept across
    Newton steps: a new Jacobian is first tried with it for ``REBUILD_AFTER`` iterations,
    and the hierarchy is rebuilt only if that does not reach the tolerance (the Jacobian
    changes little between late Newton steps).

    Newton steps on the limited flux (:meth:`solve_preconditioned`) use BiCGStab
    (:func:`fvsolver.linalg.krylov.bicgstab`: 4 vectors besides the right-hand side and up
    to 3 transient ones), against GMRES(30)'s 31 basis vectors, which were the oxygen
    stage's peak there (0.25 kB per cell; docs/solver-notes.md).  One BiCGStab iteration applies J
    and the V-cycle twice, so it gets half GMRES's budget of iterations.  Measured on the
    half Y-vein (smooth limiter): the same Newton steps to the tolerance, in less time (50
    um, full: 27 s against 34 s).  A solve BiCGStab does not finish (it has no minimisation
    property and can break down) is repeated by GMRES(``RESTART``) with the same budget of
    operator applications, and the fallback is logged.  The other steps keep GMRES: loose
    deferred-correction solves (relative accuracy 0.1) with a kept hierarchy took BiCGStab
    6-11 iterations each, and the whole solve more work than tight solves (the straight
    vein, red cells, TVD: 193 against 85 iterations), where GMRES's minimal residual makes
    the loose solves the cheaper (tests/oxygen).
    """

    # iteration budgets of GMRES (one application of J and of the V-cycle each; the PETSc
    # backend's GMRES reads them too); BiCGStab gets half as many iterations
    REBUILD_AFTER = 25
    MAXITER = 1200
    # the GMRES fallback keeps RESTART + 1 Krylov vectors (8 B per cell each)
    RESTART = 30
    # Newton steps on the limited flux: the solve stops after NEWTON_MAXITER applications,
    # and its step is used if it has lowered the linear residual below NEWTON_DESCENT (the
    # early steps on the 100 um half Y-vein's fraction case stagnate at 1e-2 for 1000
    # iterations of GMRES(30), where the rest need 18-57)
    NEWTON_MAXITER = 150
    NEWTON_DESCENT = 0.5
    # PMIS coarsening for P's hierarchy: operator complexity 1.9 against Ruge-Stueben's 2.4
    # on the half Y-vein, the same Newton steps (50 um: full 13, fraction 11, wall_avoid 13
    # against 14) and BiCGStab totals within 10 %, ~55 B per cell less at the peak
    NEWTON_COARSENING = "PMIS"
    # ... and its levels below the finest in float32 (their values' storage halved: 0.03 kB
    # per cell of the Krylov solve's peak; the same Newton steps and iterations on the 50 um
    # half Y-vein).  The other hierarchies, used to tighter tolerances, stay in float64.
    NEWTON_COARSE_DTYPE = np.float32

    def __init__(self, mask, rtol, geometric: bool):
        self.mask = mask if geometric else None
        self.rtol = rtol
        self.M = None
        self.iterations = []
        self.builds = 0
        self.fallbacks = 0

    def _preconditioner(self, A: sp.csr_matrix, coarsening: str = "RS",
                        coarse_dtype=np.float64):
        """One V-cycle of a new hierarchy for A (geometric with symmetric sweeps where the
        mask is known, else Ruge-Stueben levels with forward-backward sweeps)."""
        smoothing = "symmetric" if self.mask is not None else "forward-backward"
        self.builds += 1
        return amg_hierarchy(A, self.mask, smoothing=smoothing, coarsening=coarsening,
                             coarse_dtype=coarse_dtype).aspreconditioner()

    def _bicgstab(self, J, rhs, M, rtol: float, budget: int):
        """BiCGStab to ``rtol`` in ``budget`` / 2 iterations; if short of it, GMRES with the
        same budget.  Returns the result with the smaller residual and the BiCGStab
        iterations run (a GMRES iteration counted as half of one)."""
        res = krylov_solve(J, rhs, M, method="bicgstab", rtol=rtol, maxiter=budget // 2)
        if np.isfinite(res.residual) and res.residual <= rtol:
            return res, res.iterations
        log.info("oxygen: BiCGStab stopped at relative residual %.2e after %d iterations "
                 "(tolerance %.1e): GMRES(%d) instead", res.residual, res.iterations, rtol,
                 self.RESTART)
        self.fallbacks += 1
        again = krylov_solve(J, rhs, M, method="gmres", rtol=rtol, maxiter=budget,
                             restart=self.RESTART)
        its = res.iterations + (again.iterations + 1) // 2
        if not np.isfinite(again.residual) or (np.isfinite(res.residual)
                                              and res.residual < again.residual):
            again = res
        return again, its

    def __call__(self, J: sp.csr_matrix, rhs: np.ndarray, changed: bool,
                 rtol: float | None = None) -> np.ndarray:
        """Solve J x = rhs to ``rtol`` (default self.rtol) by GMRES."""
        rtol = self.rtol if rtol is None else rtol
        if self.M is not None and changed:
            # try the kept hierarchy for a short while; rebuild if that is not enough
            res = krylov_solve(J, rhs, self.M, rtol=rtol, maxiter=self.REBUILD_AFTER)
            if res.residual <= rtol:
                self.iterations.append(res.iterations)
                return res.x
            self.M = None
        if self.M is None:
            self.M = self._preconditioner(J)
        res = krylov_solve(J, rhs, self.M, rtol=rtol, maxiter=self.MAXITER,
                           restart=self.RESTART)
        self.iterations.append(res.iterations)
        # scipy's GMRES stops on its own residual estimate; the true residual may sit a
        # little above it, which the outer iteration absorbs (it tests the true R)
        if not np.isfinite(res.residual) or res.residual > 10 * rtol:
            raise ConvergenceError("oxygen GMRES", res.iterations, res.residual, rtol)
        return res.x

    def solve_preconditioned(self, J, P: sp.csr_matrix, rhs: np.ndarray,
                             rtol: float) -> np.ndarray:
        """Solve J x = rhs to ``rtol``, preconditioned by one V-cycle of a hierarchy built
        for P (a fresh one per call: the Newton steps on the limited flux change P)."""
        M = self._preconditioner(P, self.NEWTON_COARSENING, self.NEWTON_COARSE_DTYPE)
        res, its = self._bicgstab(J, rhs, M, rtol, self.NEWTON_MAXITER)
        self.iterations.append(its)
        # a step short of rtol is still taken while it lowers the linearised residual by
        # NEWTON_DESCENT: then it is a descent direction of ||R|| (inexact Newton, Eisenstat &
        # Walker 1994), and the line search and the next step make up the rest
        if not np.isfinite(res.residual) or res.residual > max(10 * rtol, self.NEWTON_DESCENT):
            raise ConvergenceError("oxygen BiCGStab/GMRES (Newton on the limited flux)", its,
                                   res.residual, rtol)
        return res.x


class Anderson:
    """Anderson acceleration (type II, Walker & Ni 2011) of the fixed-point map
    G(c) = c + dc(c) that the deferred correction iterates.

    With the last m differences dF_i = f_{i+1} - f_i of the updates f = dc and dG_i of the
    images g = c + dc, the accelerated iterate is g_k - dG gamma, gamma = argmin
    ||f_k - dF gamma||_2.  The solver falls back to a plain damped step whenever the
    accelerated iterate does not lower ||R||.
    """

    def __init__(self, depth: int):
        self.depth = depth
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
        gamma, *_ = np.linalg.lstsq(dF, self.f[-1], rcond=1e-12)
        return self.g[-1] - dG @ gamma


def _line_search(system, mesh, blood, c, r, dc):
    """Backtracking on ||R||_2 from the full step: (c, R(c), step length)."""
    rn0 = np.linalg.norm(r)
    lam = 1.0
    while True:
        c_new = c + lam * dc
        r_new = system.residual(mesh, blood, c_new)
        if np.linalg.norm(r_new) <= (1 - 1e-4 * lam) * rn0 or lam < 1e-3:
            return c_new, r_new, lam
        lam *= 0.5


def iterate(system, mesh, blood, c0: np.ndarray, solver: LinearSolver, *, linear: bool,
            rtol: float, max_steps: int, callback=None) -> tuple[np.ndarray, list[float]]:
    """Newton / deferred-correction steps from c0 until ||R|| <= rtol ||b|| (module
    docstring).  Returns the solution and ||R|| / ||b|| after each step (first: c0);
    ConvergenceError after ``max_steps`` steps short of rtol."""
    deferred = system.scheme.deferred
    bnorm = max(float(np.linalg.norm(system.b)), 1e-300)
    c = c0
    del c0  # the caller hands the start over: it goes with the first step
    r = system.residual(mesh, blood, c)
    history = [float(np.linalg.norm(r) / bnorm)]
    J_lin = system.jacobian(blood) if linear else None
    anderson = Anderson(depth=ANDERSON_DEPTH)
    name = "deferred-correction" if deferred else "Newton"
    tail = system.scheme.smooth  # Newton on the limited flux (module docstring)
    cfl = None  # the pseudo-time step of the Newton steps on the limited flux
    for it in range(max_steps):
        if history[-1] <= rtol:
            break
        floor = 0.1 * rtol / max(history[-1], 1e-300)  # this step alone reaches rtol
        if tail:
            # T before J_up: T's construction is the step's largest, and J_up is not yet alive
            T = system.limited_jacobian(mesh, blood, c)
            J_up = system.jacobian(blood, c)
            cfl = PTC_CFL0 if cfl is None else cfl
            # the pseudo-time term diag(J_up) / CFL, in place on J_up's diagonal entries
            J_up.data[system.diag_pos] *= 1.0 + 1.0 / cfl
            tol = max(floor, min(0.1, history[-1]))
            if getattr(solver, "solve_preconditioned", None) is None:
                # a solver without it (a direct one) takes the assembled J = J_up + T
                J = (J_up + T).tocsr()
                del J_up, T
                dc = solver(J, -r, True, rtol=tol)
            else:
                J, P = newton_operators(J_up, T)
                del J_up, T  # only J and P live through the solve
                dc = solver.solve_preconditioned(J, P, -r, tol)
                del P
            del J
            c, r, lam = _line_search(system, mesh, blood, c, r, dc)
            cfl *= PTC_GROW if lam == 1.0 else (1.0 if lam >= 0.25 else PTC_SHRINK)
            history.append(float(np.linalg.norm(r) / bnorm))
            log.info("oxygen: Newton step %d on the limited flux, step length %.3g, residual "
                     "%.3e", it + 1, lam, history[-1])
            if callback is not None:
                callback(it + 1, history[-1])
            continue
        J, changed = (J_lin, False) if linear else (system.jacobian(blood, c), True)
        if linear and not deferred:
            eta = floor  # one exact step
        else:
            eta = max(floor, DEFERRED_FORCING if deferred else min(0.1, history[-1]))
        dc = solver(J, -r, changed, rtol=min(eta, 0.1))
        rn0 = np.linalg.norm(r)
        if deferred:
            c_acc = anderson.step(c, dc)
            if c_acc is not None:
                r_acc = system.residual(mesh, blood, c_acc)
                if np.linalg.norm(r_acc) < rn0:
                    c, r = c_acc, r_acc
                    history.append(float(np.linalg.norm(r) / bnorm))
                    log.info("oxygen: step %d (Anderson-accelerated deferred correction), "
                             "residual %.3e", it + 1, history[-1])
                    if callback is not None:
                        callback(it + 1, history[-1])
                    continue
                anderson.reset()
        c, r, lam = _line_search(system, mesh, blood, c, r, dc)
        history.append(float(np.linalg.norm(r) / bnorm))
        if deferred and lam < STALL_STEP and history[-1] < TAIL_BELOW \
                and system.scheme.dlimiter is not None:
            tail = True
            log.info("oxygen: deferred correction stalled (step length %.3g): Newton on the "
                     "limited flux from here", lam)
        log.info("oxygen: %s step %d, step length %.3g, residual %.3e", name, it + 1, lam,
                 history[-1])
        if callback is not None:
            callback(it + 1, history[-1])
    if history[-1] > rtol:
        raise ConvergenceError(f"oxygen {name}", len(history) - 1, history[-1], rtol)
    return c, history
