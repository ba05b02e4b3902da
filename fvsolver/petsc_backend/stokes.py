"""The PETSc backend's Stokes solve: the scipy path's MAC system, assembled by slabs.

Assembly.  Each rank runs :func:`~fvsolver.flow.assemble_stokes` on its slab with GHOST
layers (pockets are not dropped: a slab's connectivity is not the vessel's) and keeps the
rows of the unknowns on its own layers: u_x on its x-face layers, u_y, u_z and p on its
cell layers.  Every row of the scaled saddle-point system of :func:`~fvsolver.flow.
solve_flow`,

    K = [ A / mu   B^T ]      B = -s D,  s = 1 / h_min,
        [ B        0   ]

couples unknowns one layer away at most, so the slab holds all of its columns; they are
numbered by :class:`~.comm.LayerNumbering` (rank, then u_x, u_y, u_z, p, then layer).
The profile ends' fully developed profiles are 2-D problems on the end planes, which every
rank solves whole (:func:`~fvsolver.flow.end_conditions`).

Solver.  GMRES (right preconditioned, restart 30: the preconditioner is a fixed linear
map, so the flexible variant's second basis is not needed) on K with PCFIELDSPLIT, type Schur,
factorization UPPER: the block upper-triangular preconditioner of the scipy path,

    p = S_hat^{-1} r_p  (PETSc's Schur complement is -B A^{-1} B^T, so S_hat^{-1} is minus
                         the scipy path's),   u = A_hat^{-1} (r_u - B^T p),

A_hat^{-1} one V-cycle of PETSc's GAMG or hypre BoomerAMG on the velocity block (the
`solver.pc` key), and the pressure block applied by a Python PC (:class:`SchurPC`):

    S_hat^{-1} = diag( B diag(A)^{-1} B^T )^{-1} + Z T^{-1} Z^T,

with Z the piecewise-constant pressures of the pieces of each z-layer (its connected
components in the (x, y) plane: one per layer in a tube, one per branch below a Y-junction)
and T the Poiseuille chain between them, T_ij = -c_f / (h_z^2 dx dy) for a piece f of the
z-face plane joining pieces i and j, with its conductance c_f = sum_f(phi) dx dy / mu of
the plane's fully developed flow (-lap_xy phi = 1 on the plane's z-faces; the in-plane
operator of A[2] is distributed like A and solved by CG with the same AMG to 1e-10; a
profile end plane adds its profile's conductance, a pressure end 2 c_f to the piece it
bounds): the scipy path's coarse space, its pieces labelled across the slabs
(:mod:`.coarse`).  Z^T r is a per-piece sum reduced over the ranks; every rank holds T
(pieces x pieces) and its LU.  Measured on the 100 um half Y-vein: 54-55 iterations on 1, 2
and 3 ranks (the scipy path 54), 89-91 with whole z-layers.  The stopping rule is the
scipy path's: the true residual ||b - K x|| <= rtol ||b||, checked after the solve;
otherwise ConvergenceError on every rank.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

from ..errors import ConvergenceError
from ..flow import (
    EndCondition,
    FlowField,
    assemble_stokes,
    cell_velocity,
    empty_pressure_drop,
    end_conditions,
    flow_field,
    solve_flow,
    system_faces,
)
from ..flow.cross_section import plane_operator
from ..linalg import SolveInfo
from ..linalg.saddle import coarse_lu
from .coarse import piece_chain
from .comm import (
    GHOST,
    LayerNumbering,
    allgather,
    allsum,
    amg,
    balanced_slabs,
    csr_mat,
    krylov,
    petsc,
    slab_values,
    true_residual,
)
from .reduced import flow_totals

log = logging.getLogger(__name__)

PLANE_RTOL = 1e-10  # the plane solutions' CG tolerance (they enter only the preconditioner)
RESTART = 30


@dataclass(frozen=True)
class SlabFlow:
    """This rank's slab (with ghosts) and its face velocities, what build_mesh reads, and
    ``piece``: its own x-layers' cell arrays for fields.pvti (:func:`flow_piece`)."""

    lo: int
    hi: int
    velocity_faces: tuple
    bounds: np.ndarray  # every rank's slab (:func:`~.comm.balanced_slabs`)
    piece: tuple | None = None


