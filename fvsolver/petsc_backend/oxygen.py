"""The PETSc backend's oxygen solve: a case's oxygen field on N MPI ranks.

Decomposition.  Each rank owns a slab of x-layers holding about its share of the fluid
cells (:func:`~.comm.balanced_slabs`, from a DMDA's even split).  It builds the geometry of
its slab and of GHOST layers on either side (:meth:`~fvsolver.geometry.Geometry.slab`: the
signed distance is analytic, robots are few) and runs the serial code on it:
:func:`~fvsolver.oxygen.mesh.build_mesh` and :func:`~fvsolver.oxygen.assembly.assemble`,
the same vectorised stencil as the scipy path.  It keeps the rows of the control volumes
whose cell lies in its own layers.  A row reaches the control volumes of its faces and the
limited schemes' far neighbours, and through the wall slivers merged into control volumes
(each into its fluid neighbour of largest aperture) further: on the 0.3 mm half Y-vein a
row of the second rank coupled to a control volume whose cell lay 3 layers outside the
rank's layers.  With GHOST = 2 the slab ended there, merged that sliver elsewhere, and the
2-rank solution missed the serial balance by 8e-10 (within the 1e-8 check, so nothing had
failed; the tests now hold the balance to 1e-10); GHOST = 3 gave the serial rows, and
GHOST = 4 keeps a layer of margin.  Control volumes are numbered as the serial path
numbers them (fluid cells in C order, x slowest: :class:`~.comm.LayerNumbering` with one
kind), so the global solution is the serial one entry by entry.  The rows go into an MPIAIJ
matrix; no rank holds another's rows.

Flow.  The face fluxes come from the rank's slab of the distributed Stokes solution
(:mod:`.stokes`), and the serial path's projection onto divergence-free fluxes on the
control volumes, F <- F + g (phi_P - phi_N) with L phi = -div F, is one distributed
problem: each rank assembles the graph-Laplacian rows of its own control volumes, CG with
the AMG and the constants as null space solves it to the serial tolerance, and each rank
corrects its slab's faces with phi on its slab (ghosts from their owners).  The
right-hand side is made compatible by removing its global mean: one connected fluid
region, as in every shipped vessel (with more, the balance check of rank 0's serial field
fails and says so).

Solver.  Plasma only, the balance is linear.  Still fluid makes the operator symmetric
positive definite (diffusion with Dirichlet faces): conjugate gradients; with flow it is
not, GMRES(30), right preconditioned; both with the AMG of :func:`~.comm.amg` and the
stopping rule ||b - A c|| <= rtol ||b|| on the true residual, as the scipy path; a solve
that stops for any other reason raises ConvergenceError on every rank.  Red cells make it
nonlinear: the serial path's driver on the ranks (:mod:`.newton`): Newton, Newton with
pseudo-transient continuation for the smooth limiter (``vanalbada_smooth``), deferred
correction for the other limited schemes.

Output.  summary.json's numbers (uptakes, boundary fluxes and the O2 balance, c_min and
c_max, the cup-mixed and wall profiles) are reduced over the ranks from each rank's own
layers (:mod:`.reduced`); every rank writes its own piece of ``fields.pvti``.  Rank 0
gathers the solution and builds the serial field only for the files that draw it
(fields.vti, the figures), where it fits.
"""

from __future__ import annotations

import logging
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from .. import walllayer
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
    rank,
    slab_values,
)
from .newton import solve_nonlinear
from .reduced import oxygen_totals, profiles, wall_plane
from .stokes import own_piece

log = logging.getLogger(__name__)


def scheme_of(geometry, case):
    """The case's convection scheme on the voxel grid (:func:`~fvsolver.oxygen.resolve_scheme`)."""
    from ..oxygen import resolve_scheme

    ox = case.oxygen
    return resolve_scheme(ox.scheme, "voxel", ox.red_cells, geometry.vessel.grid_aligned_flow)


