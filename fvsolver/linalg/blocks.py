"""Block-diagonal multigrid preconditioner applied on both cores.

pyamg's kernels hold the GIL, so threads do not overlap; instead each of the first k blocks
gets a forked helper process that builds and applies its own hierarchy, and this process
keeps the last block (and the Krylov work).  Residual pieces travel through shared memory;
a one-byte pipe message starts and ends each application.  With 3 velocity blocks on 2
cores the three V-cycles then share both cores (measured at 1.1e6 cells: 0.29 s per
application with one helper holding two blocks, against the numbers in ``fvsolver bench``
with one helper per block).
"""

from __future__ import annotations

import multiprocessing as mp

import numpy as np


def _hierarchy(A, mask):
    from . import amg_hierarchy

    return amg_hierarchy(A, mask, smoothing="forward-backward")


class BlockAMG:
    """``P(r)``: one V-cycle per diagonal block; ``matvec(x)``: blockdiag(A_i) x, also split
    over the helpers.  Use as a context manager (the helpers stop on exit)."""

    def __init__(self, blocks, workers: int = 1, masks=None):
        masks = list(masks) if masks is not None else [None] * len(blocks)
        self.cuts = np.cumsum([0] + [b.shape[0] for b in blocks])
        self.n = int(self.cuts[-1])
        self.helpers = []  # (block index, process, connection, in view, out view)
        n_help = len(blocks) - 1 if workers > 1 and "fork" in mp.get_all_start_methods() else 0
        ctx = mp.get_context("fork") if n_help else None
        for i in range(n_help):
            size = max(int(blocks[i].shape[0]), 1)
            shared_in, shared_out = mp.RawArray("d", size), mp.RawArray("d", size)
            conn, child = ctx.Pipe()
            proc = ctx.Process(target=_helper_loop,
                               args=(blocks[i], masks[i], shared_in, shared_out, child),
                               daemon=True)
            proc.start()
            child.close()
            self.helpers.append((i, proc, conn,
                                 np.frombuffer(shared_in, dtype=float)[:blocks[i].shape[0]],
                                 np.frombuffer(shared_out, dtype=float)[:blocks[i].shape[0]]))
        self.local = [(i, _hierarchy(blocks[i], masks[i])) for i in range(n_help, len(blocks))]
        self.local_A = [(i, blocks[i]) for i in range(n_help, len(blocks))]
        for i, proc, conn, _, _ in self.helpers:
            msg = conn.recv()  # the helper finished its setup
            if msg != "ready":
                self.close()
                raise RuntimeError(f"multigrid helper for block {i} failed: {msg}")

    def __call__(self, r: np.ndarray) -> np.ndarray:
        """One V-cycle per block."""
        return self._blockwise(r, b"g", [(i, M.matvec) for i, M in self.local])

    def matvec(self, x: np.ndarray) -> np.ndarray:
        """blockdiag(A_i) x, the helpers' blocks computed in their processes."""
        return self._blockwise(x, b"m", [(i, A.__matmul__) for i, A in self.local_A])

    def _blockwise(self, x: np.ndarray, command: bytes, local) -> np.ndarray:
        """Start ``command`` on every helper's piece of x, do the local blocks, collect."""
        out = np.empty(self.n)
        c = self.cuts
        for i, _, conn, rin, _ in self.helpers:
            rin[:] = x[c[i]:c[i + 1]]
            conn.send_bytes(command)
        for i, apply in local:
            out[c[i]:c[i + 1]] = apply(x[c[i]:c[i + 1]])
        for i, _, conn, _, rout in self.helpers:
            conn.recv_bytes()
            out[c[i]:c[i + 1]] = rout
        return out

    def close(self):
        for _, proc, conn, _, _ in self.helpers:
            try:
                conn.send_bytes(b"q")
            except (BrokenPipeError, OSError):
                pass
        for _, proc, conn, _, _ in self.helpers:
            proc.join(timeout=5)
            if proc.is_alive():
                proc.terminate()
        self.helpers = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _helper_loop(A, mask, shared_in, shared_out, conn):
    try:
        M = _hierarchy(A, mask)
        conn.send("ready")
    except Exception as err:  # report to the parent instead of dying silently
        conn.send(f"{type(err).__name__}: {err}")
        return
    rin = np.frombuffer(shared_in, dtype=float)[:A.shape[0]]
    rout = np.frombuffer(shared_out, dtype=float)[:A.shape[0]]
    while True:
        try:
            msg = conn.recv_bytes()
        except EOFError:
            return
        if msg == b"g":
            rout[:] = M.matvec(rin)
        elif msg == b"m":
            rout[:] = A @ rin
        else:
            return
        conn.send_bytes(b"d")
