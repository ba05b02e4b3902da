"""The body's parallel paths solved (:mod:`.body` has the model): every stretch in flow
order from its mixed start, the paths a robot can take assembled from them, and the robots'
population statistics.

    calibrate(case, body)                the beds' tissue demand (no robots: M_b each)
    solve_body(case, body, robots, ...)  -> BodyRun: every path's c, saturation and power
                                          against time, the balance, the population
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import ConvergenceError
from .body import BALANCE_TOL, ML_O2, VEINS, Body, mix
from .limits import Limit
from .model import Scenario, _clock_ratio, blood_content, solve_scenario

CALIBRATE_STEPS = 60
CALIBRATE_TOL = 1e-10  # relative: each bed takes its demand to this


@dataclass
class PathRun:
    """One path of one scenario: samples along the robot's circuit (lung excluded)."""

    name: str
    share: float
    t: np.ndarray  # s since the lung
    c: np.ndarray
    saturation: np.ndarray
    power: np.ndarray  # W per robot (0 where the robots are idle)
    segment: list  # segment name of each sample
    merges: list  # (time, what, samples before it): where its blood mixes with others'
    energy: float  # J per robot over the circuit, the lung's part included
    time: float  # the robot's circuit time, the lung's part included

    def mean_power_in(self, bed: str) -> float:
        """A robot's mean power while in ``bed``'s own segments (its arterial approach and
        the bed proper: contiguous samples), by the trapezoidal rule."""
        mask = np.array([s.startswith((f"{bed} ", f"{bed}:")) for s in self.segment])
        t, p = self.t[mask], self.power[mask]
        span = t[-1] - t[0]
        return float(np.sum(0.5 * (p[1:] + p[:-1]) * np.diff(t)) / span) if span > 0 else 0.0

    def minimum(self, own: bool = False) -> dict:
        """Where the plasma c is lowest: its value, the segment, the time and how long
        before the next merge; ``own``: on the path's own stretch, before its blood first
        mixes with another path's."""
        stop = self.merges[0][2] if own and self.merges else self.t.size
        i = int(np.argmin(self.c[:stop]))
        t = float(self.t[i])
        nxt = next(((tm, what) for tm, what, _ in self.merges if tm >= t - 1e-12), None)
        return {"minimum_concentration": float(self.c[i]), "segment": self.segment[i],
                "time": t, "merge": None if nxt is None else nxt[1],
                "before_merge": None if nxt is None else nxt[0] - t,
                "minimum_power": float(np.min(self.power[:stop]))}


@dataclass
class BodyRun:
    robots: float
    active_in: str | None  # robots using power only in this bed (None: everywhere)
    paths: list  # PathRun
    c_arterial: float  # leaving the shared arterial side
    c_mixed_venous: float  # after the right heart mixes the veins
    c_return: float  # back at the lung
    robot_uptake: float  # molecules/s, all robots
    tissue_uptake: float  # molecules/s, all beds
    lost: float  # Q [G(c_lung) - G(c_return)]
    balance_relative_error: float
    lung_power: float  # W per robot in the lung capillary (c_lung)
    lung_time: float  # s of a circuit there
    caps: dict = field(default_factory=dict)  # bed -> the robots' power cap there [W]


def _stretch(case, segments, robots, density, c0, on=True, cap=None):
    """One stretch from plasma c0 (None: no segments, c passes through); ``cap``: the
    robots' power cap there [W] (None: none)."""
    if not segments:
        return None
    limit = None if cap is None else Limit(name="bed cap", power_cap=cap)
    return solve_scenario(case, segments, Scenario("stretch", robots, limit=limit),
                          start=(c0, density if on else 0.0), subdivide=case.loop.subdivide)


def _end(tr, c0):
    return c0 if tr is None else float(tr.c[-1])


def _with_scale(segments, scale):
    return [replace(s, tissue_scale=scale) if s.capillary else s for s in segments]


