"""Flow and hematocrit in a network: Poiseuille segments, the rheology of :mod:`.rheology`.

**Flow.**  Segment s carries q_s = G_s (p_start - p_end), G_s = pi D^4 / (128 mu_s L) (mu_s its
apparent viscosity).  Mass conservation at every free node i,

    sum_s A_si q_s = b_i    (A the signed incidence; b_i the inflow of a flow-condition node),

is the graph Laplacian A^T diag(G) A p = b with the pressure-condition nodes eliminated: an
SPD system, factorised once (SuperLU in symmetric mode: a minimum-degree ordering of
L + L^T applied to rows and columns alike, no pivoting, which an SPD matrix does not need;
a quarter of the factorisation time and a fifth of the solve time of partial pivoting on
a cortical network's 4099 free nodes) and then, as the iteration changes G a little,
solved by conjugate gradients preconditioned with that factorisation
(:meth:`PressureSystem.solve`); checked by the node residual.

**Hematocrit.**  Pressure falls along every flowing segment, so the flow has no directed
cycle and the nodes taken by decreasing pressure are in flow order.  The nodes are grouped
in *levels* (a node's level exceeds every upstream node's) and each level is done at once:
the inflow segments' red-cell flux sum |q| HD and flow sum |q| give the mixed hematocrit;
one outflow takes it, several share it by the bifurcation law (:mod:`.rheology`).  An
inflow boundary gives its segment the boundary's HD.  Segments with |q| <= 1e-12 max |q|
carry nothing (dead ends): their HD is NaN and they are left out of the oxygen.

**Iteration.**  The viscosities depend on HD and the split of cells on the flows: the
hematocrits are the fixed point of HD -> H(q(HD)), f(HD) = H(q(HD)) - HD = 0, iterated
until max |f| <= hd_tol and max |dq| <= q_tol max |q|, with Anderson acceleration
(:class:`Anderson`, depth 8) of the relaxed step HD + w f.  Phase separation can make the
plain iteration oscillate (NetFlow's readme warns its own can fail to converge): whenever
max |f| grows past twice the best so far, or fails to shrink three times running, the
history is dropped and w halves (down to w_min).  Iterates stay in [0, 0.99].  A run that
ends the iteration budget without meeting both tolerances raises :class:`ConvergenceError`
naming the worst segments (exit 3).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.sparse.linalg import splu

from ..errors import CaseError, ConvergenceError
from .anderson import Anderson
from .graph import FLOW, PRESSURE, Network
from .rheology import Rheology

log = logging.getLogger(__name__)
NO_FLOW = 1e-12  # |q| / max |q| at or below which a segment carries nothing
HD_MAX = 0.99  # iterates are kept in [0, HD_MAX]
PCG_RTOL = 1e-15  # pressure solves after the first: relative residual (a direct solve's)
PCG_MAX = 25  # iterations before the system is factorised afresh


@dataclass(frozen=True)
class FlowSettings:
    phase_separation: bool = True
    hematocrit: object = "computed"  # "computed" or a constant discharge hematocrit
    hd_tol: float = 1e-9
    q_tol: float = 1e-9
    max_iterations: int = 500
    relax_min: float = 1e-3
    anderson: int = 8  # history depth of the Anderson acceleration (0: relaxation only)


@dataclass
class FlowSolution:
    pressure: np.ndarray  # (n,) Pa
    q: np.ndarray  # (m,) m^3/s, signed start -> end
    hd: np.ndarray  # (m,) discharge hematocrit (NaN: no flow)
    ht: np.ndarray  # (m,) tube hematocrit
    viscosity: np.ndarray  # (m,) Pa s
    flowing: np.ndarray  # (m,) bool
    iterations: int
    hd_residual: float
    q_residual: float
    node_residual: float  # max |A^T q - b| / max |q|
    levels: int

    def velocity(self, net: Network) -> np.ndarray:
        return np.abs(self.q) / (np.pi * net.diameter ** 2 / 4)

    def wall_shear(self, net: Network) -> np.ndarray:
        dp = np.abs(self.pressure[net.start] - self.pressure[net.end])
        return net.diameter * dp / (4 * net.length)


def conductance(net: Network, mu: np.ndarray) -> np.ndarray:
    return np.pi * net.diameter ** 4 / (128 * mu * net.length)


class PressureSystem:
    """The reduced Laplacian of one network: pressures from conductances."""

    def __init__(self, net: Network):
        self.net = net
        self.A = net.incidence().tocsc()
        fixed = np.zeros(net.n_nodes, bool)
        fixed[net.bc_node[net.bc_kind == PRESSURE]] = True
        self.fixed, self.free = np.flatnonzero(fixed), np.flatnonzero(~fixed)
        self.p_fixed = net.bc_value[net.bc_kind == PRESSURE]
        order = np.argsort(net.bc_node[net.bc_kind == PRESSURE])
        self.p_fixed = self.p_fixed[order]
        self.A_free = self.A[:, self.free].tocsr()
        self.A_fixed = self.A[:, self.fixed].tocsr()
        self.b = np.zeros(net.n_nodes)
        flow = net.bc_kind == FLOW
        np.add.at(self.b, net.bc_node[flow], net.bc_value[flow])
        self.lu, self.x = None, None

    def solve(self, G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pressures and flows for conductances G.  The first system is factorised (SuperLU);
        later ones, whose G differ by the iteration's small changes, are solved by
        conjugate gradients preconditioned with that factorisation (a few iterations to
        PCG_RTOL), refactorised when that takes more than PCG_MAX."""
        AtG = self.A_free.T.multiply(G).tocsr()  # A_f^T diag(G)
        rhs = self.b[self.free] - AtG @ (self.A_fixed @ self.p_fixed)
        L = (AtG @ self.A_free).tocsc()
        p = np.zeros(self.net.n_nodes)
        p[self.fixed] = self.p_fixed
        x = self._pcg(L, rhs) if self.lu is not None else None
        if x is None:
            self.lu = splu(L, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                           options={"SymmetricMode": True})
            x = self.lu.solve(rhs)
        self.x = x
        p[self.free] = x
        return p, G * (self.A @ p)

    def _pcg(self, L, rhs):
        """Preconditioned CG from the last solution; None past PCG_MAX iterations."""
        x = self.x.copy()
        r = rhs - L @ x
        stop = PCG_RTOL * np.linalg.norm(rhs)
        d = z = self.lu.solve(r)
        rz = r @ z
        for _ in range(PCG_MAX):
            if np.linalg.norm(r) <= stop:
                return x
            Ld = L @ d
            alpha = rz / (d @ Ld)
            x += alpha * d
            r -= alpha * Ld
            z = self.lu.solve(r)
            rz, rz_old = r @ z, rz
            d = z + (rz / rz_old) * d
        return x if np.linalg.norm(r) <= stop else None

    def node_residual(self, q: np.ndarray) -> float:
        r = self.A.T @ q  # net outflow along segments at each node
        r[self.free] -= self.b[self.free]
        r[self.fixed] = 0.0
        return float(np.max(np.abs(r)) / max(np.max(np.abs(q)), 1e-300))


