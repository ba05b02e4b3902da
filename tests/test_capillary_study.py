"""The capillary study's numbers and figures: symmetry, the relative-power table, panels."""

import csv

import numpy as np
import pytest

from fvsolver import load_case, run_case
from fvsolver.errors import CaseError
from fvsolver.study import run_study

pytestmark = pytest.mark.slow

SMALL = {"geometry.length": 12e-6, "robots.count": 2, "output.vtk": False}


def test_theta_and_360_minus_theta_give_the_same_uptakes(root):
    """Mirror images under y -> -y (the grid is symmetric about y = 0)."""
    a, b = (run_case(load_case(root / "cases" / "capillary.toml",
                               {**SMALL, "output.plots": False, "robots.theta_deg": t}))
            for t in (60, 300))
    np.testing.assert_allclose(a.oxygen.robot_uptake, b.oxygen.robot_uptake, rtol=1e-8)
    assert a.flow.pressure_drop == pytest.approx(b.flow.pressure_drop, rel=1e-8)


def test_the_robot_at_the_wall_turned_about_the_axis():
    """Turned by 180 degrees, the robot at the wall is the mirror image x -> -x of the grid:
    the same uptake with flow and in still fluid.  Turned by 90 degrees it would be the
    image under x <-> y, which the cell merging breaks where a wall sliver on the diagonal
    has an x and a y neighbour of equal aperture (4 per z-layer at this grid; it joins the
    x one): 3e-5.  Any other angle cuts the robot and the wall differently: grid-phase
    scatter, within 0.2 % at this (the default) grid (docs/capillary.md)."""
    from fvsolver.gallery import robot_at_wall

    a, b, c, d = (robot_at_wall(0.25e-6, phi_deg=phi) for phi in (0.0, 180.0, 90.0, 22.5))
    for key in ("flow", "still"):
        assert b[key] == pytest.approx(a[key], rel=1e-8)
        assert c[key] == pytest.approx(a[key], rel=1e-4)
        assert d[key] == pytest.approx(a[key], rel=2e-3)


def test_relative_power_table_and_panels(root, tmp_path):
    from fvsolver.io.plots import panels_figure

    case = load_case(root / "cases" / "capillary.toml",
                     {**SMALL, "sweep.robots.theta_deg": [0, 180],
                      "sweep.flow.mean_speed": [2e-4, 1e-3]})
    r = run_study(case, tmp_path, jobs=1, quiet=True)
    assert r.failed == 0 and r.stokes_solves == 2
    with open(tmp_path / "relative_power.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 4 and all(row["average"] and row["last"] for row in rows)
    ref = [row for row in rows if float(row["theta_deg"]) == 0]
    assert all(float(row["average"]) == 1.0 == float(row["last"]) for row in ref)
    for name in ("relative_power.png", "relative_power_uniform.png",
                 "concentration_panels_uniform.png"):
        assert (tmp_path / name).stat().st_size > 10_000
    assert all(float(row["average_power"]) > float(row["last_power"]) > 0 for row in rows)
    # a rerun reuses every point; drawn beside another study (here: itself)
    again = run_study(case, tmp_path, jobs=1, quiet=True, compare=tmp_path)
    assert again.reused == 4 and again.computed == 0
    assert (tmp_path / f"power_vs_{tmp_path.name}_uniform.png").stat().st_size > 10_000
    with pytest.raises(CaseError) as err:
        run_study(case, tmp_path, jobs=1, quiet=True, compare=tmp_path / "nothing")
    assert err.value.key == "--compare"
    panels = {}
    for theta in (0, 180):
        for speed in (2e-4, 1e-3):
            with np.load(tmp_path / "runs" / f"theta_deg={theta}_mean_speed={speed}"
                         / "slice.npz") as z:
                panels[(theta, speed)] = (dict(z), f"{theta} {speed}")
    fig = panels_figure(panels, "test")
    titles = [ax.get_title() for ax in fig.axes if ax.get_title()]
    assert titles == ["180 0.0002", "180 0.001", "0 0.0002", "0 0.001"]
