"""Block-diagonal multigrid preconditioner and the saddle-point product, on both cores.

pyamg's kernels hold the GIL, so threads do not overlap; instead each of the first k blocks
gets a forked helper process that builds and applies its own hierarchy, and this process
keeps the last block (and the Krylov work).  Vector pieces travel through shared memory;
a one-byte pipe message starts and ends each application.  With 3 velocity blocks on 2
cores the three V-cycles then share both cores.

Each helper also owns its block row and column of the saddle-point operator

    K [u; p] = [ A_i u_i + (B^T)_i p ]_i ,   B u = sum_i B_i u_i

(``(B^T)_i`` the rows of B^T of block i, ``B_i`` the columns of B); K itself is never
assembled (that would cost 3 s and 0.7 GB at 1e6 cells).  One product with K costs the
main process its own block plus the sum of the pieces (measured at 1.1e6 cells:
0.046 s per product, against 0.057 s in one process).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal

import numpy as np
import scipy.sparse as sp

from .multigrid import amg_hierarchy


class _Block:
    """Block i's operators: A_i, (B^T)_i (rows), B_i (columns), its V-cycle once built."""

    def __init__(self, A, mask, BT_rows, B_cols):
        self.A, self.mask, self.BT, self.B = A, mask, BT_rows, B_cols
        self.M = None

    def build(self):
        self.M = amg_hierarchy(self.A, self.mask)

    def saddle(self, u, p, out_u, out_p):
        np.copyto(out_u, self.A @ u)
        out_u += self.BT @ p
        np.copyto(out_p, self.B @ u)


