"""case -> geometry -> flow -> Summary.  No argument parsing and no printing here.

>>> from fvsolver import load_case, run_case
>>> summary = run_case(load_case("cases/capillary.toml", {"robots.theta_deg": 180}))
>>> summary.flow.pressure_drop / summary.flow.pressure_drop_empty
"""

from __future__ import annotations

import logging
import time
from dataclasses import replace
from typing import Callable

from . import axisymmetric, walllayer
from .case import Case
from .flow import solve_flow
from .geometry import Geometry, build_geometry
from .oxygen import build_mesh, solve_oxygen
from .resources import check_resources, gb
from .summary import (
    AxisymmetricSummary,
    PetscSummary,
    Summary,
    peak_memory_bytes,
)

log = logging.getLogger(__name__)

Progress = Callable[[str, int, float], None]  # (stage, iteration, relative residual)


def flow_key(case: Case) -> tuple:
    """What the geometry and the Stokes flow depend on, but for the mean speed: cases with
    equal keys share one geometry, and their flows are one solution scaled by the speed."""
    return (case.geometry, case.robots, case.grid,
            replace(case.flow, mean_speed=1.0, workers=1))


def solve_geometry_and_flow(case: Case, progress: Progress | None = None):
    """(geometry, flow or None, seconds for each): the first two stages of a run."""
    t0 = time.perf_counter()
    if case.grid.mode == "axisymmetric":
        geometry = axisymmetric.build_rz(case)
        flow = (axisymmetric.poiseuille_rz(geometry, case.flow)
                if case.flow.model != "none" else None)
        log.info("geometry: %s (axisymmetric), %d x %d rings", geometry.kind,
                 *geometry.grid.shape)
        return geometry, flow, (time.perf_counter() - t0, 0.0)
    geometry = build_geometry(case)
    geometry.fluid_cells  # the cell mask, timed with the geometry
    t1 = time.perf_counter()
    log.info("geometry: %s, grid %s, %d fluid cells, %d robots", geometry.kind,
             "x".join(map(str, geometry.grid.shape)), geometry.fluid_cells,
             len(geometry.robots))
    flow = None
    if case.flow.model != "none" and geometry.open_ends:
        cb = None if progress is None else (lambda it, res: progress("stokes", it, res))
        flow = solve_flow(geometry, case.flow, callback=cb)
    return geometry, flow, (t1 - t0, time.perf_counter() - t1)


def shared_stages(case: Case, progress: Progress | None = None) -> tuple:
    """What the cases of one :func:`flow_key` share: (geometry, flow or None, oxygen mesh or
    None), solved for ``case``.  The oxygen stage's mesh (control volumes, faces, projected
    fluxes) depends on the geometry and the flow only, and linearly on the flow, so a group
    builds it once (for the 3-D scipy solver) and :func:`run_case` scales it with the flow."""
    geometry, flow, _ = solve_geometry_and_flow(case, progress)
    mesh = None
    if case.oxygen.enabled and case.grid.mode != "axisymmetric" and \
            case.solver.backend == "scipy":
        mesh = build_mesh(geometry, flow)
    return geometry, flow, mesh


def run_case(case: Case, *, progress: Progress | None = None, given: tuple | None = None,
             max_memory: int | None = None) -> Summary:
    """Solve one case (no sweep) and return its :class:`Summary`.  Writes nothing.

    ``given``: (geometry, flow, oxygen mesh) of :func:`shared_stages` for a case with the same
    :func:`flow_key` (a study's group); flow and mesh are scaled to this case's mean speed
    (Stokes flow is linear in it).  ``max_memory``: refuse (CaseError) a case whose estimated
    peak memory exceeds it [bytes] (None: 80 % of this machine's; :mod:`fvsolver.resources`).
    """
    t0 = time.perf_counter()
    need, limit = check_resources(case, max_memory)
    petsc = case.solver.backend == "petsc"
    mesh = None
    slab_flow = flow_stats = None
    if petsc:  # each rank voxelizes only its slab (fvsolver.petsc_backend)
        from . import petsc_backend

        t1 = time.perf_counter()
        geometry, flow, flow_full = build_geometry(case), None, None
        gather = _petsc_gathers(case, geometry, max_memory)
        t_geo = time.perf_counter()
        if case.flow.model != "none":
            flow, slab_flow, flow_stats, flow_full = petsc_backend.solve_flow_petsc(
                geometry, case, gather)
        seconds = (t_geo - t1, time.perf_counter() - t_geo)
    elif given is not None:
        geometry, flow, mesh = given
        if flow is not None:
            if mesh is not None:
                mesh = mesh.scaled(case.flow.mean_speed / flow.mean_speed)
            flow = flow.scaled_to(case.flow.mean_speed)
        seconds = (0.0, 0.0)
    else:
        geometry, flow, seconds = solve_geometry_and_flow(case, progress)
        log.info("memory: estimated peak %s (limit %s)", gb(need), gb(limit))
    t2 = time.perf_counter()
    oxygen = None
    rz = case.grid.mode == "axisymmetric"
    stats = piece = gathered = layer = None
    if petsc and not case.oxygen.enabled:  # flow only: the Stokes totals of the ranks
        stats = {"flow": flow_stats, "fluid_cells": flow_stats["fluid_cells"],
                 "ranks": flow_stats["ranks"], "slabs": flow_stats["slabs"]}
        piece = slab_flow.piece
        if flow_full is not None:  # rank 0, gathered for the files that draw the fields
            gathered = Summary(case, geometry, flow_full, None, {}, 0)
    elif petsc:
        c, stats, piece, layer = petsc_backend.solve_oxygen_petsc(geometry, case, slab_flow,
                                                                  gather)
        if flow_stats is not None:
            stats["flow"] = flow_stats
        if layer is not None:  # the wall layer, solved on every rank from the ranks' plane
            stats["profiles"]["wall_layer"] = layer.profile()
            stats["wall_layer"] = layer.summary()
        if c is not None:  # rank 0, gathered for the files that draw the fields
            field = petsc_backend.oxygen_field(geometry, case, flow_full, c, stats)
            gathered = Summary(case, geometry, flow_full, replace(field, wall_layer=layer),
                               {}, 0)
    elif case.oxygen.enabled:
        cb = None if progress is None else (lambda it, res: progress("oxygen", it, res))
        solve = axisymmetric.solve_oxygen_rz if rz else solve_oxygen
        kw = {} if rz else {"mesh": mesh}
        oxygen = solve(geometry, flow, case, callback=cb, **kw)
    t3 = time.perf_counter()
    timing = {"geometry": seconds[0], "flow": seconds[1], "oxygen": t3 - t2}
    if petsc and layer is not None:
        timing["wall_layer"] = layer.seconds  # (inside the oxygen stage's time)
    if oxygen is not None and not rz and walllayer.wanted(case, geometry, flow):
        layer = walllayer.solve_wall_layer(
            geometry, walllayer.plane_data(geometry, flow, oxygen.concentration), case)
        if layer is not None:
            oxygen = replace(oxygen, wall_layer=layer)
            timing["wall_layer"] = layer.seconds
        t3 = time.perf_counter()
    timing["total"] = t3 - t0
    if petsc:
        return PetscSummary(case, geometry, flow, None, timing, peak_memory_bytes(), stats,
                            piece, gathered)
    return (AxisymmetricSummary if rz else Summary)(case, geometry, flow, oxygen, timing,
                                                    peak_memory_bytes(), stats)


