"""The circulation loop's oxygen: one ODE in the time seen by a robot, segment by segment.

Red cells are in equilibrium with the plasma (Hill), so the oxygen a unit volume of blood
*carries past a cross-section* per unit volume of blood flow is

    G(c) = (1 - h_full) c + h_full C_max S(c / C_half),     S(x) = x^n / (1 + x^n),

with h_full (not the tube hematocrit h) because the plasma and cell volume flows are
(1 - h_full) Q and h_full Q everywhere (see :mod:`.circuit`).  Along the aggregated vessel,
with Q = V_blood / T and s the blood time (ds = dx / v),

    dG/ds = -n_r(s) 4 pi D a c - beta q_t(c) [in the body capillary],
    q_t(c) = (P_max / (e/6)) c / (c_t + c),   beta = (r_t / r_c)^2 - 1  (Krogh cylinder),

where n_r is the number of robots per unit vessel volume.  Circulating robots move with the
cells (speed v_c = rho v, :mod:`.circuit`): the robot flux N / T_r through every
cross-section is the same (T_r: a robot's loop period), so n_r = N / (T_r Q rho) and, in the
robot's own time tau (d tau = ds / rho),

    dG/dtau = -(N / (T_r Q)) 4 pi D a c - rho beta q_t(c).

``transit = "blood"`` sets rho = 1 (robots and clock move with the mean blood: every segment
takes L / v, the paper's transit times); ``"cell"`` keeps rho = h_full / h.  Robots anchored in
the body capillaries (``placement = "capillaries"``) are n_r = nu / capillary_fraction there
(nu = N / V_blood; the paper's "20 times denser") and absent elsewhere; that scenario is
integrated in blood time through the capillary.

The state is the plasma concentration c (what robots and tissue see), carried as its
logarithm u = ln(c / c_lung): with dc/dtau = (dG/dtau) / G'(c) (G' >= 1 - h_full > 0) and
both sinks proportional to c,

    du/dtau = -[N / (T_r Q) 4 pi D a + rho beta q_max / (c_t + c)] / G'(c),

a bounded right-hand side whatever the robot number.  So c = c_lung e^u > 0 by construction
(a depleted stretch is c decaying exponentially, reaching 0 only by underflow; no sample is
ever negative), and the equation is not stiff: in c, an explicit method's step is bounded by
1 / k and the run time grew with the robot number; in u, the step is set by how fast G'
changes, and a thousand times more robots cost no more steps.  Integrated with u are the
per-robot uptake
E = int 4 pi D a c dtau, the tissue uptake per unit blood flow U = int rho beta q_t dtau and
the capillary's int c / (c_t + c) dtau (the tissue's power relative to unlimited oxygen).
Each run of consecutive segments with one right-hand side (the same clock ratio, tissue and,
for a limit, part: the small vessels' orders in blood time) is one call of scipy's DOP853
(8th-order Runge-Kutta, dense output) from the previous call's end, so the right-hand side is
smooth inside every call (the calls' boundaries are where it jumps); each segment is sampled
from the call's dense output.  The balance

    Q [G(c_lung) - G(c_end)] = robot uptake rate + tissue uptake rate

holds to the integration tolerance; it is checked on every solve.  Robot power
P = f (e / 6) 4 pi D a c.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from ..errors import ConvergenceError
from ..oxygen.blood import RedCells

SAMPLE_DT = 0.02  # s: output sampling inside a segment (figures and loop.csv) ...
MIN_SAMPLES = 101  # ... and at least this many samples per segment
# a stretch of the body paths (start given): every 0.1 s, at least 11 per segment (its ends
# among them, where a path's c is lowest; energies come from the integrals, not the samples)
STRETCH_DT, STRETCH_SAMPLES = 0.1, 11


@dataclass(frozen=True)
class Scenario:
    label: str
    robots: float  # robots in the body (active ones: a duty cycle's are set by the caller)
    placement: str = "circulating"  # circulating | capillaries
    limit: object = None  # a :class:`~fvsolver.loop.limits.Limit`, None: unlimited


@dataclass(frozen=True)
class Trajectory:
    """One scenario's solution.  ``t`` [s] is the robot's time since leaving the lung
    (circulating) or the blood's time since entering the capillary (capillaries); ``c``
    plasma concentration, ``saturation``, ``power`` per robot [W],
    ``segment`` the index of the segment each sample lies in."""

    scenario: Scenario
    t: np.ndarray
    c: np.ndarray
    saturation: np.ndarray
    power: np.ndarray
    segment: np.ndarray
    average_power: float | None  # W, over the robot's time with robots present
    minimum_power: float | None  # W
    dissipation: float  # W: (e/6) x (robot_uptake + the lung's robots' uptake)
    robot_uptake: float  # molecules/s, all robots
    tissue_uptake: float  # molecules/s
    tissue_relative_power: float  # time-average of P_t / P_max over the capillary
    lost: float  # molecules/s: Q [G(c_lung) - G(c_end)]
    balance_relative_error: float
    capillary_span: tuple  # (t0, t1) of the body capillary on the t axis
    robots_held: float = 0.0  # robots in the integrated blood at any time
    robots_in_lung: float = 0.0  # robots in a lung capillary at any time (circulating)
    available: np.ndarray | None = None  # W: a robot's power using all oxygen reaching it
    names: tuple = ()  # the integrated segments' names (``segment`` indexes them)

    def at(self, t: float) -> float:
        """Plasma concentration at time ``t`` (linear between samples)."""
        return float(np.interp(t, self.t, self.c))


def blood_content(case) -> RedCells:
    ox = case.oxygen
    return RedCells(ox.hematocrit_systemic, ox.c_max, ox.c_half, ox.hill_n)


def _clock_ratio(case, seg, placement: str) -> float:
    if placement == "capillaries" or case.loop.transit == "blood":
        return 1.0
    return seg.cell_speed_ratio(case.oxygen.hematocrit_systemic)


def solve_scenario(case, segments, scenario: Scenario, *, subdivide: int = 1,
                   start: tuple | None = None) -> Trajectory:
    """Integrate the loop (module docstring) for one scenario.  ``subdivide`` splits every
    segment into that many integration calls (the answer must not depend on it).
    ``start`` = (c0, density): integrate ``segments`` alone, a stretch of a circuit, from
    plasma c0 with ``density`` circulating robots per unit blood volume flowing (the body
    paths of :mod:`.body`); rates are then per unit of the loop's flow Q through it."""
    lp, ox, tissue = case.loop, case.oxygen, case.tissue
    blood = blood_content(case)
    Q = lp.blood_volume / lp.period
    k1 = 4 * math.pi * ox.diffusivity * lp.robot_radius  # one robot's uptake per unit c
    q_max = tissue.power_max / (ox.energy_per_glucose / 6)
    c_t = tissue.c_half
    beta = (tissue.radius / (lp.capillary_diameter / 2)) ** 2 - 1
    on_capillaries = scenario.placement == "capillaries"
    cap = next((s for s in segments if s.capillary), None)
    if start is not None:  # a stretch: its start and robots given
        run, (c_first, density), period, in_lung = list(segments), start, 0.0, 0.0
    elif on_capillaries:  # robots per unit capillary volume, nu / capillary_fraction
        run, density = [cap], scenario.robots / (lp.capillary_fraction * lp.blood_volume)
        period, in_lung = cap.blood_time, 0.0
    else:  # robots cross every section at N / T_r: N / (T_r Q) per unit blood volume flowing
        run = list(segments)
        # a robot's loop period: the modelled segments plus the lung capillary
        period = sum(s.blood_time / _clock_ratio(case, s, "circulating") for s in segments)
        lung = lp.lung_capillary_time / _clock_ratio(case, cap, "circulating")
        period += lung
        density = scenario.robots / (period * Q)
        in_lung = scenario.robots * lung / period  # robots in a lung capillary at any time
    c0 = lp.c_lung if start is None else c_first
    per_molecule = ox.efficiency * ox.energy_per_glucose / 6
    limit = scenario.limit

    def robot_q(part, tau, c):  # one robot's uptake [molecules/s]
        return k1 * c if limit is None else limit.uptake(k1, per_molecule, part, tau, c)
    scale_e = k1 * lp.c_lung * lp.period  # (scales of the integrated uptakes)
    scale_u = float(blood.F(lp.c_lung))
    y = np.array([0.0, 0.0, 0.0, 0.0])  # ln(c / c_lung), E / scale_e, U / scale_u, int P_t/P_max
    ts, cs, segs = [], [], []
    t = 0.0
    span = (0.0, 0.0)
    dt, fewest = (SAMPLE_DT, MIN_SAMPLES) if start is None else (STRETCH_DT, STRETCH_SAMPLES)

    def key(seg):  # segments with one right-hand side (integrated in one call)
        rho = _clock_ratio(case, seg, scenario.placement)
        w = rho * beta * q_max * seg.tissue_scale if seg.capillary else 0.0
        return rho, w, seg.part if limit is not None else None

    i = 0
    while i < len(run):
        first = key(run[i])
        rho, w, _ = first
        k = i + 1  # a group: the following segments with the same right-hand side
        while subdivide == 1 and k < len(run) and key(run[k]) == first:
            k += 1

        def rhs(tau, v, w=w, part=run[i].part):
            c = c0 * math.exp(v[0])
            q = robot_q(part, tau, c)
            # (robots + tissue) uptake per unit c: bounded as c -> 0 (q <= k1 c)
            robots = density * (k1 if limit is None else q / c if c > 0 else
                                limit.uptake_fraction * k1)
            tissue_c = w / (c_t + c) if w else 0.0
            return [-(robots + tissue_c) / float(blood.dF(c)), q / scale_e,
                    tissue_c * c / scale_u, c / (c_t + c) if w else 0.0]

        bounds = t + np.concatenate([[0.0], np.cumsum([s.blood_time / rho
                                                       for s in run[i:k]])])
        if any(s.capillary for s in run[i:k]):
            j = next(j for j in range(i, k) if run[j].capillary)
            span = (bounds[j - i], bounds[j - i + 1])
        end = bounds[-1]
        edges = np.unique(np.concatenate(  # (a group has one segment unless subdivide is 1)
            [np.linspace(bounds[0], bounds[-1], subdivide + 1) if k - i == 1 else
             [bounds[0], bounds[-1]]]
            + [[x for x in (limit.switch_times if limit else ()) if t < x < end]]))
        for a, b in zip(edges[:-1], edges[1:]):
            sol = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=lp.rtol,
                            atol=lp.rtol * 1e-3, dense_output=True)
            if not sol.success:
                raise ConvergenceError(f"loop ODE (DOP853) in {run[i].name} "
                                       f"({scenario.label}: {sol.message})", sol.nfev,
                                       float("nan"), lp.rtol)
            for j in range(i, k):  # each segment's samples in this call
                lo, hi = max(a, bounds[j - i]), min(b, bounds[j - i + 1])
                if hi <= lo:
                    continue
                m = max(fewest // subdivide + 1, math.ceil((hi - lo) / dt) + 1)
                tt = np.linspace(lo, hi, m)
                ts.append(tt)
                cs.append(c0 * np.exp(sol.sol(tt)[0]))
                segs.append(np.full(m, j))
            y = sol.y[:, -1]
        t = end
        i = k
    t_all, c_all, seg_all = np.concatenate(ts), np.concatenate(cs), np.concatenate(segs)
    c_end = c0 * math.exp(y[0])
    E, U = y[1] * scale_e, y[2] * scale_u
    available = per_molecule * k1 * c_all  # a robot using all that reaches it
    parts = [run[j].part for j in seg_all]
    power = available if limit is None else per_molecule * np.array(
        [robot_q(p, tau, c) for p, tau, c in zip(parts, t_all, c_all)])
    # all robots' uptake rate: (robots per blood volume flowing) x Q x one robot's uptake
    # over its time in what was integrated (the loop, or the capillary it is anchored in)
    robot_rate = density * Q * E
    tissue_rate = Q * U
    # the robots the integrated blood holds at any time (all but those in the lung, or, in
    # capillaries, those at that density in the blood a capillary transit holds), and the
    # heat: every robot's full reaction energy on what it takes, (e/6) x (the loop's robot
    # uptake + the robots in the lung capillary at c_lung, oxygen the lung replaces)
    held = density * Q * t
    heat = ox.energy_per_glucose / 6 * (robot_rate + in_lung * robot_q(run[0].part, 0.0, c0))
    lost = Q * float(blood.F(c0) - blood.F(c_end))
    # relative to what the blood lost; a stretch (start given) relative to the oxygen the
    # lung sends out, Q G(c_lung): one that starts nearly depleted loses almost nothing, and
    # the integration's absolute tolerance is set on that scale
    scale = lost if start is None else Q * scale_u
    err = abs(lost - robot_rate - tissue_rate) / max(scale, 1e-300)
    if lost > 0 and err > max(1e-8, 1e3 * lp.rtol):
        raise ConvergenceError(f"loop oxygen balance in {scenario.label} (tighten loop.rtol)",
                               0, err, max(1e-8, 1e3 * lp.rtol))
    if scenario.robots > 0:
        avg = per_molecule * E / t  # t: the time integrated, every part of it with robots
        minimum = float(np.min(power))
    else:
        avg = minimum = None
    tissue_rel = float(y[3] / (span[1] - span[0])) if span[1] > span[0] else 0.0
    return Trajectory(scenario, t_all, c_all, blood.saturation(c_all), power, seg_all,
                      avg, minimum, heat, robot_rate, tissue_rate, tissue_rel, lost, err, span,
                      held, in_lung, available, tuple(s.name for s in run))

