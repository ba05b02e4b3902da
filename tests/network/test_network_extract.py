"""A network's piece in 3-D: the junction vessel, the extracted case, and the 1-D model of the
piece beside the 3-D solution."""

import math
import subprocess
import sys

import numpy as np
import pytest

from fvsolver.case import case_from_dict
from fvsolver.errors import CaseError
from fvsolver.flow import solve_flow
from fvsolver.geometry import build_geometry

JUNCTION = {"kind": "junction", "trunk_diameter": 20e-6, "trunk_length": 40e-6,
            "branch_diameters": [14e-6, 16e-6], "branch_lengths": [40e-6, 50e-6],
            "branch_angles_deg": [30.0, -40.0]}


def junction_case(direction, **geometry):
    trunk_end = ("inlet", "outlet") if direction == "diverging" else ("outlet", "inlet")
    return case_from_dict({"name": "j", "geometry": {**JUNCTION, "direction": direction,
                                                     **geometry},
                           "grid": {"spacing": 2.5e-6}, "oxygen": {"enabled": False},
                           "flow": {trunk_end[0]: "profile", trunk_end[1]: "pressure"}})


def test_a_junction_splits_the_same_flow_either_way_and_conserves_it():
    """Stokes flow is reversible: a diverging junction driven by the trunk's profile splits
    its flow between the branches as the converging one (same vessel, flow reversed) draws
    it; the branches' sections carry the trunk's flow (div u = 0)."""
    shares = {}
    for direction in ("converging", "diverging"):
        case = junction_case(direction)
        g = build_geometry(case)
        flow = solve_flow(g, case.flow)
        total = sum(flow.branch_flows.values())
        assert abs(total - flow.flow_rate) <= 1e-8 * flow.flow_rate
        assert abs(flow.outflow_rate - flow.flow_rate) <= 1e-8 * flow.flow_rate
        shares[direction] = flow.branch_flows["branch_0"] / total
    assert 0.2 < shares["converging"] < 0.8
    assert abs(shares["converging"] - shares["diverging"]) < 1e-6


def test_the_junction_keeps_one_branch_length_and_cuts_the_other_at_its_plane():
    case = junction_case("converging")
    g = case.geometry
    a0, a1 = (math.radians(a) for a in JUNCTION["branch_angles_deg"])
    plane = min(40e-6 * math.cos(a0), 50e-6 * math.cos(a1))
    assert g.branch_plane() == pytest.approx(plane)
    lengths = g.branch_axis_lengths()
    assert min(abs(lengths[0] - 40e-6), abs(lengths[1] - 50e-6)) < 1e-15
    assert lengths[0] <= 40e-6 + 1e-15 and lengths[1] <= 50e-6 + 1e-15
    grid = build_geometry(case).grid
    assert grid.origin[2] == pytest.approx(-plane)
    assert grid.upper[2] == pytest.approx(40e-6)


@pytest.mark.parametrize("change, key", [
    ({"branch_angles_deg": [30.0, 34.0]}, "geometry.branch_angles_deg"),  # overlap
    ({"branch_angles_deg": [30.0, 85.0]}, "geometry.branch_angles_deg"),
    ({"branch_angles_deg": [0.0, 30.0]}, "geometry.branch_angles_deg"),
    ({"branch_lengths": [12e-6, 50e-6]}, "geometry.branch_lengths"),
    ({"branch_diameters": [14e-6, -1.0]}, "geometry.branch_diameters"),
    ({"direction": "sideways"}, "geometry.direction"),
    ({"section_names": ["a", "a"]}, "geometry.section_names"),
])
def test_a_junction_that_cannot_be_built_is_refused_naming_its_key(change, key):
    with pytest.raises(CaseError) as err:
        junction_case(**{"direction": "converging", **change})
    assert key in str(err.value)


@pytest.fixture
def small_y(tmp_path, write_network, case_of):
    """A solved network: a 20 um parent splitting into 14 um daughters at 36.9 degrees,
    short enough for a coarse 3-D piece."""
    from fvsolver.network import run_network

    nodes = [("in", 0, 0, 0, "flow", 10.0, 0.45, 95.0), ("j", 60, 0, 0, "", "", "", ""),
             ("a", 108, 36, 0, "pressure", 20.0, "", ""),
             ("b", 108, -36, 0, "pressure", 20.0, "", "")]
    segments = [("p", "in", "j", 20.0), ("da", "j", "a", 14.0), ("db", "j", "b", 14.0)]
    return run_network(case_of(write_network(tmp_path / "y", nodes, segments)))


