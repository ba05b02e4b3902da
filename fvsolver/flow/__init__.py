"""Flow stage: Stokes assembly and solve -> :class:`FlowField`."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace

import numpy as np

from ..linalg import SolveInfo, solve_saddle
from ..result import FlowTotals
from .cross_section import axial_coarse_space, cross_section_profile
from .stokes import EndCondition, StokesSystem, assemble_stokes

log = logging.getLogger(__name__)

__all__ = ["FlowField", "solve_flow", "assemble_stokes", "cell_velocity", "cross_section_profile",
           "end_conditions", "flow_field", "system_faces", "EndCondition", "StokesSystem"]


@dataclass(frozen=True)
class FlowField:
    """Steady flow on the grid.

    velocity_faces[a]: face-normal velocity on the faces normal to axis a, shape
    grid.face_shape(a), m/s (0 on non-fluid faces).  pressure: shape grid.shape, Pa, on the
    pressure cells (0 elsewhere; ``pressure_cells`` marks them).
    """

    velocity_faces: tuple
    pressure: np.ndarray
    pressure_cells: np.ndarray
    flow_rate: float  # through the inlet plane [m^3/s]
    outflow_rate: float  # through the outlet plane [m^3/s]
    pressure_drop: float  # mean inlet-plane minus mean outlet-plane pressure [Pa]
    pressure_drop_empty: float  # same vessel without robots, same flow rate [Pa]
    divergence_max: float  # max |discrete div u| over pressure cells [1/s]
    branch_flows: dict
    info: SolveInfo | None
    mean_speed: float = 0.0  # the flow.mean_speed it carries [m/s]
    solved_at: float | None = None  # set when scaled: the mean speed Stokes was solved at

    def scaled_to(self, mean_speed: float) -> "FlowField":
        """This flow at another mean speed.  Steady Stokes flow with the end pressure 0 is
        linear in the data that drive it (the end profile, or the flow rate), so velocity,
        pressure, flow rates and pressure drops all scale by U' / U; the solver record is
        the original solve's (GMRES from x = 0 is homogeneous in the right-hand side: its
        iterates scale exactly, up to rounding)."""
        if mean_speed == self.mean_speed:
            return self
        k = mean_speed / self.mean_speed
        return replace(self, velocity_faces=tuple(k * u for u in self.velocity_faces),
                       pressure=None if self.pressure is None else k * self.pressure,
                       flow_rate=k * self.flow_rate,
                       outflow_rate=k * self.outflow_rate,
                       pressure_drop=k * self.pressure_drop,
                       pressure_drop_empty=k * self.pressure_drop_empty,
                       divergence_max=k * self.divergence_max,
                       branch_flows={n: k * q for n, q in self.branch_flows.items()},
                       mean_speed=mean_speed,
                       solved_at=self.solved_at if self.solved_at else self.mean_speed)

    def cell_velocity(self) -> np.ndarray:
        """Cell-centred velocity, shape grid.shape + (3,): mean of each cell's two faces."""
        return cell_velocity(self.velocity_faces)

    def totals(self, backend: dict | None = None) -> FlowTotals:
        """The flow's part of the run's record (``backend``: a backend's own statistics)."""
        return FlowTotals(self.flow_rate, self.outflow_rate, self.pressure_drop,
                          self.pressure_drop_empty, self.divergence_max,
                          dict(self.branch_flows), self.solved_at, self.info, backend=backend)

    def summary(self) -> dict:
        """summary.json's ``flow`` table."""
        return self.totals().to_dict()


def cell_velocity(velocity_faces) -> np.ndarray:
    """(u_x, u_y, u_z) face arrays -> cell-centred velocity (n0, n1, n2, 3), each component
    the mean of the cell's two faces along it."""
    comps = []
    for a, uf in enumerate(velocity_faces):
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[a] = slice(0, -1)
        hi[a] = slice(1, None)
        comps.append(0.5 * (uf[tuple(lo)] + uf[tuple(hi)]))
    return np.stack(comps, axis=-1)


