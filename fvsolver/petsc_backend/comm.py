"""What every part of the PETSc backend shares: the PETSc module, ranks, slabs, reductions
and the global numbering of unknowns that live on x-layers.

Numbering.  The backend's unknowns (oxygen control volumes; Stokes velocities and
pressures) each belong to one x-layer of the grid (a cell layer, or for x-faces a face
layer), and each rank owns the layers of its slab.  The global order is rank by rank, within
a rank kind by kind (u_x, u_y, u_z, p for Stokes; one kind for oxygen), within a kind layer by
layer, within a layer in C order, so a rank's rows are one contiguous block and a kind's
unknowns on a rank are a contiguous sub-block.  A slab's serial code numbers its own
unknowns of each kind in C order, x slowest, so an unknown's position within its layer is
its slab number minus that of the layer's first: given every layer's global count per kind
(one reduction), each rank numbers all unknowns of its slab, ghosts included, without asking
their owners, provided its slab holds the same unknowns on a layer as the whole grid does
(true for every layer of a slab: fluid and pressure cells are local properties).
"""

from __future__ import annotations

import numpy as np

from ..errors import CaseError

GHOST = 4  # layers of the neighbours' slabs each rank builds (oxygen.py: why 4)


def petsc():
    """petsc4py's PETSc module, initialised, or CaseError saying how to install it."""
    try:
        import petsc4py

        petsc4py.init()
        from petsc4py import PETSc
    except ImportError:
        raise CaseError("solver.backend", "'petsc' needs petsc4py (pip install '.[petsc]' "
                        "after the steps in the README's 'PETSc backend' section)") from None
    return PETSc


def rank() -> int:
    """This process's rank in COMM_WORLD under mpiexec, else 0
    (:func:`fvsolver.resources.mpi_launch`: from the launcher's environment, so it can be
    asked before petsc4py is imported)."""
    from ..resources import mpi_launch

    return mpi_launch().rank


def barrier() -> None:
    petsc().COMM_WORLD.barrier()


def any_rank(flag: bool) -> bool:
    """Whether ``flag`` holds on any rank (collective: every rank learns it, so an error on
    one rank ends all of them instead of leaving them waiting)."""
    PETSc = petsc()
    return bool(allsum([float(flag)], PETSc.COMM_WORLD, PETSc)[0] > 0)


def slabs(shape, comm, PETSc) -> np.ndarray:
    """x-layer boundaries of every rank's slab, (size + 1,): rank r owns [b[r], b[r+1]);
    a DMDA's even split of the layers."""
    da = PETSc.DMDA().create(dim=3, sizes=tuple(int(n) for n in shape),
                             proc_sizes=(comm.getSize(), 1, 1), stencil_width=GHOST,
                             comm=comm)
    counts = np.asarray(da.getOwnershipRanges()[0], int)
    da.destroy()
    return np.concatenate([[0], np.cumsum(counts)])


def balanced_slabs(geometry, comm, PETSc) -> np.ndarray:
    """Slab boundaries that give every rank about the same number of fluid cells.

    An even split of the layers starts: each rank counts the fluid cells of every layer of
    its even slab (its own voxelization, nothing else), the counts are reduced, and the
    boundaries are put where the cumulative count crosses r / ranks of the total (at least
    one layer per rank).  Measured on the half Y-vein at 50 um (2 ranks): the even split
    left 95 000 and 277 000 fluid cells."""
    grid = geometry.grid
    nx, size = grid.shape[0], comm.getSize()
    even = slabs(grid.shape, comm, PETSc)
    if size == 1:
        return even
    me = comm.getRank()
    x0, x1 = int(even[me]), int(even[me + 1])
    counts = np.zeros(nx)
    counts[x0:x1] = geometry.slab(x0, x1).fluid_mask().sum(axis=(1, 2))
    return balance_layers(allsum(counts, comm, PETSc), size)