class FlowOrder:
    """Segments by flow direction (module docstring).  Chains of segments through nodes with
    one inflow and one outflow carry one flow and one hematocrit: each chain is one *edge*
    (``head`` its first segment, ``tail`` its last), and the edges are grouped by the level
    of their upstream / downstream node."""

    def __init__(self, net: Network, q: np.ndarray, chains: bool = True):
        n = net.n_nodes
        self.flowing = np.abs(q) > NO_FLOW * np.max(np.abs(q))
        fl = np.flatnonzero(self.flowing)
        fwd = q[fl] > 0
        up = np.where(fwd, net.start[fl], net.end[fl])
        down = np.where(fwd, net.end[fl], net.start[fl])
        self.segs = fl
        through = (np.bincount(down, minlength=n) == 1) & (np.bincount(up, minlength=n) == 1)
        through &= chains
        in_at = np.full(n, -1, np.int64)
        in_at[down] = np.arange(fl.size)
        par = np.where(through[up], in_at[up], np.arange(fl.size))
        while True:  # pointer jumping to each chain's first segment
            nxt = par[par]
            if np.array_equal(nxt, par):
                break
            par = nxt
        self.root = par  # per flowing segment: its chain's head (index into fl)
        heads = np.flatnonzero(par == np.arange(fl.size))
        tail_of = np.empty(fl.size, np.int64)
        tails = np.flatnonzero(~through[down])
        tail_of[par[tails]] = tails
        self.head, self.tail = fl[heads], fl[tail_of[heads]]
        self.up, self.down = up[heads], down[tail_of[heads]]
        level = np.full(n, -1, np.int64)
        indeg = np.bincount(self.down, minlength=n)
        outdeg = np.bincount(self.up, minlength=n)
        out_ptr = np.concatenate([[0], np.cumsum(outdeg)])
        by_up = np.argsort(self.up, kind="stable")
        frontier = np.flatnonzero((indeg == 0) & (outdeg > 0))
        k = 0
        while frontier.size:
            level[frontier] = k
            counts = out_ptr[frontier + 1] - out_ptr[frontier]
            idx = np.repeat(out_ptr[frontier], counts) + _ranges(counts)
            nodes = self.down[by_up[idx]]
            np.subtract.at(indeg, nodes, 1)
            frontier = np.unique(nodes[indeg[nodes] == 0])
            k += 1
        if (level[self.down] < 0).any():  # cannot happen with pressure-driven flow
            raise ConvergenceError("network flow order (a directed cycle of flows)", 0,
                                   float("nan"), 0.0)
        self.levels = k
        self.node_level = level
        # inflow edges (by downstream node) and outflow edges (by upstream node, in
        # segment-list order), each sorted by their node's level
        self.in_order = np.lexsort((self.down, level[self.down]))
        self.out_order = np.lexsort((self.head, self.up, level[self.up]))
        self.in_bounds = np.searchsorted(level[self.down][self.in_order], np.arange(k + 1))
        self.out_bounds = np.searchsorted(level[self.up][self.out_order], np.arange(k + 1))

    def by_level(self):
        """(outflow edges, inflow edges) of each level that has outflows, in flow order."""
        for k in range(self.levels):
            o = self.out_order[self.out_bounds[k]:self.out_bounds[k + 1]]
            if o.size:
                yield o, self.in_order[self.in_bounds[k]:self.in_bounds[k + 1]]

    def inflow_positions(self, nodes: np.ndarray, i: np.ndarray):
        """For inflow edges ``i``: the index of their node in the sorted ``nodes`` and which
        of them end at one of those nodes."""
        pos = np.searchsorted(nodes, self.down[i])
        hit = (pos < len(nodes)) & (nodes[np.minimum(pos, len(nodes) - 1)] == self.down[i])
        return pos[hit], hit


