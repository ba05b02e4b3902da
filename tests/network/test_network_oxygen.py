"""Oxygen across a network: balance, the loop's solution for one segment, mixing, robots
with the cells or the plasma, limits."""

import math

import numpy as np
import pytest

from fvsolver.loop.circuit import build_circuit
from fvsolver.loop.config import LoopCase
from fvsolver.loop.model import Scenario, solve_scenario
from fvsolver.network import load_network_case, run_network
from fvsolver.network.formats import MMHG, NL_PER_MIN
from fvsolver.network.oxygen import Blood

H = 1.6e-19


@pytest.fixture(scope="module")
def mesentery(root):
    return run_network(load_network_case(root / "cases/mesentery.toml",
                                         {"output.plots": False}))


def test_the_oxygen_balance_closes_on_the_mesentery(mesentery):
    o = mesentery.oxygen
    assert o.balance_relative_error < 1e-10
    assert o.inflow == pytest.approx(o.outflow + o.robot_uptake.sum() + o.tissue_uptake.sum(),
                                     rel=1e-10)
    assert np.all(o.c_out[mesentery.flow.flowing] > 0)
    # every segment's own balance, Q (G(c_in) - G(c_out)) = its uptakes
    fl = mesentery.flow.flowing
    b = Blood(np.nan_to_num(mesentery.flow.hd), mesentery.model)
    lost = np.abs(mesentery.flow.q) * (b.G(o.c_in) - b.G(o.c_out))
    assert np.allclose(lost[fl], (o.robot_uptake + o.tissue_uptake)[fl], rtol=1e-10,
                       atol=1e-10 * o.inflow)


@pytest.mark.slow
def test_the_balance_closes_with_krogh_tissue_that_depletes_segments(root):
    r = run_network(load_network_case(root / "cases/mesentery.toml", {
        "output.plots": False, "tissue.model": "krogh"}))
    o = r.oxygen
    assert o.balance_relative_error < 1e-10 and o.tissue_uptake.sum() > 0
    assert np.nanmin(o.c_out[r.flow.flowing]) >= 0  # depleted segments reach 0, not below


def test_one_segment_equals_the_loop_capillary(tmp_path, write_network, case_of):
    loop = LoopCase()
    lp, ox = loop.loop, loop.oxygen
    trajectory = solve_scenario(loop, build_circuit(lp, ox.hematocrit_systemic,
                                                    lp.blood_volume),
                                Scenario("capillaries", 1e12, placement="capillaries"))
    D, L = lp.capillary_diameter, lp.capillary_length
    area = math.pi * D ** 2 / 4
    Q = area * L / lp.capillary_time
    seg = write_network(tmp_path, [
        ("a", 0, 0, 0, "flow", Q / NL_PER_MIN, ox.hematocrit_systemic, lp.c_lung * H / MMHG),
        ("b", L * 1e6, 0, 0, "pressure", 10, "", "")], [("s", "a", "b", D * 1e6)])
    density = 1e12 / (lp.capillary_fraction * lp.blood_volume)
    r = run_network(case_of(seg, {"robots.count": 0.0, "robots.anchored_per_length":
                                  density * area, "tissue.model": "krogh",
                                  "rheology.hematocrit": "computed"}))
    assert r.flow.hd[0] == pytest.approx(ox.hematocrit_systemic)
    assert r.oxygen.c_out[0] == pytest.approx(trajectory.c[-1], rel=1e-9)
    share = Q / (lp.blood_volume / lp.period)  # the loop's uptakes are the whole body's
    assert r.oxygen.robot_uptake[0] == pytest.approx(trajectory.robot_uptake * share,
                                                     rel=1e-9)
    assert r.oxygen.tissue_uptake[0] == pytest.approx(trajectory.tissue_uptake * share,
                                                      rel=1e-9)


def test_converging_blood_mixes_by_fluxes(tmp_path, write_network, case_of):
    """Two inflows of different PO2 and HD: the outflow's plasma c carries exactly the
    oxygen both bring (no robots, no tissue: nothing is taken)."""
    seg = write_network(tmp_path, [
        ("a", 0, 300, 0, "flow", 4.0, 0.5, 90.0), ("b", 0, -300, 0, "flow", 2.0, 0.2, 30.0),
        ("j", 400, 0, 0, "", "", "", ""), ("o", 900, 0, 0, "pressure", 10, "", "")],
        [("sa", "a", "j", 12.0), ("sb", "b", "j", 10.0), ("so", "j", "o", 15.0)])
    r = run_network(case_of(seg, {"robots.count": 0.0}))
    m, o, q, hd = r.model, r.oxygen, np.abs(r.flow.q), r.flow.hd
    b = Blood(None, m)
    into = q[0] * b.G(o.c_in[0], hd[0]) + q[1] * b.G(o.c_in[1], hd[1])
    assert hd[2] == pytest.approx((q[0] * hd[0] + q[1] * hd[1]) / q[2], rel=1e-12)
    assert q[2] * b.G(o.c_in[2], hd[2]) == pytest.approx(into, rel=1e-13)
    assert o.c_out[0] == o.c_in[0] and o.robot_uptake.sum() == 0
    assert 30 < o.c_in[2] * H / MMHG < 90


@pytest.mark.parametrize("follow", ["cells", "plasma"])
def test_robots_in_the_network_are_their_flux_over_their_speed(y_network, case_of, follow):
    r = run_network(case_of(y_network, {"robots.follow": follow}))
    f, net = r.flow, r.net
    nu = 1e12 / 5.4e-3
    speed = r.robot_speed()
    flux = np.abs(f.q) * (f.hd / 0.45 if follow == "cells" else (1 - f.hd) / 0.55) * nu
    assert np.allclose(r.oxygen.robots_per_length, flux / speed, rtol=1e-12)
    del net


