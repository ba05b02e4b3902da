"""Nonlinear oxygen solves on the PETSc backend: the serial path's driver on the ranks.

The discrete balance R(c) = C q(c) + L c + K c - b of :mod:`fvsolver.oxygen.assembly`
(q = F(c) the red cells' carriage; C holding a limited scheme's flux) is nonlinear with red
cells or a limiter.  It is solved by the one nonlinear driver of every path,
:func:`fvsolver.oxygen.iteration.iterate` (Newton with a line search, deferred correction
with Anderson mixing, Newton with pseudo-transient continuation on the limited flux, the
stall switch between them), in the vector space of :class:`PetscSpace` with the linear
solver :class:`PetscSolver`:

- a vector is this rank's own rows; R and the Jacobians are evaluated on the rank's slab
  with the serial code, c gathered onto the slab (its own rows and the ghosts, one scatter
  built once), and the rank keeps its own rows; matrices are copied into MPIAIJ matrices by
  rows; norms and the Anderson least squares reduce over the ranks;
- Newton and deferred-correction steps: GMRES(30), right preconditioned with the AMG, the
  kept preconditioner tried first on a new matrix (as the serial solver keeps its
  hierarchy); Newton steps on the limited flux: GMRES with the AMG built on the lumped
  P = J_up + T'_- + diag(T'_+ 1), both assembled and distributed by rows.

The stopping rule is the serial one, ||R|| <= rtol ||b|| on the true residual, at most
``oxygen.max_newton`` steps; anything else is a ConvergenceError on every rank.
"""

from __future__ import annotations

import time

import numpy as np

from .comm import allgather, allsum, csr_mat, krylov, true_residual

#: the factor on the driver's forcing terms (Newton's min(0.1, ||R|| / ||b||), the deferred
#: correction's 0.1).  The serial path's GMRES stops past the tolerance it is given (median
#: 0.048 asked 0.1 on the coarse half Y-vein with red cells); PETSc's GMRES stops at the
#: first iterate below, and unscaled the deferred correction took 104 steps (606 GMRES
#: iterations) instead of the serial path's 73; asked a tenth, 73 steps (444 iterations)
#: and a fifth less time (docs/solver-notes.md).  Newton unscaled stopped just under rtol
#: (C1 with red cells: 8.8e-11, its balance 1.3e-9 where the serial path's is 9e-14)
FORCING_SCALE = 0.1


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


class PetscSpace:
    """The driver's vector space on the ranks (module docstring): vectors are this rank's
    own rows ``rows`` of the slab's control volumes, ``gid`` their global numbers (N in
    all)."""

    label = "oxygen (PETSc)"

    def __init__(self, system, mesh, blood, gid, rows, N, comm, PETSc):
        self.system, self.mesh, self.blood, self.rows = system, mesh, blood, rows
        self.gid, self.N, self.comm, self.PETSc = gid, N, comm, PETSc
        self.scheme = system.scheme
        self.b = system.b[rows]
        self.x = PETSc.Vec().createMPI((len(rows), N), comm=comm)
        self.ghosts = Ghosts(gid, self.x, PETSc)

    def slab(self, c_own: np.ndarray) -> np.ndarray:
        """c on the slab: this rank's rows and the ghosts from their owners."""
        self.x.setArray(c_own)
        return self.ghosts(self.x).copy()

    def residual(self, c_own: np.ndarray) -> np.ndarray:
        return self.system.residual(self.mesh, self.blood, self.slab(c_own))[self.rows]

    def norm(self, v: np.ndarray) -> float:
        return float(np.sqrt(allsum([np.dot(v, v)], self.comm, self.PETSc)[0]))

    def lstsq(self, dF: np.ndarray, f: np.ndarray) -> np.ndarray:
        return anderson_gamma(dF, f, self.comm, self.PETSc)

    def _mat(self, A):
        return csr_mat(A[self.rows], self.gid, self.N, self.comm, self.PETSc)

    def jacobian(self, c_own: np.ndarray | None = None):
        J = self.system.jacobian(self.blood) if c_own is None else \
            self.system.jacobian(self.blood, self.slab(c_own))
        return self._mat(J)

    def newton_system(self, c_own: np.ndarray, cfl: float, form: str) -> tuple:
        """(J, P) of a Newton step on the limited flux with the pseudo-time term, both
        assembled on the slab (:func:`~fvsolver.oxygen.iteration.newton_matrices`) and
        distributed by rows."""
        from ..oxygen.iteration import newton_matrices

        cs = self.slab(c_own)
        J_up = self.system.jacobian(self.blood, cs)
        T = self.system.limited_jacobian(self.mesh, self.blood, cs)
        J_up.data[self.system.diag_pos] *= 1.0 + 1.0 / cfl
        J, P = newton_matrices(J_up, T)
        del J_up, T
        return self._mat(J), self._mat(P)

    def vector(self, c_own: np.ndarray):
        """A PETSc Vec of this rank's rows holding ``c_own``."""
        x = self.PETSc.Vec().createMPI((len(c_own), self.N), comm=self.comm)
        x.setArray(c_own)
        return x

    def destroy(self):
        self.ghosts.destroy()
        self.x.destroy()


