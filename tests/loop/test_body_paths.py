"""The body as parallel paths (fvsolver/loop/body.py): one path is the loop, the oxygen
balance closes, the beds take their demand, bad tables are refused."""

import json
import subprocess
import sys

import numpy as np
import pytest

from fvsolver.errors import CaseError
from fvsolver.loop import loop_case_from_dict, run_loop
from fvsolver.loop.body import ML_O2, build_body, read_beds
from fvsolver.loop.body_solve import calibrate, solve_body
from fvsolver.loop.circuit import build_circuit
from fvsolver.loop.model import Scenario, solve_scenario

HEADER = "name,arterial_fraction,blood_volume_fraction,o2_ml_min,drains_to,vein\n"


def _case(tmp_path, beds=None, **body):
    raw = {"name": "b", "loop": {"robots": [1e11], "placements": ["circulating"]},
           "body": {"beds": "reference", **body}}
    if beds is not None:
        (tmp_path / "beds.csv").write_text(HEADER + beds)
        raw["body"]["beds"] = "beds.csv"
    return loop_case_from_dict(raw, base=str(tmp_path))


def _body(case):
    segments = build_circuit(case.loop, case.oxygen.hematocrit_systemic,
                             case.loop.blood_volume)
    body = build_body(case, segments, read_beds(case.body.beds, case.base))
    body.scales = calibrate(case, body)
    return body, segments


@pytest.mark.parametrize("robots", [0.0, 1e11, 1e12])
def test_one_path_is_the_loop(tmp_path, robots):
    """A table of one bed with all the flow and the loop's own tissue: the loop's circuit,
    its arterial and venous sides each cut in two, so the same solution to the ODE's
    tolerance: the blood returning to the lung, the robots' and the tissue's uptake."""
    case = _case(tmp_path, "all,1.0,0.5,,veins,ivc\n", vena_cava_share=0.4)
    body, segments = _body(case)
    r = solve_body(case, body, robots)
    ref = solve_scenario(case, segments, Scenario("loop", robots))
    assert r.c_return == pytest.approx(float(ref.c[-1]), rel=1e-8)
    assert r.tissue_uptake == pytest.approx(ref.tissue_uptake, rel=1e-8)
    assert r.robot_uptake == pytest.approx(ref.robot_uptake, rel=1e-8, abs=1e-30)
    assert r.paths[0].time == pytest.approx(sum(s.blood_time for s in segments)
                                            + case.loop.lung_capillary_time, rel=1e-12)


def test_the_oxygen_balance_closes_and_each_bed_takes_its_demand(tmp_path):
    case = _case(tmp_path)
    body, _ = _body(case)
    rest = solve_body(case, body, 0.0)
    beds = read_beds("reference")
    assert rest.tissue_uptake == pytest.approx(sum(b.o2_ml_min for b in beds) * ML_O2 / 60,
                                               rel=1e-9)
    for n in (1e11, 1e12):
        r = solve_body(case, body, n)
        assert abs(r.balance_relative_error) < 1e-10
        assert r.lost == pytest.approx(r.robot_uptake + r.tissue_uptake, rel=1e-10)
        assert r.c_mixed_venous < rest.c_mixed_venous


def test_the_resting_mixed_venous_saturation_is_in_the_reference_range(tmp_path):
    """Without robots the right heart's blood is 60-80 % saturated (the normal resting
    mixed-venous range; about 75 % typical)."""
    case = _case(tmp_path)
    body, _ = _body(case)
    r = solve_body(case, body, 0.0)
    from fvsolver.loop.model import blood_content

    s = float(blood_content(case).saturation(r.c_mixed_venous))
    assert 0.60 <= s <= 0.80, s


def test_robots_in_one_organ_leave_the_other_paths_alone(tmp_path):
    """Robots using power only in the liver: every path not through the liver keeps its
    no-robot concentration until the veins mix."""
    case = _case(tmp_path)
    body, _ = _body(case)
    rest = solve_body(case, body, 0.0)
    r = solve_body(case, body, 1e12, active_in="liver")
    for p, p0 in zip(r.paths, rest.paths):
        if "liver" in p.name:
            assert p.minimum()["minimum_concentration"] < p0.minimum()["minimum_concentration"]
        else:
            before = p.t < p.merges[0][0]
            assert abs(p.c[before] - p0.c[before]).max() <= 1e-9 * case.loop.c_lung
            assert (p.power == 0).all()


