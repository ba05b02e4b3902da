"""Oxygen across a network: the loop's blood model along every segment, mixing at nodes.

Along a segment of blood flow Q, discharge hematocrit HD and length L, plasma and red cells
are in equilibrium (Hill), so the oxygen carried per unit volume of blood flow is the loop's

    G(c) = (1 - HD) c + HD C_max S(c / C_half)      (:class:`~fvsolver.oxygen.blood.RedCells`)

and, with x = xi L, the steady balance of a slice is

    Q dG(c)/dxi = -L (k c + t(c)),
    k = lambda 4 pi D a phi  (capped: min(k c, lambda P_cap / (f e / 6))),
    lambda = A nu HT / h_sys  (robots with the cells)  or  A nu (1 - HT) / (1 - h_sys)
             (with the plasma),  plus the anchored robots per length,
    t(c) = pi (r_t^2 - r_v^2) P_max / (e / 6) c / (c_t + c)   (Krogh cylinder, r_v = D / 2)
         or  rate c / (c_t + c)  (a given tissue uptake per length),

integrated with the robots' uptake E_r' = L k c, the tissue's E_t' = L t(c) and I' = c
(the segment's mean plasma c).  As in the loop the state is u = ln(c / c_in):

    du/dxi = -L (k + t(c) / c) / (Q G'(c)),     G' >= 1 - HD > 0,

a bounded right-hand side however strongly a segment depletes (in c or in G(c) an
explicit step is bounded by the depletion rate: stiff), and c = c_in e^u > 0 by
construction.  The step is classical RK4 on all the segments of one flow level at once:
n and 2n uniform steps, a segment accepted when Richardson's estimate (1/15 of their
difference) is at most ``rtol`` in u and, relative to the segment's oxygen flux, in the
uptakes.  Without a power cap, segments that 8 steps do not resolve are solved by
separation of variables (:mod:`.transit`: Newton on Gauss-Legendre quadrature, its balance
to ~1e-15, no step count growing with how strongly a segment depletes); with one (the sink
min(k c, cap) has a kink that quadrature would not resolve) they get twice the steps, up to
64, and beyond that (a sharp front) DOP853 with its own step control, alone.  So each
segment's balance Q (G(c_in) - G(c_out)) = E_r + E_t holds to about rtol, and the network's

    sum_in Q G(c_in) = sum_out Q G(c_out) + robots + tissue

to rtol times the segments on a path: checked on every run, 1e-10.

At a node all outflows share one plasma concentration c (plasma and cells mix and
re-equilibrate): sum_out Q_k G_k(c) = sum_in Q_j g_j, a monotone scalar equation per node
(safeguarded Newton), so cells and plasma take their own oxygen into each branch by their
own fluxes.  An inflow boundary gives c = PO2 / H (Henry's law).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConvergenceError
from .graph import Network
from .hemodynamics import FlowOrder, FlowSolution

BALANCE_TOL = 1e-10
RK_START = 2  # steps per segment of the first pass (the check doubles them)
RK_QUICK = 8  # uncapped: uniform steps up to this, the rest by quadrature
RK_UNIFORM_MAX = 64  # beyond: that segment alone with DOP853's own step control
C_FLOOR = 1e-30  # x c_half: plasma c below this is taken as none (a depleted segment)
SAMPLES = 8  # c is kept at xi = 0, 1/8, ..., 1 of every segment
XI = np.linspace(0, 1, SAMPLES + 1)


@dataclass(frozen=True)
class OxygenModel:
    diffusivity: float
    robot_radius: float
    robots_per_volume: float  # nu, robots per m^3 of blood
    follow: str  # "cells" | "plasma"
    anchored_per_length: float  # robots per m of vessel
    uptake_fraction: float  # phi
    power_cap: float  # W per robot (inf: none)
    hematocrit_systemic: float
    c_max: float
    c_half: float
    hill_n: float
    henry: float  # Pa m^3
    energy: float  # e / 6 per O2 molecule, J
    efficiency: float
    tissue: str  # "none" | "krogh" | "rate"
    tissue_power: float  # P_max, W/m^3
    tissue_c_half: float
    tissue_radius: float  # r_t, m
    tissue_rate: float  # molecules/(m s) ("rate")
    rtol: float = 1e-12

    @property
    def k1(self) -> float:
        return 4 * math.pi * self.diffusivity * self.robot_radius


class Blood:
    """G(c) and G'(c) of many segments at once (hematocrit per segment)."""

    def __init__(self, hd, m: OxygenModel):
        self.h, self.cm, self.ch, self.n = hd, m.c_max, m.c_half, m.hill_n

    def G(self, c, h=None):
        h = self.h if h is None else h
        xn = (np.maximum(c, 0) / self.ch) ** self.n
        return (1 - h) * c + h * self.cm * xn / (1 + xn)

    def dG(self, c, h=None):
        h = self.h if h is None else h
        x = np.maximum(c, 0) / self.ch
        xn1 = x ** (self.n - 1)
        return (1 - h) + h * self.cm * self.n * xn1 / (self.ch * (1 + x * xn1) ** 2)


