"""Loop studies: the points of a loop case's [sweep] (e.g. the systemic hematocrit, the
capillary transit time) as tasks on the study engine's Dask client, each point a full loop
run (every robot number of ``loop.robots``), written as it finishes and resumable, as the
vessel studies are (:mod:`fvsolver.study`):

    runs/<point>/summary.json, runs/<point>/loop.csv    each point, atomically, with its hash
    sweep.csv        one row per point and robot number: the swept values, ``robots``,
                     average, minimum and final power, dissipation, c_end (or ``error``)
    study.json       points, computed, reused, failed, seconds
    power_vs_<key>.png    average and minimum power against a single swept number (the
                     last part of its dotted key)
"""

from __future__ import annotations

import time
from pathlib import Path

from ..cluster import client, collect, local_workers, say_how_long
from ..errors import CaseError
from ..io.outdir import OutputFolder, case_hash
from ..io.results import write_csv, write_json
from ..pipeline import point_name
from ..study import Point, Progress, stored_summary
from .report import run_loop

#: one loop point on one worker (measured: 5 points of cases/circulation_hematocrit.toml in
#: 7.0 s on 2 workers, the cluster's start included), for the sweep's time estimate
LOOP_POINT_SECONDS = 2.0


def _csv(p: Point) -> str:
    return f"runs/{p.name}/loop.csv"


def _task(case, digest: str) -> tuple[dict, list]:
    result = run_loop(case)
    d = result.to_dict()
    d["case_hash"] = digest
    return d, result.loop_rows()


def _rows(values: dict, d: dict | None, error: str | None = None) -> list[dict]:
    if d is None:
        return [{**values, "error": error}]
    return [{**values, "robots": s["robots"], "average_power": s["average_power"],
             "minimum_power": s["minimum_power"], "final_power": s["final_power"],
             "dissipation": s["dissipation"], "c_end": s["c_end"],
             "balance_relative_error": s["balance_relative_error"]}
            for s in d["loop"]["scenarios"] if s["limit"] is None]


def run_loop_study(case, out_dir, *, jobs: int | None = None, scheduler: str | None = None,
                   force: bool = False, quiet: bool = False) -> dict:
    """Solve and write every point of a loop case's sweep (module docstring)."""
    t0 = time.perf_counter()
    folder = OutputFolder(out_dir, force=force)
    if jobs is not None and jobs < 1:
        raise CaseError("--jobs", f"must be >= 1 (got {jobs})")
    points = []
    for values in case.sweep_points():
        c = case.with_overrides(values)
        points.append(Point(point_name(values), values, c, case_hash(c.to_dict())))
    stored = {} if force or not folder.path.is_dir() else {
        p.name: d for p in points if (d := stored_summary(folder.path / p.file, p.hash))
        and (folder.path / _csv(p)).exists()}
    rows = {p.name: _rows(p.values, stored[p.name]) for p in points if p.name in stored}
    todo = [p for p in points if p.name not in stored]
    progress = Progress(len(points), len(stored), quiet)
    if todo:
        workers = local_workers(jobs, len(todo))
        with client(workers, scheduler) as dask:  # (a scheduler that does not answer: one line)
            say_how_long(len(todo) * LOOP_POINT_SECONDS / (1 if scheduler else workers),
                         scheduler or f"{workers} local worker{'s' * (workers > 1)}")
            folder.claim()
            futures = {dask.submit(_task, p.case, p.hash, key=f"loop-{p.name}"): p
                       for p in todo}

            def done(p, result):
                d, table = result
                folder.write_file(_csv(p), lambda tmp, t=table: write_csv(tmp, t))
                folder.write_file(p.file, lambda tmp, d=d: write_json(tmp, d))
                rows[p.name] = _rows(p.values, d)
                progress(p.name, True)

            def failed(p, err):
                rows[p.name] = _rows(p.values, None, f"{type(err).__name__}: {err}")
                progress(p.name, False)

            collect(futures, done, failed)
    progress.close()
    ordered = [r for p in points for r in rows[p.name]]
    failed = sum("error" in rows[p.name][0] for p in points)
    result = {"points": len(points), "computed": len(todo) - failed, "reused": len(stored),
              "failed": failed, "seconds": time.perf_counter() - t0}

    def files(staging: Path) -> list[Path]:
        out = [write_csv(staging / "sweep.csv", ordered),
               write_json(staging / "study.json", result)]
        keys = [k for k, _ in case.sweep]
        good = [r for r in ordered if "error" not in r]
        if len(keys) == 1 and good and all(isinstance(r[keys[0]], (int, float)) for r in good):
            from .figures import sweep_figure

            name = keys[0].split(".")[-1]
            out.append(sweep_figure(good, keys[0], staging / f"power_vs_{name}.png"))
        return out

    keep = [f for p in points if "error" not in rows[p.name][0] for f in (p.file, _csv(p))]
    result["written"] = folder.publish(case.to_dict(), files, keep=keep)
    return result
