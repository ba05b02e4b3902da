"""Geometric Galerkin multigrid for cut-cell Laplacians on (staggered) voxel grids.

The unknowns of one block live on a subset ``active`` of a structured point grid (cell
centres or the faces normal to one axis).  Level l+1 keeps every second point of level l
along each axis (coarse point I sits on fine point 2I), and the prolongation is
tensor-product linear interpolation restricted to the active fine points,

    (P e)_i = sum_I  w(i_x, I_x) w(i_y, I_y) w(i_z, I_z) e_I,
    w(i, I) = 1 if i = 2I,   1/2 if |i - 2I| = 1,   0 otherwise,

with the coarse points kept exactly where some active fine point interpolates from them.
Near a wall the missing fine points make P a zero extension, which matches the homogeneous
Dirichlet (no-slip) data there.  The coarse operator is the Galerkin product
A_{l+1} = P^T A_l P (symmetric positive definite when A_l is), so no re-discretisation of
the cut cells is needed on coarse grids.  Against classical Ruge-Stueben AMG on the C1
u-blocks (dx = 0.25 um) this hierarchy was measured 1.3x cheaper to apply per digit gained
and 6x cheaper to build (operator complexity 1.62 against 2.8, setup 0.06 s against 0.37 s
per block).

The cycle (:class:`VCycle`), for A x = b on level l starting from x = 0:

    x <- S_pre(x, b);   x <- x + P V_{l+1}(R (b - A x));   x <- S_post(x, b)

with R = P^T and a pseudo-inverse on the coarsest level.  Smoothers are Gauss-Seidel sweeps
(pyamg's C++ kernel): ``"forward-backward"`` is one forward sweep before and one backward
sweep after the coarse correction; since the backward sweep is the adjoint of the forward
one for symmetric A, the V-cycle is then a symmetric operator at half
the cost of ``"symmetric"`` (a forward and a backward sweep on both sides).  Measured on the
C1 capillary u_z block at dx = 0.125 um (8.7e5 unknowns, operator complexity 1.59):
contraction 0.28 at 0.072 s per cycle (forward-backward) against 0.17 at 0.130 s
(symmetric), i.e. 0.13 s against 0.17 s per digit gained.  pyamg's ``aspreconditioner`` cycle
costs two more fine-level residuals (its stopping test); this one does not.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from .classical import galerkin_levels, ruge_stuben_levels

#: Gauss-Seidel sweeps (before, after) the coarse correction, per smoothing name
SWEEPS = {"forward-backward": (("forward",), ("backward",)),
          "symmetric": (("forward", "backward"), ("forward", "backward"))}


def _real(M) -> sp.csr_matrix:
    """M as CSR in its own precision if that is float32 or float64, else in float64."""
    dtype = M.dtype if M.dtype in (np.float32, np.float64) else np.float64
    return sp.csr_matrix(M, dtype=dtype)


class VCycle:
    """One multigrid V-cycle x = V b (an approximation of A^{-1} b), see the module docstring.

    levels: [(A_0, P_0, R_0), (A_1, P_1, R_1), ...] from the finest level down (prolongation
    P_l, restriction R_l, A_{l+1} = R_l A_l P_l); coarse: the coarsest operator (solved by
    its pseudo-inverse).  R_l None: R_l = P_l^T, applied as the transpose of P_l's arrays
    (no copy of them; the product costs ~30 % more than with R_l's own CSR arrays).  Each
    level is kept in its operator's precision, float64 or float32 (the coarse levels of
    :func:`.classical.ruge_stuben_levels` with ``coarse_dtype``), and the vectors passed
    between two levels are converted to the coarser one's.
    """

    def __init__(self, levels, coarse, smoothing: str = "forward-backward"):
        from pyamg import amg_core

        if smoothing not in SWEEPS:
            raise ValueError(f"smoothing must be one of {sorted(SWEEPS)}, not {smoothing!r}")
        self._gs = amg_core.gauss_seidel
        self.smoothing = smoothing
        self.levels = []
        for A, P, R in levels:
            A, P = _real(A), _real(P)
            R = P.T if R is None else _real(R)
            self.levels.append((A, P, R))
        coarse = _real(coarse)
        self.coarse_inverse = (sla.pinv(coarse.toarray()) if coarse.shape[0]
                               else np.zeros((0, 0))).astype(coarse.dtype)
        # the precision of each level's vectors, the coarsest's last
        self._dtypes = [A.dtype for A, _, _ in self.levels] + [coarse.dtype]
        self.n = self.levels[0][0].shape[0] if self.levels else coarse.shape[0]
        self.shape = (self.n, self.n)
        self._coarse_nnz = coarse.nnz

    def operator_complexity(self) -> float:
        """Sum of the nonzeros of all level operators over those of the finest."""
        nnz = [A.nnz for A, _, _ in self.levels] + [self._coarse_nnz]
        return sum(nnz) / nnz[0]

    def _sweep(self, A, x, b, direction: str):
        n = len(x)
        if direction == "forward":
            self._gs(A.indptr, A.indices, A.data, x, b, 0, n, 1)
        else:
            self._gs(A.indptr, A.indices, A.data, x, b, n - 1, -1, -1)

    def _cycle(self, level: int, b: np.ndarray) -> np.ndarray:
        if level == len(self.levels):
            return self.coarse_inverse @ b
        A, P, R = self.levels[level]
        pre, post = SWEEPS[self.smoothing]
        x = np.zeros_like(b)
        for d in pre:
            self._sweep(A, x, b, d)
        r = A @ x
        np.subtract(b, r, out=r)
        # restricted to the next level's precision; the fine residual freed before descending
        r = (R @ r).astype(self._dtypes[level + 1], copy=False)
        e = self._cycle(level + 1, r)
        del r
        x += P @ e
        del e
        for d in post:
            self._sweep(A, x, b, d)
        return x

    def matvec(self, b: np.ndarray) -> np.ndarray:
        return self._cycle(0, np.ascontiguousarray(b, dtype=float))

    def aspreconditioner(self):
        """The cycle as a scipy LinearOperator (the ``M`` of scipy's Krylov solvers)."""
        from scipy.sparse.linalg import LinearOperator

        return LinearOperator(self.shape, matvec=self.matvec, dtype=float)


PROLONGATION_BLOCK = 2 ** 18  # box points per block of prolongation rows


def prolongation(active: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """Linear interpolation from the coarse point grid to the active fine points.

    active: bool array of the fine point grid, shape (n0, n1, n2).  Returns P of shape
    (active.sum(), coarse.sum()) with rows in C order of the active points, and the coarse
    active mask of shape (n0 // 2 + 1, n1 // 2 + 1, n2 // 2 + 1).
    """
    shape = active.shape
    cshape = tuple(n // 2 + 1 for n in shape)
    # the rows of the tensor product P_0 (x) P_1 (x) P_2 of the 1-D interpolations (row i:
    # weight 1 at column i/2 for even i, 1/2 at (i-1)/2 and (i+1)/2 for odd i) at the active
    # points, formed for a block of x-layers at a time (never the whole box's product)
    p1d = []
    for n, nc in zip(shape, cshape):
        i = np.arange(n)
        odd = i % 2 == 1
        rows = np.concatenate([i, i[odd]])
        cols = np.concatenate([i // 2, i[odd] // 2 + 1])
        vals = np.concatenate([np.where(odd, 0.5, 1.0), np.full(int(odd.sum()), 0.5)])
        p1d.append(sp.csr_matrix((vals, (rows, cols)), shape=(n, nc)))
    layer = sp.kron(p1d[1], p1d[2], format="csr")
    act = active.reshape(shape[0], -1)
    step = max(1, PROLONGATION_BLOCK // act.shape[1])
    P = sp.vstack([sp.kron(p1d[0][s:s + step], layer, format="csr")[
        np.flatnonzero(act[s:s + step].ravel())] for s in range(0, shape[0], step)],
        format="csr")
    m = P.shape[0]
    used = np.bincount(P.indices, minlength=P.shape[1]) > 0
    renumber = np.cumsum(used) - 1
    P = sp.csr_matrix((P.data, renumber[P.indices], P.indptr), shape=(m, int(used.sum())))
    return P, used.reshape(cshape)


def geometric_hierarchy(A: sp.csr_matrix, active: np.ndarray, *, max_coarse: int = 400,
                        smoothing: str = "forward-backward") -> VCycle:
    """The :class:`VCycle` of :func:`prolongation` and Galerkin products on ``active``."""
    if A.shape[0] != int(active.sum()):
        raise ValueError(f"matrix has {A.shape[0]} rows, mask {int(active.sum())} points")
    levels = []
    A = sp.csr_matrix(A)
    while A.shape[0] > max_coarse:
        P, coarse = prolongation(active)
        if P.shape[1] > 0.7 * P.shape[0]:  # the grid no longer coarsens
            break
        R = P.T.tocsr()
        levels.append((A, P, R))
        A = (R @ A @ P).tocsr()
        active = coarse
    return VCycle(levels, A, smoothing)


def amg_hierarchy(A: sp.csr_matrix, active: np.ndarray | None = None, *,
                  smoothing: str = "forward-backward", coarsening: str = "RS",
                  coarse_dtype=np.float64, prolongations: list | None = None):
    """Multigrid V-cycle (:class:`VCycle`) for a block: geometric Galerkin multigrid when
    the block's point-grid mask ``active`` is known, else the levels of classical
    Ruge-Stueben AMG (:mod:`.classical`).  ``smoothing``: see
    :data:`SWEEPS`; "forward-backward" costs least per digit for the Stokes blocks and the
    convection-dominated oxygen Jacobians, "symmetric" needs fewer GMRES iterations for the
    diffusion-dominated oxygen solves (docs/solver-notes.md).  ``coarsening``: the C/F
    splitting of :func:`.classical.ruge_stuben_levels`, "RS" (classical Ruge-Stueben) or
    "PMIS" (fewer coarse points, smaller coarse operators; the Newton steps on the limited
    flux); ``coarse_dtype``: the AMG levels' precision below the finest; ``prolongations``:
    the P_l of an earlier classical hierarchy, kept (:func:`.classical.galerkin_levels`)."""
    if active is not None:
        return geometric_hierarchy(A, active, smoothing=smoothing)
    if prolongations is not None:  # an earlier hierarchy's coarse spaces, A's operators
        levels, coarse = galerkin_levels(A, prolongations, coarse_dtype)
    else:
        levels, coarse = ruge_stuben_levels(A, coarsening, coarse_dtype)
    return VCycle(levels, coarse, smoothing)
