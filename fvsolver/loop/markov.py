"""History-dependent power: the paper's Markov model of data-collecting robots (figure
"Markov data collection").

A robot stores measurements from at most S capillaries (``storage``) and, each time it
passes the skin, transmits up to T of them (``transmit``).  Blood mixes in the heart, so
where a robot goes on a circuit is independent of where it went before: to the skin with
probability p_s (``skin_fraction``: it measures nothing there), through the portal system's
two capillary beds with p_p (``portal_fraction``: two measurements), else through one
capillary (one measurement).  The stored count s is a Markov chain, one step per circuit:

    s -> max(s - T, 0)   with p_s,      s -> min(s + 2, S)   with p_p,
    s -> min(s + 1, S)   with 1 - p_s - p_p.

Its stationary distribution pi (pi P = pi, sum pi = 1; the chain is irreducible and
aperiodic for 0 < p_s < 1) gives the share of robots with full storage, pi_S; if robots need
power only to collect data, the robots using power are a fraction 1 - pi_S of them, so N
robots take the oxygen of N (1 - pi_S) unlimited ones (the paper: "about 70 % of the robots
have filled data storage"; 1e12 robots "comparable to 3e11").  A Monte Carlo of ``robots``
robots over ``circuits`` circuits, all starting empty, checks pi within its sampling error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import CaseError
from ..params import fraction, param, positive


@dataclass(frozen=True)
class MarkovConfig:
    storage: int = param(5, positive, "S: capillaries' measurements a robot stores")
    transmit: int = param(3, positive, "T: measurements sent per pass by the skin")
    skin_fraction: float = param(0.08, fraction, "p_s: blood (and robots) to the skin")
    portal_fraction: float = param(0.20, fraction, "p_p: through the portal system's two "
                                   "capillary beds")
    robots: int = param(10000, positive, "robots of the Monte Carlo")
    circuits: int = param(100, positive, "circuits of the Monte Carlo")
    seed: int = param(1, None, "the Monte Carlo's random seed")

    def check(self) -> None:
        if not 0 < self.skin_fraction < 1 or self.skin_fraction + self.portal_fraction > 1:
            raise CaseError("markov.portal_fraction", "skin_fraction must be in (0, 1) and "
                            f"skin_fraction + portal_fraction <= 1 (got {self.skin_fraction}"
                            f" + {self.portal_fraction})")


def transition_matrix(m: MarkovConfig) -> np.ndarray:
    """P[s, s'] = the probability of s stored measurements becoming s' in one circuit."""
    S = m.storage
    P = np.zeros((S + 1, S + 1))
    one = 1.0 - m.skin_fraction - m.portal_fraction
    for s in range(S + 1):
        P[s, max(s - m.transmit, 0)] += m.skin_fraction
        P[s, min(s + 2, S)] += m.portal_fraction
        P[s, min(s + 1, S)] += one
    return P


def stationary(P: np.ndarray) -> np.ndarray:
    """pi with pi P = pi, sum pi = 1: the least-squares solution of the stacked system
    [P^T - I; 1 ... 1] pi = [0; 1] (exact for an irreducible chain)."""
    n = len(P)
    A = np.vstack([P.T - np.eye(n), np.ones(n)])
    b = np.concatenate([np.zeros(n), [1.0]])
    return np.linalg.lstsq(A, b, rcond=None)[0]


def monte_carlo(m: MarkovConfig) -> np.ndarray:
    """The share of ``m.robots`` robots in each state after each of ``m.circuits``
    circuits, every robot starting empty: array (circuits + 1, S + 1)."""
    rng = np.random.default_rng(m.seed)
    s = np.zeros(m.robots, dtype=int)
    out = [np.bincount(s, minlength=m.storage + 1) / m.robots]
    for _ in range(m.circuits):
        u = rng.random(m.robots)
        skin = u < m.skin_fraction
        portal = ~skin & (u < m.skin_fraction + m.portal_fraction)
        s = np.where(skin, np.maximum(s - m.transmit, 0),
                     np.minimum(s + np.where(portal, 2, 1), m.storage))
        out.append(np.bincount(s, minlength=m.storage + 1) / m.robots)
    return np.array(out)


@dataclass(frozen=True)
class MarkovResult:
    config: MarkovConfig
    matrix: np.ndarray
    stationary: np.ndarray
    shares: np.ndarray  # Monte Carlo: (circuits + 1, S + 1)

    @property
    def active_fraction(self) -> float:
        """1 - pi_S: the robots that can still collect data, the ones using power."""
        return float(1.0 - self.stationary[-1])

    def to_dict(self, robots: float) -> dict:
        """summary.json's ``markov``: the chain (states, transition, stationary), the full
        share pi_S, and ``effective_robots``: the unlimited robots whose oxygen ``robots``
        data robots use, N (1 - pi_S); the Monte Carlo's last circuit with its binomial
        sigma."""
        sigma = np.sqrt(self.stationary * (1 - self.stationary) / self.config.robots)
        return {"states": list(range(self.config.storage + 1)),
                "transition": self.matrix.tolist(), "stationary": self.stationary.tolist(),
                "full_fraction": float(self.stationary[-1]),
                "active_fraction": self.active_fraction,
                "robots": robots, "effective_robots": robots * self.active_fraction,
                "monte_carlo_final": self.shares[-1].tolist(),
                "monte_carlo_sigma": sigma.tolist(),
                "monte_carlo_robots": self.config.robots, "circuits": self.config.circuits}


def solve_markov(m: MarkovConfig) -> MarkovResult:
    P = transition_matrix(m)
    return MarkovResult(m, P, stationary(P), monte_carlo(m))


def markov_figure(result: MarkovResult, path):
    """The paper's figure "Markov data collection": states 0..S on a line, an edge per
    transition with its width by probability (self-loops as arcs above the node), and the
    Monte Carlo's shares against the stationary distribution."""
    from ..io.plots import _plt, _save

    plt = _plt()
    from matplotlib.patches import Arc

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2),
                               gridspec_kw={"width_ratios": [1.4, 1.0]})
    P = result.matrix
    n = len(P)
    for i in range(n):
        a.add_patch(plt.Circle((i, 0), 0.28, color="0.85", zorder=2))
        a.text(i, 0, str(i), ha="center", va="center", fontsize=12, zorder=3)
        for j in range(n):
            p = P[i, j]
            if p <= 0:
                continue
            if i == j:
                a.add_patch(Arc((i, 0.42), 0.4, 0.4, theta1=-40, theta2=220, lw=8 * p,
                                color="C0"))
                a.text(i, 0.72, f"{p:.2f}", ha="center", fontsize=8)
                continue
            rad = 0.35 if j > i else 0.5
            a.annotate("", xy=(j, 0), xytext=(i, 0), zorder=1,
                       arrowprops=dict(arrowstyle="-|>", lw=8 * p, color="C0" if j > i
                                       else "C3", shrinkA=14, shrinkB=14,
                                       connectionstyle=f"arc3,rad={rad}"))
            mid, span = 0.5 * (i + j), abs(j - i)
            y = -(0.5 * rad * span + 0.16) if j > i else 0.5 * rad * span + 0.1
            a.text(mid, y, f"{p:.2f}", ha="center", va="center", fontsize=7,
                   color="C0" if j > i else "C3")
    a.set(xlim=(-0.6, n - 0.4), ylim=(-1.5, 1.6), aspect="equal",
          title="one circuit: collect (blue), transmit at the skin (red)")
    a.axis("off")
    x = np.arange(n)
    sh = result.shares
    b.bar(x - 0.2, result.stationary, 0.4, label="stationary distribution")
    b.bar(x + 0.2, sh[-1], 0.4, label=f"Monte Carlo, {result.config.robots} robots after "
          f"{result.config.circuits} circuits")
    b.set(xlabel="stored measurements", ylabel="share of robots", xticks=x,
          title=f"full storage: {100 * result.stationary[-1]:.1f} % (paper: about 70 %)")
    b.legend(fontsize=8)
    return _save(plt, fig, path)
