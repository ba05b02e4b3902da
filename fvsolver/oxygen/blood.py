"""Blood: red-cell oxygen carriage, the Pries hematocrit, distributed robot sinks."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def pries_hematocrit(diameter: float, h_full: float = 0.45) -> float:
    """h(d) = h_full [h_full + (1 - h_full)(1 + 1.7 e^{-0.35 d} - 0.6 e^{-0.01 d})], d in um
    (MODEL.md; 0.34 at d = 8 um, 0.45 in veins)."""
    d = diameter * 1e6
    return h_full * (h_full + (1 - h_full) * (1 + 1.7 * math.exp(-0.35 * d)
                                              - 0.6 * math.exp(-0.01 * d)))


PLASMA_STEPS = 200  # :meth:`RedCells.plasma`: Newton or bisection steps (~10 reach round-off)


@dataclass(frozen=True)
class RedCells:
    """F(c) = (1 - h) c + h C_max S(c / C_half),  S(x) = x^n / (1 + x^n)."""

    h: float
    c_max: float
    c_half: float
    n: float

    def saturation(self, c):
        """S(c / C_half), the Hill equilibrium."""
        xn = (np.maximum(c, 0.0) / self.c_half) ** self.n
        return xn / (1 + xn)

    def F(self, c):
        return (1 - self.h) * c + self.h * self.c_max * self.saturation(c)

    def dF(self, c):
        """F'(c) = (1 - h) + h C_max n x^{n-1} / (C_half (1 + x^n)^2)."""
        x = np.maximum(c, 0.0) / self.c_half
        xn1 = x ** (self.n - 1)
        return (1 - self.h) + self.h * self.c_max * self.n * xn1 / (
            self.c_half * (1 + x * xn1) ** 2)


    def plasma(self, carriage):
        """The plasma c that carries ``carriage`` (F(c) = carriage; scalar or array), by
        safeguarded Newton: F increases and F(c) >= (1 - h) c, so the root stays in the
        bracket [0, carriage / (1 - h)], bisected where a Newton step would leave it; to
        round-off (the cup-mixed c of blood, and blood mixed from several streams)."""
        g = np.asarray(carriage, dtype=float)
        lo, hi = np.zeros_like(g), g / (1 - self.h)
        c = 0.5 * hi
        for _ in range(PLASMA_STEPS):
            r = self.F(c) - g
            lo, hi = np.where(r <= 0, c, lo), np.where(r > 0, c, hi)
            step = c - r / self.dF(c)
            new = np.where((step > lo) & (step < hi), step, 0.5 * (lo + hi))
            if np.all(np.abs(new - c) <= 1e-15 * np.maximum(np.abs(new), 1e-300)):
                return new if new.ndim else float(new)
            c = new
        return c if c.ndim else float(c)


class Plasma:
    """No red cells: F(c) = c."""

    h = 0.0

    @staticmethod
    def F(c):
        return c

    @staticmethod
    def dF(c):
        return np.ones_like(c)


def consumption_fraction(strategy: str, wall_distance: np.ndarray, w: float,
                         fraction: float) -> np.ndarray:
    """q(x): 1 (full), 0 within w of the wall else 1 (wall_avoid), constant (fraction)."""
    if strategy == "full":
        return np.ones_like(wall_distance)
    if strategy == "wall_avoid":
        return (wall_distance >= w).astype(float)
    return np.full_like(wall_distance, fraction)


def full_sink_rate(population, diffusivity: float, radius: float) -> float:
    """nu 4 pi D a [1/s], nu = N_robots / V_blood: the sink rate where q = 1."""
    return population.count / population.blood_volume * 4 * math.pi * diffusivity * radius


def sink_rate(population, diffusivity: float, radius: float, wall_distance: np.ndarray):
    """k(x) = nu 4 pi D a q(x) [1/s] at points ``wall_distance`` from the wall."""
    q = consumption_fraction(population.strategy, wall_distance, population.wall_distance,
                             population.fraction)
    return full_sink_rate(population, diffusivity, radius) * q


def ring_consumption_fraction(strategy: str, r_in, r_out, radius: float, w: float,
                              fraction: float) -> np.ndarray:
    """q(x) averaged over the rings r_in < r < r_out of a tube of ``radius`` (exact: the
    wall_avoid step at r = radius - w is integrated, not sampled at the ring's centre)."""
    if strategy != "wall_avoid":
        return consumption_fraction(strategy, radius - 0.5 * (r_in + r_out), w, fraction)
    edge = max(radius - w, 0.0)
    inside = np.clip(np.minimum(r_out, edge) ** 2 - r_in ** 2, 0.0, None)
    return inside / (r_out ** 2 - r_in ** 2)
