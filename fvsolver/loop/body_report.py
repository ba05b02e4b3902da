"""A loop case's body paths run (``[body]``): every robot number, the robots' population
statistics, the robot number that keeps the threshold on every path, and robots using power
in one organ only against the single loop (docs/loop.md, "Parallel body paths").

Population statistics.  A robot takes path k on a circuit with probability s_k (its flow
share), so at any instant the robots on path k at time t into it are s_k dt / T_r of them
(and those in the lung capillary t_lung / T_r, at the lung's power): the distribution of
instantaneous power over the robots is the paths' samples weighted so (mean, percentiles,
the share below ``body.threshold``); a circuit's energy is E_k with probability s_k.

The robot number keeping the threshold: N* where the robots' mean power over a circuit, on
the path where it is lowest, falls to ``body.threshold`` (regula falsi on ln N; it decreases
with N).  The lowest instantaneous power is not the criterion: the heart's capillary, with
its high extraction, takes the plasma down to about 100 pW of a robot's power without any
robots at all.

One organ: robots using power only in bed b (its arterial approach and bed proper) spend a
share a = sum_k s_k t_k,b / T_r of their time there, so the single loop's picture of them is
a N robots using power everywhere.  The criterion throughout is the robots' mean power while
they use it: over a circuit on every path (all robots), over their time in the bed on every
path through it (one organ), over the single loop's circuit (its a N robots).  The robot
numbers at which each falls to the threshold compare robots in one organ with robots
everywhere, and with the single loop's picture of them.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import partial

import numpy as np

from ..forked import forked_map
from .body import ML_O2, build_body, read_beds
from .body_solve import calibrate, path_robot_time, robot_period, solve_body
from .model import Scenario, blood_content, solve_scenario

ROOT_STEPS = 40  # regula falsi steps (the bracket reaches ROOT_TOL in ~5)
ROOT_TOL = 2e-2  # in ln N: the robot numbers to 2 %
PERCENTILES = (5, 25, 50, 75, 95)
CSV_DT = 0.25  # s between the samples of paths.csv


@dataclass
class BodyResult:
    body: object  # Body
    runs: list  # BodyRun: no robots, then each robot number (robots everywhere)
    organ: list  # BodyRun per (bed, robot number) of body.active_in
    capped: list  # BodyRun per robot number with body.caps (robots everywhere)
    keep: dict  # robots keeping the threshold on every path
    organ_keep: list  # per bed of active_in: paths against the single loop
    seconds: float

    def to_dict(self, case) -> dict:
        return {"paths": self.path_table(), "body": {
            "beds": [{"name": b.name, "arterial_fraction": b.arterial_fraction,
                      "flow_fraction": self.body.flow[b.name],
                      "blood_volume_fraction": b.blood_volume_fraction,
                      "o2_ml_min": b.o2_ml_min, "drains_to": b.drains_to,
                      "vein": b.vein or None, "tissue_scale": self.body.scales[b.name]}
                     for b in self.body.beds],
            "robot_period": robot_period(case, self.body),
            "no_robots": _totals(case, self.runs[0]),
            "population": [dict(_totals(case, r), **population(r, case.body.threshold))
                           for r in self.runs[1:]],
            "keep_threshold": self.keep,
            "organ": [dict(_totals(case, r), active_in=r.active_in,
                           paths=[dict(name=p.name, **p.minimum()) for p in r.paths])
                      for r in self.organ],
            "organ_keep_threshold": self.organ_keep,
            "capped": [dict(_totals(case, r), caps=r.caps,
                            **population(r, case.body.threshold),
                            paths=[dict(name=p.name, mean_power=p.energy / p.time,
                                        **p.minimum(own=True)) for p in r.paths])
                       for r in self.capped],
            "seconds": self.seconds}}

    def path_table(self) -> list[dict]:
        """summary.json loop.paths: per path its name, flow fraction, circuit time and per
        robot number the lowest concentration and where it falls."""
        out = []
        for i, p in enumerate(self.body.paths):
            rows = []
            for r in self.runs:
                pr = r.paths[i]
                own = pr.minimum(own=True)
                rows.append({"robots": r.robots, **pr.minimum(),
                             "own": {k: own[k] for k in ("minimum_concentration", "segment",
                                                         "time", "merge", "before_merge")},
                             "energy_per_circuit": pr.energy if r.robots else None,
                             "mean_power": pr.energy / pr.time if r.robots else None})
            out.append({"name": p.name, "beds": list(p.beds), "vein": p.vein,
                        "flow_fraction": p.share, "circuit_time": self.runs[0].paths[i].time,
                        "robots": rows})
        return out

    def sample_rows(self) -> list[dict]:
        """paths.csv: every path's c, saturation and power per robot number (robots
        everywhere), every ``CSV_DT`` s of the robot's time and at the path's lowest c
        (the segment of each sample; the figures draw every sample)."""
        rows = []
        for r in self.runs:
            for p in r.paths:
                keep = np.unique(np.concatenate([
                    np.searchsorted(p.t, np.arange(0.0, p.t[-1], CSV_DT)),
                    [int(np.argmin(p.c)), p.t.size - 1]]))
                keep = keep[keep < p.t.size]
                for i in keep:
                    rows.append({"robots": r.robots, "path": p.name, "time": p.t[i],
                                 "segment": p.segment[i], "c": p.c[i],
                                 "saturation": p.saturation[i],
                                 "power": p.power[i] if r.robots else ""})
        return rows


def _totals(case, r) -> dict:
    S = blood_content(case).saturation
    return {"robots": r.robots, "c_arterial": r.c_arterial,
            "c_mixed_venous": r.c_mixed_venous,
            "saturation_mixed_venous": float(S(r.c_mixed_venous)), "c_return": r.c_return,
            "robot_uptake": r.robot_uptake, "tissue_uptake": r.tissue_uptake,
            "oxygen_lost": r.lost, "balance_relative_error": r.balance_relative_error}


def weighted_power(r) -> tuple[np.ndarray, np.ndarray]:
    """Every sample's power with its share of the robots at an instant (module docstring):
    path k's samples weighted s_k dt, the lung's t_lung; the weights sum to 1."""
    powers, weights = [np.array([r.lung_power])], [np.array([r.lung_time])]
    for p in r.paths:
        dt = np.gradient(p.t) if p.t.size > 1 else np.ones(1)
        powers.append(p.power)
        weights.append(p.share * dt)
    P, w = np.concatenate(powers), np.concatenate(weights)
    return P, w / w.sum()


def population(r, threshold: float) -> dict:
    """The robots' power over the population at an instant, and a circuit's energy
    (module docstring)."""
    P, w = weighted_power(r)
    order = np.argsort(P)
    cum = np.cumsum(w[order])
    pct = {f"p{q}": float(P[order][min(np.searchsorted(cum, q / 100), P.size - 1)])
           for q in PERCENTILES}
    shares = np.array([p.share for p in r.paths])
    energy = np.array([p.energy for p in r.paths])
    return {"mean_power": float(np.sum(P * w)), "power_percentiles": pct,
            "fraction_below_threshold": float(w[P < threshold].sum()),
            "threshold": threshold, "energy_mean": float(shares @ energy),
            "energy_min": float(energy.min()), "energy_max": float(energy.max()),
            "lowest_power": float(min(p.power.min() for p in r.paths))}


def _threshold_robots(f, lo: float, hi: float, threshold: float):
    """The largest N found in [lo, hi] with the decreasing f(N) >= ``threshold``: the
    Illinois variant of regula falsi on g(x) = ln(f(e^x) / threshold) (clamped at -1: a
    depleted path, f = 0, must not dominate the secant), x = ln N, until the bracket is
    ROOT_TOL wide in x (2 % in N); None when f(lo) is already below the threshold, hi when
    f(hi) still meets it."""
    def g(value):
        return max(math.log(max(value, 1e-300) / threshold), -1.0)
    g0, g1 = g(f(lo)), g(f(hi))
    if g0 < 0:
        return None
    if g1 >= 0:
        return hi
    x0, x1, side = math.log(lo), math.log(hi), 0
    for _ in range(ROOT_STEPS):
        if x1 - x0 <= ROOT_TOL:
            break
        x = (x0 * g1 - x1 * g0) / (g1 - g0)
        if not x0 < x < x1:
            x = 0.5 * (x0 + x1)
        gx = g(f(math.exp(x)))
        if gx >= 0:
            x0, g0 = x, gx
            g1, side = (0.5 * g1 if side == 1 else g1), 1
        else:
            x1, g1 = x, gx
            g0, side = (0.5 * g0 if side == -1 else g0), -1
    return math.exp(x0)


def _path_means(r) -> float:
    """The lowest of the paths' mean power over a circuit (robots everywhere)."""
    return min(p.energy / p.time for p in r.paths)


