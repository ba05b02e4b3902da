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

import contextlib
import json
import logging
import os
import re
import signal
import sys
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path

from distributed import WorkerPlugin

from .case import Case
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
from .resources import default_limit, gb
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


class _DieWithDriver(WorkerPlugin):
    """Dask worker plugin: a local worker dies with the driver process however it ends."""

    name = "fvsolver-die-with-driver"

    def setup(self, worker):
        from .linalg.blocks import die_with_parent

        die_with_parent(os.getppid())
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)  # the driver's to handle (_sigint_held)


class _SolverMemory(WorkerPlugin):
    """Dask worker plugin: the allocator settings the solvers need
    (:func:`fvsolver.resources.reuse_freed_memory`), on any cluster's workers."""

    name = "fvsolver-solver-memory"

    def setup(self, worker):
        from .resources import reuse_freed_memory

        reuse_freed_memory()


#: a study's memory beside its points' (measured: 85 MB PSS for the driver with its client
#: and cluster, 89 MB for an idle worker with the solvers imported), rounded up
DRIVER_MEMORY, WORKER_MEMORY = 0.2e9, 0.1e9

#: a scheduler address: [protocol://]host:port
ADDRESS = re.compile(r"^(?:(?:tcp|tls|ws|wss|ucx)://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+)"
                     r":(\d{1,5})$")
CONNECT_SECONDS = 20  # the scheduler must answer within this, whatever is listening


def check_address(scheduler: str) -> None:
    """CaseError naming --scheduler unless ``scheduler`` is [protocol://]host:port."""
    m = ADDRESS.match(scheduler)
    if m is None or not 0 < int(m.group(2)) < 65536:
        raise CaseError("--scheduler", f"{scheduler!r} is not a scheduler address such as "
                        "tcp://host:8786")


def _connect(scheduler: str):
    """A Client of the scheduler at ``scheduler``, or CaseError naming --scheduler: for an
    address that is none (tcp://host:port), one that refuses, and one where something
    that is not a Dask scheduler listens (its handshake never completes: the connection
    runs in a thread that is given up after CONNECT_SECONDS + 5 s)."""
    import threading

    from distributed import Client

    check_address(scheduler)
    box: dict = {}

    def connect():
        try:
            box["client"] = Client(scheduler, timeout=f"{CONNECT_SECONDS}s")
        except Exception as err:  # (OSError, TimeoutError, a protocol error: all say no)
            box["error"] = err

    t = threading.Thread(target=connect, name="fvsolver-connect", daemon=True)
    t.start()
    t.join(CONNECT_SECONDS + 5)
    if "client" in box:
        return box["client"]
    why = f": {box['error']}" if "error" in box else \
        f" (no answer within {CONNECT_SECONDS + 5} s: is a Dask scheduler listening there?)"
    raise CaseError("--scheduler", f"cannot reach a Dask scheduler at {scheduler}{why}")


def local_workers(jobs: int | None, tasks: int, task_memory: int = 0,
                  max_memory: int | None = None) -> int:
    """The local worker processes of a run of ``tasks`` tasks with ``--jobs`` ``jobs``
    (None: one per core): at least 1, at most the tasks and this machine's cores (more
    would only start processes that wait or compete for the same cores), and no more than
    fit in the memory limit (``max_memory``, None: the default) when each holds a task of
    ``task_memory`` bytes (the largest point's estimate) beside a Dask worker's own
    WORKER_MEMORY, with the driver's DRIVER_MEMORY; a cap below --jobs is said once."""
    if jobs is not None and jobs < 1:
        raise CaseError("--jobs", f"must be >= 1 (got {jobs})")
    cores = os.cpu_count() or 1
    n = max(1, min(jobs or cores, cores, max(tasks, 1)))
    if jobs is not None and jobs > n:
        log.warning("--jobs %d: %d local worker%s (%d task%s to run, %d cores)", jobs, n,
                    "s" * (n > 1), tasks, "s" * (tasks != 1), cores)
    if task_memory:
        limit = default_limit() if max_memory is None else max_memory
        fit = max(1, int((limit - DRIVER_MEMORY) // (task_memory + WORKER_MEMORY)))
        if fit < n:
            log.warning("memory: %d local worker%s of an estimated %s each (the largest "
                        "point) fit in the limit %s; running %d", n, "s" * (n > 1),
                        gb(task_memory + WORKER_MEMORY), gb(limit), fit)
            n = fit
    return n


@contextlib.contextmanager
def client(jobs: int, scheduler: str | None):
    """A Dask client: to the scheduler at ``scheduler``, or to a LocalCluster of ``jobs``
    one-thread worker processes that it starts and stops; the workers get the plugins above."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        client = _connect(scheduler)
        with client:
            client.register_plugin(_SolverMemory())
            yield client
        return
    logging.getLogger("distributed").setLevel(logging.ERROR)  # its start/stop chatter
    with contextlib.ExitStack() as stack:
        # worker processes may fork the Stokes multigrid helpers: they must not be daemons
        with _sigint_held(), dask.config.set({"distributed.worker.daemon": False}):
            cluster = stack.enter_context(LocalCluster(
                n_workers=jobs, threads_per_worker=1, processes=True,
                dashboard_address=None, silence_logs=logging.ERROR))
        client = stack.enter_context(Client(cluster))
        client.register_plugin(_DieWithDriver())
        client.register_plugin(_SolverMemory())
        yield client


@contextlib.contextmanager
def _sigint_held():
    """SIGINT ignored in this process while the local cluster starts: the worker processes
    spawned meanwhile inherit the ignored disposition (it survives exec, where a handler or a
    blocked mask does not), so a Ctrl-C, which the terminal sends to every process of the
    group, reaches only the driver, which stops the cluster and reports one line (a worker
    that saw it printed its own tracebacks, ~45 lines for two).  A worker started later (a
    restart) ignores it from its plugin's setup on.  The cost: a Ctrl-C in the second or two
    of the start is not seen; the next one is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def collect(futures: dict, done, failed) -> None:
    """Hand each task of ``futures`` ({future: point}) as it finishes to ``done(point,
    result)``, or, when it raised (its own error, or its worker was lost), to
    ``failed(point, error)``; each future is released once handled."""
    from distributed import as_completed

    for future in as_completed(futures):
        p = futures.pop(future)
        try:
            result = future.result()
        except Exception as err:
            failed(p, err)
        else:
            done(p, result)
        future.release()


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
    log.info("study: %d points, %d finished before, %d to solve in %d flow groups on %s",
             len(points), len(stored), len(todo), len(groups),
             scheduler or f"{jobs} local worker{'s' * (jobs > 1)}")
    progress = Progress(len(points), len(stored), quiet)
    stokes = 0
    if todo:
        with client(jobs, scheduler) as dask:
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
