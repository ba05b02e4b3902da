"""The wall layer's strip: its lattice, its flow fitted to the 3-D velocity, and its faces
as an :class:`~fvsolver.oxygen.mesh.OxygenMesh` (:mod:`fvsolver.walllayer`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..errors import CaseError
from ..grid import radial_faces
from ..oxygen.mesh import OxygenMesh
from .path import PlaneData, WallPath, wall_path

FIT_FROM = 0.5  # the velocity fit's faces from this many voxel edges off the wall ...
FIT_TO = 5.0  # ... to this many, or to the strip's depth + one voxel edge if that is more
FIT_WINDOW = 2.0  # ... counted at every wall point within this many voxel edges along s


def fit_range(h: float, depth: float, radius: float) -> tuple[float, float]:
    """(nearest, farthest) distance from the wall of the velocity fit's faces: FIT_FROM to
    max(FIT_TO voxel edges, depth + h), at most half the smallest ``radius``."""
    return FIT_FROM * h, min(max(FIT_TO * h, depth + h), 0.5 * radius)


def velocity_fit(geometry, plane: PlaneData, path: WallPath, depth: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(a, b) per s-face of u_t = a n + b n^2 (module docstring) by least squares on the
    Stokes face velocities themselves, in the strip's own coordinates:

        u_f = (t_k . e_f)(a_k n_f + b_k n_f^2),   n_f = R - sqrt((R - d_f)^2 + y_f^2),
        d_f = (x_f - x_w(s_k)) . nu_k,  R = 1 / kappa_t(s_k)  (the face's distance from the
        wall: d_f in the plane, exact for a tube when the row lies y_f off the plane),

    for the faces f (normal e_f = x or z) of the plane's grid rows whose centres lie between
    the fit range's distances from the wall, each at the wall point k whose normal passes
    nearest to it (the strip's lattice, so also where the normals fan out at the junction's
    kink), the normal equations of the faces within FIT_WINDOW voxel edges along s summed.
    A tube's Poiseuille profile is this quadratic exactly.  Interpolated velocities bias
    the fit at first order, as its samples sit a fixed number of voxels from the wall
    (bilinear error h^2 u'' / 8 over n ~ h), measured on the Y-vein's inclined branch with
    cell-centred values: a wall shear 2.8 %, 1.6 %, 0.8 % low at 100, 50, 25 um; with the
    faces 8.506 and 8.511 /s at 100 and 50 um where the flow is developed.  Wall points
    without samples take their neighbours' fit."""
    g = geometry.grid
    h = max(g.spacing)
    lo, hi = fit_range(h, depth, 1.0 / path.kappa_t.max())
    m = len(path.s)
    levels = np.arange(0.0, hi + 0.5 * h, 0.25 * h)
    lattice = (path.x[:, None, :] + levels[None, :, None] * path.nu[:, None, :]).reshape(-1, 2)
    tree = cKDTree(lattice)
    reach = max(h, path.s[1] - path.s[0])  # the lattice's largest spacing
    sums = np.zeros((m, 5))  # w^2 n^2, w^2 n^3, w^2 n^4, w u n, w u n^2 per wall point
    for r, y in enumerate(plane.y):
        for b in (0, 2):
            uf = (plane.ux if b == 0 else plane.uz)[r]
            xs = g.origin[0] + g.spacing[0] * np.arange(uf.shape[0]) if b == 0 \
                else g.centers(0)
            zs = g.origin[2] + g.spacing[2] * np.arange(uf.shape[1]) if b == 2 \
                else g.centers(2)
            X, Z = np.meshgrid(xs, zs, indexing="ij")
            dist = -geometry.lumen(X, np.full_like(X, y), Z)
            sel = (dist >= lo) & (dist <= hi)
            p = np.column_stack([X[sel], Z[sel]])
            gap, near = tree.query(p)
            k = near // len(levels)
            nn = np.einsum("ij,ij->i", p - path.x[k], path.nu[k])
            # faces on the strip's lattice only (not another wall's, nearest to it from afar)
            on = (gap <= reach) & (nn >= lo) & (nn <= hi)
            k, nn, w, u = k[on], nn[on], path.t[k[on], b // 2], uf[sel][on]
            # the row lies y off the plane: its distance from the wall, across which the
            # profile varies, is R - sqrt((R - n)^2 + y^2) with R = 1 / kappa_t (a tube's)
            R_t = 1.0 / path.kappa_t[k]
            nn = R_t - np.sqrt((R_t - nn) ** 2 + y * y)
            for col, v in enumerate((w * w * nn ** 2, w * w * nn ** 3, w * w * nn ** 4,
                                     w * u * nn, w * u * nn ** 2)):
                sums[:, col] += np.bincount(k, v, m)
    half = max(1, int(np.ceil(FIT_WINDOW * h / (path.s[1] - path.s[0]))))
    cum = np.vstack([np.zeros((1, 5)), np.cumsum(sums, axis=0)])
    idx = np.arange(m)
    W = cum[np.minimum(idx + half + 1, m)] - cum[np.maximum(idx - half, 0)]
    det = W[:, 0] * W[:, 2] - W[:, 1] ** 2
    have = det > 1e-9 * np.maximum(W[:, 0] * W[:, 2], 1e-300)
    if not have.any():
        raise CaseError("wall_layer.depth", f"no Stokes faces between {lo:g} and {hi:g} m "
                        "from the wall: the vessel is too narrow for its grid")
    det = np.where(have, det, 1.0)
    a = (W[:, 3] * W[:, 2] - W[:, 4] * W[:, 1]) / det
    b = (W[:, 0] * W[:, 4] - W[:, 1] * W[:, 3]) / det
    return np.interp(idx, idx[have], a[have]), np.interp(idx, idx[have], b[have])


@dataclass(frozen=True)
class StripGrid:
    """The strip's lattice: s-faces ``path``, n-faces ``n`` (0 = wall ... depth)."""

    path: WallPath
    n: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.path.s) - 1, len(self.n) - 1

    @property
    def centres(self) -> np.ndarray:
        """The cells' mid-depths n_i."""
        return 0.5 * (self.n[1:] + self.n[:-1])


def strip_grid(geometry, depth: float, wall_spacing: float, grading: float, ds: float
               ) -> StripGrid:
    n = depth - radial_faces(depth, wall_spacing, grading, depth)[::-1]
    return StripGrid(wall_path(geometry, ds, depth), n)


def _poly_flux(a, b, kappa, n0, n1):
    """integral over n0..n1 of (a n + b n^2)(1 - kappa n) dn."""
    def prim(n):
        return a * n ** 2 / 2 + (b - a * kappa) * n ** 3 / 3 - b * kappa * n ** 4 / 4
    return prim(n1) - prim(n0)


def strip_mesh(sg: StripGrid, a, b, c_out_rel: np.ndarray) -> OxygenMesh:
    """The strip as an OxygenMesh (cell k ni + i, k along s, i from the wall), and the outer
    faces' convective exchange (module docstring).  ``c_out_rel``: c_out / c_in per s-cell.
    The outer faces are Dirichlet faces at c_out whose inflow (dir_F) carries F(c_out); where
    the strip's flow leaves through them they are also outlet faces."""
    p = sg.path
    nk, ni = sg.shape
    n = sg.n
    X = p.x[:, None, :] + n[None, :, None] * p.nu[:, None, :]  # corners (nk+1, ni+1, 2)
    kap_c = 0.5 * (p.kappa_t[1:] + p.kappa_t[:-1])  # per s-cell
    nc = sg.centres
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
    dir_F = np.concatenate([F_s[0], inflow])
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
    return mesh