def balance_layers(counts: np.ndarray, size: int) -> np.ndarray:
    """Boundaries (size + 1,) of ``size`` slabs of consecutive layers with ``counts`` fluid
    cells each: each cut where the cumulative count first reaches r / size of the total,
    then moved so that every slab keeps at least one layer."""
    nx = len(counts)
    if size > nx:
        raise ValueError(f"{size} slabs of {nx} layers: fewer layers than ranks")
    cum = np.cumsum(counts)
    cuts = np.searchsorted(cum, cum[-1] * np.arange(1, size) / size) + 1
    bounds = np.concatenate([[0], cuts, [nx]]).astype(int)
    for r in range(1, size + 1):  # at least one layer each
        bounds[r] = min(max(bounds[r], bounds[r - 1] + 1), nx - (size - r))
    return bounds


def allgather(values, comm, PETSc) -> np.ndarray:
    """Every rank's equal-length float array, shape (ranks, len), on every rank (through a
    PETSc Vec scattered to all: no mpi4py needed)."""
    values = np.atleast_1d(np.asarray(values, float))
    n = len(values)
    v = PETSc.Vec().createMPI((n, n * comm.getSize()), comm=comm)
    v.setArray(values)
    scatter, full = PETSc.Scatter.toAll(v)
    scatter.scatter(v, full)
    out = full.getArray().reshape(comm.getSize(), n).copy()
    for o in (scatter, full, v):
        o.destroy()
    return out


def allsum(values, comm, PETSc) -> np.ndarray:
    """The sum over ranks of equal-length float arrays."""
    return allgather(values, comm, PETSc).sum(axis=0)


class LayerNumbering:
    """Global numbers of the unknowns of several kinds on x-layers (module docstring).

    bounds: the slabs (:func:`slabs`); kinds: per kind its number of layers (nx for cells,
    nx + 1 for x-faces: the last face layer belongs to the last rank); counts[t]: the global
    count of kind t on every layer (float or int, summed over the owners)."""

    def __init__(self, bounds: np.ndarray, counts: list[np.ndarray], me: int):
        self.bounds, self.me = np.asarray(bounds), me
        self.cum = [np.concatenate([[0], np.cumsum(np.asarray(c, np.int64))]) for c in counts]
        ranks = len(bounds) - 1
        # per rank and kind: the owned layer range and count
        own = np.zeros((ranks, len(counts)), np.int64)
        for t, cum in enumerate(self.cum):
            for r in range(ranks):
                lo, hi = self.owned_layers(t, r)
                own[r, t] = cum[hi] - cum[lo]
        self.own = own
        self.rank_start = np.concatenate([[0], np.cumsum(own.sum(axis=1))])
        self.total = int(self.rank_start[-1])

    def owned_layers(self, t: int, r: int) -> tuple[int, int]:
        lo, hi = int(self.bounds[r]), int(self.bounds[r + 1])
        if r == len(self.bounds) - 2:
            hi = len(self.cum[t]) - 1  # the last rank owns every layer up to the end
        return lo, hi

    def owner(self, t: int, layer: np.ndarray) -> np.ndarray:
        r = np.searchsorted(self.bounds, layer, side="right") - 1
        return np.minimum(r, len(self.bounds) - 2)

    def kind_start(self, t: int, r: int | None = None) -> int:
        """Global number of rank r's first unknown of kind t."""
        r = self.me if r is None else r
        return int(self.rank_start[r] + self.own[r, :t].sum())

    def owned_count(self, t: int) -> int:
        return int(self.own[self.me, t])

    def numbers(self, t: int, layer: np.ndarray) -> np.ndarray:
        """Global numbers of a slab's unknowns of kind t, given the global layer of each in
        the slab's own (C, x slowest) order."""
        layer = np.asarray(layer, np.int64)
        if not len(layer):
            return np.zeros(0, np.int64)
        first = np.searchsorted(layer, layer, side="left")  # slab number of the layer's first
        within = np.arange(len(layer)) - first
        r = self.owner(t, layer)
        lo = self.bounds[r]
        start = self.rank_start[r] + np.cumsum(self.own, axis=1)[r, t] - self.own[r, t]
        cum = self.cum[t]
        return start + cum[layer] - cum[lo] + within

    def owned(self, t: int, layer: np.ndarray) -> np.ndarray:
        lo, hi = self.owned_layers(t, self.me)
        return (layer >= lo) & (layer < hi)