class BlockAMG:
    """``P(r)``: one V-cycle per diagonal block; ``saddle(x)``: K x for
    K = [[blockdiag(A_i), B^T], [B, 0]] without forming K; both split over the helpers
    (with ``workers = 1`` everything runs here).  Use as a context manager (the helpers stop
    on exit)."""

    def __init__(self, blocks, BT: sp.csr_matrix, workers: int = 1, masks=None):
        masks = list(masks) if masks is not None else [None] * len(blocks)
        self.cuts = np.cumsum([0] + [b.shape[0] for b in blocks])
        self.n = int(self.cuts[-1])
        self.n_p = BT.shape[1]
        self.shape = (self.n + self.n_p,) * 2
        c = self.cuts
        BT = sp.csr_matrix(BT)
        # row slices of B^T are cheap; their transposes are B's column blocks
        blocks = [_Block(sp.csr_matrix(blocks[i]), masks[i], BT[c[i]:c[i + 1]],
                         BT[c[i]:c[i + 1]].T.tocsr()) for i in range(len(blocks))]
        self.helpers = []  # (block index, process, connection, in, out, pressure out views)
        n_help = len(blocks) - 1 if workers > 1 and "fork" in mp.get_all_start_methods() else 0
        ctx = mp.get_context("fork") if n_help else None
        self._p_shared = mp.RawArray("d", max(self.n_p, 1)) if n_help else None
        for i in range(n_help):
            size = max(int(blocks[i].A.shape[0]), 1)
            shared = (mp.RawArray("d", size), mp.RawArray("d", size),
                      mp.RawArray("d", max(self.n_p, 1)))
            conn, child = ctx.Pipe()
            proc = ctx.Process(target=_helper_loop,
                               args=(blocks[i], shared, self._p_shared, child, os.getpid()),
                               daemon=True)
            proc.start()
            child.close()
            n_i = blocks[i].A.shape[0]
            self.helpers.append((i, proc, conn, np.frombuffer(shared[0])[:n_i],
                                 np.frombuffer(shared[1])[:n_i],
                                 np.frombuffer(shared[2])[:self.n_p]))
        self.local = list(enumerate(blocks))[n_help:]  # (block index, block) kept here
        for _, blk in self.local:
            blk.build()
        for i, proc, conn, *_ in self.helpers:
            msg = conn.recv()  # the helper finished its setup
            if msg != "ready":
                self.close()
                raise RuntimeError(f"multigrid helper for block {i} failed: {msg}")
        self._scratch = {i: np.empty(self.n_p) for i, _ in self.local}
        self._p_view = (np.frombuffer(self._p_shared)[:self.n_p] if self._p_shared is not None
                        else None)

    def _start(self, x: np.ndarray, command: bytes):
        """Hand each helper its piece of x and start ``command`` on it."""
        c = self.cuts
        for i, _, conn, rin, _, _ in self.helpers:
            rin[:] = x[c[i]:c[i + 1]]
            conn.send_bytes(command)

    def _finished(self):
        """Wait for each helper in turn: (block index, its output piece, its B_i u_i)."""
        for i, _, conn, _, rout, pout in self.helpers:
            conn.recv_bytes()
            yield i, rout, pout

    def __call__(self, r: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """One V-cycle per block of r (length n), into ``out`` if given."""
        out = np.empty(self.n) if out is None else out
        c = self.cuts
        self._start(r, b"g")
        for i, blk in self.local:
            out[c[i]:c[i + 1]] = blk.M.matvec(r[c[i]:c[i + 1]])
        for i, rout, _ in self._finished():
            out[c[i]:c[i + 1]] = rout
        return out

    def saddle(self, x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """K x for x = [u; p] (length n + n_p), into ``out`` if given."""
        n, c = self.n, self.cuts
        y = np.empty(n + self.n_p) if out is None else out
        p = x[n:]
        if self.helpers:
            self._p_view[:] = p
        self._start(x, b"k")
        pieces = {}
        for i, blk in self.local:
            blk.saddle(x[c[i]:c[i + 1]], p, y[c[i]:c[i + 1]], self._scratch[i])
            pieces[i] = self._scratch[i]
        for i, rout, pout in self._finished():
            y[c[i]:c[i + 1]] = rout
            pieces[i] = pout
        # B u = sum_i B_i u_i in block order, however the blocks are shared out: the product
        # (and so the whole solve) is the same to the last bit with or without helpers
        yp = y[n:]
        np.copyto(yp, pieces[0])
        for i in range(1, len(pieces)):
            yp += pieces[i]
        return y

    def close(self):
        for _, proc, conn, *_ in self.helpers:
            try:
                conn.send_bytes(b"q")
            except (BrokenPipeError, OSError):
                pass
        for _, proc, conn, *_ in self.helpers:
            proc.join(timeout=5)
            if proc.is_alive():
                proc.terminate()
        self.helpers = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def die_with_parent(parent: int) -> None:
    """Ask the kernel to SIGKILL this (forked) process when its parent dies, however it
    dies (Linux prctl PR_SET_PDEATHSIG); exit at once if the parent is already gone.

    Without it a helper outlives a killed run: the pipe it waits on stays open in the other
    forked helpers, so it never sees end-of-file.  The signal follows the thread that forked
    the helper, so helpers must be started from a thread that outlives them (the main thread
    of a run, or a worker thread of a study's pool)."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):  # not Linux: the pipe's end-of-file remains
        pass
    if os.getppid() != parent:
        os._exit(1)


def _helper_loop(block: _Block, shared, p_shared, conn, parent: int):
    die_with_parent(parent)
    # the parent handles Ctrl-C and SIGTERM for the run and stops its helpers itself
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        block.build()
        conn.send("ready")
    except Exception as err:  # report to the parent instead of dying silently
        conn.send(f"{type(err).__name__}: {err}")
        return
    n, n_p = block.A.shape[0], block.B.shape[0]
    rin, rout = np.frombuffer(shared[0])[:n], np.frombuffer(shared[1])[:n]
    pout, pin = np.frombuffer(shared[2])[:n_p], np.frombuffer(p_shared)[:n_p]
    while True:
        try:
            msg = conn.recv_bytes()
        except EOFError:
            return
        if msg == b"g":
            rout[:] = block.M.matvec(rin)
        elif msg == b"k":
            block.saddle(rin, pin, rout, pout)
        else:
            return
        conn.send_bytes(b"d")
