"""case -> geometry -> flow -> Summary.  No argument parsing and no printing here.

>>> from fvsolver import load_case, run_case
>>> summary = run_case(load_case("cases/capillary.toml", {"robots.theta_deg": 180}))
>>> summary.flow.pressure_drop / summary.flow.pressure_drop_empty
"""

from __future__ import annotations

import copy
import logging
import resource
import time
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path
from typing import Callable

import numpy as np

from . import axisymmetric
from .case import Case
from .flow import FlowField, solve_flow
from .geometry import Geometry, build_geometry
from .oxygen import OxygenField, build_mesh, solve_oxygen
from .post import oxygen_summary
from .resources import check_resources, gb

log = logging.getLogger(__name__)

Progress = Callable[[str, int, float], None]  # (stage, iteration, relative residual)


def peak_memory_bytes() -> int:
    """Peak resident set of this process plus that of its largest finished child [bytes]
    (getrusage; ``fvsolver bench`` measures the process tree's proportional set size)."""
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return int((own + kids) * 1024)


@dataclass(frozen=True)
class Summary:
    """Everything one run computed; ``to_dict()`` is the content of summary.json."""

    case: Case
    geometry: Geometry
    flow: FlowField | None
    oxygen: OxygenField | None
    timing: dict
    peak_memory: int
    backend: dict | None = None  # the PETSc backend's solver statistics and reduced totals

    def to_dict(self) -> dict:
        """The content of summary.json (built once: the profiles cost a wall search)."""
        return copy.deepcopy(self._dict)

    @cached_property
    def _dict(self) -> dict:
        g = self.geometry
        out = {
            "case": self.case.to_dict(),
            "grid": {"shape": list(g.grid.shape), "spacing": list(g.grid.spacing),
                     "origin": list(g.grid.origin), "fluid_cells": g.fluid_cells,
                     "cells": g.grid.n_cells},
            "robots": [{"index": r.index, "center": list(r.center), "radius": r.radius}
                       for r in g.robots],
            "flow": self.flow.summary() if self.flow is not None else None,
            "oxygen": (oxygen_summary(g, self.flow, self.oxygen)
                       if self.oxygen is not None else None),
            "timing": self.timing,
            "peak_memory": self.peak_memory,
        }
        if self.backend is not None and out["oxygen"] is not None:
            out["oxygen"]["petsc"] = self.backend
        return out

    def fields(self) -> dict[str, np.ndarray]:
        """Cell arrays for fields.vti (docs/interface.md names).  Velocity, pressure,
        concentration and oxygen_flux are NaN in the cells that are not fluid (``fluid`` = 0),
        so a viewer shows them only where they mean something."""
        g = self.geometry
        fluid = g.fluid_mask()
        arrays = {"fluid": fluid.astype(np.uint8), "robot": g.robot_labels()}
        if self.flow is not None:
            arrays["velocity"] = np.where(fluid[..., None], self.flow.cell_velocity(), np.nan)
            arrays["pressure"] = np.where(fluid, self.flow.pressure, np.nan)
        if self.oxygen is not None:
            arrays["concentration"] = np.where(fluid, self.oxygen.concentration, np.nan)
            arrays["oxygen_flux"] = self.oxygen.flux_grid()
        return arrays

    def plane_slice(self) -> dict[str, np.ndarray]:
        """The plane through the axis nearest y = 0 (the robots at theta = 0 and 180 lie in
        it): cell-centre x and z, c and the in-plane O2 flux (z, x components) there, the
        fluid mask and the robots; what the concentration figures draw."""
        g, ox = self.geometry, self.oxygen
        j = g.grid.nearest(1)
        flux = ox.flux_grid()[:, j, :, :]
        return {"x": g.grid.centers(0), "z": g.grid.centers(2), "y": g.grid.centers(1)[j],
                "c": ox.concentration[:, j, :], "flux_z": flux[..., 2],
                "flux_x": flux[..., 0], "fluid": g.fluid_mask()[:, j, :],
                # the spheres, drawn as discs (a shaped body shows as the hole in the fluid)
                "robot_centers": np.array([r.center for r in g.robots
                                           if r.shape is None]).reshape(-1, 3),
                "robot_radii": np.array([r.radius for r in g.robots if r.shape is None])}

    def write(self, out_dir: str | Path, *, force: bool = False) -> list[Path]:
        """Write summary.json, fields.vti (output.vtk), surface.stl (output.stl) and figures
        (output.plots) into ``out_dir``, an output folder fvsolver owns
        (:mod:`fvsolver.io.outdir`; ``force``: write into a foreign folder too).  Returns the
        paths written, the manifest last."""
        from .io.outdir import OutputFolder

        return OutputFolder(out_dir, force=force).publish(self.case.to_dict(),
                                                          self.write_files)

    #: write flow_slice.png (the voxel flow); the axisymmetric mode's flow is exact
    draws_flow = True

    def voxel_fields(self):
        """(voxel grid, cell arrays) of fields.vti."""
        return self.geometry.grid, self.fields()

    def voxel_geometry(self) -> Geometry:
        """The voxel geometry whose fluid surface surface.stl holds."""
        return self.geometry

    def extra_field_files(self, out_dir: Path) -> list[Path]:
        """Field files beside fields.vti (none here)."""
        return []

    def write_files(self, out_dir: Path) -> list[Path]:
        """The files of :meth:`write`, into the existing folder ``out_dir``."""
        from .io.results import write_json

        out_dir = Path(out_dir)
        written = [write_json(out_dir / "summary.json", self.to_dict())]
        if self.case.output.vtk:
            from .io.vtk import write_vti

            written.append(write_vti(out_dir / "fields.vti", *self.voxel_fields()))
            written += self.extra_field_files(out_dir)
        if self.case.output.stl:
            from .geometry.surface import export_stl

            written.append(export_stl(self.voxel_geometry(), out_dir / "surface.stl"))
        if self.case.output.plots:
            from .io import plots

            figures = self.geometry.vessel.figures
            if self.flow is not None and "flow_slice" in figures and self.draws_flow:
                written.append(plots.flow_figure(self, out_dir / "flow_slice.png"))
            if self.oxygen is not None and "concentration_slice" in figures:
                written.append(plots.concentration_figure(self,
                                                          out_dir / "concentration_slice.png"))
                if "wall_profile" in self.geometry.vessel.figures and self.flow is not None:
                    written.append(plots.wall_profile_figure(
                        [(f"strategy {self.case.population.strategy}", self.to_dict())],
                        out_dir / "wall_profile.png", title=profile_title(self.to_dict())))
        return written


