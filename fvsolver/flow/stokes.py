"""Steady Stokes flow on the voxel grid: staggered (MAC) finite volumes with cut-cell walls.

Unknowns (see :mod:`fvsolver.grid` for the index conventions)
    u_a  on the fluid faces normal to axis a (face centre inside the fluid, phi < 0);
    p    on the pressure cells: cells adjacent to at least one fluid face.

Momentum, at a fluid face f of axis a (divided by the cell volume):

    -mu sum_b (1/h_b) [ (u_{f+b} - u_f)/d_{f,+b} - (u_f - u_{f-b})/d_{f,-b} ] + (p_R - p_L)/h_a = 0

where d_{f,+-b} = h_b when the neighbour face is fluid, and d = theta h_b when the segment to
the neighbour crosses a wall (vessel or robot) at the fraction theta in (0, 1] (found from the
sign change of the geometry's phi).  There u = 0 (no-slip at the *true* wall).  This is the
symmetric cut-cell discretisation of Gibou, Fedkiw, Cheng & Kang (J. Comput. Phys. 176, 2002):
O(h) truncation error in the cut rows, O(h^2) error of the solution, a symmetric positive
definite M-matrix per velocity component.  theta is floored at ``THETA_MIN`` so the matrix
stays bounded (a face within 1e-3 h of the wall then carries ~no flow, as it should).

Open ends (z = z_min inlet, z = z_max outlet; the box sides are walls):
    profile   u_z on the end plane's fluid faces is given (Dirichlet); u_x = u_y = 0 there,
              i.e. a wall-type condition at theta = 1/2 for the cell-centred tangential faces.
    pressure  the end plane's u_z faces are unknowns on half control volumes [0, h_z/2]
              with the do-nothing condition du_z/dz = 0 and p = p_end on the plane:
              (1/2) [-mu lap_xy u_f] - mu (u_{f+z} - u_f)/h_z^2 + (p_0 - p_end)/h_z = 0
              (row scaled by the half volume, which keeps the matrix symmetric);
              tangential components get du/dz = 0 (no contribution).

Mirror plane (``geometry.mirror_y``, a half domain y >= y_0 of a vessel symmetric about
y = y_0): v = 0 on the plane (its faces are not unknowns; the v-faces next to it see that
Dirichlet value at distance h_y), du/dy = dw/dy = 0 (no viscous flux through it for the
tangential components), and no mass flux, so the half domain's solution is exactly the full
domain's restricted to y >= y_0.

Continuity, at a pressure cell c:   sum_faces (+-u_f)/h_a = 0     i.e.  D u = g
with the Dirichlet faces moved to g.  The gradient is exactly G = -D^T, so the system

    [ A    -D^T ] [u]   [f]
    [ -D    0   ] [p] = [-g]

is symmetric indefinite (solved by :func:`fvsolver.linalg.solve_saddle`).  A straight,
robot-free tube is solved exactly by the z-invariant field u_z = w(x, y), linear p, where w
solves the 2-D version of the same operator (:func:`.cross_section.cross_section_profile`):
the inlet profile is the discrete fully developed flow.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..geometry.domain import THETA_MIN

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EndCondition:
    """Condition on an open end: ``kind`` 'profile' (values on the end plane's z-faces, shape
    (nx, ny)) or 'pressure' (``pressure`` on the plane)."""

    kind: str
    values: np.ndarray | None = None
    pressure: float = 0.0


@dataclass(frozen=True)
class StokesSystem:
    """The assembled saddle-point system and the maps back to the grid."""

    A: tuple  # per-component velocity matrices, A[a] shape (n_a, n_a), SPD
    D: sp.csc_matrix  # divergence, shape (n_p, n_u) with n_u = sum n_a, rows per unit volume
    f: np.ndarray  # momentum right-hand side, shape (n_u,)
    g: np.ndarray  # continuity right-hand side D u = g, shape (n_p,)
    face_index: tuple  # per component: flat face-grid indices of the unknowns, shape (n_a,)
    known: tuple  # per component: (flat face indices, values) of Dirichlet faces
    cell_index: np.ndarray  # flat cell indices of the pressure unknowns, shape (n_p,)
    mu: float
    # the in-plane (x, y) part of A[2]'s diagonal, before the half-volume scaling: with A[2]'s
    # in-plane off-diagonals it is mu times the 2-D operator of cross_section_profile on
    # every plane of z-face unknowns (the axial coarse space's conductances)
    plane_diag: np.ndarray

    @property
    def sizes(self) -> tuple[int, ...]:
        return tuple(a.shape[0] for a in self.A)

    def unknown_masks(self, grid) -> list[np.ndarray]:
        """Per component, the bool face-grid mask of the unknowns (rows of A[a] in C order)."""
        out = []
        for a in range(3):
            m = np.zeros(grid.face_shape(a), bool)
            m.flat[self.face_index[a]] = True
            out.append(m)
        return out


def _connected_faces(geometry, masks):
    """Drop fluid faces in pockets not connected to an open end (their pressure is undefined)."""
    g = geometry.grid
    n = g.n_cells
    cid = np.arange(n).reshape(g.shape)
    rows, cols = [], []
    for a in range(3):
        m = masks[a]
        sl_lo = [slice(None)] * 3
        sl_hi = [slice(None)] * 3
        sl_lo[a] = slice(0, -1)
        sl_hi[a] = slice(1, None)
        inner = [slice(None)] * 3
        inner[a] = slice(1, -1)
        mi = m[tuple(inner)]
        rows.append(cid[tuple(sl_lo)][mi])
        cols.append(cid[tuple(sl_hi)][mi])
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    graph = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    labels = labels.reshape(g.shape)
    ends = np.concatenate([labels[:, :, 0][masks[2][:, :, 0]],
                           labels[:, :, -1][masks[2][:, :, -1]]])
    keep = np.zeros(labels.max() + 1, bool)
    keep[np.unique(ends)] = True
    alive = keep[labels]
    out = []
    for a in range(3):
        m = masks[a].copy()
        lo = np.zeros(g.face_shape(a), bool)
        hi = np.zeros(g.face_shape(a), bool)
        s_lo = [slice(None)] * 3
        s_hi = [slice(None)] * 3
        s_lo[a] = slice(1, None)  # faces 1..n have a low-side cell 0..n-1
        s_hi[a] = slice(0, -1)  # faces 0..n-1 have a high-side cell
        lo[tuple(s_lo)] = alive
        hi[tuple(s_hi)] = alive
        m &= lo | hi
        out.append(m)
    dropped = sum(int(masks[a].sum() - out[a].sum()) for a in range(3))
    if dropped:
        log.info("dropped %d fluid faces in pockets with no path to an open end", dropped)
    return out


def assemble_stokes(geometry, mu: float, inlet: EndCondition, outlet: EndCondition, *,
                    drop_pockets: bool = True) -> StokesSystem:
    """Assemble the MAC Stokes system of the module docstring for ``geometry``.
    ``drop_pockets``: leave out fluid faces with no path to an open end (False for a PETSc
    rank's slab, whose local connectivity is not the vessel's)."""
    grid = geometry.grid
    h = np.asarray(grid.spacing)
    nx, ny, nz = grid.shape
    masks = [geometry.fluid_mask(a) for a in range(3)]
    if drop_pockets:
        masks = _connected_faces(geometry, masks)
    ends = {0: inlet, nz: outlet}

    # unknown faces and Dirichlet faces per component
    unknown, known, numbers = [], [], []
    for a in range(3):
        m = masks[a].copy()
        kn = np.zeros_like(m)
        kval = np.zeros(m.shape)
        if a == 2:
            for k, cond in ends.items():
                if cond.kind == "profile":
                    kn[:, :, k] = m[:, :, k]
                    kval[:, :, k] = np.where(m[:, :, k], cond.values, 0.0)
                    m[:, :, k] = False
        num = np.full(m.shape, -1, dtype=np.int32)
        num[m] = np.arange(int(m.sum()))
        unknown.append(m)
        numbers.append(num)
        known.append((kn, kval))

    # pressure cells: cells touching an unknown or Dirichlet face
    pcell = np.zeros(grid.shape, bool)
    for a in range(3):
        touch = unknown[a] | known[a][0]
        s_lo = [slice(None)] * 3
        s_hi = [slice(None)] * 3
        s_lo[a] = slice(1, None)
        s_hi[a] = slice(0, -1)
        pcell |= touch[tuple(s_lo)] | touch[tuple(s_hi)]
    pnum = np.full(grid.shape, -1, dtype=np.int32)
    pnum[pcell] = np.arange(int(pcell.sum()))

    A_blocks, f_parts, DT_blocks = [], [], []
    g_vec = np.zeros(int(pcell.sum()))
    for a in range(3):
        fshape = grid.face_shape(a)
        flat = np.flatnonzero(unknown[a])  # C order, the numbering of the unknowns
        idx = np.unravel_index(flat, fshape)
        strides = (fshape[1] * fshape[2], fshape[2], 1)
        n_a = len(flat)
        coords = grid.axes_coords(a)
        half = np.ones(n_a)
        if a == 2:
            half[(idx[2] == 0) | (idx[2] == nz)] = 0.5
        kn, kval = known[a]
        num_flat = numbers[a].ravel()
        kn_flat, kval_flat = kn.ravel(), kval.ravel()
        diag = np.zeros(n_a)
        plane = np.zeros(n_a) if a == 2 else None
        rhs = np.zeros(n_a)
        # one slot per stencil entry, ordered by flat offset so that every row's columns come
        # out ascending: (-x, -y, -z, centre, +z, +y, +x).  A slot without a neighbour unknown
        # holds the value 0 at the row's own column and is dropped in place once the matrix
        # is built (eliminate_zeros), so the 7 n_a arrays become the CSR arrays uncopied.
        row = np.arange(n_a, dtype=np.int32)
        cols = np.empty((n_a, 7), dtype=np.int32)
        vals = np.empty((n_a, 7))
        cols[:, 3] = row
        for slot, (b, s) in zip((0, 1, 2, 4, 5, 6),
                                ((0, -1), (1, -1), (2, -1), (2, 1), (1, 1), (0, 1))):
            coef0 = mu / (h[b] * h[b])
            nb_b = idx[b] + s
            in_range = (nb_b >= 0) & (nb_b < fshape[b])
            nb_flat = np.where(in_range, flat + s * strides[b], 0)
            nnum = num_flat.take(nb_flat)
            nnum[~in_range] = -1
            is_unk = nnum >= 0
            if a == 2 and b == 2:
                coef = np.where(half < 1, 2.0 * coef0, coef0)  # half volume: gap h_z/2 .. h_z
                is_known = in_range & kn_flat.take(nb_flat)
            else:
                coef = np.full(n_a, coef0)
                is_known = None
            # (ii) neighbour unknown: off-diagonal
            np.copyto(cols[:, slot], row)
            np.copyto(cols[:, slot], nnum, where=is_unk)
            off = np.where(is_unk, coef, 0.0)
            diag += off
            in_plane = plane is not None and b < 2
            if in_plane:
                plane += off
            np.negative(off, out=vals[:, slot])
            wall = ~is_unk
            # (iii) neighbour is a Dirichlet face
            if is_known is not None and is_known.any():
                diag += np.where(is_known, coef, 0.0)
                rhs += np.where(is_known, coef * kval_flat.take(nb_flat), 0.0)
                wall &= ~is_known
            # (i) beyond an open end: for tangential components at a profile end u = 0 on
            # the plane (theta = 1/2), at a pressure end du/dz = 0 (nothing); the end faces
            # of u_z have no neighbour beyond (half control volume)
            if b == 2:
                cond = inlet if s == -1 else outlet
                if a != 2 and cond.kind == "profile":
                    diag += np.where(in_range, 0.0, 2.0 * coef)
                wall &= in_range
            # (v) across a mirror plane y = origin_y (geometry.mirror_y): the normal velocity
            # is 0 on the plane, a Dirichlet value h away from the faces next to it; the
            # tangential ones have zero normal gradient there (no contribution)
            if b == 1 and s == -1 and geometry.mirror_y:
                if a == 1:
                    next_to = in_range & (idx[1] == 1) & ~is_unk
                    diag += np.where(next_to, coef, 0.0)
                    wall &= ~next_to
                else:
                    wall &= in_range
            # (iv) a wall between: Gibou cut-cell coefficient mu / (theta h^2)
            w = np.flatnonzero(wall)
            if len(w):
                p = np.column_stack([coords[c][idx[c][w]] for c in range(3)])
                theta = np.maximum(geometry.wall_step(p, b, s * h[b]), THETA_MIN)
                diag[w] += coef[w] / theta
                if in_plane:
                    plane[w] += coef[w] / theta
        vals[:, 3] = diag
        vals *= half[:, None]
        A = sp.csr_matrix((vals.ravel(), cols.ravel(), np.arange(0, 7 * n_a + 1, 7,
                                                                 dtype=np.int32)),
                          shape=(n_a, n_a))
        A.eliminate_zeros()  # the diagonal is > 0, off-diagonal couplings are < 0
        A.has_sorted_indices = True
        rhs *= half
        # divergence couplings, as rows of D^T: the face's low-side cell (idx_a - 1; the face
        # is its high face, D = +1/h_a) and high-side cell (idx_a, D = -1/h_a)
        dcols = np.empty((n_a, 2), dtype=np.int32)
        for slot, shift in ((0, -1), (1, 0)):
            cell = list(idx)
            cell[a] = idx[a] + shift
            ok = (cell[a] >= 0) & (cell[a] < grid.shape[a])
            cnum = pnum[tuple(np.clip(cell[c], 0, grid.shape[c] - 1) for c in range(3))]
            dcols[:, slot] = np.where(ok, cnum, -1)
        present = dcols >= 0
        dvals = np.broadcast_to(np.array([1.0, -1.0]) / h[a], (n_a, 2))
        indptr = np.concatenate([[0], np.cumsum(present.sum(axis=1))]).astype(np.int32)
        DT_blocks.append(sp.csr_matrix((dvals[present], dcols[present], indptr),
                                       shape=(n_a, len(g_vec))))
        if a == 2:
            for k, cond, sign in ((0, inlet, 1.0), (nz, outlet, -1.0)):
                if cond.kind == "pressure":
                    at = idx[2] == k
                    rhs[at] += sign * cond.pressure / h[2]
            for k, cond, cell_k, sign in ((0, inlet, 0, -1.0), (nz, outlet, nz - 1, 1.0)):
                if cond.kind == "profile":
                    ki, kj = np.nonzero(kn[:, :, k])
                    cnum = pnum[ki, kj, cell_k]
                    np.add.at(g_vec, cnum, -sign * kval[ki, kj, k] / h[2])
        A_blocks.append(A)
        f_parts.append(rhs)
        if plane is not None:
            plane_diag = plane
    D = sp.vstack(DT_blocks, format="csr").T  # CSC: its transpose D^T is free for the solver
    face_index = tuple(np.ravel_multi_index(np.nonzero(unknown[a]), grid.face_shape(a))
                       for a in range(3))
    known_out = tuple((np.ravel_multi_index(np.nonzero(known[a][0]), grid.face_shape(a)),
                       known[a][1][known[a][0]]) for a in range(3))
    return StokesSystem(tuple(A_blocks), D, np.concatenate(f_parts), g_vec, face_index,
                        known_out, np.flatnonzero(pcell), mu, plane_diag)