def _system(geometry, case, mesh, open_cells=None):
    """(system, carriage model, hematocrit) of the serial path on ``mesh`` of ``geometry``
    (a rank's slab, or the whole grid for rank 0's output), with the distributed robot
    sinks of the population (:func:`~fvsolver.oxygen.build_problem`)."""
    from ..oxygen import build_problem
    from ..oxygen.blood import sink_rate

    ox = case.oxygen
    K = None
    if case.population.count > 0:
        grid = geometry.grid
        x, y, z = (grid.centers(b)[np.unravel_index(mesh.cell_index, grid.shape)[b]]
                   for b in range(3))
        K = sink_rate(case.population, ox.diffusivity, case.robots.radius,
                      -geometry.lumen(x, y, z)) * mesh.volume
    problem = build_problem(mesh, geometry, ox, K, "voxel", open_ends=geometry.open_ends,
                            open_cells=open_cells)
    return problem.system, problem.blood, problem.hematocrit


def _project(mesh, gid, owned, N, case, comm, PETSc):
    """The slab mesh with the distributed projection of its fluxes (module docstring).

    L is singular, with the constants of each connected component as null vectors.  A
    component of the slab that holds no ghost cell lies in the rank's own layers alone: its
    right-hand side loses its own mean, and its first cell is pinned (phi = 0: the row and
    column replaced by the diagonal alone, a change of phi by a constant there, which the
    fluxes do not see).  The components that reach into ghost layers are taken as one
    vessel across the ranks: their right-hand side loses the mean over all of them, and one
    cell of them is pinned on the first rank that has one.  The pinned L is symmetric
    positive definite: CG with the AMG.  (Separate vessels that each cross slabs would leave
    it singular: CG then fails and says so, or the balance check does.)"""
    from ..oxygen.mesh import PROJECTION_RTOL, divergence, graph_laplacian

    n, P, Nb, G, F = mesh.n, mesh.P, mesh.N, mesh.g, mesh.F
    ends = {"dir_cell": mesh.dir_cell, "dir_F": mesh.dir_F, "out_cell": mesh.out_cell,
            "out_F": mesh.out_F}
    rows = np.flatnonzero(owned)
    div = divergence(n, P, Nb, F, ends)[rows]
    mine = owned[P] | owned[Nb]
    scale, dmax = allgather([np.abs(F[mine]).max(initial=0.0), np.abs(div).max(initial=0.0)],
                            comm, PETSc).max(axis=0)
    if dmax <= 1e-14 * max(scale, 1e-300):
        return mesh
    comp = mesh.component
    ncomp = int(comp.max(initial=-1)) + 1
    crossing = np.bincount(comp[~owned], minlength=ncomp) > 0
    c_own = comp[rows]
    cross = crossing[c_own]
    total, count = allsum([div[cross].sum(), cross.sum()], comm, PETSc)
    local_mean = np.bincount(c_own, div, ncomp) / np.maximum(np.bincount(c_own,
                                                                        minlength=ncomp), 1)
    rhs = -(div - np.where(cross, total / max(count, 1), local_mean[c_own]))
    # pins: the first own cell of each local component, one crossing cell on the first rank
    first = np.unique(c_own, return_index=True)
    pin = [i for k, i in zip(*first) if not crossing[k]]
    cand = np.flatnonzero(cross)
    ranks_with = allgather([len(cand) > 0, gid[rows[cand[0]]] if len(cand) else -1], comm,
                           PETSc)
    holders = np.flatnonzero(ranks_with[:, 0] > 0)
    pin_gids = {int(gid[rows[i]]) for i in pin}
    if len(holders):
        pin_gids.add(int(ranks_with[holders[0], 1]))
    L = graph_laplacian(n, P, Nb, G).tocsr()[rows]
    L = L.tocoo()
    cols = gid[L.col]
    keep = ~np.isin(cols, list(pin_gids)) & ~np.isin(gid[rows[L.row]], list(pin_gids))
    pinned_rows = np.flatnonzero(np.isin(gid[rows], list(pin_gids)))
    diag = float(np.abs(L.data).max(initial=1.0))
    import scipy.sparse as sp

    Lp = sp.csr_matrix((np.concatenate([L.data[keep], np.full(len(pinned_rows), diag)]),
                        (np.concatenate([L.row[keep], pinned_rows]),
                         np.concatenate([L.col[keep], rows[pinned_rows]]))), shape=L.shape)
    rhs[pinned_rows] = 0.0
    A = csr_mat(Lp, gid, N, comm, PETSc)
    phi_v, *_ = krylov(A, rhs, "cg", amg(case, True), PROJECTION_RTOL, 500,
                       "flux projection (PETSc CG)", comm, PETSc, slack=10.0)
    phi = slab_values(phi_v, gid, PETSc)
    phi_v.destroy()
    A.destroy()
    return replace(mesh, F=F + G * (phi[P] - phi[Nb]))


