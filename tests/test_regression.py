"""The shipped cases at coarse grids, pinned: a change to any of these numbers is a change in
what fvsolver computes and must be deliberate (its commit says which number moved and why;
the numbers' history is in docs/solver-notes.md, "The pinned numbers and why they moved").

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
    (0, 1.1833674700842332, [1.720380289285906e-14, 1.0226726062819213e-14,
                             7.124558137198337e-15, 5.037984865817339e-15,
                             3.784813215328677e-15]),
    (180, 1.1984962870275762, [1.7761460121540267e-14, 1.2687424169506595e-14,
                               7.835288576606018e-15, 4.97568793200551e-15,
                               3.1949718911855554e-15]),
])
def test_capillary(root, theta, ratio, uptake):
    s = _run(root, "capillary", **{"robots.theta_deg": theta})
    assert s.flow.pressure_drop / s.flow.pressure_drop_empty == pytest.approx(ratio, rel=REL)
    np.testing.assert_allclose(s.oxygen.robot_uptake, uptake, rtol=REL)


def test_straight_vein(root):
    s = _run(root, "straight_vein", **{"grid.spacing": 0.2e-3, "grid.mode": "voxel"})
    at = (1e-3, 5e-3, 20e-3)
    np.testing.assert_allclose(_profile(s, "cup_mixed", at),
                               [4.765818314469436e+21, 3.8130709173901334e+21,
                                9.133237609079838e+20], rtol=REL)
    np.testing.assert_allclose(_profile(s, "wall", at),
                               [4.3484830081265104e+21, 1.174224287218892e+21, 0.0],
                               rtol=REL, atol=1e15)
    assert s.oxygen.sink_total == pytest.approx(666750954247192.1, rel=REL)


def test_straight_vein_axisymmetric(root):
    """The shipped C2 case: axisymmetric mode at its default r-z grid (41 x 400 rings)."""
    s = _run(root, "straight_vein")
    at = (1e-3, 5e-3, 20e-3)
    np.testing.assert_allclose(_profile(s, "cup_mixed", at),
                               [4.783951766680294e+21, 3.8946191103764023e+21,
                                9.342858070118401e+20], rtol=REL)
    np.testing.assert_allclose(_profile(s, "wall", at),
                               [8.375300481650212e+20, 3.9325104408040136e+18, 0.0],
                               rtol=REL, atol=1e15)
    assert s.oxygen.sink_total == pytest.approx(666750777203318.1, rel=REL)


def test_y_vein(root):
    """The Y-vein at 0.2 mm: its axial extent in whole voxels (75), the branch split, the
    pressure drop, the cup-mixed profile and the sink."""
    s = _run(root, "y_vein", **{"grid.spacing": 0.2e-3})
    assert s.geometry.grid.shape[2] == 75
    assert s.geometry.grid.spacing[2] == pytest.approx((8e-3 + 8e-3 * np.cos(np.pi / 6)) / 75)
    split = {k: v / s.flow.flow_rate for k, v in s.flow.branch_flows.items()}
    assert split == pytest.approx({"branch_0": 0.5466861498639876,
                                   "branch_1": 0.4533138501360125}, rel=REL)
    assert s.flow.pressure_drop == pytest.approx(0.2768128514170145, rel=REL)
    np.testing.assert_allclose(_profile(s, "cup_mixed", (2e-3, 8e-3, 12e-3)),
                               [4.271912532992167e+21, 2.2264335989828763e+21,
                                1.3453522133761023e+21], rtol=REL)
    assert s.oxygen.sink_total == pytest.approx(1001917732450678.9, rel=REL)


def test_sphere_in_box(root):
    s = _run(root, "sphere_in_box", **{"grid.spacing": 0.25e-6})
    np.testing.assert_allclose(s.oxygen.robot_uptake, [2.80948102689724e-14], rtol=REL)
