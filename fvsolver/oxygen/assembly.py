"""The discrete oxygen balance: its matrices, right-hand side and residual.

Per control volume i (:mod:`.mesh`), with q = F(c) the O2 carried per blood volume
(:mod:`.blood`; q = c for plasma only) and D_eff = (1 - h) D,

    R_i(c) = sum_faces J_f  +  k_i V c_i  -  b_i,
    J_f    = D_eff g_f (c_P - c_N)  +  a_f q_P - b_f q_N  [ + limited part ]

with the convective weights (a, b) and limiter of the scheme (:mod:`.schemes`), and the
boundary faces of :mod:`.mesh`: body j's c = v_j c_in at its true surface (D_eff g (c_P -
v_j c_in) leaves; v_j = 0 for a robot), inlet / box Dirichlet at h/2 (D_eff g (c_P - w c_in),
w = 1 but for an exact far field, and the convective inflow F q(c_in)), outlet
outflow F q(c_P), walls zero flux.  In matrix form

    R(c) = C q + L c + K c - b  [ + T(q) ],

C the convection on q (with the outlet outflow), L the diffusion on c (with the robot and
Dirichlet conductances), K = diag(k V) the distributed sink, T the limited correction.  A
scheme whose weights hold only for q = c (``linear_only``) has its convection folded into L
(C = 0).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.sparse as sp

from .faceblocks import add_counts, face_blocks
from .mesh import OxygenMesh, dir_inflow, index_dtype
from .schemes import Scheme, limited_correction, limited_jacobian

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FacePattern:
    """The sparsity pattern the interior faces give a matrix (rows P and N of every face,
    and the whole diagonal; CSR with sorted, 32-bit column indices), with the position of
    each diagonal entry in its data array and, per face, the rank of its two off-diagonal
    entries within their rows (8-bit: a position is the row's start plus the rank; 2 B per
    face instead of two 4-byte positions)."""
    indptr: np.ndarray
    indices: np.ndarray
    diag: np.ndarray  # position of (i, i), per cell
    rank_pn: np.ndarray  # per interior face: (P, N)'s place in row P
    rank_np: np.ndarray  # (N, P)'s place in row N

    @property
    def n(self) -> int:
        return len(self.indptr) - 1

    @property
    def nnz(self) -> int:
        return len(self.indices)

    def matrix(self, data: np.ndarray) -> sp.csr_matrix:
        """The matrix with these values (the pattern's index arrays shared, not copied)."""
        return sp.csr_matrix((data, self.indices, self.indptr), shape=(self.n, self.n))

    def face_positions(self, s: slice, P: np.ndarray, N: np.ndarray) -> tuple:
        """Positions of the entries (P, N) and (N, P) of the faces ``s`` (P, N their cells)
        in the data array."""
        return (self.indptr[P] + self.rank_pn[s].astype(self.indptr.dtype),
                self.indptr[N] + self.rank_np[s].astype(self.indptr.dtype))


def _ranks(indptr, indices, longest: int, rows, cols) -> np.ndarray:
    """The place of each entry (rows[k], cols[k]), which is in the pattern, within its row:
    the number of the row's columns below cols[k] (one vectorised comparison per place of
    the ``longest`` row)."""
    start = indptr[rows].astype(np.int64)
    length = indptr[rows + 1] - start
    rank = np.zeros(len(rows), np.int64)
    for k in range(longest):
        inside = k < length
        rank += inside & (indices[np.where(inside, start + k, 0)] < cols)
    return rank


def face_pattern(mesh: OxygenMesh) -> FacePattern:
    """:class:`FacePattern` of the mesh's interior faces (two faces joining the same pair
    of control volumes, where cells were merged, share their entries)."""
    n = mesh.n
    cells = np.arange(n, dtype=mesh.P.dtype)
    rows = np.concatenate([mesh.P, mesh.N, cells])
    cols = np.concatenate([mesh.N, mesh.P, cells])
    # scipy's COO -> CSR: a counting sort by row, then each row's few columns sorted and
    # merged (a global sort or hash of the 7 n keys took 5 s at 1e6 cells)
    M = sp.coo_matrix((np.ones(len(rows), np.int8), (rows, cols)), shape=(n, n)).tocsr()
    del rows, cols
    M.sum_duplicates()
    idx = index_dtype(max(n, M.nnz))
    indptr, indices = M.indptr.astype(idx, copy=False), M.indices.astype(idx, copy=False)
    del M
    longest = int(np.diff(indptr).max(initial=0))
    rank_type = np.int8 if longest < 128 else np.int32
    diag = (indptr[:-1] + _ranks(indptr, indices, longest, cells, cells)).astype(idx)
    return FacePattern(indptr, indices, diag,
                       _ranks(indptr, indices, longest, mesh.P, mesh.N).astype(rank_type),
                       _ranks(indptr, indices, longest, mesh.N, mesh.P).astype(rank_type))


@dataclass(frozen=True)
class OxygenSystem:
    """The discrete balance of the module docstring, kept as the faces' coefficients (the
    mesh's g and F, the scheme's weights) and per-cell terms, not as matrices: R(c) and the
    Jacobian are formed face by face (C and L as matrices: :meth:`matrices`).  The two
    matrices' values were 0.3 kB per cell of the oxygen stage's peak beside the mesh's
    own copy of the same face data."""
    mesh: OxygenMesh = field(repr=False, compare=False)
    pattern: FacePattern = field(repr=False, compare=False)
    K: np.ndarray  # sink k V per cell, shape (n,)
    b: np.ndarray  # Dirichlet data and convective inflow, shape (n,)
    dead: np.ndarray  # bool (n,): cells in pockets with no boundary data (c held at 0)
    scheme: Scheme
    q_inlet: float | None  # q(c_in) on the inlet plane (the TVD ghost value), None: no inlet
    D_eff: float  # (1 - h) D [m^2/s]
    # face matrices added to C and L (:meth:`with_faces`), values on the pattern, or None
    extra_C: np.ndarray | None = None
    extra_L: np.ndarray | None = None

    @property
    def diag_L(self) -> np.ndarray:
        """The robot and Dirichlet faces' conductances D_eff g per cell (acting on c)."""
        m = self.mesh
        return (np.bincount(m.robot_cell, self.D_eff * m.robot_g, m.n)
                + np.bincount(m.dir_cell, self.D_eff * m.dir_g, m.n))

    @property
    def diag_C(self) -> np.ndarray:
        """The outlet faces' outflow F per cell (acting on q)."""
        return np.bincount(self.mesh.out_cell, self.mesh.out_F, self.mesh.n)

    @property
    def diag_pos(self) -> np.ndarray:
        """Positions of the diagonal in a Jacobian's data array (:meth:`jacobian`)."""
        return self.pattern.diag

    def _blocks(self):
        """(slice, G, a, b) per block of interior faces: D_eff g and the scheme's weights."""
        mesh = self.mesh
        for s, _, F in face_blocks(mesh, mesh.F):
            G = self.D_eff * mesh.g[s]
            yield (s, G, *self.scheme.weights(G, F))

    def _unlimited_fluxes(self, c: np.ndarray, q: np.ndarray) -> np.ndarray:
        """D_eff g (c_P - c_N) + a q_P - b q_N per interior face."""
        P, N = self.mesh.P, self.mesh.N
        J = np.empty(len(P))
        for s, G, a, b in self._blocks():
            Ps, Ns = P[s], N[s]
            J[s] = G * (c[Ps] - c[Ns]) + a * q[Ps] - b * q[Ns]
        return J

    def _face_data(self, weights, diag: np.ndarray) -> np.ndarray:
        """The data array, on the faces' pattern, of the matrix with w_P x_P - w_N x_N in
        row P and -w_P x_P + w_N x_N in row N of every interior face, (w_P, w_N) =
        ``weights(s, G, a, b)`` per block of faces, plus ``diag`` on the diagonal (which is
        added to)."""
        mesh, pat = self.mesh, self.pattern
        data = np.zeros(pat.nnz)
        for s, G, a, b in self._blocks():
            w_P, w_N = weights(s, G, a, b)
            Ps, Ns = mesh.P[s], mesh.N[s]
            pn, np_ = pat.face_positions(s, Ps, Ns)
            np.add.at(data, pn, -w_N)
            np.add.at(data, np_, -w_P)
            add_counts(diag, Ps, w_P)
            add_counts(diag, Ns, w_N)
        data[pat.diag] += diag
        return data

    def _fluxes(self, mesh: OxygenMesh, c: np.ndarray, q: np.ndarray) -> np.ndarray:
        """J_f per interior face for c and q = F(c) (a ``linear_only`` scheme's weights act
        on c)."""
        J = self._unlimited_fluxes(c, c if self.scheme.linear_only else q)
        if self.scheme.limited:
            J += limited_correction(self.scheme, q, mesh, mesh.F, self.q_inlet)
        return J

    def face_fluxes(self, mesh: OxygenMesh, blood, c: np.ndarray) -> np.ndarray:
        """J_f of every interior face, P -> N [c m^3/s]: the discrete flux of the module
        docstring, the one the balance conserves."""
        return self._fluxes(mesh, c, blood.F(c))

    def residual(self, mesh: OxygenMesh, blood, c: np.ndarray) -> np.ndarray:
        """R(c) of the module docstring (dead cells: R = c), face by face: R_i = the sum of
        +-J_f over i's faces + (robot/Dirichlet conductance + k_i V_i) c_i + (outflow) q_i
        - b_i."""
        q = blood.F(c)
        J = self._fluxes(mesh, c, q)
        n = mesh.n
        r = np.bincount(mesh.P, J, n)
        r -= np.bincount(mesh.N, J, n)
        del J
        r += (self.diag_L + self.K) * c + self.diag_C * (c if self.scheme.linear_only else q)
        r -= self.b
        if self.extra_C is not None:
            r += self.pattern.matrix(self.extra_C) @ q + self.pattern.matrix(self.extra_L) @ c
        r[self.dead] = c[self.dead]
        return r

    def limited_jacobian(self, mesh: OxygenMesh, blood, c: np.ndarray) -> sp.csr_matrix:
        """d/dc of the limited part T(q(c)): T'(q) diag(F'(c)) (:func:`.schemes.limited_jacobian`;
        the Newton tail of the iteration adds it to :meth:`jacobian`)."""
        return limited_jacobian(self.scheme, blood.F(c), mesh, mesh.F, self.q_inlet,
                                col_scale=blood.dF(c))

    def jacobian(self, blood, c: np.ndarray | None = None) -> sp.csr_matrix:
        """dR/dc without the limited part: C diag(F'(c)) + L + K (c None: plasma, F' = 1);
        dead rows are the identity.  Formed face by face on the faces' pattern (whose index
        arrays every Jacobian shares):

            J[P, N] = -(G + b F'(c_N)),   J[N, P] = -(G + a F'(c_P)),
            J[i, i] = the sum of G + a F'(c_P) over the faces where i is P and of
                      G + b F'(c_N) where it is N, + robot/Dirichlet conductance
                      + outflow F'(c_i) + k_i V_i."""
        dF = None if (c is None or self.scheme.linear_only) else blood.dF(c)
        P, N = self.mesh.P, self.mesh.N
        diag = self.diag_L + self.K + (self.diag_C if dF is None else self.diag_C * dF)
        if dF is None:
            data = self._face_data(lambda s, G, a, b: (G + a, G + b), diag)
        else:
            data = self._face_data(lambda s, G, a, b: (G + a * dF[P[s]], G + b * dF[N[s]]),
                                   diag)
        pat = self.pattern
        if self.extra_C is not None:
            data += self.extra_L + (self.extra_C if dF is None
                                    else self.extra_C * dF[pat.indices])
        if self.dead.any():
            data[np.repeat(self.dead, np.diff(pat.indptr))] = 0.0
            data[pat.diag[self.dead]] = 1.0
        return pat.matrix(data)

    def matrices(self) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        """C and L of the module docstring as matrices on the faces' pattern, with
        :meth:`with_faces`'s (C = 0 for a ``linear_only`` scheme, whose convection is in
        L).  Not used by the solvers (they work face by face)."""
        if self.scheme.linear_only:
            C = np.zeros(self.pattern.nnz)
            L = self._face_data(lambda s, G, a, b: (G + a, G + b), self.diag_L + self.diag_C)
        else:
            C = self._face_data(lambda s, G, a, b: (a, b), self.diag_C)
            L = self._face_data(lambda s, G, a, b: (G, G), self.diag_L)
        if self.extra_C is not None:
            C += self.extra_C
            L += self.extra_L
        return self.pattern.matrix(C), self.pattern.matrix(L)

    def with_faces(self, dC: sp.csr_matrix, dL: sp.csr_matrix) -> "OxygenSystem":
        """This system with face matrices of the same mesh (:func:`face_matrix`) added to C
        and L (ValueError if they reach outside the faces' pattern)."""
        def values(M, kept):
            v = on_pattern(self.pattern, M)
            return v if kept is None else kept + v

        return replace(self, extra_C=values(dC, self.extra_C), extra_L=values(dL, self.extra_L))


def on_pattern(pattern: FacePattern, M) -> np.ndarray:
    """M's values in the data order of ``pattern`` (ValueError if M has an entry outside
    it)."""
    M = sp.csr_matrix(M, copy=True)
    M.sum_duplicates()
    n = pattern.n
    keys = np.repeat(np.arange(n, dtype=np.int64), np.diff(M.indptr)) * n + M.indices
    pkeys = np.repeat(np.arange(n, dtype=np.int64), np.diff(pattern.indptr)) * n \
        + pattern.indices
    pos = np.minimum(np.searchsorted(pkeys, keys), max(len(pkeys) - 1, 0))
    if len(keys) and not np.array_equal(pkeys[pos], keys):
        raise ValueError("matrix does not have the system's sparsity pattern")
    out = np.zeros(len(pkeys))
    out[pos] = M.data
    return out


def face_matrix(mesh: OxygenMesh, a, b, extra_diag) -> sp.csr_matrix:
    """Per interior face P -> N: row P gets +a x_P - b x_N, row N gets -a x_P + b x_N."""
    n, P, N = mesh.n, mesh.P, mesh.N
    diag = np.bincount(P, a, n) + np.bincount(N, b, n) + extra_diag
    rows = np.concatenate([P, N, np.arange(n)])
    cols = np.concatenate([N, P, np.arange(n)])
    return sp.csr_matrix((np.concatenate([-b, -a, diag]), (rows, cols)), shape=(n, n))


def assemble(mesh: OxygenMesh, scheme: Scheme, D_eff: float, blood, c_bnd: float,
             K: np.ndarray, open_ends: bool, open_cells: np.ndarray | None = None
             ) -> OxygenSystem:
    """C, L, K, b of the module docstring for the boundary value ``c_bnd``.  A pocket (a
    connected component of the interior faces) with no boundary data is held at c = 0;
    ``open_cells`` (bool per cell) marks cells whose component continues beyond the mesh
    (a PETSc rank's slab: its ghost layers next to the neighbours' slabs), never a
    pocket."""
    n = mesh.n
    q_bnd = float(blood.F(np.float64(c_bnd)))
    rhs = (np.bincount(mesh.dir_cell, D_eff * mesh.dir_g * mesh.dir_w * c_bnd, n)
           + np.bincount(mesh.dir_cell, dir_inflow(mesh, blood, c_bnd), n)
           + np.bincount(mesh.robot_cell, D_eff * mesh.robot_g * mesh.robot_c * c_bnd, n))
    # pockets with no boundary data have a singular operator: fix c = 0 there
    labels = mesh.component
    has_bc = np.zeros(int(labels.max()) + 1 if n else 0, bool)
    has_bc[labels[mesh.robot_cell]] = True
    has_bc[labels[mesh.dir_cell]] = True
    if open_cells is not None:
        has_bc[labels[open_cells]] = True
    dead = ~has_bc[labels]
    if dead.any():
        log.info("oxygen: %d cells in pockets without boundary data are held at c = 0",
                 int(dead.sum()))
    return OxygenSystem(mesh, face_pattern(mesh), K, rhs, dead, scheme,
                        q_bnd if open_ends else None, D_eff)
