"""Independent pieces of one command on both cores: a pool of forked worker processes.

The loop's body paths solve a dozen independent scenarios and draw seven figures; each is
single-threaded Python (scipy's DOP853 steps, matplotlib's Agg), so threads would not
overlap.  :func:`forked_map` runs zero-argument callables in ``fork``-started workers:
closures need no pickling (the workers inherit them), only their results travel back.

The workers die with the command (:func:`~fvsolver.linalg.blocks.die_with_parent`) and
leave Ctrl-C to it; an error raised in a worker is raised again here (fvsolver's errors
pickle with their arguments).  Where ``fork`` does not exist, or one core is all there is,
the callables run here, one after another: the results are the same either way.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
from concurrent.futures import ProcessPoolExecutor

_TASKS: list = []  # the callables of the running map (inherited by the forked workers)


def usable_cores() -> int:
    """Cores this process may run on (its affinity mask, where the system has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _start(parent: int) -> None:
    from .linalg.blocks import die_with_parent

    die_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the command handles Ctrl-C


def _run(i: int):
    return _TASKS[i]()


def forked_map(tasks: list, workers: int | None = None) -> list:
    """The results of the callables ``tasks``, in order, computed by up to ``workers``
    (default: the usable cores, at most 2) forked processes."""
    global _TASKS
    n = min(workers or min(usable_cores(), 2), len(tasks))
    if (n < 2 or "fork" not in mp.get_all_start_methods() or _TASKS
            or mp.current_process().daemon):  # (no pools inside a worker or a daemon)
        return [t() for t in tasks]
    _TASKS = list(tasks)
    try:
        with ProcessPoolExecutor(n, mp_context=mp.get_context("fork"), initializer=_start,
                                 initargs=(os.getpid(),)) as pool:
            return list(pool.map(_run, range(len(tasks))))
    finally:
        _TASKS = []
