import math

import numpy as np
import pytest
import scipy.sparse as sp

from fvsolver import gallery
from fvsolver.case import case_from_dict
from fvsolver.errors import ConvergenceError
from fvsolver.flow import (
    EndCondition,
    assemble_stokes,
    cross_section_profile,
    empty_pressure_drop,
    solve_flow,
)
from fvsolver.geometry import build_geometry


def test_poiseuille_resistance_and_order():
    conv = gallery.poiseuille_convergence((5, 8, 10, 16, 20))
    at10 = next(r for r in conv["rows"] if r["R/dx"] == 10)
    assert abs(at10["error"]) < 0.01
    assert conv["order"] >= 1.5
    # the finest grid is the most accurate, and well inside 0.2 %
    assert abs(conv["rows"][-1]["error"]) < 2e-3


@pytest.fixture(scope="module")
def capillary_flow():
    return gallery.robot_resistance(0.25e-6, 0.0)


def test_divergence_free_and_no_flow_in_solid(capillary_flow):
    assert capillary_flow["divergence"] < 1e-8
    assert capillary_flow["solid_velocity"] == 0.0
    f, g = capillary_flow["flow"], capillary_flow["geometry"]
    # cells in robots whose six faces are all solid carry exactly no velocity
    solid = g.robot_labels() >= 0
    for a in range(3):
        m = g.fluid_mask(a)
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[a], hi[a] = slice(0, -1), slice(1, None)
        solid &= ~m[tuple(lo)] & ~m[tuple(hi)]
    assert solid.sum() > 100
    assert np.abs(f.cell_velocity()[solid]).max() == 0.0


def test_flow_rate_conserved_and_robots_raise_resistance(capillary_flow):
    f = capillary_flow["flow"]
    assert f.flow_rate == pytest.approx(1e-3 * math.pi * 16e-12, rel=1e-12)
    assert abs(f.outflow_rate - f.flow_rate) / f.flow_rate < 1e-8
    # the paper reports about 20 %; our converged value is 18-19 %
    assert 1.1 < capillary_flow["ratio"] < 1.3


def test_mirror_symmetry_of_the_empty_tube():
    r = gallery.poiseuille_resistance(10)
    assert gallery.mirror_asymmetry(r["flow"], r["geometry"], r["mean_speed"]) < 1e-8


def _small_system(inlet_kind="profile", outlet_kind="pressure"):
    case = case_from_dict({"robots": {"count": 1, "layout": "explicit",
                                      "centers": [[2.9e-6, 0.0, 3e-6]]},
                           "geometry": {"length": 6e-6}, "grid": {"spacing": 0.25e-6}})
    g = build_geometry(case)
    prof, _ = cross_section_profile(g, 0, 1e-3 * g.inlet_area)
    ends = {"profile": EndCondition("profile", prof), "pressure": EndCondition("pressure")}
    return g, assemble_stokes(g, 1.2e-3, ends[inlet_kind], ends[outlet_kind])


@pytest.mark.parametrize("inlet, outlet", [("profile", "pressure"), ("pressure", "profile")])
def test_velocity_blocks_are_symmetric_m_matrices(inlet, outlet):
    _, s = _small_system(inlet, outlet)
    for A in s.A:
        assert abs(A - A.T).max() <= 1e-12 * abs(A).max()
        off = A - sp.diags(A.diagonal())
        assert off.max() <= 0 and A.diagonal().min() > 0
        assert (np.asarray(A.sum(axis=1)).ravel() >= -1e-9 * abs(A).max()).all()


def test_gradient_is_minus_divergence_transpose():
    """(p_R - p_L)/h on every interior unknown face, computed from grid arrays."""
    g, s = _small_system()
    rng = np.random.default_rng(0)
    p = rng.standard_normal(len(s.cell_index))
    P = np.zeros(g.grid.shape)
    P.flat[s.cell_index] = p
    grad = -(s.D.T @ p)
    cuts = np.cumsum([0] + list(s.sizes))
    for a in range(3):
        idx = np.unravel_index(s.face_index[a], g.grid.face_shape(a))
        inner = (idx[a] > 0) & (idx[a] < g.grid.shape[a])
        hi = tuple(np.clip(i, 0, n - 1) for i, n in zip(idx, g.grid.shape))
        lo = list(hi)
        lo[a] = idx[a] - 1
        expected = (P[hi] - P[tuple(lo)]) / g.grid.spacing[a]
        got = grad[cuts[a]:cuts[a + 1]]
        np.testing.assert_allclose(got[inner], expected[inner], rtol=1e-12,
                                   atol=1e-14 * np.abs(expected).max())


def test_empty_tube_3d_equals_2d_cross_section():
    """The robot-free tube's 3-D solution is the z-invariant 2-D profile: dp0 shortcut holds."""
    case = gallery.capillary_case(0.4e-6, robots=0, length=6e-6)
    g = build_geometry(case)
    f = solve_flow(g, case.flow)
    assert empty_pressure_drop(g, case.flow, f.flow_rate) == pytest.approx(f.pressure_drop,
                                                                 rel=1e-7)


def test_pressure_inlet_gives_the_same_resistance():
    a = gallery.poiseuille_resistance(8)
    b = gallery.poiseuille_resistance(8, inlet="pressure", outlet="profile")
    assert b["resistance"] == pytest.approx(a["resistance"], rel=1e-7)


