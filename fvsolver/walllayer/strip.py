"""The wall layer's strip: its lattice, its flow fitted to the 3-D velocity, and its faces
as an :class:`~fvsolver.oxygen.mesh.OxygenMesh` (:mod:`fvsolver.walllayer`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import CaseError
from ..grid import radial_faces
from ..oxygen.mesh import OxygenMesh
from .path import WallPath, plane_interpolator, wall_path

FIT_RANGE = (1.5, 5.0)  # the velocity fit's distances from the wall, in voxel edges


def _cell_component(flow, b: int):
    """Grid row j -> the cell-centred velocity component b on it (the mean of each cell's
    two faces along b; :meth:`~fvsolver.flow.FlowField.cell_velocity` for one row)."""
    uf = flow.velocity_faces[b]
    if b == 1:
        raise ValueError("the plane's tangential velocity has no y component")
    lo = [slice(None)] * 2
    hi = [slice(None)] * 2
    lo[b // 2], hi[b // 2] = slice(0, -1), slice(1, None)
    return lambda j: 0.5 * (uf[:, j, :][tuple(lo)] + uf[:, j, :][tuple(hi)])


def fit_distances(h: float, radius: float) -> np.ndarray:
    """The velocity fit's distances from the wall: FIT_RANGE voxel edges in steps of half a
    voxel, at most half the smallest ``radius``."""
    ns = h * np.arange(FIT_RANGE[0], FIT_RANGE[1] + 0.25, 0.5)
    return ns[ns <= 0.5 * radius * (1 + 1e-9)]


def velocity_fit(geometry, flow, path: WallPath) -> tuple[np.ndarray, np.ndarray]:
    """(a, b) per s-face of u_t = a n + b n^2 (module docstring), least squares in u_t / n
    over the samples (at most half the smallest radius from the wall) whose stencils are
    all fluid; faces without two such samples take their neighbours' fit."""
    ux = plane_interpolator(geometry, _cell_component(flow, 0))
    uz = plane_interpolator(geometry, _cell_component(flow, 2))
    ns = fit_distances(max(geometry.grid.spacing), 1.0 / path.kappa_t.max())
    m = len(path.s)
    pts = path.x[:, None, :] + ns[None, :, None] * path.nu[:, None, :]
    flat = pts.reshape(-1, 2)
    ut = (ux(flat) * np.repeat(path.t[:, 0], len(ns))
          + uz(flat) * np.repeat(path.t[:, 1], len(ns))).reshape(m, len(ns))
    a, b = np.full(m, np.nan), np.full(m, np.nan)
    for k in range(m):
        good = np.isfinite(ut[k])
        if good.sum() >= 2:
            b[k], a[k] = np.polyfit(ns[good], ut[k, good] / ns[good], 1)
    have = np.isfinite(a)
    if not have.any():
        raise CaseError("wall_layer.depth", "no fluid at the velocity fit's distances from "
                        "the wall (1.5-5 voxels): the vessel is too narrow for its grid")
    idx = np.arange(m)
    return np.interp(idx, idx[have], a[have]), np.interp(idx, idx[have], b[have])


@dataclass(frozen=True)
class StripGrid:
    """The strip's lattice: s-faces ``path``, n-faces ``n`` (0 = wall ... depth)."""

    path: WallPath
    n: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.path.s) - 1, len(self.n) - 1


def strip_grid(geometry, depth: float, wall_spacing: float, grading: float, ds: float
               ) -> StripGrid:
    n = depth - radial_faces(depth, wall_spacing, grading, depth)[::-1]
    return StripGrid(wall_path(geometry, ds, depth), n)


def _poly_flux(a, b, kappa, n0, n1):
    """integral over n0..n1 of (a n + b n^2)(1 - kappa n) dn."""
    def prim(n):
        return a * n ** 2 / 2 + (b - a * kappa) * n ** 3 / 3 - b * kappa * n ** 4 / 4
    return prim(n1) - prim(n0)


