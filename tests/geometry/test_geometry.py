import math

import numpy as np
import pytest

from fvsolver.case import case_from_dict
from fvsolver.errors import GeometryError
from fvsolver.geometry import axial_positions, build_geometry
from fvsolver.geometry.shapes import Tube, crossing_fraction


def test_axial_positions_match_the_paper():
    np.testing.assert_allclose(axial_positions(5, 34e-6, "uniform", 5.5e-6, 2.5e-6),
                               [6e-6, 11.5e-6, 17e-6, 22.5e-6, 28e-6], rtol=1e-12)
    np.testing.assert_allclose(axial_positions(5, 34e-6, "quadratic", 5.5e-6, 2.5e-6),
                               [6e-6, 8.5e-6, 13e-6, 19.5e-6, 28e-6], rtol=1e-12)


def test_robots_touch_the_wall_at_successive_azimuths():
    case = case_from_dict({"robots": {"theta_deg": 90.0, "standoff": 0.2e-6}})
    g = build_geometry(case)
    assert len(g.robots) == 5
    for k, rb in enumerate(g.robots):
        x, y, _ = rb.center
        assert math.hypot(x, y) == pytest.approx(4e-6 - 1e-6 - 0.2e-6)
        phi = k * math.pi / 2
        assert (x, y) == pytest.approx((2.8e-6 * math.cos(phi), 2.8e-6 * math.sin(phi)), abs=1e-18)


@pytest.mark.parametrize("raw, key", [
    ({"robots": {"radius": 5e-6}, "grid": {"spacing": 1e-6}}, "robots.radius"),
    ({"robots": {"layout": "explicit", "count": 2, "centers": [[0, 0, 1e-5], [0, 0, 1.1e-5]]}},
     "robots"),
    ({"robots": {"layout": "explicit", "count": 1, "centers": [[3.5e-6, 0, 1e-5]]}}, "robots"),
    ({"grid": {"spacing": 0.5e-6}}, "grid.spacing"),
])
def test_impossible_geometries_are_refused(raw, key):
    with pytest.raises(GeometryError) as err:
        build_geometry(case_from_dict(raw))
    assert err.value.key == key


def test_crossing_fraction_is_the_exact_wall_position():
    tube = Tube((0, 0, 0), (0, 0, 1), 1.0)
    rng = np.random.default_rng(1)
    p = np.column_stack([rng.uniform(-0.5, 0.5, 50), rng.uniform(-0.5, 0.5, 50), np.zeros(50)])
    q = p.copy()
    q[:, 0] = 2.0
    t = crossing_fraction(tube, p, q)
    x_wall = p[:, 0] + t * (q[:, 0] - p[:, 0])
    np.testing.assert_allclose(x_wall, np.sqrt(1 - p[:, 1] ** 2), atol=1e-11)


def test_crossing_fraction_finds_a_sign_change_of_unions_and_differences():
    """Kinks (two overlapping spheres cut out of a tube) and segments that cross several
    surfaces: the secant steps keep a bracket, so the result is a sign change of phi to
    1e-12, as plain bisection finds."""
    from fvsolver.geometry.shapes import Difference, Sphere, Union

    shape = Difference(Tube((0, 0, 0), (0, 0, 1), 1.0),
                       Union((Sphere((0.6, 0, 0), 0.5), Sphere((0.6, 0, 0.6), 0.5))))
    rng = np.random.default_rng(2)
    p = rng.uniform(-0.3, 0.3, (4000, 3))
    q = p + rng.normal(size=(4000, 3)) * 0.8
    keep = (shape(*p.T) < 0) & (shape(*q.T) >= 0)
    p, q = p[keep], q[keep]
    t = crossing_fraction(shape, p, q)
    at = lambda s: shape(*(p + s[:, None] * (q - p)).T)  # noqa: E731
    assert (at(t) >= 0).all() and (at(t - 1e-12) < 0).all()
    lo, hi = np.zeros(len(p)), np.ones(len(p))
    for _ in range(45):
        mid = 0.5 * (lo + hi)
        inside = at(mid) < 0
        lo, hi = np.where(inside, mid, lo), np.where(inside, hi, mid)
    single = np.abs(hi - t) <= 1e-11
    assert single.mean() > 0.95  # elsewhere the segment crosses twice: another sign change


def test_fluid_volume_approaches_the_tube_volume():
    g = build_geometry(case_from_dict({"robots": {"count": 0}, "grid": {"spacing": 0.2e-6}}))
    vol = g.fluid_cells * g.grid.cell_volume
    assert vol == pytest.approx(math.pi * 16e-12 * 34e-6, rel=0.01)
    # robots remove their volume
    gr = build_geometry(case_from_dict({"grid": {"spacing": 0.2e-6}}))
    removed = (g.fluid_cells - gr.fluid_cells) * g.grid.cell_volume
    assert removed == pytest.approx(5 * 4 / 3 * math.pi * 1e-18, rel=0.03)
    labels = gr.robot_labels()
    assert set(np.unique(labels)) == {-1, 0, 1, 2, 3, 4}


def test_y_vein_planes():
    g = build_geometry(case_from_dict({"geometry": {"kind": "y_vein"},
                                       "grid": {"spacing": 0.2e-3}}))
    inlet = g.fluid_mask(2)[:, :, 0]
    x = g.grid.centers(0)
    assert inlet[x > 0].any() and inlet[x < 0].any()  # two separate branch inlets
    outlet_area = g.fluid_mask(2)[:, :, -1].sum() * 0.04e-6
    assert outlet_area == pytest.approx(math.pi * 1.25e-3 ** 2, rel=0.05)


def test_stl_export_and_import_round_trip(tmp_path):
    from fvsolver.geometry.surface import export_stl, surface_mesh

    case = case_from_dict({"robots": {"count": 0}, "grid": {"spacing": 0.5e-6},
                           "geometry": {"length": 8e-6}})
    g = build_geometry(case)
    mesh = surface_mesh(g)
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(math.pi * 16e-12 * 8e-6, rel=0.03)
    path = export_stl(g, tmp_path / "capillary.stl")
    g2 = build_geometry(case_from_dict({"geometry": {"kind": "stl", "path": str(path)},
                                        "grid": {"spacing": 0.5e-6}}))
    assert g2.grid.shape[:2] == g.grid.shape[:2]
    m1 = g.fluid_mask()[:, :, 2:-2]
    m2 = g2.fluid_mask()[:, :, : m1.shape[2]]
    assert (m1 == m2).mean() > 0.97
