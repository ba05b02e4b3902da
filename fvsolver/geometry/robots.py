"""Robot placement in a straight tube along z, and the checks every placement must pass."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..errors import CaseError, GeometryError
from .shapes import Sphere

#: Minimum number of voxels per robot radius for the absorbing surface to be resolved.
MIN_VOXELS_PER_RADIUS = 4.0


@dataclass(frozen=True)
class Robot:
    """A resolved body with a Dirichlet surface: an absorbing robot (``value`` 0, a sphere)
    or, in the cell_robot kind, a red cell held at ``value`` 1.  ``shape`` is its signed
    distance (None: the sphere of ``radius`` at ``center``; otherwise ``radius`` is the
    radius of a sphere about ``center`` that holds it, for the placement checks)."""

    index: int
    center: tuple[float, float, float]
    radius: float
    value: float = 0.0  # surface concentration, relative to oxygen.inlet
    shape: object = None
    patches: tuple = ()  # unit vectors of absorbing caps (none: the whole surface absorbs)
    patch_cos: float = -1.0  # cos of each cap's angular radius

    def phi(self, x, y, z):
        """Signed distance (< 0 inside)."""
        if self.shape is None:
            return Sphere(self.center, self.radius)(x, y, z)
        return self.shape(x, y, z)

    def absorbs(self, points: np.ndarray) -> np.ndarray:
        """Whether each surface point (n, 3) lies on an absorbing patch: within the cap's
        angle of a patch centre, seen from the robot's centre (all True without patches)."""
        if not self.patches:
            return np.ones(len(points), bool)
        d = points - np.asarray(self.center)
        d /= np.linalg.norm(d, axis=1)[:, None]
        return (d @ np.asarray(self.patches).T).max(axis=1) >= self.patch_cos


def patch_directions(n: int) -> np.ndarray:
    """n quasi-uniform unit vectors (the Fibonacci sphere: z_i = 1 - (2 i + 1) / n, azimuth
    i x the golden angle)."""
    i = np.arange(n)
    z = 1 - (2 * i + 1) / n
    phi = i * np.pi * (3 - np.sqrt(5))
    r = np.sqrt(1 - z * z)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def with_values(robots: tuple, values: tuple, patches: int) -> tuple:
    """The robots with their surfaces held at ``values`` (robots.values, relative to
    oxygen.inlet: 0 absorbs, more is a source), one per robot; refused with patches (a
    patched robot absorbs on its caps)."""
    if len(values) != len(robots):
        raise CaseError("robots.values", f"{len(values)} values for {len(robots)} robots: "
                        "give one per robot")
    if patches:
        raise CaseError("robots.values", "a robot with patches absorbs on them: give "
                        "sources without robots.patches")
    return tuple(replace(rb, value=float(v)) for rb, v in zip(robots, values))


def with_patches(robots: tuple, count: int, fraction: float, spacing: float) -> tuple:
    """The absorbing robots (value 0) with ``count`` caps covering ``fraction`` of the
    surface: each cap's share is fraction / count, so 1 - cos(alpha) = 2 fraction / count.
    Refused when caps would overlap (alpha above half the least angle between centres) or
    a cap's radius a sin(alpha) is under one voxel."""
    if count == 0:
        return robots
    cos_a = 1 - 2 * fraction / count
    alpha = float(np.arccos(cos_a))
    dirs = patch_directions(count)
    if count > 1:
        g = np.clip(dirs @ dirs.T, -1, 1)
        np.fill_diagonal(g, -1)
        least = float(np.arccos(g.max()))
        if 2 * alpha > least:
            raise GeometryError("robots.patch_fraction", f"{count} patches covering "
                                f"{fraction:g} of the surface overlap (each {np.degrees(alpha):.3g}"
                                f" deg across half, {np.degrees(least):.3g} deg apart)")
    out = []
    for rb in robots:
        if rb.value == 0.0:
            if rb.radius * np.sin(alpha) < spacing:
                raise GeometryError("robots.patches", f"a patch of radius "
                                    f"{rb.radius * np.sin(alpha):.3g} m is under one voxel "
                                    f"({spacing:.3g} m): fewer patches or a finer grid")
            rb = replace(rb, patches=tuple(map(tuple, dirs)), patch_cos=float(cos_a))
        out.append(rb)
    return tuple(out)


