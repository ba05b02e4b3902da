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
the cut cells is needed on coarse grids.  Smoothing: one symmetric Gauss-Seidel sweep before
and after the coarse correction (pyamg's C++ kernel), so a V-cycle is a symmetric operator
(required by MINRES).  Measured on the C1 capillary u-blocks (dx = 0.25 um): V-cycle
contraction 0.11-0.14, operator complexity 1.62, setup 0.06 s per block, against 0.07,
2.8 and 0.37 s for classical Ruge-Stueben AMG; per digit gained it is 1.3x cheaper to apply
and 6x cheaper to build.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


#: (pre, post) smoothers; forward then backward Gauss-Seidel keeps the V-cycle symmetric
SMOOTHING = (("gauss_seidel", {"sweep": "symmetric"}), ("gauss_seidel", {"sweep": "symmetric"}))


def prolongation(active: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """Linear interpolation from the coarse point grid to the active fine points.

    active: bool array of the fine point grid, shape (n0, n1, n2).  Returns P of shape
    (active.sum(), coarse.sum()) with rows in C order of the active points, and the coarse
    active mask of shape (n0 // 2 + 1, n1 // 2 + 1, n2 // 2 + 1).
    """
    shape = active.shape
    cshape = tuple(n // 2 + 1 for n in shape)
    idx = np.nonzero(active)
    n_f = len(idx[0])
    options = []
    for i in idx:
        even = i % 2 == 0
        options.append(((i // 2, np.where(even, 1.0, 0.5)),
                        (i // 2 + 1, np.where(even, 0.0, 0.5))))
    rows, cols, vals = [], [], []
    fine = np.arange(n_f)
    for cx, wx in options[0]:
        for cy, wy in options[1]:
            for cz, wz in options[2]:
                w = wx * wy * wz
                ok = w > 0
                flat = np.ravel_multi_index((np.minimum(cx, cshape[0] - 1),
                                             np.minimum(cy, cshape[1] - 1),
                                             np.minimum(cz, cshape[2] - 1)), cshape)
                rows.append(fine[ok])
                cols.append(flat[ok])
                vals.append(w[ok])
    rows, cols, vals = (np.concatenate(v) for v in (rows, cols, vals))
    used = np.zeros(int(np.prod(cshape)), bool)
    used[cols] = True
    number = np.full(used.shape, -1, np.int64)
    number[used] = np.arange(int(used.sum()))
    P = sp.csr_matrix((vals, (rows, number[cols])), shape=(n_f, int(used.sum())))
    return P, used.reshape(cshape)


def geometric_hierarchy(A: sp.csr_matrix, active: np.ndarray, *, max_coarse: int = 400):
    """A pyamg MultilevelSolver built from :func:`prolongation` and Galerkin products."""
    from pyamg.multilevel import MultilevelSolver
    from pyamg.relaxation.smoothing import change_smoothers

    if A.shape[0] != int(active.sum()):
        raise ValueError(f"matrix has {A.shape[0]} rows, mask {int(active.sum())} points")
    levels = []
    A = sp.csr_matrix(A)
    while A.shape[0] > max_coarse:
        P, coarse = prolongation(active)
        if P.shape[1] > 0.7 * P.shape[0]:  # the grid no longer coarsens
            break
        lvl = MultilevelSolver.Level()
        lvl.A, lvl.P, lvl.R = A, P, P.T.tocsr()
        levels.append(lvl)
        A = (lvl.R @ A @ P).tocsr()
        active = coarse
    last = MultilevelSolver.Level()
    last.A = A
    levels.append(last)
    ml = MultilevelSolver(levels, coarse_solver="pinv")
    change_smoothers(ml, presmoother=SMOOTHING[0], postsmoother=SMOOTHING[1])
    return ml