def _bracket(f, ns: list, thr: float) -> tuple[float, float]:
    """Neighbouring robot numbers of ``ns`` (extended by factors of 10, at most 6) between
    which the decreasing f crosses ``thr``."""
    lo = max([n for n in ns if f(n) >= thr], default=None)
    hi = min([n for n in ns if f(n) < thr], default=None)
    for _ in range(6):
        if lo is None:
            lo = (hi if hi is not None else ns[0]) / 10
            lo = None if f(lo) < thr else lo
        if hi is None:
            hi = (lo if lo is not None else ns[-1]) * 10
            hi = None if f(hi) >= thr else hi
    return (lo if lo is not None else ns[0] / 1e6), (hi if hi is not None else ns[-1] * 1e6)


def _keep_all(case, body, segments, runs) -> dict:
    """The robot number at which the robots' mean power over a circuit falls to
    body.threshold on the path where it is lowest (robots everywhere), and the number at
    which the single loop's mean power over its circuit does."""
    thr = case.body.threshold
    known = {r.robots: _path_means(r) for r in runs if r.robots}

    def f(n):
        if n not in known:
            known[n] = _path_means(solve_body(case, body, n))
        return known[n]

    def loop(n):
        return solve_scenario(case, segments, Scenario("single loop", n)).average_power
    lo, hi = _bracket(f, sorted(known), thr)
    n = _threshold_robots(f, lo, hi, thr)
    return {"threshold": thr, "criterion": "mean power over a circuit, on every path",
            "robots": n, "bracket": [lo, hi],
            "robots_single_loop": _threshold_robots(loop, 1e6, 1e16, thr)}


