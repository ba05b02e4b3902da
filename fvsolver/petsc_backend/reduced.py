"""summary.json on the PETSc backend from every rank's own layers: no rank holds the grid.

Every number of summary.json is a sum, a minimum or a maximum over cells, faces or z-layers,
so each rank computes its part on its own x-layers and the parts are reduced over the ranks
(:func:`~.comm.allgather`, :func:`~.comm.allsum`), with the serial path's formulas:

- flow: the flow rates through the end planes and the branches' inlet and outlet sections
  (sums of u_z dx dy over a plane's own faces), the pressure drop from the end layers'
  mean pressures (:func:`fvsolver.flow.flow_field`: sums and counts reduced, then divided);
- oxygen: the uptakes and boundary fluxes (:func:`oxygen_totals`), c_min and c_max, the
  cup-mixed profile (per z-layer sums of u_z and u_z c, :func:`fvsolver.post.cup_sums`) and
  the wall line (:func:`fvsolver.post.wall_samples` on the rank's layers, the inner
  neighbour from its ghost layer; per z-layer the outermost sample wins).

Rank 0 gathers the fields only for the files that draw them (fields.vti, surface.stl, the
figures), and only when they fit (:func:`gather_fits`).
"""

from __future__ import annotations

import numpy as np

from ..oxygen.mesh import dir_inflow
from .comm import allgather, allsum


def gather_fits(case, grid, limit: int | None = None) -> tuple[bool, int]:
    """(whether rank 0 can hold the gathered fields, their estimated size [bytes]): the
    serial field of the whole grid (masks and arrays, ~BOX bytes per box cell, plus the
    oxygen mesh and system, ~OXYGEN bytes per fluid cell) within rank 0's share of this
    machine's limit (the ranks have freed their solvers by then)."""
    from ..resources import BASE, BOX, FITTED_FLUID, OXYGEN, default_limit, mpi_ranks

    fraction = case.geometry.fluid_fraction(case)
    fluid = grid.n_cells * (FITTED_FLUID if fraction is None else fraction)
    need = int(BASE + grid.n_cells * BOX + fluid * OXYGEN)
    limit = default_limit() if limit is None else limit
    return need <= limit / mpi_ranks()[1], need


def flow_totals(geometry, slab, lo: int, x0: int, x1: int, uz, pressure, pcells, conds,
                comm, PETSc) -> tuple[float, float, float, dict]:
    """(flow rate in, out, pressure drop, branch flows) of the whole grid from the slab's
    z-face velocities ``uz`` and pressures (module docstring)."""
    from ..flow import EndCondition

    grid = geometry.grid
    nz = grid.shape[2]
    dA = grid.spacing[0] * grid.spacing[1]
    own = slice(x0 - lo, x1 - lo)
    uz = uz[own]
    cells = pcells[own] & slab.fluid_mask()[own]
    p = pressure[own]
    parts = [uz[:, :, 0].sum() * dA, uz[:, :, nz].sum() * dA]
    layers = (0, 1, nz - 1, nz - 2)
    for k in layers:
        parts += [p[:, :, k][cells[:, :, k]].sum(), cells[:, :, k].sum()]
    ends = [(k, n, m) for k, sections in ((0, geometry.inlet_sections),
                                          (nz, geometry.outlet_sections))
            for n, m in sections.items()]
    names = [n for _, n, _ in ends]
    parts += [uz[:, :, k][m[x0:x1]].sum() * dA for k, _, m in ends]
    tot = allsum(parts, comm, PETSc)
    mean = {k: tot[2 + 2 * i] / tot[3 + 2 * i] for i, k in enumerate(layers)}

    def end(k0, k1, cond: EndCondition):  # as fvsolver.flow._end_pressure
        return cond.pressure if cond.kind == "pressure" else 1.5 * mean[k0] - 0.5 * mean[k1]

    dp = end(0, 1, conds["inlet"]) - end(nz - 1, nz - 2, conds["outlet"])
    branches = {n: float(tot[2 + 2 * len(layers) + i]) for i, n in enumerate(names)}
    return float(tot[0]), float(tot[1]), float(dp), branches