def strip_mesh(sg: StripGrid, a, b, c_out_rel: np.ndarray) -> tuple[OxygenMesh, dict]:
    """The strip as an OxygenMesh (cell k ns + i, k along s, i from the wall), and the outer
    faces' convective exchange (module docstring).  ``c_out_rel``: c_out / c_in per s-cell.
    Returns (mesh, extra) with extra["inflow"] the outer faces' inflow F per s-cell."""
    p = sg.path
    nk, ni = sg.shape
    n = sg.n
    X = p.x[:, None, :] + n[None, :, None] * p.nu[:, None, :]  # corners (nk+1, ni+1, 2)
    kap_c = 0.5 * (p.kappa_t[1:] + p.kappa_t[:-1])  # per s-cell
    nc = 0.5 * (n[1:] + n[:-1])
    w_c = 1 - kap_c[:, None] * nc[None, :]
    # shoelace area of each quadrilateral (corners in order)
    q = [X[:-1, :-1], X[1:, :-1], X[1:, 1:], X[:-1, 1:]]
    area2 = 0.5 * np.abs(sum(q[j][..., 0] * q[(j + 1) % 4][..., 1]
                             - q[(j + 1) % 4][..., 0] * q[j][..., 1] for j in range(4)))
    volume = area2 * w_c
    C = 0.25 * (q[0] + q[1] + q[2] + q[3])  # cell centres (nk, ni, 2)
    ids = np.arange(nk * ni).reshape(nk, ni)
    # s-faces k = 0..nk: fluxes and areas per n-cell
    F_s = _poly_flux(a[:, None], b[:, None], p.kappa_t[:, None], n[None, :-1], n[None, 1:])
    seg_s = np.linalg.norm(X[:, 1:] - X[:, :-1], axis=-1)
    A_s = seg_s * (1 - p.kappa_t[:, None] * nc[None, :])
    # n-faces i = 0..ni per s-cell: continuity outward from the wall
    F_n = np.zeros((nk, ni + 1))
    F_n[:, 1:] = np.cumsum(F_s[:-1] - F_s[1:], axis=1)
    seg_n = np.linalg.norm(X[1:, :] - X[:-1, :], axis=-1)  # (nk, ni+1)
    A_n = seg_n * (1 - kap_c[:, None] * n[None, :])
    # interior faces: along n (axis 0), then along s (axis 2)
    P_n, N_n = ids[:, :-1].ravel(), ids[:, 1:].ravel()
    g_n = (A_n[:, 1:-1] / np.linalg.norm(C[:, 1:] - C[:, :-1], axis=-1)).ravel()
    P_s, N_s = ids[:-1, :].ravel(), ids[1:, :].ravel()
    g_s = (A_s[1:-1] / np.linalg.norm(C[1:] - C[:-1], axis=-1)).ravel()
    i_n = np.tile(np.arange(ni - 1), nk)
    k_s = np.repeat(np.arange(nk - 1), ni)
    UU_n = np.where(i_n >= 1, P_n - 1, -1)
    DD_n = np.where(i_n + 2 <= ni - 1, N_n + 1, -1)
    UU_s = np.where(k_s >= 1, P_s - ni, -1)
    DD_s = np.where(k_s + 2 <= nk - 1, N_s + ni, -1)
    # boundary: inlet (k = 0 face), outer (i = ni face), outlet (k = nk face)
    d_in = np.linalg.norm(C[0] - 0.5 * (X[0, 1:] + X[0, :-1]), axis=-1)
    d_out = np.linalg.norm(C[:, -1] - 0.5 * (X[1:, -1] + X[:-1, -1]), axis=-1)
    F_outer = F_n[:, -1]  # > 0: out of the strip into the core
    inflow = np.maximum(-F_outer, 0.0)
    leaves = F_outer > 0
    dir_cell = np.concatenate([ids[0], ids[:, -1]])
    dir_g = np.concatenate([A_s[0] / d_in, A_n[:, -1] / d_out])
    dir_F = np.concatenate([F_s[0], np.zeros(nk)])
    dir_w = np.concatenate([np.ones(ni), c_out_rel])
    out_cell = np.concatenate([ids[-1], ids[leaves, -1]])
    out_F = np.concatenate([F_s[-1], F_outer[leaves]])
    empty_i, empty_f = np.zeros(0, np.int64), np.zeros(0)
    mesh = OxygenMesh(
        cell_index=ids.ravel(), volume=volume.ravel(),
        P=np.concatenate([P_n, P_s]), N=np.concatenate([N_n, N_s]),
        axis=np.concatenate([np.zeros(len(P_n), np.int8), np.full(len(P_s), 2, np.int8)]),
        g=np.concatenate([g_n, g_s]),
        F=np.concatenate([F_n[:, 1:-1].ravel(), F_s[1:-1].ravel()]),
        robot_cell=empty_i, robot_g=empty_f, robot_id=empty_i, robot_c=empty_f,
        dir_cell=dir_cell, dir_g=dir_g, dir_F=dir_F, dir_w=dir_w,
        out_cell=out_cell, out_F=out_F, robot_dir=empty_i,
        dir_dir=np.concatenate([np.full(ni, -3), np.full(nk, 1)]),
        UU_P=np.concatenate([UU_n, UU_s]), DD_N=np.concatenate([DD_n, DD_s]),
        inlet_face=np.concatenate([np.zeros(len(P_n), bool), k_s == 0]),
        component=np.zeros(nk * ni, np.int64), shape=(nk, ni))
    return mesh, {"inflow": inflow, "centres": C, "w_c": w_c, "nc": nc}