@pytest.mark.parametrize("beds, key, words", [
    ("a,0.5,0.2,10,veins,ivc\nb,0.4,0.2,10,veins,svc\n", "body.beds", "sum to 0.9"),
    ("a,1.0,0.2,10,b,\nb,0.0,0.2,10,a,\n", "body.beds", "drains into itself"),
    ("a,1.0,0.2,10,veins,aorta\n", "body.beds", "vein must be one of"),
    ("a,1.0,0.2,10,nowhere,\n", "body.beds", "drains_to names no bed"),
    ("a,1.0,x,10,veins,ivc\n", "body.beds", "row 2"),
])
def test_a_bad_bed_table_is_refused_naming_it(tmp_path, beds, key, words):
    with pytest.raises(CaseError) as err:
        _case(tmp_path, beds)
    assert key in str(err.value) and words in str(err.value)


def test_an_unknown_bed_in_active_in_is_refused(tmp_path):
    with pytest.raises(CaseError) as err:
        _case(tmp_path, active_in=["lungs"])
    assert "body.active_in" in str(err.value) and "lungs" in str(err.value)


@pytest.mark.slow
def test_body_paths_case_writes_the_paths_and_figures(root, tmp_path):
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "fvsolver", "loop", "cases/body_paths.toml",
                        "--out", str(out)], cwd=root, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    for name in ("paths.csv", "paths.png", "population.png", "summary.json"):
        assert (out / name).is_file(), name
    d = json.loads((out / "summary.json").read_text())
    paths = d["loop"]["paths"]
    assert abs(sum(p["flow_fraction"] for p in paths) - 1) < 1e-12
    for p in paths:
        assert {"name", "flow_fraction"} <= p.keys()
        for row in p["robots"]:
            assert {"robots", "minimum_concentration", "segment", "before_merge"} <= row.keys()
    assert "every path keeps" in r.stdout


def test_run_loop_carries_the_body_tables(tmp_path):
    case = _case(tmp_path, active_in=["brain"])
    result = run_loop(case)
    d = result.to_dict()
    assert len(d["loop"]["paths"]) == 10
    assert d["body"]["keep_threshold"]["robots"] is not None
    assert d["body"]["organ_keep_threshold"][0]["bed"] == "brain"


def test_power_caps_by_organ_hold_there_and_nowhere_else(tmp_path):
    """Robots everywhere with their power capped in the muscle: at most the cap there, the
    paths not through the muscle unchanged until their blood mixes, the balance closed."""
    case = _case(tmp_path, caps={"muscle": 50e-12})
    body, _ = _body(case)
    free = solve_body(case, body, 3e11)
    capped = solve_body(case, body, 3e11, caps=dict(case.body.caps))
    assert abs(capped.balance_relative_error) < 1e-10
    for p, p0 in zip(capped.paths, free.paths):
        mask = np.array([s.startswith(("muscle ", "muscle:")) for s in p.segment])
        if p.name == "muscle":
            assert mask.any() and p.power[mask].max() <= 50e-12 * (1 + 1e-12)
            assert p0.power[mask].max() > 50e-12
        else:
            assert not mask.any()
            before = slice(0, p.merges[0][2])
            assert np.allclose(p.c[before], p0.c[before], rtol=1e-12, atol=0)
    with pytest.raises(CaseError) as err:
        _case(tmp_path, caps={"muscles": 50e-12})
    assert "body.caps" in str(err.value)


def test_the_organ_time_share_is_the_robots_time_in_that_organ(tmp_path):
    """The single loop's picture of one-organ robots uses their share of time in the bed:
    the paths' own time in its segments (the portal paths enter the liver past its
    arterial approach), weighted by the paths' shares, over the robots' circuit."""
    from fvsolver.loop.body_solve import path_robot_time, robot_period

    case = _case(tmp_path)
    body, _ = _body(case)
    r = solve_body(case, body, 1e11)
    T_r = robot_period(case, body)
    from_samples = 0.0
    for p in r.paths:
        mask = np.array([s.startswith(("liver ", "liver:")) for s in p.segment])
        if mask.any():
            from_samples += p.share * (p.t[mask][-1] - p.t[mask][0])
    share = sum(p.share * path_robot_time(case, body, p, "liver") for p in body.paths
                if "liver" in p.beds) / T_r
    assert share == pytest.approx(from_samples / T_r, rel=1e-9)
