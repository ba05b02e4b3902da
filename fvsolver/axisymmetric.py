"""Axisymmetric mode (``grid.mode = "axisymmetric"``): the oxygen model of
:mod:`fvsolver.oxygen` on the rings of a straight tube without resolved robots.

A straight tube with a Poiseuille inflow and no robots is rotationally symmetric, so its
fields depend on (r, z) only.  The control volumes are rings r_{i-1/2} < r < r_{i+1/2},
z_{k-1/2} < z < z_{k+1/2} of a graded radial grid (:func:`fvsolver.grid.radial_faces`, fine
at the wall where the depleted layer is) and uniform layers along z:

    volume            V_i   = pi (r_{i+1/2}^2 - r_{i-1/2}^2) dz
    radial face       g     = 2 pi r_{i+1/2} dz / (r_{i+1} - r_i),  F = 0 (no radial flow)
    axial face        g     = A_i / dz,  A_i = pi (r_{i+1/2}^2 - r_{i-1/2}^2),
                      F     = Q_i = integral of u(r) 2 pi r dr over the ring, exact for
                              u = 2 U (1 - r^2 / R^2):
                              Q_i = 2 pi U [r^2 - r^4 / (2 R^2)]_{r_{i-1/2}}^{r_{i+1/2}}
    axis (r = 0), wall (r = R): no flux (symmetry; impermeable wall)
    inlet, outlet     as in the voxel mode: c_in at dz / 2 upstream, pure outflow

with cell values at the mid-radius r_i, a second-order discretisation of
(1/r) d/dr (r D dc/dr) on smoothly graded grids.  Distributed sinks use the ring average of
q(x) (:func:`~fvsolver.oxygen.blood.ring_consumption_fraction`: the wall_avoid step is
integrated exactly).  These faces form an :class:`~fvsolver.oxygen.mesh.OxygenMesh`, so the
balance, its Jacobian, the schemes and the Newton / deferred-correction iteration are the
voxel mode's own; the linear systems (2-D, ~1e4-1e5 unknowns) are solved by sparse LU.

The flow is exact: steady Stokes flow in a straight tube with a developed inflow is
Poiseuille's (the voxel mode's Stokes solve converges to it), with pressure drop
8 mu L Q / (pi R^4).  The wall value is extrapolated to r = R from the two outer rings with
zero normal gradient (:func:`fvsolver.post.wall_value`).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, replace

import numpy as np

from .grid import RZGrid
from .linalg.direct import DirectSolver
from .oxygen import build_problem
from .oxygen.assembly import face_matrix
from .oxygen.blood import full_sink_rate, ring_consumption_fraction
from .oxygen.field import balance_terms
from .oxygen.iteration import NumpySpace, iterate
from .oxygen.mesh import OxygenMesh
from .post import wall_value
from .result import FlowTotals, GridInfo, OxygenTotals, Profile, RunResult

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TubeRZ:
    """The geometry of the axisymmetric mode: the tube and its r-z grid."""

    vessel: object
    grid: RZGrid
    radius: float
    length: float
    robots: tuple = ()
    open_ends: bool = True

    @property
    def hydraulic_diameter(self) -> float:
        return 2 * self.radius

    @property
    def fluid_cells(self) -> int:
        return self.grid.n_cells

    @property
    def kind(self) -> str:
        return self.vessel.kind


def build_rz(case) -> TubeRZ:
    return TubeRZ(case.geometry, case.geometry.rz_grid(case), case.geometry.radius,
                  case.geometry.length)


@dataclass(frozen=True)
class PoiseuilleRZ:
    """Exact Poiseuille flow on the rings (module docstring); ``ring_flow`` Q_i [m^3/s]."""

    ring_flow: np.ndarray
    flow_rate: float
    pressure_drop: float
    mean_speed: float
    solved_at: float | None = None

    def scaled_to(self, mean_speed: float) -> "PoiseuilleRZ":
        k = mean_speed / self.mean_speed
        return replace(self, ring_flow=k * self.ring_flow, flow_rate=k * self.flow_rate,
                       pressure_drop=k * self.pressure_drop, mean_speed=mean_speed,
                       solved_at=self.solved_at or self.mean_speed)

    @property
    def pressure_drop_empty(self) -> float:
        return self.pressure_drop

    @property
    def branch_flows(self) -> dict:
        return {}

    def speed(self, r: np.ndarray, radius: float) -> np.ndarray:
        return 2 * self.mean_speed * (1 - (r / radius) ** 2)

    def totals(self) -> FlowTotals:
        return FlowTotals(self.flow_rate, self.flow_rate, self.pressure_drop,
                          self.pressure_drop, 0.0, {}, self.solved_at,
                          model="Poiseuille (exact, axisymmetric)")

    def summary(self) -> dict:
        return self.totals().to_dict()


def poiseuille_rz(geo: TubeRZ, flow_cfg) -> PoiseuilleRZ:
    R, U = geo.radius, flow_cfg.mean_speed
    rf = geo.grid.r_faces
    prim = 2 * math.pi * U * (rf ** 2 - rf ** 4 / (2 * R * R))
    Q = math.pi * R * R * U
    dp = 8 * flow_cfg.viscosity * geo.length * Q / (math.pi * R ** 4)
    return PoiseuilleRZ(np.diff(prim), Q, dp, U)


def rz_mesh(geo: TubeRZ, flow: PoiseuilleRZ | None) -> OxygenMesh:
    """The rings and faces of the module docstring as an OxygenMesh (cell i nz + k)."""
    g = geo.grid
    nr, nz, dz = g.nr, g.nz, g.dz
    ids = np.arange(nr * nz).reshape(nr, nz)
    Q = flow.ring_flow if flow is not None else np.zeros(nr)
    r = g.r
    # radial faces (i, k) -> (i + 1, k), then axial faces (i, k) -> (i, k + 1)
    P_r, N_r = ids[:-1, :].ravel(), ids[1:, :].ravel()
    g_r = np.repeat(2 * math.pi * g.r_faces[1:-1] * dz / np.diff(r), nz)
    P_z, N_z = ids[:, :-1].ravel(), ids[:, 1:].ravel()
    kz = np.tile(np.arange(nz - 1), nr)
    g_z = np.repeat(g.ring_area / dz, nz - 1)
    F_z = np.repeat(Q, nz - 1)
    none_r = np.full(len(P_r), -1)
    UU = np.where(kz >= 1, P_z - 1, -1)
    DD = np.where(kz + 2 <= nz - 1, N_z + 1, -1)
    empty_i, empty_f = np.zeros(0, np.int64), np.zeros(0)
    return OxygenMesh(
        cell_index=ids.ravel(), volume=np.repeat(g.ring_area * dz, nz),
        P=np.concatenate([P_r, P_z]), N=np.concatenate([N_r, N_z]),
        axis=np.concatenate([np.zeros(len(P_r), int), np.full(len(P_z), 2)]),
        g=np.concatenate([g_r, g_z]), F=np.concatenate([np.zeros(len(P_r)), F_z]),
        robot_cell=empty_i, robot_g=empty_f, robot_id=empty_i, robot_c=empty_f,
        dir_cell=ids[:, 0].copy(), dir_g=2 * g.ring_area / dz, dir_F=Q.copy(), dir_w=np.ones(nr),
        out_cell=ids[:, -1].copy(), out_F=Q.copy(), robot_dir=empty_i,
        dir_dir=np.full(nr, -3), UU_P=np.concatenate([none_r, UU]),
        DD_N=np.concatenate([none_r, DD]),
        inlet_face=np.concatenate([np.zeros(len(P_r), bool), kz == 0]),
        component=np.zeros(nr * nz, np.int64), shape=(nr, nz))


def dispersion_matrix(mesh: OxygenMesh, geo: TubeRZ, flow: PoiseuilleRZ | None, k: float,
                      a_rbc: float, D_bound: float = 0.0):
    """Transport of the oxygen bound to red cells, b = F(c) - (1 - h) c (per blood volume):

        J_f = D_b(f) g_f (b_P - b_N),   D_b = k gamma(r) a_rbc^2 [radial faces] + D_bound,

    gamma = 4 U r / R^2 the shear rate of the Poiseuille flow: shear-induced dispersion
    (``oxygen.dispersion`` = k, radial only), and ``oxygen.bound_diffusivity`` = D_bound on
    every face, a model variant (the bound O2 diffusing as if dissolved: with D_bound = D
    an unbuffered upper bound on how fast a robot-free layer drains, docs/veins.md).
    Returns the graph Laplacian with the conductances D_b g."""
    g = geo.grid
    R = geo.radius
    radial = mesh.axis == 0
    r_f = np.repeat(g.r_faces[1:-1], g.nz)  # the radial faces' radii, in mesh order
    G = np.full(len(mesh.P), D_bound) * mesh.g
    if k > 0 and flow is not None:
        G[radial] += k * 4 * flow.mean_speed * r_f / R ** 2 * a_rbc ** 2 * mesh.g[radial]
    return face_matrix(mesh, G, G, np.zeros(mesh.n))


@dataclass(frozen=True)
class RZField:
    """The solved ring field ``c`` (nr, nz) and its balance (the voxel OxygenField's numbers
    that a tube without robots has)."""

    c: np.ndarray
    relative: bool
    inflow: float
    inflow_diffusive: float
    outflow: float
    sink_total: float
    balance_relative_error: float
    hematocrit: float
    newton_residuals: tuple
    linear_iterations: tuple
    scheme: str
    D_eff: float
    q: np.ndarray  # F(c): O2 carried per blood volume, (nr, nz)
    r_faces: np.ndarray
    r: np.ndarray  # ring mid-radii

    @property
    def total_uptake(self) -> float:
        return self.sink_total

    def totals(self, geo: TubeRZ, flow: PoiseuilleRZ | None) -> OxygenTotals:
        """The oxygen part of the run's record (the voxel mode's; no robots)."""
        g = geo.grid
        profiles = None
        if flow is not None:
            w = flow.ring_flow[:, None]
            cup = (w * self.c).sum(axis=0) / w.sum()
            z = tuple(g.z.tolist())
            profiles = {"cup_mixed": Profile(z, tuple(cup.tolist())),
                        "wall": Profile(z, tuple(self.wall().tolist()))}
        return OxygenTotals(self.relative, (), self.inflow, self.inflow_diffusive,
                            self.outflow, self.total_uptake, self.sink_total,
                            self.balance_relative_error, float(self.c.min()),
                            float(self.c.max()), self.hematocrit, self.scheme,
                            tuple(self.newton_residuals), tuple(self.linear_iterations),
                            profiles)

    def wall(self) -> np.ndarray:
        """c at r = R along z, from the two outer rings (module docstring)."""
        R = self.r_faces[-1]
        if len(self.r) < 2:
            return self.c[-1].copy()
        return wall_value(self.c[-1], self.c[-2], R - self.r[-1], R - self.r[-2])


def solve_oxygen_rz(geo: TubeRZ, flow: PoiseuilleRZ | None, case, *, callback=None):
    """The steady O2 field of an axisymmetric case (module docstring)."""
    ox = case.oxygen
    t0 = time.perf_counter()
    mesh = rz_mesh(geo, flow)
    g = geo.grid
    K = None
    pop = case.population
    if pop.count > 0:
        q = ring_consumption_fraction(pop.strategy, g.r_faces[:-1], g.r_faces[1:], geo.radius,
                                      pop.wall_distance, pop.fraction)
        k = full_sink_rate(pop, ox.diffusivity, case.robots.radius)
        K = np.repeat(k * q, g.nz) * mesh.volume
    problem = build_problem(mesh, geo, ox, K, "axisymmetric")
    system, blood, h, D_eff = problem.system, problem.blood, problem.hematocrit, problem.D_eff
    scheme = problem.scheme.name
    if (ox.dispersion > 0 and flow is not None) or ox.bound_diffusivity > 0:
        Lb = dispersion_matrix(mesh, geo, flow, ox.dispersion, ox.rbc_radius,
                               ox.bound_diffusivity)
        # L_b acts on the bound O2 F(c) - (1 - h) c: on q through C, on c through L
        system = system.with_faces(Lb, -(1 - h) * Lb)
    c0 = np.full(mesh.n, ox.inlet)
    c, history = iterate(NumpySpace(system, mesh, blood), c0, DirectSolver(),
                         linear=not ox.red_cells, rtol=ox.rtol, max_steps=ox.max_newton,
                         callback=callback)
    inflow, dif_in, outflow, sink, balance = balance_terms(mesh, system, blood, c, ox.inlet,
                                                           0.0, len(history))
    steps = len(history) - 1
    log.info("oxygen (axisymmetric): %d x %d rings, %d step%s, balance error %.2e, %.1f s",
             g.nr, g.nz, steps, "" if steps == 1 else "s", balance, time.perf_counter() - t0)
    return RZField(c.reshape(g.shape), not ox.red_cells, inflow, dif_in, outflow, sink,
                   balance, h, tuple(history), (steps,), scheme, D_eff,
                   blood.F(c).reshape(g.shape), g.r_faces, g.r)


def run_record(case, geo: TubeRZ, flow, ox: RZField | None, timing: dict,
               peak_memory: int) -> RunResult:
    """The record (summary.json) of an axisymmetric run: the voxel mode's, with the r-z
    grid: shape [rings, 1, layers], spacing [wall ring width, the same, dz], r_faces."""
    g = geo.grid
    w = float(np.diff(g.r_faces)[-1])
    grid = GridInfo((g.nr, 1, g.nz), (w, w, g.dz), (0.0, 0.0, 0.0), g.n_cells, g.n_cells,
                    mode="axisymmetric", r_faces=tuple(g.r_faces.tolist()))
    return RunResult(case.to_dict(), grid, (), None if flow is None else flow.totals(),
                     None if ox is None else ox.totals(geo, flow), timing, peak_memory)


def plane_slice(geo: TubeRZ, flow, ox: RZField) -> dict:
    """The r-z field mirrored onto the plane y = 0 (x = -R..R), with the O2 flux density
    u F(c) - D_eff grad c from the cell values (central differences), for the figures."""
    g = geo.grid
    c = ox.c
    dcdr = np.gradient(c, g.r, axis=0) if g.nr > 1 else np.zeros_like(c)
    dcdz = np.gradient(c, g.z, axis=1) if g.nz > 1 else np.zeros_like(c)
    u = flow.speed(g.r, geo.radius)[:, None] if flow is not None else 0.0
    fz = u * ox.q - ox.D_eff * dcdz
    fr = -ox.D_eff * dcdr

    def mirror(a, sign=1.0):
        return np.concatenate([sign * a[::-1], a], axis=0)

    return {"x": np.concatenate([-g.r[::-1], g.r]), "z": g.z, "y": 0.0, "c": mirror(c),
            "flux_z": mirror(fz), "flux_x": mirror(fr, -1.0),
            "fluid": np.ones((2 * g.nr, g.nz), bool), "robot_centers": np.zeros((0, 3)),
            "robot_radii": np.zeros(0)}


def voxel_fields(geo: TubeRZ, flow, ox: RZField | None, spacing) -> tuple:
    """(voxel grid, cell arrays) of the voxel mode's fields.vti, sampled from the r-z
    solution: c linearly interpolated in (r, z) at each voxel centre (constant beyond the
    outer ring and the end layers), the exact Poiseuille velocity and the linear pressure."""
    from scipy.interpolate import RegularGridInterpolator

    from .grid import VoxelGrid

    R, L, g = geo.radius, geo.length, geo.grid
    grid = VoxelGrid.covering((-R, -R, 0.0), (R, R, L), spacing)
    x, y, z = grid.points()
    r = np.sqrt(x * x + y * y) + 0 * z
    zz = z + 0 * r
    fluid = r < R
    arrays = {"fluid": fluid.astype(np.uint8), "robot": np.full(grid.shape, -1, np.int32)}
    if flow is not None:
        vel = np.zeros(grid.shape + (3,))
        vel[..., 2] = np.where(fluid, flow.speed(np.minimum(r, R), R), np.nan)
        vel[..., :2] = np.where(fluid[..., None], 0.0, np.nan)
        arrays["velocity"] = vel
        arrays["pressure"] = np.where(fluid, flow.pressure_drop * (1 - zz / L), np.nan)
    if ox is not None:
        f = RegularGridInterpolator((g.r, g.z), ox.c, bounds_error=False, fill_value=None)
        pts = np.column_stack([np.clip(r, g.r[0], g.r[-1]).ravel(),
                               np.clip(zz, g.z[0], g.z[-1]).ravel()])
        arrays["concentration"] = np.where(fluid, f(pts).reshape(grid.shape), np.nan)
    return grid, arrays


def write_fields(path, geo: TubeRZ, flow, ox: RZField | None):
    """fields_rz.vtr: the r-z solution itself on a rectilinear grid (x = r, z), cell data."""
    import pyvista as pv

    g = geo.grid
    z_faces = np.arange(g.nz + 1) * g.dz
    mesh = pv.RectilinearGrid(g.r_faces, np.zeros(1), z_faces)
    if flow is not None:
        speed = np.repeat(flow.speed(g.r, geo.radius)[:, None], g.nz, axis=1)
        mesh.cell_data["velocity_z"] = speed.ravel(order="F")
    if ox is not None:
        mesh.cell_data["concentration"] = ox.c.ravel(order="F")
    mesh.save(str(path))
    return path
