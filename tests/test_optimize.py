"""Placement optimisation: the gap map, the [optimize] table's checks, and a small
differential-evolution run on Dask that is killed and resumed to the same optimum."""

import json
import os
import subprocess
import sys
import time

import numpy as np
import psutil
import pytest

from fvsolver.case import case_from_dict
from fvsolver.errors import CaseError
from fvsolver.geometry import axial_positions
from fvsolver.optimize import Space, gaps_from_weights

SMALL = ["optimize", "cases/capillary_optimize.toml", "--set", "geometry.length=10e-6",
         "--set", "robots.count=2", "--set", "robots.spacing=4e-6", "--set",
         "robots.radius=1.6e-6", "--set", "grid.spacing=0.4e-6",
         "--set", "optimize.popsize=1", "--set", "optimize.generations=0",
         "--set", "optimize.polish=0", "--set", 'sweep={"flow.mean_speed"=[1e-3]}',
         "--set", 'optimize.variables={"robots.theta_deg"=[0,180], '
                  '"robots.standoff"=[0, 0.5e-6]}']
EVALUATIONS = 7  # 2 references + scipy's smallest population, 5
SOLVED = 6  # the population's seed is the uniform reference itself: read, not solved again


def _env(root):
    return {**os.environ, "PYTHONPATH": str(root)}


def _optimize(root, out):
    """The small optimisation into ``out``, to its end (asserts success)."""
    proc = subprocess.run([sys.executable, "-m", "fvsolver", *SMALL, "--out", str(out)],
                          cwd=root, env=_env(root), capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    return proc


@pytest.mark.parametrize("w", [[0.2, 0.9, 0.0, 0.5], [1, 1, 1, 1], [1, 0, 0, 0],
                               [0.01, 0.02, 0.03, 1.0]])
def test_gaps_keep_their_bounds_and_the_span(w):
    g = gaps_from_weights(np.array(w, float), 2.5e-6, 8.5e-6, 22e-6)
    assert g.sum() == pytest.approx(22e-6, rel=1e-14)
    assert g.min() >= 2.5e-6 * (1 - 1e-12) and g.max() <= 8.5e-6 * (1 + 1e-12)
    order = np.argsort(w, kind="stable")
    assert np.all(np.diff(g[order]) >= -1e-18)  # a larger weight never gets a smaller gap


def test_equal_weights_give_the_uniform_layout():
    g = gaps_from_weights(np.full(4, 0.3), 2.5e-6, 8.5e-6, 22e-6)
    assert np.allclose(g, 5.5e-6, rtol=1e-15)
    np.testing.assert_allclose(axial_positions(5, 34e-6, "gaps", 0, 0, tuple(g)),
                               axial_positions(5, 34e-6, "uniform", 5.5e-6, 0), rtol=1e-14)


def _case(**opt):
    return case_from_dict({"name": "o", "optimize": {"variables": {
        "robots.theta_deg": [0, 180], "robots.gaps": [2.5e-6, 8.5e-6]}, **opt}})


def test_the_space_maps_candidates_to_case_keys():
    c = _case()
    space = Space.of(c.optimize, c)
    assert space.de_bounds == [(0.0, 180.0)] + [(0.0, 1.0)] * 4
    over = space.overrides([30.0, 1, 0, 0, 0])
    assert over["robots.theta_deg"] == 30.0 and over["robots.layout"] == "gaps"
    assert sum(over["robots.gaps"]) == pytest.approx(22e-6)
    point = c.with_overrides(over)  # a valid case, without the [optimize] table
    assert point.optimize is None and point.robots.gaps == tuple(over["robots.gaps"])
    # the paper's quadratic layout is a candidate: its weights give back its gaps
    quad = c.with_overrides({"robots.layout": "quadratic", "robots.theta_deg": 90.0})
    x = space.point(quad)
    assert x[0] == 90.0
    np.testing.assert_allclose(space.overrides(x)["robots.gaps"], [2.5e-6, 4.5e-6, 6.5e-6,
                                                                   8.5e-6], rtol=1e-12)
    assert space.point(c.with_overrides({"robots.spacing": 8e-6})) is None  # span 32 um


@pytest.mark.parametrize("table, key", [
    ({"variables": {"robots.colour": [0, 1]}}, "optimize.variables.robots.colour"),
    ({"variables": {"robots.theta_deg": [10, 10]}}, "optimize.variables.robots.theta_deg"),
    ({"variables": {"robots.gaps": [1e-6, 8e-6]}}, "optimize.variables.robots.gaps"),
    ({"variables": {"robots.gaps": [6e-6, 8e-6]}}, "optimize.variables.robots.gaps"),
    ({"objective": "max_fun", "variables": {"robots.theta_deg": [0, 1]}}, "optimize.objective"),
    ({"popsize": 0, "variables": {"robots.theta_deg": [0, 1]}}, "optimize.popsize"),
])
def test_bad_optimize_tables_name_their_key(table, key):
    with pytest.raises(CaseError) as err:
        case_from_dict({"name": "o", "optimize": table})
    assert err.value.key == key


def test_bounds_that_cannot_be_built_are_refused_before_anything_is_written(tmp_path):
    from fvsolver.optimize import run_optimize

    c = case_from_dict({"name": "o", "optimize": {"variables": {
        "robots.standoff": [0, 5e-6]}}})  # at 5 um the robots do not fit in the vessel
    with pytest.raises(CaseError) as err:
        run_optimize(c, tmp_path / "o", jobs=1, quiet=True)
    assert err.value.key == "optimize.variables" and "does not fit" in str(err.value)
    assert not (tmp_path / "o").exists()


def test_the_gaps_layout_needs_count_minus_one_gaps():
    with pytest.raises(CaseError) as err:
        case_from_dict({"robots": {"layout": "gaps", "gaps": [5e-6, 5e-6]}})
    assert err.value.key == "robots.gaps"


@pytest.mark.slow
def test_a_killed_optimisation_resumes_to_the_same_optimum(root, tmp_path):
    full = tmp_path / "full"
    proc = _optimize(root, full)
    assert f"{EVALUATIONS} evaluations ({SOLVED} solved, 0 finished before" in proc.stdout
    best = json.loads((full / "optimum.json").read_text())["runs"][0]
    history = (full / "history.csv").read_text().splitlines()
    assert len(history) == 1 + EVALUATIONS
    # the optimum is the best evaluation, and at least as good as the paper's layouts
    objectives = [float(r.split(",")[6]) for r in history[1:]]
    assert best["objective"] == max(objectives)
    assert best["objective"] >= max(r["objective"] for r in best["references"].values())
    for f in ("convergence.png", "optimum_powers.png", "manifest.json"):
        assert (full / f).stat().st_size > 0

    out = tmp_path / "killed"
    p = psutil.Popen([sys.executable, "-m", "fvsolver", *SMALL, "--out", str(out),
                      "--quiet"], cwd=root, env=_env(root), stdout=subprocess.DEVNULL,
                     stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 300
    while len(list(out.glob("runs/*/summary.json"))) < 3 and time.time() < deadline:
        assert p.poll() is None
        time.sleep(0.05)
    p.kill()
    p.wait()
    done = len(list(out.glob("runs/*/summary.json")))
    assert 3 <= done < SOLVED
    again = _optimize(root, out)
    assert f"({SOLVED - done} solved, " in again.stdout
    resumed = json.loads((out / "optimum.json").read_text())["runs"][0]
    assert resumed == best
    assert (out / "history.csv").read_text().splitlines() == history
