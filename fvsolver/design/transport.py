"""Oxygen transport robots: the paper's three design constraints over (r, f) and the design of
least total volume (its figure "transport robot constraints" and table "optimal transport").

n transport robots of radius r keep a fraction f of their volume as a tank's interior, inner
radius r_i = f^(1/3) r, behind a wall t = w r scaled with the robot (``wall_per_radius`` w;
Laplace's law then gives every size the same burst pressure 2 w sigma / f^(1/3)).  Each holds
N_t(r, f) = n(p) f (4/3) pi r^3 (:mod:`.physics`), and together they carry what a main robot
needs, N_main = P T / (f_e e / 6), so n = N_main / N_t.  The constraints, each written g >= 0:

    fill:  g_1 = J_pump(r) tau - N_t(r, f)           filled in one lung transit tau
    room:  g_2 = (4/3) pi r^3 (1 - ((r_i + t) / r)^3) - (v + 4 pi r^2 s(r) d)
                                                   the components fit beside the tank
    power: g_3 = N_t(r, f) - P_own T / (f_e e / 6)  it holds its own power over a circulation

The objective is the total volume V_total = n (4/3) pi r^3 = N_main / (n(p) f): it depends on
r only through the constraints, and falls with f, so the optimum sits where "fill" and "room"
meet.  :func:`optimal_design` minimises log V_total over (log r, f) with SLSQP from the
feasible points of a coarse scan (the constraints scaled to order one: g_1 / N_t,
g_2 / robot volume, g_3 / own molecules) and keeps the best; the scan of :func:`constraint_map`
is the figure's and the tests' check.  The production proxy is (1 - f) V_total; the nanocrit
ratio (main + transport volume) / main volume.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .physics import pump_fraction, pumped


@dataclass(frozen=True)
class TransportModel:
    """The constraints of one case (module docstring); ``blood``/``tanks`` from :mod:`.physics`."""

    blood: object
    tanks: object
    pumps: object  # PumpConfig
    transport: object  # TransportConfig
    transit: float
    period: float
    main_molecules: float  # N_main

    def wall(self, r):
        return self.transport.wall_per_radius * np.asarray(r, dtype=float)

    def molecules(self, r, f):
        """N_t(r, f) of one transport robot."""
        r = np.asarray(r, dtype=float)
        return self.tanks.molecules(np.cbrt(f) * r, self.wall(r))

    def _pumps(self, r):
        p = self.pumps
        return (pump_fraction(self.blood.D, self.blood.c, p.capacity, r, p.min_fraction,
                              p.max_fraction),
                pumped(self.blood.D, self.blood.c, p.capacity, r, p.min_fraction,
                       p.max_fraction))

    def constraints(self, r, f) -> dict:
        """g_1 (molecules), g_2 (m^3), g_3 (molecules) at (r, f): >= 0 where satisfied."""
        r = np.asarray(r, dtype=float)
        f = np.asarray(f, dtype=float)
        N = self.molecules(r, f)
        s, J = self._pumps(r)
        outer = np.cbrt(f) * r + self.wall(r)
        volume = 4 / 3 * math.pi * r ** 3
        own = self.blood.molecules_for(self.transport.own_power, self.period)
        return {"fill": J * self.transit - N,
                "room": volume * (1 - (outer / r) ** 3) - (
                    self.transport.component_volume + 4 * math.pi * r ** 2 * s * self.pumps.size),
                "power": N - own}

    def scaled(self, r, f) -> np.ndarray:
        g = self.constraints(r, f)
        own = self.blood.molecules_for(self.transport.own_power, self.period)
        return np.array([g["fill"] / self.molecules(r, f),
                         g["room"] / (4 / 3 * math.pi * r ** 3), g["power"] / own])

    def total_volume(self, r, f):
        """V_total = N_main / N_t x (4/3) pi r^3."""
        r = np.asarray(r, dtype=float)
        return self.main_molecules / self.molecules(r, f) * 4 / 3 * math.pi * r ** 3


@dataclass(frozen=True)
class Design:
    radius: float
    volume_fraction: float
    robots_per_main: float
    molecules: float  # per transport robot
    total_volume_ratio: float
    manufactured_volume_ratio: float
    nanocrit_ratio: float
    fill_time: float  # s, at the robot's pumped rate
    pump_fraction: float
    pressure: float  # Pa, storage
    binding: tuple  # the constraints within 1e-6 (scaled) of their bound

    def to_dict(self) -> dict:
        return {"radius": self.radius, "volume_fraction": self.volume_fraction,
                "robots_per_main": self.robots_per_main, "molecules": self.molecules,
                "total_volume_ratio": self.total_volume_ratio,
                "manufactured_volume_ratio": self.manufactured_volume_ratio,
                "nanocrit_ratio": self.nanocrit_ratio, "fill_time": self.fill_time,
                "pump_fraction": self.pump_fraction, "storage_pressure": self.pressure,
                "binding": list(self.binding)}


def constraint_map(model: TransportModel, n_r: int = 240, n_f: int = 240):
    """(r, f, {constraint: scaled g}) on a grid: log-spaced r over the search range, f in
    (0, 1); a constraint holds where its g >= 0."""
    t = model.transport
    r = np.geomspace(t.radius_min, t.radius_max, n_r)
    f = np.linspace(0.002, 0.998, n_f)
    R, Fr = np.meshgrid(r, f)
    g = model.scaled(R, Fr)
    return r, f, dict(zip(("fill", "room", "power"), g))


def _design(model: TransportModel, r: float, f: float, main_volume: float) -> Design:
    N = float(model.molecules(r, f))
    n = model.main_molecules / N
    V = n * 4 / 3 * math.pi * r ** 3
    s, J = model._pumps(r)
    scaled = model.scaled(r, f)
    p = float(model.tanks.pressure(math.cbrt(f) * r, float(model.wall(r))))
    return Design(r, f, n, N, V / main_volume, (1 - f) * V / main_volume,
                  1 + V / main_volume, N / float(J), float(s), p,
                  tuple(k for k, g in zip(("fill", "room", "power"), scaled) if g < 1e-6))


def optimal_design(model: TransportModel, main_radius: float) -> Design | None:
    """The feasible (r, f) of least V_total (module docstring), or None if none is feasible."""
    from scipy.optimize import minimize

    r, f, g = constraint_map(model, 60, 60)
    ok = (g["fill"] >= 0) & (g["room"] >= 0) & (g["power"] >= 0)
    if not ok.any():
        return None
    R, Fr = np.meshgrid(r, f)
    V = np.where(ok, model.total_volume(R, Fr), np.inf)
    starts = [np.unravel_index(i, V.shape) for i in np.argsort(V, axis=None)[:5]]
    lo, hi = math.log(model.transport.radius_min), math.log(model.transport.radius_max)
    main_volume = 4 / 3 * math.pi * main_radius ** 3
    best = None
    for j, i in starts:
        x0 = [math.log(r[i]), f[j]]
        res = minimize(lambda x: math.log(float(model.total_volume(math.exp(x[0]), x[1]))),
                       x0, method="SLSQP", bounds=[(lo, hi), (1e-4, 0.999)],
                       constraints=[{"type": "ineq",
                                     "fun": lambda x: model.scaled(math.exp(x[0]), x[1])}],
                       options={"ftol": 1e-12, "maxiter": 200})
        x = res.x if res.success and np.all(model.scaled(math.exp(res.x[0]), res.x[1])
                                           >= -1e-9) else x0
        d = _design(model, math.exp(x[0]), float(x[1]), main_volume)
        if best is None or d.total_volume_ratio < best.total_volume_ratio:
            best = d
    return best