def _organ_keep(case, body, segments, bed: str, runs=()) -> dict:
    """Robots using power only in ``bed``: the robot numbers at which the active robots'
    lowest power falls to the threshold, in the paths and in the single loop (module
    docstring)."""
    thr = case.body.threshold
    a = sum(p.share * path_robot_time(case, body, p, bed) for p in body.paths
            if bed in p.beds) / robot_period(case, body)

    def lowest(r):
        return min(p.mean_power_in(bed) for p in r.paths if bed in p.name.split(" > "))
    known = {r.robots: lowest(r) for r in runs}

    def paths(n):
        if n not in known:
            known[n] = lowest(solve_body(case, body, n, active_in=bed))
        return known[n]

    def loop(n):
        return solve_scenario(case, segments, Scenario("single loop", a * n)).average_power

    lo, hi = _bracket(paths, sorted(known) or [1e11], thr)
    return {"bed": bed, "time_share": a, "threshold": thr,
            "criterion": "mean power of the active robots while active, on every path",
            "robots_paths": _threshold_robots(paths, lo, hi, thr),
            "robots_single_loop": _threshold_robots(loop, 1e6, 1e16, thr)}


def run_body(case, segments) -> BodyResult:
    """The body paths of a loop case: every robot number, with and without the organ
    limits of body.active_in."""
    t0 = time.perf_counter()
    body = build_body(case, segments, read_beds(case.body.beds, case.base))
    body.scales = calibrate(case, body)
    robots, beds, caps = list(case.loop.robots), list(case.body.active_in), dict(case.body.caps)
    # the scenarios are independent: solved on both cores (fvsolver.forked), then the
    # threshold searches, each sequential in itself, side by side
    kinds = [[partial(solve_body, case, body, n) for n in [0.0] + robots],
             [partial(solve_body, case, body, n, active_in=b) for b in beds for n in robots],
             [partial(solve_body, case, body, n, caps=caps) for n in robots] if caps else []]
    solved = iter(forked_map([t for kind in kinds for t in kind]))
    runs, organ, capped = ([next(solved) for _ in kind] for kind in kinds)
    searches = forked_map([partial(_keep_all, case, body, segments, runs)] + [
        partial(_organ_keep, case, body, segments, b, [r for r in organ if r.active_in == b])
        for b in beds])
    keep, organ_keep = searches[0], searches[1:]
    return BodyResult(body, runs, organ, capped, keep, organ_keep,
                      time.perf_counter() - t0)


