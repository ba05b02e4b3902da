"""The wall layer: the wall profile of a voxel vein solve, resolved on a fine strip along the
wall line.

With red cells in equilibrium the depleted layer at a vein's wall is ~15 um thick, far
below the voxels a 3-D vein fits in (25-100 um).  Everything outside that layer converges
on those voxels (the cup-mixed means to ~1 %); the layer does not.  But the layer is thin
against every other length of the problem (vessel radius 1-1.25 mm, the mm over which the
flow and the core's concentration change along the wall), so across it oxygen obeys the
same balance in two coordinates: arc length s along the wall line and distance n from the
wall, in the line's plane (the mirror plane y = 0 of the veins, where by symmetry the
velocity has no y component and c no y gradient).  This module solves that balance on a
strip 0 < n < depth along the whole line, on a grid graded from ``wall_spacing`` at the
wall, with the 3-D solution as its outer boundary value:

    strip    X(s, n) = x_w(s) + n nu(s):  x_w the wall point on the true surface (the
             outermost root of the lumen's signed distance on the plane, by bisection),
             nu the inward normal (the tangent's angle averaged over a window of one depth,
             so that the strip stays one-to-one across the junction's kink)
    width    the strip's lateral width at n is w = 1 - kappa_t n per unit width at the wall,
             kappa_t = d^2 phi / dy^2 at the wall point (the lumen's curvature across the
             plane: 1 / R for a tube of radius R): the strip is the wedge of a ring, exact
             for a straight tube (where this is the axisymmetric mode on R - depth < r < R)
    cells    quadrilaterals of the mapped (s, n) lattice: 2-D area by the shoelace formula
             times w at the cell's mid-depth; faces: segment length times w; conductance
             g = A / |x_P - x_N| between the mapped cell centres (the lattice is orthogonal
             up to the smoothing of nu)
    flow     tangential velocity u_t = a(s) n + b(s) n^2, fitted by least squares to the
             Stokes face velocities of the plane's grid rows from 0.5 to 5 voxel edges (or
             the depth) off the wall (:func:`~fvsolver.walllayer.strip.velocity_fit`; a
             tube's Poiseuille profile is exactly this quadratic); s-face fluxes
             F_s = integral of u_t w dn (exact for the polynomials); n-face fluxes from
             continuity, cell by cell outward from the wall (F_n = 0 there), so the strip's
             flow is exactly divergence-free
    outer    n = depth: Dirichlet c_out(s), the 3-D concentration at X(s, depth)
             (bilinear in the plane, the mirror row for a half domain), and the convective
             exchange with the core: inflow carries F(c_out), outflow F(c_P)
    inlet    s = 0: c_in at half a cell upstream with the convective inflow, as the 3-D
             inlet; outlet s = end: pure outflow; wall n = 0: no flux
    sinks    the case's distributed robots at distance n from the wall (the ring average
             of :func:`~fvsolver.oxygen.blood.ring_consumption_fraction`)

The balance, its Jacobian, the convection schemes and the deferred-correction iteration are
the voxel mode's own (the strip is an :class:`~fvsolver.oxygen.mesh.OxygenMesh`); systems of
3.6e4 (the Y-vein's 16 mm line) to 9.1e4 unknowns (the straight vein's 40 mm) are
solved by sparse LU.  The wall value is extrapolated to n = 0 from the
two wall cells with zero normal gradient (:func:`fvsolver.post.wall_value`).

What it neglects, against the 3-D balance on the plane: diffusion along the wall across
the plane (c varies over the vessel's circumference, ~mm, against the layer's ~15 um) and
the flow's spreading across the plane, which the strip's continuity puts into u_n (zero
along straight sections, where the profile is a tube's; near the junction a local
approximation).  docs/veins.md measures both: against the converged axisymmetric solution
of the straight vein, and against the 3-D voxel solve of a Y-vein whose layer the voxels
resolve (plasma only).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, replace

import numpy as np

from ..errors import CaseError
from ..linalg.direct import DirectSolver
from ..oxygen import build_problem
from ..oxygen.blood import full_sink_rate, ring_consumption_fraction
from ..oxygen.field import balance_terms
from ..oxygen.iteration import NumpySpace, iterate
from ..post import wall_value
from ..result import Profile, WallLayerStats
from ..sections import WALL_LAYER_DEPTH
from .path import PlaneData, WallPath, plane_data, plane_interpolator, wall_path, wall_points
from .strip import StripGrid, fit_range, strip_grid, strip_mesh, velocity_fit

__all__ = ["PlaneData", "WallLayer", "WallPath", "StripGrid", "plane_data", "solve_wall_layer",
           "wanted", "wall_path", "wall_points", "strip_grid", "strip_mesh", "velocity_fit"]

log = logging.getLogger(__name__)

AUTO_DEPTH_VOXELS = 2  # wall_layer.depth = 0: max(WALL_LAYER_DEPTH, this many voxel edges)


@dataclass(frozen=True)
class WallLayer:
    """The strip's solution: wall value ``c_wall`` per s-cell at arc length ``s``, the
    outer value ``c_out`` it was given, ``c`` (nk, ni), its balance and steps."""

    s: np.ndarray
    c_wall: np.ndarray
    c_out: np.ndarray
    c: np.ndarray
    n: np.ndarray
    balance_relative_error: float
    steps: int
    factorisations: int  # the sparse LU factorisations of its steps (linalg.direct)
    seconds: float
    depth: float

    def profile(self) -> Profile:
        """summary.json's ``oxygen.profiles.wall_layer``: c at the wall against s [m]."""
        return Profile(tuple(self.s.tolist()), tuple(self.c_wall.tolist()))

    def stats(self) -> WallLayerStats:
        """summary.json's ``oxygen.wall_layer``: the strip and its solve."""
        return WallLayerStats(self.depth, tuple(self.c.shape), float(self.n[1] - self.n[0]),
                              self.steps, self.factorisations, self.balance_relative_error,
                              float(self.c_out.min()), self.seconds)


