"""Preconditioned Krylov solves with scipy's calling conventions.

``solve_saddle`` solves the symmetric saddle-point system

    K = [ A   B^T ]        A = blockdiag(A_0, A_1, A_2)  SPD  (velocity components)
        [ B   0   ]        B = -D                         (negative divergence)

by MINRES with the block-diagonal SPD preconditioner

    P = blockdiag( AMG(A_0), AMG(A_1), AMG(A_2), S_hat^{-1} ),
    S_hat^{-1} = diag( B diag(A)^{-1} B^T )^{-1} + Z T^{-1} Z^T

One multigrid V-cycle per velocity block: geometric Galerkin multigrid on the block's face
grid when its mask is given (:mod:`.multigrid`, forward/backward Gauss-Seidel), else
classical Ruge-Stueben AMG (measured on the capillary: 4x more error reduction per unit
cost than smoothed aggregation).  The pressure block is two-level: the diagonal of the Schur
complement with A replaced by its diagonal (equal to the classical (1/mu) M_p away from
walls, smaller where cut cells make faces stiff), plus an optional coarse correction
Z T^{-1} Z^T with T ~ Z^T S Z on a coarse space Z (the flow stage passes layer-constant
pressures, whose S is the 1-D Poiseuille operator that the local estimate misses by orders
of magnitude in long vessels).

Measured on C1 (dx = 0.25 um, 5.4e5 unknowns; Lanczos with full reorthogonalisation on
P K): eigenvalues in [-0.93, -0.16] U [0.71, 1.91] with the coarse space, while without it
the negative interval reaches -0.004 (the layer modes) and MINRES needs 97 instead of 74
iterations.  The V-cycle blocks alone give V A in [0.67, 1.0].  What limits the count now
is the pressure side: the Ritz vectors nearest -0.16 live in the wedges where the robots
touch the vessel wall (83-84 % of their weight on the 0.3 % of pressure cells within 1 um
of a contact point; pressure of opposite sign on the two sides of the contact), where the
cut cells of wall and robot meet and diag(B diag(A)^{-1} B^T) overestimates S.  These are
narrow-gap (lubrication) modes rather than a defect of the contact itself: with the robots
lifted off the wall (standoff 0.25 or 0.5 um) MINRES needs 78 iterations.  Tried and
not kept: rescaling the diagonal of all wall cells by 0.5 or 2 (90, 82 iterations); four
quadrant indicators per contact added to the coarse space with their exact Z^T S Z (72);
the sparse B diag(A)^{-1} B^T block of the contact cells inverted exactly (76; 68 only when
scaled by a fitted factor 1.5, not adopted).  With the velocity blocks solved
almost exactly MINRES needs 57 (dx = 0.25 um) and 71 (dx = 0.125 um) iterations; with one
V-cycle 74 and 91.  Convergence of MINRES with such a P does not depend on h for Stokes
on fixed domains (Silvester & Wathen, SIAM J. Numer. Anal. 31, 1994; Elman, Silvester &
Wathen, "Finite Elements and Fast Iterative Solvers", ch. 4); the slow growth seen here
comes with the cut cells, whose number grows as the wall is resolved.

Stopping rule: the true residual ``||b - K x||_2 <= rtol ||b||_2`` (see :func:`minres_p`);
:class:`ConvergenceError` is raised when ``maxiter`` iterations do not reach it.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import scipy.sparse as sp


from ..errors import ConvergenceError
from .blocks import BlockAMG

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SolveInfo:
    method: str
    iterations: int
    residual: float  # final true relative residual ||b - K x|| / ||b||
    rtol: float
    setup_seconds: float
    solve_seconds: float
    history: tuple = field(default=())  # true relative residual after each (re)start


def amg_hierarchy(A: sp.csr_matrix, active: np.ndarray | None = None, *,
                  smoothing: str = "forward-backward"):
    """Multigrid V-cycle (:class:`.multigrid.VCycle`) for a block: geometric Galerkin
    multigrid when the block's point-grid mask ``active`` is known, else the levels of
    classical Ruge-Stueben AMG (pyamg's coarsening and interpolation).  ``smoothing``: see
    :data:`.multigrid.SWEEPS`.  Measured: "forward-backward" for the Stokes velocity blocks
    (module docstring) and for the convection-dominated oxygen Jacobians on RS levels (C2 red
    cells at 1.3e6 voxels: 17.6 s against 22.7 s with "symmetric"; Y-vein 14.1 s against
    16.8 s, the same result to 1e-13); "symmetric" for the diffusion-dominated oxygen solves
    on geometric levels (10 GMRES iterations against 12 on C1, the same time)."""
    from .multigrid import VCycle, geometric_hierarchy

    if active is not None:
        return geometric_hierarchy(A, active, smoothing=smoothing)
    import pyamg

    ml = pyamg.ruge_stuben_solver(A, max_coarse=400)
    return VCycle([(lv.A, lv.P, lv.R) for lv in ml.levels[:-1]], ml.levels[-1].A, smoothing)



def solve_saddle(A_blocks, B: sp.csr_matrix, rhs: np.ndarray, *, rtol: float = 1e-9,
                 maxiter: int = 2000,
                 callback: Callable[[int, float], None] | None = None,
                 coarse: tuple | None = None, x0: np.ndarray | None = None,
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
        from scipy.sparse.linalg import splu

        Z = sp.csr_matrix(coarse[0])
        ZT = Z.T.tocsr()
        T = sp.csc_matrix(coarse[1])
        T_lu = splu(T + sp.identity(T.shape[0], format="csc") * (1e-12 * abs(T.diagonal()).max()))
    n_u = B.shape[1]
    # One BLAS thread: the second core is the AMG helper's; BLAS threads spinning beside it
    # were measured to slow the C1 solve 1.8x.
    with threadpool_limits(limits=1), BlockAMG(A_blocks, BT, workers, masks) as amg:

        def apply(r, out):
            amg(r[:n_u], out=out[:n_u])
            rp = r[n_u:]
            np.multiply(sinv, rp, out=out[n_u:])
            if coarse is not None:
                out[n_u:] += Z @ T_lu.solve(ZT @ rp)
            return out

        setup = time.perf_counter() - t0
        t1 = time.perf_counter()
        x, its, res, hist = minres_p(amg.saddle, rhs, apply, x0=x0, rtol=rtol,
                                     maxiter=maxiter, callback=callback)
    info = SolveInfo("minres+block-multigrid", its, res, rtol, setup,
                     time.perf_counter() - t1, tuple(hist))
    log.debug("minres: %d iterations, true residual %.3e", its, res)
    if res > rtol:
        raise ConvergenceError("Stokes MINRES", its, res, rtol)
    return x, info


def minres_p(K, b, P, *, x0=None, rtol=1e-9, maxiter=1000, callback=None):
    """Preconditioned MINRES (Paige & Saunders 1975), written out so the stopping rule is ours.

    K(x, out) writes K x into out, for K symmetric; P(r, out) writes P r, for P an SPD
    approximation of K^{-1}.  Each iteration allocates nothing: the three Lanczos vectors
    rotate through fixed buffers.  The recurrence tracks phibar_k = ||r_k||_P =
    sqrt(r_k^T P r_k), exact in exact arithmetic.  Iteration stops when the *true* residual
    satisfies ||b - K x||_2 <= rtol ||b||_2: whenever the estimate phibar_k / phibar_0
    drops below a target (initially rtol), the true residual is computed (one extra product
    with K); if it is still too large the target is lowered by the missing factor and the
    same recurrence continues (nothing is thrown away).

    Returns (x, iterations, true relative residual, history of phibar_k / phibar_0).
    """
    from scipy.linalg.blas import daxpy  # y += a x in one pass, in place

    n = len(b)
    x = np.zeros(n) if x0 is None else np.array(x0, dtype=float)
    bnorm = float(np.linalg.norm(b))
    tmp = np.empty(n)

    def true_residual():
        return float(np.linalg.norm(b - K(x, tmp)) / bnorm)

    r1 = b - K(x, tmp) if x0 is not None else b.copy()
    y = P(r1, np.empty(n))  # y holds P r2 between iterations
    beta1 = float(np.sqrt(max(r1 @ y, 0.0)))
    history = [1.0]
    if beta1 == 0.0 or bnorm == 0.0:
        return x, 0, 0.0, history
    oldb, beta, dbar, epsln, phibar = 0.0, beta1, 0.0, 0.0, beta1
    cs, sn = -1.0, 0.0
    w, w1, w2 = np.zeros(n), np.zeros(n), np.zeros(n)
    v = np.empty(n)
    r2 = r1.copy()
    free = np.empty(n)  # the buffer the next K v goes into
    target = rtol
    for itn in range(1, maxiter + 1):
        np.multiply(y, 1.0 / beta, out=v)
        Kv = K(v, free)
        if itn >= 2:
            Kv = daxpy(r1, Kv, a=-beta / oldb)
        alfa = float(v @ Kv)
        Kv = daxpy(r2, Kv, a=-alfa / beta)
        r1, r2, free = r2, Kv, r1
        y = P(r2, y)
        oldb = beta
        beta = float(np.sqrt(max(r2 @ y, 0.0)))
        oldeps = epsln
        delta = cs * dbar + sn * alfa
        gbar = sn * dbar - cs * alfa
        epsln = sn * beta
        dbar = -cs * beta
        gamma = max(float(np.hypot(gbar, beta)), 1e-300)
        cs, sn = gbar / gamma, beta / gamma
        phi = cs * phibar
        phibar = sn * phibar
        # w_new = (v - oldeps w1 - delta w2) / gamma, with (w1, w2) = (w2, w) of the last step
        w1, w2, w = w2, w, w1
        np.multiply(v, 1.0 / gamma, out=w)
        w = daxpy(w1, w, a=-oldeps / gamma)
        w = daxpy(w2, w, a=-delta / gamma)
        x = daxpy(w, x, a=phi)
        history.append(phibar / beta1)
        if callback is not None:
            callback(itn, phibar / beta1)
        if phibar / beta1 <= target or beta == 0.0:
            true_res = true_residual()
            if true_res <= rtol or beta == 0.0:
                return x, itn, true_res, history
            target = min(target, phibar / beta1) * 0.8 * rtol / true_res
    return x, maxiter, true_residual(), history
