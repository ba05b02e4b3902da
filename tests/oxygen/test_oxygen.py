import math

import numpy as np
import pytest

from fvsolver import gallery
from fvsolver.case import case_from_dict
from fvsolver.errors import CaseError, ConvergenceError
from fvsolver.geometry import build_geometry
from fvsolver.oxygen import solve_oxygen
from fvsolver.oxygen.blood import RedCells, pries_hematocrit
from fvsolver.oxygen.schemes import bernoulli


def test_sphere_in_box_uptake_and_order():
    rows = [gallery.sphere_in_box(r) for r in (4, 5, 6)]
    at5 = rows[1]
    assert abs(at5["error"]) < 0.02
    assert gallery.observed_order([r["dx"] for r in rows], [r["error"] for r in rows]) >= 1.5
    for r in rows:
        assert abs(r["balance"]) < 1e-8
        assert 0 <= r["c_min"] and r["c_max"] <= 1


def test_finite_cube_correction_is_the_madelung_sum():
    """4 pi H(0) L = -sum' (-1)^(i+j+k)/|n|, summed over expanding cubes (Evjen-style
    weights make the partial sums converge)."""
    n = 12
    r = np.arange(-n, n + 1)
    i, j, k = np.meshgrid(r, r, r, indexing="ij")
    w = np.ones_like(i, dtype=float)
    for a in (i, j, k):  # Evjen: half weight on faces, quarter on edges, 1/8 corners
        w *= np.where(np.abs(a) == n, 0.5, 1.0)
    d = np.sqrt(i ** 2 + j ** 2 + k ** 2)
    d[n, n, n] = np.inf
    total = -np.sum(w * (-1.0) ** (i + j + k) / d)
    assert total == pytest.approx(gallery.MADELUNG_NACL, rel=1e-4)


@pytest.mark.parametrize("scheme, order", [("upwind", 0.9), ("exponential", 1.8),
                                           ("tvd_vanleer", 1.3), ("tvd_vanalbada", 1.3)])
def test_one_dimensional_exact_profile(scheme, order):
    rows = [gallery.convection_diffusion_1d(n, scheme) for n in (25, 50, 100)]
    assert gallery.observed_order([r["h"] for r in rows], [r["error"] for r in rows]) >= order
    assert rows[-1]["error"] < 0.01
    assert max(abs(r["balance"]) for r in rows) < 1e-10


def test_bernoulli_function():
    x = np.array([-800.0, -5.0, -1e-9, 0.0, 1e-9, 5.0, 800.0])
    b = bernoulli(x)
    np.testing.assert_allclose(b - bernoulli(-x), -x, atol=1e-9)  # B(x) - B(-x) = -x
    assert b[3] == 1.0 and np.all(b >= 0) and b[-1] < 1e-300


def test_red_cell_model():
    assert pries_hematocrit(8e-6) == pytest.approx(0.34, abs=0.005)
    assert pries_hematocrit(2e-3) == pytest.approx(0.45, abs=1e-6)
    rc = RedCells(0.45, 1e25, 2.1875e22, 2.7)
    c = np.array([1e20, 5e21, 2e22, 7e22])
    eps = 1e-6 * c
    fd = (rc.F(c + eps) - rc.F(c - eps)) / (2 * eps)
    np.testing.assert_allclose(rc.dF(c), fd, rtol=1e-6)
    # MODEL.md: F'(5e21) is about 44, some 80 times the plasma-only value 1 - h
    assert rc.dF(np.array([5e21]))[0] / 0.55 == pytest.approx(80, rel=0.1)


@pytest.fixture(scope="module")
def c1():
    return gallery.capillary_oxygen(0.25e-6)


def test_capillary_uptake_balance_and_bounds(c1):
    up = c1["uptake"] / (4 * math.pi * 2e-9 * 1e-6)
    assert np.all(np.diff(up) < 0)  # each robot downstream gets less
    assert 0.5 < up[0] < 1.0
    assert abs(c1["balance"]) < 1e-8
    assert c1["c_min"] >= 0 and c1["c_max"] <= 1
    ox = c1["oxygen"]
    assert ox.inflow == pytest.approx(ox.outflow + ox.total_uptake, rel=1e-8)
    # power: f e / 6 times uptake at c_lung
    assert ox.robot_power[0] == pytest.approx(0.5 * 4e-18 / 6 * ox.robot_uptake[0] * 7e22)


