"""Every figure is written for the kinds it applies to, is a real picture, and plots the
numbers it claims (where that is cheap to check)."""

import numpy as np
import pytest

from fvsolver import load_case, run_case, run_sweep
from fvsolver.io.study_plots import relative_power_figure
from fvsolver.post import relative_power_rows

pytestmark = pytest.mark.slow

SMALL_CAPILLARY = {"geometry.length": 12e-6, "robots.count": 2, "output.vtk": False}


def _picture(path):
    import matplotlib.image as mpimg

    img = mpimg.imread(path)
    assert img.ndim == 3 and min(img.shape[:2]) > 200
    assert img[..., :3].std() > 0.05  # not a blank canvas
    return img


def _pngs(folder):
    return sorted(p.name for p in folder.glob("*.png"))


def test_capillary_figures(root, tmp_path):
    s = run_case(load_case(root / "cases" / "capillary.toml", SMALL_CAPILLARY))
    s.write(tmp_path)
    assert _pngs(tmp_path) == ["concentration_slice.png", "flow_slice.png"]
    for name in _pngs(tmp_path):
        _picture(tmp_path / name)


@pytest.mark.parametrize("mode, pngs", [
    ("voxel", ["concentration_slice.png", "flow_slice.png", "wall_profile.png"]),
    # the axisymmetric mode's flow is the exact Poiseuille profile: no flow figure
    ("axisymmetric", ["concentration_slice.png", "wall_profile.png"]),
])
def test_vein_figures_include_the_wall_profile(root, tmp_path, mode, pngs):
    s = run_case(load_case(root / "cases" / "straight_vein.toml",
                           {"geometry.length": 10e-3, "grid.spacing": 0.25e-3,
                            "flow.model": "poiseuille", "output.vtk": False,
                            "grid.mode": mode}))
    s.write(tmp_path)
    assert _pngs(tmp_path) == pngs
    for name in pngs:
        _picture(tmp_path / name)


def test_still_fluid_has_no_flow_figure(root, tmp_path):
    s = run_case(load_case(root / "cases" / "sphere_in_box.toml",
                           {"geometry.size": 8e-6, "grid.spacing": 0.25e-6,
                            "output.vtk": False}))
    s.write(tmp_path)
    assert _pngs(tmp_path) == ["concentration_slice.png"]
    _picture(tmp_path / "concentration_slice.png")


def test_relative_power_table_and_figure(root, tmp_path):
    case = load_case(root / "cases" / "capillary.toml",
                     {**SMALL_CAPILLARY, "sweep.robots.theta_deg": [0, 180]})
    results = [(p, s.to_dict()) for p, s in run_sweep(case)]
    rows = relative_power_rows(results)
    th, avg, last = ([r[k] for r in rows] for k in ("theta_deg", "average", "last"))
    assert th == [0.0, 180.0]
    assert avg[0] == 1.0 and last[0] == 1.0  # normalised by uniform theta = 0
    up = [np.array([r["uptake"] for r in d["oxygen"]["robots"]]) for _, d in results]
    assert avg[1] == pytest.approx(up[1].mean() / up[0].mean(), rel=1e-12)
    assert last[1] == pytest.approx(up[1][-1] / up[0][-1], rel=1e-12)
    assert last[1] > 1  # alternating sides: the second robot is less shadowed
    _picture(relative_power_figure(rows, tmp_path / "relative_power.png"))
    assert np.isfinite(avg).all()
