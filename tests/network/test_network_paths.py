"""Robots' trips through a network: the exact means and lowest-power CDF by the graph,
against the Monte Carlo of trips and a network where both are known by hand."""

import numpy as np
import pytest

from fvsolver.network import load_network_case, run_network
from fvsolver.network.paths import exact, monte_carlo, segment_trips


def test_an_uneven_y_splits_trips_by_robot_flux(tmp_path, write_network, case_of):
    seg = write_network(tmp_path, [
        ("in", 0, 0, 0, "flow", 10.0, 0.45, 60.0), ("j", 500, 0, 0, "", "", "", ""),
        ("a", 900, 300, 0, "pressure", 20.0, "", ""),
        ("b", 2900, -300, 0, "pressure", 20.0, "", "")],
        [("p", "in", "j", 20.0), ("da", "j", "a", 16.0), ("db", "j", "b", 9.0)])
    r = run_network(case_of(seg))
    t = segment_trips(r, 150e-12)
    f = r.flow
    cells = np.abs(f.q) * f.hd
    share = {s: cells[s] / cells[0] for s in (1, 2)}
    k = {s: int(np.flatnonzero(t.segs == s)[0]) for s in (0, 1, 2)}
    assert t.prob[k[1]] == pytest.approx(share[1]) and t.prob[k[2]] == pytest.approx(share[2])
    ex = exact(t, r.net.n_nodes)
    mean = t.energy[k[0]] + share[1] * t.energy[k[1]] + share[2] * t.energy[k[2]]
    assert ex["mean_energy"] == pytest.approx(mean, rel=1e-12)
    # the lowest power of a trip is its daughter's outlet power (c falls along the path)
    grid = np.array(ex["min_power_cdf"]["power"])
    by_hand = share[1] * (t.p_min[k[1]] < grid) + share[2] * (t.p_min[k[2]] < grid)
    assert np.allclose(ex["min_power_cdf"]["probability"], by_hand, atol=1e-12)


def test_the_monte_carlo_agrees_with_the_exact_answer(root):
    r = run_network(load_network_case(root / "cases/mesentery.toml", {"output.plots": False}))
    p = r.paths
    mc, ex = p["monte_carlo"], p["exact"]
    assert abs(mc["mean_energy"] - ex["mean_energy"]) < 4 * mc["mean_energy_standard_error"]
    assert mc["min_power_cdf_max_difference"] < 1.63 / np.sqrt(mc["robots"])  # KS at 1 %
    t = segment_trips(r, p["threshold"])
    again = monte_carlo(t, mc["robots"], mc["seed"], r.net.n_nodes)
    assert np.array_equal(again["energy"], p["_samples"]["energy"])  # seeded: reproducible
    assert np.all(p["_samples"]["hops"] >= 1)
