"""The wall line of a vein on its plane y = 0, and values of the 3-D solution on that plane
(:mod:`fvsolver.walllayer`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import RegularGridInterpolator

from ..errors import CaseError

BISECTION_STEPS = 60
ZCHUNK = 256  # heights per lattice of wall_points


@dataclass(frozen=True)
class WallPath:
    """The wall line on the plane y = 0 at the strip's s-faces: arc length ``s`` [m] from
    the inlet plane, wall points ``x`` (m, 2) as (x, z), inward unit normals ``nu`` (m, 2),
    unit tangents ``t`` (downstream) and the lumen's curvature across the plane
    ``kappa_t`` [1/m]."""

    s: np.ndarray
    x: np.ndarray
    nu: np.ndarray
    t: np.ndarray
    kappa_t: np.ndarray


def _plane_phi(geometry, x, z):
    return geometry.lumen(x, np.zeros_like(x), z)


def wall_points(geometry, z: np.ndarray) -> np.ndarray:
    """x of the wall on the plane y = 0 at heights ``z``: the outermost root of the lumen's
    signed distance on the wall line's side, bracketed on a lattice of one voxel edge and
    bisected to rounding.  Heights go ZCHUNK at a time: the lattice of a 25 um Y-vein at
    every height at once held 1.1 GB (a quarter-voxel lattice, measured)."""
    side = geometry.wall_line.side
    grid = geometry.grid
    h = grid.spacing[0]
    xs = np.arange(grid.origin[0] - h, grid.upper[0] + 1.5 * h, h)
    if side < 0:
        xs = xs[::-1]
    out = np.empty(len(z))
    for start in range(0, len(z), ZCHUNK):
        zc = z[start:start + ZCHUNK]
        inside = _plane_phi(geometry, np.broadcast_to(xs, (len(zc), len(xs))),
                            np.broadcast_to(zc[:, None], (len(zc), len(xs)))) < 0
        if not inside.any(axis=1).all():
            raise CaseError("wall_layer", "the wall line leaves the vessel on the plane "
                            "y = 0")
        last = inside.shape[1] - 1 - np.argmax(inside[:, ::-1], axis=1)  # outermost inside
        a, b = xs[last], xs[np.minimum(last + 1, len(xs) - 1)]
        for _ in range(BISECTION_STEPS):
            m = 0.5 * (a + b)
            inn = _plane_phi(geometry, m, zc) < 0
            a, b = np.where(inn, m, a), np.where(inn, b, m)
        out[start:start + ZCHUNK] = 0.5 * (a + b)
    return out


def _smoothed(v: np.ndarray, width: int) -> np.ndarray:
    """Moving average over ``width`` samples (odd), the ends padded with their values."""
    if width <= 1:
        return v
    pad = width // 2
    vp = np.concatenate([np.full(pad, v[0]), v, np.full(pad, v[-1])])
    return np.convolve(vp, np.ones(width) / width, mode="valid")


def wall_path(geometry, ds: float, smooth: float) -> WallPath:
    """The :class:`WallPath` at arc-length steps of about ``ds``, its normals' angle averaged
    over ``smooth`` [m] of arc."""
    grid = geometry.grid
    z0, z1 = grid.origin[2], grid.upper[2]
    zf = np.linspace(z0, z1, max(8, int(math.ceil((z1 - z0) / (0.125 * ds)))) + 1)
    xf = wall_points(geometry, zf)
    pts = np.column_stack([xf, zf])
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    m = max(2, int(round(arc[-1] / ds)))
    s = np.linspace(0.0, arc[-1], m + 1)
    # the tangent's angle on the fine polyline, averaged over the smoothing window, then
    # taken at the strip's s-faces
    seg = np.diff(pts, axis=0)
    ang = np.unwrap(np.arctan2(seg[:, 0], seg[:, 1]))
    mid = 0.5 * (arc[1:] + arc[:-1])
    width = 2 * int(smooth / (2 * np.mean(np.diff(arc)))) + 1
    ang = np.interp(s, mid, _smoothed(ang, width))
    t = np.column_stack([np.sin(ang), np.cos(ang)])
    side = geometry.wall_line.side
    nu = side * np.column_stack([-t[:, 1], t[:, 0]])
    x = np.column_stack([np.interp(s, arc, xf), np.interp(s, arc, zf)])
    eps = 1e-2 * min(ds, smooth)
    p0 = geometry.lumen(x[:, 0], np.zeros(len(s)), x[:, 1])
    p1 = geometry.lumen(x[:, 0], np.full(len(s), eps), x[:, 1])
    kappa = np.clip(2 * (p1 - p0) / eps ** 2, 0.0, None)
    w_s = 2 * int(smooth / (2 * (s[1] - s[0]))) + 1
    return WallPath(s, x, nu, t, _smoothed(kappa, min(w_s, 2 * (len(s) // 2) - 1)))


def plane_rows(geometry) -> list[tuple[int, float]]:
    """The grid rows j (with weights) whose linear combination is the plane y = 0: the
    mirror row of a half domain (its value at y = 0 equals the row's to O(dy^2) by the
    symmetry), else the two rows about y = 0 (one, when a row's centres lie on it)."""
    if geometry.mirror_y:
        return [(0, 1.0)]
    yc = geometry.grid.centers(1)
    j = int(np.clip(np.searchsorted(yc, 0.0) - 1, 0, len(yc) - 2))
    wy = (0.0 - yc[j]) / (yc[j + 1] - yc[j])
    return [(r, w) for r, w in ((j, 1.0 - wy), (j + 1, wy)) if w > 0]


@dataclass(frozen=True)
class PlaneData:
    """What the wall layer reads of a 3-D solve: on each grid row of the plane y = 0
    (:func:`plane_rows`; weight ``weights``, centre height ``y``) the concentration ``c``
    (r, nx, nz), the fluid mask ``fluid`` and the Stokes face velocities ``ux`` (r, nx+1,
    nz) and ``uz`` (r, nx, nz+1).  Built from the box arrays (:func:`plane_data`) or, on
    the PETSc backend, summed over the ranks' own x-layers."""

    weights: tuple
    y: tuple
    c: np.ndarray
    fluid: np.ndarray
    ux: np.ndarray
    uz: np.ndarray


def plane_data(geometry, flow, c3d: np.ndarray) -> PlaneData:
    """The :class:`PlaneData` of a serial solve: rows of the box arrays."""
    rows = plane_rows(geometry)
    js = [j for j, _ in rows]
    fluid = geometry.fluid_mask()
    return PlaneData(tuple(w for _, w in rows), tuple(geometry.grid.centers(1)[js]),
                     c3d[:, js, :].transpose(1, 0, 2), fluid[:, js, :].transpose(1, 0, 2),
                     flow.velocity_faces[0][:, js, :].transpose(1, 0, 2),
                     flow.velocity_faces[2][:, js, :].transpose(1, 0, 2))


def plane_interpolator(geometry, data: PlaneData):
    """f(points (k, 2) of (x, z)) bilinear in the plane y = 0 of the concentration of
    ``data``, NaN where the stencil holds a cell outside the fluid."""
    grid = geometry.grid
    plane = np.tensordot(np.asarray(data.weights), data.c, axes=1)
    ok = np.logical_and.reduce(data.fluid, axis=0)
    xc, zc = grid.centers(0), grid.centers(2)
    f = RegularGridInterpolator((xc, zc), np.where(ok, plane, 0.0), bounds_error=False,
                                fill_value=None)
    g = RegularGridInterpolator((xc, zc), ok.astype(float), bounds_error=False,
                                fill_value=0.0)

    def at(p):
        p = np.column_stack([np.clip(p[:, 0], xc[0], xc[-1]), np.clip(p[:, 1], zc[0], zc[-1])])
        return np.where(g(p) > 1 - 1e-9, f(p), np.nan)

    return at