def print_body(case, result: BodyResult) -> None:
    """The body paths' tables on stdout."""
    d = result.to_dict(case)["body"]
    none = d["no_robots"]
    ml = none["tissue_uptake"] * 60 / ML_O2
    print(f"  body paths: {len(d['beds'])} beds, {len(result.body.paths)} paths, robots' mean "
          f"circuit {d['robot_period']:.1f} s; without robots the tissue takes {ml:.0f} ml "
          f"O2/min, mixed-venous saturation {none['saturation_mixed_venous']:.3f} "
          f"({result.seconds:.1f} s)")
    thr = case.body.threshold * 1e12
    print(f"  {'robots':>8}  {'mean':>7}  {'5 %':>7}  {'median':>7}  {'< ' + f'{thr:g} pW':>9}"
          f"  {'SvO2':>5}  lowest path mean")
    for row, r in zip(d["population"], result.runs[1:]):
        low = min(r.paths, key=lambda p: p.energy / p.time)
        pc = row["power_percentiles"]
        print(f"  {row['robots']:8.0e}  {row['mean_power'] * 1e12:5.0f}pW  {pc['p5'] * 1e12:5.0f}pW"
              f"  {pc['p50'] * 1e12:5.0f}pW  {100 * row['fraction_below_threshold']:8.1f}%  "
              f"{row['saturation_mixed_venous']:5.3f}  {low.name} "
              f"{low.energy / low.time * 1e12:.0f} pW")
    k = d["keep_threshold"]
    n = "none" if k["robots"] is None else f"{k['robots']:.3g}"
    print(f"  every path keeps a mean {thr:g} pW up to {n} robots (the single loop's mean: "
          f"up to {_n(k['robots_single_loop'])})")
    for o in d["organ_keep_threshold"]:
        a, b = o["robots_paths"], o["robots_single_loop"]
        times = f", {a / k['robots']:.1f} x as many" if a and k["robots"] else ""
        print(f"  robots using power only in the {o['bed']} ({100 * o['time_share']:.1f} % of "
              f"their time): a mean {thr:g} pW there up to {_n(a)} robots{times} (the single "
              f"loop's picture of them: {_n(b)})")
    if result.capped:
        _print_capped(case, result)


def _print_capped(case, result) -> None:
    caps = ", ".join(f"{b} {w * 1e12:g} pW" for b, w in case.body.caps)
    for r, free in zip(result.capped, result.runs[1:]):
        p, p0 = population(r, case.body.threshold), population(free, case.body.threshold)
        low = min(r.paths, key=lambda q: q.energy / q.time)
        print(f"  {r.robots:8.0e} capped ({caps}): mean {p['mean_power'] * 1e12:.0f} pW "
              f"(uncapped {p0['mean_power'] * 1e12:.0f}), lowest path {low.name} "
              f"{low.energy / low.time * 1e12:.0f} pW, below threshold "
              f"{100 * p['fraction_below_threshold']:.1f} % "
              f"({100 * p0['fraction_below_threshold']:.1f} %)")


def _n(v):
    return "none" if v is None else f"{v:.3g}"