def _petsc_gathers(case: Case, geometry: Geometry, max_memory: int | None) -> bool:
    """Whether rank 0 gathers the fields of a PETSc run: when the output draws them
    (fields.vti, surface.stl, figures) and they fit; said once when they do not."""
    from . import petsc_backend

    if not (case.output.vtk or case.output.stl or case.output.plots):
        return False
    fits, need = petsc_backend.gather_fits(case, geometry.grid, max_memory)
    if not fits and petsc_backend.rank() == 0:
        log.warning("output: fields.vti, surface.stl and the slice figures need the whole grid "
                    "on rank 0 (an estimated %s, more than its share of this machine): "
                    "written are summary.json%s and the figures drawn from it", gb(need),
                    ", the pieces of fields.pvti" if case.output.vtk else "")
    return fits


def point_name(point: dict) -> str:
    """Folder name of a sweep point: key=value joined by '_' (last key component only)."""
    parts = []
    for k, v in point.items():
        parts.append(f"{k.split('.')[-1]}={v}")
    return "_".join(parts).replace("/", "-")


def check_points(cases, max_memory: int | None = None) -> None:
    """Refuse a study whose point cannot run (CaseError / GeometryError: too large for the
    memory, a geometry that cannot be built) before anything is solved; each geometry and
    flow is checked once."""
    checked = set()
    for c in cases:
        if (key := flow_key(c)) not in checked:
            check_resources(c, max_memory)
            if c.grid.mode != "axisymmetric":
                build_geometry(c)
            checked.add(key)


def run_sweep(case: Case, *, progress: Progress | None = None,
              max_memory: int | None = None) -> list[tuple[dict, Summary]]:
    """Solve every point of the case's sweep in this process, one Stokes solve per
    :func:`flow_key` (the study engine, :mod:`fvsolver.study`, does the same on Dask and
    writes as it goes).  All points are checked (resources, geometry) before any solve."""
    points = case.sweep_points()
    cases = [case.with_overrides(p) for p in points]
    check_points(cases, max_memory)
    shared: dict = {}
    out = []
    for i, (p, c) in enumerate(zip(points, cases)):
        log.info("sweep point %d/%d: %s", i + 1, len(points), p)
        key = flow_key(c)
        if key not in shared:
            shared[key] = shared_stages(c, progress)
        out.append((p, run_case(c, progress=progress, given=shared[key],
                                max_memory=max_memory)))
    return out


def sweep_row(point: dict, summary: dict | None, error: str | None = None) -> dict:
    """One row of sweep.csv from a point's summary.json content: the swept values, the
    per-robot uptakes, then the flow results (or the error of a failed point)."""
    row = dict(point)
    if summary is None:
        row["error"] = error
        return row
    ox, flow = summary.get("oxygen"), summary.get("flow")
    if ox is not None and ox["robots"]:
        uptakes = [r["uptake"] for r in ox["robots"]]
        row.update({f"uptake_{k}": u for k, u in enumerate(uptakes)})
        row["uptake_mean"] = sum(uptakes) / len(uptakes)
        row["balance_relative_error"] = ox["balance_relative_error"]
    if flow is not None:
        for k in ("flow_rate", "pressure_drop", "pressure_drop_empty", "resistance_ratio"):
            row[k] = flow[k]
    return row
