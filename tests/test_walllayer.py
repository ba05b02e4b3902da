"""The wall layer (fvsolver.walllayer): its strip's geometry and flow on a straight tube,
its agreement with the converged axisymmetric wall, its balance, and its refusals."""

import logging
import math

import numpy as np
import pytest

from fvsolver import CaseError, case_from_dict, load_case, run_case
from fvsolver.gallery import rz_levels
from fvsolver.geometry import build_geometry
from fvsolver.walllayer import plane_data, strip_grid, strip_mesh, velocity_fit

R, U = 1e-3, 2.5e-3  # the straight vein's radius and mean speed
VEIN = {"geometry": {"kind": "straight_vein", "length": 3e-3},
        "flow": {"model": "poiseuille"}, "population": {"strategy": "full"},
        "output": {"vtk": False, "plots": False}}
Z = (1e-3, 2e-3)


def _voxel_vein(h, **over):
    return case_from_dict({**VEIN, "grid": {"mode": "voxel", "spacing": [h, h, 1e-4]},
                           **over})


def test_strip_of_a_straight_tube_is_the_wedge_of_its_outer_rings():
    """On a tube the strip is R - depth < r < R per unit wall width: volume, s-face fluxes
    (the rings' Poiseuille flows / 2 pi R) and no flux across n, to rounding."""
    geo = build_geometry(_voxel_vein(1e-4))
    depth = 3e-4
    sg = strip_grid(geo, depth, 2e-6, 1.1, 1e-4)
    p = sg.path
    assert np.abs(p.x[:, 0] - R).max() < 1e-12
    assert np.abs(p.nu - [-1.0, 0.0]).max() < 1e-12
    assert p.kappa_t == pytest.approx(1 / R, rel=1e-6)
    a = np.full(len(p.s), 4 * U / R)  # u = 2U(1 - r^2/R^2) = 2U(2n/R - n^2/R^2)
    b = np.full(len(p.s), -2 * U / R ** 2)
    mesh = strip_mesh(sg, a, b, np.ones(sg.shape[0]))
    length = p.s[-1]
    assert mesh.volume.sum() == pytest.approx(length * (depth - depth ** 2 / (2 * R)),
                                              rel=1e-5)  # the kappa_t fit: 1e-6
    r = R - sg.n
    ring = 2 * math.pi * U * (r ** 2 - r ** 4 / (2 * R * R))  # flow inside radius r
    inlet = mesh.dir_F[mesh.dir_dir == -3]
    assert inlet == pytest.approx((ring[:-1] - ring[1:]) / (2 * math.pi * R), rel=1e-5)
    across = mesh.axis == 0
    assert np.abs(mesh.F[across]).max() <= 1e-12 * inlet.max()
    assert mesh.out_F.sum() == pytest.approx(inlet.sum(), rel=1e-12)


def test_velocity_fit_recovers_the_poiseuille_profile():
    case = _voxel_vein(5e-5, oxygen={"enabled": False})
    s = run_case(case)
    sg = strip_grid(s.geometry, 3e-4, 2e-6, 1.1, 1e-4)
    plane = plane_data(s.geometry, s.flow, np.zeros(s.geometry.grid.shape))
    a, b = velocity_fit(s.geometry, plane, sg.path, 3e-4)
    # the face velocities are the exact profile's: the fit is exact up to the transverse
    # curvature's finite difference (1e-6 relative in kappa_t)
    assert a == pytest.approx(4 * U / R, rel=1e-7)
    assert b == pytest.approx(-2 * U / R ** 2, rel=1e-7)


def test_wall_layer_of_a_coarse_voxel_solve_is_the_converged_wall():
    """50 um voxels put the ~15 um depleted layer in one cell (their own wall value is
    2.7 times too high); the wall layer on them, with their Stokes flow, is the axisymmetric
    mode's converged wall value (its grid twice as fine as the shipped one) to 1 %."""
    rz = run_case(case_from_dict({**VEIN, "grid": rz_levels(2)[1]})).to_dict()
    wall = rz["oxygen"]["profiles"]["wall"]
    ref = np.interp(Z, wall["s"], wall["c"])
    d = run_case(_voxel_vein(5e-5, flow={"model": "stokes"})).to_dict()
    prof = d["oxygen"]["profiles"]
    layer = np.interp(Z, prof["wall_layer"]["s"], prof["wall_layer"]["c"])
    voxel = np.interp(Z, prof["wall"]["s"], prof["wall"]["c"])
    assert np.abs(layer / ref - 1).max() < 0.01
    assert np.abs(voxel / ref - 1).max() > 0.5
    info = d["oxygen"]["wall_layer"]
    assert info["depth"] == 3e-4 and info["balance_relative_error"] < 1e-10


