"""Sparse LU for the 2-D systems of the axisymmetric mode and the wall layer, its factors
kept across the steps of a nonlinear iteration (:class:`DirectSolver`)."""

from __future__ import annotations

import numpy as np
import scipy.sparse.linalg as spla


class DirectSolver:
    """Sparse LU for the 2-D systems of the axisymmetric mode and the wall layer (the
    interface of the nonlinear iteration's linear solvers, :mod:`fvsolver.oxygen.linear`).
    The face stencils make the matrices structurally symmetric: minimum degree on A^T + A
    with SuperLU's symmetric mode (diagonal pivots unless one is below 0.01 of its column's
    largest) halves the factorisation's time and fill against its default COLAMD (measured:
    19840 unknowns of a wall-layer strip, 0.043 s against 0.086 s; 7.8e5 against 1.36e6
    entries).

    The factorisation outlives the matrix it was made of.  When the matrix changes (the red
    cells' F'(c) in J at every step) and the step asks for a relative accuracy ``rtol``
    (deferred correction: 0.1; inexact Newton: its forcing term), GMRES on the new matrix,
    preconditioned by the old factors, is tried first: at most REUSE_ITERATIONS
    iterations, its true residual checked.  Only when that falls short, or an exact solve
    is asked for (``rtol`` None or below REUSE_RTOL), is the matrix factorised again.  The
    iteration's steps stay the same to their tolerance; the factorisations, 0.1 s each of a
    32-step Y-vein wall layer's 4.4 s, become a few."""

    REUSE_ITERATIONS = 8
    REUSE_RTOL = 1e-6
    #: the Newton steps on the limited flux come assembled (J = J_up + T), solved as any
    newton_form = "assembled"

    def __init__(self):
        self.lu = None
        self.iterations = []
        self.factorisations = 0

    def _factor(self, J) -> None:
        self.lu = spla.splu(J.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.01,
                            options={"SymmetricMode": True})
        self.factorisations += 1

    def __call__(self, J, rhs, changed: bool, rtol: float | None = None) -> np.ndarray:
        if self.lu is not None and changed and rtol is not None and rtol >= self.REUSE_RTOL:
            x = self._stale(J, rhs, rtol)
            if x is not None:
                return x
        if self.lu is None or changed:
            self._factor(J)
        self.iterations.append(1)
        return self.lu.solve(rhs)

    def _stale(self, J, rhs, rtol: float) -> np.ndarray | None:
        """GMRES on J with the old factors as preconditioner; None when it misses rtol."""
        M = spla.LinearOperator(J.shape, self.lu.solve, dtype=float)
        count = [0]

        def tick(_):
            count[0] += 1

        # (scipy's GMRES stops on its preconditioned residual: asked for half the
        # tolerance, so that the true residual, checked below, meets it as a rule)
        x, _ = spla.gmres(J, rhs, M=M, rtol=0.5 * rtol, atol=0.0,
                          restart=self.REUSE_ITERATIONS, maxiter=1, callback=tick,
                          callback_type="pr_norm")
        bn = float(np.linalg.norm(rhs))
        if float(np.linalg.norm(rhs - J @ x)) <= rtol * bn or bn == 0.0:
            self.iterations.append(count[0])
            return x
        return None