def calibrate(case, body: Body) -> dict:
    """Each bed's tissue demand scale, so that without robots it takes its M_b (secant
    iteration on the uptake against the scale, from s M_b / uptake(s): the uptake is nearly
    proportional to s while the tissue is not short of oxygen).  Beds without M_b keep the
    loop's (1)."""
    c_art = _end(_stretch(case, body.shared_arterial, 0.0, 0.0, case.loop.c_lung), 0)
    out, scales = {}, {}
    for b in body.beds:
        c_in = _bed_inflow(case, body, b, c_art, out, 0.0, 0.0)
        s = 1.0
        if b.o2_ml_min is not None:
            target = b.o2_ml_min * ML_O2 / 60  # molecules/s
            prev = None
            for _ in range(CALIBRATE_STEPS):
                tr = _stretch(case, _with_scale(body.proper[b.name], s), 0.0, 0.0, c_in)
                took = body.flow[b.name] * tr.tissue_uptake
                if took <= 0 or abs(took / target - 1) <= CALIBRATE_TOL:
                    break
                # secant on the uptake against the scale (the first step proportional)
                if prev is None or took == prev[1]:
                    nxt = s * target / took
                else:
                    nxt = s + (target - took) * (s - prev[0]) / (took - prev[1])
                prev, s = (s, took), (nxt if nxt > 0 else 0.5 * s)
            else:
                raise ConvergenceError(f"body: bed {b.name}'s tissue demand ({b.o2_ml_min:g} "
                                       "ml O2/min; its blood cannot supply it at any scale)",
                                       CALIBRATE_STEPS, abs(took / target - 1), CALIBRATE_TOL)
        scales[b.name] = s
        tr = _stretch(case, _with_scale(body.proper[b.name], s), 0.0, 0.0, c_in)
        out[b.name] = _end(tr, c_in)
    return scales


def _bed_inflow(case, body, b, c_art, out, robots, density, on=True, keep=None, cap=None):
    """The plasma c entering bed b's capillary: its arterial approach's outflow mixed with
    the beds draining into it."""
    parts = []
    if b.name in body.approach:
        tr = _stretch(case, body.approach[b.name], robots, density, c_art, on, cap)
        if keep is not None:
            keep[("approach", b.name)] = tr
        parts.append((b.arterial_fraction, _end(tr, c_art)))
    parts += [(body.flow[u.name], out[u.name]) for u in body.beds if u.drains_to == b.name]
    return mix(case, parts)


def robot_time(case, segments) -> float:
    """A robot's time through ``segments`` (its clock: blood or cells, loop.transit)."""
    return sum(s.blood_time / _clock_ratio(case, s, "circulating") for s in segments)


def path_robot_time(case, body: Body, path, bed: str | None = None) -> float:
    """A robot's time on ``path`` outside the shared circuit, or (``bed``) in that bed's
    own stretches: its arterial approach when the path starts there, and the bed proper."""
    beds = path.beds if bed is None else [b for b in path.beds if b == bed]
    first = path.beds[0] in beds
    return (robot_time(case, body.approach[path.beds[0]]) if first else 0.0) + sum(
        robot_time(case, body.proper[b]) for b in beds) + (
        robot_time(case, body.veins[path.vein]) if bed is None else 0.0)


def robot_period(case, body: Body) -> float:
    """T_r: a robot's mean circuit time, the paths weighted by their shares (lung included)."""
    cap = body.proper[body.beds[0].name][0]
    lung = body.lung_time / _clock_ratio(case, cap, "circulating")
    return robot_time(case, body.shared_arterial) + robot_time(case, body.common) + lung + \
        sum(p.share * path_robot_time(case, body, p) for p in body.paths)