@dataclass
class OxygenSolution:
    c_node: np.ndarray  # (n,) plasma c at nodes (NaN where no flow)
    c_in: np.ndarray  # (m,) plasma c at each segment's upstream end
    c_out: np.ndarray
    c_mean: np.ndarray  # mean plasma c along the segment
    profile: np.ndarray  # (m, SAMPLES + 1) plasma c at xi = j / SAMPLES, upstream to down
    robot_uptake: np.ndarray  # (m,) molecules/s taken by the segment's robots
    tissue_uptake: np.ndarray
    robots_per_length: np.ndarray
    inflow: float  # molecules/s into the network
    outflow: float
    balance_relative_error: float
    steps: np.ndarray  # RK4 steps used per segment


def _robots_per_length(net, flow: FlowSolution, m: OxygenModel) -> np.ndarray:
    area = math.pi * net.diameter ** 2 / 4
    ht = np.nan_to_num(flow.ht)
    if m.follow == "cells":
        share = ht / m.hematocrit_systemic
    else:
        share = (1 - ht) / (1 - m.hematocrit_systemic)
    return area * m.robots_per_volume * share + m.anchored_per_length


def _tissue_per_c(c, seg, net, m: OxygenModel):
    """t(c) / c, the tissue's uptake per length over c (bounded as c -> 0)."""
    if m.tissue == "none":
        return np.zeros_like(c)
    if m.tissue == "rate":
        return m.tissue_rate / (m.tissue_c_half + c)
    r_v = net.diameter[seg] / 2
    ring = np.pi * np.maximum(m.tissue_radius ** 2 - r_v ** 2, 0.0)
    return ring * m.tissue_power / m.energy / (m.tissue_c_half + c)


class _Segments:
    """The right-hand side of some segments in u = ln(c / c_in) (module docstring), its
    per-segment constants computed once."""

    def __init__(self, seg, net, flow, lam, m: OxygenModel, c0):
        self.seg, self.net, self.m, self.c0 = seg, net, m, c0
        self.flow, self.lam_all = flow, lam
        Q, self.L = np.abs(flow.q[seg]), net.length[seg]
        self.h = np.nan_to_num(flow.hd[seg])
        self.blood = Blood(self.h, m)
        self.scale = Q * self.blood.G(c0)  # oxygen flux in: the uptakes' error scale
        self.robots = lam[seg] * m.k1 * m.uptake_fraction  # per c
        self.cap = (None if math.isinf(m.power_cap) else
                    lam[seg] * m.power_cap / (m.efficiency * m.energy))
        self.tissue = _tissue_per_c(np.zeros_like(c0), seg, net, m) * m.tissue_c_half
        self.a, self.Q = self.L / Q, Q
        self.hill = self.h * m.c_max * m.hill_n / m.c_half  # dG = (1 - h) + hill x^(n-1)/...
        self.out = np.empty((4, len(seg)))

    def take(self, idx) -> _Segments:
        return _Segments(self.seg[idx], self.net, self.flow, self.lam_all, self.m,
                         self.c0[idx])

    def rhs(self, y):
        m = self.m
        c = self.c0 * np.exp(y[0])
        x = c / m.c_half
        xn1 = x ** (m.hill_n - 1)
        dG = (1 - self.h) + self.hill * xn1 / (1 + x * xn1) ** 2
        per_c = self.robots
        if self.cap is not None:  # min(k c, cap) / c; k at c = 0
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                per_c = np.where(c > 0, np.minimum(per_c, self.cap / c), per_c)
        tissue = self.tissue / (m.tissue_c_half + c)  # t(c) / c
        out = self.out if len(y[0]) == len(self.c0) else np.empty_like(y)
        out[0] = -self.a * (per_c + tissue) / dG
        out[1] = self.L * per_c * c
        out[2] = self.L * tissue * c
        out[3] = c
        return out.copy()


def _rk4(segs: _Segments, n):
    """n RK4 steps over xi in [0, 1] from u = 0: the final state and u at every step."""
    h = 1.0 / n
    y = np.zeros((4, len(segs.seg)))
    us = [y[0]]
    for _ in range(n):
        k1 = segs.rhs(y)
        k2 = segs.rhs(y + 0.5 * h * k1)
        k3 = segs.rhs(y + 0.5 * h * k2)
        k4 = segs.rhs(y + h * k3)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        us.append(y[0])
    return y, np.stack(us, axis=1)


