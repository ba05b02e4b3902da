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
from .mesh import OxygenMesh, dir_inflow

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
    flux: np.ndarray  # (n, 3): cell-centred O2 flux density u F(c) - D_eff grad c [c m/s]
    wall_layer: object = None  # fvsolver.walllayer.WallLayer of a vein run, or None

    def flux_grid(self) -> np.ndarray:
        """The O2 flux density on the grid, shape grid.shape + (3,), NaN off the fluid."""
        out = np.full(self.concentration.shape + (3,), np.nan)
        out.reshape(-1, 3)[self.mesh.cell_index] = self.flux
        return out

    @property
    def total_uptake(self) -> float:
        return float(self.robot_uptake.sum() + self.sink_total)


def cell_flux(mesh: OxygenMesh, system, blood, c: np.ndarray, c_in: float,
              spacing) -> np.ndarray:
    """Cell-centred O2 flux density, (n, 3) [c m/s]: each component the mean of the flux
    densities J_f / A_b through the cell's two faces normal to it,

        phi_b(i) = ( J_{i - 1/2} + J_{i + 1/2} ) / (2 A_b),

    with the discrete face fluxes the balance conserves (interior faces, the robot faces'
    D_eff g c, the inlet's D_eff g (c_in - c) + F q(c_in), the outlet's F q(c)) and 0 on walls:
    the vector field u F(c) - D_eff grad c whose streamlines end on the absorbing robots."""
    h = np.asarray(spacing, float)
    area = np.prod(h) / h
    D = system.D_eff
    J = system.face_fluxes(mesh, blood, c)
    r_ax, r_sign = np.abs(mesh.robot_dir) - 1, np.sign(mesh.robot_dir)
    J_r = r_sign * D * mesh.robot_g * (c[mesh.robot_cell] - mesh.robot_c * c_in)
    d_ax, d_sign = np.abs(mesh.dir_dir) - 1, np.sign(mesh.dir_dir)
    J_d = -d_sign * (D * mesh.dir_g * (mesh.dir_w * c_in - c[mesh.dir_cell])
                     + dir_inflow(mesh, blood, c_in))
    # every face once, with its cell(s), its axis and its flux along +e_axis
    cell = np.concatenate([mesh.P, mesh.N, mesh.robot_cell, mesh.dir_cell, mesh.out_cell])
    axis = np.concatenate([mesh.axis, mesh.axis, r_ax, d_ax, np.full(len(mesh.out_cell), 2)])
    flux = np.concatenate([J, J, J_r, J_d, mesh.out_F * blood.F(c[mesh.out_cell])])
    out = np.empty((mesh.n, 3))
    for b in range(3):
        sel = axis == b
        out[:, b] = np.bincount(cell[sel], flux[sel], mesh.n) / (2 * area[b])
    return out


def balance_terms(mesh: OxygenMesh, system, blood, c, c_in: float, uptake: float,
                  steps: int, released: float = 0.0, what: str = "oxygen balance check"
                  ) -> tuple[float, float, float, float, float]:
    """(inflow, its diffusive part, outflow, volumetric sink, relative balance error) of a
    converged ``c`` with robot uptake ``uptake``; ConvergenceError when the balance error
    exceeds BALANCE_TOL (the scheme is conservative: a converged solution closes it to
    ~1e-11)."""
    dif_in = float(np.sum(system.D_eff * mesh.dir_g * (mesh.dir_w * c_in - c[mesh.dir_cell])))
    conv_in = float(np.sum(dir_inflow(mesh, blood, c_in)))
    outflow = float(np.sum(mesh.out_F * blood.F(c[mesh.out_cell])))
    sink = float(np.sum(system.K * c))
    inflow = dif_in + conv_in
    balance = checked_balance(inflow, outflow, uptake, sink, released, steps - 1, what)
    return inflow, dif_in, outflow, sink, balance


def checked_balance(inflow: float, outflow: float, uptake: float, sink: float,
                    released: float, steps: int, what: str = "oxygen balance check") -> float:
    """(inflow - outflow - uptake - sink) / scale, normalised by the largest flow in or out
    (with a red cell held at c_in the box faces may carry less than the cell releases);
    ConvergenceError when it exceeds BALANCE_TOL."""
    scale = max(abs(inflow), abs(outflow), abs(uptake), released, 1e-300)
    balance = float((inflow - outflow - uptake - sink) / scale)
    if not abs(balance) <= BALANCE_TOL:
        raise ConvergenceError(what, steps, abs(balance), BALANCE_TOL)
    return balance


def make_field(geometry, mesh: OxygenMesh, system, blood, c, history, lin_its, D_eff, ox, h,
               seconds) -> OxygenField:
    """Uptakes, fluxes and the balance check of a converged solution ``c``."""
    nrob = len(geometry.robots)
    uptake = np.bincount(mesh.robot_id, D_eff * mesh.robot_g * (c[mesh.robot_cell]
                                                                 - mesh.robot_c * ox.inlet),
                         max(nrob, 1))[:nrob]
    inflow, dif_in, outflow, sink, balance = balance_terms(
        mesh, system, blood, c, ox.inlet, float(uptake.sum()), len(history),
        released=float(-uptake[uptake < 0].sum()))
    relative = not ox.red_cells
    power = robot_power(ox, uptake)
    conc = np.zeros(geometry.grid.shape)
    conc.flat[mesh.cell_index] = c
    steps = len(history) - 1
    log.info("oxygen: %d cells, %d %s step%s, balance error %.2e, %.1f s", mesh.n, steps,
             "deferred-correction" if system.scheme.deferred else "Newton",
             "" if steps == 1 else "s", balance, seconds)
    flux = cell_flux(mesh, system, blood, c, ox.inlet, geometry.grid.spacing)
    return OxygenField(mesh, c, conc, relative, uptake, power, inflow, dif_in, outflow, sink,
                       float(balance), h, tuple(history), tuple(lin_its), system.scheme.name,
                       flux)


def robot_power(ox, uptake: np.ndarray) -> np.ndarray:
    """Each robot's power [W] from its O2 uptake: efficiency x (energy per glucose / 6) per
    O2 molecule; a plasma-only (relative) run's uptake is per unit inlet concentration and
    is taken at c_in = C_LUNG."""
    scale = 1.0 if ox.red_cells else C_LUNG
    return ox.efficiency * ox.energy_per_glucose / 6.0 * np.asarray(uptake) * scale


def isolated_uptake(diffusivity: float, radius: float) -> float:
    """4 pi D a: an isolated absorbing sphere in still fluid, per unit far concentration."""
    return 4 * math.pi * diffusivity * radius
