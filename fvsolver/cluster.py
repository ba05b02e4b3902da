"""The Dask engine of studies and the optimiser: a client to an existing cluster (a bounded
connect that always ends) or to a local cluster that fvsolver starts and stops, with the
plugins its workers need, and how many local workers a run gets (cores, tasks, memory).
Ctrl-C reaches only the driver (:func:`_sigint_held`), which stops the cluster."""

from __future__ import annotations

import contextlib
import logging
import os
import re
import signal
import threading
import warnings

from distributed import WorkerPlugin

from .errors import CaseError
from .resources import default_limit, duration, gb

log = logging.getLogger(__name__)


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
    err = box.get("error")
    if err is None:
        why = f" (no answer within {CONNECT_SECONDS + 5} s: is a Dask scheduler listening there?)"
    elif isinstance(err, (OSError, TimeoutError)):
        why = f": {err}"
    else:  # a server that is not Dask's: its bytes read as a frame (e.g. a length of EiB)
        why = f": what answers there is not a Dask scheduler ({type(err).__name__})"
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
    if tasks == 0:  # nothing to run: no worker starts, nothing to say
        return n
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
    # its start/stop chatter, and the errors of a shutdown (a worker fetching a result from
    # one already stopped, after Ctrl-C): a task's own failure reaches the driver as the
    # future's exception, which the study records
    logging.getLogger("distributed").setLevel(logging.CRITICAL)
    with contextlib.ExitStack() as stack:
        # worker processes may fork the Stokes multigrid helpers: they must not be daemons.
        # The scheduler's HTTP server (health routes, even without a dashboard) tries port
        # 8787 first: a second study on the machine would print Dask's warning that it is
        # in use before taking another
        with _sigint_held(), dask.config.set({"distributed.worker.daemon": False}), \
                warnings.catch_warnings():
            warnings.filterwarnings("ignore", "Port .* is already in use", UserWarning)
            cluster = stack.enter_context(LocalCluster(
                n_workers=jobs, threads_per_worker=1, processes=True,
                dashboard_address=None, silence_logs=logging.CRITICAL))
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


#: a run estimated to take longer than this is said to with a warning before it starts
LONG_RUN_SECONDS = 3600.0


def say_how_long(seconds: float, where: str) -> None:
    """A study's (or a loop sweep's) estimated wall time, logged before it starts; past
    LONG_RUN_SECONDS a warning, with how to stop and resume it."""
    if seconds > LONG_RUN_SECONDS:
        log.warning("study: an estimated %s on %s (a factor of two either way); Ctrl-C stops "
                    "it, the same command resumes it", duration(seconds), where)
    else:
        log.info("study: an estimated %s", duration(seconds))
