"""Blood rheology in microvessels: apparent viscosity, the Fahraeus effect, phase separation.

Diameters D are in um in every formula (the laws are fits in um); ``mcv_factor`` =
(92 / MCV)^(1/3) rescales a diameter to human red-cell size for the viscosity and Fahraeus
laws (MCV in um^3: 92 human, 55 rat), as NetFlow does for viscosity.

**Apparent viscosity**, relative to plasma (mu = eta_rel mu_plasma), with Dc = D mcv_factor:

    C      = (c1 + e^{c2 Dc}) (-1 + 1 / (1 + 10^{c3} Dc^{c4})) + 1 / (1 + 10^{c3} Dc^{c4})
    f(HD)  = ((1 - HD)^C - 1) / ((1 - 0.45)^C - 1)
    in vitro (Pries 1992):  eta45 = 220 e^{-1.3 Dc} + 3.2 - 2.44 e^{-0.06 Dc^0.645}
                            eta_rel = 1 + (eta45 - 1) f(HD)
    in vivo (Pries et al. 1994, with the endothelial surface layer of width W as in
    Pries & Secomb 2005 and NetFlowV2):
                            eta45 = v1 e^{v2 Dc} + v3 + v4 e^{v5 Dc^{v6}}
                            eta_rel = (1 + (eta45 - 1) f(HD) k^2) k^2,   k = Dc / (Dc - W)
    constant:               mu = mu_constant

(c1..c4 = 0.8, -0.075, -11, 12; v1..v6 = 6, -0.085, 3.2, -2.44, -0.06, 0.645; W = 1.1 um.)

**Tube hematocrit** (Fahraeus effect, Pries et al. 1990; the model page's h(d)):

    HT / HD = HD + (1 - HD) (1 + 1.7 e^{-0.35 Dc} - 0.6 e^{-0.01 Dc})

**Phase separation** at a diverging node (Pries et al. 1989 in the Handbook of Physiology
2008 form): a parent of diameter D_F (um) and discharge hematocrit HD_F feeding daughters
alpha, beta with flow fraction FQB = Q_alpha / Q_F takes the red-cell fraction

    x0 = b1 (1 - HD_F) / D_F,   B = 1 + b2 (1 - HD_F) / D_F,
    A  = b3 (D_alpha^2 / D_beta^2 - 1) / (D_alpha^2 / D_beta^2 + 1) (1 - HD_F) / D_F,
    logit FQE = A + B logit((FQB - x0) / (1 - 2 x0))   for x0 < FQB < 1 - x0,
    FQE = 0 below, 1 above;  HD_alpha = FQE HD_F Q_F / Q_alpha

(b1, b2, b3 = 0.964, 6.98, -13.29).  The law is symmetric (alpha <-> beta gives 1 - FQE).
A node with several inflows feeds its outflows the flow-weighted mean of their hematocrits,
with D_F the largest inflow diameter; a node with k > 2 outflows is k - 1 bifurcations in
turn (NetFlowV2's generalisation, outflows in the order of the segment list).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import expit

HD_REF = 0.45


@dataclass(frozen=True)
class Rheology:
    viscosity: str = "vivo"  # vivo | vitro | constant
    plasma_viscosity: float = 1.0466e-3  # Pa s
    constant_viscosity: float = 3e-3  # Pa s ("constant")
    mcv: float = 55.0  # um^3
    esl_width: float = 1.1  # um (W)
    cpar: tuple = (0.80, -0.075, -11.0, 12.0)
    viscpar: tuple = (6.0, -0.085, 3.2, -2.44, -0.06, 0.645)
    bifpar: tuple = (0.964, 6.98, -13.29)

    @property
    def mcv_factor(self) -> float:
        return (92.0 / self.mcv) ** (1 / 3)

    def viscosity_of(self, d_um: np.ndarray, hd: np.ndarray) -> np.ndarray:
        """Apparent viscosity [Pa s] (module docstring)."""
        return self.viscosity_at(d_um)(hd)

    def viscosity_at(self, d_um: np.ndarray):
        """The apparent viscosity of vessels of these diameters as a function of HD: the
        law's diameter-only parts (C, eta45, k^2) computed once, for an iteration that
        changes only the hematocrits."""
        if self.viscosity == "constant":
            mu = np.full_like(np.asarray(d_um, float), self.constant_viscosity)
            return lambda hd: mu
        dc = np.asarray(d_um, float) * self.mcv_factor
        c1, c2, c3, c4 = self.cpar
        s = 1 / (1 + 10.0 ** c3 * dc ** c4)
        c = (c1 + np.exp(c2 * dc)) * (s - 1) + s
        scale = 1 / ((1 - HD_REF) ** c - 1)
        v1, v2, v3, v4, v5, v6 = self.viscpar
        mu_p = self.plasma_viscosity
        if self.viscosity == "vitro":
            excess = (220 * np.exp(-1.3 * dc) + 3.2 - 2.44 * np.exp(-0.06 * dc ** 0.645)
                      - 1) * scale
            return lambda hd: (1 + excess * ((1 - hd) ** c - 1)) * mu_p
        eta45 = v1 * np.exp(v2 * dc) + v3 + v4 * np.exp(v5 * dc ** v6)
        k2 = (dc / (dc - self.esl_width)) ** 2
        excess = (eta45 - 1) * scale * k2
        return lambda hd: (1 + excess * ((1 - hd) ** c - 1)) * k2 * mu_p

    def smallest_diameter(self) -> float:
        """um: below twice the surface layer the in-vivo law has no meaning."""
        return 2 * self.esl_width / self.mcv_factor if self.viscosity == "vivo" else 0.0

    def tube_hematocrit(self, d_um: np.ndarray, hd: np.ndarray) -> np.ndarray:
        dc = np.asarray(d_um, float) * self.mcv_factor
        return hd * (hd + (1 - hd) * (1 + 1.7 * np.exp(-0.35 * dc) - 0.6 * np.exp(-0.01 * dc)))

    def cell_fraction(self, fqb, hd_parent, d_parent, d_a, d_b):
        """FQE, the red-cell fraction daughter alpha takes (module docstring); arrays."""
        inv_d, asym = self.bifurcation_geometry(d_parent, d_a, d_b)
        return self.cell_fraction_at(fqb, hd_parent, inv_d, asym)

    def bifurcation_geometry(self, d_parent, d_a, d_b):
        """The parts of the bifurcation law that depend on the diameters only:
        1 / D_F and b3 (D_alpha^2 / D_beta^2 - 1) / (D_alpha^2 / D_beta^2 + 1)."""
        ratio = (np.asarray(d_a, float) / d_b) ** 2
        return 1.0 / np.asarray(d_parent, float), self.bifpar[2] * (ratio - 1) / (ratio + 1)

    def cell_fraction_at(self, fqb, hd_parent, inv_d, asym):
        """FQE from the flow fraction and parent hematocrit, with the diameters' parts
        precomputed (:meth:`bifurcation_geometry`); the law of the module docstring."""
        b1, b2, _ = self.bifpar
        hdd = (1 - hd_parent) * inv_d
        x0 = b1 * hdd
        q = (fqb - x0) / (1 - 2 * x0)
        qs = np.clip(q, 1e-300, 1 - 1e-16)
        fqe = expit(asym * hdd + (1 + b2 * hdd) * np.log(qs / (1 - qs)))
        return np.where(q <= 0, 0.0, np.where(q >= 1, 1.0, fqe))
