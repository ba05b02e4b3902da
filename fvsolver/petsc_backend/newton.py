"""Nonlinear oxygen solves on the PETSc backend: the serial path's iterations on the ranks.

The discrete balance R(c) = C q(c) + L c + K c - b of :mod:`fvsolver.oxygen.assembly`
(q = F(c) the red cells' carriage; C holding a limited scheme's flux) is nonlinear with red
cells or a limiter.  Each rank evaluates R and the Jacobians on its slab with the serial
code, c gathered onto the slab (its own rows and the ghosts, one scatter built once), and
keeps its own rows; matrices are copied into MPIAIJ matrices by rows.  Three iterations,
as in the serial path (:mod:`fvsolver.oxygen.iteration`):

- red cells, unlimited schemes: Newton by PETSc's SNES ``newtonls`` (:func:`snes_solve`);
  J = C diag(F'(c)) + L + K, GMRES(30) right preconditioned with the AMG to the
  Eisenstat-Walker forcing term (the serial path uses min(0.1, ||R|| / ||b||), of the same
  family), SNES's backtracking line search on ||R||_2 (the serial path halves with the same
  sufficient-decrease test);
- the smooth limiter: Newton with pseudo-transient continuation (:func:`ptc_newton`);
- the other limited schemes: deferred correction with Anderson mixing, and Newton with
  pseudo-transient continuation once it stalls (:func:`deferred_correction`).

The stopping rule is the serial one, ||R|| <= rtol ||b|| on the true residual, at most
``oxygen.max_newton`` steps; anything else is a ConvergenceError on every rank.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from ..errors import ConvergenceError
from .comm import allgather, allsum, csr_mat, krylov

log = logging.getLogger(__name__)

# relative accuracy of each deferred-correction solve.  The serial path asks for 0.1, and its
# GMRES stops past it (median 0.048 on the coarse half Y-vein with red cells); PETSc's GMRES
# stops at the first iterate below, and at 0.1 the deferred correction then took 104 steps
# (606 GMRES iterations) instead of the serial path's 73; at 0.01, 73 steps (444 iterations)
# and a fifth less time (docs/solver-notes.md)
DEFERRED_FORCING = 0.01


class Ghosts:
    """c on a rank's slab (its rows and the ghosts) from a distributed vector: one scatter,
    built once, applied per evaluation."""

    def __init__(self, gid, like, PETSc):
        self.iset = PETSc.IS().createGeneral(np.asarray(gid, PETSc.IntType),
                                             comm=PETSc.COMM_SELF)
        self.local = PETSc.Vec().createSeq(len(gid), comm=PETSc.COMM_SELF)
        self.scatter = PETSc.Scatter().create(like, self.iset, self.local, None)

    def __call__(self, X) -> np.ndarray:
        self.scatter.scatter(X, self.local)
        return self.local.getArray(readonly=True)

    def destroy(self):
        for o in (self.scatter, self.iset, self.local):
            o.destroy()


def _norm(v: np.ndarray, comm, PETSc) -> float:
    return float(np.sqrt(allsum([np.dot(v, v)], comm, PETSc)[0]))


class _Balance:
    """R(c) of the rank's own rows for c given on them: c on the slab (ghosts from their
    owners), the slab's serial residual, the global ||R||_2; and the serial path's
    backtracking on it."""

    def __init__(self, system, mesh, blood, gid, rows, N, comm, PETSc):
        self.system, self.mesh, self.blood, self.rows = system, mesh, blood, rows
        self.comm, self.PETSc = comm, PETSc
        self.x = PETSc.Vec().createMPI((len(rows), N), comm=comm)
        self.ghosts = Ghosts(gid, self.x, PETSc)
        self.bnorm = max(_norm(system.b[rows], comm, PETSc), 1e-300)

    def slab(self, c_own: np.ndarray) -> np.ndarray:
        self.x.setArray(c_own)
        return self.ghosts(self.x).copy()

    def __call__(self, c_own: np.ndarray) -> tuple[np.ndarray, float]:
        r = self.system.residual(self.mesh, self.blood, self.slab(c_own))[self.rows]
        return r, _norm(r, self.comm, self.PETSc)

    def line_search(self, c, rn: float, dc):
        """Backtracking by halves from the full step until ||R|| falls by the sufficient
        decrease (or the step is below 1e-3): (c, R, ||R||, step length)."""
        lam = 1.0
        while True:
            c_new = c + lam * dc
            r_new, rn_new = self(c_new)
            if rn_new <= (1 - 1e-4 * lam) * rn or lam < 1e-3:
                return c_new, r_new, rn_new, lam
            lam *= 0.5

    def destroy(self):
        self.ghosts.destroy()
        self.x.destroy()


def ptc_newton(system, mesh, blood, c0: np.ndarray, gid: np.ndarray, rows: np.ndarray,
               N: int, case, pc: str, comm, PETSc, steps: int | None = None):
    """Newton on the smooth limited flux with pseudo-transient continuation, the serial
    path's tail iteration (:mod:`fvsolver.oxygen.iteration`) step for step: each step
    solves (J + diag(J_up) / CFL) dc = -R by GMRES with the AMG built on the lumped
    P = J_up + T'_- + diag(T'_+ 1), both distributed by rows, to min(0.1, ||R|| / ||b||),
    a step that stops short used once it has halved the linear residual; backtracking on the
    global ||R||_2; CFL from PTC_CFL0, x PTC_GROW after a full step, x PTC_SHRINK after one
    cut below 1/4; at most ``steps`` steps (default oxygen.max_newton).  Returns what
    :func:`snes_solve` returns."""
    from ..oxygen.iteration import (
        PTC_CFL0,
        PTC_GROW,
        PTC_SHRINK,
        LinearSolver,
        newton_matrices,
    )

    ox = case.oxygen
    t0 = time.perf_counter()
    R = _Balance(system, mesh, blood, gid, rows, N, comm, PETSc)
    c = c0[rows].copy()
    r, rn = R(c)
    history, lin_its, cfl = [rn / R.bnorm], [], PTC_CFL0
    t1 = time.perf_counter()
    for _ in range(ox.max_newton if steps is None else steps):
        if history[-1] <= ox.rtol:
            break
        floor = 0.1 * ox.rtol / max(history[-1], 1e-300)
        cs = R.slab(c)
        J_up = system.jacobian(blood, cs)
        T = system.limited_jacobian(mesh, blood, cs)
        J_up.data[system.diag_pos] *= 1.0 + 1.0 / cfl
        J, P = newton_matrices(J_up, T)
        del J_up, T
        A = csr_mat(J[rows], gid, N, comm, PETSc)
        P = csr_mat(P[rows], gid, N, comm, PETSc)
        del J
        tol = max(floor, min(0.1, history[-1]))
        dc_v, its, *_ = krylov(A, -r, "gmres", pc, tol, LinearSolver.NEWTON_MAXITER,
                               "oxygen GMRES (PETSc, Newton on the limited flux)", comm,
                               PETSc, P=P, accept=max(10 * tol, LinearSolver.NEWTON_DESCENT))
        dc = dc_v.getArray().copy()
        for o in (dc_v, A, P):
            o.destroy()
        c, r, rn, lam = R.line_search(c, rn, dc)
        cfl *= PTC_GROW if lam == 1.0 else (1.0 if lam >= 0.25 else PTC_SHRINK)
        history.append(rn / R.bnorm)
        lin_its.append(int(its))
        log.info("oxygen (PETSc): Newton step %d on the limited flux, %d GMRES iterations, "
                 "step length %.3g, residual %.3e", len(lin_its), its, lam, history[-1])
    t2 = time.perf_counter()
    R.destroy()
    if history[-1] > ox.rtol:
        raise ConvergenceError("oxygen Newton on the limited flux (PETSc)", len(history) - 1,
                               history[-1], ox.rtol)
    return _vector(c, N, comm, PETSc), history, lin_its, t1 - t0, t2 - t1


def _vector(c_own: np.ndarray, N: int, comm, PETSc):
    x = PETSc.Vec().createMPI((len(c_own), N), comm=comm)
    x.setArray(c_own)
    return x


class _StepSolver:
    """GMRES(30), right preconditioned, with the AMG, for the deferred-correction steps: as
    the serial :class:`~fvsolver.oxygen.iteration.LinearSolver`, a new operator is first
    tried with the kept preconditioner for REBUILD_AFTER iterations, and the AMG is rebuilt
    only when that falls short (in plasma the operator never changes)."""

    def __init__(self, pc: str, maxiter: int, comm, PETSc):
        from ..oxygen.iteration import LinearSolver

        self.A = None
        self.rebuild_after, self.maxiter = LinearSolver.REBUILD_AFTER, maxiter
        self.ksp = PETSc.KSP().create(comm=comm)
        self.ksp.setType("gmres")
        self.ksp.setPCSide(PETSc.PC.Side.RIGHT)
        self.ksp.setGMRESRestart(30)
        self.ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
        self.ksp.getPC().setType(pc)

    def _run(self, rhs, rtol, maxiter):
        from .comm import true_residual

        self.ksp.setTolerances(rtol=rtol, atol=0.0, max_it=maxiter)
        b, x = self.A.createVecLeft(), self.A.createVecRight()
        b.setArray(rhs)
        self.ksp.solve(b, x)
        its, rel = self.ksp.getIterationNumber(), true_residual(self.A, x, b)
        out = x.getArray().copy()
        for o in (b, x):
            o.destroy()
        return out, its, rel

    def __call__(self, A, rhs: np.ndarray, rtol: float) -> tuple[np.ndarray, int]:
        """dc with ||rhs - A dc|| <= 10 rtol ||rhs|| (the serial acceptance), and the GMRES
        iterations; ConvergenceError otherwise.  Takes ownership of A."""
        its = 0
        if A is not self.A:
            if self.A is not None:  # the kept preconditioner on the new operator first
                self.A.destroy()
                self.A = A
                self.ksp.getPC().setReusePreconditioner(True)
                self.ksp.setOperators(A, A)
                dc, its, rel = self._run(rhs, rtol, self.rebuild_after)
                if rel <= rtol:
                    return dc, its
            self.A = A
            self.ksp.getPC().setReusePreconditioner(False)
            self.ksp.setOperators(A, A)
            self.ksp.setFromOptions()
        dc, more, rel = self._run(rhs, rtol, self.maxiter)
        if not (np.isfinite(rel) and rel <= 10 * rtol):
            raise ConvergenceError("oxygen GMRES (PETSc, deferred correction)", its + more,
                                   rel, rtol)
        return dc, its + more

    def destroy(self):
        for o in (self.ksp, self.A):
            if o is not None:
                o.destroy()


def anderson_gamma(dF: np.ndarray, f: np.ndarray, comm, PETSc) -> np.ndarray:
    """gamma = argmin ||f - dF gamma||_2 over the rows of every rank (dF: this rank's rows,
    m columns) by a tall-skinny QR: dF_i = Q_i R_i on each rank, and with the R_i stacked
    and the Q_i^T f_i beside them, min ||[Q_i^T f_i] - [R_i] gamma|| is the same problem
    (the Q_i have orthonormal columns), solved with the serial path's rcond = 1e-12: the
    serial least squares up to rounding, without its squared condition number of normal
    equations."""
    n, m = dF.shape
    if n < m:  # a rank with fewer rows than columns: zero rows change nothing
        dF, f = np.vstack([dF, np.zeros((m - n, m))]), np.concatenate([f, np.zeros(m - n)])
    Q, R = np.linalg.qr(dF)
    parts = allgather(np.concatenate([R.ravel(), Q.T @ f]), comm, PETSc)
    gamma, *_ = np.linalg.lstsq(parts[:, :m * m].reshape(-1, m), parts[:, m * m:].ravel(),
                                rcond=1e-12)
    return gamma


def deferred_correction(system, mesh, blood, c0: np.ndarray, gid: np.ndarray,
                        rows: np.ndarray, N: int, case, pc: str, comm, PETSc):
    """The serial path's deferred correction (:func:`fvsolver.oxygen.iteration.iterate`)
    step for step on the ranks: each step solves J dc = -R(c), J = C_up diag(F'(c)) + L + K
    without the limited part (constant in plasma), by :class:`_StepSolver` to
    ``DEFERRED_FORCING`` (never more than 0.1 rtol / ||R|| needs); the Anderson-mixed iterate
    (depth ANDERSON_DEPTH, :func:`anderson_gamma`) when it lowers the global ||R||, else
    backtracking by halves from the plain step; a step whose line search ends below
    STALL_STEP once ||R|| / ||b|| < TAIL_BELOW continues with :func:`ptc_newton` from
    there.  Returns what :func:`snes_solve` returns."""
    from ..oxygen.iteration import (
        ANDERSON_DEPTH,
        STALL_STEP,
        TAIL_BELOW,
        LinearSolver,
    )

    ox = case.oxygen
    t0 = time.perf_counter()
    R = _Balance(system, mesh, blood, gid, rows, N, comm, PETSc)
    solver = _StepSolver(pc, case.solver.maxiter or LinearSolver.MAXITER, comm, PETSc)
    linear = not ox.red_cells
    A = csr_mat(system.jacobian(blood)[rows], gid, N, comm, PETSc) if linear else None
    c = c0[rows].copy()
    r, rn = R(c)
    history, lin_its, f_hist, g_hist = [rn / R.bnorm], [], [], []
    t1 = time.perf_counter()
    stalled = False
    try:
        while len(lin_its) < ox.max_newton and history[-1] > ox.rtol:
            floor = 0.1 * ox.rtol / max(history[-1], 1e-300)
            if not linear:
                A = csr_mat(system.jacobian(blood, R.slab(c))[rows], gid, N, comm, PETSc)
            dc, its = solver(A, -r, min(max(floor, DEFERRED_FORCING), 0.1))
            lin_its.append(int(its))
            f_hist.append(dc)
            g_hist.append(c + dc)
            del f_hist[:-(ANDERSON_DEPTH + 1)], g_hist[:-(ANDERSON_DEPTH + 1)]
            if len(f_hist) >= 2:
                dF = np.column_stack([b - a for a, b in zip(f_hist[:-1], f_hist[1:])])
                dG = np.column_stack([b - a for a, b in zip(g_hist[:-1], g_hist[1:])])
                c_acc = g_hist[-1] - dG @ anderson_gamma(dF, f_hist[-1], comm, PETSc)
                r_acc, rn_acc = R(c_acc)
                if rn_acc < rn:
                    c, r, rn = c_acc, r_acc, rn_acc
                    history.append(rn / R.bnorm)
                    log.info("oxygen (PETSc): step %d (Anderson-accelerated deferred "
                             "correction), residual %.3e", len(lin_its), history[-1])
                    continue
                f_hist.clear()
                g_hist.clear()
            c, r, rn, lam = R.line_search(c, rn, dc)
            history.append(rn / R.bnorm)
            log.info("oxygen (PETSc): deferred-correction step %d, step length %.3g, "
                     "residual %.3e", len(lin_its), lam, history[-1])
            if lam < STALL_STEP and history[-1] < TAIL_BELOW \
                    and system.scheme.dlimiter is not None:
                stalled = True
                log.info("oxygen (PETSc): deferred correction stalled (step length %.3g): "
                         "Newton on the limited flux from here", lam)
                break
        c_slab = R.slab(c)
    finally:
        solver.destroy()
        R.destroy()
    t2 = time.perf_counter()
    if stalled and history[-1] > ox.rtol:
        x, more, more_its, s1, s2 = ptc_newton(system, mesh, blood, c_slab, gid, rows, N,
                                               case, pc, comm, PETSc,
                                               steps=ox.max_newton - len(lin_its))
        return x, history + more[1:], lin_its + more_its, t1 - t0 + s1, t2 - t1 + s2
    if history[-1] > ox.rtol:
        raise ConvergenceError("oxygen deferred correction (PETSc)", len(history) - 1,
                               history[-1], ox.rtol)
    return _vector(c, N, comm, PETSc), history, lin_its, t1 - t0, t2 - t1


def snes_solve(system, mesh, blood, c0: np.ndarray, gid: np.ndarray, rows: np.ndarray,
               N: int, case, pc: str, comm, PETSc):
    """Newton from the slab's c0 (module docstring).  Returns (the solution as a PETSc Vec
    of this rank's rows, ||R|| / ||b|| after each step with the first, linear iterations per
    step, setup seconds, solve seconds)."""
    ox = case.oxygen
    t0 = time.perf_counter()
    J = csr_mat(system.jacobian(blood, c0)[rows], gid, N, comm, PETSc)
    x, f = J.createVecRight(), J.createVecLeft()
    x.setArray(c0[rows])
    bnorm = max(_norm(system.b[rows], comm, PETSc), 1e-300)
    on_slab = Ghosts(gid, x, PETSc)

    def residual(snes, X, F):
        F.setArray(system.residual(mesh, blood, on_slab(X))[rows])

    def jacobian(snes, X, A, P):
        new = csr_mat(system.jacobian(blood, on_slab(X))[rows], gid, N, comm, PETSc)
        new.copy(A, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
        new.destroy()

    snes = PETSc.SNES().create(comm=comm)
    snes.setOptionsPrefix("fvsolver_oxygen_")
    opts = PETSc.Options("fvsolver_oxygen_")
    opts["snes_linesearch_type"] = "bt"
    # no cap on the step: SNES's default (1e8) is in the units of c, molecules/m^3 ~ 1e21,
    # and cut every Newton step of the red-cell Y-vein to 1e-15 of itself (no progress)
    opts["snes_linesearch_maxstep"] = 1e300
    snes.setFunction(residual, f)
    snes.setJacobian(jacobian, J, J)
    snes.setType("newtonls")
    snes.setTolerances(atol=ox.rtol * bnorm, rtol=0.0, stol=0.0, max_it=ox.max_newton)
    snes.setConvergenceHistory()
    snes.setUseEW(True)
    ksp = snes.getKSP()
    ksp.setType("gmres")
    ksp.setPCSide(PETSc.PC.Side.RIGHT)
    ksp.setGMRESRestart(30)
    ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
    ksp.getPC().setType(pc)
    ksp.setTolerances(max_it=case.solver.maxiter)
    snes.setFromOptions()
    t1 = time.perf_counter()
    snes.solve(None, x)
    t2 = time.perf_counter()
    norms, lin = snes.getConvergenceHistory()
    history = [float(v) / bnorm for v in norms]
    residual(snes, x, f)
    final = float(f.norm()) / bnorm
    reason = snes.getConvergedReason()
    for o in (snes, on_slab, f, J):
        o.destroy()
    if reason <= 0 or not final <= ox.rtol * 1.0001:
        x.destroy()
        raise ConvergenceError("oxygen Newton (PETSc SNES)", max(len(history) - 1, 0), final,
                               ox.rtol)
    return x, history, [int(v) for v in lin[1:]], t1 - t0, t2 - t1
