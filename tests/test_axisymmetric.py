"""The axisymmetric (r-z) mode: its grid, its exact flow, its agreement with the voxel mode,
its wall values and its O2 balance."""

import math

import numpy as np
import pytest

from fvsolver import CaseError, case_from_dict, run_case
from fvsolver.axisymmetric import RZField, build_rz, poiseuille_rz
from fvsolver.geometry import build_geometry
from fvsolver.grid import radial_faces
from fvsolver.post import wall_line

TUBE = {"geometry": {"kind": "straight_vein", "diameter": 40e-6, "length": 200e-6},
        "flow": {"mean_speed": 1e-3, "model": "poiseuille"},
        "oxygen": {"red_cells": False, "inlet": 1.0},
        "population": {"count": 1e12, "strategy": "full"},
        "output": {"vtk": False, "plots": False}}
RZ = {"mode": "axisymmetric", "wall_spacing": 0.5e-6, "grading": 1.1, "spacing": 2e-6}
Z = [50e-6, 100e-6, 150e-6]


def _profiles(d):
    p = d["oxygen"]["profiles"]
    return np.array([np.interp(Z, p[k]["s"], p[k]["c"]) for k in ("wall", "cup_mixed")])


def _run(grid, **over):
    return run_case(case_from_dict({**TUBE, "grid": grid, **over})).to_dict()


def test_radial_faces_are_graded_from_the_wall_and_refine_by_two():
    f = radial_faces(1e-3, 2e-6, 1.1, 100e-6)
    w = np.diff(f)[::-1]  # from the wall inward
    assert f[0] == 0.0 and f[-1] == 1e-3 and np.all(w > 0)
    assert w[0] == pytest.approx(2e-6) and w[1] == pytest.approx(2.2e-6)
    assert w.max() <= 1.5 * 100e-6
    fine = radial_faces(1e-3, 1e-6, 1.1 ** 0.5, 50e-6)
    assert len(fine) - 1 == pytest.approx(2 * (len(f) - 1), abs=2)


def test_ring_flows_are_the_exact_poiseuille_rates_and_scale_with_the_speed():
    case = case_from_dict({**TUBE, "grid": RZ})
    geo = build_rz(case)
    flow = poiseuille_rz(geo, case.flow)
    R = 20e-6
    assert flow.ring_flow.sum() == pytest.approx(math.pi * R * R * 1e-3, rel=1e-13)
    # the innermost ring: 2 pi U (r^2 - r^4 / 2 R^2) at its outer face
    r1 = geo.grid.r_faces[1]
    exact = 2 * math.pi * 1e-3 * (r1 ** 2 - r1 ** 4 / (2 * R * R))
    assert flow.ring_flow[0] == pytest.approx(exact, rel=1e-12)
    assert flow.pressure_drop == pytest.approx(8 * 1.2e-3 * 200e-6 * 1e-3 / R ** 2, rel=1e-12)
    slow = flow.scaled_to(2e-4)
    assert slow.ring_flow == pytest.approx(0.2 * flow.ring_flow, rel=1e-15)
    assert slow.summary()["scaled_from_mean_speed"] == 1e-3


def test_axisymmetric_and_voxel_solves_agree_and_the_voxel_one_converges_to_it():
    """Plasma with the full distributed sink in a 40 um tube (Pe = U R / D = 10): the voxel
    solve's wall and cup-mixed values approach the r-z ones at second order."""
    rz = _profiles(_run(RZ))
    finer = _profiles(_run({**RZ, "wall_spacing": 0.25e-6, "grading": 1.05, "spacing": 1e-6}))
    assert np.max(np.abs(finer - rz)) < 1e-4  # the r-z solution is converged
    err = [np.max(np.abs(_profiles(_run({"spacing": h})) - rz)) for h in (5e-6, 2.5e-6)]
    assert err[0] < 0.02 * rz.max()
    assert err[1] < 0.35 * err[0]  # order > 1.5 between 8 and 16 voxels across


