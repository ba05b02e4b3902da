"""The setup of classical (Ruge-Stueben) AMG levels: pyamg's ``ruge_stuben_solver`` setup,
from pyamg's C++ kernels (``pyamg.amg_core``), with fewer temporary copies of each level's
matrices.

Per level, for A_l (CSR, sorted indices):

    strength   S = {(i, j): |a_ij| >= theta max_{k != i} |a_ik|} plus the diagonal (pyamg's
               ``classical_strength_of_connection``, norm "abs", theta = ``RS_THETA``)
    splitting  C/F points from S without its diagonal: classical Ruge-Stueben (first pass)
               or PMIS (De Sterck, Yang & Heys 2006): the maximal independent set of the
               graph S + S^T with the weights (number of points that depend strongly on
               i) + U(0, 1) drawn from numpy's global generator
    interpolation  modified classical interpolation (De Sterck et al. 2008, eq. 9) on the
               strong couplings, strong F-F couplings without a common C point removed
    coarse     A_{l+1} = P^T A_l P

pyamg's Python wrappers of these steps copy each level's strength matrix several times
(its absolute values, the values scaled by each row's largest one, a copy for the
interpolation, A's values multiplied into it): on the oxygen Newton steps' preconditioning
matrix (half Y-vein, 50 um) the setup's temporaries reached 0.1 kB per fine row above the
levels it keeps, 0.02 kB here.  The strength matrix is formed once and holds A's own
values at the strong entries: that is the matrix pyamg's interpolation forms (its strength
values are used only for their pattern, zero entries dropped).  The levels are pyamg's:
the same C/F splittings on every level, the finest level's interpolation to the last bit;
the coarse operators are kept with sorted column indices (pyamg keeps the order the
Galerkin product leaves, and the interpolation sums each row in its matrix's order), so
below the finest level the operators agree to rounding (tests/linalg).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .buffers import take_arrays

#: pyamg's ruge_stuben_solver defaults (all but the C/F splitting, which the caller picks)
RS_THETA = 0.25  # classical strength of connection threshold
RS_MAX_COARSE = 400
RS_MAX_LEVELS = 30
PMIS_SEED = 20261217  # PMIS breaks ties by random weights: a fixed seed, the same levels


def strength(A: sp.csr_matrix, theta: float = RS_THETA) -> sp.csr_matrix:
    """The strong entries of A and its diagonal, with A's values, zeros dropped (module
    docstring)."""
    from pyamg import amg_core

    n = A.shape[0]
    Sp, Sj, Sx = np.empty_like(A.indptr), np.empty_like(A.indices), np.empty_like(A.data)
    amg_core.classical_strength_of_connection_abs(n, theta, A.indptr, A.indices, A.data,
                                                  Sp, Sj, Sx)
    nnz = int(Sp[-1])
    try:
        Sj.resize(nnz)  # in place (realloc): nothing else refers to these arrays
        Sx.resize(nnz)
    except ValueError:  # a tracer or profiler refers to them (buffers)
        Sj, Sx = Sj[:nnz].copy(), Sx[:nnz].copy()
    S = sp.csr_matrix((Sx, Sj, Sp), shape=A.shape)
    del Sp, Sj, Sx
    return _without_zeros(S)


def _kept_indptr(indptr: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """The row pointer of a CSR matrix's entries ``keep`` (bool per entry)."""
    kept = np.zeros(len(keep) + 1, indptr.dtype)
    np.cumsum(keep, out=kept[1:])
    return kept[indptr]


def _without_zeros(S: sp.csr_matrix) -> sp.csr_matrix:
    """S with its zero entries removed, in S's own arrays (S is consumed)."""
    Sp, Sj, Sx = take_arrays(S)
    keep = Sx != 0
    if not keep.all():
        Sp = _kept_indptr(Sp, keep)
        m = int(Sp[-1])
        Sj[:m], Sx[:m] = Sj[keep], Sx[keep]
        del keep
        try:
            Sj.resize(m)  # in place: S handed its arrays over
            Sx.resize(m)
        except ValueError:  # a tracer or profiler refers to them (buffers)
            Sj, Sx = Sj[:m].copy(), Sx[:m].copy()
    return sp.csr_matrix((Sx, Sj, Sp), shape=S.shape)


def _off_diagonal_pattern(S: sp.csr_matrix) -> sp.csr_matrix:
    """S's pattern without its diagonal (8-bit ones)."""
    rows = np.repeat(np.arange(S.shape[0], dtype=S.indices.dtype), np.diff(S.indptr))
    off = S.indices != rows
    del rows
    indices = S.indices[off]
    return sp.csr_matrix((np.ones(len(indices), np.int8), indices,
                          _kept_indptr(S.indptr, off)), shape=S.shape)


def split_rs(S: sp.csr_matrix) -> np.ndarray:
    """Ruge-Stueben C/F splitting (first pass; 1 = C point) of the strength matrix S."""
    from pyamg import amg_core

    S = _off_diagonal_pattern(S)
    T = S.T.tocsr()
    splitting = np.empty(S.shape[0], dtype=S.indptr.dtype)
    influence = np.zeros(S.shape[0], dtype=S.indptr.dtype)
    amg_core.rs_cf_splitting(S.shape[0], S.indptr, S.indices, T.indptr, T.indices,
                             influence, splitting)
    return splitting


