"""The circulation loop: exact solutions, conservation, independence of the integration,
the circuit's bookkeeping, and the command."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from fvsolver.errors import CaseError
from fvsolver.loop import loop_case_from_dict, run_loop
from fvsolver.loop.circuit import build_circuit, huang_orders
from fvsolver.loop.model import Scenario, solve_scenario
from fvsolver.loop.report import spacing_table


def _case(**over):
    return loop_case_from_dict({}, over)


def _circulating(case, n):
    segs = build_circuit(case.loop, case.oxygen.hematocrit_systemic, case.loop.blood_volume)
    return segs, solve_scenario(case, segs, Scenario("", n))


@pytest.mark.parametrize("robots", [1e10, 1e12])
def test_plasma_only_robots_decay_exponentially(robots):
    """No red cells, no tissue: (1 - h_full) dc/dt = -(N 4 pi D a / (T Q)) c; 1e12 robots
    take c down 500 e-folds (to 1e-194 molecules/m^3), at relative accuracy all the way
    (integrated in c, it went negative at 1e-12 of c_lung)."""
    case = _case(**{"oxygen.c_max": 0.0, "tissue.power_max": 0.0})
    _, tr = _circulating(case, robots)
    lp = case.loop
    k = robots * 4 * math.pi * 2e-9 * lp.robot_radius / lp.blood_volume  # T_r Q = V_blood
    exact = lp.c_lung * np.exp(-k * tr.t / (1 - case.oxygen.hematocrit_systemic))
    assert np.max(np.abs(tr.c - exact) / exact) < 1e-8


@pytest.mark.slow
def test_depleting_robots_leave_no_negative_concentration(tmp_path, root):
    """1e12 robots or more empty the blood before the lung: every sample c >= 0 and power
    >= 0 (the shipped case wrote 152 negative rows), the balance held, through the command;
    more robots than the plasma holds are refused naming loop.robots."""
    out = tmp_path / "deplete"
    r = _cli("loop", str(root / "cases" / "circulation.toml"), "--set",
             "loop.robots=[1e12, 1e13]", "--set", 'loop.placements=["circulating"]',
             "--out", str(out), "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    lines = (out / "loop.csv").read_text().splitlines()
    header, rows = lines[0].split(","), [line.split(",") for line in lines[1:]]
    cols = [i for i, h in enumerate(header) if h.startswith(("c_", "power_"))]
    values = [float(row[i]) for row in rows for i in cols if row[i]]
    assert len(values) > 1000 and min(values) >= 0.0
    assert min(float(row[header.index("c_1e+13")]) for row in rows) < 1e-20 * 7e22
    huge = _cli("loop", str(root / "cases" / "circulation.toml"), "--set",
                "loop.robots=[1e16]", "--out", str(tmp_path / "huge"), cwd=tmp_path)
    assert huge.returncode == 2 and huge.stderr.startswith("fvsolver: error: loop.robots")
    assert len(huge.stderr.splitlines()) == 1 and not (tmp_path / "huge").exists()


def test_saturated_tissue_removes_a_fixed_amount():
    """Tissue at full demand (c_t -> 0), no robots: G falls by beta q_max t_cap exactly."""
    case = _case(**{"tissue.c_half": 1e8})
    _, tr = _circulating(case, 0.0)
    from fvsolver.loop.model import blood_content

    G = blood_content(case).F
    beta = (40e-6 / 4e-6) ** 2 - 1
    drop = beta * 4e3 / (4e-18 / 6) * case.loop.capillary_time
    assert G(tr.c[-1]) == pytest.approx(G(7e22) - drop, rel=1e-9)
    assert tr.c[0] == 7e22 and tr.at(tr.capillary_span[0] - 1e-9) == pytest.approx(7e22)


@pytest.mark.parametrize("over", [{"loop.transit": "blood"}, {"loop.transit": "cell"},
                                  {"oxygen.hematocrit_systemic": 0.25}])
def test_conserves_oxygen_and_ignores_the_integration(over):
    base = run_loop(_case(**over))
    loose = run_loop(_case(**over, **{"loop.rtol": 1e-9, "loop.subdivide": 3}))
    for a, b in zip(base.circulating + base.capillaries, loose.circulating + loose.capillaries):
        assert a.balance_relative_error < 1e-8 and b.balance_relative_error < 1e-8
        lost = a.robot_uptake + a.tissue_uptake
        assert a.lost == pytest.approx(lost, rel=1e-8)
        if a.scenario.robots:
            assert b.average_power == pytest.approx(a.average_power, rel=1e-7)
        assert b.c[-1] == pytest.approx(a.c[-1], rel=1e-6, abs=1e-9 * 7e22)
        assert b.at(30.0) == pytest.approx(a.at(30.0), rel=1e-6, abs=1e-9 * 7e22)


@pytest.mark.parametrize("over", [{}, {"loop.transit": "cell"}])
def test_more_robots_never_leave_more_oxygen(over):
    """Robots only take oxygen: c(t) falls with the robot number at every sample, so no robot
    number can end the loop above the no-robot curve (the bound of docs/loop.md on the
    table's 1e10 minimum: with the stated tissue it is the no-robot return, 332 pW)."""
    result = run_loop(_case(**over))
    curves = result.circulating  # 0, 1e10, 1e11, 1e12 robots, on the same time samples
    for fewer, more in zip(curves[:-1], curves[1:]):
        assert np.array_equal(fewer.t, more.t)
        assert np.all(more.c <= fewer.c * (1 + 1e-12))
        assert more.c[-1] < fewer.c[-1]
    k1 = 0.5 * (4e-18 / 6) * 4 * math.pi * 2e-9 * 1e-6  # robot power per unit c
    bound = k1 * curves[0].c[-1]
    assert bound == pytest.approx(332.2e-12, rel=1e-3)
    assert all(tr.minimum_power < bound for tr in curves[1:])


def test_circuit_adds_up_to_the_period():
    case = _case()
    lp = case.loop
    segs = build_circuit(lp, 0.45, lp.blood_volume)
    assert sum(s.blood_time for s in segs) + lp.lung_capillary_time == pytest.approx(lp.period)
    art, ven = (next(s for s in segs if s.part == p) for p in ("large arterial side",
                                                               "large venous side"))
    assert ven.blood_time == pytest.approx(1.5 * art.blood_time)
    cap = next(s for s in segs if s.capillary)
    assert cap.hematocrit == pytest.approx(0.34, abs=0.005)
    assert all(s.diameter is None or s.diameter < lp.small_diameter for s in segs)


def test_huang_trees_hold_their_published_volumes():
    """Huang 1996: arteries 150 mL and veins 87 mL in one lung (to 1 %)."""
    vol = {"artery": 0.0, "vein": 0.0}
    for o in huang_orders():
        vol[o.tree] += o.count_one_lung * math.pi * o.diameter ** 2 / 4 * o.length
    assert vol["artery"] == pytest.approx(150e-6, rel=0.01)
    assert vol["vein"] == pytest.approx(87e-6, rel=0.01)


def test_spacing_table_matches_the_papers_rounded_values():
    rows = {r["robots"]: r for r in spacing_table(_case())}
    paper = {1e10: (8e-6, 2e12, 80e-6, None, 170e-6), 1e11: (8e-5, 2e13, 40e-6, None, 80e-6),
             1e12: (8e-4, 2e14, 20e-6, 100e-6, 40e-6)}
    keys = ("nanocrit", "number_density", "spacing_large_vessels", "spacing_capillaries",
            "spacing_body")
    for n, values in paper.items():
        for key, v in zip(keys, values):
            if v is None:
                assert rows[n][key] is None
            else:  # the paper rounds to one significant figure
                assert rows[n][key] == pytest.approx(v, rel=0.15), (n, key)


def test_bad_loop_keys_are_refused_by_name():
    with pytest.raises(CaseError, match="oxygen.scheme"):
        loop_case_from_dict({"oxygen": {"scheme": "upwind"}})
    with pytest.raises(CaseError, match="loop.robots"):
        loop_case_from_dict({"loop": {"robots": [0]}})
    with pytest.raises(CaseError, match="loop.transit"):
        loop_case_from_dict({"loop": {"transit": "plasma"}})
    with pytest.raises(CaseError, match="tissue.radius"):
        loop_case_from_dict({"tissue": {"radius": 1e-6}})


@pytest.mark.parametrize("over, compared", [({}, True), ({"loop.transit": "cell"}, True),
                                             ({"oxygen.hematocrit_systemic": 0.25}, False),
                                             ({"tissue.power_max": 1.6e3}, False)])
def test_the_papers_table_sits_only_beside_its_own_parameters(over, compared):
    """Table "power" is for the paper's parameter table; an open choice (the clock) keeps
    the comparison, another hematocrit or tissue drops it."""
    rows = run_loop(_case(**over)).scenario_rows()
    assert all(("paper" in r) == compared for r in rows)


def test_a_sweep_set_on_the_command_line_is_one_swept_key():
    """--set 'sweep."loop.robots"=[...]' sweeps the robot number, as for vessel cases
    (it was taken as the nested key sweep.loop.robots and refused)."""
    case = loop_case_from_dict({}, {"sweep.loop.robots": [1e10, 1e11]})
    assert case.sweep_points() == [{"loop.robots": 1e10}, {"loop.robots": 1e11}]
    assert case.with_overrides(case.sweep_points()[1]).loop.robots == (1e11,)


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "fvsolver", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.slow
def test_loop_command_writes_the_table_and_refuses_bad_input(tmp_path, root):
    case = root / "cases" / "circulation.toml"
    r = _cli("loop", str(case), "--out", str(tmp_path / "loop"), "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    d = json.loads((tmp_path / "loop" / "summary.json").read_text())
    rows = {s["robots"]: s for s in d["loop"]["scenarios"]}
    assert set(rows) == {1e10, 1e11, 1e12}
    assert rows[1e12]["minimum_power"] is None  # depleted before the lung: the paper's "none"
    assert rows[1e10]["average_power"] > rows[1e11]["average_power"] > rows[1e12][
        "average_power"]
    for s in d["loop"]["scenarios"]:  # the paper's rule, plus the lung's robots above it
        lung = s["robots_in_lung"] * (586.2e-12 - s["average_power"]) / 0.5
        assert s["dissipation"] == pytest.approx(
            s["average_power"] * s["robots"] / 0.5 + lung, rel=1e-3)
    header = (tmp_path / "loop" / "loop.csv").read_text().splitlines()[0].split(",")
    assert header[:2] == ["time", "part"] and "power_1e+12" in header
    for f in ("power.png", "oxygen.png", "tissue.png", "capillary.png", "capillary.csv"):
        assert (tmp_path / "loop" / f).is_file()
    bad = _cli("loop", str(case), "--set", "loop.period=-1", "--out", str(tmp_path / "bad"),
               cwd=tmp_path)
    assert bad.returncode == 2 and "loop.period" in bad.stderr
    assert "Traceback" not in bad.stderr and not (tmp_path / "bad").exists()


def test_a_vein_case_takes_its_inlet_from_a_loop_run(tmp_path):
    from fvsolver.case import case_from_dict

    result = run_loop(_case(**{"loop.placements": ["circulating"]}))
    result.write(tmp_path / "loop", plots=False)
    summary = tmp_path / "loop" / "summary.json"
    raw = {"geometry": {"kind": "straight_vein"}, "population": {"count": 1e12},
           "oxygen": {"red_cells": True, "inlet_from": str(summary)}}
    case = case_from_dict(raw)
    expected = next(v["c"] for v in result.vein_inlet() if v["robots"] == 1e12)
    assert case.oxygen.inlet == expected
    assert case.with_overrides({"population.count": 1e11}).oxygen.inlet == next(
        v["c"] for v in result.vein_inlet() if v["robots"] == 1e11)
    with pytest.raises(CaseError, match="oxygen.inlet_from"):
        case_from_dict({**raw, "population": {"count": 3e11}})
    d = json.loads(summary.read_text())  # a value handed on goes through inlet's checks
    for bad, problem in ((-5e21, "must be > 0"), ("7e22", "must be a number"),
                         (None, "must be a number")):
        d["loop"]["vein_inlet"][-1]["c"] = bad
        summary.write_text(json.dumps(d))
        with pytest.raises(CaseError, match=f"oxygen.inlet_from.*{problem}"):
            case_from_dict(raw)
    with pytest.raises(CaseError, match="oxygen.inlet_from"):
        case_from_dict({**raw, "oxygen": {"red_cells": True,
                                          "inlet_from": str(tmp_path / "none.json")}})


def test_docs_list_every_loop_key(root):
    from fvsolver.loop.config import loop_parameter_rows

    text = (root / "docs" / "loop.md").read_text()
    missing = [k for k, _, _ in loop_parameter_rows() if f"`{k}`" not in text]
    assert not missing, missing


@pytest.mark.slow
def test_a_loop_sweep_runs_on_the_study_engine_and_resumes(tmp_path):
    from fvsolver.io.results import read_csv
    from fvsolver.loop.study import run_loop_study

    case = loop_case_from_dict({"loop": {"placements": ["circulating"], "robots": [1e11]},
                                "sweep": {"oxygen.hematocrit_systemic": [0.25, 0.45]}})
    first = run_loop_study(case, tmp_path / "s", jobs=1, quiet=True)
    assert (first["computed"], first["failed"]) == (2, 0)
    rows = read_csv(tmp_path / "s" / "sweep.csv")
    assert [float(r["oxygen.hematocrit_systemic"]) for r in rows] == [0.25, 0.45]
    alone = run_loop(case.with_overrides({"oxygen.hematocrit_systemic": 0.25}))
    assert float(rows[0]["average_power"]) == pytest.approx(
        alone.scenario_rows()[0]["average_power"], rel=1e-12)
    assert float(rows[0]["average_power"]) < float(rows[1]["average_power"])  # anemia
    assert (tmp_path / "s" / "power_vs_hematocrit_systemic.png").is_file()
    again = run_loop_study(case, tmp_path / "s", jobs=1, quiet=True)
    assert (again["computed"], again["reused"]) == (0, 2)
    with pytest.raises(CaseError, match="sweep.oxygen.hematocrit_systemic"):
        loop_case_from_dict({"sweep": {"oxygen.hematocrit_systemic": [0.45, 1.5]}})


@pytest.mark.slow
def test_power_falls_and_heat_grows_with_the_robot_number(tmp_path, root):
    """cases/circulation_robots.toml: each robot's average and minimum power fall as robots
    are added, their total dissipation grows; power_vs_robots.png is written, its legend
    naming 3e10 robots as such (not 1e10)."""
    from fvsolver.loop.config import load_loop_case
    from fvsolver.loop.figures import _label

    result = run_loop(load_loop_case(root / "cases" / "circulation_robots.toml"))
    rows = result.scenario_rows()
    assert [r["robots"] for r in rows] == [1e9, 3e9, 1e10, 3e10, 1e11, 3e11, 1e12]
    avg = [r["average_power"] for r in rows]
    low = [r["minimum_power"] for r in rows if r["minimum_power"] is not None]
    heat = [r["dissipation"] for r in rows]
    assert np.all(np.diff(avg) < 0) and np.all(np.diff(low) < 0) and np.all(np.diff(heat) > 0)
    written = result.write(tmp_path / "out")
    assert tmp_path / "out" / "power_vs_robots.png" in written
    assert _label(3e10) == r"$3 \times 10^{10}$ robots" and _label(1e12) == "$10^{12}$ robots"


@pytest.mark.parametrize("over", [{}, {"loop.transit": "cell"},
                                  {"loop.capillary_fraction": 1 / 60}])
def test_the_heat_is_the_oxygen_the_robots_take_times_its_energy(over):
    """For every placement: heat = (e/6) x (the loop's robot uptake, which the oxygen
    balance checks, + the lung capillary's robots at c_lung); = average power x the robots
    held / f.  Anchored in capillaries at the paper's 5 % the loop's capillary holds a third
    of them (it reported the heat of all: 446 W at 1e12 where 149 W of oxygen went); at
    capillary_fraction = 1 s / 60 s, all of them."""
    case = _case(**over)
    result = run_loop(case)
    e6 = case.oxygen.energy_per_glucose / 6
    k1 = 4 * math.pi * case.oxygen.diffusivity * case.loop.robot_radius
    for tr in result.circulating[1:] + result.capillaries:
        lung = tr.robots_in_lung * k1 * case.loop.c_lung
        assert tr.dissipation == pytest.approx(e6 * (tr.robot_uptake + lung), rel=1e-12)
        assert tr.dissipation - e6 * lung == pytest.approx(
            tr.average_power * tr.robots_held / case.oxygen.efficiency, rel=1e-9)
        assert tr.robot_uptake == pytest.approx(tr.lost - tr.tissue_uptake, rel=1e-7)
    for tr in result.capillaries:
        share = case.loop.capillary_time / (case.loop.capillary_fraction * case.loop.period)
        assert tr.robots_in_lung == 0
        assert tr.robots_held == pytest.approx(min(share, 1.0) * tr.scenario.robots, rel=1e-9)