@pytest.mark.parametrize("over", [
    {},
    {"oxygen": {"red_cells": True, "inlet": 5e21, "hematocrit": 0.45}},
    {"population": {"count": 1e12, "strategy": "wall_avoid", "wall_distance": 5e-6}},
    {"population": {"count": 1e12, "strategy": "fraction", "fraction": 0.3}},
])
def test_oxygen_balance_closes_in_every_axisymmetric_variant(over):
    d = _run(RZ, **over)
    ox = d["oxygen"]
    assert abs(ox["balance_relative_error"]) < 1e-8
    assert ox["inflow"] == pytest.approx(ox["outflow"] + ox["volumetric_sink"], rel=1e-8)
    assert d["grid"]["mode"] == "axisymmetric" and d["grid"]["shape"][1] == 1


def test_wall_avoid_sink_integrates_the_step_exactly():
    """The ring average of q: a step that cuts a ring counts its exact area fraction, so the
    total sink rate does not depend on where the rings' faces fall."""
    case = case_from_dict({**TUBE, "grid": RZ, "oxygen": {"red_cells": False, "inlet": 1.0},
                           "population": {"count": 1e12, "strategy": "wall_avoid",
                                          "wall_distance": 5.3e-6}})
    from fvsolver.oxygen.blood import ring_consumption_fraction
    f = build_rz(case).grid.r_faces
    q = ring_consumption_fraction("wall_avoid", f[:-1], f[1:], 20e-6, 5.3e-6, 0.5)
    assert np.sum(q * np.pi * np.diff(f ** 2)) == pytest.approx(np.pi * (20e-6 - 5.3e-6) ** 2,
                                                                 rel=1e-13)


def test_wall_value_is_exact_on_a_manufactured_field():
    """c = A(z) + B (R - r)^2 has zero gradient at the wall: both modes' wall samplers
    return A(z) exactly."""
    R = 20e-6
    A = lambda z: 1.0 + 0.5 * np.sin(z / 50e-6)  # noqa: E731
    # r-z: the two outer rings of a graded grid
    f = radial_faces(R, 0.5e-6, 1.1, 2e-6)
    r = 0.5 * (f[1:] + f[:-1])
    z = np.linspace(0, 200e-6, 7)
    c = A(z)[None, :] + 3.0 * (R - r[:, None]) ** 2 / R ** 2
    field = RZField(c, True, 0, 0, 0, 0, 0, 0, (), (), "", 0, c, f, r)
    assert field.wall() == pytest.approx(A(z), rel=1e-12)
    # voxel mode: along the x row nearest y = 0, with the wall where that row meets the tube
    geo = build_geometry(case_from_dict({**TUBE, "grid": {"spacing": 2.5e-6}}))
    g = geo.grid
    x, y, zc = g.points()
    j = g.nearest(1)
    xw = math.sqrt(R * R - g.centers(1)[j] ** 2)
    conc = A(zc) + 3.0 * (xw - x) ** 2 / R ** 2 + 0 * y
    s, cw = wall_line(geo, conc)
    assert cw == pytest.approx(A(s), rel=1e-9)


@pytest.mark.parametrize("over, key", [
    ({"geometry": {"kind": "capillary"}, "robots": {"count": 5}}, "grid.mode"),
    ({"geometry": {"kind": "y_vein"}, "flow": {"model": "stokes"}}, "grid.mode"),
    ({"grid": {**RZ, "grading": 3.0}}, "grid.grading"),
    ({"oxygen": {"red_cells": False, "dispersion": 0.1}}, "oxygen.dispersion"),  # plasma
    ({"grid": {"spacing": 5e-6}, "oxygen": {"red_cells": True, "dispersion": 0.1}},
     "oxygen.dispersion"),  # voxel mode
])
def test_bad_axisymmetric_cases_are_refused(over, key):
    with pytest.raises(CaseError) as err:
        case_from_dict({**TUBE, "grid": RZ, **over})
    assert err.value.key == key


