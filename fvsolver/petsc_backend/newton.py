"""Red cells on the PETSc backend: Newton's method by PETSc's SNES on the serial residual.

The discrete balance R(c) = C q(c) + L c + K c - b of :mod:`fvsolver.oxygen.assembly`
(q = F(c) the red cells' carriage) is nonlinear; SNES ``newtonls`` solves it with the
serial path's pieces: each residual evaluation gathers c on the rank's slab (its own rows
and the ghosts, one scatter built once) and evaluates the slab's
:meth:`~fvsolver.oxygen.assembly.OxygenSystem.residual`, keeping its own rows; each
Jacobian J = C diag(F'(c)) + L + K is the slab's
:meth:`~fvsolver.oxygen.assembly.OxygenSystem.jacobian` on the same rows, copied into the
one distributed matrix (the pattern does not change with c).  Steps: GMRES(30), right
preconditioned, with the AMG, solved to the Eisenstat-Walker forcing term (the serial path
uses min(0.1, ||R|| / ||b||), of the same family); globalised by SNES's backtracking line
search on ||R||_2 (the serial path backtracks by halves with the same sufficient-decrease
test).  The stopping rule is the serial one, ||R|| <= rtol ||b|| (SNES's absolute tolerance
set to rtol ||b||; relative and step tests off), at most ``oxygen.max_newton`` steps;
anything else is a ConvergenceError on every rank.  Only schemes without a limiter: the
limited ones' Newton (pseudo-transient continuation, the lumped preconditioning matrix)
is not here yet.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from ..errors import ConvergenceError
from .comm import allsum, csr_mat, krylov

log = logging.getLogger(__name__)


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


def ptc_newton(system, mesh, blood, c0: np.ndarray, gid: np.ndarray, rows: np.ndarray,
               N: int, case, pc: str, comm, PETSc):
    """Newton on the smooth limited flux with pseudo-transient continuation, the serial
    path's tail iteration (:mod:`fvsolver.oxygen.iteration`) step for step: each step
    solves (J + diag(J_up) / CFL) dc = -R by GMRES with the AMG built on the lumped
    P = J_up + T'_- + diag(T'_+ 1), both distributed by rows, to min(0.1, ||R|| / ||b||),
    a step that stops short used once it has halved the linear residual; backtracking on the
    global ||R||_2; CFL from PTC_CFL0, x PTC_GROW after a full step, x PTC_SHRINK after one
    cut below 1/4.  Returns what :func:`snes_solve` returns."""
    from ..oxygen.iteration import (
        PTC_CFL0,
        PTC_GROW,
        PTC_SHRINK,
        LinearSolver,
        preconditioning_matrix,
    )

    ox = case.oxygen
    t0 = time.perf_counter()
    x = PETSc.Vec().createMPI((len(rows), N), comm=comm)
    ghosts = Ghosts(gid, x, PETSc)

    def slab(c_own):
        x.setArray(c_own)
        return ghosts(x).copy()

    def residual(c_own):
        r = system.residual(mesh, blood, slab(c_own))[rows]
        return r, _norm(r, comm, PETSc)

    bnorm = max(_norm(system.b[rows], comm, PETSc), 1e-300)
    c = c0[rows].copy()
    r, rn = residual(c)
    history, lin_its, cfl = [rn / bnorm], [], PTC_CFL0
    t1 = time.perf_counter()
    for _ in range(ox.max_newton):
        if history[-1] <= ox.rtol:
            break
        floor = 0.1 * ox.rtol / max(history[-1], 1e-300)
        cs = slab(c)
        J_up = system.jacobian(blood, cs)
        T = system.limited_jacobian(mesh, blood, cs)
        J_up.data[system.diag_pos] *= 1.0 + 1.0 / cfl
        A = csr_mat((J_up + T).tocsr()[rows], gid, N, comm, PETSc)
        P = csr_mat(preconditioning_matrix(J_up, T)[rows], gid, N, comm, PETSc)
        del J_up, T
        tol = max(floor, min(0.1, history[-1]))
        dc_v, its, *_ = krylov(A, -r, "gmres", pc, tol, LinearSolver.NEWTON_MAXITER,
                               "oxygen GMRES (PETSc, Newton on the limited flux)", comm,
                               PETSc, P=P, accept=max(10 * tol, LinearSolver.NEWTON_DESCENT))
        dc = dc_v.getArray().copy()
        for o in (dc_v, A, P):
            o.destroy()
        lam = 1.0
        while True:  # the serial path's backtracking (halving, sufficient decrease)
            c_new = c + lam * dc
            r_new, rn_new = residual(c_new)
            if rn_new <= (1 - 1e-4 * lam) * rn or lam < 1e-3:
                break
            lam *= 0.5
        c, r, rn = c_new, r_new, rn_new
        cfl *= PTC_GROW if lam == 1.0 else (1.0 if lam >= 0.25 else PTC_SHRINK)
        history.append(rn / bnorm)
        lin_its.append(int(its))
        log.info("oxygen (PETSc): Newton step %d on the limited flux, %d GMRES iterations, "
                 "step length %.3g, residual %.3e", len(lin_its), its, lam, history[-1])
    t2 = time.perf_counter()
    ghosts.destroy()
    if history[-1] > ox.rtol:
        x.destroy()
        raise ConvergenceError("oxygen Newton on the limited flux (PETSc)", len(history) - 1,
                               history[-1], ox.rtol)
    x.setArray(c)
    return x, history, lin_its, t1 - t0, t2 - t1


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
    PETSc.Options("fvsolver_oxygen_")["snes_linesearch_type"] = "bt"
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
