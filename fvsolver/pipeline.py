"""case -> geometry -> flow -> oxygen -> post -> result: one forward pass, whatever the
backend and the mode (:mod:`fvsolver.backends`).  No argument parsing and no printing here.

>>> from fvsolver import load_case, run_case
>>> summary = run_case(load_case("cases/capillary.toml", {"robots.theta_deg": 180}))
>>> summary.flow.pressure_drop / summary.flow.pressure_drop_empty
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, replace
from typing import Callable

from .backends import stages_for
from .case import Case
from .resources import check_resources, gb
from .summary import Summary, peak_memory_bytes

log = logging.getLogger(__name__)

Progress = Callable[[str, int, float], None]  # (stage, iteration, relative residual)


@dataclass(frozen=True)
class RunOptions:
    """How a run executes, beside the case's physics: ``max_memory``, the limit of the
    estimated peak memory [bytes] (None: 80 % of this machine's)."""

    max_memory: int | None = None


def flow_key(case: Case) -> tuple:
    """What the geometry and the Stokes flow depend on, but for the mean speed: cases with
    equal keys share one geometry, and their flows are one solution scaled by the speed."""
    return (case.geometry, case.robots, case.grid, case.solver.backend,
            replace(case.flow, mean_speed=1.0, workers=1))


def shared_stages(case: Case, progress: Progress | None = None,
                  max_memory: int | None = None) -> tuple:
    """What the cases of one :func:`flow_key` share: (geometry, flow or None, what the
    backend's oxygen stage may share, such as the oxygen mesh, or None), solved for
    ``case``; :func:`run_case` scales flow and the shared part to each case's speed."""
    stages = stages_for(case, RunOptions(max_memory))
    geometry = stages.geometry(case)
    flow = stages.flow(case, geometry, progress)
    return geometry, flow, stages.shared(case, geometry, flow)


def run_case(case: Case, *, progress: Progress | None = None, given: tuple | None = None,
             max_memory: int | None = None) -> Summary:
    """Solve one case (no sweep) and return its :class:`Summary`.  Writes nothing.

    The forward pass: check the resources, then the stages of the case's backend and mode
    (:func:`fvsolver.backends.stages_for`): geometry, flow, oxygen, post (the wall layer),
    result.  ``given``: (geometry, flow, shared) of :func:`shared_stages` for a case with
    the same :func:`flow_key` (a study's group); flow and shared part are scaled to this
    case's mean speed (Stokes flow is linear in it).  ``max_memory``: refuse (CaseError) a
    case whose estimated peak memory exceeds it [bytes] (None: 80 % of this machine's;
    :mod:`fvsolver.resources`).
    """
    t0 = time.perf_counter()
    need, limit = check_resources(case, max_memory)
    stages = stages_for(case, RunOptions(max_memory))
    if given is None:
        geometry = stages.geometry(case)
        t1 = time.perf_counter()
        log.info("memory: estimated peak %s (limit %s)", gb(need), gb(limit))
        flow = stages.flow(case, geometry, progress)
        shared = None
        seconds = (t1 - t0, time.perf_counter() - t1)
    else:
        geometry, flow, shared = given
        if flow is not None:
            shared = stages.scaled(shared, case.flow.mean_speed / flow.mean_speed)
            flow = flow.scaled_to(case.flow.mean_speed)
        seconds = (0.0, 0.0)
    t2 = time.perf_counter()
    oxygen = None
    if case.oxygen.enabled:
        oxygen = stages.oxygen(case, geometry, flow, shared, progress)
    t3 = time.perf_counter()
    oxygen, post_timing = stages.post(case, geometry, flow, oxygen)
    timing = {"geometry": seconds[0], "flow": seconds[1], "oxygen": t3 - t2, **post_timing,
              "total": time.perf_counter() - t0}
    return stages.result(case, geometry, flow, oxygen, timing, peak_memory_bytes())


def point_name(point: dict) -> str:
    """Folder name of a sweep point: key=value joined by '_' (last key component only)."""
    parts = []
    for k, v in point.items():
        parts.append(f"{k.split('.')[-1]}={v}")
    return "_".join(parts).replace("/", "-")


def check_points(cases, max_memory: int | None = None) -> int:
    """Refuse a study whose point cannot run (CaseError / GeometryError: too large for the
    memory, a geometry that cannot be built) before anything is solved; each geometry and
    flow is checked once.  Returns the largest point's estimated peak memory [bytes]."""
    checked, largest = set(), 0
    for c in cases:
        if (key := flow_key(c)) not in checked:
            largest = max(largest, check_resources(c, max_memory)[0])
            stages_for(c, RunOptions(max_memory)).check_geometry(c)
            checked.add(key)
    return largest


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
