"""The placement variables of ``fvsolver optimize``: the optimiser's vector x <-> case keys.

Each ``[optimize.variables]`` key is one component of x, set to the case key as it is,
except ``robots.gaps``: count - 1 weights w in [0, 1] that give the axial centre gaps

    g_i = clip(low + t w_i, low, high),   t >= 0 such that sum g_i = S,

S the base case's span (sum g is continuous and non-decreasing in t: bisection to the last
bit of t; equal weights give equal gaps; a layout inside the bounds is reproduced by
w = (g - low) / (high - low)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .case import Case
from .geometry import axial_positions

GAPS = "robots.gaps"


def gaps_from_weights(w: np.ndarray, low: float, high: float, span: float) -> np.ndarray:
    """The gaps g = clip(low + t w, low, high) with sum g = span (module docstring)."""
    w = np.asarray(w, float)
    n = len(w)
    if np.ptp(w) == 0.0:
        return np.full(n, span / n)

    def total(t):
        return np.clip(low + t * w, low, high).sum()

    lo, hi = 0.0, (high - low) / max(w[w > 0].min(), 1e-300)
    while total(hi) < span:  # only when some w = 0 and the others saturate: widen
        w = np.maximum(w, 1e-12)
        hi = (high - low) / w.min()
    for _ in range(2000):  # to the last bit of t
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        lo, hi = (mid, hi) if total(mid) < span else (lo, mid)
    g = np.clip(low + hi * w, low, high)
    free = (g > low) & (g < high)  # the last rounding goes to the gaps off their bounds
    if free.any():
        g[free] += (span - g.sum()) / free.sum()
    return g


@dataclass(frozen=True)
class Space:
    """The optimisation variables of a case: names, DE bounds, and the map to overrides."""

    keys: tuple  # dotted keys; GAPS stands for count - 1 weights
    bounds: tuple  # per key (low, high) [the key's unit]
    n_gaps: int
    span: float

    @classmethod
    def of(cls, opt, base: Case) -> "Space":
        """The variables of the [optimize] table ``opt`` around the case ``base``."""
        keys = tuple(k for k, _, _ in opt.variables)
        bounds = tuple((lo, hi) for _, lo, hi in opt.variables)
        r = base.robots
        n_gaps = max(r.count - 1, 0) if GAPS in keys else 0
        span = sum(r.gaps) if r.layout == "gaps" else (r.count - 1) * r.spacing
        return cls(keys, bounds, n_gaps, span)

    @property
    def de_bounds(self) -> list[tuple[float, float]]:
        out = []
        for k, b in zip(self.keys, self.bounds):
            out += [(0.0, 1.0)] * self.n_gaps if k == GAPS else [b]
        return out

    def point(self, case: Case) -> np.ndarray | None:
        """The candidate x that gives ``case``'s placement, or None when it lies outside the
        bounds (gap weights w = (g - low) / (high - low) reproduce the gaps g)."""
        x = []
        for k, (lo, hi) in zip(self.keys, self.bounds):
            if k == GAPS:
                r = case.robots
                zs = axial_positions(r.count, 0.0, r.layout, r.spacing, r.first_gap, r.gaps)
                g = np.diff(zs)
                tol = 1e-9 * self.span  # rounding of the layouts' own arithmetic
                if abs(g.sum() - self.span) > tol or g.min() < lo - tol or g.max() > hi + tol:
                    return None
                x += list(np.clip((g - lo) / (hi - lo), 0.0, 1.0))
            else:
                v = case.to_dict()[k.split(".")[0]][k.split(".", 1)[1]]
                if not lo <= v <= hi:
                    return None
                x.append(float(v))
        return np.array(x)

    def overrides(self, x) -> dict:
        """Dotted key -> value of the candidate x (plain floats, so the case hash is exact)."""
        out, i = {}, 0
        for k, (lo, hi) in zip(self.keys, self.bounds):
            if k == GAPS:
                g = gaps_from_weights(x[i:i + self.n_gaps], lo, hi, self.span)
                out["robots.layout"] = "gaps"
                out[GAPS] = [float(v) for v in g]
                i += self.n_gaps
            else:
                out[k] = float(np.clip(x[i], lo, hi))
                i += 1
        return out
