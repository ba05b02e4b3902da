"""The Markov model of data-collecting robots: the chain, its stationary distribution, the
Monte Carlo against it, and the loop run whose active robots follow it."""

import numpy as np
import pytest

from fvsolver.errors import CaseError
from fvsolver.loop import loop_case_from_dict, run_loop
from fvsolver.loop.markov import MarkovConfig, monte_carlo, stationary, transition_matrix


def test_the_chain_is_the_papers():
    P = transition_matrix(MarkovConfig())
    assert P.shape == (6, 6) and np.allclose(P.sum(axis=1), 1.0)
    assert P[0, 0] == pytest.approx(0.08) and P[0, 1] == pytest.approx(0.72)
    assert P[0, 2] == pytest.approx(0.20) and P[5, 5] == pytest.approx(0.92)
    assert P[4, 1] == pytest.approx(0.08) and P[4, 5] == pytest.approx(0.92)
    pi = stationary(P)
    assert np.allclose(pi @ P, pi, atol=1e-14) and pi.sum() == pytest.approx(1.0)
    assert pi[-1] == pytest.approx(0.7857, abs=1e-4)  # the paper: "about 70 %"
    assert pi[3:].sum() > 0.89  # "most robots reaching the skin have data on at least 3"


def test_the_monte_carlo_converges_to_the_stationary_distribution():
    """10 000 robots from empty, after 100 circuits (the chain mixes in ~10): every state's
    share within 4 binomial standard deviations sqrt(pi (1 - pi) / robots); 200 robots
    after 1 circuit are not (all are still at 0 to 2)."""
    m = MarkovConfig(robots=10000, circuits=100, seed=3)
    pi = stationary(transition_matrix(m))
    shares = monte_carlo(m)
    sigma = np.sqrt(pi * (1 - pi) / m.robots)
    assert np.all(np.abs(shares[-1] - pi) < 4 * sigma), (shares[-1], pi)
    assert shares[1][3:].sum() == 0.0
    late = shares[50:].mean(axis=0)  # the time average converges faster still
    assert np.all(np.abs(late - pi) < 4 * sigma)


def test_the_data_robots_take_the_oxygen_of_the_active_share():
    case = loop_case_from_dict({"markov": {}, "loop": {"robots": [1e12],
                                                      "placements": ["circulating"]}})
    res = run_loop(case)
    (data,) = res.limited
    assert data.active.scenario.robots == pytest.approx(1e12 * res.markov.active_fraction)
    row = data.row(case)
    assert row["average_power"] == pytest.approx(
        data.active.average_power * res.markov.active_fraction)
    d = res.to_dict()
    m = d["markov"]  # the contract's keys (docs/interface.md)
    assert m["states"] == [0, 1, 2, 3, 4, 5] and len(m["transition"]) == 6
    assert m["full_fraction"] == pytest.approx(0.7857, abs=1e-4)
    assert m["effective_robots"] == pytest.approx(1e12 * (1 - m["full_fraction"]))
    (limited,) = [s for s in d["loop"]["scenarios"] if s["limit"] is not None]
    assert limited["limit"]["name"] == "data collection (Markov)"
    assert limited["limit"]["active_fraction"] == pytest.approx(1 - m["full_fraction"])
    avail = limited["available_power"]
    assert avail["t"][0] == 0 and avail["t"][-1] == pytest.approx(case.loop.period)
    assert np.interp(30.0, avail["t"], avail["power"]) == pytest.approx(
        np.interp(30.0, data.active.t, data.active.available), rel=1e-3)


@pytest.mark.parametrize("over, key", [({"skin_fraction": 0.0}, "markov.portal_fraction"),
                                      ({"skin_fraction": 0.9, "portal_fraction": 0.2},
                                       "markov.portal_fraction"),
                                      ({"storage": 0}, "markov.storage"),
                                      ({"size": 3}, "markov.size")])
def test_bad_markov_keys_are_refused_by_name(over, key):
    with pytest.raises(CaseError) as err:
        loop_case_from_dict({"markov": over})
    assert err.value.key == key
