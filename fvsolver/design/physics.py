"""Oxygen storage for robots: diffusion to a sphere, pumps, pressure tanks (the paper's section
"Storing oxygen"; docs/storage.md).

Diffusion.  A sphere of radius r absorbing every molecule that reaches it in plasma of far
concentration c takes (Smoluchowski; the paper's eq. "robot absorption")

    J(r) = 4 pi D r c   molecules/s,   a flux D c / r at its surface.

Pumps.  Pumps covering a fraction s of the surface, each surface element moving at most F
(``pump_capacity``, molecules/m^2/s), collect at most 4 pi r^2 s F, so catching all of J needs

    s_need(r) = D c / (F r)                                    (the paper's eq. "pump surface")

and at least ``pump_min_fraction`` (5 %: pumps covering a few per cent of a sphere catch most
of what diffusion brings, Berg & Purcell) and at most ``pump_max_fraction`` (25 %: the rest of
the surface has other uses).  A robot's pump fraction is s(r) = clip(s_need, s_min, s_max)
and it collects

    J_pump(r) = min(J(r), 4 pi r^2 s(r) F).

Tanks.  A thin spherical shell of inner radius r_i and wall t of strength sigma holds at most
(Laplace's law) p_max = 2 t sigma / r_i; tanks are filled to p = ``pressure_fraction`` x p_max.
The oxygen in it follows van der Waals' equation for a mole of gas,

    (p + a / V_m^2)(V_m - b) = R T,

a cubic in the molar volume V_m whose largest real root is the gas (oxygen at 310 K is far
above its critical temperature, 154.6 K, so there is one real root); the number density is
n(p) = N_A / V_m and a tank holds N = n(p) (4/3) pi r_i^3 molecules.  A robot's energy from
N molecules is f (e / 6) N (six O2 per glucose), so a power P for a time T takes
P T / (f e / 6) molecules.
"""

from __future__ import annotations

import math

import numpy as np

R_GAS = 8.314462618  # J/(mol K)
AVOGADRO = 6.02214076e23  # 1/mol
ATM = 101325.0  # Pa


def absorption(D: float, c: float, r):
    """J(r) = 4 pi D r c: molecules/s diffusing to an absorbing sphere of radius r."""
    return 4 * math.pi * D * c * np.asarray(r, dtype=float)


def pump_fraction_needed(D: float, c: float, capacity: float, r):
    """s_need(r) = D c / (F r): the surface fraction whose pumps move all that arrives."""
    return D * c / (capacity * np.asarray(r, dtype=float))


def pump_fraction(D, c, capacity, r, s_min, s_max):
    """s(r) = clip(s_need(r), s_min, s_max) (module docstring)."""
    return np.clip(pump_fraction_needed(D, c, capacity, r), s_min, s_max)


def pumped(D, c, capacity, r, s_min, s_max):
    """J_pump(r) = min(J(r), 4 pi r^2 s(r) F): what a robot with its pumps collects/s."""
    r = np.asarray(r, dtype=float)
    s = pump_fraction(D, c, capacity, r, s_min, s_max)
    return np.minimum(absorption(D, c, r), 4 * math.pi * r ** 2 * s * capacity)


def laplace_pressure(wall: float, strength: float, radius):
    """p_max = 2 t sigma / r: the pressure a thin spherical shell withstands."""
    return 2 * wall * strength / np.asarray(radius, dtype=float)


def vdw_density(p, T: float, a: float, b: float):
    """Molecules/m^3 of a van der Waals gas at pressure p (Pa, scalar or array) and T (K):
    the largest real root V_m of p V^3 - (p b + R T) V^2 + a V - a b = 0, then N_A / V_m.
    Refined by Newton steps on the cubic from the ideal-gas-plus-covolume guess
    V = R T / p + b (which lies above the gas root, where the cubic is convex and
    increasing, so Newton converges monotonically to the largest root)."""
    p = np.asarray(p, dtype=float)
    RT = R_GAS * T
    V = RT / p + b
    for _ in range(60):
        f = ((p * V - (p * b + RT)) * V + a) * V - a * b
        df = (3 * p * V - 2 * (p * b + RT)) * V + a
        step = f / df
        V = V - step
        if np.all(np.abs(step) <= 1e-14 * V):
            break
    return AVOGADRO / V


class Blood:
    """The plasma a robot collects from and the energy the oxygen gives it."""

    def __init__(self, D: float, c: float, energy: float, efficiency: float):
        self.D, self.c = D, c
        self.per_molecule = efficiency * energy / 6  # J per O2 molecule used

    def molecules_for(self, power: float, seconds: float) -> float:
        """P T / (f e / 6): molecules that give ``power`` for ``seconds``."""
        return power * seconds / self.per_molecule

    def power_of(self, molecules: float, seconds: float) -> float:
        return molecules * self.per_molecule / seconds


class Tanks:
    """Pressure tanks of one wall material filled to a fraction of their burst pressure."""

    def __init__(self, strength, pressure_fraction, temperature, vdw_a, vdw_b):
        self.strength, self.fill = strength, pressure_fraction
        self.T, self.a, self.b = temperature, vdw_a, vdw_b

    def pressure(self, inner_radius, wall):
        """The storage pressure: pressure_fraction x 2 t sigma / r_i."""
        return self.fill * laplace_pressure(wall, self.strength, inner_radius)

    def density(self, p):
        return vdw_density(p, self.T, self.a, self.b)

    def molecules(self, inner_radius, wall):
        """N = n(p) (4/3) pi r_i^3 of a tank of inner radius r_i and wall t."""
        r = np.asarray(inner_radius, dtype=float)
        return self.density(self.pressure(r, wall)) * 4 / 3 * math.pi * r ** 3

    def radius_holding(self, molecules: float, wall: float) -> float:
        """The inner radius whose tank holds ``molecules`` (N(r_i) increases with r_i: the
        density falls as 1/r_i at most, the volume grows as r_i^3), by bisection on log r."""
        lo, hi = 1e-9, 1e-3
        for _ in range(200):
            mid = math.sqrt(lo * hi)
            if float(self.molecules(mid, wall)) < molecules:
                lo = mid
            else:
                hi = mid
            if hi / lo < 1 + 1e-12:
                break
        return math.sqrt(lo * hi)