def test_red_cell_dispersion_conserves_oxygen_and_feeds_the_depleted_wall():
    """Shear-induced dispersion of bound O2 adds radial transport only: the balance still
    closes, and with full consumption the depleted wall gets more O2 the larger k."""
    rc = {"red_cells": True, "inlet": 5e21, "hematocrit": 0.45}
    walls = []
    for k in (0.0, 0.1, 0.3):
        d = _run({**RZ, "spacing": [4e-6, 4e-6, 20e-6]}, oxygen={**rc, "dispersion": k},
                 geometry={"kind": "straight_vein", "diameter": 200e-6, "length": 2e-3},
                 flow={"mean_speed": 1e-3, "model": "poiseuille"})
        assert abs(d["oxygen"]["balance_relative_error"]) < 1e-8
        p = d["oxygen"]["profiles"]["wall"]
        walls.append(np.interp(1e-3, p["s"], p["c"]))
    assert walls[0] < walls[1] < walls[2]


def test_dispersion_matrix_is_the_radial_shear_diffusion():
    """Its radial face flux is k (4 U r / R^2) a^2 2 pi r dz / (r_N - r_P) (b_P - b_N), it
    conserves (columns sum to zero) and has no axial part."""
    from fvsolver.axisymmetric import dispersion_matrix, rz_mesh
    case = case_from_dict({**TUBE, "grid": RZ, "oxygen": {"red_cells": True, "inlet": 5e21}})
    geo = build_rz(case)
    flow = poiseuille_rz(geo, case.flow)
    mesh = rz_mesh(geo, flow)
    Lb = dispersion_matrix(mesh, geo, flow, 0.1, 4e-6)
    assert np.abs(np.asarray(Lb.sum(axis=0))).max() < 1e-12 * np.abs(Lb).max()
    g = geo.grid
    b = np.zeros(g.shape)
    b[-1, :] = 1.0  # the wall ring alone: flux from it into the next ring in
    flux_in = (Lb @ b.ravel()).reshape(g.shape)[-2, 0]
    rf, R = g.r_faces[-2], g.r_faces[-1]
    expected = 0.1 * 4 * 1e-3 * rf / R ** 2 * 16e-12 * 2 * math.pi * rf * g.dz / (g.r[-1] - g.r[-2])
    assert -flux_in == pytest.approx(expected, rel=1e-12)


@pytest.mark.slow
def test_vein_study_writes_profiles_and_one_scale_slices(root, tmp_path):
    """The strategies study (axisymmetric, shortened): profiles.csv holds every point's wall
    and cup-mixed samples as in its summary.json, and the figures are written."""
    import csv
    import json

    from fvsolver import load_case
    from fvsolver.study import run_study

    case = load_case(root / "cases" / "straight_vein_strategies.toml",
                     {"geometry.length": 2e-3, "output.vtk": False})
    run_study(case, tmp_path / "s", jobs=1, quiet=True)
    out = tmp_path / "s"
    assert (out / "wall_profile.png").exists() and (out / "concentration_slices.png").exists()
    rows = list(csv.DictReader(open(out / "profiles.csv")))
    assert {r["point"] for r in rows} == {"strategy=full", "strategy=wall_avoid",
                                          "strategy=fraction"}
    d = json.loads((out / "runs" / "strategy=full" / "summary.json").read_text())
    wall = [float(r["c"]) for r in rows if r["point"] == "strategy=full"
            and r["profile"] == "wall"]
    assert wall == pytest.approx(d["oxygen"]["profiles"]["wall"]["c"], rel=1e-15)


def test_axisymmetric_run_writes_the_voxel_mode_files(root, tmp_path):
    """fields.vti (sampled onto voxels), fields_rz.vtr and surface.stl (the tube's voxel
    surface) as a voxel run would, with output.stl asked for."""
    from fvsolver import load_case

    s = run_case(load_case(root / "cases" / "straight_vein.toml",
                           {"geometry.length": 2e-3, "output.stl": True,
                            "output.plots": False}))
    names = {p.name for p in s.write(tmp_path / "o")}
    assert {"summary.json", "fields.vti", "fields_rz.vtr", "surface.stl"} <= names