def _ranges(counts: np.ndarray) -> np.ndarray:
    """0..c-1 for each c in counts, concatenated."""
    total = int(counts.sum())
    starts = np.repeat(np.cumsum(counts) - counts, counts)
    return np.arange(total) - starts


def _groups(keys: np.ndarray):
    """(first index of each run, run lengths) of a sorted key array."""
    if keys.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    first = np.flatnonzero(np.concatenate([[True], keys[1:] != keys[:-1]]))
    return first, np.diff(np.concatenate([first, [keys.size]]))


@dataclass
class _Level:
    """What one level's hematocrit step needs that does not change while the flow's
    directions hold (:func:`level_plan`)."""

    n: int  # nodes with outflows at this level
    pos: np.ndarray  # per inflow edge: its node's index among them
    in_tail: np.ndarray  # the inflow edges' last segments (their flow and diameter)
    in_head: np.ndarray  # and first segments (their hematocrit)
    src_seg: np.ndarray  # outflows of inflow boundaries ...
    src_hd: np.ndarray  # ... and the boundary's HD
    one_seg: np.ndarray  # single outflows of mixing nodes ...
    one_node: np.ndarray  # ... and their node
    steps: list  # per bifurcation step: (act nodes, seg1, seg2, last, 1 / D_F, asymmetry)
    multi_seg: np.ndarray  # outflows of dividing nodes (for "no phase separation") ...
    multi_node: np.ndarray


