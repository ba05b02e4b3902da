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
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Callable

import numpy as np

from .case import Case
from .flow import FlowField, solve_flow
from .geometry import Geometry, build_geometry
from .oxygen import OxygenField, solve_oxygen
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
        return out

    def fields(self) -> dict[str, np.ndarray]:
        """Cell arrays for fields.vti (INTERFACE.md names).  Velocity, pressure and
        concentration are NaN in the cells that are not fluid (``fluid`` = 0), so a viewer
        shows them only where they mean something."""
        g = self.geometry
        fluid = g.fluid_mask()
        arrays = {"fluid": fluid.astype(np.uint8), "robot": g.robot_labels()}
        if self.flow is not None:
            arrays["velocity"] = np.where(fluid[..., None], self.flow.cell_velocity(), np.nan)
            arrays["pressure"] = np.where(fluid, self.flow.pressure, np.nan)
        if self.oxygen is not None:
            arrays["concentration"] = np.where(fluid, self.oxygen.concentration, np.nan)
        return arrays

    def write(self, out_dir: str | Path, *, force: bool = False) -> list[Path]:
        """Write summary.json, fields.vti (output.vtk), surface.stl (output.stl) and figures
        (output.plots) into ``out_dir``, an output folder fvsolver owns
        (:mod:`fvsolver.io.outdir`; ``force``: write into a foreign folder too).  Returns the
        paths written, the manifest last."""
        from .io.outdir import OutputFolder

        return OutputFolder(out_dir, force=force).publish(self.case.to_dict(),
                                                          self.write_files)

    def write_files(self, out_dir: Path) -> list[Path]:
        """The files of :meth:`write`, into the existing folder ``out_dir``."""
        from .io.results import write_json

        out_dir = Path(out_dir)
        written = [write_json(out_dir / "summary.json", self.to_dict())]
        if self.case.output.vtk:
            from .io.vtk import write_vti

            written.append(write_vti(out_dir / "fields.vti", self.geometry.grid, self.fields()))
        if self.case.output.stl:
            from .geometry.surface import export_stl

            written.append(export_stl(self.geometry, out_dir / "surface.stl"))
        if self.case.output.plots:
            from .io import plots

            figures = self.geometry.vessel.figures
            if self.flow is not None and "flow_slice" in figures:
                written.append(plots.flow_figure(self, out_dir / "flow_slice.png"))
            if self.oxygen is not None and "concentration_slice" in figures:
                written.append(plots.concentration_figure(self,
                                                          out_dir / "concentration_slice.png"))
                if "wall_profile" in self.geometry.vessel.figures and self.flow is not None:
                    written.append(plots.wall_profile_figure(self, out_dir / "wall_profile.png"))
        return written


def _flow_key(case: Case) -> tuple:
    """What the geometry and flow depend on: equal keys give the same geometry and flow."""
    return (case.geometry, case.robots, case.grid, case.flow)


def run_case(case: Case, *, progress: Progress | None = None,
             reuse: Summary | None = None, max_memory: int | None = None) -> Summary:
    """Solve one case (no sweep) and return its :class:`Summary`.  Writes nothing.

    ``reuse``: an earlier summary whose geometry and flow inputs are equal to this case's;
    its geometry and flow are taken as they are (sweeps over oxygen or population keys).
    ``max_memory``: refuse (CaseError) a case whose estimated peak memory exceeds it [bytes]
    (None: 80 % of this machine's; :mod:`fvsolver.resources`).
    """
    t0 = time.perf_counter()
    need, limit = check_resources(case, max_memory)
    if reuse is not None and _flow_key(reuse.case) == _flow_key(case):
        geometry, flow = reuse.geometry, reuse.flow
        log.info("geometry and flow reused from the previous sweep point")
        return _with_oxygen(case, geometry, flow, t0, t0, t0, progress)
    geometry = build_geometry(case)
    geometry.fluid_cells  # the cell mask, timed with the geometry
    t1 = time.perf_counter()
    log.info("geometry: %s, grid %s, %d fluid cells, %d robots", geometry.kind,
             "x".join(map(str, geometry.grid.shape)), geometry.fluid_cells,
             len(geometry.robots))
    log.info("memory: estimated peak %s (limit %s)", gb(need), gb(limit))
    flow = None
    if case.flow.model != "none" and geometry.open_ends:
        cb = None if progress is None else (lambda it, res: progress("stokes", it, res))
        flow = solve_flow(geometry, case.flow, callback=cb)
    t2 = time.perf_counter()
    return _with_oxygen(case, geometry, flow, t0, t1, t2, progress)