@pytest.mark.slow
def test_group_robot_takes_no_more_than_alone(c1):
    last = list(c1["geometry"].robots[4].center)
    alone = gallery.capillary_oxygen(0.25e-6, centers=[last])
    assert c1["uptake"][4] <= alone["uptake"][0]


@pytest.mark.slow  # minutes of the fast tier: the full suite runs it
def test_red_cells_with_no_carriage_reproduce_the_linear_solver(c1):
    lin = gallery.capillary_oxygen(0.25e-6, scheme="upwind")
    rc = gallery.capillary_oxygen(0.25e-6, scheme="upwind", red_cells=True, c_max=0.0,
                                  hematocrit=0.34, inlet=7e22)
    np.testing.assert_allclose(rc["uptake"] / (0.66 * 7e22), lin["uptake"], rtol=1e-8)


def test_newton_converges_quadratically_on_a_vein():
    case = case_from_dict({"geometry": {"kind": "straight_vein", "length": 10e-3},
                           "grid": {"spacing": 0.2e-3}, "flow": {"model": "poiseuille"}})
    from fvsolver.flow import solve_flow

    g = build_geometry(case)
    ox = solve_oxygen(g, solve_flow(g, case.flow), case)
    r = np.array(ox.newton_residuals)
    assert r[-1] < 1e-10 and abs(ox.balance_relative_error) < 1e-8
    # quadratic convergence: r_{k+1} <= C r_k^2 once r_k is small (before round-off)
    pairs = [(a, b) for a, b in zip(r[:-1], r[1:]) if a < 1e-3 and b > 1e-11]
    assert len(pairs) >= 2
    assert all(b <= 1e3 * a * a for a, b in pairs)
    assert ox.c.min() >= 0 and ox.c.max() <= 0.5e22 * (1 + 1e-12)


def test_vein_strategies_order_the_uptake():
    """Every strategy closes its balance; full consumption takes the most, wall_avoid (none
    within w of the wall) and fraction (half the rate everywhere) less, fraction by about
    half (the plasma is not depleted enough to change it much)."""
    from fvsolver.flow import solve_flow

    sinks = {}
    for strategy in ("full", "wall_avoid", "fraction"):
        case = case_from_dict({"geometry": {"kind": "straight_vein", "length": 10e-3},
                               "grid": {"spacing": 0.2e-3}, "flow": {"model": "poiseuille"},
                               "population": {"strategy": strategy, "fraction": 0.5}})
        g = build_geometry(case)
        ox = solve_oxygen(g, solve_flow(g, case.flow), case)
        assert abs(ox.balance_relative_error) < 1e-8
        sinks[strategy] = ox.sink_total
    assert sinks["full"] > sinks["wall_avoid"] > 0
    assert sinks["full"] > sinks["fraction"] > 0
    assert 0.45 < sinks["fraction"] / sinks["full"] < 0.7


def test_exponential_with_red_cells_is_refused():
    with pytest.raises(CaseError) as err:  # at load time, before any solve
        case_from_dict({"geometry": {"kind": "straight_vein"}, "grid": {"spacing": 0.4e-3},
                        "oxygen": {"scheme": "exponential"}, "flow": {"model": "poiseuille"}})
    assert err.value.key == "oxygen.scheme"


def test_newton_non_convergence_raises():
    case = case_from_dict({"geometry": {"kind": "straight_vein", "length": 4e-3},
                           "grid": {"spacing": 0.4e-3}, "flow": {"model": "poiseuille"},
                           "oxygen": {"max_newton": 1}})
    from fvsolver.flow import solve_flow

    g = build_geometry(case)
    with pytest.raises(ConvergenceError):
        solve_oxygen(g, solve_flow(g, case.flow), case)