def level_plan(net: Network, order: FlowOrder, bc_hd_of_node: np.ndarray,
               rheo: Rheology) -> list:
    d_um = net.diameter * 1e6
    head, tail, up = order.head, order.tail, order.up
    plan = []
    for o, i in order.by_level():
        out_nodes = up[o]
        first, count = _groups(out_nodes)
        nodes = out_nodes[first]
        pos, hit = order.inflow_positions(nodes, i)
        in_tail, in_head = tail[i[hit]], head[i[hit]]
        d_parent = np.zeros(len(nodes))  # D_F: the widest inflow, then each step's rest
        np.maximum.at(d_parent, pos, d_um[in_tail])
        source = np.bincount(pos, minlength=len(nodes)) == 0  # an inflow boundary
        node_of = np.repeat(np.arange(len(nodes)), count)
        out_seg = head[o]
        s = source[node_of]
        one = ~s & (count[node_of] == 1)
        multi = ~source & (count > 1)
        steps = []
        if multi.any():
            for step in range(int(count[multi].max()) - 1):
                act = np.flatnonzero(multi & (count > step + 1))
                s1, s2 = out_seg[first[act] + step], out_seg[first[act] + step + 1]
                steps.append((act, s1, s2, count[act] == step + 2,
                              *rheo.bifurcation_geometry(d_parent[act], d_um[s1], d_um[s2])))
                d_parent[act] = d_um[s2]
        m = multi[node_of]
        plan.append(_Level(len(nodes), pos, in_tail, in_head, out_seg[s],
                           bc_hd_of_node[nodes[node_of[s]]], out_seg[one], node_of[one],
                           steps, out_seg[m], node_of[m]))
    return plan


def hematocrit(net: Network, order: FlowOrder, q: np.ndarray, rheo: Rheology,
               separation: bool, plan: list) -> np.ndarray:
    """Discharge hematocrit of every flowing segment from the flows (module docstring),
    level by level of ``plan`` (:func:`level_plan`)."""
    hd = np.full(net.n_segments, np.nan)
    aq = np.abs(q)
    for lv in plan:
        hd[lv.src_seg] = lv.src_hd
        if lv.pos.size == 0:
            continue
        w = aq[lv.in_tail]
        flowsum = np.bincount(lv.pos, w, lv.n)
        hq = np.bincount(lv.pos, w * hd[lv.in_head], lv.n)
        mean = hq / np.where(flowsum > 0, flowsum, 1)
        hd[lv.one_seg] = mean[lv.one_node]
        if not separation:
            hd[lv.multi_seg] = mean[lv.multi_node]
            continue
        for act, s1, s2, last, inv_d, asym in lv.steps:  # flowsum, hq: what is left
            f_act, h_act = flowsum[act], hq[act]
            fqe = rheo.cell_fraction_at(aq[s1] / f_act, h_act / f_act, inv_d, asym)
            hd[s1] = fqe * h_act / aq[s1]
            hd[s2[last]] = ((1 - fqe) * h_act / aq[s2])[last]
            flowsum[act] = f_act - aq[s1]
            hq[act] = h_act * (1 - fqe)
    hd[order.segs] = hd[order.segs[order.root]]  # along each chain
    return hd


