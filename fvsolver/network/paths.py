"""A robot's trip through the network: what each robot gets, not only the average.

Robots follow the cells (or the plasma, ``robots.follow``): at a node a robot takes outflow
k with probability p_k = F_k / sum_j F_j, F the robot flux (cells: |q| HD; plasma:
|q| (1 - HD)), and enters at an inflow boundary in proportion to its robot flux.  So a trip
is a random path through the flow-ordered graph, and per segment s a robot spends
tau_s = L_s / v_r, gets the energy e_s = tau_s <P(c)>_s (Simpson's rule over the segment's
nine samples of c; P the power of :mod:`.report`), meets its lowest power P(c_out) at the
outlet (c falls along a segment) and spends t_s = tau_s |{xi: P(c(xi)) < P_thr}| below the
threshold (linear between samples).

**Exact, by the graph** (a DAG: pressure falls along the flow).  The probability that a trip
uses segment s is its robot flux over the robot inflow, pi_s = F_s / F_in (flux is
conserved at every node), so the expected energy, transit time and time below threshold are
sum_s pi_s x_s.  The distribution of the trip's lowest power is exact too: with
A_x(n) = P(from node n on, every segment has P_out >= x),

    A_x(n) = sum_k p_k [P_out(k) >= x] A_x(down(k)),    A_x(outlet) = 1,

swept against the flow for a grid of thresholds x, P(min >= x) = sum over entries.

**Monte Carlo** gives the rest (the distribution of energy per transit and of time below
threshold, which paths give low power): ``paths.robots`` trips drawn at once (numpy's
PCG64 from ``paths.seed``), checked against the exact means and CDF (both reported).

**The single average vessel** the paper's loop stands for: the network's blood volume and
total flow as one vessel (transit V / Q) with the flow-weighted HD, the robots' c(t)
integrated as along a segment: one energy per transit to set beside the distribution.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .hemodynamics import FlowOrder

SIMPSON = np.array([1, 4, 2, 4, 2, 4, 2, 4, 1]) / 24.0  # the mean over SAMPLES + 1 points
GRID = 200  # thresholds of the exact min-power CDF


@dataclass
class Trips:
    """Per segment: pi (share of trips using it), tau, energy, below, p_min; the graph."""

    order: FlowOrder
    segs: np.ndarray  # flowing segments, in order.head order (index k -> segment segs[k])
    flux: np.ndarray  # robot flux per segment [robots/s]
    prob: np.ndarray  # p_k at its upstream node
    tau: np.ndarray
    energy: np.ndarray
    below: np.ndarray
    p_min: np.ndarray
    entry: np.ndarray  # bool per edge: starts at an inflow boundary
    exit: np.ndarray  # bool per edge: ends at an outflow boundary


def segment_trips(result, threshold: float) -> Trips:
    net, f, o = result.net, result.flow, result.oxygen
    order = FlowOrder(net, f.q, chains=False)
    s = order.head
    q, hd = np.abs(f.q[s]), np.nan_to_num(f.hd[s])
    flux = q * hd if result.model.follow == "cells" else q * (1 - hd)
    up_total = np.bincount(order.up, flux, net.n_nodes)
    prob = flux / np.where(up_total[order.up] > 0, up_total[order.up], 1)
    speed = result.robot_speed()[s]
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = np.where(speed > 0, net.length[s] / speed, 0.0)
    power = result.power(o.profile[s])  # (edges, 9)
    energy = tau * (power @ SIMPSON)  # Simpson's mean over xi in [0, 1]
    below = tau * _share_below(power, threshold)
    boundary = np.zeros(net.n_nodes, bool)
    boundary[net.bc_node] = True
    return Trips(order, s, flux, prob, tau, energy, below, power[:, -1],
                 boundary[order.up], boundary[order.down])


def _share_below(power: np.ndarray, thr: float) -> np.ndarray:
    """The share of xi in [0, 1] where the sampled, linearly interpolated power < thr."""
    a, b = power[:, :-1], power[:, 1:]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        cross = np.clip((a - thr) / (a - b), 0, 1)  # where a falling piece crosses thr
    part = np.where((a < thr) & (b < thr), 1.0, np.where((a >= thr) & (b >= thr), 0.0,
                                                           np.where(a >= thr, 1 - cross,
                                                                    cross)))
    return part.mean(axis=1)


def exact(t: Trips, n_nodes: int) -> dict:
    """Expected values and the min-power CDF by the graph (module docstring)."""
    pi = t.flux / t.flux[t.entry].sum()
    grid = np.linspace(t.p_min.min(), t.p_min.max(), GRID)
    A = np.ones((n_nodes, GRID))
    level = t.order.node_level
    for k in range(t.order.levels - 1, -1, -1):  # against the flow
        e = np.flatnonzero(level[t.order.up] == k)
        if e.size == 0:
            continue
        keep = (t.p_min[e][:, None] >= grid[None, :]) * t.prob[e][:, None] * A[t.order.down[e]]
        nodes = np.unique(t.order.up[e])
        acc = np.zeros((n_nodes, GRID))
        np.add.at(acc, t.order.up[e], keep)
        A[nodes] = acc[nodes]
    ent = np.flatnonzero(t.entry)
    w = t.flux[ent] / t.flux[ent].sum()
    survive = w @ ((t.p_min[ent][:, None] >= grid[None, :]) * A[t.order.down[ent]])
    return {"mean_energy": float(pi @ t.energy), "mean_transit": float(pi @ t.tau),
            "mean_time_below": float(pi @ t.below),
            "min_power_cdf": {"power": grid.tolist(), "probability": (1 - survive).tolist()}}


def monte_carlo(t: Trips, robots: int, seed: int, n_nodes: int) -> dict:
    """``robots`` trips drawn at once (module docstring): per trip energy, transit, time
    below, lowest power and segments passed."""
    rng = np.random.Generator(np.random.PCG64(seed))
    # outflow edges of each node as a CSR table with cumulative probabilities
    by_node = np.argsort(t.order.up, kind="stable")
    ptr = np.concatenate([[0], np.cumsum(np.bincount(t.order.up, minlength=n_nodes))])
    counts = np.diff(ptr)
    cs = np.cumsum(t.prob[by_node])
    before = np.concatenate([[0.0], cs])[ptr[:-1]]  # the running sum before each node's run
    cum = cs - np.repeat(before, counts)
    ent = np.flatnonzero(t.entry)
    w = np.cumsum(t.flux[ent]) / t.flux[ent].sum()
    edge = ent[np.minimum(np.searchsorted(w, rng.random(robots)), ent.size - 1)]
    energy, transit, below = np.zeros(robots), np.zeros(robots), np.zeros(robots)
    lowest = np.full(robots, np.inf)
    hops = np.zeros(robots, np.int64)
    live = np.ones(robots, bool)
    while live.any():
        i = np.flatnonzero(live)
        e = edge[i]
        energy[i] += t.energy[e]
        transit[i] += t.tau[e]
        below[i] += t.below[e]
        lowest[i] = np.minimum(lowest[i], t.p_min[e])
        hops[i] += 1
        done = t.exit[e]
        live[i[done]] = False
        i, e = i[~done], e[~done]
        if i.size == 0:
            break
        node = t.order.down[e]
        start, stop = ptr[node], ptr[node + 1]
        u = rng.random(i.size) * cum[stop - 1]
        edge[i] = by_node[np.minimum(_pick(cum, start, stop, u), stop - 1)]
    return {"energy": energy, "transit": transit, "below": below, "lowest": lowest,
            "hops": hops}


def _pick(cum, start, stop, u):
    """Vectorised: the first index j in [start, stop) with cum[j] > u (rows of cum are
    non-decreasing within each node's range)."""
    width = int((stop - start).max())
    cols = start[:, None] + np.arange(width)[None, :]
    valid = cols < stop[:, None]
    c = np.where(valid, cum[np.minimum(cols, len(cum) - 1)], np.inf)
    return start + np.argmax(c > u[:, None], axis=1)


def average_vessel(result) -> dict:
    """The network as one vessel (module docstring): energy per transit and the power at
    its end for a robot riding through it."""
    from .oxygen import Blood

    net, f, m = result.net, result.flow, result.model
    fl = f.flowing
    q = np.abs(f.q)
    inflow_edges = np.isin(np.where(f.q > 0, net.start, net.end), net.bc_node) & fl
    Q = float(q[inflow_edges].sum())
    volume = float(np.sum(math.pi * net.diameter[fl] ** 2 / 4 * net.length[fl]))
    hd = float(np.sum((q * np.nan_to_num(f.hd))[fl]) / q[fl].sum())
    o = result.oxygen
    c0 = float(np.sum((q * o.c_in)[inflow_edges]) / Q)
    rate = m.robots_per_volume * m.k1 * m.uptake_fraction  # per unit c and blood volume
    T = volume / Q
    blood = Blood(hd, m)
    steps = 400
    u, dt, e = 0.0, T / steps, 0.0
    ts = []
    for _ in range(steps):  # RK4 in u = ln(c / c0) for dG/dt = -rate c (robots only)
        def du(v):
            c = c0 * math.exp(v)
            return -rate / float(blood.dG(c))
        k1 = du(u)
        k2 = du(u + 0.5 * dt * k1)
        k3 = du(u + 0.5 * dt * k2)
        k4 = du(u + dt * k3)
        ts.append(c0 * math.exp(u))
        u += dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    c = np.array(ts + [c0 * math.exp(u)])
    p = result.power(c)
    e = float(np.trapezoid(p, dx=dt))
    return {"transit": T, "hd": hd, "energy": e, "power_end": float(p[-1]),
            "mean_power": e / T}


def variability(result, robots: int, seed: int, threshold: float) -> dict:
    t = segment_trips(result, threshold)
    ex = exact(t, result.net.n_nodes)
    mc = monte_carlo(t, robots, seed, result.net.n_nodes)
    se = float(mc["energy"].std(ddof=1) / math.sqrt(robots))
    grid = np.array(ex["min_power_cdf"]["power"])
    mc_cdf = np.searchsorted(np.sort(mc["lowest"]), grid, side="left") / robots
    ks = float(np.max(np.abs(mc_cdf - np.array(ex["min_power_cdf"]["probability"]))))
    rank = {k: _spearman(mc["lowest"], mc[k]) for k in ("transit", "hops")}
    low = np.argsort(t.p_min)[:10]
    return {
        "threshold": threshold, "exact": ex,
        "monte_carlo": {
            "robots": robots, "seed": seed,
            "mean_energy": float(mc["energy"].mean()), "mean_energy_standard_error": se,
            "energy_quantiles": _quantiles(mc["energy"]),
            "lowest_power_quantiles": _quantiles(mc["lowest"]),
            "time_below_quantiles": _quantiles(mc["below"]),
            "share_ever_below": float(np.mean(mc["below"] > 0)),
            "min_power_cdf_max_difference": ks,
            "rank_correlation_of_lowest_power_with": rank},
        "lowest_power_segments": [
            {"segment": str(result.net.seg_names[t.segs[k]]), "power_out": float(t.p_min[k]),
             "share_of_trips": float(t.flux[k] / t.flux[t.entry].sum()),
             "flow": float(abs(result.flow.q[t.segs[k]])),
             "hd": float(result.flow.hd[t.segs[k]]), "transit": float(t.tau[k])}
            for k in low],
        "average_vessel": average_vessel(result),
        "_samples": mc,
    }


def _quantiles(x: np.ndarray) -> dict:
    qs = (0.01, 0.05, 0.25, 0.5, 0.75, 0.95, 0.99)
    return {f"{int(100 * q)}%": float(v) for q, v in zip(qs, np.quantile(x, qs))}


def _spearman(a, b) -> float:
    ra, rb = np.argsort(np.argsort(a)), np.argsort(np.argsort(b))
    return float(np.corrcoef(ra, rb)[0, 1])

