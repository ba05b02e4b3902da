"""Krylov solvers with scipy's calling conventions and a stopping rule on the true residual.

:func:`minres_p` is preconditioned MINRES written out (the Stokes solve); :func:`krylov_solve`
wraps scipy's GMRES and CG with a multigrid preconditioner for the oxygen stage.  Both report
the iterations they ran and the true relative residual ||b - A x|| / ||b||, which is what the
callers judge (a solver that stops short raises ConvergenceError there, with those numbers).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np


@dataclass(frozen=True)
class SolveInfo:
    method: str
    iterations: int
    residual: float  # final true relative residual ||b - K x|| / ||b||
    rtol: float
    setup_seconds: float
    solve_seconds: float
    history: tuple = field(default=())  # true relative residual after each (re)start


@dataclass(frozen=True)
class KrylovResult:
    x: np.ndarray
    iterations: int  # inner iterations run
    residual: float  # true relative residual ||b - A x||_2 / ||b||_2


def krylov_solve(A, b: np.ndarray, M, *, method: Literal["gmres", "cg"] = "gmres",
                 rtol: float, maxiter: int, restart: int = 60) -> KrylovResult:
    """Solve A x = b by scipy's GMRES (restarted every ``restart`` iterations) or CG,
    preconditioned by M, from x = 0, stopping by scipy's test ||r|| <= rtol ||b|| or after
    ``maxiter`` inner iterations.  Returns x, the inner iterations run and the true residual.
    """
    from scipy.sparse.linalg import cg, gmres

    bn = float(np.linalg.norm(b))
    if bn == 0.0:
        return KrylovResult(np.zeros_like(b), 0, 0.0)
    count = [0]

    def cb(_):
        count[0] += 1

    if method == "gmres":
        restart = min(restart, maxiter)
        x, _ = gmres(A, b, rtol=rtol, atol=0.0, restart=restart,
                     maxiter=max(1, maxiter // restart), M=M, callback=cb,
                     callback_type="pr_norm")
    elif method == "cg":
        x, _ = cg(A, b, rtol=rtol, atol=0.0, maxiter=maxiter, M=M, callback=cb)
    else:
        raise ValueError(f"method must be 'gmres' or 'cg', not {method!r}")
    return KrylovResult(x, count[0], float(np.linalg.norm(b - A @ x) / bn))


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

    Why not scipy.sparse.linalg.minres: it stops on its own estimate, which on C1 (dx =
    0.25 um, this preconditioner) ends at 70 iterations with a true residual of 1.8e-9 for
    rtol 1e-9; reaching the true residual by restarting it (x0 = x, tolerance lowered by the
    missing factor) took 84 iterations and 4.0-4.3 s, this recurrence 74 iterations and
    2.8-2.9 s.  Per iteration the two cost the same (0.037-0.043 s).  A test checks that both
    give the same solution on a small saddle problem.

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
