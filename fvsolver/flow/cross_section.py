"""Fully developed flow in cross-sections: inlet profiles, the empty-tube pressure drop, and
the axial coarse space of the Stokes pressure preconditioner."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

from ..geometry.domain import THETA_MIN
from .stokes import EndCondition, StokesSystem


def cross_section_profile(geometry, plane_k: int, flow_rate: float) -> tuple[np.ndarray, float]:
    """Discrete fully developed axial profile on the z-faces of plane ``plane_k``.

    Solves the 2-D version of the momentum operator, -lap_xy w = 1 on the plane's fluid faces
    with the same cut-cell wall treatment (and the same mirror plane), and scales w so that
    sum(w) dx dy = ``flow_rate``.
    Returns the (nx, ny) array (0 off the fluid) and ``sum(phi) dx dy`` of the unscaled
    solution phi of -lap phi = 1: the fully developed flow has u = (G / mu) phi for the
    pressure gradient -G, so G = mu Q / sum(phi) dx dy.
    """
    grid = geometry.grid
    h = grid.spacing
    m = geometry.fluid_mask(2)[:, :, plane_k].copy()
    cx, cy, cz = grid.axes_coords(2)
    idx = np.nonzero(m)
    n = len(idx[0])
    if n == 0:
        return np.zeros(m.shape), 0.0
    num = np.full(m.shape, -1, np.int64)
    num[m] = np.arange(n)
    z = cz[plane_k]
    pts = np.column_stack([cx[idx[0]], cy[idx[1]], np.full(n, z)])
    diag = np.zeros(n)
    rows, cols = [], []
    for b in (0, 1):
        for s in (-1, 1):
            nb = [idx[0], idx[1]]
            nb[b] = idx[b] + s
            ok = (nb[b] >= 0) & (nb[b] < m.shape[b])
            safe = [np.clip(nb[c], 0, m.shape[c] - 1) for c in (0, 1)]
            nn = num[safe[0], safe[1]]
            unk = ok & (nn >= 0)
            rows.append(np.nonzero(unk)[0])
            cols.append(nn[unk])
            diag[unk] += 1.0 / h[b] ** 2
            wall = ~unk
            if b == 1 and s == -1 and geometry.mirror_y:
                wall &= ok  # a mirror plane: zero normal gradient (no contribution)
            if wall.any():
                theta = np.maximum(geometry.wall_step(pts[wall], b, s * h[b]), THETA_MIN)
                diag[wall] += 1.0 / (theta * h[b] ** 2)
    rows = np.concatenate(rows)
    cols = np.concatenate(cols)
    bx, by = (1.0 / h[0] ** 2, 1.0 / h[1] ** 2)
    offv = np.where(np.abs(idx[0][rows] - idx[0][cols]) == 1, -bx, -by)
    L = sp.coo_matrix((np.concatenate([offv, diag]), (np.concatenate([rows, np.arange(n)]),
                                                      np.concatenate([cols, np.arange(n)]))),
                      shape=(n, n)).tocsc()
    w = spsolve(L, np.ones(n))
    phi_flux = float(w.sum() * h[0] * h[1])
    out = np.zeros(m.shape)
    out[m] = w * flow_rate / phi_flux
    return out, phi_flux


def plane_operator(system: StokesSystem, nz: int) -> sp.csr_matrix:
    """The in-plane part of A[2] as the operator of :func:`cross_section_profile` on every
    plane of z-face unknowns, in A[2]'s row order (block diagonal over the planes): its
    off-diagonals within a plane, unscaled from the half volume of the end planes, plus
    ``plane_diag``, over mu."""
    A2 = system.A[2].tocoo()
    n = A2.shape[0]
    k_of = system.face_index[2] % (nz + 1)
    half = np.where((k_of == 0) | (k_of == nz), 0.5, 1.0)
    keep = (A2.row != A2.col) & (k_of[A2.row] == k_of[A2.col])
    diag = np.arange(n)
    return sp.csr_matrix((np.concatenate([A2.data[keep] / half[A2.row[keep]],
                                          system.plane_diag]) / system.mu,
                          (np.concatenate([A2.row[keep], diag]),
                           np.concatenate([A2.col[keep], diag]))), shape=A2.shape)


def _plane_solutions(system: StokesSystem, nz: int) -> np.ndarray:
    """phi of -lap_xy phi = 1 on every plane of z-face unknowns, in A[2]'s row order
    (:func:`plane_operator`).  Each plane's block is solved directly; planes with identical
    blocks (a tube's planes away from the robots) share one solve.
    """
    L = plane_operator(system, nz)
    n = L.shape[0]
    k_of = system.face_index[2] % (nz + 1)
    order = np.argsort(k_of, kind="stable")  # rows are in C order, with k fastest
    L = L[order][:, order].tocsr()
    L.sort_indices()
    bounds = np.searchsorted(k_of[order], np.arange(nz + 2))
    phi = np.empty(n)
    solved: dict[tuple, np.ndarray] = {}
    for a, b in zip(bounds[:-1], bounds[1:]):
        if b > a:
            block = L[a:b, a:b]
            key = (block.indptr.tobytes(), block.indices.tobytes(), block.data.tobytes())
            if key not in solved:
                solved[key] = spsolve(block.tocsc(), np.ones(b - a))
            phi[order[a:b]] = solved[key]
    return phi


def label_in_plane(mask: np.ndarray) -> tuple[np.ndarray, int]:
    """The pieces of each z-layer of a 3-D ``mask``: connected under in-plane (x, y)
    4-neighbour connectivity, numbered 1..n in the raster order of their first voxel, 0 off
    the mask, and n; what ``scipy.ndimage.label`` gives with that structure (tests), from
    scipy.sparse.csgraph (importing scipy.ndimage costs 0.6 s at every start)."""
    from scipy.sparse.csgraph import connected_components

    where = np.flatnonzero(mask)
    number = np.full(mask.size, -1, np.int64)
    number[where] = np.arange(where.size)
    number = number.reshape(mask.shape)
    both_x, both_y = mask[:-1] & mask[1:], mask[:, :-1] & mask[:, 1:]  # neighbour pairs
    a = np.concatenate([number[:-1][both_x], number[:, :-1][both_y]])
    b = np.concatenate([number[1:][both_x], number[:, 1:][both_y]])
    graph = sp.coo_matrix((np.ones(a.size), (a, b)), shape=(where.size, where.size))
    n, comp = connected_components(graph, directed=False)  # numbered by first node
    labels = np.zeros(mask.shape, np.int32)
    labels.flat[where] = comp + 1
    return labels, int(n)


def axial_coarse_space(geometry, system: StokesSystem, inlet: EndCondition,
                       outlet: EndCondition) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """Coarse space for the pressure Schur complement: piecewise-constant pressures along z.

    In a long vessel the slowest pressure modes vary along the axis, and there the Schur
    complement S = D A^{-1} D^T is the 1-D Poiseuille resistance operator, far below the
    local estimate (its ratio to ~1/mu is ~ (pi R / L)^2 / 8).  The coarse unknowns are the
    pieces of each z-layer of pressure cells: its connected components in the (x, y) plane
    (one per layer in a tube, one per branch below a Y-junction, where the two branches
    carry different pressures at the same z).  A plane of z-faces between layers k-1 and k
    splits the same way; for a face piece f joining cell piece i below to piece j above,
    fully developed flux through it is c_f (P_i - P_j) / h_z with the 2-D conductance
    c_f = sum_f(phi) dx dy / mu (:func:`cross_section_profile`; the plane's pieces are
    uncoupled in 2-D, so one solve per plane gives all of them), so

        Z^T S Z ~ T = sum_f  c_f (e_i - e_j)(e_i - e_j)^T / (h_z^2 dx dy)

    (the tridiagonal Poiseuille chain for a tube), with a pressure end adding 2 c_f / (h_z^2
    dx dy) to the piece it bounds (the plane is h_z/2 away) and a profile end nothing
    (Neumann).  Z (n_p x pieces) maps pieces to pressure cells.  The 2-D operators of the
    planes of unknowns are read off the assembled A[2] (its in-plane couplings and
    ``plane_diag``), so their cut-cell fractions are not searched for again.  Measured: the
    same T as layers for the tubes; on the Y-vein (100 um) the block-diagonal MINRES that
    preceded GMRES needed 101 iterations instead of 118 with whole layers.  Returns (Z, T)
    in physical units.
    """
    grid = geometry.grid
    nz = grid.shape[2]
    h = grid.spacing
    pcell = np.zeros(grid.shape, bool)
    pcell.flat[system.cell_index] = True
    cell_piece, n_pieces = label_in_plane(pcell)
    faces = geometry.fluid_mask(2)
    face_piece, n_face_pieces = label_in_plane(faces)
    phi = _plane_solutions(system, nz)
    cond = np.bincount(face_piece.flat[system.face_index[2]], phi, n_face_pieces + 1)
    for k, end in ((0, inlet), (nz, outlet)):
        if end.kind == "profile" and faces[:, :, k].any():
            profile, phi_flux = cross_section_profile(geometry, k, 1.0)
            cond += np.bincount(face_piece[:, :, k].ravel(), (profile * phi_flux).ravel(),
                                n_face_pieces + 1)
    cond *= h[0] * h[1] / system.mu
    # one face of each face piece tells which cell pieces it joins (0: an open end)
    fi, fj, fk = np.nonzero(faces)
    _, first = np.unique(face_piece[fi, fj, fk], return_index=True)
    fi, fj, fk = fi[first], fj[first], fk[first]
    c = cond[face_piece[fi, fj, fk]]
    below = np.where(fk > 0, cell_piece[fi, fj, np.maximum(fk - 1, 0)], 0) - 1
    above = np.where(fk < nz, cell_piece[fi, fj, np.minimum(fk, nz - 1)], 0) - 1
    inner = (below >= 0) & (above >= 0)
    i, j, ci = below[inner], above[inner], c[inner]
    rows, cols, vals = [i, j, i, j], [i, j, j, i], [ci, ci, -ci, -ci]
    for end, piece, cond_end in ((fk == 0, above, inlet), (fk == nz, below, outlet)):
        sel = end & (piece >= 0)
        if cond_end.kind == "pressure":
            rows.append(piece[sel])
            cols.append(piece[sel])
            vals.append(2.0 * c[sel])
    scale = 1.0 / (h[2] ** 2 * h[0] * h[1])
    T = sp.csr_matrix((np.concatenate(vals) * scale, (np.concatenate(rows), np.concatenate(cols))),
                      shape=(n_pieces, n_pieces))
    piece_of_cell = cell_piece.flat[system.cell_index] - 1
    Z = sp.csr_matrix((np.ones(len(piece_of_cell)), (np.arange(len(piece_of_cell)),
                                                      piece_of_cell)),
                      shape=(len(piece_of_cell), n_pieces))
    return Z, T
