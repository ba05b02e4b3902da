"""The PETSc backend: the oxygen field of a still-fluid case solved on N MPI ranks.

    mpiexec -n N fvsolver run CASE.toml --set solver.backend='"petsc"'

Decomposition.  A DMDA over the voxel grid (processes only along x) decides which slab of
x-layers each rank owns.  Each rank builds the geometry of its slab and of GHOST layers on
either side (:meth:`~fvsolver.geometry.Geometry.slab`: the signed distance is analytic,
robots are few) and runs the serial code on it: :func:`~fvsolver.oxygen.mesh.build_mesh`
and :func:`~fvsolver.oxygen.assembly.assemble`, the same vectorised stencil as the scipy
path.  It keeps the rows of the control volumes whose cell lies in its own layers: their
faces, and the wall slivers merged into them, lie within one layer of the slab, and the
limited schemes' far neighbours within two, so GHOST = 2 layers hold everything a row
needs.  Control volumes are numbered as the serial path numbers them (fluid cells in C
order, x slowest), so rank r owns one contiguous block of rows and the global solution is
the serial one entry by entry: a ghost cell's global number is the fluid count of the
layers before its own (an allgather of one count per layer) plus its rank in its layer.
The rows go into an MPIAIJ matrix; no rank holds another's rows.

Solver.  Still fluid makes the operator symmetric positive definite (diffusion with
Dirichlet faces): conjugate gradients with PETSc's GAMG (or hypre BoomerAMG), the stopping
rule ||b - A c|| <= rtol ||b|| on the true (unpreconditioned) residual, as the scipy path;
a solve that stops for any other reason raises ConvergenceError on every rank.

Output.  Rank 0 gathers the solution and builds the serial field (uptakes, balance,
fluxes) for the summary and VTK files; that needs the whole grid on rank 0 and holds only
where it fits.  Flow (Stokes, the flux projection), red cells and the parallel .pvti
writer are not on this backend yet: such cases are refused by name.
"""

from __future__ import annotations

import logging
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..errors import ConvergenceError
from .comm import GHOST, allsum, petsc, rank, slabs

log = logging.getLogger(__name__)







def _plasma_system(geometry, case):
    """(mesh, system, scheme) of the still-fluid plasma problem on ``geometry`` (a rank's
    slab, or the whole grid for rank 0's output): the serial path's mesh and assembly."""
    from ..oxygen import SCHEMES, auto_scheme
    from ..oxygen.assembly import assemble
    from ..oxygen.blood import Plasma
    from ..oxygen.mesh import build_mesh

    ox = case.oxygen
    scheme = SCHEMES[auto_scheme(False, geometry.vessel.grid_aligned_flow)
                     if ox.scheme == "auto" else ox.scheme]
    mesh = build_mesh(geometry, None)
    system = assemble(mesh, scheme, ox.diffusivity, Plasma(), ox.inlet, np.zeros(mesh.n),
                      geometry.open_ends)
    return mesh, system, scheme