def _error(segs, y1, y2):
    """Richardson estimate of RK4's error (1/15 of the n / 2n difference), per segment,
    relative: u absolutely (relative in c), the uptakes to the oxygen flux, I to c_in."""
    d = np.abs(y2 - y1) / 15
    return np.maximum.reduce([d[0], d[1] / segs.scale, d[2] / segs.scale, d[3] / segs.c0])


def _adaptive(segs: _Segments, i: int, m: OxygenModel):
    """One segment that uniform steps could not resolve (a sharp depletion front): DOP853
    with its own step control, c at the SAMPLES + 1 points."""
    from scipy.integrate import solve_ivp

    one = segs.take(np.array([i]))
    sol = solve_ivp(lambda x, y: one.rhs(y[:, None])[:, 0], (0.0, 1.0), np.zeros(4),
                    method="DOP853", rtol=m.rtol, atol=m.rtol * np.array(
                        [1.0, one.scale[0], one.scale[0], one.c0[0]]),
                    t_eval=np.linspace(0, 1, SAMPLES + 1))
    if not sol.success:
        raise ConvergenceError(f"network oxygen in {segs.net.segment(segs.seg[i])} "
                               f"({sol.message})", 0, float("nan"), m.rtol)
    return sol.y[:, -1], sol.y[0], sol.nfev


