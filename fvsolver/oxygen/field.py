"""The solved oxygen field, its uptakes and its balance.

Summing R over all control volumes telescopes the interior fluxes away, so at a solution

    inflow - outflow - robot uptake - volumetric sink = -sum_i R_i

and the O2 balance closes to the solver residual; a solution whose relative balance error
exceeds ``BALANCE_TOL`` is refused (ConvergenceError).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConvergenceError
from .mesh import OxygenMesh

log = logging.getLogger(__name__)

BALANCE_TOL = 1e-8  # |inflow - outflow - uptake| / inflow accepted after convergence
C_LUNG = 7e22  # plasma O2 leaving the lung [molecules/m^3]: the scale of relative runs


@dataclass(frozen=True)
class OxygenField:
    """Steady O2 field.  ``c`` per control volume; ``concentration`` on the grid (0 off the
    fluid).  Uptakes in molecules/s, or m^3/s per unit inlet concentration when relative."""

    mesh: OxygenMesh
    c: np.ndarray
    concentration: np.ndarray
    relative: bool
    robot_uptake: np.ndarray  # per robot
    robot_power: np.ndarray  # per robot [W]
    inflow: float
    inflow_diffusive: float
    outflow: float
    sink_total: float
    balance_relative_error: float
    hematocrit: float
    newton_residuals: tuple  # ||R|| / ||b|| after each Newton step (first: initial guess)
    linear_iterations: tuple
    scheme: str

    @property
    def total_uptake(self) -> float:
        return float(self.robot_uptake.sum() + self.sink_total)


def make_field(geometry, mesh: OxygenMesh, system, blood, c, history, lin_its, D_eff, ox, h,
               seconds) -> OxygenField:
    """Uptakes, fluxes and the balance check of a converged solution ``c``."""
    nrob = len(geometry.robots)
    uptake = np.bincount(mesh.robot_id, D_eff * mesh.robot_g * c[mesh.robot_cell],
                         max(nrob, 1))[:nrob]
    c_in = ox.inlet
    dif_in = float(np.sum(D_eff * mesh.dir_g * (c_in - c[mesh.dir_cell])))
    conv_in = float(np.sum(mesh.dir_F)) * float(blood.F(np.float64(c_in)))
    outflow = float(np.sum(mesh.out_F * blood.F(c[mesh.out_cell])))
    sink = float(np.sum(system.K * c))
    inflow = dif_in + conv_in
    balance = (inflow - outflow - uptake.sum() - sink) / max(abs(inflow), 1e-300)
    if not abs(balance) <= BALANCE_TOL:
        # the scheme is conservative: a converged solution closes the balance to ~1e-11
        raise ConvergenceError("oxygen balance check", len(history) - 1, abs(balance),
                               BALANCE_TOL)
    relative = not ox.red_cells
    scale = C_LUNG if relative else 1.0
    power = ox.efficiency * ox.energy_per_glucose / 6.0 * uptake * scale
    conc = np.zeros(geometry.grid.shape)
    conc.flat[mesh.cell_index] = c
    steps = len(history) - 1
    log.info("oxygen: %d cells, %d %s step%s, balance error %.2e, %.1f s", mesh.n, steps,
             "deferred-correction" if system.scheme.deferred else "Newton",
             "" if steps == 1 else "s", balance, seconds)
    return OxygenField(mesh, c, conc, relative, uptake, power, inflow, dif_in, outflow, sink,
                       float(balance), h, tuple(history), tuple(lin_its), system.scheme.name)


def isolated_uptake(diffusivity: float, radius: float) -> float:
    """4 pi D a: an isolated absorbing sphere in still fluid, per unit far concentration."""
    return 4 * math.pi * diffusivity * radius