@pytest.mark.slow
@pytest.mark.parametrize("over", [
    {"population.strategy": "full"},
    {"population.strategy": "wall_avoid"},
    {"population.strategy": "fraction"},
    {"oxygen.red_cells": False, "oxygen.inlet": 1.0, "population.count": 1e10},
])
def test_wall_layer_of_the_half_y_vein_closes_its_balance(root, over):
    case = load_case(root / "cases" / "y_vein.toml",
                     {"grid.spacing": 2e-4, "geometry.half_domain": True,
                      "output.vtk": False, "output.plots": False, **over})
    d = run_case(case).to_dict()
    info = d["oxygen"]["wall_layer"]
    assert info["depth"] == pytest.approx(4e-4) and info["balance_relative_error"] < 1e-10
    prof = d["oxygen"]["profiles"]["wall_layer"]
    c = np.asarray(prof["c"])
    c_in = case.oxygen.inlet
    assert np.all(np.diff(prof["s"]) > 0) and c.min() >= 0 and c.max() <= c_in * (1 + 1e-9)
    if over.get("population.strategy") == "wall_avoid":
        # no robots within 0.3 mm of the wall: the buffered layer keeps the inlet's oxygen
        assert c.min() > 0.999 * c_in


def test_wall_path_of_the_y_vein_is_the_papers_line(root):
    """The outer wall of the 30 degree branch (1 mm from its axis), then the main vessel's
    wall at x = 1.25 mm, on the plane y = 0."""
    case = load_case(root / "cases" / "y_vein.toml", {"geometry.half_domain": True})
    p = strip_grid(build_geometry(case), 3e-4, 2e-6, 1.1, 1e-4).path
    a = math.radians(30)
    axis = np.array([math.sin(a), -math.cos(a)])  # the branch's axis direction in (x, z)
    branch = p.x[:, 1] < -1e-3
    main = p.x[:, 1] > 0.5e-3
    off = p.x[branch] @ np.array([axis[1], -axis[0]])  # distance from the branch's axis
    assert np.abs(np.abs(off) - 1e-3).max() < 1e-9
    assert np.abs(p.x[main, 0] - 1.25e-3).max() < 1e-9
    angle = np.degrees(np.arctan2(p.t[:, 0], p.t[:, 1]))
    assert np.abs(angle[branch] + 30).max() < 1e-6 and np.abs(angle[main]).max() < 1e-6
    assert p.kappa_t[branch] == pytest.approx(1e3, rel=1e-5)
    assert p.kappa_t[main] == pytest.approx(0.8e3, rel=1e-5)


def test_wall_layer_is_skipped_on_grids_too_coarse_for_it(root, caplog):
    case = load_case(root / "cases" / "y_vein.toml",
                     {"grid.spacing": 3e-4, "geometry.half_domain": True,
                      "output.vtk": False, "output.plots": False})
    with caplog.at_level(logging.WARNING):
        d = run_case(case).to_dict()
    assert "wall_layer" not in d["oxygen"]["profiles"] and "wall_layer" not in d["oxygen"]
    assert "wall layer skipped" in caplog.text


@pytest.mark.parametrize("over, key", [
    ({"wall_layer.depth": 0.9e-3}, "wall_layer.depth"),
    ({"wall_layer.wall_spacing": 1e-4}, "wall_layer.wall_spacing"),
    ({"wall_layer.grading": 3.0}, "wall_layer.grading"),
])
def test_bad_wall_layer_settings_are_refused(root, over, key):
    with pytest.raises(CaseError) as err:
        case = load_case(root / "cases" / "y_vein.toml",
                         {"grid.spacing": 2e-4, "geometry.half_domain": True, **over})
        run_case(case)
    assert err.value.key == key


@pytest.mark.slow
def test_wall_layer_of_the_full_y_vein_is_the_half_domains(root):
    """The full domain's grid has a row of centres on y = 0 and the half domain's a mirror
    row beside it: their wall layers agree (at 200 um, 0.2 %; with the zero-weight row below
    the plane in the full domain's velocity fit they differed by 2 %)."""
    walls = []
    for half in (True, False):
        d = run_case(load_case(root / "cases" / "y_vein.toml",
                               {"grid.spacing": 2e-4, "geometry.half_domain": half,
                                "output.vtk": False, "output.plots": False})).to_dict()
        prof = d["oxygen"]["profiles"]["wall_layer"]
        walls.append(np.interp([2e-3, 5e-3], prof["s"], prof["c"]))
    assert np.abs(walls[1] / walls[0] - 1).max() < 0.01