def split_pmis(S: sp.csr_matrix, rng) -> np.ndarray:
    """PMIS C/F splitting (1 = C point) of the strength matrix S: its tie-breaking weights
    one draw of ``rng.random(n)`` per call (``rng`` a numpy Generator or RandomState; pyamg
    draws them from numpy's global state)."""
    from pyamg import amg_core

    S = _off_diagonal_pattern(S)
    n = S.shape[0]
    weights = np.bincount(S.indices, minlength=n) + rng.random(n)
    G = S + S.T.tocsr()  # the symmetric graph (8-bit values: at most 2)
    del S
    mis = np.full(n, -1, dtype=G.indptr.dtype)
    amg_core.maximal_independent_set_parallel(n, G.indptr, G.indices, -1, 1, 0, mis,
                                              weights, -1)
    mis[np.diff(G.indptr) == 0] = 0  # a point with no strong couplings is an F point
    return mis


def interpolation(A: sp.csr_matrix, S: sp.csr_matrix, splitting: np.ndarray) -> sp.csr_matrix:
    """Modified classical interpolation from the C points of ``splitting`` on the strong
    couplings S (which holds A's values; S is consumed)."""
    from pyamg import amg_core

    n = A.shape[0]
    amg_core.remove_strong_FF_connections(n, S.indptr, S.indices, S.data, splitting)
    S = _without_zeros(S)
    P_indptr = np.empty_like(A.indptr)
    amg_core.rs_classical_interpolation_pass1(n, S.indptr, S.indices, splitting, P_indptr)
    nnz = int(P_indptr[-1])
    P_indices, P_data = np.empty(nnz, dtype=P_indptr.dtype), np.empty(nnz, dtype=A.dtype)
    amg_core.rs_classical_interpolation_pass2(n, A.indptr, A.indices, A.data, S.indptr,
                                              S.indices, S.data, splitting, P_indptr,
                                              P_indices, P_data, True)
    return sp.csr_matrix((P_data, P_indices, P_indptr), shape=(n, int(np.sum(splitting))))


def ruge_stuben_levels(A: sp.csr_matrix, coarsening: str = "RS", coarse_dtype=np.float64,
                       rng=None):
    """The levels of classical AMG for A (module docstring), coarsened until
    ``RS_MAX_COARSE`` points or ``RS_MAX_LEVELS`` levels, with the C/F splitting
    ``coarsening`` ("RS" or "PMIS").  PMIS's random draws come from a generator of its own
    seeded with ``PMIS_SEED`` (or ``rng``; numpy's global state is not touched), so the same
    matrix gives the same levels in every run.  ``coarse_dtype``: the precision the levels
    below the finest are kept in
    (each set up in float64, then converted: float32 halves their values' storage, for a
    preconditioner whose own accuracy is far coarser than float32's).  Returns ([(A_l,
    P_l, None), ...], the coarsest operator) for :class:`~fvsolver.linalg.multigrid.VCycle`
    (R_l = P_l^T, applied as P_l's transpose)."""
    # a generator of its own: numpy's legacy Mersenne Twister (RandomState) seeded with
    # PMIS_SEED draws what the global np.random.seed(PMIS_SEED) did before, so the PMIS
    # levels and every iteration count that depends on them stay as they were (a PCG64
    # Generator moved the 100 um half Y-vein's smooth-limiter Newton from 13 to 11 steps)
    rng = np.random.RandomState(PMIS_SEED) if rng is None else rng
    splitters = {"RS": split_rs, "PMIS": lambda S: split_pmis(S, rng)}
    if coarsening not in splitters:
        raise ValueError(f"coarsening must be one of {sorted(splitters)}, not {coarsening!r}")
    A = sp.csr_matrix(A)
    A.sort_indices()
    levels = []
    while len(levels) + 1 < RS_MAX_LEVELS and A.shape[0] > RS_MAX_COARSE:
        S = strength(A)
        splitting = splitters[coarsening](S)
        n_coarse = int(np.sum(splitting))  # splitting: 1 for a coarse point
        if n_coarse in (0, len(splitting)):
            break
        P = interpolation(A, S, splitting)
        del S, splitting
        A = _add_level(levels, A, P, coarse_dtype)
    return levels, A.astype(coarse_dtype, copy=False) if levels else A


def _add_level(levels: list, A: sp.csr_matrix, P: sp.csr_matrix, coarse_dtype):
    """Append the level (A, P) (below the finest one in ``coarse_dtype``) and return the
    next level's operator P^T A P (CSR, sorted indices)."""
    coarse = P.T.tocsr() @ A @ P
    if levels:  # below the finest level: A_l and P_l in coarse_dtype
        A, P = A.astype(coarse_dtype, copy=False), P.astype(coarse_dtype, copy=False)
    levels.append((A, P, None))
    coarse = sp.csr_matrix(coarse)
    coarse.sort_indices()
    return coarse


def galerkin_levels(A: sp.csr_matrix, prolongations: list, coarse_dtype=np.float64):
    """Levels for A on the coarse spaces of an earlier hierarchy: its prolongations P_l
    kept (the C/F splittings and interpolation weights of the matrix it was built for),
    only the coarse operators A_{l+1} = P_l^T A_l P_l formed again for A.  The same return
    as :func:`ruge_stuben_levels`; the Galerkin products are about half a build's time."""
    A = sp.csr_matrix(A)
    A.sort_indices()
    levels = []
    for P in prolongations:
        A = _add_level(levels, A, P.astype(A.dtype, copy=False), coarse_dtype)
    return levels, A.astype(coarse_dtype, copy=False) if levels else A