def test_deferred_correction_with_red_cells_converges_to_the_tight_solution(monkeypatch):
    """Red cells + TVD (the Y-vein default path): loose inner solves, same fixed point."""
    import fvsolver.oxygen.iteration as iteration
    from fvsolver.flow import solve_flow

    case = case_from_dict({"geometry": {"kind": "straight_vein", "length": 10e-3},
                           "grid": {"spacing": 0.2e-3}, "flow": {"model": "poiseuille"},
                           "oxygen": {"scheme": "tvd_vanalbada"}})
    g = build_geometry(case)
    flow = solve_flow(g, case.flow)
    loose = solve_oxygen(g, flow, case)
    monkeypatch.setattr(iteration, "DEFERRED_FORCING", 1e-9)
    tight = solve_oxygen(g, flow, case)
    for ox in (loose, tight):
        assert ox.newton_residuals[-1] <= case.oxygen.rtol
        assert abs(ox.balance_relative_error) < 1e-8
        assert ox.c.min() >= 0 and ox.c.max() <= 0.5e22 * (1 + 1e-12)
    assert sum(loose.linear_iterations) < sum(tight.linear_iterations)
    assert loose.total_uptake == pytest.approx(tight.total_uptake, rel=1e-8)
    np.testing.assert_allclose(loose.c, tight.c, rtol=1e-7, atol=1e-7 * 0.5e22)


def test_cell_flux_is_the_exact_u_c_minus_D_grad_c_in_one_dimension():
    """The oxygen_flux field (the flux streamlines' field) against U c - D c' of the exact
    1-D solution: second order with the exponential scheme."""
    rows = [gallery.convection_diffusion_1d(n, "exponential") for n in (25, 50, 100)]
    errors = [r["flux_error"] for r in rows]
    assert errors[-1] < 2e-3
    assert gallery.observed_order([r["h"] for r in rows], errors) >= 1.7


def test_apertures_give_the_true_cross_section_and_volume():
    """The cut-cell wall: a capillary cross-section's face apertures sum to pi R^2 at second
    order (the staircase of centre-inside cells was off by -0.3 to +1 %), and the control
    volumes to the tube's volume."""
    from fvsolver.oxygen.mesh import build_mesh

    errors, hs = [], (0.5e-6, 0.25e-6, 0.125e-6)
    for h in hs:
        g = build_geometry(case_from_dict({"robots": {"count": 0}, "grid": {"spacing": h},
                                           "geometry": {"length": 2e-6}}))
        errors.append(g.face_apertures(2)[:, :, 1].sum() * h * h / (math.pi * 16e-12) - 1)
    assert abs(errors[-1]) < 3e-4
    assert gallery.observed_order(hs, errors) > 1.8
    mesh = build_mesh(g)
    assert mesh.volume.sum() == pytest.approx(math.pi * 16e-12 * 2e-6, rel=3e-4)


@pytest.mark.slow
def test_uptake_in_still_plasma_no_longer_follows_the_staircase():
    """One robot on the capillary's axis, still plasma, supplied by diffusion from the inlet
    plane: with the staircase wall its uptake changed by -0.29 %, -0.73 % between dx = 0.25,
    0.2, 0.167 um, following the voxelized area; with the cut-cell wall it converges
    smoothly (measured +0.043 %, +0.028 %)."""
    ups = [gallery.capillary_oxygen(h, centers=[[0.0, 0.0, 17e-6]], flow_model="none")
           ["uptake"][0] for h in (0.25e-6, 0.2e-6, 0.5e-6 / 3)]
    changes = np.diff(ups) / ups[-1]
    assert np.all(np.abs(changes) < 1e-3)
    assert changes[0] * changes[1] > 0  # monotone


@pytest.mark.slow
def test_red_cells_in_the_capillary_at_1mm_s_converge(root):
    """C1 with red cells (Pries hematocrit, inlet c_lung), theta = 30 deg, 1 mm/s: the
    Jacobian convects F'(c) dc with F' up to ~100, so its cell Peclet number is ~12 although
    the plasma's is 0.13; the geometric hierarchy chosen from the plasma's made GMRES diverge
    (relative residual 17 after 982 iterations).  The solver now sees F'."""
    from fvsolver import load_case, run_case

    case = load_case(root / "cases" / "capillary_theta_redcells.toml",
                     {"sweep": {}, "robots.theta_deg": 30.0, "flow.mean_speed": 1e-3,
                      "output.plots": False})
    s = run_case(case)
    assert abs(s.oxygen.balance_relative_error) < 1e-8
    assert len(s.oxygen.newton_residuals) <= 10 and max(s.oxygen.linear_iterations) < 100
    assert np.all(s.oxygen.robot_power > 0)