@dataclass(frozen=True)
class PetscSummary(Summary):
    """The Summary of a PETSc-backend run on one rank (:mod:`fvsolver.petsc_backend`).
    ``write`` is collective: every rank writes its piece of ``fields.pvti``
    (``fields/piece_<rank>.vti``, its own x-layers: fluid, robot, concentration), then rank
    0 writes the usual files (the gathered fields.vti among them) and the index."""

    piece: tuple | None = None  # (grid, arrays) of this rank's layers

    def write(self, out_dir: str | Path, *, force: bool = False) -> list[Path]:
        from . import petsc_backend
        from .io.outdir import OutputFolder

        folder = OutputFolder(out_dir, force=force)
        vtk = self.case.output.vtk
        if petsc_backend.rank() == 0:
            folder.claim()
        petsc_backend.barrier()
        if vtk:
            petsc_backend.write_piece(out_dir, self.piece)
        petsc_backend.barrier()
        if self.oxygen is None:  # not rank 0
            return []
        keep = petsc_backend.piece_files(self.backend["ranks"]) if vtk else []
        return folder.publish(self.case.to_dict(), self.write_files, keep=keep)

    def extra_field_files(self, out_dir: Path) -> list[Path]:
        from .io.vtk import write_pvti
        from .petsc_backend import PIECE_ARRAYS, piece_files

        b, g = self.backend["slabs"], self.geometry.grid
        pieces = [(g.part((b[r], 0, 0), (b[r + 1], g.shape[1], g.shape[2])), f)
                  for r, f in enumerate(piece_files(len(b) - 1))]
        return [write_pvti(out_dir / "fields.pvti", g, pieces, PIECE_ARRAYS)]


