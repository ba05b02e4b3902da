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

import time

import numpy as np

from ..errors import ConvergenceError
from .comm import allsum, csr_mat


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
    bnorm = max(float(np.sqrt(allsum([np.sum(system.b[rows] ** 2)], comm, PETSc)[0])),
                1e-300)
    iset = PETSc.IS().createGeneral(np.asarray(gid, PETSc.IntType), comm=PETSc.COMM_SELF)
    local = PETSc.Vec().createSeq(len(gid), comm=PETSc.COMM_SELF)
    ghosts = PETSc.Scatter().create(x, iset, local, None)

    def on_slab(X):
        ghosts.scatter(X, local)
        return local.getArray(readonly=True)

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
    for o in (snes, ghosts, iset, local, f, J):
        o.destroy()
    if reason <= 0 or not final <= ox.rtol * 1.0001:
        x.destroy()
        raise ConvergenceError("oxygen Newton (PETSc SNES)", max(len(history) - 1, 0), final,
                               ox.rtol)
    return x, history, [int(v) for v in lin[1:]], t1 - t0, t2 - t1