def _sinks(case, sg: StripGrid, mesh) -> np.ndarray:
    """k V per strip cell: the case's distributed robots at distance n from the wall, each
    cell's share of the wall_avoid step integrated over its ring (R = 1 / kappa_t)."""
    pop = case.population
    if pop.count <= 0:
        return np.zeros(mesh.n)
    kap = sg.path.kappa_t
    R_t = 1.0 / np.maximum(0.5 * (kap[1:] + kap[:-1]), 1e-9)
    frac = np.stack([ring_consumption_fraction(pop.strategy, R - sg.n[1:], R - sg.n[:-1], R,
                                               pop.wall_distance, pop.fraction)
                     for R in R_t])
    return full_sink_rate(pop, case.oxygen.diffusivity, case.robots.radius) * frac.ravel() \
        * mesh.volume


def wanted(case, geometry, flow) -> bool:
    """Whether a voxel run of ``case`` solves its wall layer: ``wall_layer.enabled``, a
    vessel that draws a wall profile, flow, open ends, no resolved robots (the strip holds
    none)."""
    return (case.wall_layer.enabled and flow is not None and geometry.open_ends
            and geometry.wall_line is not None and not geometry.robots
            and "wall_profile" in geometry.vessel.figures)


def solve_wall_layer(geometry, plane: PlaneData, case, **override) -> WallLayer | None:
    """The wall layer of the module docstring for the 3-D solution read on its plane
    (``plane``, :func:`~.path.plane_data` of the box arrays, or the PETSc backend's), with
    the case's ``[wall_layer]`` settings (``override``: depth, wall_spacing, grading,
    spacing instead).  None (with a warning) when the grid is too coarse for a strip: the
    automatic depth (2 voxel edges or more) beyond half the vessel's radius, or fewer than
    2.5 voxel edges there for the velocity fit; a depth the case sets is then refused."""
    t0 = time.perf_counter()
    ox = case.oxygen
    cfg = replace(case.wall_layer, **override)
    h = max(geometry.grid.spacing)
    depth = cfg.depth or max(WALL_LAYER_DEPTH, AUTO_DEPTH_VOXELS * h)
    wall_spacing, grading, ds = cfg.wall_spacing, cfg.grading, cfg.spacing
    sg = strip_grid(geometry, depth, wall_spacing, grading, ds)
    radius = 1.0 / sg.path.kappa_t.max()
    what = None
    if depth > 0.5 * radius:
        what = (f"wall_layer.depth {depth:g} m (auto: {AUTO_DEPTH_VOXELS} voxel edges) is "
                f"more than half the vessel's radius {radius:g} m")
    elif fit_range(h, depth, radius)[1] < 2.5 * h:
        what = (f"the velocity fit needs 2.5 voxel edges ({2.5 * h:g} m) within half the "
                f"vessel's radius {radius:g} m")
    if what is not None:
        if cfg.depth:
            raise CaseError("wall_layer.depth", what)
        log.warning("wall layer skipped: %s; the grid is too coarse for it", what)
        return None
    a, b = velocity_fit(geometry, plane, sg.path, depth)
    p = sg.path
    X_out = 0.5 * (p.x[1:] + p.x[:-1]) + depth * 0.5 * (p.nu[1:] + p.nu[:-1])
    c_out = plane_interpolator(geometry, plane)(X_out)
    bad = ~np.isfinite(c_out)
    if bad.any():
        s_bad = 0.5 * (p.s[1:] + p.s[:-1])[bad]
        raise CaseError("wall_layer.depth", f"{depth:g} m: at s = {s_bad.min():.4g}"
                        f"-{s_bad.max():.4g} m the strip's outer edge lies within a voxel of "
                        f"the wall (the 3-D value there needs depth >~ 2 voxel edges, "
                        f"{2 * max(geometry.grid.spacing):g} m); set a larger depth or "
                        "wall_layer.enabled = false")
    mesh = strip_mesh(sg, a, b, c_out / ox.inlet)
    nk, ni = sg.shape
    problem = build_problem(mesh, geometry, ox, _sinks(case, sg, mesh), "wall layer")
    system, blood = problem.system, problem.blood
    lu = DirectSolver()
    c, history = iterate(NumpySpace(system, mesh, blood), np.full(mesh.n, ox.inlet), lu,
                         linear=not ox.red_cells, rtol=ox.rtol, max_steps=ox.max_newton)
    balance = balance_terms(mesh, system, blood, c, ox.inlet, 0.0, len(history),
                            what="wall layer balance check")[-1]
    cc = c.reshape(nk, ni)
    d = sg.centres
    wall = wall_value(cc[:, 0], cc[:, 1], d[0], d[1]) if ni > 1 else cc[:, 0]
    s = 0.5 * (p.s[1:] + p.s[:-1])
    seconds = time.perf_counter() - t0
    log.info("wall layer: %d x %d cells, depth %.3g m, %d steps, balance %.1e, %.1f s",
             nk, ni, depth, len(history) - 1, balance, seconds)
    return WallLayer(s, wall, c_out, cc, sg.n, balance, len(history) - 1, lu.factorisations,
                     seconds, depth)