def test_y_vein_flow_split_and_balance():
    y = gallery.y_vein_flow(0.25e-3)
    assert y["balance"] < 1e-8 and y["divergence"] < 1e-8
    # the 30-degree branch is the shorter one and carries more of the flow
    assert 0.5 < y["split"]["branch_0"] < 0.6


def test_non_convergence_raises():
    case = gallery.capillary_case(0.4e-6, robots=0, length=4e-6, maxiter=1)
    with pytest.raises(ConvergenceError) as err:
        solve_flow(build_geometry(case), case.flow)
    assert err.value.iterations == 1 and err.value.residual > err.value.rtol


def test_serial_and_helper_process_agree():
    r1 = gallery.poiseuille_resistance(8, workers=1)
    r2 = gallery.poiseuille_resistance(8, workers=2)
    assert r1["resistance"] == pytest.approx(r2["resistance"], rel=1e-9)


def test_exact_poiseuille_model():
    case = case_from_dict({"robots": {"count": 0}, "flow": {"model": "poiseuille"},
                           "grid": {"spacing": 0.2e-6}, "geometry": {"length": 2e-6}})
    g = build_geometry(case)
    f = solve_flow(g, case.flow)
    assert f.flow_rate == pytest.approx(1e-3 * math.pi * 16e-12)
    q_faces = f.velocity_faces[2][:, :, 0].sum() * 0.04e-12
    assert q_faces == pytest.approx(f.flow_rate, rel=0.01)


def _coarse_space(case, inlet_kind="profile", outlet_kind="pressure"):
    from fvsolver.flow.cross_section import axial_coarse_space

    g = build_geometry(case)
    nz = g.grid.shape[2]
    ends = []
    for kind, k in ((inlet_kind, 0), (outlet_kind, nz)):
        if kind == "profile":
            ends.append(EndCondition("profile", cross_section_profile(g, k, 1e-12)[0]))
        else:
            ends.append(EndCondition("pressure", pressure=0.0))
    system = assemble_stokes(g, 1e-3, *ends)
    Z, T = axial_coarse_space(g, system, *ends)
    return g, system, Z.tocsr(), T.tocsr()


def test_coarse_space_of_a_tube_is_the_poiseuille_chain():
    g, system, Z, T = _coarse_space(gallery.capillary_case(0.4e-6, robots=0, length=4e-6))
    nz, h = g.grid.shape[2], g.grid.spacing
    assert Z.shape[1] == nz and np.all(np.diff(Z.indptr) == 1)  # one layer per cell
    c = cross_section_profile(g, 1, 1.0)[1] / 1e-3  # every plane of the empty tube is alike
    expect = sp.diags([np.full(nz - 1, -c), np.full(nz - 1, -c)], [-1, 1]).toarray()
    expect += np.diag(-expect.sum(axis=1))
    expect[-1, -1] += 2 * c  # pressure outlet, h_z / 2 beyond the last layer
    np.testing.assert_allclose(T.toarray(), expect / (h[2] ** 2 * h[0] * h[1]), rtol=1e-12)


def test_coarse_space_splits_the_branches_of_the_y_vein():
    case = case_from_dict({"geometry": {"kind": "y_vein"}, "grid": {"spacing": 0.25e-3},
                           "flow": {"inlet": "pressure", "outlet": "profile"}})
    g, system, Z, T = _coarse_space(case, "pressure", "profile")
    nz = g.grid.shape[2]
    assert np.all(np.diff(Z.indptr) == 1)  # every pressure cell in exactly one piece
    layer = system.cell_index % nz
    pieces_per_layer = np.array([len(np.unique(Z.indices[layer == k])) for k in range(nz)])
    assert pieces_per_layer[0] == 2 and pieces_per_layer[-1] == 1  # two inlets, one outlet
    assert np.abs(T - T.T).max() <= 1e-12 * np.abs(T).max()
    row_sums = np.asarray(T.sum(axis=1)).ravel()
    # conservative chain: rows sum to zero except where a pressure end (the inlets) bounds it
    inlet_pieces = np.unique(Z.indices[layer == 0])
    assert np.all(row_sums[inlet_pieces] > 0)
    others = np.setdiff1d(np.arange(T.shape[0]), inlet_pieces)
    assert np.abs(row_sums[others]).max() <= 1e-10 * np.abs(T.diagonal()).max()


def test_the_in_plane_labels_are_those_of_scipy_ndimage():
    """flow.cross_section.label_in_plane against scipy.ndimage.label with the in-plane
    4-neighbour structure: random masks of several densities and a Y-vein's fluid faces."""
    from scipy import ndimage

    from fvsolver.flow.cross_section import label_in_plane

    structure = np.zeros((3, 3, 3), bool)
    structure[1, 1, 1] = structure[0, 1, 1] = structure[2, 1, 1] = True
    structure[1, 0, 1] = structure[1, 2, 1] = True
    rng = np.random.default_rng(3)
    masks = [rng.random((9, 11, 5)) < p for p in (0.2, 0.5, 0.7)]
    masks.append(np.zeros((3, 3, 3), bool))
    y = build_geometry(case_from_dict({"geometry": {"kind": "y_vein"},
                                       "grid": {"spacing": 0.25e-3}}))
    masks.append(y.fluid_mask(2))  # two branches: two pieces per layer below the junction
    for mask in masks:
        got, n = label_in_plane(mask)
        want, m = ndimage.label(mask, structure=structure)
        assert n == m
        assert np.array_equal(got, want)
    assert m > masks[-1].shape[2] + 1