def solve_body(case, body: Body, robots: float, active_in: str | None = None,
               caps: dict | None = None) -> BodyRun:
    """Every stretch for ``robots`` circulating robots (using power only in bed
    ``active_in``, if given; with their power capped in the beds of ``caps``, bed -> W),
    the paths and the balance (module docstrings)."""
    caps = caps or {}
    lp, ox = case.loop, case.oxygen
    Q = lp.blood_volume / lp.period
    density = robots / (robot_period(case, body) * Q)
    per_molecule = ox.efficiency * ox.energy_per_glucose / 6
    k1 = 4 * math.pi * ox.diffusivity * lp.robot_radius
    proper = {b: _with_scale(s, body.scales[b]) for b, s in body.proper.items()}
    keep = {}
    art = _stretch(case, body.shared_arterial, robots, density, lp.c_lung, active_in is None)
    c_art = _end(art, lp.c_lung)
    out = {}
    for b in body.beds:
        on = active_in in (None, b.name)
        cap = caps.get(b.name)
        c_in = _bed_inflow(case, body, b, c_art, out, robots, density, on, keep, cap)
        tr = _stretch(case, proper[b.name], robots, density, c_in, on, cap)
        keep[("proper", b.name)] = tr
        out[b.name] = _end(tr, c_in)
    c_vein = {}
    for v in VEINS:
        members = [(body.flow[b.name], out[b.name]) for b in body.beds
                   if b.drains_to == "veins" and b.vein == v]
        if members:
            c0 = mix(case, members)
            keep[("vein", v)] = _stretch(case, body.veins[v], robots, density, c0,
                                         active_in is None)
            c_vein[v] = _end(keep[("vein", v)], c0)
    c_heart = mix(case, [(body.vein_flow[v], c) for v, c in c_vein.items()])
    common = _stretch(case, body.common, robots, density, c_heart, active_in is None)
    c_return = _end(common, c_heart)
    # the balance: what the blood lost against what every stretch's robots and tissue took
    G = blood_content(case).F
    lost = Q * float(G(lp.c_lung) - G(c_return))
    pieces = [(1.0, art, active_in is None), (1.0, common, active_in is None)]
    pieces += [(b.arterial_fraction, keep.get(("approach", b.name)), active_in in (None, b.name))
               for b in body.beds]
    pieces += [(body.flow[b.name], keep[("proper", b.name)], active_in in (None, b.name))
               for b in body.beds]
    pieces += [(body.vein_flow[v], keep[("vein", v)], active_in is None) for v in c_vein]
    robot_rate = sum(f * tr.robot_uptake for f, tr, _ in pieces if tr is not None)
    tissue_rate = sum(f * tr.tissue_uptake for f, tr, _ in pieces if tr is not None)
    err = abs(lost - robot_rate - tissue_rate) / max(abs(lost), 1e-300)
    if lost > 0 and err > BALANCE_TOL:
        raise ConvergenceError(f"body paths oxygen balance with {robots:g} robots (tighten "
                               "loop.rtol)", 0, err, BALANCE_TOL)
    lung_power = per_molecule * k1 * lp.c_lung if active_in is None else 0.0
    paths = [_path_run(case, body, p, art, keep, common, lung_power, active_in)
             for p in body.paths]
    return BodyRun(robots, active_in, paths, c_art, c_heart, c_return, robot_rate,
                   tissue_rate, lost, err, lung_power, body.lung_time, dict(caps))


def _path_run(case, body, p, art, keep, common, lung_power, active_in) -> PathRun:
    """A path's samples from its stretches in turn, with where it mixes."""
    stretches = [(art, active_in is None, None),
                 (keep.get(("approach", p.beds[0])), active_in in (None, p.beds[0]), None)]
    for i, b in enumerate(p.beds):
        nxt = p.beds[i + 1] if i + 1 < len(p.beds) else None
        what = f"into the {nxt} capillary" if nxt else \
            ("the right heart" if p.vein == "coronary" else f"the {p.vein}")
        stretches.append((keep[("proper", b)], active_in in (None, b), what))
    if p.vein != "coronary":
        stretches.append((keep.get(("vein", p.vein)), active_in is None, "the right heart"))
    stretches.append((common, active_in is None, "the lung"))
    ts, cs, ss, ps, names, merges = [], [], [], [], [], []
    t0, energy = 0.0, 0.0
    for tr, on, what in stretches:
        if tr is None:
            continue
        ts.append(t0 + tr.t)
        cs.append(tr.c)
        ss.append(tr.saturation)
        ps.append(tr.power if on else np.zeros_like(tr.power))
        names += [tr.names[j] for j in tr.segment]
        if on and tr.average_power is not None:
            energy += tr.average_power * float(tr.t[-1])
        t0 += float(tr.t[-1])
        if what:
            merges.append((t0, what, len(names)))
    time = t0 + body.lung_time
    energy += lung_power * body.lung_time
    return PathRun(p.name, p.share, np.concatenate(ts), np.concatenate(cs),
                   np.concatenate(ss), np.concatenate(ps), names, merges, energy, time)

