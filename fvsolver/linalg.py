"""Preconditioned Krylov solves with scipy's calling conventions.

``solve_saddle`` solves the symmetric saddle-point system

    K = [ A   B^T ]        A = blockdiag(A_0, A_1, A_2)  SPD  (velocity components)
        [ B   0   ]        B = -D                         (negative divergence)

by MINRES with the block-diagonal SPD preconditioner

    P = blockdiag( AMG(A_0), AMG(A_1), AMG(A_2), S_hat^{-1} ),
    S_hat^{-1} = diag( B diag(A)^{-1} B^T )^{-1} + Z T^{-1} Z^T

One classical (Ruge-Stueben) AMG V-cycle per velocity block (measured on the capillary: 6x
error reduction per cost unit over smoothed aggregation).  The pressure block is two-level:
the diagonal of the Schur complement with A replaced by its diagonal (equal to the classical
(1/mu) M_p away from walls, smaller where cut cells make faces stiff), plus an optional coarse
correction Z T^{-1} Z^T with T ~ Z^T S Z on a coarse space Z (the flow stage passes
layer-constant pressures, whose S is the 1-D Poiseuille operator the local estimate misses
by orders of magnitude in long vessels; it cuts MINRES iterations from ~100 to ~60 on C1).  Convergence
of MINRES with this P is independent of h for Stokes (Silvester & Wathen, SIAM J. Numer.
Anal. 31, 1994; Elman, Silvester & Wathen, "Finite Elements and Fast Iterative Solvers", ch. 4).

Stopping rule: the true residual ``||b - K x||_2 <= rtol ||b||_2`` (checked after MINRES,
which itself stops on a preconditioned-norm estimate, so it is asked for rtol/2; up to
``restarts`` warm restarts aimed at half the remaining gap are made before :class:`ConvergenceError` is raised).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import scipy.sparse as sp


from .errors import ConvergenceError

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


def amg_hierarchy(A: sp.csr_matrix):
    """A classical Ruge-Stueben AMG hierarchy for an SPD M-matrix (pyamg defaults)."""
    import pyamg

    return pyamg.ruge_stuben_solver(A, max_coarse=400)


class BlockAMG:
    """One AMG V-cycle per diagonal block, the blocks shared between this process and, with
    ``workers = 2``, one forked helper process (pyamg holds the GIL, so threads would not
    overlap).  The helper builds and applies the hierarchies of blocks 0..k-1, this process
    those of the rest; residual pieces travel through shared memory, a one-byte pipe message
    starts and ends each application.  Use as a context manager (the helper is stopped on exit).
    """

    def __init__(self, blocks, workers: int = 1):
        import multiprocessing as mp

        self.sizes = [b.shape[0] for b in blocks]
        self.cuts = np.cumsum([0] + self.sizes)
        self.n = int(self.cuts[-1])
        self.split = 0
        self.proc = None
        if workers > 1 and len(blocks) > 1 and "fork" in mp.get_all_start_methods():
            # helper takes the first len-1 blocks; this process keeps the last one and does
            # the Krylov work besides
            self.split = len(blocks) - 1
            ctx = mp.get_context("fork")
            m = int(self.cuts[self.split])
            self._in = mp.RawArray("d", max(m, 1))
            self._out = mp.RawArray("d", max(m, 1))
            self.conn, child = ctx.Pipe()
            helper_blocks = blocks[:self.split]
            self.proc = ctx.Process(target=_helper_loop, args=(
                helper_blocks, self._in, self._out, child, self.cuts[:self.split + 1]),
                daemon=True)
            self.proc.start()
            child.close()
            self.in_view = np.frombuffer(self._in, dtype=float)[:m]
            self.out_view = np.frombuffer(self._out, dtype=float)[:m]
        self.local = [amg_hierarchy(b).aspreconditioner(cycle="V")
                      for b in blocks[self.split:]]
        if self.proc is not None:
            msg = self.conn.recv()  # helper finished its setup
            if msg != "ready":
                raise RuntimeError(f"AMG helper failed: {msg}")

    def __call__(self, r: np.ndarray) -> np.ndarray:
        out = np.empty(self.n)
        m = int(self.cuts[self.split])
        if self.proc is not None:
            self.in_view[:] = r[:m]
            self.conn.send_bytes(b"g")
        for i, M in enumerate(self.local, start=self.split):
            out[self.cuts[i]:self.cuts[i + 1]] = M.matvec(r[self.cuts[i]:self.cuts[i + 1]])
        if self.proc is not None:
            self.conn.recv_bytes()
            out[:m] = self.out_view
        return out

    def close(self):
        if self.proc is not None:
            try:
                self.conn.send_bytes(b"q")
            except (BrokenPipeError, OSError):
                pass
            self.proc.join(timeout=5)
            if self.proc.is_alive():
                self.proc.terminate()
            self.proc = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _helper_loop(blocks, shared_in, shared_out, conn, cuts):
    try:
        precs = [amg_hierarchy(b).aspreconditioner(cycle="V") for b in blocks]
        conn.send("ready")
    except Exception as err:  # report to the parent instead of dying silently
        conn.send(f"{type(err).__name__}: {err}")
        return
    m = int(cuts[-1])
    rin = np.frombuffer(shared_in, dtype=float)[:m]
    rout = np.frombuffer(shared_out, dtype=float)[:m]
    while True:
        try:
            msg = conn.recv_bytes()
        except EOFError:
            return
        if msg != b"g":
            return
        for i, M in enumerate(precs):
            rout[cuts[i]:cuts[i + 1]] = M.matvec(rin[cuts[i]:cuts[i + 1]])
        conn.send_bytes(b"d")


def solve_saddle(A_blocks, B: sp.csr_matrix, rhs: np.ndarray, *, rtol: float = 1e-9,
                 maxiter: int = 2000,
                 callback: Callable[[int, float], None] | None = None,
                 coarse: tuple | None = None, x0: np.ndarray | None = None,
                 workers: int = 1) -> tuple[np.ndarray, SolveInfo]:
    """Solve K x = rhs for the saddle-point K of the module docstring (see stopping rule)."""
    t0 = time.perf_counter()
    sizes = [a.shape[0] for a in A_blocks]
    n_u = sum(sizes)
    n_p = B.shape[0]
    A = sp.block_diag(A_blocks, format="csr")
    K = sp.bmat([[A, B.T], [B, None]], format="csr")
    from threadpoolctl import threadpool_limits

    # One BLAS thread: the second core is the AMG helper's; BLAS threads spinning beside it
    # were measured to slow the C1 solve 1.8x.
    with threadpool_limits(limits=1), BlockAMG(A_blocks, workers) as amg:
        return _minres_loop(K, B, A, amg, n_u, n_p, rhs, rtol, maxiter, callback, coarse,
                            x0, t0)


def minres_p(K, b, P, *, x0=None, rtol=1e-9, maxiter=1000, callback=None):
    """Preconditioned MINRES (Paige & Saunders 1975), written out so the stopping rule is ours.

    K symmetric, P an SPD approximation of K^{-1} (a callable).  The recurrence tracks
    phibar_k = ||r_k||_P = sqrt(r_k^T P r_k) exactly in exact arithmetic.  Iteration stops
    when the *true* residual satisfies ||b - K x||_2 <= rtol ||b||_2: whenever the estimate
    phibar_k / phibar_0 drops below a target (initially rtol), the true residual is computed
    (one extra product with K); if it is still too large the target is lowered by the missing
    factor and the same Krylov recurrence continues (nothing is thrown away).

    Returns (x, iterations, true relative residual, history of phibar_k / phibar_0).
    """
    n = len(b)
    x = np.zeros(n) if x0 is None else x0.astype(float).copy()
    bnorm = float(np.linalg.norm(b))
    r1 = b - K @ x if x0 is not None else b.copy()
    y = P(r1)
    beta1 = float(np.sqrt(max(r1 @ y, 0.0)))
    history = [1.0]
    if beta1 == 0.0 or bnorm == 0.0:
        return x, 0, 0.0, history
    oldb, beta, dbar, epsln, phibar = 0.0, beta1, 0.0, 0.0, beta1
    cs, sn = -1.0, 0.0
    w = np.zeros(n)
    w2 = np.zeros(n)
    r2 = r1.copy()
    target = rtol
    true_res = float(np.linalg.norm(r1) / bnorm)
    for itn in range(1, maxiter + 1):
        v = y / beta
        y = K @ v
        if itn >= 2:
            y -= (beta / oldb) * r1
        alfa = float(v @ y)
        y -= (alfa / beta) * r2
        r1, r2 = r2, y
        y = P(r2)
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
        w1, w2 = w2, w
        w = (v - oldeps * w1 - delta * w2) / gamma
        x += phi * w
        history.append(phibar / beta1)
        if callback is not None:
            callback(itn, phibar / beta1)
        if phibar / beta1 <= target or beta == 0.0:
            true_res = float(np.linalg.norm(b - K @ x) / bnorm)
            if true_res <= rtol or beta == 0.0:
                return x, itn, true_res, history
            target = min(target, phibar / beta1) * 0.8 * rtol / true_res
    true_res = float(np.linalg.norm(b - K @ x) / bnorm)
    return x, maxiter, true_res, history


def _minres_loop(K, B, A, amg, n_u, n_p, rhs, rtol, maxiter, callback, coarse, x0, t0):
    dinv = 1.0 / A.diagonal()
    schur_diag = np.asarray((B.multiply(B)) @ dinv).ravel()
    schur_diag[schur_diag == 0] = 1.0
    sinv = 1.0 / schur_diag
    if coarse is not None:
        from scipy.sparse.linalg import splu

        Z, T = coarse
        Z = sp.csr_matrix(Z)
        ZT = Z.T.tocsr()
        T_lu = splu(sp.csc_matrix(T) + sp.identity(T.shape[0], format="csc")
                    * (1e-12 * abs(T.diagonal()).max()))

    def apply(r):
        out = np.empty_like(r)
        out[:n_u] = amg(r[:n_u])
        rp = r[n_u:]
        out[n_u:] = sinv * rp
        if coarse is not None:
            out[n_u:] += Z @ T_lu.solve(ZT @ rp)
        return out

    setup = time.perf_counter() - t0
    t1 = time.perf_counter()
    x, its, res, hist = minres_p(K, rhs, apply, x0=x0, rtol=rtol, maxiter=maxiter,
                                 callback=callback)
    info = SolveInfo("minres+block-AMG", its, res, rtol, setup, time.perf_counter() - t1,
                     tuple(hist))
    log.debug("minres: %d iterations, true residual %.3e", its, res)
    if res > rtol:
        raise ConvergenceError("Stokes MINRES", its, res, rtol)
    return x, info