def _integrate(segs: _Segments, m: OxygenModel, most: int = RK_UNIFORM_MAX, rest=None):
    """Every segment of a level to rtol (module docstring): state (u, E_r, E_t, I) at the
    outlet, u at SAMPLES + 1 points, steps used (or right-hand sides, for DOP853).  Uniform
    steps up to ``most``; the segments they do not resolve go to ``rest`` (all at once),
    by default DOP853 one by one."""
    k = len(segs.seg)
    out = np.zeros((4, k))
    prof = np.zeros((k, SAMPLES + 1))
    steps = np.zeros(k, np.int64)
    todo = np.arange(k)
    n = RK_START
    y1, _ = _rk4(segs, n)
    while todo.size and 2 * n <= most:
        sub = segs.take(todo) if todo.size < k else segs
        y2, u2 = _rk4(sub, 2 * n)
        err = _error(sub, y1, y2)
        if not np.isfinite(err).all():
            bad = sub.seg[np.flatnonzero(~np.isfinite(err))[0]]
            raise ConvergenceError(f"network oxygen in {segs.net.segment(bad)} (not "
                                   "finite)", 2 * n, float("nan"), m.rtol)
        ok = err <= m.rtol
        done = todo[ok]
        out[:, done] = y2[:, ok]
        if 2 * n >= SAMPLES:
            prof[done] = u2[ok][:, ::(2 * n) // SAMPLES]
        else:  # u is nearly linear where so few steps do: interpolated for the profile
            x = np.linspace(0, 1, 2 * n + 1)
            prof[done] = np.stack([np.interp(XI, x, row) for row in u2[ok]]) if ok.any() \
                else prof[done]
        steps[done] = 2 * n
        todo, y1, n = todo[~ok], y2[:, ~ok], 2 * n
    if todo.size and rest is not None:
        out[:, todo], prof[todo], steps[todo] = rest(segs.take(todo))
    else:
        for i in todo:
            out[:, i], prof[i], steps[i] = _adaptive(segs, i, m)
    return out, prof, steps


def _along(segs: _Segments, m: OxygenModel):
    """The segments of one level: RK4 with 4 and 8 steps where that meets rtol (most
    segments: cheap), the rest by quadrature (:mod:`.transit`: no step count growing with
    depletion) unless a power cap makes the sink kink (then RK4 to 64 steps and DOP853);
    segments without any sink keep their c."""
    if segs.cap is not None:
        return _integrate(segs, m)
    from .transit import integrate

    def rest(sub):
        return integrate(sub, C_FLOOR * m.c_half, SAMPLES)

    k = len(segs.seg)
    out, prof, steps = np.zeros((4, k)), np.zeros((k, SAMPLES + 1)), np.zeros(k, np.int64)
    out[3] = segs.c0
    sink = np.flatnonzero((segs.robots > 0) | (segs.tissue > 0))
    if sink.size:
        sub = segs.take(sink) if sink.size < k else segs
        out[:, sink], prof[sink], steps[sink] = _integrate(sub, m, RK_QUICK, rest)
    return out, prof, steps


def solve_oxygen(net: Network, flow: FlowSolution, m: OxygenModel) -> OxygenSolution:
    """Plasma oxygen in every flowing segment, in flow order (module docstring)."""
    order = FlowOrder(net, flow.q, chains=False)
    nseg = net.n_segments
    lam = _robots_per_length(net, flow, m)
    c_node = np.full(net.n_nodes, np.nan)
    c_in, c_out, c_mean = (np.full(nseg, np.nan) for _ in range(3))
    prof = np.full((nseg, SAMPLES + 1), np.nan)
    e_r, e_t = np.zeros(nseg), np.zeros(nseg)
    g_out = np.zeros(nseg)
    steps = np.zeros(nseg, np.int64)
    aq = np.abs(flow.q)
    hd = np.nan_to_num(flow.hd)
    bc_c = np.full(net.n_nodes, np.nan)
    bc_c[net.bc_node] = net.bc_po2 / m.henry
    head, up, down = order.head, order.up, order.down
    for o, i in order.by_level():
        seg = head[o]
        nodes, inv = np.unique(up[o], return_inverse=True)
        pos, hit = order.inflow_positions(nodes, i)
        si = head[i[hit]]
        total = np.bincount(pos, aq[si] * g_out[si], len(nodes))
        guess = np.bincount(pos, aq[si] * c_out[si], len(nodes))
        guess_w = np.bincount(pos, aq[si], len(nodes))
        source = guess_w == 0
        c = np.where(source, bc_c[nodes], 0.0)
        if (~source).any():
            c[~source] = _mix(total[~source], guess[~source] / guess_w[~source],
                              aq[seg], hd[seg], inv, np.flatnonzero(~source), m)
        if np.isnan(c).any():  # a node no flow reaches: cannot happen in a checked network
            raise ConvergenceError("network oxygen (a source node without a boundary "
                                   "condition)", 0, float("nan"), 0.0)
        c_node[nodes] = c
        live = c[inv] > C_FLOOR * m.c_half  # no oxygen in: none along the segment
        dry = seg[~live]
        c_in[dry] = c[inv][~live]
        c_out[dry] = c_mean[dry] = 0.0
        prof[dry] = 0.0
        seg = seg[live]
        if seg.size == 0:
            continue
        c0 = c[inv][live]
        segs = _Segments(seg, net, flow, lam, m, c0)
        y, u, st = _along(segs, m)
        c_in[seg], c_out[seg] = c0, c0 * np.exp(y[0])
        g_out[seg] = segs.blood.G(c_out[seg])
        e_r[seg], e_t[seg], c_mean[seg] = y[1], y[2], y[3]
        prof[seg], steps[seg] = c0[:, None] * np.exp(u), st
    first = np.isin(up, net.bc_node)  # segments fed by an inflow boundary
    last = np.isin(down, net.bc_node)  # segments draining into an outflow boundary
    s_in, s_out = head[first], head[last]
    inflow = float(np.sum(aq[s_in] * Blood(hd[s_in], m).G(c_in[s_in])))
    outflow = float(np.sum(aq[s_out] * g_out[s_out]))
    c_node[down[last]] = c_out[s_out]
    robots, tissue = float(e_r.sum()), float(e_t.sum())
    err = abs(inflow - outflow - robots - tissue) / max(inflow, 1e-300)
    if not err <= BALANCE_TOL:
        raise ConvergenceError("network oxygen balance (inflow = outflow + robots + "
                               "tissue)", 0, err, BALANCE_TOL)
    return OxygenSolution(c_node, c_in, c_out, c_mean, prof, e_r, e_t, lam, inflow,
                          outflow, err, steps)


def _mix(total, guess, q, hd, inv, which, m: OxygenModel):
    """c at the nodes ``which`` (indices into the level's nodes): sum_out Q G(c) = total."""
    blood = Blood(None, m)
    sel = np.isin(inv, which)
    pos = np.searchsorted(which, inv[sel])
    qs, hs = q[sel], hd[sel]
    lo = np.zeros(len(which))
    hi = total / np.maximum(np.bincount(pos, qs * (1 - hs), len(which)), 1e-300)
    c = np.clip(guess, lo, hi)
    for _ in range(100):
        r = np.bincount(pos, qs * blood.G(c[pos], hs), len(which)) - total
        d = np.bincount(pos, qs * blood.dG(c[pos], hs), len(which))
        hi = np.where(r > 0, c, hi)
        lo = np.where(r <= 0, c, lo)
        step = c - r / d
        c_new = np.where((step > lo) & (step < hi), step, 0.5 * (lo + hi))
        c_new = np.where(np.abs(r) <= 1e-15 * total, c, c_new)  # solved: stay
        if np.all(np.abs(c_new - c) <= 1e-14 * c_new):
            return c_new
        c = c_new
    raise ConvergenceError("network oxygen mixing at nodes", 100, float(np.max(np.abs(r) /
                           np.maximum(total, 1e-300))), 1e-15)