def flow_piece(slab, lo: int, x0: int, x1: int, faces: tuple, pressure: np.ndarray) -> tuple:
    """(grid, arrays) of the rank's own layers x0 <= i < x1 for fields.pvti: fluid, robot,
    velocity (the mean of each cell's two faces, ``faces`` with the profile ends' given
    velocities, as the serial field's cell_velocity) and pressure, both NaN outside the
    fluid as in fields.vti."""
    g, arrays = own_piece(slab, lo, x0, x1)
    own, fluid = slice(x0 - lo, x1 - lo), arrays["fluid"].astype(bool)
    return g, {**arrays, "velocity": np.where(fluid[..., None], cell_velocity(faces)[own],
                                              np.nan),
               "pressure": np.where(fluid, pressure[own], np.nan)}


def own_piece(slab, lo: int, x0: int, x1: int) -> tuple:
    """(grid, {fluid, robot}) of the rank's own layers x0 <= i < x1 of its slab (first
    layer ``lo``): what every piece of fields.pvti holds."""
    own = slice(x0 - lo, x1 - lo)
    g = slab.grid.part((x0 - lo, 0, 0), (x1 - lo, slab.grid.shape[1], slab.grid.shape[2]))
    return g, {"fluid": slab.fluid_mask()[own].astype(np.uint8),
               "robot": slab.robot_labels()[own]}


class SchurPC:
    """petsc4py Python PC on the pressure block: -(diag^{-1} r + Z T^{-1} Z^T r)."""

    def __init__(self, sinv, layer, T_lu, comm, PETSc):
        self.sinv, self.layer, self.T_lu = sinv, layer, T_lu
        self.comm, self.PETSc, self.n = comm, PETSc, T_lu.shape[0]

    def apply(self, pc, x, y):
        r = x.getArray(readonly=True)
        zr = allsum(np.bincount(self.layer, r, self.n), self.comm, self.PETSc)
        y.setArray(-(self.sinv * r + self.T_lu.solve(zr)[self.layer]))


def _slab_conditions(conds: dict, lo: int, hi: int) -> dict:
    return {end: EndCondition("profile", c.values[lo:hi]) if c.kind == "profile" else c
            for end, c in conds.items()}


def _plane_solutions(geometry, slab_system, lo, numbering_z, owned_z, pc, comm,
                     PETSc) -> tuple[np.ndarray, np.ndarray]:
    """phi of -lap_xy phi = 1 on every plane of z-face unknowns (the module docstring), on
    the rank's own ones: (their indices into the slab's u_z unknowns, phi there)."""
    nz = geometry.grid.shape[2]
    L = plane_operator(slab_system, nz)
    layer = slab_system.face_index[2] // ((geometry.grid.shape[1]) * (nz + 1)) + lo
    gid = numbering_z.numbers(0, layer)
    rows = np.flatnonzero(owned_z)
    A = csr_mat(L[rows], gid, numbering_z.total, comm, PETSc)
    phi, *_ = krylov(A, np.ones(len(rows)), "cg", pc, PLANE_RTOL, 1000,
                     "Stokes plane solutions (PETSc CG)", comm, PETSc)
    out = phi.getArray().copy()
    phi.destroy()
    A.destroy()
    return rows, out


