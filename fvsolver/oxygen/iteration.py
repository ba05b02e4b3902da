"""The nonlinear iteration: Newton for red cells, deferred correction for limited schemes.

Newton's method with a backtracking line search on ||R||_2,

    J(c^k) dc = -R(c^k),   J = C diag(F'(c)) + L + K,   c^{k+1} = c^k + lambda dc,

stops when ||R||_2 <= rtol ||b||_2 (:mod:`.assembly` for R, J).  With a limited scheme the
limited part of R is lagged (deferred correction: the same step with J of the unlimited
scheme), and the iterates are Anderson-accelerated.  A plasma-only problem with a linear
scheme is one exact step.

Inner accuracy: Newton steps are solved to the forcing term eta = min(0.1, ||R|| / ||b||)
(Eisenstat-Walker type), tight enough to keep Newton's quadratic convergence.
Deferred-correction steps converge only linearly, so each is solved to the fixed relative
accuracy ``DEFERRED_FORCING``; a step that alone reaches rtol is never asked for more than
0.1 rtol / ||R||.  Each linear solve is GMRES preconditioned by one multigrid V-cycle
(:class:`LinearSolver`).  The stopping test is always on the true residual R(c).
Measurements: docs/solver-notes.md.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp

from ..errors import ConvergenceError
from ..linalg import amg_hierarchy, krylov_solve

log = logging.getLogger(__name__)

ANDERSON_DEPTH = 5  # deferred-correction history kept by the Anderson mixing
DEFERRED_FORCING = 0.1  # relative accuracy of each deferred-correction solve


class LinearSolver:
    """GMRES preconditioned by one multigrid V-cycle.

    Diffusion-dominated operators (max cell Peclet |F| / G <= 2) get the geometric Galerkin
    hierarchy of :mod:`fvsolver.linalg.multigrid` (cheap to build) with symmetric
    Gauss-Seidel; convection-dominated ones classical Ruge-Stueben AMG, which handles the
    upwind M-matrices the Galerkin products of linear interpolation do not (their coarse
    diagonals can vanish), with forward then backward sweeps.  A hierarchy is kept across
    Newton steps: a new Jacobian is first tried with it for ``REBUILD_AFTER`` iterations,
    and the hierarchy is rebuilt only if that does not reach the tolerance (the Jacobian
    changes little between late Newton steps).
    """

    REBUILD_AFTER = 25
    MAXITER = 1200

    def __init__(self, mask, rtol, geometric: bool):
        self.mask = mask if geometric else None
        self.rtol = rtol
        self.M = None
        self.iterations = []
        self.builds = 0

    def __call__(self, J: sp.csr_matrix, rhs: np.ndarray, changed: bool,
                 rtol: float | None = None) -> np.ndarray:
        """Solve J x = rhs to ``rtol`` (default self.rtol)."""
        rtol = self.rtol if rtol is None else rtol
        if self.M is not None and changed:
            # try the kept hierarchy for a short while; rebuild if that is not enough
            res = krylov_solve(J, rhs, self.M, rtol=rtol, maxiter=self.REBUILD_AFTER)
            if res.residual <= rtol:
                self.iterations.append(res.iterations)
                return res.x
            self.M = None
        if self.M is None:
            smoothing = "symmetric" if self.mask is not None else "forward-backward"
            self.M = amg_hierarchy(J, self.mask, smoothing=smoothing).aspreconditioner()
            self.builds += 1
        res = krylov_solve(J, rhs, self.M, rtol=rtol, maxiter=self.MAXITER)
        self.iterations.append(res.iterations)
        # scipy's GMRES stops on its own residual estimate; the true residual may sit a
        # little above it, which the outer iteration absorbs (it tests the true R)
        if not np.isfinite(res.residual) or res.residual > 10 * rtol:
            raise ConvergenceError("oxygen GMRES", res.iterations, res.residual, rtol)
        return res.x


class Anderson:
    """Anderson acceleration (type II, Walker & Ni 2011) of the fixed-point map
    G(c) = c + dc(c) that the deferred correction iterates.

    With the last m differences dF_i = f_{i+1} - f_i of the updates f = dc and dG_i of the
    images g = c + dc, the accelerated iterate is g_k - dG gamma, gamma = argmin
    ||f_k - dF gamma||_2.  The solver falls back to a plain damped step whenever the
    accelerated iterate does not lower ||R||.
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


def iterate(system, mesh, blood, c0: np.ndarray, solver: LinearSolver, *, linear: bool,
            rtol: float, max_steps: int, callback=None) -> tuple[np.ndarray, list[float]]:
    """Newton / deferred-correction steps from c0 until ||R|| <= rtol ||b|| (module
    docstring).  Returns the solution and ||R|| / ||b|| after each step (first: c0);
    ConvergenceError after ``max_steps`` steps short of rtol."""
    deferred = system.scheme.deferred
    bnorm = max(float(np.linalg.norm(system.b)), 1e-300)
    c = c0
    r = system.residual(mesh, blood, c)
    history = [float(np.linalg.norm(r) / bnorm)]
    J_lin = system.jacobian(blood) if linear else None
    anderson = Anderson(depth=ANDERSON_DEPTH)
    name = "deferred-correction" if deferred else "Newton"
    for it in range(max_steps):
        if history[-1] <= rtol:
            break
        J, changed = (J_lin, False) if linear else (system.jacobian(blood, c), True)
        floor = 0.1 * rtol / max(history[-1], 1e-300)  # this step alone reaches rtol
        if linear and not deferred:
            eta = floor  # one exact step
        else:
            eta = max(floor, DEFERRED_FORCING if deferred else min(0.1, history[-1]))
        dc = solver(J, -r, changed, rtol=min(eta, 0.1))
        rn0 = np.linalg.norm(r)
        if deferred:
            c_acc = anderson.step(c, dc)
            if c_acc is not None:
                r_acc = system.residual(mesh, blood, c_acc)
                if np.linalg.norm(r_acc) < rn0:
                    c, r = c_acc, r_acc
                    history.append(float(np.linalg.norm(r) / bnorm))
                    log.info("oxygen: step %d (Anderson-accelerated deferred correction), "
                             "residual %.3e", it + 1, history[-1])
                    if callback is not None:
                        callback(it + 1, history[-1])
                    continue
                anderson.reset()
        lam = 1.0
        while True:
            c_new = c + lam * dc
            r_new = system.residual(mesh, blood, c_new)
            if np.linalg.norm(r_new) <= (1 - 1e-4 * lam) * rn0 or lam < 1e-3:
                break
            lam *= 0.5
        c, r = c_new, r_new
        history.append(float(np.linalg.norm(r) / bnorm))
        log.info("oxygen: %s step %d, step length %.3g, residual %.3e", name, it + 1, lam,
                 history[-1])
        if callback is not None:
            callback(it + 1, history[-1])
    if history[-1] > rtol:
        raise ConvergenceError(f"oxygen {name}", len(history) - 1, history[-1], rtol)
    return c, history