def test_the_direct_solver_reuses_its_factors_only_to_the_asked_accuracy():
    """A changed matrix with a tolerance: GMRES preconditioned by the old factors, its true
    residual within the tolerance; an exact solve, or a matrix the old factors no longer
    precondition, is factorised again."""
    import scipy.sparse as sp

    from fvsolver.linalg.direct import DirectSolver

    n = 40
    lap = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(n, n))
    A = (sp.kron(sp.eye(n), lap) + sp.kron(lap, sp.eye(n)) + 0.1 * sp.eye(n * n)).tocsr()
    rng = np.random.default_rng(3)
    b = rng.standard_normal(n * n)
    solver = DirectSolver()
    x = solver(A, b, True)
    assert np.linalg.norm(b - A @ x) <= 1e-12 * np.linalg.norm(b)
    B = (A + sp.diags(0.05 * rng.random(n * n))).tocsr()
    y = solver(B, b, True, rtol=0.1)
    assert np.linalg.norm(b - B @ y) <= 0.1 * np.linalg.norm(b)
    assert solver.factorisations == 1
    z = solver(B, b, True)  # exact: factorised again
    assert np.linalg.norm(b - B @ z) <= 1e-12 * np.linalg.norm(b)
    assert solver.factorisations == 2
    C = (B + sp.diags(50.0 * rng.random(n * n))).tocsr()  # far from B: B's factors fail
    w = solver(C, b, True, rtol=1e-5)
    assert np.linalg.norm(b - C @ w) <= 1e-5 * np.linalg.norm(b)
    assert solver.factorisations == 3


@pytest.mark.parametrize("scheme", ["vanalbada_smooth", "tvd_vanleer", "upwind"])
def test_every_red_cell_scheme_solves_on_the_rings(scheme):
    """The smooth limiter's Newton steps on the limited flux run with the direct solver too
    (they asked it for a preconditioned solve it did not have); each scheme's balance
    closes and its profiles lie within 2 % of the automatic scheme's (tvd_vanalbada)."""
    red = {"red_cells": True, "inlet": 5e21, "hematocrit": 0.45}
    ref = _run(RZ, oxygen=red)
    d = _run(RZ, oxygen={**red, "scheme": scheme})
    ox = d["oxygen"]
    assert ox["scheme"] == scheme and ref["oxygen"]["scheme"] == "tvd_vanalbada"
    assert ox["newton_residuals"][-1] <= 1e-10
    assert abs(ox["balance_relative_error"]) < 1e-8
    np.testing.assert_allclose(_profiles(d), _profiles(ref), rtol=0.02)


def test_bound_oxygen_diffusing_drains_the_robot_free_wall_and_conserves():
    """The model variant oxygen.bound_diffusivity (bound O2 diffusing with D, an unbuffered
    upper bound): the balance closes, and a wall_avoid wall that the model keeps near c_in
    is drained by it (docs/veins.md)."""
    rc = {"red_cells": True, "inlet": 5e21, "hematocrit": 0.45}
    walls = []
    for D_b in (0.0, 2e-9):
        d = _run({**RZ, "spacing": [4e-6, 4e-6, 20e-6]}, oxygen={**rc, "bound_diffusivity": D_b},
                 geometry={"kind": "straight_vein", "diameter": 200e-6, "length": 2e-3},
                 flow={"mean_speed": 1e-3, "model": "poiseuille"},
                 population={"count": 1e13, "strategy": "wall_avoid", "wall_distance": 30e-6})
        assert abs(d["oxygen"]["balance_relative_error"]) < 1e-8
        p = d["oxygen"]["profiles"]["wall"]
        walls.append(np.interp(1.9e-3, p["s"], p["c"]))
    assert walls[0] > 0.95 * 5e21 and walls[1] < 0.05 * walls[0]  # 4.85e21 and 5.5e19