def axial_positions(count: int, length: float, layout: str, spacing: float,
                    first_gap: float, gaps: tuple = ()) -> np.ndarray:
    """Axial centres z_k of the robot group, centred in a tube of ``length``.

    uniform:   z_k = L/2 + (k - (n-1)/2) s
    quadratic: gaps g_m = g_0 + m delta (m = 0..n-2) growing linearly with the same span
               (n-1) s as uniform, so delta = 2 ((n-1) s - (n-1) g_0) / ((n-1)(n-2)).
               For the paper's 5 robots (s = 5.5 um, g_0 = 2.5 um): gaps 2.5, 4.5, 6.5, 8.5 um.
    gaps:      the given centre-to-centre gaps g_0..g_{n-2} (span sum g), centred the same way.
    """
    if count == 0:
        return np.zeros(0)
    if layout == "gaps":
        offsets = np.concatenate([[0.0], np.cumsum(gaps)])
        return 0.5 * length - 0.5 * offsets[-1] + offsets
    span = (count - 1) * spacing
    if layout == "uniform" or count == 1:
        offsets = np.arange(count) * spacing
    elif layout == "quadratic":
        if count == 2:
            gaps = np.array([span])
        else:
            delta = 2.0 * (span - (count - 1) * first_gap) / ((count - 1) * (count - 2))
            gaps = first_gap + delta * np.arange(count - 1)
            if gaps.min() <= 0:
                raise GeometryError("robots.first_gap", f"{first_gap} makes a gap <= 0 for the "
                                    f"span {span} of {count} robots")
        offsets = np.concatenate([[0.0], np.cumsum(gaps)])
    else:
        raise GeometryError("robots.layout", f"unsupported for this geometry: {layout!r}")
    return 0.5 * length - 0.5 * span + offsets


def explicit_robots(robots_cfg) -> tuple[Robot, ...]:
    """The robots at the centres ``robots.centers`` (layout "explicit")."""
    return tuple(Robot(i, tuple(c), robots_cfg.radius) for i, c in enumerate(robots_cfg.centers))


def tube_robots(robots_cfg, tube_radius: float, length: float) -> tuple[Robot, ...]:
    """Robots against the wall of a tube of radius R on the z axis, z in [0, length].

    Robot k sits at azimuth k*theta, its centre at radius R - a - standoff (touching the wall
    from inside when standoff = 0).
    """
    r = robots_cfg
    if r.count == 0:
        return ()
    if r.layout == "explicit":
        return explicit_robots(r)
    rc = tube_radius - r.radius - r.standoff
    if rc < 0:
        raise GeometryError("robots.radius", f"a robot of radius {r.radius:g} m with standoff "
                            f"{r.standoff:g} m does not fit in a vessel of radius "
                            f"{tube_radius:g} m")
    zs = axial_positions(r.count, length, r.layout, r.spacing, r.first_gap, r.gaps)
    extent = float(zs[-1] - zs[0]) + 2 * r.radius
    if extent > length * (1 + 1e-9):
        key = "robots.gaps" if r.layout == "gaps" else "robots.count"
        how = "the gaps" if r.layout == "gaps" else f"robots.spacing {r.spacing:g} m"
        raise GeometryError(key, f"{r.count} robots spread over {extent:.3g} m (by {how}), "
                            f"more than the vessel's length {length:.3g} m")
    phis = np.deg2rad(r.theta_deg) * np.arange(r.count)
    return tuple(Robot(k, (float(rc * np.cos(p)), float(rc * np.sin(p)), float(z)), r.radius)
                 for k, (p, z) in enumerate(zip(phis, zs)))


def check_robots(robots: tuple[Robot, ...], lumen, lo, hi, spacing) -> None:
    """Refuse robots outside the vessel or the grid, overlapping robots, too coarse a grid."""
    if not robots:
        return
    tol = 1e-9
    a = robots[0].radius
    for rb in robots:
        c = np.asarray(rb.center)
        if np.any(c - rb.radius < np.asarray(lo) - tol * a) or np.any(
                c + rb.radius > np.asarray(hi) + tol * a):
            raise GeometryError("robots", f"robot {rb.index} at {c.tolist()} sticks out of the "
                                f"computational box")
        phi = float(lumen(c[0], c[1], c[2]))
        if phi > -rb.radius * (1 - tol):
            raise GeometryError("robots", f"robot {rb.index} at {c.tolist()} is not inside the "
                                f"vessel (centre {-phi:g} m from the wall, radius {rb.radius:g} m)")
    centers = np.array([rb.center for rb in robots])
    radii = np.array([rb.radius for rb in robots])
    for i in range(len(robots)):
        d = np.linalg.norm(centers[i + 1:] - centers[i], axis=1)
        bad = np.nonzero(d < (radii[i + 1:] + radii[i]) * (1 - tol))[0]
        if bad.size:
            j = i + 1 + int(bad[0])
            raise GeometryError("robots", f"robots {i} and {j} overlap (centres {d[bad[0]]:g} m "
                                f"apart, radii sum {radii[i] + radii[j]:g} m)")
    hmax = max(spacing)
    if a / hmax < MIN_VOXELS_PER_RADIUS * (1 - 1e-9):
        raise GeometryError("grid.spacing", f"{hmax:g} m resolves the robot radius {a:g} m with "
                            f"{a / hmax:.2f} voxels; use spacing <= {a / MIN_VOXELS_PER_RADIUS:g}"
                            f" m ({MIN_VOXELS_PER_RADIUS:g} voxels per radius)")
