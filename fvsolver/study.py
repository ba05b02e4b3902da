"""Studies: the points of a sweep as tasks on dask.distributed, written as they finish.

    plan        the sweep's points, each with its resolved case and that case's hash
    groups      points with equal :func:`~fvsolver.pipeline.flow_key` share one geometry and
                one Stokes solve, scaled to each point's mean speed (Stokes is linear in it)
    tasks       per group a flow task; per point an oxygen task that depends on it, so Dask
                ships a group's flow to a worker once, not once per point
    writing     each finished point's summary.json (with its case hash) is written in place
                atomically by the driver as it arrives; sweep.csv, the study figures and
                study.json are rebuilt from the points on disk at the end
    resuming    a point whose stored hash equals its case's is not solved again (``force``
                recomputes); a failed point is recorded in sweep.csv with its error, the
                others go on

The engine is Dask: a ``LocalCluster`` of ``jobs`` worker processes with one thread each on
this machine, or an existing cluster at ``scheduler``.  Points run with ``flow.workers = 1``
when several run at once (the numbers do not depend on it: the saddle product sums its
pieces in a fixed order).  The driver keeps only the rows of sweep.csv, never a point's
fields.  Local workers are killed by the kernel if the driver dies (PR_SET_PDEATHSIG).
"""

from __future__ import annotations

import json
import logging
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

from .case import Case
from .cluster import client, collect, local_workers, say_how_long
from .errors import CaseError
from .io.outdir import OutputFolder, case_hash
from .io.results import write_csv, write_json, write_npz
from .pipeline import (
    check_points,
    flow_key,
    point_name,
    run_case,
    shared_stages,
    sweep_row,
)
from .resources import solve_seconds
from .study_files import capillary_files, cell_robot_files, vein_files

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Point:
    name: str  # folder under runs/
    values: dict  # swept dotted key -> value
    case: Case
    hash: str  # of the resolved case

    @property
    def file(self) -> str:
        return f"runs/{self.name}/summary.json"

    @property
    def slice_file(self) -> str:
        return f"runs/{self.name}/slice.npz"


@dataclass(frozen=True)
class StudyResult:
    rows: list  # sweep.csv rows, in sweep order
    points: int
    computed: int  # solved in this run
    reused: int  # finished in an earlier run (stored hash matched)
    failed: int
    stokes_solves: int
    seconds: float
    written: list


def plan(case: Case) -> list[Point]:
    points = []
    for values in case.sweep_points():
        c = case.with_overrides(values)
        points.append(Point(point_name(values), values, c, case_hash(c.to_dict())))
    return points


# ---- tasks (run on the workers) ----------------------------------------------------------

def _flow_task(case: Case):
    """A group's geometry, flow (None without flow) and oxygen mesh, solved at this case's
    speed (:func:`~fvsolver.pipeline.shared_stages`)."""
    return shared_stages(case)


def _point_task(shared, case: Case, digest: str) -> tuple[dict, dict | None]:
    """One point's summary.json content, from its group's geometry and flow, and (for the
    study's panel figures) its plane slice."""
    summary = run_case(case, given=shared)
    d = summary.to_dict()
    d["case_hash"] = digest
    sl = summary.plane_slice() if case.output.plots and summary.oxygen is not None else None
    return d, sl


#: a study of this many points says so before resolving them (10 000 points: ~45 s)
PLAN_SAY = 1000


def _say_how_long(groups: dict, stored: dict, workers: int, where: str) -> None:
    """The study's estimated time (:func:`~fvsolver.resources.solve_seconds`: one flow per
    group, the oxygen of every point left), said before it starts."""
    total = 0.0
    for members in groups.values():
        flow, oxygen = solve_seconds(members[0].case)
        total += flow + oxygen * sum(p.name not in stored for p in members)
    say_how_long(total / workers, where)


def stored_summary(path: Path, digest: str) -> dict | None:
    """The summary.json at ``path`` if it holds the case hash ``digest`` (a finished point
    of this very case), else None."""
    try:
        d = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return d if d.get("case_hash") == digest else None


def single_process(case: Case, parallel: bool) -> Case:
    """The case as a task runs it: without multigrid helper processes when several tasks
    run at once (the numbers do not depend on it)."""
    return replace(case, flow=replace(case.flow, workers=1)) if parallel else case


