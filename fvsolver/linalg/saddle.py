"""The Stokes saddle-point solve: GMRES with a block-triangular multigrid preconditioner.

``solve_saddle`` solves the saddle-point system

    K = [ A   B^T ]        A = blockdiag(A_0, A_1, A_2)  SPD  (velocity components)
        [ B   0   ]        B = -D                         (negative divergence)

by right-preconditioned GMRES (:func:`.krylov.gmres_p`) with the block upper-triangular

    P = [ A_hat   B^T    ]^{-1}        P [r_u; r_p]:   p = -S_hat^{-1} r_p,
        [ 0      -S_hat  ]                             u = A_hat^{-1} (r_u - B^T p),

A_hat^{-1} = blockdiag(V(A_0), V(A_1), V(A_2)), one multigrid V-cycle per velocity block
(:func:`.multigrid.amg_hierarchy`: geometric Galerkin multigrid on the block's face grid),
and the two-level pressure block

    S_hat^{-1} = diag( B diag(A)^{-1} B^T )^{-1} + Z T^{-1} Z^T

for the Schur complement S = B A^{-1} B^T: its diagonal with A replaced by its diagonal
(equal to the classical (1/mu) M_p away from walls, smaller where cut cells make faces
stiff), plus a coarse correction Z T^{-1} Z^T with T ~ Z^T S Z on a coarse space Z (the flow
stage passes piecewise-constant pressures along the axis, whose S is the 1-D Poiseuille
operator that the local estimate misses by orders of magnitude in long vessels).  With
A_hat = A and S_hat = S, K P has the single eigenvalue 1 with minimal polynomial
(lambda - 1)^2, so GMRES ends in two iterations; with the approximations the eigenvalues
cluster where those of A_hat^{-1} A and S_hat^{-1} S lie (Elman, Silvester & Wathen,
"Finite Elements and Fast Iterative Solvers", ch. 9; Murphy, Golub & Wathen, SIAM J. Sci.
Comput. 21, 2000).  Against MINRES with the block-diagonal P of the same blocks (which
needs a symmetric positive definite P and so cannot use the coupling B^T) GMRES needs less
than half the iterations; measured in docs/solver-notes.md.

Stopping rule: the true residual ``||b - K x||_2 <= rtol ||b||_2`` (see
:func:`.krylov.gmres_p`); :class:`ConvergenceError` is raised when ``maxiter`` iterations do
not reach it.
"""

from __future__ import annotations

import logging
import time
from typing import Callable

import numpy as np
import scipy.sparse as sp

from ..errors import ConvergenceError
from .blocks import BlockAMG
from .krylov import SolveInfo, gmres_p

log = logging.getLogger(__name__)

#: GMRES restart length: 16 basis vectors of the saddle system (docs/solver-notes.md)
RESTART = 15
#: the coarse pressure operator T is singular up to rounding where the outlet pins no level:
#: it is factorised with this shift, relative to its largest diagonal entry
COARSE_SHIFT = 1e-12


def coarse_lu(T):
    """Sparse LU of the coarse pressure operator T + COARSE_SHIFT max|diag T| I."""
    from scipy.sparse.linalg import splu

    T = sp.csc_matrix(T)
    return splu((T + sp.identity(T.shape[0], format="csc")
                 * (COARSE_SHIFT * abs(T.diagonal()).max())).tocsc())


def solve_saddle(A_blocks, B: sp.csr_matrix, rhs: np.ndarray, *, rtol: float = 1e-9,
                 maxiter: int = 2000,
                 callback: Callable[[int, float], None] | None = None,
                 coarse: tuple | None = None,
                 workers: int = 1, masks=None) -> tuple[np.ndarray, SolveInfo]:
    """Solve K x = rhs for the saddle-point K of the module docstring (see stopping rule).

    A_blocks: SPD velocity blocks; B: (n_p, n_u) constraint block (any sparse format; CSC
    avoids a transpose copy); masks: per block the bool
    point-grid mask of its unknowns (enables geometric multigrid) or None; coarse: (Z, T)
    for the two-level pressure block; workers: 2 to apply the blocks on both cores.
    """
    from threadpoolctl import threadpool_limits

    t0 = time.perf_counter()
    BT = sp.csr_matrix(B.T)  # no copy when B is the CSC transpose of a CSR matrix
    dinv = 1.0 / np.concatenate([a.diagonal() for a in A_blocks])
    schur_diag = np.asarray(B.multiply(B) @ dinv).ravel()
    schur_diag[schur_diag == 0] = 1.0
    sinv = 1.0 / schur_diag
    if coarse is not None:
        Z = sp.csr_matrix(coarse[0])
        ZT = Z.T.tocsr()
        T_lu = coarse_lu(coarse[1])
    n_u = B.shape[1]
    # One BLAS thread: the second core is the AMG helper's; BLAS threads spinning beside it
    # were measured to slow the C1 solve 1.8x.
    with threadpool_limits(limits=1), BlockAMG(A_blocks, BT, workers, masks) as amg:

        def apply(r, out):
            rp, p = r[n_u:], out[n_u:]
            np.multiply(sinv, rp, out=p)
            if coarse is not None:
                p += Z @ T_lu.solve(ZT @ rp)
            np.negative(p, out=p)
            amg(r[:n_u] - BT @ p, out=out[:n_u])
            return out

        setup = time.perf_counter() - t0
        t1 = time.perf_counter()
        x, its, res, hist = gmres_p(amg.saddle, rhs, apply, rtol=rtol, restart=RESTART,
                                    maxiter=maxiter, callback=callback)
    info = SolveInfo("gmres+block-triangular-multigrid", its, res, rtol, setup,
                     time.perf_counter() - t1, tuple(hist))
    log.debug("stokes gmres: %d iterations, true residual %.3e", its, res)
    if res > rtol:
        raise ConvergenceError("Stokes GMRES", its, res, rtol)
    return x, info