def _with_oxygen(case, geometry, flow, t0, t1, t2, progress) -> Summary:
    oxygen = None
    if case.oxygen.enabled:
        cb = None if progress is None else (lambda it, res: progress("oxygen", it, res))
        oxygen = solve_oxygen(geometry, flow, case, callback=cb)
    t3 = time.perf_counter()
    timing = {"geometry": t1 - t0, "flow": t2 - t1, "oxygen": t3 - t2, "total": t3 - t0}
    return Summary(case, geometry, flow, oxygen, timing, peak_memory_bytes())


def point_name(point: dict) -> str:
    """Folder name of a sweep point: key=value joined by '_' (last key component only)."""
    parts = []
    for k, v in point.items():
        parts.append(f"{k.split('.')[-1]}={v}")
    return "_".join(parts).replace("/", "-")


def run_sweep(case: Case, *, progress: Progress | None = None,
              max_memory: int | None = None) -> list[tuple[dict, Summary]]:
    """Solve every point of the case's sweep.  All points are checked (resources, geometry)
    before any solve."""
    points = case.sweep_points()
    cases = [case.with_overrides(p) for p in points]
    for c in cases:  # refuse a bad point before any solve
        check_resources(c, max_memory)
        build_geometry(c)
    out = []
    for i, (p, c) in enumerate(zip(points, cases)):
        log.info("sweep point %d/%d: %s", i + 1, len(points), p)
        out.append((p, run_case(c, progress=progress, reuse=out[-1][1] if out else None,
                                max_memory=max_memory)))
    return out


def sweep_row(point: dict, summary: Summary) -> dict:
    """One row of sweep.csv: the swept values, the per-robot uptakes, then the flow results."""
    row = dict(point)
    if summary.oxygen is not None and summary.geometry.robots:
        for k, j in enumerate(summary.oxygen.robot_uptake):
            row[f"uptake_{k}"] = float(j)
        row["uptake_mean"] = float(summary.oxygen.robot_uptake.mean())
        row["balance_relative_error"] = summary.oxygen.balance_relative_error
    if summary.flow is not None:
        f = summary.flow.summary()
        for k in ("flow_rate", "pressure_drop", "pressure_drop_empty", "resistance_ratio"):
            row[k] = f[k]
    return row


def write_sweep(results: list[tuple[dict, Summary]], out_dir: str | Path, *,
                force: bool = False) -> list[Path]:
    """Write sweep.csv, the study figures and runs/<point>/summary.json into the output
    folder ``out_dir`` (as :meth:`Summary.write`)."""
    from .io.outdir import OutputFolder

    cases = {"points": [s.case.to_dict() for _, s in results]}
    return OutputFolder(out_dir, force=force).publish(
        cases, lambda folder: _sweep_files(results, folder))


def _sweep_files(results, out_dir: Path) -> list[Path]:
    from .io.results import write_csv, write_json

    written = [write_csv(out_dir / "sweep.csv", [sweep_row(p, s) for p, s in results])]
    first = results[0][1] if results else None
    if first is not None and first.case.output.plots and first.geometry.robots and \
            first.oxygen is not None:
        from .io.plots import relative_power_figure

        written.append(relative_power_figure(results, out_dir / "relative_power.png"))
    if first is not None and first.case.output.plots and first.oxygen is not None and \
            first.flow is not None and "wall_profile" in first.geometry.vessel.figures:
        from .io.plots import wall_profile_figure

        others = [(point_name(p), s) for p, s in results[1:]]
        written.append(wall_profile_figure(first, out_dir / "wall_profile.png", others))
    for p, s in results:
        d = out_dir / "runs" / point_name(p)
        d.mkdir(parents=True, exist_ok=True)
        written.append(write_json(d / "summary.json", s.to_dict()))
    return written