def solve_oxygen_petsc(geometry, case, slab_flow=None, gather: bool = False):
    """Solve the oxygen field of ``case`` on every rank of COMM_WORLD, in still fluid or in
    ``slab_flow`` (this rank's :class:`~.stokes.SlabFlow`) (module docstring).  Returns
    (with ``gather`` c in the serial numbering on rank 0, else None; stats, with the totals
    and profiles of summary.json reduced over the ranks (:mod:`.reduced`); this rank's
    piece of fields.pvti; the vein's wall layer, :mod:`fvsolver.walllayer`, or None)."""
    from ..oxygen.mesh import build_mesh

    PETSc = petsc()
    comm = PETSc.COMM_WORLD
    me, size = comm.getRank(), comm.getSize()
    t0 = time.perf_counter()
    ox = case.oxygen
    grid = geometry.grid
    nx, ny, nz = grid.shape
    b = balanced_slabs(geometry, comm, PETSc) if slab_flow is None else slab_flow.bounds
    x0, x1 = int(b[me]), int(b[me + 1])
    lo, hi = max(0, x0 - GHOST), min(nx, x1 + GHOST)
    if slab_flow is not None and (slab_flow.lo, slab_flow.hi) != (lo, hi):
        raise ValueError("the flow's slab is not this rank's oxygen slab")
    slab = geometry.slab(lo, hi)
    mesh = build_mesh(slab, slab_flow, project=False)
    layer = mesh.cell_index // (ny * nz) + lo  # the x-layer of each control volume
    owned = (layer >= x0) & (layer < x1)
    num = LayerNumbering(b, [allsum(np.bincount(layer[owned], minlength=nx), comm, PETSc)],
                         me)
    gid, N = num.numbers(0, layer), num.total
    if slab_flow is not None:
        mesh = _project(mesh, gid, owned, N, case, comm, PETSc)
    # a slab's fluid that runs on into a neighbour's slab is no pocket, whatever the slab
    # holds of its boundaries (a middle slab of the Y-vein cuts a branch between its ends)
    edge = ((layer == lo) & (lo > 0)) | ((layer == hi - 1) & (hi < nx))
    system, blood, _ = _system(geometry, case, mesh, edge)
    rows = np.flatnonzero(owned)
    t_solve = time.perf_counter()
    pc = amg(case, slab_flow is None)
    if ox.red_cells or system.scheme.limited:
        c0 = np.full(mesh.n, ox.inlet)
        c0[system.dead] = 0.0
        method = ("newton-ptc+gmres" if system.scheme.smooth else
                  "deferred-correction+gmres" if system.scheme.limited else "newton+gmres")
        c, history, lin_its, t_setup, t_run = solve_nonlinear(system, mesh, blood, c0, gid,
                                                              rows, N, case, pc, comm, PETSc)
        its, rel = sum(lin_its), history[-1]
    else:
        method = "cg" if slab_flow is None else "gmres"
        A = csr_mat(system.jacobian(blood)[rows], gid, N, comm, PETSc)  # L + K (+ C)
        c, its, rel, t_setup, t_run = krylov(A, system.b[rows], method, pc, ox.rtol,
                                             case.solver.maxiter, f"oxygen (PETSc {method})",
                                             comm, PETSc)
        A.destroy()
        history, lin_its = [1.0, rel], [its]
    t_done = time.perf_counter()
    c_own = c.getArray().copy()
    totals = oxygen_totals(mesh, system, blood, owned, c_own, ox, len(geometry.robots), comm,
                           PETSc)
    own = (np.arange(lo, hi) >= x0) & (np.arange(lo, hi) < x1)
    totals["fluid_cells"] = int(allsum([slab.fluid_mask()[own].sum()], comm, PETSc)[0])
    layer = None
    if slab_flow is not None and geometry.open_ends:
        uz = slab_flow.velocity_faces[2]
        c_slab = slab_values(c, gid, PETSc)
        totals["profiles"] = profiles(geometry, slab, mesh, c_slab,
                                      0.5 * (uz[:, :, :-1] + uz[:, :, 1:]), own, comm, PETSc)
        if walllayer.wanted(case, geometry, slab_flow):
            plane = wall_plane(geometry, slab, mesh, c_slab, slab_flow, x0, x1, comm, PETSc)
            layer = walllayer.solve_wall_layer(geometry, plane, case)
    piece = _piece(slab, mesh, owned, c_own, x0, x1, lo, slab_flow)
    out = None
    if gather:
        scatter, c0 = PETSc.Scatter.toZero(c)
        scatter.scatter(c, c0)
        out = c0.getArray().copy() if me == 0 else None
        for o in (scatter, c0):
            o.destroy()
    c.destroy()
    stats = {"backend": "petsc", "ranks": size, "pc": pc, "method": method,
             "iterations": its, "residual": rel, "history": history,
             "linear_iterations": lin_its, "rows_per_rank": int(len(rows)), "cells": N,
             "seconds": time.perf_counter() - t0, "setup_seconds": t_setup,
             "solve_seconds": t_run, "slabs": [int(v) for v in b], **totals}
    log.info("oxygen (PETSc, %d rank%s): %d unknowns, %s + %s, %d iterations, residual "
             "%.2e; rank 0: slab geometry, projection and assembly %.1f s, preconditioner "
             "setup %.1f s, solve %.1f s, gather %.1f s", size, "s" * (size > 1), N, method,
             pc, its, rel, t_solve - t0, t_setup, t_run,
             time.perf_counter() - t_done)
    return out, stats, piece, layer