def _layer_mean(p, cells, fluid, k):
    m = cells[:, :, k] & fluid[:, :, k]
    return float(p[:, :, k][m].mean())


def _end_pressure(p, cells, fluid, k0, k1, cond):
    """Pressure on an end plane: given (pressure end) or extrapolated linearly from the mean
    pressure of the two nearest cell layers (exact for fully developed flow)."""
    if cond.kind == "pressure":
        return cond.pressure
    return 1.5 * _layer_mean(p, cells, fluid, k0) - 0.5 * _layer_mean(p, cells, fluid, k1)


def empty_pressure_drop(geometry, flow_cfg, flow_rate):
    """Pressure drop of the same vessel without its robots, on the same grid, at the same
    flow rate (the reference of the resistance ratio).

    A straight tube without robots is solved exactly by the z-invariant field (see
    :mod:`fvsolver.flow.stokes`), so there dp0 = G L with G = mu Q / sum(phi) dx dy from the
    2-D cross-section problem; any other vessel is solved again without its robots, with
    the same end conditions (a profile end carries the same flow rate).
    """
    empty = geometry.without_robots()
    if geometry.vessel.straight_tube:
        _, phi_flux = cross_section_profile(empty, 0, flow_rate)
        return flow_cfg.viscosity * flow_rate / phi_flux * geometry.length
    log.info("stokes: solving the vessel again without its robots (empty-vessel drop)")
    return solve_flow(empty, flow_cfg).pressure_drop


def end_conditions(geometry, flow_cfg) -> dict:
    """{'inlet': EndCondition, 'outlet': EndCondition} of ``flow_cfg``: a profile end carries
    the discrete fully developed profile of its plane at the case's flow rate (a 2-D
    problem on the plane alone, :meth:`~fvsolver.geometry.Geometry.end_plane`)."""
    nz = geometry.grid.shape[2]
    conds = {}
    for end, kind, k, area in (("inlet", flow_cfg.inlet, 0, geometry.inlet_area),
                               ("outlet", flow_cfg.outlet, nz, geometry.outlet_area)):
        if kind == "profile":
            prof, _ = cross_section_profile(geometry.end_plane(k), 0 if k == 0 else 1,
                                            flow_cfg.mean_speed * area)
            conds[end] = EndCondition("profile", prof)
        else:
            conds[end] = EndCondition("pressure", pressure=0.0)
    return conds


def solve_flow(geometry, flow_cfg, *, callback=None, saddle=solve_saddle) -> FlowField:
    """Solve the flow of ``flow_cfg`` (a :class:`~fvsolver.case.FlowConfig`) in ``geometry``.
    ``saddle``: the saddle-point solve, :func:`fvsolver.linalg.solve_saddle` or one with its
    signature and result (a backend's own linear algebra)."""
    grid = geometry.grid
    h = np.asarray(grid.spacing)
    mu = flow_cfg.viscosity
    if flow_cfg.model == "poiseuille":
        return _poiseuille(geometry, flow_cfg)
    conds = end_conditions(geometry, flow_cfg)
    system = assemble_stokes(geometry, mu, conds["inlet"], conds["outlet"])
    # Scaled unknowns: momentum rows / mu, pressure q = p / (mu s), continuity rows * s with
    # s = 1 / h_min, so every row of the residual is in units of (m/s) / m^2.
    s = 1.0 / h.min()
    B = -s * system.D
    A_scaled = [a / mu for a in system.A]
    rhs = np.concatenate([system.f / mu, -s * system.g])
    Z, T = axial_coarse_space(geometry, system, conds["inlet"], conds["outlet"])
    log.info("stokes: %d velocity + %d pressure unknowns", sum(system.sizes), B.shape[0])
    x, info = saddle(A_scaled, B, rhs, rtol=flow_cfg.rtol,
                           maxiter=flow_cfg.maxiter, callback=callback,
                           coarse=(Z, T * (s * s * mu)), workers=flow_cfg.workers,
                           masks=system.unknown_masks(grid))
    n_u = sum(system.sizes)
    u = x[:n_u]
    div = system.D @ u - system.g
    faces = system_faces(system, grid, u)
    pressure = np.zeros(grid.shape)
    pressure.flat[system.cell_index] = x[n_u:] * mu * s
    pcells = np.zeros(grid.shape, bool)
    pcells.flat[system.cell_index] = True
    return flow_field(geometry, flow_cfg, conds, faces, pressure, pcells,
                      float(np.abs(div).max()) if div.size else 0.0, info)