def _solve_fieldsplit(K, rhs, n_u_own, start, schur, case, comm, PETSc):
    """GMRES + PCFIELDSPLIT (Schur, upper) of the module docstring; (x, its, residual)."""
    n_own = K.getLocalSize()[0]
    is_u = PETSc.IS().createStride(n_u_own, first=start, step=1, comm=comm)
    is_p = PETSc.IS().createStride(n_own - n_u_own, first=start + n_u_own, step=1, comm=comm)
    ksp = PETSc.KSP().create(comm=comm)
    ksp.setOptionsPrefix("fvsolver_stokes_")
    opts = PETSc.Options("fvsolver_stokes_")
    for key, value in (("fieldsplit_u_ksp_type", "preonly"),
                       ("fieldsplit_u_pc_type", amg(case, True)),
                       ("fieldsplit_p_ksp_type", "preonly"),
                       ("fieldsplit_p_pc_type", "none")):
        opts[key] = value
    ksp.setOperators(K)
    ksp.setType("gmres")  # the preconditioner is linear and fixed (V-cycles, preonly)
    ksp.setPCSide(PETSc.PC.Side.RIGHT)
    ksp.setGMRESRestart(RESTART)
    ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
    ksp.setTolerances(rtol=case.flow.rtol, atol=0.0, max_it=case.flow.maxiter)
    pc = ksp.getPC()
    pc.setType("fieldsplit")
    pc.setFieldSplitIS(("u", is_u), ("p", is_p))
    pc.setFieldSplitType(PETSc.PC.CompositeType.SCHUR)
    pc.setFieldSplitSchurFactType(PETSc.PC.SchurFactType.UPPER)
    pc.setFieldSplitSchurPreType(PETSc.PC.SchurPreType.A11)
    ksp.setFromOptions()
    ksp.setUp()
    sub = pc.getFieldSplitSubKSP()[1].getPC()
    sub.setType("python")
    sub.setPythonContext(schur)
    b = K.createVecLeft()
    b.setArray(rhs)
    x = K.createVecRight()
    ksp.solve(b, x)
    its = ksp.getIterationNumber()
    rel = true_residual(K, x, b)
    for o in (ksp, is_u, is_p, b):
        o.destroy()
    if not rel <= case.flow.rtol * 1.0001:
        x.destroy()
        raise ConvergenceError("Stokes (PETSc GMRES + fieldsplit)", its, float(rel),
                               case.flow.rtol)
    return x, its, float(rel)


