"""The robot beside a red cell: the exact two-sphere reference, the Evans-Fung cell, the
kind's verification against the reference, and its study files."""

import math

import numpy as np
import pytest

from fvsolver import gallery
from fvsolver.case import case_from_dict
from fvsolver.errors import CaseError
from fvsolver.geometry import build_geometry
from fvsolver.geometry.cell_robot import Biconcave
from fvsolver.geometry.two_spheres import capacitance, images


@pytest.mark.parametrize("a1, a2, gap", [(3.9e-6, 1e-6, 0.5e-6), (1e-6, 1e-6, 0.2e-6),
                                         (2e-6, 1e-6, 0.05e-6), (1e-6, 3e-6, 2e-6)])
def test_bispherical_series_equals_the_images(a1, a2, gap):
    d = a1 + a2 + gap
    c11, c22, c12 = capacitance(a1, a2, d)
    one = images((0, 0, 0), a1, 1.0, (d, 0, 0), a2, 0.0)
    two = images((0, 0, 0), a1, 0.0, (d, 0, 0), a2, 1.0)
    assert one.charge(1) == pytest.approx(c11, rel=1e-12)
    assert one.charge(2) == pytest.approx(c12, rel=1e-12)
    assert two.charge(1) == pytest.approx(c12, rel=1e-12)
    assert two.charge(2) == pytest.approx(c22, rel=1e-12)
    # the image field holds the spheres at their values
    t = np.linspace(0, np.pi, 13)
    assert np.allclose(one(a1 * np.cos(t), a1 * np.sin(t), 0.0), 1.0, atol=1e-12)
    assert np.allclose(one(d + a2 * np.cos(t), 0.0, a2 * np.sin(t)), 0.0, atol=1e-12)


def test_spheres_far_apart_are_isolated():
    c11, c22, c12 = capacitance(1e-6, 2e-6, 1e-3)
    assert c11 == pytest.approx(1e-6, rel=1e-5) and c22 == pytest.approx(2e-6, rel=1e-5)
    assert c12 == pytest.approx(-1e-6 * 2e-6 / 1e-3, rel=1e-5)


@pytest.mark.slow
def test_two_sphere_uptake_converges_at_second_order():
    rows = [gallery.two_spheres(dx) for dx in (0.25e-6, 0.5e-6 / 3, 0.125e-6)]
    assert abs(rows[0]["error"]) < 0.01  # the default resolution, a/dx = 4
    order = gallery.observed_order([r["dx"] for r in rows], [r["error"] for r in rows])
    assert order >= 1.8, [r["error"] for r in rows]
    assert abs(rows[-1]["release_error"]) < abs(rows[0]["release_error"])
    assert all(abs(r["balance"]) < 1e-8 for r in rows)


def test_evans_fung_cell_and_the_robot_placements():
    cell = Biconcave((0.0, 0.0, 0.0), 7.82e-6)
    assert 2 * cell.half_thickness(0.0) == pytest.approx(0.81e-6)
    r = np.linspace(0, 3.91e-6, 2001)
    assert 2 * cell.half_thickness(r).max() == pytest.approx(2.58e-6, rel=0.01)  # Evans-Fung
    assert cell(0, 0, 0) < 0 < cell(0, 0, 1e-6) and cell(4e-6, 0, 0) > 0
    for side in ("face", "rim"):
        case = case_from_dict({"geometry": {"kind": "cell_robot", "side": side,
                                            "gap": 0.3e-6}})
        c = np.array(case.geometry.robot_center(1e-6))  # cell centre at 0
        # the smallest distance from the robot's centre to the cell's surface, sampled
        rr = np.linspace(0, 3.9e-6, 4001)
        body = Biconcave((0.0, 0.0, 0.0), 7.8e-6)
        phi = np.linspace(0, 2 * np.pi, 181)
        R, P = np.meshgrid(rr, phi)
        pts = [np.stack([R * np.cos(P), R * np.sin(P), s * body.half_thickness(R)], -1)
               for s in (1, -1)]
        dist = min(np.linalg.norm(p - c, axis=-1).min() for p in pts)
        assert dist - 1e-6 == pytest.approx(0.3e-6, abs=2e-9), side


def test_cell_robot_refuses_what_it_cannot_take():
    base = {"geometry": {"kind": "cell_robot"}}
    with pytest.raises(CaseError, match="geometry.far_field"):
        case_from_dict({"geometry": {"kind": "cell_robot", "far_field": "exact"}})
    with pytest.raises(CaseError, match="robots.count"):
        case_from_dict({**base, "robots": {"count": 2}})
    with pytest.raises(CaseError, match="oxygen.red_cells"):
        case_from_dict({**base, "oxygen": {"red_cells": True, "inlet": 7e22}})
    with pytest.raises(Exception, match="geometry.size"):
        build_geometry(case_from_dict({"geometry": {"kind": "cell_robot", "size": 9e-6}}))


@pytest.mark.slow
def test_cell_robot_study_writes_uptake_against_gap(tmp_path):
    from fvsolver.io.results import read_csv
    from fvsolver.study import run_study

    case = case_from_dict({"name": "cr", "geometry": {"kind": "cell_robot", "size": 16e-6},
                           "sweep": {"geometry.gap": [0.5e-6, 1.5e-6]}})
    r = run_study(case, tmp_path / "cr", jobs=1, quiet=True)
    assert r.failed == 0
    rows = read_csv(tmp_path / "cr" / "uptake_vs_gap.csv")
    up = [float(row["relative_uptake"]) for row in rows]
    assert up[0] > up[1] > 1.0  # the cell feeds the robot more the closer it sits
    assert all(float(row["cell_release"]) > 0 for row in rows)
    for f in ("uptake_vs_gap.png", "concentration_slices.png"):
        assert (tmp_path / "cr" / f).is_file()
    assert math.isfinite(up[0])
