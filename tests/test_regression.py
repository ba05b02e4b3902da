"""The shipped cases at coarse grids, pinned: a change to any of these numbers is a change in
what fvsolver computes and must be deliberate (its commit says which number moved and why).

Tolerance 1e-6 relative: far above the solver tolerances (Stokes 1e-9, oxygen 1e-10), far
below any modelling or discretisation change.
"""

import numpy as np
import pytest

from fvsolver import load_case, run_case

pytestmark = pytest.mark.slow

OFF = {"output.vtk": False, "output.plots": False}
REL = 1e-6


def _run(root, name, **overrides):
    return run_case(load_case(root / "cases" / f"{name}.toml", {**OFF, **overrides}))


def _profile(summary, key, at):
    p = summary.to_dict()["oxygen"]["profiles"][key]
    return [float(np.interp(z, p["s"], p["c"])) for z in at]


@pytest.mark.parametrize("theta, ratio, uptake", [
    (0, 1.1833674700842332, [1.7101472442686082e-14, 1.016823435613965e-14,
                             7.11069687124807e-15, 5.049039944361383e-15,
                             3.816026566737187e-15]),
    (180, 1.1984962870275762, [1.7675450081261823e-14, 1.2675106856718429e-14,
                               7.842957603592186e-15, 4.997653444849046e-15,
                               3.2196481880451468e-15]),
])
def test_capillary(root, theta, ratio, uptake):
    s = _run(root, "capillary", **{"robots.theta_deg": theta})
    assert s.flow.pressure_drop / s.flow.pressure_drop_empty == pytest.approx(ratio, rel=REL)
    np.testing.assert_allclose(s.oxygen.robot_uptake, uptake, rtol=REL)


def test_straight_vein(root):
    s = _run(root, "straight_vein", **{"grid.spacing": 0.2e-3})
    at = (1e-3, 5e-3, 20e-3)
    np.testing.assert_allclose(_profile(s, "cup_mixed", at),
                               [4.760590085868992e+21, 3.8525347625665414e+21,
                                9.133286051684604e+20], rtol=REL)
    np.testing.assert_allclose(_profile(s, "wall", at),
                               [4.311181826064087e+21, 8.447339043143784e+20, 0.0],
                               rtol=REL, atol=1e15)
    assert s.oxygen.sink_total == pytest.approx(666752282935168.0, rel=REL)


def test_y_vein(root):
    """Moved once, deliberately, by the one spacing rule of all kinds (fitted_grid): the axial
    extent is now divided into whole voxels (75 of 0.19904 mm) instead of being rounded to
    whole 0.2 mm voxels (75, extent 15.0 mm instead of 14.928 mm).  Before: split 0.5467168 /
    0.4532832, dp 0.2787563 Pa, cup-mixed 4.289644e21, 2.257196e21, 1.360626e21, sink
    1.0025917e15."""
    s = _run(root, "y_vein", **{"grid.spacing": 0.2e-3})
    assert s.geometry.grid.shape[2] == 75
    assert s.geometry.grid.spacing[2] == pytest.approx((8e-3 + 8e-3 * np.cos(np.pi / 6)) / 75)
    split = {k: v / s.flow.flow_rate for k, v in s.flow.branch_flows.items()}
    assert split == pytest.approx({"branch_0": 0.5466861498639876,
                                   "branch_1": 0.4533138501360125}, rel=REL)
    assert s.flow.pressure_drop == pytest.approx(0.2768128514170145, rel=REL)
    np.testing.assert_allclose(_profile(s, "cup_mixed", (2e-3, 8e-3, 12e-3)),
                               [4.296751077872226e+21, 2.267642408753374e+21,
                                1.3642081299938298e+21], rtol=REL)
    assert s.oxygen.sink_total == pytest.approx(1000718441220791.5, rel=REL)


def test_sphere_in_box(root):
    s = _run(root, "sphere_in_box", **{"grid.spacing": 0.25e-6})
    np.testing.assert_allclose(s.oxygen.robot_uptake, [2.80948102689724e-14], rtol=REL)