def test_limited_jacobian_matches_finite_differences():
    """The analytic Jacobian of the limited flux (the Newton tail's) against central
    differences, with red cells (q = F(c)) and the inlet ghost, on the axisymmetric C2."""
    import numpy as np

    from fvsolver import case_from_dict
    from fvsolver.axisymmetric import build_rz, poiseuille_rz, rz_mesh
    from fvsolver.oxygen import blood_model
    from fvsolver.oxygen.assembly import assemble
    from fvsolver.oxygen.schemes import SCHEMES

    case = case_from_dict({"geometry": {"kind": "straight_vein", "length": 2e-3},
                           "grid": {"mode": "axisymmetric", "spacing": 0.1e-3}})
    geo = build_rz(case)
    mesh = rz_mesh(geo, poiseuille_rz(geo, case.flow))
    h, blood = blood_model(geo, case.oxygen)
    rng = np.random.default_rng(1)
    for name in ("tvd_vanalbada", "tvd_vanleer", "vanalbada_smooth"):
        system = assemble(mesh, SCHEMES[name], 1e-9, blood, 5e21, np.zeros(mesh.n), True)
        c = 5e21 * (0.2 + 0.8 * rng.random(mesh.n))
        dc = 1e12 * rng.standard_normal(mesh.n)
        fd = (system.residual(mesh, blood, c + dc) - system.residual(mesh, blood, c - dc)) / 2
        J = system.jacobian(blood, c) + system.limited_jacobian(mesh, blood, c)
        assert np.linalg.norm(J @ dc - fd) <= 1e-6 * np.linalg.norm(fd)


def test_limited_jacobian_by_blocks_on_merged_cells_matches_finite_differences(monkeypatch):
    """The same on a voxel mesh whose merged wall slivers make a control volume the row of
    several faces of one axis (the 0.3 mm half Y-vein), with the faces taken in many small
    blocks: the Jacobian written straight into CSR arrays and the blocked limiter agree
    with central differences of the blocked residual."""
    import numpy as np

    import fvsolver.oxygen.faceblocks as faceblocks
    import fvsolver.oxygen.schemes as schemes
    from fvsolver import case_from_dict
    from fvsolver.flow import solve_flow
    from fvsolver.geometry import build_geometry
    from fvsolver.oxygen import blood_model, build_mesh
    from fvsolver.oxygen.assembly import assemble

    monkeypatch.setattr(faceblocks, "FACE_BLOCK", 1000)
    case = case_from_dict({"geometry": {"kind": "y_vein", "half_domain": True},
                           "grid": {"spacing": 0.3e-3}})
    geom = build_geometry(case)
    mesh = build_mesh(geom, solve_flow(geom, case.flow))
    assert len(mesh.P) > 3 * faceblocks.FACE_BLOCK
    rows = np.bincount(mesh.P[mesh.axis == 2], minlength=mesh.n)
    assert rows.max() > 1  # the case this test is for
    h, blood = blood_model(geom, case.oxygen)
    rng = np.random.default_rng(2)
    for name in ("tvd_vanalbada", "vanalbada_smooth"):
        system = assemble(mesh, schemes.SCHEMES[name], 1e-9, blood, 5e21, np.zeros(mesh.n),
                          True)
        c = 5e21 * (0.2 + 0.8 * rng.random(mesh.n))
        dc = 1e12 * rng.standard_normal(mesh.n)
        fd = (system.residual(mesh, blood, c + dc) - system.residual(mesh, blood, c - dc)) / 2
        J = system.jacobian(blood, c) + system.limited_jacobian(mesh, blood, c)
        assert np.linalg.norm(J @ dc - fd) <= 1e-6 * np.linalg.norm(fd)


