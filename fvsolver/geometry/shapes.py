"""Signed-distance shapes.

Every shape is a callable ``phi(x, y, z)`` on broadcastable arrays with ``phi < 0`` inside,
``phi = 0`` on the surface and ``phi > 0`` outside.  Tubes, spheres and capsules return the
exact Euclidean signed distance; unions (``min``) and differences (``max(a, -b)``) keep the
exact zero level set, which is all the sub-voxel boundary location needs (it finds where
``phi`` changes sign along a grid line), and are a lower bound of the distance elsewhere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _line_distance(x, y, z, a, d, *, clamp: bool):
    """Distance from (x, y, z) to the line a + t d (all t), or to the segment t in [0, 1]."""
    a = np.asarray(a, float)
    d = np.asarray(d, float)
    rx, ry, rz = x - a[0], y - a[1], z - a[2]
    t = (rx * d[0] + ry * d[1] + rz * d[2]) / d.dot(d)
    if clamp:
        t = np.clip(t, 0.0, 1.0)
    ox, oy, oz = rx - t * d[0], ry - t * d[1], rz - t * d[2]
    return np.sqrt(ox * ox + oy * oy + oz * oz)


@dataclass(frozen=True)
class Tube:
    """Infinite circular cylinder through ``point`` along unit vector ``direction``."""

    point: tuple[float, float, float]
    direction: tuple[float, float, float]
    radius: float

    def __call__(self, x, y, z):
        return _line_distance(x, y, z, self.point, self.direction, clamp=False) - self.radius


@dataclass(frozen=True)
class Capsule:
    """All points within ``radius`` of the segment ``a``-``b`` (a tube with round ends)."""

    a: tuple[float, float, float]
    b: tuple[float, float, float]
    radius: float

    def __call__(self, x, y, z):
        ab = np.asarray(self.b, float) - np.asarray(self.a, float)
        return _line_distance(x, y, z, self.a, ab, clamp=True) - self.radius


@dataclass(frozen=True)
class Sphere:
    center: tuple[float, float, float]
    radius: float

    def __call__(self, x, y, z):
        c = self.center
        return np.sqrt((x - c[0]) ** 2 + (y - c[1]) ** 2 + (z - c[2]) ** 2) - self.radius


@dataclass(frozen=True)
class Box:
    """Axis-aligned box [lo, hi] (exact signed distance)."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    def __call__(self, x, y, z):
        q = []
        for v, lo, hi in zip((x, y, z), self.lo, self.hi):
            c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
            q.append(np.abs(v - c) - h)
        outside = np.sqrt(sum(np.maximum(qi, 0.0) ** 2 for qi in q))
        inside = np.minimum(np.maximum(np.maximum(q[0], q[1]), q[2]), 0.0)
        return outside + inside


@dataclass(frozen=True)
class Union:
    parts: tuple

    def __call__(self, x, y, z):
        out = self.parts[0](x, y, z)
        for p in self.parts[1:]:
            out = np.minimum(out, p(x, y, z))
        return out


@dataclass(frozen=True)
class Difference:
    """``keep`` minus ``cut``: phi = max(phi_keep, -phi_cut)."""

    keep: object
    cut: object

    def __call__(self, x, y, z):
        return np.maximum(self.keep(x, y, z), -self.cut(x, y, z))


@dataclass(frozen=True)
class Everything:
    """The whole space (phi = -inf): the lumen of a box filled with fluid."""

    def __call__(self, x, y, z):
        return np.full(np.broadcast(x, y, z).shape, -np.inf)


def crossing_fraction(phi, p, q, tol: float = 1e-12, bisections: int = 8) -> np.ndarray:
    """Where the surface ``phi = 0`` cuts the segments p -> q, as a fraction t in (0, 1].

    ``p`` and ``q`` are ``(n, 3)`` arrays with ``phi(p) < 0 <= phi(q)``.  Every step keeps a
    bracket [lo, hi] of t with phi < 0 at lo and phi >= 0 at hi, so the root returned is a
    sign change of phi (robust for unions and differences, whose values are not distances
    away from the surface); the result is hi once hi - lo <= ``tol``.

    1. ``bisections`` halvings: each bracket is 2^-8 of its segment, within which a smooth
       wall is flat to ~1e-6 of the segment (curvature radii >= 4 voxels).
    2. Secant steps with guards: the bracket's secant root t = hi - f_hi (hi - lo) /
       (f_hi - f_lo) has an error ~ (bracket width)^2 / (8 R) there, so phi is evaluated at
       t -+ 0.45 tol; when the signs differ the bracket is those two points (done), otherwise
       both points tighten it and the next secant step starts from there.  Two steps close
       almost every bracket (measured on the capillary's cuts: 14 evaluations of phi per
       segment in all, against 40 halvings of plain bisection; the same t to 1e-12).
    3. A bracket still open after ``SECANT_STEPS`` (a kink of a union inside it) is bisected
       to the end.
    """
    p, q = np.asarray(p, float), np.asarray(q, float)
    d = q - p
    n = len(p)

    def f(t, rows=slice(None)):
        x = p[rows] + t[:, None] * d[rows]
        return phi(x[:, 0], x[:, 1], x[:, 2])

    lo, hi = np.zeros(n), np.ones(n)
    for _ in range(bisections):
        mid = 0.5 * (lo + hi)
        inside = f(mid) < 0
        lo = np.where(inside, mid, lo)
        hi = np.where(inside, hi, mid)
    f_lo, f_hi = f(lo), f(hi)
    rows = np.flatnonzero(hi - lo > tol)
    for _ in range(SECANT_STEPS):
        if not len(rows):
            return hi
        a, b, fa, fb = lo[rows], hi[rows], f_lo[rows], f_hi[rows]
        with np.errstate(divide="ignore", invalid="ignore"):  # f_hi = f_lo: the midpoint
            t = b - fb * (b - a) / (fb - fa)
        t = np.clip(np.where(np.isfinite(t), t, 0.5 * (a + b)), a + GUARD * tol, b - GUARD * tol)
        for g in (t - GUARD * tol, t + GUARD * tol):
            fg = f(g, rows)
            inside = fg < 0
            lo[rows] = a = np.where(inside, np.maximum(a, g), a)
            f_lo[rows] = fa = np.where(inside & (g >= a), fg, fa)
            hi[rows] = b = np.where(inside, b, np.minimum(b, g))
            f_hi[rows] = fb = np.where(~inside & (g <= b), fg, fb)
        rows = rows[hi[rows] - lo[rows] > tol]
    while len(rows):
        mid = 0.5 * (lo[rows] + hi[rows])
        inside = f(mid, rows) < 0
        lo[rows] = np.where(inside, mid, lo[rows])
        hi[rows] = np.where(inside, hi[rows], mid)
        rows = rows[hi[rows] - lo[rows] > tol]
    return hi


SECANT_STEPS = 4  # guarded secant steps before the brackets still open are bisected
GUARD = 0.45  # the guards sit at t -+ GUARD tol: their bracket is narrower than tol