class AxisymmetricSummary(Summary):
    """The Summary of an axisymmetric run (:mod:`fvsolver.axisymmetric`): the same
    summary.json keys (grid.mode = axisymmetric, the r-z grid) and files, with fields.vti
    sampled from the r-z solution onto the voxels of grid.spacing, the r-z field itself as
    fields_rz.vtr, the concentration on the mirrored r-z plane, and no flow figure (the flow
    is the exact Poiseuille profile)."""

    draws_flow = False

    @cached_property
    def _dict(self) -> dict:
        return axisymmetric.summary_dict(self.case, self.geometry, self.flow, self.oxygen,
                                         self.timing, self.peak_memory)

    def voxel_fields(self):
        return axisymmetric.voxel_fields(self.geometry, self.flow, self.oxygen,
                                         self.case.grid.spacing)

    def fields(self) -> dict[str, np.ndarray]:
        return self.voxel_fields()[1]

    def voxel_geometry(self) -> Geometry:
        return build_geometry(self.case)

    def extra_field_files(self, out_dir: Path) -> list[Path]:
        return [axisymmetric.write_fields(out_dir / "fields_rz.vtr", self.geometry, self.flow,
                                          self.oxygen)]

    def plane_slice(self) -> dict[str, np.ndarray]:
        return axisymmetric.plane_slice(self.geometry, self.flow, self.oxygen)


def profile_title(d: dict, name: str | None = None) -> str:
    """The wall-profile figure's title from a summary.json content: case (or study) name
    and the radial spacing (axisymmetric: that of the wall ring)."""
    if d["grid"].get("mode") == "axisymmetric":
        dr, dz = d["grid"]["spacing"][0], d["grid"]["spacing"][2]
        return (f"{name or d['case']['name']}: r-z, wall ring dr = {dr * 1e6:.3g} um, "
                f"dz = {dz * 1e6:.3g} um")
    return f"{name or d['case']['name']}: dx = {d['grid']['spacing'][0] * 1e6:.3g} um"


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
        geometry, flow = build_geometry(case), None
        t_geo = time.perf_counter()
        if case.flow.model != "none":
            flow, slab_flow, flow_stats = petsc_backend.solve_flow_petsc(geometry, case)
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
    stats = piece = None
    if petsc:  # (the case check asks for the oxygen field)
        c, stats, piece = petsc_backend.solve_oxygen_petsc(geometry, case, slab_flow)
        if flow_stats is not None:
            stats["flow"] = flow_stats
        if c is not None:  # rank 0
            oxygen = petsc_backend.oxygen_field(geometry, case, flow, c, stats)
    elif case.oxygen.enabled:
        cb = None if progress is None else (lambda it, res: progress("oxygen", it, res))
        solve = axisymmetric.solve_oxygen_rz if rz else solve_oxygen
        kw = {} if rz else {"mesh": mesh}
        oxygen = solve(geometry, flow, case, callback=cb, **kw)
    t3 = time.perf_counter()
    timing = {"geometry": seconds[0], "flow": seconds[1], "oxygen": t3 - t2, "total": t3 - t0}
    if petsc:
        return PetscSummary(case, geometry, flow, oxygen, timing, peak_memory_bytes(), stats,
                            piece)
    return (AxisymmetricSummary if rz else Summary)(case, geometry, flow, oxygen, timing,
                                                    peak_memory_bytes(), stats)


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