@pytest.mark.slow
def test_newton_tail_reaches_the_deferred_correction_solution(root, monkeypatch):
    """Forced to switch at once (as it does when deferred correction stalls), Newton on the
    limited flux converges to the same discrete solution."""
    import numpy as np

    import fvsolver.oxygen.iteration as it
    from fvsolver import load_case, run_case

    case = load_case(root / "cases" / "y_vein.toml",
                     {"grid.spacing": 0.3e-3, "geometry.half_domain": True,
                      "output.vtk": False, "output.plots": False,
                      "population.strategy": "wall_avoid"})
    plain = run_case(case).oxygen
    monkeypatch.setattr(it, "STALL_STEP", 2.0)
    monkeypatch.setattr(it, "TAIL_BELOW", 1.0)
    tail = run_case(case).oxygen
    assert len(tail.newton_residuals) < len(plain.newton_residuals)
    assert np.abs(tail.c - plain.c).max() <= 1e-8 * plain.c.max()
    assert abs(tail.balance_relative_error) < 1e-8


@pytest.mark.slow
def test_smooth_limiter_newton_is_bounded_and_agrees_with_the_tvd_scheme(root):
    """vanalbada_smooth on the half Y-vein's wall_avoid: Newton in <= 20 steps (quadratic at
    the end), the O2 balance to 1e-8, no undershoot below -1e-3 c_in, and uptake and outlet
    within 1 % of tvd_vanalbada's solution on the same grid."""
    import numpy as np

    from fvsolver import load_case, run_case

    def solve(scheme):
        case = load_case(root / "cases" / "y_vein.toml",
                         {"grid.spacing": 0.3e-3, "geometry.half_domain": True,
                          "output.vtk": False, "output.plots": False,
                          "population.strategy": "wall_avoid", "oxygen.scheme": scheme})
        return case, run_case(case).oxygen

    case, smooth = solve("vanalbada_smooth")
    _, tvd = solve("tvd_vanalbada")
    steps = len(smooth.newton_residuals) - 1
    assert steps <= 20
    r = smooth.newton_residuals
    assert r[-1] <= case.oxygen.rtol
    assert r[-1] <= 10 * r[-2] ** 1.5 and r[-2] <= 10 * r[-3] ** 1.5  # superlinear
    assert steps < len(tvd.newton_residuals) - 1
    assert abs(smooth.balance_relative_error) < 1e-8
    assert smooth.c.min() > -1e-3 * case.oxygen.inlet
    assert smooth.total_uptake == pytest.approx(tvd.total_uptake, rel=1e-2)
    assert smooth.outflow == pytest.approx(tvd.outflow, rel=1e-2)
    assert np.abs(smooth.c - tvd.c).max() <= 0.05 * case.oxygen.inlet


def test_face_by_face_system_equals_the_assembled_matrices():
    """The system works face by face (no C and L kept): its residual and Jacobian (J = C
    diag(F'(c)) + L + K, dead rows the identity) equal those built from C and L assembled
    as sparse matrices from the same faces (:func:`face_matrix`, an independent path), for
    the upwind scheme with red cells and the linear-only exponential one."""
    from dataclasses import replace

    import scipy.sparse as sp

    from fvsolver.flow import solve_flow
    from fvsolver.oxygen import blood_model
    from fvsolver.oxygen.assembly import assemble, face_matrix
    from fvsolver.oxygen.mesh import build_mesh
    from fvsolver.oxygen.schemes import SCHEMES

    case = case_from_dict({"geometry": {"kind": "capillary", "length": 6e-6},
                           "grid": {"spacing": 0.25e-6},
                           "robots": {"count": 1, "layout": "explicit",
                                      "centers": [[3e-6, 0, 3e-6]]},
                           "oxygen": {"red_cells": True, "inlet": 5e21}})
    geom = build_geometry(case)
    mesh = build_mesh(geom, solve_flow(geom, case.flow))
    _, red = blood_model(geom, case.oxygen)
    _, plasma = blood_model(geom, replace(case.oxygen, red_cells=False))
    rng = np.random.default_rng(2)
    K = 1e-18 * rng.random(mesh.n)
    dead = np.zeros(mesh.n, bool)
    dead[::7] = True
    c = 5e21 * rng.random(mesh.n)
    for name, blood in (("upwind", red), ("exponential", plasma)):
        scheme = SCHEMES[name]
        system = assemble(mesh, scheme, 1e-9, blood, 5e21, K, True)
        G = 1e-9 * mesh.g
        a, b = scheme.weights(G, mesh.F)
        if scheme.linear_only:
            C_ref = sp.csr_matrix((mesh.n, mesh.n))
            L_ref = face_matrix(mesh, G + a, G + b, system.diag_L + system.diag_C)
        else:
            C_ref = face_matrix(mesh, a, b, system.diag_C)
            L_ref = face_matrix(mesh, G, G, system.diag_L)
        C, L = system.matrices()
        scale = abs(L_ref).max()
        assert abs(C - C_ref).max() <= 1e-14 * scale and abs(L - L_ref).max() <= 1e-14 * scale
        for s in (system, replace(system, dead=dead)):
            keep = sp.diags((~s.dead).astype(float))
            R = s.residual(mesh, blood, c)
            R_ref = C_ref @ blood.F(c) + L_ref @ c + K * c - s.b
            R_ref[s.dead] = c[s.dead]
            assert np.abs(R - R_ref).max() <= 1e-13 * np.abs(R_ref).max()
            for arg in (None, c):
                J = s.jacobian(blood, arg)
                dF = np.ones(mesh.n) if arg is None or scheme.linear_only else blood.dF(arg)
                ref = keep @ (C_ref @ sp.diags(dF) + L_ref + sp.diags(K)) \
                    + sp.diags(s.dead.astype(float))
                assert abs(J - ref).max() <= 1e-14 * abs(ref).max()
                assert np.shares_memory(J.indices, s.pattern.indices)


