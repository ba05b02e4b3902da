"""The matrices of a Newton step on the limited flux: the preconditioning matrix P and the
Jacobian J = J_up + T (J_up the Jacobian without the limited part, T the limited part's),
assembled (the PETSc backend) or applied without assembly (serially).  Why P, and how it is
used: :mod:`.iteration`."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..linalg.buffers import take_arrays


def preconditioning_matrix(J_up: sp.csr_matrix, T: sp.csr_matrix, *,
                           overwrite: bool = False, lumped=None) -> sp.csr_matrix:
    """P = J_up + T_- + diag(T_+ 1) of the module docstring: the limited Jacobian T's
    positive off-diagonal entries moved onto their rows' diagonals, computed as

        P = J_up + min(T, 0) + diag(max(T, 0) 1)

    (a positive diagonal entry of T leaves and comes back).  ``overwrite``: T's values are
    replaced by min(T, 0) in place (no copy of T while J_up, T and J are alive: the
    oxygen stage's peak).  ``lumped``: max(T, 0) 1 when the caller has it."""
    T = T.tocsr()
    if lumped is None:
        lumped = sp.csr_matrix((np.maximum(T.data, 0.0), T.indices, T.indptr),
                               shape=T.shape) @ np.ones(T.shape[1])
    if overwrite:
        np.minimum(T.data, 0.0, out=T.data)
        neg = T
    else:
        neg = sp.csr_matrix((np.minimum(T.data, 0.0), T.indices, T.indptr), shape=T.shape)
    P = (J_up + neg).tocsr()
    del neg
    P.setdiag(P.diagonal() + lumped)  # in place: every diagonal entry is in J_up's pattern
    return P


def newton_matrices(J_up: sp.csr_matrix, T: sp.csr_matrix) -> tuple:
    """J = J_up + T and P (:func:`preconditioning_matrix`) of a Newton step on the limited
    flux; T is overwritten."""
    J = (J_up + T).tocsr()
    return J, preconditioning_matrix(J_up, T, overwrite=True)


ROW_BLOCK = 2 ** 14  # rows per block in newton_operators (its temporaries are block-sized)
PRODUCT_BLOCK = 2 ** 16  # rows per block of T_out's product in J's


class SingleRows:
    """A CSR matrix with float32 values, applied to float64 vectors by blocks of rows: each
    block's values are converted for its product (scipy converts a whole matrix's values to
    the vector's type, a float64 copy of them per product)."""

    def __init__(self, indptr, indices, values, shape, block: int = PRODUCT_BLOCK):
        self.shape = shape
        self.nnz = len(values)
        self.blocks = []
        for r0 in range(0, shape[0], block):
            r1 = min(shape[0], r0 + block)
            a, b = indptr[r0], indptr[r1]
            self.blocks.append((r0, r1, sp.csr_matrix(
                (values[a:b], indices[a:b], indptr[r0:r1 + 1] - a), shape=(r1 - r0, shape[1]))))

    def add_product(self, v: np.ndarray, out: np.ndarray, minus_diagonal: np.ndarray):
        """out += (M - diag(minus_diagonal)) v, block by block."""
        for r0, r1, M in self.blocks:
            out[r0:r1] += M @ v
            out[r0:r1] -= minus_diagonal[r0:r1] * v[r0:r1]


def newton_operators(J_up: sp.csr_matrix, T: sp.csr_matrix) -> tuple:
    """J = J_up + T as an operator that is not assembled, and a preconditioning matrix P on
    J_up's sparsity pattern (its index arrays shared: only J_up's data array is kept, and
    it becomes P's):

        P = J_up + T_in + diag(T_out^+ 1),   J = P + T_out - diag(T_out^+ 1),

    T_in the entries of T in J_up's pattern that are <= 0 or on the diagonal, T_out the
    rest (T's positive off-diagonal entries, and its few negative ones outside the pattern:
    the couplings of the far-upwind cells, 0.02 per row on the half Y-vein), T_out^+ its
    positive entries.  P is :func:`preconditioning_matrix` but for those few negative
    entries (its positive couplings lumped onto the diagonal, row sums kept), and no new
    sparsity pattern is built: beside P only T_out's entries stay through the step's
    Krylov solve, moved to the front of T's own arrays row block by row block and cut to
    size there (no second copy of them while T is alive), their values then kept in
    float32 (:class:`SingleRows`; 0.024 kB per cell of the Krylov solve's peak): J is
    applied with T_out's entries rounded to 2^-24 = 6e-8 of themselves, an inexact Newton
    Jacobian: the forcing terms of :mod:`.iteration` are never below sqrt(0.1 rtol) (3e-6
    at rtol = 1e-10), so the rounding is at most 2 % of the tightest (and the residual the
    iteration judges is exact).  J_up's indices must be sorted (L's are); J_up's data
    is overwritten, and T is consumed (its arrays become T_out's)."""
    from scipy.sparse.linalg import LinearOperator

    T = T.tocsr()
    T.sum_duplicates()  # canonical: sorted, unique entries per row
    if not J_up.has_sorted_indices:
        raise ValueError("J_up needs sorted column indices per row")
    n = T.shape[0]
    t_ptr, t_ind, t_val = take_arrays(T)
    data = J_up.data  # becomes P's
    indptr = np.zeros(n + 1, t_ptr.dtype)  # T_out's
    lumped = np.zeros(n)
    kept = 0  # T_out's entries so far, at the front of t_ind and t_val
    for r0 in range(0, n, ROW_BLOCK):
        r1 = min(n, r0 + ROW_BLOCK)
        t0, t1, l0, l1 = t_ptr[r0], t_ptr[r1], J_up.indptr[r0], J_up.indptr[r1]
        t_rows = np.repeat(np.arange(r0, r1), np.diff(t_ptr[r0:r1 + 1]))
        l_rows = np.repeat(np.arange(r0, r1), np.diff(J_up.indptr[r0:r1 + 1]))
        t_cols, v = t_ind[t0:t1].copy(), t_val[t0:t1].copy()
        l_key = l_rows * n + J_up.indices[l0:l1]
        t_key = t_rows * n + t_cols
        pos = np.minimum(np.searchsorted(l_key, t_key), max(len(l_key) - 1, 0))
        found = l_key[pos] == t_key if len(l_key) else np.zeros(len(t_key), bool)
        del l_key, t_key
        into = found & ((v <= 0) | (t_rows == t_cols))
        data[l0 + pos[into]] += v[into]
        out = ~into
        plus = out & (v > 0)  # off-diagonal: every diagonal entry is in the pattern
        lumped[r0:r1] = np.bincount(t_rows[plus] - r0, v[plus], r1 - r0)
        d = np.flatnonzero(l_rows == J_up.indices[l0:l1])
        data[l0 + d] += lumped[l_rows[d]]
        m = int(out.sum())  # to [kept, kept + m), kept <= t0: no later block's entries
        t_ind[kept:kept + m], t_val[kept:kept + m] = t_cols[out], v[out]
        indptr[r0 + 1:r1 + 1] = kept + np.cumsum(np.bincount(t_rows[out] - r0,
                                                             minlength=r1 - r0))
        kept += m
    del t_ptr
    try:
        t_ind.resize(kept)  # in place (realloc): T handed its arrays over
        t_val.resize(kept)
    except ValueError:  # views of other arrays (a T not built here), or a tracer (buffers)
        t_ind, t_val = t_ind[:kept].copy(), t_val[:kept].copy()
    values = t_val.astype(np.float32)
    del t_val
    T_out = SingleRows(indptr, t_ind, values, T.shape)
    del t_ind, values
    P = J_up

    def matvec(v):
        v = np.ravel(v)
        out = P @ v
        T_out.add_product(v, out, lumped)
        return out

    return LinearOperator(T.shape, matvec=matvec, dtype=float), P