class PetscSolver:
    """The driver's linear solver on the ranks (:mod:`fvsolver.oxygen.linear`'s interface).

    Newton and deferred-correction steps: GMRES(30), right preconditioned, with the AMG
    ``pc``; as the serial :class:`~fvsolver.oxygen.linear.LinearSolver`, a new operator is
    first tried with the kept preconditioner for REBUILD_AFTER iterations, and the AMG is
    rebuilt only when that falls short (a linear problem's operator never changes).  A step
    is accepted at 10 rtol of its true residual, as the serial one.  Newton steps on the
    limited flux (``solve_newton``): GMRES with the AMG of the lumped P, at most
    NEWTON_MAXITER iterations, a step short of its tolerance used once it has lowered the
    linear residual below NEWTON_DESCENT.  The solver takes ownership of the matrices it
    is given."""

    newton_form = "matrices"
    forcing_scale = FORCING_SCALE

    def __init__(self, pc: str, maxiter: int, comm, PETSc):
        from ..oxygen.linear import LinearSolver

        self.pc, self.comm, self.PETSc = pc, comm, PETSc
        self.A = None
        self.rebuild_after, self.maxiter = LinearSolver.REBUILD_AFTER, maxiter
        self.newton_maxiter = LinearSolver.NEWTON_MAXITER
        self.newton_descent = LinearSolver.NEWTON_DESCENT
        self.accept = LinearSolver.ACCEPT
        self.iterations: list[int] = []
        self.ksp = PETSc.KSP().create(comm=comm)
        self.ksp.setType("gmres")
        self.ksp.setPCSide(PETSc.PC.Side.RIGHT)
        self.ksp.setGMRESRestart(30)
        self.ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
        self.ksp.getPC().setType(pc)

    def _run(self, rhs, rtol, maxiter):
        self.ksp.setTolerances(rtol=rtol, atol=0.0, max_it=maxiter)
        b, x = self.A.createVecLeft(), self.A.createVecRight()
        b.setArray(rhs)
        self.ksp.solve(b, x)
        its, rel = self.ksp.getIterationNumber(), true_residual(self.A, x, b)
        out = x.getArray().copy()
        for o in (b, x):
            o.destroy()
        return out, its, rel

    def __call__(self, A, rhs: np.ndarray, changed: bool = True,
                 rtol: float | None = None) -> np.ndarray:
        """dc with ||rhs - A dc|| <= ACCEPT rtol ||rhs||; ConvergenceError otherwise."""
        from ..errors import ConvergenceError

        its = 0
        if A is not self.A:
            if self.A is not None:  # the kept preconditioner on the new operator first
                self.A.destroy()
                self.A = A
                self.ksp.getPC().setReusePreconditioner(True)
                self.ksp.setOperators(A, A)
                dc, its, rel = self._run(rhs, rtol, self.rebuild_after)
                if rel <= rtol:
                    self.iterations.append(int(its))
                    return dc
            self.A = A
            self.ksp.getPC().setReusePreconditioner(False)
            self.ksp.setOperators(A, A)
            self.ksp.setFromOptions()
        dc, more, rel = self._run(rhs, rtol, self.maxiter)
        if not (np.isfinite(rel) and rel <= self.accept * rtol):
            raise ConvergenceError("oxygen GMRES (PETSc)", its + more, rel, rtol)
        self.iterations.append(int(its + more))
        return dc

    def solve_newton(self, J, P, rhs: np.ndarray, rtol: float) -> np.ndarray:
        try:
            x, its, *_ = krylov(J, rhs, "gmres", self.pc, rtol, self.newton_maxiter,
                                "oxygen GMRES (PETSc, Newton on the limited flux)", self.comm,
                                self.PETSc, P=P, accept=max(self.accept * rtol,
                                                                 self.newton_descent))
        finally:
            J.destroy()
            P.destroy()
        dc = x.getArray().copy()
        x.destroy()
        self.iterations.append(int(its))
        return dc

    def destroy(self):
        for o in (self.ksp, self.A):
            if o is not None:
                o.destroy()


def solve_nonlinear(system, mesh, blood, c0: np.ndarray, gid: np.ndarray, rows: np.ndarray,
                    N: int, case, pc: str, comm, PETSc):
    """The nonlinear balance from the slab's c0 by the driver on the ranks (module
    docstring).  Returns (the solution as a PETSc Vec of this rank's rows, ||R|| / ||b||
    after each step with the first, linear iterations per step, setup seconds, solve
    seconds)."""
    from ..oxygen.iteration import iterate
    from ..oxygen.linear import LinearSolver

    ox = case.oxygen
    t0 = time.perf_counter()
    space = PetscSpace(system, mesh, blood, gid, rows, N, comm, PETSc)
    solver = PetscSolver(pc, case.solver.maxiter or LinearSolver.MAXITER, comm, PETSc)
    t1 = time.perf_counter()
    try:
        c, history = iterate(space, c0[rows].copy(), solver, linear=not ox.red_cells,
                             rtol=ox.rtol, max_steps=ox.max_newton)
        x = space.vector(c)
    finally:
        solver.destroy()
        space.destroy()
    return x, history, solver.iterations, t1 - t0, time.perf_counter() - t1