def _upwind_and_limited(n: int, seed: int, density: float):
    """A random M-matrix like J_up (off-diagonals <= 0, rows dominant) and a random limited
    Jacobian T of either sign."""
    import numpy as np
    import scipy.sparse as sp

    J_up = sp.random(n, n, density=0.1, random_state=seed + 1, format="csr")
    J_up = (-J_up + sp.diags(np.asarray(J_up.sum(axis=1)).ravel() + 1.0)).tocsr()
    T = sp.random(n, n, density=density, random_state=seed + 2, format="csr")
    T.data = np.random.default_rng(seed).standard_normal(T.nnz)
    return J_up, T


def test_preconditioning_matrix_lumps_the_positive_couplings_and_keeps_row_sums():
    """P = J_up + T_- + diag(T_+ 1): T's positive off-diagonal entries move onto their rows'
    diagonals, the negative ones and the diagonal stay, and every row sum is kept."""
    import numpy as np
    import scipy.sparse as sp

    from fvsolver.oxygen.iteration import preconditioning_matrix

    n = 40
    J_up, T = _upwind_and_limited(n, 3, 0.15)
    P = preconditioning_matrix(J_up, T)
    ones = np.ones(n)
    assert np.allclose(P @ ones, J_up @ ones + T @ ones, rtol=0, atol=1e-12)
    off = (P - sp.diags(P.diagonal())).toarray()
    assert off.max() <= 1e-15  # J_up's off-diagonals are <= 0, and T's positive ones moved
    Td = T.toarray()
    neg = np.where(Td < 0, Td, 0.0) - np.diag(np.diag(np.where(Td < 0, Td, 0.0)))
    expect_off = (J_up - sp.diags(J_up.diagonal())).toarray() + neg
    assert np.allclose(off, expect_off, rtol=0, atol=1e-12)


def test_newton_operator_is_the_jacobian_it_does_not_assemble():
    """J = P + T_out - diag(T_out^+ 1) applied as an operator equals J_up + T with T_out's
    entries (T's positive off-diagonal ones and those outside J_up's pattern) rounded to
    float32, within that rounding of J_up + T itself; and P, on J_up's own pattern (its
    index arrays), is the lumped matrix of the test above but for T's negative entries
    outside that pattern (they stay in T_out)."""
    import numpy as np
    import scipy.sparse as sp

    from fvsolver.oxygen.iteration import newton_operators, preconditioning_matrix

    n = 50
    J_up, T = _upwind_and_limited(n, 7, 0.2)
    J_up.sort_indices()
    rng = np.random.default_rng(7)
    J = (J_up + T).toarray()
    pattern = (abs(J_up) + sp.identity(n)).toarray() != 0
    Td = T.toarray()
    negative_outside = (Td < 0) & ~pattern
    assert negative_outside.sum() > 10  # the case the test is about
    P_ref = preconditioning_matrix(J_up, sp.csr_matrix(np.where(negative_outside, 0, Td)))
    indices = J_up.indices
    op, P = newton_operators(J_up.copy(), T.copy())
    assert np.allclose(P.toarray(), P_ref.toarray(), rtol=0, atol=1e-13)
    assert np.array_equal(P.indices, indices)
    T_out = (((Td > 0) & ~np.eye(n, dtype=bool)) | ~pattern) & (Td != 0)
    assert T_out.sum() > 50
    J32 = J_up.toarray() + np.where(T_out, Td.astype(np.float32).astype(float), Td)
    V = rng.standard_normal((n, 3))
    for v in V.T:
        assert np.allclose(op @ v, J32 @ v, rtol=0, atol=1e-12)
        assert np.all(np.abs(op @ v - J @ v) <= 2.0 ** -24 * (np.abs(Td) @ np.abs(v)) + 1e-12)
        assert np.abs(op @ v - J @ v).max() > 1e-12  # the rounding the test is about


