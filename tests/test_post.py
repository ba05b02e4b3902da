"""Post-processing: the wall line and cup-mixed profiles on fields with known answers."""

import numpy as np
import pytest

from fvsolver.case import case_from_dict
from fvsolver.flow import solve_flow
from fvsolver.geometry import Geometry, WallLine, build_geometry
from fvsolver.post import cup_mixed, oxygen_summary, wall_line


@pytest.fixture(scope="module")
def tube():
    case = case_from_dict({"robots": {"count": 0}, "grid": {"spacing": 0.5e-6},
                           "geometry": {"length": 6e-6}, "flow": {"model": "poiseuille"}})
    g = build_geometry(case)
    return g, solve_flow(g, case.flow)


def _on_side(g, side):
    return Geometry(g.vessel, g.grid, g.lumen, g.robots, open_ends=g.open_ends,
                    inlet_area=g.inlet_area, outlet_area=g.outlet_area, length=g.length,
                    hydraulic_diameter=g.hydraulic_diameter, wall_line=WallLine(side))


@pytest.mark.parametrize("side", [1, -1])
def test_wall_line_recovers_the_wall_value_of_a_field_quadratic_near_the_wall(tube, side):
    """c = 3 + 2 (|x| - x_w)^2 / R^2 in the row nearest y = 0, x_w the true wall there:
    the two-cell quadratic fit gives c_w = 3 exactly, in every layer."""
    g = _on_side(tube[0], side)
    grid = g.grid
    j = int(np.argmin(np.abs(grid.centers(1))))
    R = 4e-6
    xw = np.sqrt(R * R - grid.centers(1)[j] ** 2)
    x = grid.centers(0)[:, None, None]
    c = np.broadcast_to(3 + 2 * (np.abs(x) - xw) ** 2 / R ** 2, grid.shape).copy()
    s, cw = wall_line(g, c)
    np.testing.assert_allclose(cw, 3.0, rtol=1e-9)
    np.testing.assert_allclose(s, grid.centers(2) - grid.origin[2], rtol=1e-12)


def test_cup_mixed_of_a_field_constant_in_each_layer_is_that_constant(tube):
    g, flow = tube
    z = g.grid.centers(2)
    c = np.broadcast_to(1.0 + z / z[-1], g.grid.shape)
    s, cm = cup_mixed(g, flow, c)
    np.testing.assert_allclose(cm, 1.0 + z / z[-1], rtol=1e-12)
    np.testing.assert_allclose(s, z - g.grid.origin[2], rtol=1e-12)


def test_oxygen_summary_profiles_follow_the_geometry():
    from fvsolver import run_case

    case = case_from_dict({"geometry": {"kind": "sphere_in_box", "size": 8e-6},
                           "grid": {"spacing": 0.25e-6},
                           "output": {"vtk": False, "plots": False}})
    s = run_case(case)
    d = oxygen_summary(s.geometry, s.flow, s.oxygen)
    assert "profiles" not in d  # closed box, no flow
    assert d["robots"][0]["uptake"] == pytest.approx(float(s.oxygen.robot_uptake[0]))
    assert d["uptake_mean"] == pytest.approx(d["robots"][0]["uptake"])
    assert d["total_uptake"] == pytest.approx(d["inflow"] - d["outflow"], rel=1e-8)
