"""The Cartesian voxel grid and its staggered (MAC) faces.

Index order is C order ``(i, j, k)`` for ``(x, y, z)`` everywhere in fvsolver; arrays of cells
have ``shape = (nx, ny, nz)``.  Cell ``(i, j, k)`` spans
``[x0 + i dx, x0 + (i+1) dx] x ...`` and its centre is ``x0 + (i + 1/2) dx``.

Faces normal to axis ``a`` form a grid of ``shape + e_a`` points (``(nx+1, ny, nz)`` for x):
face ``(i, j, k)`` of axis 0 sits at ``x = x0 + i dx`` between cells ``(i-1, j, k)`` and
``(i, j, k)``.  A face velocity is positive along ``+e_a``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class VoxelGrid:
    shape: tuple[int, int, int]
    spacing: tuple[float, float, float]
    origin: tuple[float, float, float]  # lower corner of cell (0, 0, 0)

    @classmethod
    def covering(cls, lo, hi, spacing) -> "VoxelGrid":
        """The grid of spacing ``spacing`` whose cells cover the box [lo, hi], centred on it."""
        lo, hi, h = (np.asarray(v, float) for v in (lo, hi, spacing))
        n = np.maximum(1, np.ceil((hi - lo) / h - 1e-9)).astype(int)
        mid = 0.5 * (lo + hi)
        origin = mid - 0.5 * n * h
        return cls(tuple(int(v) for v in n), tuple(float(v) for v in h),
                   tuple(float(v) for v in origin))

    @property
    def n_cells(self) -> int:
        return int(np.prod(self.shape))

    @property
    def cell_volume(self) -> float:
        return float(np.prod(self.spacing))

    @property
    def upper(self) -> np.ndarray:
        return np.asarray(self.origin) + np.asarray(self.shape) * np.asarray(self.spacing)

    def centers(self, axis: int) -> np.ndarray:
        """1-D cell-centre coordinates along ``axis``, length ``shape[axis]``."""
        return self.origin[axis] + (np.arange(self.shape[axis]) + 0.5) * self.spacing[axis]

    def nodes(self, axis: int) -> np.ndarray:
        """1-D face (node) coordinates along ``axis``, length ``shape[axis] + 1``."""
        return self.origin[axis] + np.arange(self.shape[axis] + 1) * self.spacing[axis]

    def face_shape(self, axis: int) -> tuple[int, int, int]:
        s = list(self.shape)
        s[axis] += 1
        return tuple(s)

    def axes_coords(self, axis: int | None) -> list[np.ndarray]:
        """1-D coordinates of the cell centres (axis None) or of the faces normal to ``axis``."""
        return [self.nodes(b) if b == axis else self.centers(b) for b in range(3)]

    def nearest(self, axis: int, value: float = 0.0) -> int:
        """Index of the cell row along ``axis`` whose centre is nearest ``value`` (the plane
        through the vessel's axis, y = 0, for the slices and the wall line)."""
        return int(np.argmin(np.abs(self.centers(axis) - value)))

    def points(self, axis: int | None = None) -> tuple[np.ndarray, ...]:
        """Broadcastable (x, y, z) of cell centres (axis None) or of faces normal to ``axis``."""
        cx, cy, cz = self.axes_coords(axis)
        return cx[:, None, None], cy[None, :, None], cz[None, None, :]