def test_single_precision_rows_apply_their_matrix_block_by_block():
    """SingleRows (T_out's float32 store) adds (M - diag(d)) v for M with its values rounded
    to float32, whatever its block of rows (empty rows and blocks included)."""
    import numpy as np
    import scipy.sparse as sp

    from fvsolver.oxygen.preconditioning import SingleRows

    n = 40
    M = sp.random(n, n, density=0.15, format="csr", random_state=4)
    M = sp.csr_matrix(M.toarray() * (np.arange(n) % 5 != 0)[:, None])  # empty rows
    rng = np.random.default_rng(5)
    v, d, base = rng.standard_normal(n), rng.standard_normal(n), rng.standard_normal(n)
    M32 = M.toarray().astype(np.float32).astype(float)
    for block in (1, 7, n, 2 * n):
        S = SingleRows(M.indptr, M.indices, M.data.astype(np.float32), M.shape, block)
        out = base.copy()
        S.add_product(v, out, d)
        assert np.allclose(out, base + M32 @ v - d * v, rtol=0, atol=1e-13)
        assert S.nnz == M.nnz


def test_matrices_cut_in_place_are_the_same_under_a_tracer():
    """The limited Jacobian, the Newton operators and the AMG levels cut their arrays in
    place (ndarray.resize); under a tracer (a debugger, coverage) numpy refuses the resize
    and they copy instead: the same matrices either way."""
    import sys

    import numpy as np

    from fvsolver import case_from_dict
    from fvsolver.axisymmetric import build_rz, poiseuille_rz, rz_mesh
    from fvsolver.linalg.classical import ruge_stuben_levels
    from fvsolver.oxygen import blood_model
    from fvsolver.oxygen.assembly import assemble
    from fvsolver.oxygen.iteration import newton_operators
    from fvsolver.oxygen.schemes import SCHEMES

    case = case_from_dict({"geometry": {"kind": "straight_vein", "length": 2e-3},
                           "grid": {"mode": "axisymmetric", "spacing": 0.05e-3}})
    geo = build_rz(case)
    mesh = rz_mesh(geo, poiseuille_rz(geo, case.flow))
    h, blood = blood_model(geo, case.oxygen)
    system = assemble(mesh, SCHEMES["vanalbada_smooth"], 1e-9, blood, 5e21, np.zeros(mesh.n),
                      True)
    c = 5e21 * (0.2 + 0.8 * np.random.default_rng(3).random(mesh.n))
    v = np.random.default_rng(4).standard_normal(mesh.n)

    def build():
        T = system.limited_jacobian(mesh, blood, c)
        T_dense = T.toarray()
        J, P = newton_operators(system.jacobian(blood, c), T)
        levels, coarse = ruge_stuben_levels(P, "PMIS")
        return T_dense, J @ v, P.toarray(), [L[0].toarray() for L in levels], coarse.toarray()

    plain = build()
    sys.settrace(lambda frame, event, arg: None)
    try:
        traced = build()
    finally:
        sys.settrace(None)
    assert len(plain[3]) == len(traced[3]) >= 2
    for a, b in zip(plain[:3] + (plain[4],), traced[:3] + (traced[4],)):
        assert np.array_equal(a, b)
    assert all(np.array_equal(a, b) for a, b in zip(plain[3], traced[3]))
