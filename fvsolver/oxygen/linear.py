"""The linear solver of the serial oxygen steps: GMRES or BiCGStab preconditioned by one
multigrid V-cycle (:class:`LinearSolver`), with the interface every linear solver of the
nonlinear iteration (:func:`fvsolver.oxygen.iteration.iterate`) has:

    solver(J, rhs, changed, rtol)        J x = rhs to rtol for an assembled J (``changed``:
                                         J differs from the last call's)
    solver.newton_form                   how it takes the Newton steps on the limited flux:
                                         "operator" (J not assembled, and a preconditioning
                                         matrix P), "assembled" (J = J_up + T) or "matrices"
                                         (J and P assembled: the PETSc backend's)
    solver.solve_newton(J, P, rhs, rtol) those steps' solve (absent: solver(J, rhs, True,
                                         rtol) on the assembled J)
    solver.forcing_scale                 a factor on the forcing of its Newton and
                                         deferred-correction steps (absent: 1)
    solver.iterations                    its iterations, one entry per call
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp

from ..errors import ConvergenceError
from ..linalg import amg_hierarchy, krylov_solve

log = logging.getLogger(__name__)


class LinearSolver:
    """GMRES or BiCGStab preconditioned by one multigrid V-cycle.

    Diffusion-dominated operators (max cell Peclet |F| / G <= 2) get the geometric Galerkin
    hierarchy of :mod:`fvsolver.linalg.multigrid` (cheap to build) with symmetric
    Gauss-Seidel; convection-dominated ones classical Ruge-Stueben AMG, which handles the
    upwind M-matrices the Galerkin products of linear interpolation do not (their coarse
    diagonals can vanish), with forward then backward sweeps.  The solves are GMRES
    preconditioned on the right (:func:`fvsolver.linalg.krylov.gmres_p`), which stops on the
    true residual ||b - J x|| <= rtol ||b|| (scipy's preconditions on the left and stops
    on ||M r||, which can sit far from it either way).

    A hierarchy is kept across Newton steps while the Jacobian stays near the one it was
    built for: when no diagonal entry has moved by more than ``REUSE_CHANGE`` (30 %) of its
    value then, the kept hierarchy is tried for ``REBUILD_AFTER`` iterations, and rebuilt
    only if that does not reach the tolerance; a Jacobian that moved further gets a new one
    at once.  Measured on the straight vein with red cells (50 um, 7 Newton steps): in the
    early steps F'(c) changes the diagonal by 50-97 % and a kept hierarchy did not reach
    the tolerance in 25 iterations where a new one needed 2-3; in the last steps the
    diagonal moves by < 1 % and the kept one needs a few (docs/solver-notes.md).

    A classical (Ruge-Stueben) hierarchy keeps more than its operators: its coarse spaces.
    When J has moved past ``REUSE_CHANGE``, its prolongations P_l are kept and only the
    coarse operators P_l^T J_l P_l are formed again (:func:`fvsolver.linalg.classical.
    galerkin_levels`: the Galerkin products, about half a build; the strength, C/F
    splitting and interpolation of a build are skipped), tried like a kept hierarchy, and
    a fresh build follows only if that does not reach the tolerance.  The C/F splitting
    and the interpolation follow the convection and diffusion couplings, which the Newton
    steps do not change; F'(c) moves the diagonal.  Measured on the straight vein with red
    cells (50 um): the builds after the first 0.70-0.83 s instead of 1.23-1.52 s, the same
    GMRES iterations in every step (2, 2, 2, 3, then 5 and 3 with the kept hierarchy) and
    the same Newton residuals to 1 %; the stage 15 % faster, side by side.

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

    #: a linear step is used when its true residual is within this factor of the tolerance
    #: it was asked for (the GMRES fallback of the limited-flux steps is scipy's, which
    #: stops on its own estimate; the outer iteration tests the true R, and absorbs it)
    ACCEPT = 10.0
    # iteration budgets of GMRES (one application of J and of the V-cycle each; the PETSc
    # backend's GMRES reads them too); BiCGStab gets half as many iterations
    REBUILD_AFTER = 25
    #: the kept hierarchy is tried only when no diagonal entry of the new J differs from the
    #: one it was built for by more than this share (class docstring)
    REUSE_CHANGE = 0.3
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
    #: the Newton steps on the limited flux: J applied unassembled, P for the V-cycle
    newton_form = "operator"
    #: the forcing terms as they are.  They were chosen with scipy's GMRES, which stopped
    #: past the tolerance it was given (median 0.048 asked 0.1 on the coarse half Y-vein
    #: with red cells); the right-preconditioned GMRES stops at it, with the same Newton and
    #: deferred-correction steps on the bench's workloads (c2_redcell_newton_dx50um 7,
    #: c3_deferred_half_dx100um 73)
    forcing_scale = 1.0

    def __init__(self, mask, rtol, geometric: bool):
        self.mask = mask if geometric else None
        self.rtol = rtol
        self.M = None
        self._built_diagonal = None  # the diagonal of the J the kept hierarchy was built for
        self._prolongations = None  # the kept classical hierarchy's P_l
        self.iterations = []
        self.builds = 0
        self.fallbacks = 0

    def _preconditioner(self, A: sp.csr_matrix, coarsening: str = "RS",
                        coarse_dtype=np.float64, prolongations=None):
        """One V-cycle of a new hierarchy for A (geometric with symmetric sweeps where the
        mask is known, else Ruge-Stueben levels with forward-backward sweeps, on the coarse
        spaces ``prolongations`` where given), and its prolongations (classical levels;
        else None)."""
        smoothing = "symmetric" if self.mask is not None else "forward-backward"
        self.builds += prolongations is None
        cycle = amg_hierarchy(A, self.mask, smoothing=smoothing, coarsening=coarsening,
                              coarse_dtype=coarse_dtype, prolongations=prolongations)
        kept = [P for _, P, _ in cycle.levels] if self.mask is None else None
        return cycle.aspreconditioner(), kept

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
        """Solve J x = rhs to ``rtol`` (default self.rtol) by right-preconditioned GMRES,
        with the kept hierarchy when J is near the one it was built for (class docstring)."""
        rtol = self.rtol if rtol is None else rtol
        diagonal = J.diagonal() if changed or self.M is None else None
        if self.M is not None and changed:
            change = float(np.max(np.abs(diagonal - self._built_diagonal)
                                  / np.abs(self._built_diagonal), initial=0.0))
            if change > self.REUSE_CHANGE:  # too far for the kept operators ...
                self.M = None
                if self._prolongations is not None:  # ... not for their coarse spaces
                    self.M, _ = self._preconditioner(J, prolongations=self._prolongations)
                    self._built_diagonal = diagonal
            if self.M is not None:  # try it for a short while; rebuild if not enough
                res = krylov_solve(J, rhs, self.M, method="gmres_right", rtol=rtol,
                                   maxiter=self.REBUILD_AFTER, restart=self.RESTART)
                if res.residual <= rtol:
                    self.iterations.append(res.iterations)
                    return res.x
                self.M = None
        if self.M is None:
            self.M, self._prolongations = self._preconditioner(J)
            self._built_diagonal = diagonal
        res = krylov_solve(J, rhs, self.M, method="gmres_right", rtol=rtol,
                           maxiter=self.MAXITER, restart=self.RESTART)
        self.iterations.append(res.iterations)
        if not np.isfinite(res.residual) or res.residual > self.ACCEPT * rtol:
            raise ConvergenceError("oxygen GMRES", res.iterations, res.residual, rtol)
        return res.x

    def solve_preconditioned(self, J, P: sp.csr_matrix, rhs: np.ndarray,
                             rtol: float) -> np.ndarray:
        """Solve J x = rhs to ``rtol``, preconditioned by one V-cycle of a hierarchy built
        for P (a fresh one per call: the Newton steps on the limited flux change P)."""
        M, _ = self._preconditioner(P, self.NEWTON_COARSENING, self.NEWTON_COARSE_DTYPE)
        res, its = self._bicgstab(J, rhs, M, rtol, self.NEWTON_MAXITER)
        self.iterations.append(its)
        # a step short of rtol is still taken while it lowers the linearised residual by
        # NEWTON_DESCENT: then it is a descent direction of ||R|| (inexact Newton, Eisenstat &
        # Walker 1994), and the line search and the next step make up the rest
        if not np.isfinite(res.residual) or \
                res.residual > max(self.ACCEPT * rtol, self.NEWTON_DESCENT):
            raise ConvergenceError("oxygen BiCGStab/GMRES (Newton on the limited flux)", its,
                                   res.residual, rtol)
        return res.x

    solve_newton = solve_preconditioned