def solve_flow_petsc(geometry, case, gather: bool = False):
    """Solve the Stokes flow of ``case`` on every rank of COMM_WORLD (module docstring).
    Returns (the flow's totals on every rank: a FlowField without fields, from
    :func:`~.reduced.flow_totals`; this rank's SlabFlow; stats; with ``gather`` the whole
    FlowField on rank 0, else None)."""
    PETSc = petsc()
    comm = PETSc.COMM_WORLD
    me = comm.getRank()
    t0 = time.perf_counter()
    cfg = case.flow
    grid = geometry.grid
    nx, ny, nz = grid.shape
    h = np.asarray(grid.spacing)
    mu, s = cfg.viscosity, 1.0 / h.min()
    bounds = balanced_slabs(geometry, comm, PETSc)
    x0, x1 = int(bounds[me]), int(bounds[me + 1])
    lo, hi = max(0, x0 - GHOST), min(nx, x1 + GHOST)
    slab = geometry.slab(lo, hi)
    if cfg.model == "poiseuille":  # the exact profile: no solve, each rank its own slab
        mine = solve_flow(slab, cfg)  # (its totals are the exact ones, the slab's or not)
        full = solve_flow(geometry, cfg) if gather and me == 0 else None
        piece = flow_piece(slab, lo, x0, x1, mine.velocity_faces, mine.pressure)
        stats = {"ranks": comm.getSize(), "slabs": [int(v) for v in bounds],
                 "fluid_cells": _fluid_cells(slab, lo, x0, x1, comm, PETSc)}
        return (_totals_only(mine), SlabFlow(lo, hi, mine.velocity_faces, bounds, piece),
                stats, full)
    conds = end_conditions(geometry, cfg)
    sc = _slab_conditions(conds, lo, hi)
    system = assemble_stokes(slab, mu, sc["inlet"], sc["outlet"], drop_pockets=False)
    # the layer of every slab unknown, per kind u_x, u_y, u_z, p
    layers = []
    for a in range(3):
        fs = slab.grid.face_shape(a)
        layers.append(system.face_index[a] // (fs[1] * fs[2]) + lo)
    layers.append(system.cell_index // (ny * nz) + lo)
    n_layers = [nx + 1, nx, nx, nx]
    probe = LayerNumbering(bounds, [np.zeros(n) for n in n_layers], me)  # ownership only
    counts = np.concatenate([np.bincount(layers[t][probe.owned(t, layers[t])], minlength=n)
                             for t, n in enumerate(n_layers)])
    counts = np.split(allsum(counts, comm, PETSc), np.cumsum(n_layers)[:-1])
    num = LayerNumbering(bounds, counts, me)
    gid = np.concatenate([num.numbers(t, layers[t]) for t in range(4)])
    owned = np.concatenate([num.owned(t, layers[t]) for t in range(4)])
    n_u = sum(system.sizes)
    A_s = sp.block_diag([a / mu for a in system.A], format="csr")
    B = (-s * system.D).tocsr()
    rows = np.flatnonzero(owned)
    n_u_own = int(owned[:n_u].sum())
    rhs = np.concatenate([system.f / mu, -s * system.g])[rows]
    K = csr_mat(sp.bmat([[A_s, B.T], [B, None]], format="csr")[rows], gid, num.total, comm,
                PETSc)
    t_asm = time.perf_counter()
    # the pressure block's preconditioner
    dinv = 1.0 / A_s.diagonal()
    p_own = rows[n_u_own:] - n_u
    schur_diag = np.asarray(B[p_own].multiply(B[p_own]) @ dinv).ravel()
    schur_diag[schur_diag == 0] = 1.0
    del A_s, B, dinv  # the slab's copies: PETSc holds the rows now
    num_z = LayerNumbering(bounds, [counts[2]], me)  # the u_z unknowns alone
    phi_rows, phi = _plane_solutions(geometry, system, lo, num_z,
                                     owned[n_u - system.sizes[2]:n_u], amg(case, True),
                                     comm, PETSc)

    T, p_piece = piece_chain(geometry, slab, system, lo, x0, x1, phi_rows, phi, conds, comm,
                             PETSc)
    T_lu = coarse_lu(T * (s * s * mu))
    schur = SchurPC(1.0 / schur_diag, p_piece, T_lu, comm, PETSc)
    t_setup = time.perf_counter()
    x, its, rel = _solve_fieldsplit(K, rhs, n_u_own, num.kind_start(0), schur, case, comm,
                                    PETSc)
    t_solve = time.perf_counter()
    x_slab = slab_values(x, gid, PETSc)  # this slab's unknowns, ghosts included
    faces = tuple(system_faces(system, slab.grid, x_slab[:n_u]))
    div = (system.D[p_own] @ x_slab[:n_u]) - system.g[p_own]
    div_max = float(allgather([np.abs(div).max(initial=0.0)], comm, PETSc).max())
    K.destroy()
    uz = faces[2].copy()  # with the profile ends' given velocities, as the serial field
    for end, k in (("inlet", 0), ("outlet", nz)):
        if sc[end].kind == "profile":
            uz[:, :, k] = sc[end].values
    pressure, pcells = np.zeros(slab.grid.shape), np.zeros(slab.grid.shape, bool)
    pressure.flat[system.cell_index] = x_slab[n_u:] * (mu * s)
    pcells.flat[system.cell_index] = True
    q_in, q_out, dp, branches = flow_totals(geometry, slab, lo, x0, x1, uz, pressure,
                                            pcells, conds, comm, PETSc)
    piece = flow_piece(slab, lo, x0, x1, (faces[0], faces[1], uz), pressure)
    del pressure, pcells, x_slab, uz
    dp0 = dp
    if geometry.robots and geometry.vessel.straight_tube:  # the 2-D problem of one plane
        dp0 = empty_pressure_drop(geometry.end_plane(0), cfg, q_in)
    elif geometry.robots:  # collective: the vessel again without its robots
        dp0 = solve_flow_petsc(geometry.without_robots(), case)[0].pressure_drop
    info = SolveInfo("gmres+fieldsplit-schur(%s)" % amg(case, True), its, rel, cfg.rtol,
                     t_setup - t_asm, t_solve - t_setup)
    flow = FlowField((), None, None, q_in, q_out, dp, float(dp0), div_max, branches, info,
                     cfg.mean_speed)
    if not gather:  # (the gathered FlowField says it)
        log.info("stokes: %d iterations, residual %.2e, Q = %.4e m^3/s, dp = %.4e Pa", its,
                 rel, q_in, dp)
    full = _gather_flow(geometry, case, conds, system, num, owned, layers, x, mu * s,
                        div_max, info, dp0, comm, PETSc) if gather else None
    x.destroy()
    stats = {"iterations": its, "residual": rel, "unknowns": num.total,
             "ranks": comm.getSize(), "slabs": [int(v) for v in bounds],
             "fluid_cells": _fluid_cells(slab, lo, x0, x1, comm, PETSc),
             "rows_per_rank": int(len(rows)), "assembly_seconds": t_asm - t0,
             "setup_seconds": t_setup - t_asm, "solve_seconds": t_solve - t_setup}
    log.info("stokes (PETSc, %d ranks): %d unknowns, GMRES + fieldsplit(%s), %d iterations, "
             "residual %.2e; rank 0: assembly %.1f s, setup %.1f s, solve %.1f s",
             comm.getSize(), num.total, amg(case, True), its, rel, t_asm - t0,
             t_setup - t_asm, t_solve - t_setup)
    return flow, SlabFlow(lo, hi, faces, bounds, piece), stats, full


def _fluid_cells(slab, lo: int, x0: int, x1: int, comm, PETSc) -> int:
    """The whole grid's fluid cells: each rank's own layers, summed."""
    return int(allsum([slab.fluid_mask()[x0 - lo:x1 - lo].sum()], comm, PETSc)[0])


def _totals_only(flow: FlowField) -> FlowField:
    return replace(flow, velocity_faces=(), pressure=None, pressure_cells=None)


def _gather_flow(geometry, case, conds, system, num, owned, layers, x, p_scale, div_max,
                 info, dp0, comm, PETSc):
    """Rank 0: the serial FlowField of the solution x (gathered with the global flat index
    of every unknown from its owner); None elsewhere."""
    grid = geometry.grid
    fshape = [grid.face_shape(a) for a in range(3)]
    where = []
    cut = np.cumsum([0] + list(system.sizes) + [len(system.cell_index)])
    for t in range(4):
        flat = system.face_index[t] if t < 3 else system.cell_index
        shape = fshape[t] if t < 3 else grid.shape
        stride = shape[1] * shape[2]  # the slab's layers are the grid's, offset
        glob = flat % stride + layers[t] * stride
        where.append(glob[owned[cut[t]:cut[t + 1]]])
    wvec = x.duplicate()
    wvec.setArray(np.concatenate(where).astype(float))
    scatter, w0 = PETSc.Scatter.toZero(wvec)
    scatter.scatter(wvec, w0)
    flat_all = w0.getArray().copy() if comm.getRank() == 0 else None
    scatter.scatter(x, w0)
    x_all = w0.getArray().copy() if comm.getRank() == 0 else None
    for o in (scatter, w0, wvec):
        o.destroy()
    if comm.getRank() != 0:
        return None
    faces = [np.zeros(s) for s in fshape]
    pressure = np.zeros(grid.shape)
    pcells = np.zeros(grid.shape, bool)
    for r in range(len(num.bounds) - 1):
        for t in range(4):
            a = num.kind_start(t, r)
            b = a + int(num.own[r, t])
            idx = flat_all[a:b].astype(np.int64)
            if t < 3:
                faces[t].flat[idx] = x_all[a:b]
            else:
                pressure.flat[idx] = x_all[a:b] * p_scale
                pcells.flat[idx] = True
    for end, k in (("inlet", 0), ("outlet", grid.shape[2])):
        if conds[end].kind == "profile":
            faces[2][:, :, k] = conds[end].values
    return flow_field(geometry, case.flow, conds, faces, pressure, pcells, div_max, info,
                      pressure_drop_empty=dp0)