def test_a_power_cap_limits_every_robot(y_network, case_of):
    free = run_network(case_of(y_network))
    capped = run_network(case_of(y_network, {"robots.power_cap": 150e-12}))
    assert free.power(free.oxygen.c_in).max() > 150e-12
    assert capped.power(capped.oxygen.c_in).max() == pytest.approx(150e-12)
    assert capped.oxygen.robot_uptake.sum() < free.oxygen.robot_uptake.sum()
    assert capped.oxygen.balance_relative_error < 1e-10


@pytest.mark.slow
def test_quadrature_and_runge_kutta_agree(root):
    """The two integrators of a segment (:mod:`fvsolver.network.transit`'s Newton on
    Gauss-Legendre, and oxygen.py's RK4 with Richardson control, which a power cap selects:
    1 W never binds) on the mesentery with Krogh tissue that depletes some segments."""
    case = root / "cases/mesentery.toml"
    over = {"output.plots": False, "tissue.model": "krogh", "paths.enabled": False}
    a = run_network(load_network_case(case, over))
    b = run_network(load_network_case(case, {**over, "robots.power_cap": 1.0}))
    fl = a.flow.flowing
    scale = a.oxygen.c_in[fl].max()
    assert np.allclose(a.oxygen.c_out[fl], b.oxygen.c_out[fl], rtol=1e-9, atol=1e-12 * scale)
    assert a.oxygen.robot_uptake.sum() == pytest.approx(b.oxygen.robot_uptake.sum(), rel=1e-10)
    assert a.oxygen.tissue_uptake.sum() == pytest.approx(b.oxygen.tissue_uptake.sum(),
                                                         rel=1e-10)
    assert a.oxygen.balance_relative_error < 1e-10


@pytest.mark.slow
def test_the_quadrature_alone_agrees_with_runge_kutta_segment_by_segment(root):
    """Every segment of the mesentery (Krogh tissue) from its computed inlet: the
    quadrature of fvsolver.network.transit against RK4/DOP853, and its own balance."""
    from fvsolver.network import oxygen, transit

    r = run_network(load_network_case(root / "cases/mesentery.toml", {
        "output.plots": False, "tissue.model": "krogh", "paths.enabled": False}))
    fl = np.flatnonzero(r.flow.flowing & (r.oxygen.c_in > 1e-20 * r.model.c_half))
    segs = oxygen._Segments(fl, r.net, r.flow, r.oxygen.robots_per_length, r.model,
                            r.oxygen.c_in[fl])
    quad, _, _ = transit.integrate(segs, oxygen.C_FLOOR * r.model.c_half, oxygen.SAMPLES)
    rk, _, _ = oxygen._integrate(segs, r.model)
    live = np.isfinite(quad[0]) & np.isfinite(rk[0]) & (rk[0] > -30)
    assert live.sum() > 0.9 * fl.size
    assert np.allclose(quad[0][live], rk[0][live], rtol=1e-8, atol=1e-9)
    for j in (1, 2):
        assert np.allclose(quad[j], rk[j], rtol=1e-8, atol=1e-9 * segs.scale.max())
    lost = segs.Q * (segs.blood.G(segs.c0) - segs.blood.G(segs.c0 * np.exp(quad[0])))
    assert np.allclose(lost, quad[1] + quad[2], rtol=1e-13, atol=1e-13 * segs.scale.max())


def test_the_profile_from_legendre_series_matches_newton_on_the_integrand(root):
    """transit.profile (Newton on each panel's Legendre series) against Newton on the exact
    quadrature (transit.solve_u) at the same points, on every mesentery segment with Krogh
    tissue (some deplete: -inf beyond their floor in both)."""
    from fvsolver.network import oxygen, transit

    r = run_network(load_network_case(root / "cases/mesentery.toml", {
        "output.plots": False, "tissue.model": "krogh", "paths.enabled": False,
        "robots.count": 3e12}))
    fl = np.flatnonzero(r.flow.flowing & (r.oxygen.c_in > 1e-20 * r.model.c_half))
    segs = oxygen._Segments(fl, r.net, r.flow, r.oxygen.robots_per_length, r.model,
                            r.oxygen.c_in[fl])
    _, prof, _ = transit.integrate(segs, oxygen.C_FLOOR * r.model.c_half, oxygen.SAMPLES)
    idx = np.arange(fl.size)
    floor_u = np.log(oxygen.C_FLOOR * r.model.c_half / segs.c0)
    u1, depleted = transit.solve_u(segs, idx, segs.L.copy(), floor_u)
    assert depleted.any() and (transit._panels(u1[~depleted]) > 1).any()
    xi = np.arange(1, oxygen.SAMPLES) / oxygen.SAMPLES
    rep = np.repeat(idx, xi.size)
    lowest = np.where(depleted, floor_u, u1)
    exact, _ = transit.solve_u(segs, rep, (segs.L[:, None] * xi).ravel(), lowest[rep],
                               reaches=~depleted[rep])
    exact = exact.reshape(-1, xi.size)
    new = prof[:, 1:-1]
    assert np.array_equal(np.isinf(exact), np.isinf(new))
    fin = np.isfinite(exact)
    assert np.abs(new[fin] - exact[fin]).max() < 1e-10
