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
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

from .mesh import OxygenMesh
from .schemes import Scheme, limited_correction, limited_jacobian

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class OxygenSystem:
    C: sp.csr_matrix  # convection acting on q = F(c), shape (n, n)
    L: sp.csr_matrix  # diffusion acting on c, shape (n, n)
    K: np.ndarray  # sink k V per cell, shape (n,)
    b: np.ndarray  # Dirichlet data and convective inflow, shape (n,)
    dead: np.ndarray  # bool (n,): cells in pockets with no boundary data (c held at 0)
    scheme: Scheme
    q_inlet: float | None  # q(c_in) on the inlet plane (the TVD ghost value), None: no inlet
    D_eff: float  # (1 - h) D [m^2/s]
    diag_pos: np.ndarray  # positions of the diagonal in L.data (the pattern C shares)

    def residual(self, mesh: OxygenMesh, blood, c: np.ndarray) -> np.ndarray:
        """R(c) of the module docstring (dead cells: R = c)."""
        q = blood.F(c)
        r = self.C @ q + self.L @ c + self.K * c - self.b
        if self.scheme.limited:
            corr = limited_correction(self.scheme, q, mesh, mesh.F, self.q_inlet)
            r += np.bincount(mesh.P, corr, mesh.n) - np.bincount(mesh.N, corr, mesh.n)
        r[self.dead] = c[self.dead]
        return r

    def face_fluxes(self, mesh: OxygenMesh, blood, c: np.ndarray) -> np.ndarray:
        """J_f of every interior face, P -> N [c m^3/s]: the discrete flux of the module
        docstring, the one the balance conserves."""
        q = blood.F(c)
        G = self.D_eff * mesh.g
        a, b = self.scheme.weights(G, mesh.F)
        J = G * (c[mesh.P] - c[mesh.N]) + a * q[mesh.P] - b * q[mesh.N]
        if self.scheme.limited:
            J += limited_correction(self.scheme, q, mesh, mesh.F, self.q_inlet)
        return J

    def limited_jacobian(self, mesh: OxygenMesh, blood, c: np.ndarray) -> sp.csr_matrix:
        """d/dc of the limited part T(q(c)): T'(q) diag(F'(c)) (:func:`.schemes.limited_jacobian`;
        the Newton tail of the iteration adds it to :meth:`jacobian`)."""
        return limited_jacobian(self.scheme, blood.F(c), mesh, mesh.F, self.q_inlet,
                                col_scale=blood.dF(c))

    def jacobian(self, blood, c: np.ndarray | None = None) -> sp.csr_matrix:
        """dR/dc without the limited part: C diag(F'(c)) + L + K (c None: plasma, F' = 1);
        dead rows are the identity.

        C and L share one sparsity pattern (the same faces; :func:`assemble` and
        :meth:`with_faces` keep it), so J is one new data array on it, J_ij = C_ij F'(c_j)
        + L_ij (+ k_i V_i on the diagonal): no intermediate sparse products or sums."""
        L, C = self.L, self.C
        data = L.data.copy()
        if C.nnz:
            data += C.data if c is None else C.data * blood.dF(c)[L.indices]
        data[self.diag_pos] += self.K
        if self.dead.any():
            data[np.repeat(self.dead, np.diff(L.indptr))] = 0.0
            data[self.diag_pos[self.dead]] = 1.0
        # L's index arrays are shared, not copied (nothing changes a Jacobian's pattern)
        return sp.csr_matrix((data, L.indices, L.indptr), shape=L.shape)

    def with_faces(self, dC: sp.csr_matrix, dL: sp.csr_matrix) -> "OxygenSystem":
        """This system with face matrices of the same mesh (:func:`face_matrix`) added to C
        and L, on the shared pattern."""
        C = self.C.data if self.C.nnz else 0.0
        return replace(self, C=on_pattern(self.L, C + on_pattern(self.L, dC).data),
                       L=on_pattern(self.L, self.L.data + on_pattern(self.L, dL).data))


def on_pattern(L: sp.csr_matrix, M) -> sp.csr_matrix:
    """A matrix on L's sparsity pattern (its index arrays shared): M's values, M either a
    data array in L's order or a matrix with L's pattern (ValueError if not)."""
    if sp.issparse(M):
        if not (np.array_equal(M.indptr, L.indptr) and np.array_equal(M.indices, L.indices)):
            raise ValueError("matrix does not have the system's sparsity pattern")
        M = M.data
    return sp.csr_matrix((M, L.indices, L.indptr), shape=L.shape)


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
    G = D_eff * mesh.g
    a, b = scheme.weights(G, mesh.F)
    diag_L = (np.bincount(mesh.robot_cell, D_eff * mesh.robot_g, n)
              + np.bincount(mesh.dir_cell, D_eff * mesh.dir_g, n))
    diag_C = np.bincount(mesh.out_cell, mesh.out_F, n)
    if scheme.linear_only:  # q = c: one matrix on c (one product per residual, one less matrix)
        L = face_matrix(mesh, G + a, G + b, diag_L + diag_C)
        C = sp.csr_matrix((n, n))
    else:
        L = face_matrix(mesh, G, G, diag_L)
        C = on_pattern(L, face_matrix(mesh, a, b, diag_C))  # the same faces, one pattern
    rows_of = np.repeat(np.arange(n), np.diff(L.indptr))
    diag_pos = np.flatnonzero(L.indices == rows_of)
    del rows_of
    q_bnd = float(blood.F(np.float64(c_bnd)))
    rhs = (np.bincount(mesh.dir_cell, D_eff * mesh.dir_g * mesh.dir_w * c_bnd, n)
           + np.bincount(mesh.dir_cell, mesh.dir_F, n) * q_bnd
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
    return OxygenSystem(C, L, K, rhs, dead, scheme, q_bnd if open_ends else None, D_eff,
                        diag_pos)