def oxygen_totals(mesh, system, blood, owned, c_own, ox, n_bodies, comm, PETSc) -> dict:
    """Each body's uptake and the boundary fluxes from every rank's own rows, summed over
    the ranks, the O2 balance from them, as the serial field's
    :func:`~fvsolver.oxygen.field.balance_terms` (ConvergenceError on every rank when it
    misses BALANCE_TOL), and c_min, c_max."""
    from ..oxygen.field import checked_balance

    D = system.D_eff
    c = np.zeros(mesh.n)
    c[owned] = c_own  # owned rows in slab order are the rank's contiguous global block
    on_r = owned[mesh.robot_cell]
    up = np.bincount(mesh.robot_id[on_r], D * mesh.robot_g[on_r]
                     * (c[mesh.robot_cell[on_r]] - mesh.robot_c[on_r] * ox.inlet),
                     minlength=max(n_bodies, 1))[:n_bodies]
    on_d, on_o = owned[mesh.dir_cell], owned[mesh.out_cell]
    dif_in = float(np.sum(D * mesh.dir_g[on_d]
                          * (mesh.dir_w[on_d] * ox.inlet - c[mesh.dir_cell[on_d]])))
    conv_in = float(np.sum(dir_inflow(mesh, blood, ox.inlet)[on_d]))
    outflow = float(np.sum(mesh.out_F[on_o] * blood.F(c[mesh.out_cell[on_o]])))
    sink = float(np.sum((system.K * c)[owned]))
    summed = allsum(np.concatenate([up, [dif_in, conv_in, outflow, sink]]), comm, PETSc)
    up, (dif_in, conv_in, outflow, sink) = summed[:-4], summed[-4:]
    inflow = dif_in + conv_in
    balance = checked_balance(inflow, outflow, float(up.sum()), sink,
                              float(-up[up < 0].sum()), 1, "oxygen balance check (PETSc)")
    lo_hi = allgather([-c_own.min(initial=np.inf), c_own.max(initial=-np.inf)], comm,
                      PETSc).max(axis=0)
    return {"uptakes": [float(u) for u in up], "inflow": float(inflow),
            "inflow_diffusive": float(dif_in), "outflow": float(outflow),
            "sink": float(sink), "balance_relative_error": balance,
            "c_min": float(-lo_hi[0]), "c_max": float(lo_hi[1])}


def profiles(geometry, slab, mesh, c_slab, uz_cells, own, comm, PETSc) -> dict | None:
    """summary.json's ``profiles`` (cup-mixed and wall line) of the whole grid from this
    rank's slab: ``c_slab`` per control volume of the slab's mesh (ghosts included),
    ``uz_cells`` the slab's cell-centred u_z, ``own`` the mask of its own x-layers."""
    from ..post import combine_wall_samples, cup_profile, cup_sums, wall_arc, wall_samples

    conc = np.zeros(slab.grid.shape)
    conc.flat[mesh.cell_index] = c_slab
    sums = cup_sums(uz_cells[own], slab.fluid_mask()[own], conc[own])
    zs, cm = cup_profile(geometry, allsum(sums.ravel(), comm, PETSc).reshape(2, -1))
    out = {"cup_mixed": {"s": zs.tolist(), "c": cm.tolist()}}
    if geometry.wall_line is not None:
        mine = wall_samples(slab, conc, own)
        every = allgather(mine.ravel(), comm, PETSc).reshape(-1, *mine.shape)
        s, cw = wall_arc(geometry, combine_wall_samples(every, geometry.wall_line.side))
        out["wall"] = {"s": s.tolist(), "c": cw.tolist()}
    return out


def wall_plane(geometry, slab, mesh, c_slab, slab_flow, x0: int, x1: int, comm, PETSc):
    """The wall layer's :class:`~fvsolver.walllayer.PlaneData` of the whole grid, on every
    rank: each rank puts its own x-layers of the plane's grid rows (c, the fluid mask, the
    x-faces x0 .. x1-1, the last rank also face nx, and the z-faces) into arrays of the
    whole plane, zero elsewhere, and the ranks sum them (a few rows of nx nz values: 2 x
    100 x 640 on the 25 um half Y-vein)."""
    from ..walllayer import PlaneData
    from ..walllayer.path import plane_rows

    nx, _, nz = geometry.grid.shape
    rows = plane_rows(geometry)
    js = [j for j, _ in rows]
    lo = slab_flow.lo
    conc = np.zeros(slab.grid.shape)
    conc.flat[mesh.cell_index] = c_slab
    own = slice(x0 - lo, x1 - lo)
    f1 = x1 + (x1 == nx)  # the x-faces this rank owns: x0 .. x1 - 1, and nx on the last
    parts = [np.zeros((len(js), nx, nz)), np.zeros((len(js), nx, nz)),
             np.zeros((len(js), nx + 1, nz)), np.zeros((len(js), nx, nz + 1))]
    ux, uz = slab_flow.velocity_faces[0], slab_flow.velocity_faces[2]
    parts[0][:, x0:x1] = conc[own][:, js].transpose(1, 0, 2)
    parts[1][:, x0:x1] = slab.fluid_mask()[own][:, js].transpose(1, 0, 2)
    parts[2][:, x0:f1] = ux[x0 - lo:f1 - lo][:, js].transpose(1, 0, 2)
    parts[3][:, x0:x1] = uz[own][:, js].transpose(1, 0, 2)
    total = allsum(np.concatenate([p.ravel() for p in parts]), comm, PETSc)
    out, at = [], 0
    for p in parts:
        out.append(total[at:at + p.size].reshape(p.shape))
        at += p.size
    return PlaneData(tuple(w for _, w in rows), tuple(geometry.grid.centers(1)[js]),
                     out[0], out[1] > 0.5, out[2], out[3])
