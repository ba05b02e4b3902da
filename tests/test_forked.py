"""fvsolver.forked: closures on forked workers give what they give here, errors come back
as themselves, and no worker outlives the map."""

import multiprocessing as mp
import os

import pytest

from fvsolver.errors import CaseError, ConvergenceError
from fvsolver.forked import forked_map

pytestmark = pytest.mark.skipif("fork" not in mp.get_all_start_methods(), reason="no fork")


def test_closures_run_on_workers_in_order():
    here = os.getpid()
    scale = 3.0
    out = forked_map([lambda k=k: (k * scale, os.getpid()) for k in range(6)], workers=2)
    assert [v for v, _ in out] == [k * scale for k in range(6)]
    assert all(pid != here for _, pid in out)  # they ran elsewhere
    assert not mp.active_children()


def test_one_worker_or_one_task_runs_here():
    here = os.getpid()
    assert forked_map([os.getpid], workers=2) == [here]
    assert forked_map([os.getpid, os.getpid], workers=1) == [here, here]


@pytest.mark.parametrize("err", [CaseError("body.beds", "row 3: no share"),
                                 ConvergenceError("loop ODE", 7, 1e-3, 1e-8)])
def test_an_error_in_a_worker_is_raised_here_as_itself(err):
    def fail():
        raise err
    with pytest.raises(type(err)) as caught:
        forked_map([lambda: 1, fail], workers=2)
    assert str(caught.value) == str(err) and caught.value.args == err.args
    assert not mp.active_children()
