"""Power limits of the loop's robots (the paper's "Mitigating the effects of robot oxygen
consumption": power limits for all robots, limits by location in the loop, duty cycling).

A limited robot takes, per second,

    q(c, t) = min(phi k1 c, P_cap(t, c) / (f e / 6)),     k1 = 4 pi D a,

of the oxygen reaching it: a fraction phi of what its absorbing surface would collect
(``uptake_fraction``) and no more than its power cap allows (``power_cap``, and by location
``location_caps`` = [arteries, capillaries, veins], inf for no limit).  Where it thinks it is
comes from ``location_by``: "segment" (the segment it is in: the oxygenated side from the
lung to the body capillary is arteries, the rest veins), "clock" (arteries until
``vein_clock`` s after the lung, veins after: a clock cannot tell a capillary) or
"concentration" (arteries while the plasma holds at least ``vein_threshold``, veins below).
Its *available* power, what it would get using all that reaches it, is f (e/6) k1 c: the
paper's dashed curves.

A fraction ``active_fraction`` of the robots using power at any time (the others taking
nothing; e.g. from the Markov model of :mod:`.markov`) takes the oxygen of N x that
fraction, each active robot at the power those would have.

Duty cycling over ``duty_every`` = k circuits: "independent" (each robot active one circuit
in k, at random: every circuit has N / k active robots) or "synchronized" (all active on the
same circuit, idle on the k - 1 others: the blood alternates between one loop with N active
robots and k - 1 without, since the lung restores it each time).  A robot's power averaged
over the k circuits is 1/k of its active circuit's.

Each ``[[loop.limits]]`` table of a loop case is one :class:`Limit`, run for every robot
number beside the unlimited robots.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from ..errors import CaseError
from ..params import coerce

LOCATIONS = ("arteries", "capillaries", "veins")
LOCATION_BY = ("segment", "clock", "concentration")
DUTY_MODES = ("independent", "synchronized")
# the circuit's parts on the oxygenated side, lung to body capillary (circuit.PARTS)
ARTERIAL_PARTS = ("small pulmonary veins", "large arterial side", "small systemic arteries")


@dataclass(frozen=True)
class Limit:
    """One power-limit strategy (module docstring); every field a key of a
    ``[[loop.limits]]`` table."""

    name: str = "limited"
    power_cap: float = math.inf  # W per robot
    uptake_fraction: float = 1.0  # phi
    location_caps: tuple = ()  # W per robot in (arteries, capillaries, veins); () none
    location_by: str = "segment"
    vein_clock: float = 30.0  # s after the lung ("clock")
    vein_threshold: float = 3e22  # molecules/m^3 ("concentration")
    duty_every: int = 1
    duty_mode: str = "independent"
    active_fraction: float = 1.0  # robots using power at any time (the rest take nothing)

    def location(self, part: str, t: float, c: float) -> int:
        """0 arteries, 1 capillaries, 2 veins: where the robot thinks it is."""
        if self.location_by == "clock":
            return 0 if t < self.vein_clock else 2
        if self.location_by == "concentration":
            return 0 if c >= self.vein_threshold else 2
        if part == "body capillary":
            return 1
        return 0 if part in ARTERIAL_PARTS else 2

    def cap(self, part: str, t: float, c: float) -> float:
        """The power cap [W] of a robot at (part, t, c)."""
        if not self.location_caps:
            return self.power_cap
        return min(self.power_cap, self.location_caps[self.location(part, t, c)])

    def uptake(self, k1: float, per_molecule: float, part: str, t: float, c: float) -> float:
        """q(c, t) [molecules/s] of one robot (module docstring)."""
        return min(self.uptake_fraction * k1 * c, self.cap(part, t, c) / per_molecule)

    @property
    def switch_times(self) -> tuple:
        """Times where q jumps whatever c is (the clock), to integrate across."""
        return (self.vein_clock,) if self.location_caps and self.location_by == "clock" \
            else ()


def _caps(key: str, value) -> tuple:
    if not isinstance(value, (list, tuple)) or len(value) != 3 or any(
            isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v) or v < 0
            for v in value):
        raise CaseError(key, "must be [arteries, capillaries, veins]: three powers >= 0 in W "
                        f"(inf for no limit), got {value!r}")
    return tuple(float(v) for v in value)


def parse_limits(raw) -> tuple[Limit, ...]:
    """The ``[[loop.limits]]`` tables -> Limits, each key checked and named on error."""
    if raw in (None, []):
        return ()
    if not isinstance(raw, list) or not all(isinstance(t, dict) for t in raw):
        raise CaseError("loop.limits", "must be an array of tables ([[loop.limits]])")
    known = {f.name: f for f in fields(Limit)}
    out, names = [], set()
    for i, table in enumerate(raw):
        values = {}
        for k, v in table.items():
            key = f"loop.limits[{i}].{k}"
            if k not in known:
                raise CaseError(key, f"unknown key (known: {', '.join(known)})")
            if k == "location_caps":
                values[k] = _caps(key, v)
            elif k == "power_cap":
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
                    raise CaseError(key, f"must be a power > 0 in W (inf: none), got {v!r}")
                values[k] = float(v)
            else:
                values[k] = coerce(key, v, known[k].default)
        lim = Limit(**values)
        problems = {"uptake_fraction": 0 < lim.uptake_fraction <= 1,
                    "active_fraction": 0 < lim.active_fraction <= 1,
                    "location_by": lim.location_by in LOCATION_BY,
                    "duty_mode": lim.duty_mode in DUTY_MODES,
                    "duty_every": lim.duty_every >= 1, "vein_clock": lim.vein_clock >= 0,
                    "vein_threshold": lim.vein_threshold > 0}
        for k, ok in problems.items():
            if not ok:
                raise CaseError(f"loop.limits[{i}].{k}", f"bad value {getattr(lim, k)!r} "
                                "(uptake_fraction in (0, 1]; location_by one of "
                                f"{', '.join(LOCATION_BY)}; duty_mode one of "
                                f"{', '.join(DUTY_MODES)}; duty_every >= 1)")
        if lim.name in names:
            raise CaseError(f"loop.limits[{i}].name", f"{lim.name!r} names two limits")
        names.add(lim.name)
        out.append(lim)
    return tuple(out)


@dataclass(frozen=True)
class LimitedRun:
    """One limit for one robot number: the circuit with its active robots (``active``:
    N / k of them for an independent duty cycle of k circuits, all N for a synchronized
    one) and, for a synchronized cycle, the idle circuits that follow (``idle``, the blood
    without robots)."""

    limit: Limit
    robots: float
    active: object  # Trajectory
    idle: object = None  # Trajectory without robots (synchronized duty cycles)

    def row(self, case) -> dict:
        """summary.json's row: per-robot power over the duty cycle's circuits (1/k of the
        active circuit's), heat averaged over them, the active circuit's minimum and end."""
        lim, tr, k = self.limit, self.active, self.limit.duty_every
        depleted = tr.c[-1] < 1e-6 * case.loop.c_lung
        idle_heat = 0.0 if self.idle is None else self.idle.dissipation
        heat = tr.dissipation if lim.duty_mode == "independent" or k == 1 else \
            (tr.dissipation + (k - 1) * idle_heat) / k
        return {"limit": asdict(lim), "robots": self.robots, "active_robots": tr.scenario.robots,
                "duty_every": k, "duty_mode": lim.duty_mode,
                "average_power": tr.average_power * lim.active_fraction / k,
                "active_average_power": tr.average_power,
                "minimum_power": None if depleted else tr.minimum_power,
                "final_power": float(tr.power[-1]),
                "final_available_power": float(tr.available[-1]),
                "dissipation": heat, "c_end": float(tr.c[-1]),
                "saturation_end": float(tr.saturation[-1]),
                "balance_relative_error": tr.balance_relative_error,
                "available_power": _samples(tr.t, tr.available, case.loop.period)}


def _samples(t, values, period: float, n: int = 121) -> dict:
    """A curve at n evenly spaced times over one circuit (linear between the integrator's
    points): the dashed "available power" curve as summary.json carries it."""
    ts = np.linspace(0.0, period, n)
    return {"t": ts.tolist(), "power": np.interp(ts, t, values).tolist()}


def run_limits(case, segments, solve, **kw) -> list[LimitedRun]:
    """Every ``[[loop.limits]]`` for every robot number (circulating robots); ``solve`` is
    :func:`~fvsolver.loop.model.solve_scenario`."""
    from .model import Scenario

    out = []
    idle = None
    for lim in case.limits:
        for n in case.loop.robots:
            active = n * lim.active_fraction
            if lim.duty_mode == "independent":
                active /= lim.duty_every
            tr = solve(case, segments, Scenario(f"{n:g}, {lim.name}", active, limit=lim), **kw)
            if lim.duty_mode == "synchronized" and lim.duty_every > 1 and idle is None:
                idle = solve(case, segments, Scenario("no robots", 0.0), **kw)
            out.append(LimitedRun(lim, n, tr, idle if lim.duty_mode == "synchronized"
                                  and lim.duty_every > 1 else None))
    return out