def test_the_piece_of_a_bifurcation_is_found_with_its_angles(small_y):
    from fvsolver.network.extract import find_piece, parse_segments

    piece = find_piece(small_y, parse_segments("da, p, db", small_y.net))
    assert piece.kind == "diverging"
    assert small_y.net.seg_names[piece.trunk] == "p"
    assert sorted(abs(a) for a in piece.angles) == pytest.approx([36.8699] * 2, abs=1e-3)
    assert piece.angles[0] * piece.angles[1] < 0  # on opposite sides of the trunk
    assert piece.c_in == pytest.approx(small_y.oxygen.c_in[piece.trunk])


@pytest.mark.parametrize("text, words", [
    ("p, zz", "no segment named zz"),
    ("p, da", "a piece is one segment or the three"),
    ("p, p", "named twice"),
    (" , ", "give one segment"),
])
def test_a_piece_that_is_none_is_refused_naming_extract(small_y, text, words):
    from fvsolver.network.extract import find_piece, parse_segments

    with pytest.raises(CaseError) as err:
        find_piece(small_y, parse_segments(text, small_y.net))
    assert "--extract" in str(err.value) and words in str(err.value)


def test_a_straight_piece_agrees_with_its_1d_model_as_the_grid_is_refined(small_y, tmp_path):
    """One segment: the 3-D robot uptake approaches the 1-D model's (a cross-section this
    narrow is well mixed) and the 3-D O2 balance closes; the difference shrinks with h."""
    from fvsolver.network.extract import check_piece

    diffs = []
    for cells in (6, 12):
        check = check_piece(small_y, "p", tmp_path / f"c{cells}", cells=cells)
        rows = {r["quantity"]: r for r in check.record["rows"]}
        assert abs(check.record["oxygen_balance_3d"]) < 1e-8
        one = rows["robot uptake"]
        assert one["piece_1d"] > 0 and one["piece_3d"] > 0
        diffs.append(abs(one["relative_difference"]))
        assert not (tmp_path / f"c{cells}").exists()  # check_piece writes nothing
    assert diffs[1] < 0.7 * diffs[0]
    assert diffs[1] < 0.01


@pytest.mark.slow
def test_extract_writes_a_case_that_runs_and_the_table(small_y, root, tmp_path):
    """Through the command line on the shipped mesentery: piece.toml, piece/ and the table;
    the written case runs with fvsolver run; a bad --extract is one line, exit 2."""
    out = tmp_path / "x"
    cmd = [sys.executable, "-m", "fvsolver", "network", "cases/mesentery.toml", "--out",
           str(out), "--quiet"]
    r = subprocess.run(cmd + ["--extract", "13"], cwd=root, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    for name in ("piece.toml", "piece/summary.json", "piece_check.csv", "piece_check.json"):
        assert (out / name).is_file(), name
    header = (out / "piece_check.csv").read_text().splitlines()[0]
    assert header == "quantity,unit,network_1d,piece_1d,piece_3d,relative_difference"
    again = subprocess.run([sys.executable, "-m", "fvsolver", "run", str(out / "piece.toml"),
                            "--out", str(tmp_path / "again"), "--quiet"], cwd=root,
                           capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    import json

    a = json.loads((out / "piece" / "summary.json").read_text())["oxygen"]
    b = json.loads((tmp_path / "again" / "summary.json").read_text())["oxygen"]
    assert np.isclose(a["volumetric_sink"], b["volumetric_sink"], rtol=1e-9)
    bad = tmp_path / "bad"
    r = subprocess.run(cmd[:-3] + ["--out", str(bad), "--extract", "13,14"], cwd=root,
                       capture_output=True, text=True, timeout=300)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "--extract" in lines[0], r.stderr
    assert not bad.exists()


def test_a_branch_beyond_80_degrees_of_the_trunk_is_refused(tmp_path, write_network, case_of):
    """A T: the daughters leave at 90 degrees and never reach an end plane of a 3-D piece."""
    from fvsolver.network import run_network
    from fvsolver.network.extract import find_piece, parse_segments

    nodes = [("in", 0, 0, 0, "flow", 10.0, 0.45, 95.0), ("j", 60, 0, 0, "", "", "", ""),
             ("a", 60, 50, 0, "pressure", 20.0, "", ""),
             ("b", 60, -50, 0, "pressure", 20.0, "", "")]
    segments = [("p", "in", "j", 20.0), ("da", "j", "a", 14.0), ("db", "j", "b", 14.0)]
    r = run_network(case_of(write_network(tmp_path / "t", nodes, segments)))
    with pytest.raises(CaseError) as err:
        find_piece(r, parse_segments("p,da,db", r.net))
    assert "--extract" in str(err.value) and "90 degrees" in str(err.value)