def solve_oxygen_petsc(geometry, case):
    """Solve the oxygen field of a still-fluid ``case`` on every rank of COMM_WORLD (module
    docstring).  Returns (c in the serial numbering on rank 0, None elsewhere; stats)."""
    from ..oxygen.blood import Plasma

    PETSc = petsc()
    comm = PETSc.COMM_WORLD
    me, size = comm.getRank(), comm.getSize()
    t0 = time.perf_counter()
    ox = case.oxygen
    grid = geometry.grid
    nx = grid.shape[0]
    b = slabs(grid.shape, comm, PETSc)
    x0, x1 = int(b[me]), int(b[me + 1])
    lo, hi = max(0, x0 - GHOST), min(nx, x1 + GHOST)
    slab = geometry.slab(lo, hi)
    mesh, system, _ = _plasma_system(slab, case)
    # global numbering: fluid count of every x-layer, from the layers each rank owns
    layer = np.bincount(mesh.cell_index // (grid.shape[1] * grid.shape[2]), minlength=hi - lo)
    mine = np.zeros(nx)
    mine[x0:x1] = layer[x0 - lo:x1 - lo]
    counts = allsum(mine, comm, PETSc).astype(np.int64)
    first = np.concatenate([[0], np.cumsum(counts)])  # global number of each layer's first
    local_first = np.concatenate([[0], np.cumsum(layer)])
    li = mesh.cell_index // (grid.shape[1] * grid.shape[2])  # slab layer of each CV
    gid = np.arange(mesh.n) - local_first[li] + first[li + lo]
    owned = (li + lo >= x0) & (li + lo < x1)
    rows = np.flatnonzero(owned)
    n_own, N = len(rows), int(first[-1])
    A_loc = system.jacobian(Plasma())[rows].tocsr()  # L + K (+ C for non-linear_only)
    A_loc.sort_indices()
    cols = gid[A_loc.indices].astype(PETSc.IntType)
    A = PETSc.Mat().createAIJ(size=((n_own, N), (n_own, N)),
                              csr=(A_loc.indptr.astype(PETSc.IntType), cols, A_loc.data),
                              comm=comm)
    A.assemble()
    rhs = A.createVecLeft()
    rhs.setArray(system.b[rows])
    c = A.createVecRight()
    t_solve = time.perf_counter()
    ksp = PETSc.KSP().create(comm=comm)
    ksp.setOperators(A)
    ksp.setType("cg")
    ksp.getPC().setType(case.solver.pc)
    ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
    ksp.setTolerances(rtol=ox.rtol, atol=0.0, max_it=case.solver.maxiter)
    ksp.setFromOptions()
    ksp.setUp()
    t_setup = time.perf_counter()
    ksp.solve(rhs, c)
    t_done = time.perf_counter()
    reason, its = ksp.getConvergedReason(), ksp.getIterationNumber()
    r = rhs.duplicate()
    A.mult(c, r)
    r.aypx(-1.0, rhs)
    rel = r.norm() / max(rhs.norm(), 1e-300)
    if reason <= 0 or not rel <= ox.rtol * 1.0001:
        raise ConvergenceError("oxygen (PETSc CG)", its, float(rel), ox.rtol)
    c_own = c.getArray().copy()
    totals = _reduced_totals(mesh, system, owned, c_own, ox, len(geometry.robots), comm,
                             PETSc)
    piece = _piece(slab, mesh, owned, c_own, x0, x1, lo)
    scatter, c0 = PETSc.Scatter.toZero(c)
    scatter.scatter(c, c0)
    out = c0.getArray().copy() if me == 0 else None
    for o in (scatter, c0, r, rhs, c, A, ksp):
        o.destroy()
    stats = {"backend": "petsc", "ranks": size, "pc": case.solver.pc, "iterations": its,
             "residual": float(rel), "rows_per_rank": int(n_own), "cells": N,
             "seconds": time.perf_counter() - t0, "setup_seconds": t_setup - t_solve,
             "solve_seconds": t_done - t_setup, "slabs": [int(v) for v in b], **totals}
    log.info("oxygen (PETSc, %d rank%s): %d unknowns, CG + %s, %d iterations, residual "
             "%.2e; rank 0: slab geometry and assembly %.1f s, preconditioner setup %.1f s, "
             "solve %.1f s, gather %.1f s", size, "s" * (size > 1), N, case.solver.pc, its,
             rel, t_solve - t0, t_setup - t_solve, t_done - t_setup, time.perf_counter() - t_done)
    return out, stats, piece


PIECE_ARRAYS = {"fluid": ("UInt8", 1), "robot": ("Int32", 1), "concentration": ("Float64", 1)}


def _piece(slab, mesh, owned, c_own, x0: int, x1: int, lo: int):
    """(grid, cell arrays) of this rank's own layers for its piece of fields.pvti."""
    sl = slice(x0 - lo, x1 - lo)
    fluid = slab.fluid_mask()[sl]
    conc = np.full(fluid.shape, np.nan)
    i, j, k = np.unravel_index(mesh.cell_index[owned], slab.grid.shape)
    conc[i - (x0 - lo), j, k] = c_own
    g = slab.grid.part((x0 - lo, 0, 0), (x1 - lo, slab.grid.shape[1], slab.grid.shape[2]))
    return g, {"fluid": fluid.astype(np.uint8), "robot": slab.robot_labels()[sl],
               "concentration": conc}


def piece_files(ranks: int) -> list[str]:
    return [f"fields/piece_{r}.vti" for r in range(ranks)]


def write_piece(out: Path, piece) -> None:
    """Write this rank's piece into ``out`` under a temporary name, then rename it."""
    import os

    from ..io.vtk import write_vti

    rel = piece_files(rank() + 1)[-1]
    target = Path(out) / rel
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.stem}.tmp-{os.getpid()}.vti")
    try:
        write_vti(tmp, *piece)
        os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)




def _reduced_totals(mesh, system, owned, c_own, ox, n_bodies, comm, PETSc) -> dict:
    """Each body's uptake and the box inflow from every rank's own rows, summed over the
    ranks (no rank needs the whole field), and the O2 balance from them; ConvergenceError
    on every rank when it misses BALANCE_TOL (the check the serial field makes)."""
    from ..oxygen import BALANCE_TOL

    c = np.zeros(mesh.n)
    c[owned] = c_own  # owned rows in slab order are the rank's contiguous global block
    on_r = owned[mesh.robot_cell]
    up = np.bincount(mesh.robot_id[on_r], ox.diffusivity * mesh.robot_g[on_r]
                     * (c[mesh.robot_cell[on_r]] - mesh.robot_c[on_r] * ox.inlet),
                     minlength=max(n_bodies, 1))[:n_bodies]
    on_d = owned[mesh.dir_cell]
    inflow = float(np.sum(ox.diffusivity * mesh.dir_g[on_d]
                          * (mesh.dir_w[on_d] * ox.inlet - c[mesh.dir_cell[on_d]])))
    summed = allsum(np.concatenate([up, [inflow]]), comm, PETSc)
    up, inflow = summed[:-1], float(summed[-1])
    scale = max(abs(inflow), float(np.abs(up).sum()), 1e-300)
    balance = (inflow - float(up.sum())) / scale
    if not abs(balance) <= BALANCE_TOL:
        raise ConvergenceError("oxygen balance check (PETSc)", 1, abs(balance), BALANCE_TOL)
    return {"uptakes": [float(u) for u in up], "inflow": inflow,
            "balance_relative_error": balance}


def oxygen_field(geometry, case, c: np.ndarray, stats: dict):
    """Rank 0: the serial OxygenField of the gathered solution ``c`` (uptakes, balance,
    fluxes, as the scipy path reports them)."""
    from ..oxygen.blood import Plasma
    from ..oxygen.field import make_field

    ox = case.oxygen
    mesh, system, scheme = _plasma_system(geometry, case)
    return make_field(geometry, mesh, system, Plasma(), c, [1.0, stats["residual"]],
                      [stats["iterations"]], ox.diffusivity, replace(ox, scheme=scheme.name),
                      0.0, stats["seconds"])
