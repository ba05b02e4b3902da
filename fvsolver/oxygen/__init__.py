"""Oxygen stage: steady convection-diffusion with absorbing robots, red cells and sinks.

    mesh       control volumes and faces on the voxel grid, divergence-free face fluxes
    schemes    convection schemes (one record each)
    problem    the problem of every solver path: blood model, scheme ("auto": one table),
               the assembled balance
    blood      red-cell carriage F(c), the Pries hematocrit, distributed robot sinks
    assembly   the discrete balance R(c) = C q + L c + K c - b and its Jacobian
    iteration  Newton / deferred correction with multigrid-preconditioned GMRES
    field      the solved field, uptakes, powers and the balance check

:func:`solve_oxygen` reads forward through them.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from .blood import sink_rate
from .field import BALANCE_TOL, C_LUNG, OxygenField, isolated_uptake, make_field
from .iteration import LinearSolver, NumpySpace, iterate
from .mesh import build_mesh
from .problem import AUTO_TABLE, blood_model, build_problem, resolve_scheme

__all__ = ["AUTO_TABLE", "BALANCE_TOL", "C_LUNG", "OxygenField", "blood_model",
           "build_problem", "isolated_uptake", "resolve_scheme", "solve_oxygen"]


def _default_solver(mesh, blood, ox, D_eff: float, shape) -> LinearSolver:
    """The multigrid-preconditioned Krylov solver the cell Peclet number calls for: the
    geometric hierarchy where diffusion dominates (max |F| / G <= 2), else classical AMG.
    The Jacobian convects dq = F'(c) dc: with red cells the cell Peclet number is that of
    the plasma times max F'(c) over [0, c_in] (~100 at the capillary's hematocrit, where
    the geometric hierarchy, built for diffusion, was measured to make GMRES diverge)."""
    G = D_eff * mesh.g
    carriage = float(np.max(blood.dF(np.linspace(0.0, ox.inlet, 513)))) if ox.red_cells \
        else 1.0
    peclet = float(np.max(np.abs(mesh.F) / G)) * carriage if len(G) else 0.0
    del G  # face-sized: not kept through the iteration
    fluid = None  # the box-sized mask only for the geometric hierarchy
    if peclet <= 2.0:
        fluid = np.zeros(shape, bool)
        fluid.flat[mesh.cell_index] = True
    return LinearSolver(fluid, ox.rtol, geometric=fluid is not None)


def solve_oxygen(geometry, flow, case, *, callback=None, mesh=None,
                 solver=None) -> OxygenField:
    """Solve the steady O2 field of ``case`` in ``geometry`` with ``flow`` (None: still fluid).
    ``mesh``: :func:`build_mesh` of this geometry and flow when already built (a study's
    group shares one, :meth:`OxygenMesh.scaled` to each speed).  ``solver``: the linear
    solver of the steps (the interface of :class:`.iteration.LinearSolver`), or None for
    that one, with the multigrid hierarchy the cell Peclet number calls for."""
    ox = case.oxygen
    t0 = time.perf_counter()
    mesh = build_mesh(geometry, flow) if mesh is None else mesh
    grid = geometry.grid
    K = np.zeros(mesh.n)
    if case.population.count > 0:
        x, y, z = (grid.centers(b)[np.unravel_index(mesh.cell_index, grid.shape)[b]]
                   for b in range(3))
        wall = -geometry.lumen(x, y, z)
        K = sink_rate(case.population, ox.diffusivity, case.robots.radius, wall) * mesh.volume
        del x, y, z, wall
    problem = build_problem(mesh, geometry, ox, K, "voxel", open_ends=geometry.open_ends)
    system, blood, h, D_eff = problem.system, problem.blood, problem.hematocrit, problem.D_eff
    ox = replace(ox, scheme=problem.scheme.name)
    if solver is None:
        solver = _default_solver(mesh, blood, ox, D_eff, grid.shape)
    # the start (c_in, 0 in dead pockets) is handed over, not kept here: iterate frees it
    c, history = iterate(NumpySpace(system, mesh, blood), np.where(system.dead, 0.0, ox.inlet),
                         solver,
                         linear=not ox.red_cells, rtol=ox.rtol, max_steps=ox.max_newton,
                         callback=callback)
    return make_field(geometry, mesh, system, blood, c, history, solver.iterations, D_eff,
                      ox, h, time.perf_counter() - t0)