def piece_arrays(case) -> dict[str, tuple[str, int]]:
    """{name: (VTK type, components)} of the cell arrays in every piece of fields.pvti:
    fluid and robot, velocity and pressure with flow, concentration with oxygen."""
    out = {"fluid": ("UInt8", 1), "robot": ("Int32", 1)}
    if case.flow.model != "none":
        out.update({"velocity": ("Float64", 3), "pressure": ("Float64", 1)})
    if case.oxygen.enabled:
        out["concentration"] = ("Float64", 1)
    return out


def _piece(slab, mesh, owned, c_own, x0: int, x1: int, lo: int, slab_flow=None):
    """(grid, cell arrays) of this rank's own layers for its piece of fields.pvti: the
    flow's (:func:`~.stokes.flow_piece`) with the concentration added."""
    has_flow = slab_flow is not None and slab_flow.piece is not None
    g, arrays = slab_flow.piece if has_flow else own_piece(slab, lo, x0, x1)
    conc = np.full(arrays["fluid"].shape, np.nan)
    i, j, k = np.unravel_index(mesh.cell_index[owned], slab.grid.shape)
    conc[i - (x0 - lo), j, k] = c_own
    return g, {**arrays, "concentration": conc}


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




def oxygen_field(geometry, case, flow, c: np.ndarray, stats: dict):
    """Rank 0: the serial OxygenField of the gathered solution ``c`` in ``flow`` (the
    gathered FlowField, None in still fluid): uptakes, balance, fluxes, as the scipy path
    reports them."""
    from ..oxygen.field import make_field
    from ..oxygen.mesh import build_mesh

    ox = case.oxygen
    mesh = build_mesh(geometry, flow)
    system, blood, h = _system(geometry, case, mesh)
    return make_field(geometry, mesh, system, blood, c, stats["history"],
                      stats["linear_iterations"], system.D_eff,
                      replace(ox, scheme=scheme_of(geometry, case).name), h, stats["seconds"])