def solve_flow(net: Network, rheo: Rheology, settings: FlowSettings) -> FlowSolution:
    """Pressures, flows and hematocrits (module docstring)."""
    d_um = net.diameter * 1e6
    small = rheo.smallest_diameter()
    if (d_um <= small).any():
        i = int(np.argmin(d_um))
        raise CaseError("rheology.viscosity", f"{net.segment(i)} is {d_um[i]:.3g} um wide: "
                        f"the in-vivo law needs more than twice the surface layer "
                        f"({small:.3g} um at this cell volume)")
    system = PressureSystem(net)
    bc_hd = np.full(net.n_nodes, np.nan)
    bc_hd[net.bc_node] = net.bc_hd
    inflow = net.bc_kind == FLOW
    weights = np.where(inflow & (net.bc_value > 0), net.bc_value, 0.0)
    start_hd = (float(np.sum(weights * net.bc_hd) / weights.sum()) if weights.sum() > 0
                else float(np.mean(net.bc_hd)))
    constant = not isinstance(settings.hematocrit, str)
    hd = np.full(net.n_segments, float(settings.hematocrit) if constant else start_hd)
    accel = Anderson(settings.anderson)
    w, q_prev, dq, best, prev, stalls = 1.0, None, np.inf, np.inf, np.inf, 0
    order, last_pattern = None, b""
    viscosity = rheo.viscosity_at(d_um)
    for it in range(1, settings.max_iterations + 1):
        mu = viscosity(np.nan_to_num(hd, nan=start_hd))
        p, q = system.solve(conductance(net, mu))
        if q_prev is not None:
            dq = float(np.max(np.abs(q - q_prev)) / np.max(np.abs(q)))
        q_prev = q
        pattern = np.sign(q).astype(np.int8).tobytes()
        if order is None or pattern != last_pattern:  # the flow's directions changed
            order, last_pattern = FlowOrder(net, q), pattern
            plan = None if constant else level_plan(net, order, bc_hd, rheo)
        if constant:  # HD fixed: one solve is the solution
            dhd = dq = 0.0
            break
        target = hematocrit(net, order, q, rheo, settings.phase_separation, plan)
        f = np.nan_to_num(target - hd, nan=0.0)
        change = np.abs(f)
        dhd = float(change.max())
        log.debug("iteration %d: HD change %.3e flow change %.3e w %.3g", it, dhd, dq, w)
        if dhd <= settings.hd_tol and dq <= settings.q_tol:
            hd = target
            break
        stalls = stalls + 1 if dhd >= prev else 0
        if dhd > 2 * best or stalls >= 3:  # astray or oscillating: restart, damped
            accel.reset()
            w, stalls = max(w / 2, settings.relax_min), 0
        best, prev = min(best, dhd), dhd
        hd = np.clip(accel.step(hd, f, w), 0.0, HD_MAX)
    else:
        worst = np.argsort(-change)[:3]
        names = ", ".join(str(net.seg_names[i]) for i in worst)
        raise ConvergenceError(f"network flow and hematocrit (HD change {dhd:.2e}, flow "
                               f"change {dq:.2e}, relaxation {w:.3g}; worst segments "
                               f"{names})", settings.max_iterations, max(dhd, dq),
                               settings.hd_tol)
    flowing = order.flowing
    hd = np.where(flowing, hd, np.nan)
    ht = np.where(flowing, rheo.tube_hematocrit(d_um, np.nan_to_num(hd)), np.nan)
    sol = FlowSolution(p, q, hd, ht, mu, flowing, it, dhd, dq, system.node_residual(q),
                       order.levels)
    log.info("network flow: %d iterations (HD and flow changes below %.0e), node residual "
             "%.1e, %d levels", it, max(settings.hd_tol, settings.q_tol), sol.node_residual,
             order.levels)
    return sol