def amg(case, symmetric: bool) -> str:
    """The PETSc PC type for a problem: ``solver.pc``, or for ``auto`` GAMG (smoothed
    aggregation) on the symmetric ones and hypre BoomerAMG (classical coarsening, which
    handles the upwind-like M-matrices of convection; GAMG's GMRES stalled at 0.96 on the
    100 um Y-vein's oxygen) on the oxygen with flow.  Measured in docs/solver-notes.md."""
    pc = case.solver.pc
    return pc if pc != "auto" else ("gamg" if symmetric else "hypre")


def csr_mat(M, cols: np.ndarray, N: int, comm, PETSc):
    """The MPIAIJ matrix of this rank's rows ``M`` (a scipy sparse matrix in the slab's
    column numbering) with the global column numbers ``cols`` of the slab's unknowns."""
    M = M.tocsr()
    M.sort_indices()
    n_own = M.shape[0]
    A = PETSc.Mat().createAIJ(size=((n_own, N), (n_own, N)),
                              csr=(M.indptr.astype(PETSc.IntType),
                                   cols[M.indices].astype(PETSc.IntType), M.data), comm=comm)
    A.assemble()
    return A


def slab_values(x, gid: np.ndarray, PETSc) -> np.ndarray:
    """The entries ``gid`` of the distributed vector x (a slab's unknowns, ghosts included)
    on this rank, from their owners."""
    iset = PETSc.IS().createGeneral(np.asarray(gid, PETSc.IntType), comm=PETSc.COMM_SELF)
    local = PETSc.Vec().createSeq(len(gid), comm=PETSc.COMM_SELF)
    scatter = PETSc.Scatter().create(x, iset, local, None)
    scatter.scatter(x, local)
    out = local.getArray().copy()
    for o in (scatter, iset, local):
        o.destroy()
    return out


def true_residual(A, x, b) -> float:
    """||b - A x|| / ||b|| (the stopping rule both backends check after a solve)."""
    r = b.duplicate()
    A.mult(x, r)
    r.aypx(-1.0, b)
    rel = float(r.norm() / max(b.norm(), 1e-300))
    r.destroy()
    return rel


def krylov(A, rhs: np.ndarray, method: str, pc: str, rtol: float, maxiter: int, what: str,
           comm, PETSc, nullspace: bool = False, slack: float = 1.0001, P=None,
           accept: float | None = None):
    """Solve A x = rhs (this rank's entries) by PETSc's ``method`` (cg, gmres: right
    preconditioned) with the AMG ``pc`` (built on P when given, else on A); the stopping
    rule ||b - A x|| <= rtol ||b|| on the true residual, checked after the solve (to
    ``slack`` rtol, or to ``accept`` when given: an inexact step short of rtol that is still
    used), else ConvergenceError on every rank.  ``nullspace``: A is singular with the
    constants as its null space (rhs must be compatible).  Returns (x as a PETSc Vec,
    iterations, relative residual, setup seconds, solve seconds)."""
    import time

    from ..errors import ConvergenceError

    t0 = time.perf_counter()
    if nullspace:
        ns = PETSc.NullSpace().create(constant=True, comm=comm)
        A.setNullSpace(ns)
    ksp = PETSc.KSP().create(comm=comm)
    ksp.setOperators(A, A if P is None else P)
    ksp.setType(method)
    if method == "gmres":
        ksp.setPCSide(PETSc.PC.Side.RIGHT)
        ksp.setGMRESRestart(30)
    ksp.getPC().setType(pc)
    ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
    ksp.setTolerances(rtol=rtol, atol=0.0, max_it=maxiter)
    ksp.setFromOptions()
    ksp.setUp()
    t1 = time.perf_counter()
    b, x = A.createVecLeft(), A.createVecRight()
    b.setArray(rhs)
    ksp.solve(b, x)
    t2 = time.perf_counter()
    reason, its = ksp.getConvergedReason(), ksp.getIterationNumber()
    rel = true_residual(A, x, b)
    for o in (ksp, b) + ((ns,) if nullspace else ()):
        o.destroy()
    ok = rel <= accept if accept is not None else (reason > 0 and rel <= rtol * slack)
    if not ok:
        x.destroy()
        raise ConvergenceError(what, its, rel, rtol)
    return x, its, rel, t1 - t0, t2 - t1
