"""The Stokes pressure block's axial coarse space on the ranks, by the pieces of each layer.

The scipy path's coarse space (:func:`fvsolver.flow.cross_section.axial_coarse_space`)
has one unknown per piece of each z-layer of pressure cells, a piece being a connected
component of the layer in the (x, y) plane: one per layer in a tube, one per branch below
the Y-vein's junction, where the branches carry different pressures at the same z.  Its
operator T joins the pieces of neighbouring layers through the pieces of the z-face plane
between them, with the conductances of the plane's fully developed flow.

On the ranks a layer is cut into x-slabs, so a piece may span several. Each rank labels the
pieces of its own x-layers (:func:`fvsolver.flow.cross_section.label_in_plane`, in-plane
4-neighbour structure), numbers them after the pieces of the ranks before it, and publishes
the labels of its first and last x-layer (:func:`~.comm.allgather`); two labels meet where
the last layer of rank r and the first of rank r + 1 are both fluid at the same (y, z), and
the connected components of that graph of labels (``scipy.sparse.csgraph``), computed the
same way on every rank, are the global pieces.  The same is done for the z-face planes.  Every
rank then sums its faces' plane solutions per face piece, tells for each face piece which
cell pieces lie below and above it, and the sums and the links are reduced over the ranks,
so that every rank holds the same T (pieces x pieces) and its LU, as the scipy path holds
its T.  Only the boundary layers and per-piece numbers travel: no rank holds a mask of the
grid.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .comm import allgather, allsum


def _label(mask: np.ndarray, comm, PETSc) -> tuple[np.ndarray, int]:
    """Global piece numbers (-1 off ``mask``) of this rank's own x-layers ``mask`` (shape
    (own layers, ny, nz')) and the number of global pieces (module docstring)."""
    from scipy.sparse.csgraph import connected_components

    from ..flow.cross_section import label_in_plane

    local, n = label_in_plane(mask)
    counts = allgather([n], comm, PETSc)[:, 0].astype(np.int64)
    me = comm.getRank()
    offset = int(counts[:me].sum())
    labels = np.where(local > 0, local - 1 + offset, -1).astype(np.int64)
    total = int(counts.sum())
    edge = [labels[0], labels[-1]] if len(labels) else [np.full(mask.shape[1:], -1)] * 2
    layers = allgather(np.concatenate([e.ravel() for e in edge]).astype(float), comm,
                       PETSc).astype(np.int64)
    m = layers.shape[1] // 2
    upper, lower = layers[:-1, m:], layers[1:, :m]  # rank r's last, rank r + 1's first
    meet = (upper >= 0) & (lower >= 0)
    a, b = upper[meet], lower[meet]
    graph = sp.coo_matrix((np.ones(len(a)), (a, b)), shape=(total, total))
    n_global, comp = connected_components(graph, directed=False)
    return np.where(labels >= 0, comp[np.maximum(labels, 0)], -1), int(n_global)


def piece_chain(geometry, slab, system, lo: int, x0: int, x1: int, phi_rows: np.ndarray,
                phi: np.ndarray, conds: dict, comm, PETSc):
    """(T of the module docstring in physical units, the global piece of each of the slab
    system's pressure cells that the rank owns, in its row order).  ``phi`` holds the plane
    solutions on the rank's own z-face unknowns ``phi_rows`` (indices into
    ``system.face_index[2]``)."""
    from ..flow.cross_section import cross_section_profile

    grid = geometry.grid
    nx, ny, nz = grid.shape
    h = grid.spacing
    own = slice(x0 - lo, x1 - lo)
    pcell = np.zeros(slab.grid.shape, bool)
    pcell.flat[system.cell_index] = True
    cell_piece, n_cells = _label(pcell[own], comm, PETSc)
    faces = slab.fluid_mask(2)[own]
    face_piece, n_faces = _label(faces, comm, PETSc)
    # conductances per face piece: the plane solutions, and the profile ends' planes
    fshape = slab.grid.face_shape(2)
    fi, fj, fk = np.unravel_index(system.face_index[2][phi_rows], fshape)
    cond = np.bincount(face_piece[fi - (x0 - lo), fj, fk], phi, n_faces)
    for k, end in ((0, "inlet"), (nz, "outlet")):
        if conds[end].kind == "profile" and faces[:, :, k].any():
            profile, phi_flux = cross_section_profile(geometry.end_plane(k),
                                                      0 if k == 0 else 1, 1.0)
            sel = face_piece[:, :, k] >= 0
            cond += np.bincount(face_piece[:, :, k][sel],
                                (profile[x0:x1] * phi_flux)[sel], n_faces)
    cond = allsum(cond, comm, PETSc) * h[0] * h[1] / system.mu
    # the cell pieces below and above each face piece (-1: an open end; any face tells)
    below, above = np.full(n_faces, -2.0), np.full(n_faces, -2.0)
    ii, jj, kk = np.nonzero(faces)
    f = face_piece[ii, jj, kk]
    below[f] = np.where(kk > 0, cell_piece[ii, jj, np.maximum(kk - 1, 0)], -1)
    above[f] = np.where(kk < nz, cell_piece[ii, jj, np.minimum(kk, nz - 1)], -1)
    both = allgather(np.concatenate([below, above]), comm, PETSc).max(axis=0)
    below, above = both[:n_faces].astype(np.int64), both[n_faces:].astype(np.int64)
    # T as the scipy path assembles it
    inner = (below >= 0) & (above >= 0)
    i, j, ci = below[inner], above[inner], cond[inner]
    rows, cols, vals = [i, j, i, j], [i, j, j, i], [ci, ci, -ci, -ci]
    k_of = np.full(n_faces, -1)
    k_of[f] = kk
    k_of = allgather(k_of.astype(float), comm, PETSc).max(axis=0).astype(np.int64)
    for at_end, piece, end in ((k_of == 0, above, "inlet"), (k_of == nz, below, "outlet")):
        sel = at_end & (piece >= 0)
        if conds[end].kind == "pressure":
            rows.append(piece[sel])
            cols.append(piece[sel])
            vals.append(2.0 * cond[sel])
    T = sp.csc_matrix((np.concatenate(vals) / (h[2] ** 2 * h[0] * h[1]),
                       (np.concatenate(rows), np.concatenate(cols))), shape=(n_cells, n_cells))
    ci_, cj_, ck_ = np.unravel_index(system.cell_index, slab.grid.shape)
    mine = (ci_ >= x0 - lo) & (ci_ < x1 - lo)
    return T, cell_piece[ci_[mine] - (x0 - lo), cj_[mine], ck_[mine]]
