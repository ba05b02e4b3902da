"""The interior faces of an oxygen mesh taken in blocks, and per-cell sums over a block.

The face loops (the limiters, the Jacobians, the residual's fluxes) work on blocks of
``FACE_BLOCK`` faces: their twenty-odd face-sized temporaries are then block-sized (on the
whole mesh they were ~0.4 kB per cell of the oxygen stage's peak).
"""

from __future__ import annotations

import numpy as np

FACE_BLOCK = 1 << 16  # interior faces per block


class FaceBlock:
    """A contiguous block of a mesh's interior faces (views, no copies): what the limiters
    read of a mesh."""

    def __init__(self, mesh, s: slice):
        self.P, self.N = mesh.P[s], mesh.N[s]
        self.UU_P, self.DD_N, self.inlet_face = mesh.UU_P[s], mesh.DD_N[s], mesh.inlet_face[s]


def face_blocks(mesh, F):
    """(slice, faces, F[slice]) per block of ``FACE_BLOCK`` interior faces."""
    nf = len(mesh.P)
    for start in range(0, nf, FACE_BLOCK):
        s = slice(start, min(start + FACE_BLOCK, nf))
        yield s, FaceBlock(mesh, s), F[s]


def add_counts(out: np.ndarray, idx: np.ndarray, weights: np.ndarray | None = None):
    """out[i] += the number of entries idx == i (or the sum of their weights), over the
    range of cells idx spans: per block of faces, a bincount over all cells made the
    limited Jacobian's time grow with the number of blocks."""
    if len(idx):
        lo = int(idx.min())
        counts = np.bincount(idx - lo, weights)
        out[lo:lo + len(counts)] += counts