class Progress:
    """Points done / total, failures, elapsed and ETA: a tqdm bar on a terminal, log lines
    otherwise, nothing when quiet."""

    def __init__(self, total: int, done: int, quiet: bool, unit: str = "point"):
        self.total, self.done, self.failed, self.t0 = total, done, 0, time.perf_counter()
        self.unit = unit
        self.bar = None
        if not quiet and sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=done, unit=unit, file=sys.stderr)
        self.quiet = quiet

    def __call__(self, name: str, ok: bool):
        self.done += 1
        self.failed += not ok
        if self.bar is not None:
            self.bar.set_postfix_str(f"{self.failed} failed")
            self.bar.update()
        elif not self.quiet:
            log.info("%d/%d %ss (%s %s), %d failed, %.0f s", self.done, self.total,
                     self.unit, name, "done" if ok else "FAILED", self.failed,
                     time.perf_counter() - self.t0)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def run_study(case: Case, out_dir: str | Path, *, jobs: int | None = None,
              scheduler: str | None = None, force: bool = False,
              max_memory: int | None = None, quiet: bool = False,
              compare: str | Path | None = None) -> StudyResult:
    """Solve and write every point of ``case``'s sweep into ``out_dir`` (module docstring).
    Bad input (any point) is refused before anything is solved or written.  ``compare``:
    the folder of another capillary study, whose relative_power.csv is drawn beside this
    one's in ``power_vs_<its name>_<layout>.png``."""
    t0 = time.perf_counter()
    folder = OutputFolder(out_dir, force=force)
    other = _compared(compare)
    if (n := len(case.sweep_points())) >= PLAN_SAY:  # ~3 ms a point (resolved, hashed)
        log.info("study: %d points: resolving and checking each before any solve", n)
    points = plan(case)
    largest = check_points([p.case for p in points], max_memory)
    stored = {} if force or not folder.path.is_dir() else {
        p.name: d for p in points if (d := stored_summary(folder.path / p.file, p.hash))}
    rows = {p.name: sweep_row(p.values, d) for p, d in
            ((p, stored.get(p.name)) for p in points) if d is not None}
    todo = [p for p in points if p.name not in stored]
    # groups over all the points, so a group's flow is always solved at its first point's
    # speed, whatever is left to do: a resumed study gives the same numbers to the last bit
    groups: dict = {}
    for p in points:
        groups.setdefault(flow_key(p.case), []).append(p)
    groups = {k: m for k, m in groups.items() if any(p.name not in stored for p in m)}
    jobs = local_workers(jobs, len(todo), 0 if scheduler else largest, max_memory)
    parallel = bool(scheduler) or jobs > 1
    where = scheduler or f"{jobs} local worker{'s' * (jobs > 1)}"

    def say_plan():  # said once the cluster answers (a scheduler that does not: one line)
        log.info("study: %d points, %d finished before, %d to solve in %d flow groups on %s",
                 len(points), len(stored), len(todo), len(groups), where)
        if todo:
            _say_how_long(groups, stored, 1 if scheduler else jobs, where)

    progress = Progress(len(points), len(stored), quiet)
    stokes = 0
    if not todo:
        say_plan()
    if todo:
        with client(jobs, scheduler) as dask:
            say_plan()
            folder.claim()
            futures = {}

            def run(c):
                return single_process(c, parallel)

            for i, members in enumerate(groups.values()):
                shared = dask.submit(_flow_task, run(members[0].case), key=f"flow-{i}")
                stokes += members[0].case.flow.model == "stokes"
                for p in members:
                    if p.name not in stored:
                        futures[dask.submit(_point_task, shared, run(p.case), p.hash,
                                              key=f"point-{p.name}")] = p
                del shared  # released once its points are done

            def done(p, result):
                d, sl = result
                if sl is not None:
                    folder.write_file(p.slice_file, lambda tmp, a=sl: write_npz(tmp, a))
                folder.write_file(p.file, lambda tmp, d=d: write_json(tmp, d))
                rows[p.name] = sweep_row(p.values, d)
                progress(p.name, True)

            def failed(p, err):
                rows[p.name] = sweep_row(p.values, None, f"{type(err).__name__}: {err}")
                log.warning("study: point %s failed: %s", p.name, err)
                progress(p.name, False)

            collect(futures, done, failed)
    progress.close()
    ordered = [rows[p.name] for p in points]
    finished = [p for p in points if "error" not in rows[p.name]]
    failed = len(points) - len(finished)
    result = dict(points=len(points), computed=len(todo) - failed, reused=len(stored),
                  failed=failed, stokes_solves=stokes, seconds=time.perf_counter() - t0)
    written = folder.publish({"study": case.to_dict()},
                             lambda staging: _study_files(staging, case, points, finished,
                                                          ordered, result, folder.path, other),
                             keep=[f for p in finished for f in (p.file, p.slice_file)
                                   if (folder.path / f).exists()])
    return StudyResult(ordered, written=written, **result)


def _compared(compare) -> tuple[str, list] | None:
    """(name, relative_power.csv rows) of the study folder ``compare``, or None."""
    if compare is None:
        return None
    from .io.results import read_csv

    path = Path(compare) / "relative_power.csv"
    try:
        return Path(compare).resolve().name, read_csv(path)
    except (OSError, ValueError) as err:
        raise CaseError("--compare", f"cannot read {path} (a capillary study's folder is "
                        f"needed): {err}") from None


def _study_files(out: Path, case: Case, points, finished, rows, result, folder: Path,
                 other=None):
    """sweep.csv, study.json and the study figures, from the finished points on disk."""
    written = [write_csv(out / "sweep.csv", rows), write_json(out / "study.json", result)]
    if not finished:
        return written
    runs = [(p.values, json.loads((folder / p.file).read_text())) for p in finished]
    first = runs[0][1]
    vessel = finished[0].case.geometry
    if first.get("oxygen") and first["oxygen"]["robots"]:
        if "gap_uptake" in vessel.study_figures:
            written += cell_robot_files(out, case, finished, runs, folder)
        elif "relative_power" in vessel.study_figures:
            written += capillary_files(out, case, finished, runs, folder, other)
    if first.get("oxygen") and first.get("flow") and "wall_profile" in vessel.figures \
            and "wall" in first["oxygen"].get("profiles", {}):
        written += vein_files(out, case, finished, runs, folder, first)
    return written
