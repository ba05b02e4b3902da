"""Oxygen stage: steady convection-diffusion with absorbing robots, red cells and sinks.

Per control volume i (:mod:`.mesh`), with q = F(c) the O2 carried per blood volume
(:mod:`.blood`; q = c for plasma only) and D_eff = (1 - h) D:

    R_i(c) = sum_faces J_f  +  k_i V c_i  -  b_i = 0,
    J_f    = convective part on q (scheme, :mod:`.schemes`) + D_eff g_f (c_i - c_nb)

with the boundary faces of :mod:`.mesh` (robot c = 0 at its true surface, inlet / box
Dirichlet at h/2 with the convective inflow F q(c_in), outlet outflow F q(c_i), walls zero
flux).  Summing R over all cells telescopes the interior fluxes away, so

    inflow - outflow - robot uptake - volumetric sink = -sum_i R_i

and the O2 balance closes to the solver residual; a solution whose relative balance error
exceeds ``BALANCE_TOL`` is refused (ConvergenceError).  The system is solved by Newton's method
with a backtracking line search on ||R||_2,

    J(c^k) dc = -R(c^k),   J = C diag(F'(c)) + L + K,   c^{k+1} = c^k + lambda dc,

(C the convection matrix on q, L diffusion, K the sink; the TVD correction is lagged, i.e.
deferred correction), stopping when ||R||_2 <= rtol ||b||_2.  Plasma-only problems are
linear: one Newton step, or a few deferred-correction steps with ``tvd_vanleer``.  Each
linear solve is GMRES preconditioned by a geometric Galerkin multigrid V-cycle on the voxel
hierarchy (:mod:`fvsolver.linalg.multigrid`), reused while the matrix does not change.

Inner accuracy.  Newton steps are solved inexactly with the forcing term
eta = min(0.1, ||R|| / ||b||) (Eisenstat-Walker type): tight enough to keep Newton's
quadratic convergence.  Deferred-correction steps converge only linearly (mean contraction
0.76-0.92 per step on the Y-vein), so solving each to eta = ``DEFERRED_FORCING`` = 0.1
perturbs a step by at most a tenth of its own size and leaves the outer rate nearly
unchanged; measured on the Y-vein (92k cells, tvd_vanalbada, red cells): full 78 -> 76
steps, 15.1 -> 8.8 s; wall_avoid 233 -> 254 steps, 43 -> 21 s; fraction 76 -> 70 steps,
14.1 -> 8.5 s; total uptake the same to 2e-12 (rtol 1e-10).  The stopping test is always
on the true residual R(c), never on an inner solver's estimate.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

from ..errors import ConvergenceError
from .blood import Plasma, RedCells, pries_hematocrit, sink_rate
from .mesh import OxygenMesh, build_mesh
from .schemes import DEFERRED, LIMITERS, SCHEMES, tvd_correction

log = logging.getLogger(__name__)

BALANCE_TOL = 1e-8  # |inflow - outflow - uptake| / inflow accepted after convergence
ANDERSON_DEPTH = 5  # deferred-correction history kept by the Anderson mixing
DEFERRED_FORCING = 0.1  # relative accuracy of each deferred-correction solve (see above)
C_LUNG = 7e22  # plasma O2 leaving the lung [molecules/m^3]: the scale of relative runs


@dataclass(frozen=True)
class OxygenField:
    """Steady O2 field.  ``c`` per control volume; ``concentration`` on the grid (0 off the
    fluid).  Uptakes in molecules/s, or m^3/s per unit inlet concentration when relative."""

    mesh: OxygenMesh
    c: np.ndarray
    concentration: np.ndarray
    relative: bool
    robot_uptake: np.ndarray  # per robot
    robot_power: np.ndarray  # per robot [W]
    inflow: float
    inflow_diffusive: float
    outflow: float
    sink_total: float
    balance_relative_error: float
    hematocrit: float
    newton_residuals: tuple  # ||R|| / ||b|| after each Newton step (first: initial guess)
    linear_iterations: tuple
    scheme: str

    @property
    def total_uptake(self) -> float:
        return float(self.robot_uptake.sum() + self.sink_total)


@dataclass(frozen=True)
class _System:
    C: sp.csr_matrix  # convection acting on q = F(c)
    L: sp.csr_matrix  # diffusion (and, for the exponential scheme, its convection) on c
    K: np.ndarray  # sink k V per cell
    b: np.ndarray  # Dirichlet data and convective inflow
    dead: np.ndarray  # cells in pockets with no boundary data (c fixed at 0)


def _assemble(mesh: OxygenMesh, scheme: str, D_eff: float, blood, c_bnd: float, K: np.ndarray):
    n = mesh.n
    P, N, F = mesh.P, mesh.N, mesh.F
    G = D_eff * mesh.g
    if scheme == "exponential":
        alpha, beta = SCHEMES[scheme](G, F)
        conv_a = conv_b = np.zeros_like(F)
    else:
        alpha, beta = G, G
        conv_a, conv_b = np.maximum(F, 0.0), np.maximum(-F, 0.0)

    def face_matrix(a, bb, extra_diag):
        """Row P: +a q_P - bb q_N; row N: -a q_P + bb q_N; one entry per position."""
        diag = np.bincount(P, a, n) + np.bincount(N, bb, n) + extra_diag
        rows = np.concatenate([P, N, np.arange(n)])
        cols = np.concatenate([N, P, np.arange(n)])
        vals = np.concatenate([-bb, -a, diag])
        return sp.csr_matrix((vals, (rows, cols)), shape=(n, n))

    diag_L = (np.bincount(mesh.robot_cell, D_eff * mesh.robot_g, n)
              + np.bincount(mesh.dir_cell, D_eff * mesh.dir_g, n))
    diag_C = np.bincount(mesh.out_cell, mesh.out_F, n)
    if scheme == "exponential":  # convection is in alpha, beta: one matrix on c
        L = face_matrix(alpha, beta, diag_L + diag_C)
        C = sp.csr_matrix((n, n))
    else:
        L = face_matrix(alpha, beta, diag_L)
        C = face_matrix(conv_a, conv_b, diag_C)
    b = (np.bincount(mesh.dir_cell, D_eff * mesh.dir_g * c_bnd, n)
         + np.bincount(mesh.dir_cell, mesh.dir_F, n) * float(blood.F(np.float64(c_bnd))))
    # pockets with no boundary data have a singular operator: fix c = 0 there
    labels = mesh.component
    has_bc = np.zeros(int(labels.max()) + 1 if n else 0, bool)
    has_bc[labels[mesh.robot_cell]] = True
    has_bc[labels[mesh.dir_cell]] = True
    dead = ~has_bc[labels]
    if dead.any():
        log.info("oxygen: %d cells in pockets without boundary data are held at c = 0",
                 int(dead.sum()))
    return _System(C, L, K, b, dead)


def _residual(sys_: _System, mesh, blood, c, limiter, q_inlet=None):
    q = blood.F(c)
    r = sys_.C @ q + sys_.L @ c + sys_.K * c - sys_.b
    if limiter is not None:
        corr = tvd_correction(q, mesh, mesh.F, limiter, q_inlet)
        r += np.bincount(mesh.P, corr, mesh.n) - np.bincount(mesh.N, corr, mesh.n)
    r[sys_.dead] = c[sys_.dead]
    return r


class _LinearSolver:
    """GMRES preconditioned by one multigrid V-cycle.

    Diffusion-dominated operators (max cell Peclet |F| / G <= 2) get the geometric Galerkin
    hierarchy of :mod:`fvsolver.linalg.multigrid` (cheap to build); convection-dominated ones
    classical Ruge-Stueben AMG, which handles the upwind M-matrices the Galerkin products of
    linear interpolation do not (their coarse diagonals can vanish).  A hierarchy is kept
    across Newton steps: a new Jacobian is first tried with it for ``REBUILD_AFTER``
    iterations, and the hierarchy is rebuilt only if that does not reach the tolerance (the
    Jacobian changes little between late Newton steps).
    """

    REBUILD_AFTER = 25

    def __init__(self, mask, rtol, geometric: bool):
        self.mask = mask if geometric else None
        self.rtol = rtol
        self.M = None
        self.iterations = []
        self.builds = 0

    def __call__(self, J: sp.csr_matrix, rhs: np.ndarray, changed: bool,
                 rtol: float | None = None) -> np.ndarray:
        """Solve J x = rhs to ``rtol`` (default self.rtol)."""
        from ..linalg import amg_hierarchy

        rtol = self.rtol if rtol is None else rtol
        bn = np.linalg.norm(rhs)
        if bn == 0:
            return np.zeros_like(rhs)
        if self.M is not None and changed:
            # try the kept hierarchy for a short while; rebuild if that is not enough
            x, its, res = self._gmres(J, rhs, bn, rtol, self.REBUILD_AFTER)
            if res <= rtol:
                self.iterations.append(its)
                return x
            self.M = None
        if self.M is None:
            # symmetric sweeps on geometric levels (diffusion-dominated), forward then
            # backward on RS levels (convection-dominated): see amg_hierarchy
            smoothing = "symmetric" if self.mask is not None else "forward-backward"
            self.M = amg_hierarchy(J, self.mask, smoothing=smoothing).aspreconditioner()
            self.builds += 1
        x, its, res = self._gmres(J, rhs, bn, rtol, 1200)
        self.iterations.append(its)
        if not np.isfinite(res) or res > 10 * rtol:
            raise ConvergenceError("oxygen GMRES", its, res, rtol)
        return x

    def _gmres(self, J, rhs, bn, rtol, maxiter):
        from scipy.sparse.linalg import gmres

        count = [0]

        def cb(_):
            count[0] += 1

        restart = min(60, maxiter)
        x, _ = gmres(J, rhs, rtol=rtol, atol=0.0, restart=restart,
                     maxiter=max(1, maxiter // restart), M=self.M, callback=cb,
                     callback_type="pr_norm")
        return x, count[0], float(np.linalg.norm(rhs - J @ x) / bn)


def auto_scheme(red_cells: bool, kind: str) -> str:
    """The default convection scheme, chosen by measurement.

    Linear (plasma-only) problems: ``exponential``, one linear solve.  On
    gallery.convection_diffusion_1d at Pe = 50 (cell Peclet 2 to 0.25) it converges at order
    2.2 (max error 1.1e-2 to 1.2e-4), tvd_vanleer at 1.5 with smaller errors (8e-4 to 3e-5)
    after ~7 deferred-correction solves, upwind at 1.2 (3e-2 to 2.6e-3).  In C1 (cell Peclet
    <= 0.13) exponential and tvd_vanleer uptakes agree within 0.1 %, so the single solve wins.
    Red cells (the exponential weights need a linear problem): in grid-aligned straight tubes
    ``upwind``, whose Newton
    iteration converges quadratically (7 steps on C2, against 23 deferred-correction steps for
    tvd_vanleer, for a cup-mixed profile within 0.2 %).  Where the flow crosses the grid
    obliquely (Y-vein branches, STL lumens) upwind's cross-stream numerical diffusion
    (~U h / 4, some 50 times (1 - h) D at 100 um) puts the Y-vein's outlet cup-mixed O2 28 %
    below that of the two TVD schemes, which agree within 2 %; ``tvd_vanalbada`` is taken
    there because its smooth limiter lets the deferred correction converge in all three
    consumption strategies (73-185 steps at 100 um), where van Leer's stalled at 3e-4 for
    wall_avoid.
    """
    if not red_cells:
        return "exponential"
    return "upwind" if kind in ("capillary", "straight_vein") else "tvd_vanalbada"


def solve_oxygen(geometry, flow, case, *, callback=None) -> OxygenField:
    """Solve the steady O2 field of ``case`` in ``geometry`` with ``flow`` (None: still fluid)."""
    ox = case.oxygen
    if ox.scheme == "auto":
        ox = replace(ox, scheme=auto_scheme(ox.red_cells, geometry.kind))
    t0 = time.perf_counter()
    mesh = build_mesh(geometry, flow)
    if ox.red_cells:
        if ox.hematocrit == "pries":
            d = 2 * geometry.radius if geometry.radius else case.geometry.diameter
            h = pries_hematocrit(d, ox.hematocrit_systemic)
        else:
            h = float(ox.hematocrit)
        blood = RedCells(h, ox.c_max, ox.c_half, ox.hill_n)
    else:
        h = 0.0
        blood = Plasma()
    D_eff = (1 - h) * ox.diffusivity
    grid = geometry.grid
    K = np.zeros(mesh.n)
    if case.population.count > 0:
        x, y, z = (grid.centers(b)[np.unravel_index(mesh.cell_index, grid.shape)[b]]
                   for b in range(3))
        wall = -geometry.lumen(x, y, z)
        K = sink_rate(case.population, ox.diffusivity, case.robots.radius, wall) * mesh.volume
    c_bnd = ox.inlet
    sys_ = _assemble(mesh, ox.scheme, D_eff, blood, c_bnd, K)
    deferred = ox.scheme in DEFERRED
    limiter = LIMITERS.get(ox.scheme)
    q_in = float(blood.F(np.float64(ox.inlet))) if geometry.open_ends else None
    fluid = np.zeros(grid.shape, bool)
    fluid.flat[mesh.cell_index] = True
    G = D_eff * mesh.g
    peclet = float(np.max(np.abs(mesh.F) / G)) if len(G) else 0.0
    solver = _LinearSolver(fluid, ox.rtol, geometric=peclet <= 2.0)
    bnorm = max(float(np.linalg.norm(sys_.b)), 1e-300)
    c = np.full(mesh.n, c_bnd)
    c[sys_.dead] = 0.0
    r = _residual(sys_, mesh, blood, c, limiter, q_in)
    history = [float(np.linalg.norm(r) / bnorm)]
    linear = not ox.red_cells
    J_lin = _fix_dead((sys_.C + sys_.L + sp.diags(sys_.K)).tocsr(), sys_.dead) if linear \
        else None
    anderson = _Anderson(depth=ANDERSON_DEPTH)
    for it in range(ox.max_newton):
        if history[-1] <= ox.rtol:
            break
        if linear:
            J, changed = J_lin, False
        else:
            J = _fix_dead((sys_.C @ sp.diags(blood.dF(c)) + sys_.L + sp.diags(sys_.K)).tocsr(),
                          sys_.dead)
            changed = True
        # inexact solves, ||J dc + R|| <= eta ||R||: eta = min(0.1, ||R|| / ||b||) for Newton,
        # DEFERRED_FORCING for the deferred correction (module docstring)
        floor = 0.1 * ox.rtol / max(history[-1], 1e-300)  # this step alone reaches rtol
        if linear and not deferred:
            eta = floor  # one exact step
        else:
            eta = max(floor, DEFERRED_FORCING if deferred else min(0.1, history[-1]))
        dc = solver(J, -r, changed, rtol=min(eta, 0.1))
        lam, rn0 = 1.0, np.linalg.norm(r)
        if deferred:
            c_acc = anderson.step(c, dc)
            if c_acc is not None:
                r_acc = _residual(sys_, mesh, blood, c_acc, limiter, q_in)
                if np.linalg.norm(r_acc) < rn0:
                    c, r = c_acc, r_acc
                    history.append(float(np.linalg.norm(r) / bnorm))
                    log.info("oxygen: step %d (Anderson-accelerated deferred correction), "
                             "residual %.3e", it + 1, history[-1])
                    if callback is not None:
                        callback(it + 1, history[-1])
                    continue
                anderson.reset()
        while True:
            c_new = c + lam * dc
            r_new = _residual(sys_, mesh, blood, c_new, limiter, q_in)
            if np.linalg.norm(r_new) <= (1 - 1e-4 * lam) * rn0 or lam < 1e-3:
                break
            lam *= 0.5
        c, r = c_new, r_new
        history.append(float(np.linalg.norm(r) / bnorm))
        log.info("oxygen: Newton step %d, step length %.3g, residual %.3e", it + 1, lam,
                 history[-1])
        if callback is not None:
            callback(it + 1, history[-1])
    if history[-1] > ox.rtol:
        raise ConvergenceError("oxygen Newton", len(history) - 1, history[-1], ox.rtol)
    return _field(geometry, mesh, sys_, blood, c, history, solver.iterations, D_eff, ox,
                  h, time.perf_counter() - t0)


class _Anderson:
    """Anderson acceleration (type II, Walker & Ni 2011) of the fixed-point map
    G(c) = c + dc(c) that the deferred correction iterates.

    With the last m differences dF_i = f_{i+1} - f_i of the updates f = dc and dG_i of the
    images g = c + dc, the accelerated iterate is g_k - dG gamma, gamma = argmin
    ||f_k - dF gamma||_2.  Without it the lagged TVD term converges linearly (132 steps on the
    Y-vein at 100 um); the solver falls back to a plain damped step whenever the accelerated
    iterate does not lower ||R||.
    """

    def __init__(self, depth: int):
        self.depth = depth
        self.f: list[np.ndarray] = []
        self.g: list[np.ndarray] = []

    def reset(self):
        self.f.clear()
        self.g.clear()

    def step(self, c: np.ndarray, dc: np.ndarray) -> np.ndarray | None:
        self.f.append(dc.copy())
        self.g.append(c + dc)
        if len(self.f) > self.depth + 1:
            self.f.pop(0)
            self.g.pop(0)
        if len(self.f) < 2:
            return None
        dF = np.column_stack([b - a for a, b in zip(self.f[:-1], self.f[1:])])
        dG = np.column_stack([b - a for a, b in zip(self.g[:-1], self.g[1:])])
        gamma, *_ = np.linalg.lstsq(dF, self.f[-1], rcond=1e-12)
        return self.g[-1] - dG @ gamma


def _fix_dead(J: sp.csr_matrix, dead: np.ndarray) -> sp.csr_matrix:
    """Rows of dead cells replaced by the identity."""
    if not dead.any():
        return J
    keep = sp.diags((~dead).astype(float))
    return (keep @ J + sp.diags(dead.astype(float))).tocsr()


def _field(geometry, mesh, sys_, blood, c, history, lin_its, D_eff, ox, h, seconds):
    n = mesh.n
    nrob = len(geometry.robots)
    uptake = np.bincount(mesh.robot_id, D_eff * mesh.robot_g * c[mesh.robot_cell],
                         max(nrob, 1))[:nrob]
    c_in = ox.inlet
    dif_in = float(np.sum(D_eff * mesh.dir_g * (c_in - c[mesh.dir_cell])))
    conv_in = float(np.sum(mesh.dir_F)) * float(blood.F(np.float64(c_in)))
    outflow = float(np.sum(mesh.out_F * blood.F(c[mesh.out_cell])))
    sink = float(np.sum(sys_.K * c))
    inflow = dif_in + conv_in
    balance = (inflow - outflow - uptake.sum() - sink) / max(abs(inflow), 1e-300)
    if not abs(balance) <= BALANCE_TOL:
        # the scheme is conservative: a converged solution closes the balance to ~1e-11
        raise ConvergenceError("oxygen balance check", len(history) - 1, abs(balance),
                               BALANCE_TOL)
    relative = not ox.red_cells
    scale = C_LUNG if relative else 1.0
    power = ox.efficiency * ox.energy_per_glucose / 6.0 * uptake * scale
    conc = np.zeros(geometry.grid.shape)
    conc.flat[mesh.cell_index] = c
    steps = len(history) - 1
    log.info("oxygen: %d cells, %d %s step%s, balance error %.2e, %.1f s", n, steps,
             "deferred-correction" if ox.scheme in DEFERRED else "Newton",
             "" if steps == 1 else "s", balance, seconds)
    return OxygenField(mesh, c, conc, relative, uptake, power, inflow, dif_in, outflow, sink,
                       float(balance), h, tuple(history), tuple(lin_its), ox.scheme)


def isolated_uptake(diffusivity: float, radius: float) -> float:
    """4 pi D a: an isolated absorbing sphere in still fluid, per unit far concentration."""
    return 4 * math.pi * diffusivity * radius