def system_faces(system: StokesSystem, grid, u: np.ndarray) -> list[np.ndarray]:
    """Per axis the face-velocity array of the unknowns ``u`` (in the system's order) and
    the system's Dirichlet faces."""
    cuts = np.cumsum([0] + list(system.sizes))
    faces = []
    for a in range(3):
        arr = np.zeros(grid.face_shape(a))
        arr.flat[system.face_index[a]] = u[cuts[a]:cuts[a + 1]]
        kidx, kval = system.known[a]
        arr.flat[kidx] = kval
        faces.append(arr)
    return faces


def flow_field(geometry, flow_cfg, conds, faces, pressure, pcells, divergence_max, info,
               pressure_drop_empty=None) -> FlowField:
    """The FlowField of solved face velocities and pressures: flow rates through the end
    planes and the branches' inlet and outlet sections, the pressure drop, and the empty-vessel drop
    (given, or :func:`empty_pressure_drop`)."""
    grid = geometry.grid
    nz = grid.shape[2]
    h = grid.spacing
    fluid = geometry.fluid_mask()
    dA = h[0] * h[1]
    q_in = float(faces[2][:, :, 0].sum() * dA)
    q_out = float(faces[2][:, :, nz].sum() * dA)
    dp = (_end_pressure(pressure, pcells, fluid, 0, 1, conds["inlet"])
          - _end_pressure(pressure, pcells, fluid, nz - 1, nz - 2, conds["outlet"]))
    dp0 = pressure_drop_empty
    if dp0 is None:
        dp0 = empty_pressure_drop(geometry, flow_cfg, q_in) if geometry.robots else dp
    branches = {name: float(faces[2][:, :, k][section].sum() * dA)
                for k, sections in ((0, geometry.inlet_sections), (nz, geometry.outlet_sections))
                for name, section in sections.items()}
    log.info("stokes: %d iterations, residual %.2e, Q = %.4e m^3/s, dp = %.4e Pa",
             info.iterations, info.residual, q_in, dp)
    return FlowField(tuple(faces), pressure, pcells, q_in, q_out, float(dp), float(dp0),
                     divergence_max, branches, info, flow_cfg.mean_speed)


def _poiseuille(geometry, flow_cfg) -> FlowField:
    """The exact profile u_z = 2U (1 - r^2/R^2) on the z-faces of a straight tube (no solve);
    the pressure is the exact linear field p = G (L - z), G = 8 mu U / R^2."""
    grid = geometry.grid
    R, U, mu = geometry.vessel.radius, flow_cfg.mean_speed, flow_cfg.viscosity
    x, y, z = grid.points(2)
    r2 = x * x + y * y
    uz = np.broadcast_to(np.where(r2 < R * R, 2 * U * (1 - r2 / (R * R)), 0.0),
                         grid.face_shape(2)).copy()
    uz[~geometry.fluid_mask(2)] = 0.0
    faces = (np.zeros(grid.face_shape(0)), np.zeros(grid.face_shape(1)), uz)
    G = 8 * mu * U / (R * R)
    xc, yc, zc = grid.points()
    fluid = geometry.fluid_mask()
    pressure = np.where(fluid, G * (geometry.length - zc), 0.0)
    q = math.pi * R * R * U
    dp = G * geometry.length
    return FlowField(faces, pressure, fluid.copy(), q, q, dp, dp, 0.0, {}, None, U)
