"""The oxygen control volumes and their faces on the voxel grid.

Control volumes are the fluid cells (cell centre in the fluid, phi < 0), numbered in C order,
each holding the fluid of its own cell and of the wall cells merged into it: a cell whose
centre lies outside the vessel but whose faces are partly inside (a sliver of fluid at the
curved wall) belongs to the fluid neighbour with which it shares the largest aperture (cell
merging).  A face's aperture alpha is the fraction of its square inside the vessel
(:meth:`~fvsolver.geometry.Geometry.face_apertures`: exact to O(h^2) from the sub-voxel wall),
so the faces of a cross-section add up to its true area instead of the staircase's (which
is off by -0.3 to +1 % on the capillary's grids, erratically: a first-order error of every
transport along the vessel).  A control volume's volume is the sum of its cells' fluid
fractions (the mean of their z-face apertures, exact for vessels that do not vary along z)
times the cell volume.  Every face of a control volume is one of

    interior   between the control volumes P and N of two adjacent cells (P on the low side
               along axis b): conductance g_f = alpha A_b / h_b, convective flux F_f [m^3/s],
               + for P->N; faces between two cells of one control volume are internal
    robot      the segment from a fluid cell's centre to a non-fluid neighbour crosses robot
               j's surface at theta h_b: Dirichlet c = v_j c_bnd there (v_j = 0 for a robot,
               1 for a red cell held at the inlet value), g = A_b / (theta h_b) (cut cell, as
               in the Stokes stage); D g (c_P - v_j c_bnd) is body j's uptake through it
    box        dirichlet_box kinds: the cube faces, Dirichlet c = w c_box at h_b / 2 (w = 1,
               or the kind's exact far field at the face centre): g = 2 A_b / h_b
    inlet      z = z_min plane: Dirichlet c = c_in at h_z / 2 (g = 2 alpha A_z / h_z) and the
               convective inflow F c_in
    outlet     z = z_max plane: convective outflow F c_P, no diffusive flux (pure outflow)
    wall       anything else (the vessel wall between apertures, the box sides): no flux

with A_b = prod(h) / h_b.  The convective fluxes come from the Stokes face velocities,
F_f = u_f A_b (the Stokes flow rate through a cross-section is exact), then are made exactly
divergence-free on these control volumes by the discrete projection F <- F + g (phi_P -
phi_N) with L phi = -div F, L the graph Laplacian of the interior faces (the Stokes flow is
divergence-free on its own pressure cells, which differ from these control volumes in a
layer one voxel thick at the walls).  Without that step the O2 balance still closes (the
scheme is conservative) but c could leave [0, c_in].
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..errors import ConvergenceError
from ..geometry.domain import THETA_MIN
from ..linalg import amg_hierarchy, krylov_solve

log = logging.getLogger(__name__)

PROJECTION_RTOL = 1e-10  # relative residual of the flux projection's Poisson solve


def index_dtype(n: int):
    """The integer type of indices below n: 32-bit where it suffices (the faces' cell arrays
    and the box-sized numberings are a large part of the oxygen stage's memory)."""
    return np.int32 if n < 2 ** 31 else np.int64


@dataclass(frozen=True)
class OxygenMesh:
    cell_index: np.ndarray  # flat grid indices of the control volumes, shape (n,)
    volume: np.ndarray  # fluid volume of each control volume [m^3], shape (n,)
    P: np.ndarray  # interior faces: low-side cell, shape (n_f,)
    N: np.ndarray  # interior faces: high-side cell
    axis: np.ndarray  # interior faces: axis b
    g: np.ndarray  # interior faces: A/h [m]
    F: np.ndarray  # interior faces: flux P -> N [m^3/s] (divergence-free)
    robot_cell: np.ndarray  # robot faces: cell
    robot_g: np.ndarray  # robot faces: A/(theta h) [m]
    robot_id: np.ndarray  # robot faces: robot index
    robot_c: np.ndarray  # robot faces: the body's surface value, relative to c_bnd
    dir_cell: np.ndarray  # box/inlet Dirichlet faces: cell
    dir_g: np.ndarray  # A/(h/2)
    dir_F: np.ndarray  # convective inflow through the face [m^3/s] (0 for box faces)
    dir_w: np.ndarray  # the face's Dirichlet value relative to c_bnd (1 but for exact data);
    # the inflow carries the O2 of that value, F(dir_w c_bnd) (dir_inflow)
    out_cell: np.ndarray  # outlet faces: cell
    out_F: np.ndarray  # outflow [m^3/s]
    robot_dir: np.ndarray  # robot faces: outward normal of the cell's face, s (b + 1)
    dir_dir: np.ndarray  # Dirichlet faces: the same (outlet faces are all +z)
    UU_P: np.ndarray  # interior faces: the cell upstream of P along the axis (-1 if none)
    DD_N: np.ndarray  # interior faces: the cell downstream of N along the axis (-1 if none)
    inlet_face: np.ndarray  # interior faces along z whose low cell P touches the inlet plane
    component: np.ndarray  # per cell: its connected component through interior faces
    shape: tuple

    @property
    def n(self) -> int:
        return len(self.cell_index)

    def scaled(self, k: float) -> "OxygenMesh":
        """This mesh for the flow scaled by k > 0 (the same geometry): the fluxes F, dir_F
        and out_F scale by k, the rest does not depend on the flow.  Exact up to rounding:
        the projection of :func:`build_mesh` is linear in F and its CG, started from 0 with a
        relative stopping test, is homogeneous; the upstream and downstream neighbours follow
        the fluxes' signs, which k > 0 keeps."""
        if k == 1.0:
            return self
        return replace(self, F=k * self.F, dir_F=k * self.dir_F, out_F=k * self.out_F)


def dir_inflow(mesh: OxygenMesh, blood, c_bnd: float) -> np.ndarray:
    """Per Dirichlet face, the O2 its convective inflow carries [molecules/s or relative]:
    dir_F F(dir_w c_bnd), the carriage of the face's own value (c_in on an inlet; a wall
    layer's outer faces hold the core's value, :mod:`fvsolver.walllayer`)."""
    return mesh.dir_F * blood.F(mesh.dir_w * c_bnd)


def _robot_at(geometry, x: np.ndarray) -> np.ndarray:
    """Index of the robot whose surface is nearest to each point (the crossing points)."""
    best = np.full(len(x), -1)
    dist = np.full(len(x), np.inf)
    for rb in geometry.robots:
        d = np.abs(rb.phi(x[:, 0], x[:, 1], x[:, 2]))
        better = d < dist
        best[better] = rb.index
        dist[better] = d[better]
    # a crossing is a robot surface when it lies on one (to the bisection tolerance), or
    # when it lies inside the vessel (then it can only be a body's surface: a shape whose
    # phi is not a distance may miss the tolerance)
    tol = 1e-6 * max(geometry.grid.spacing)
    on_robot = (dist <= tol) | (geometry.vessel_phi(x[:, 0], x[:, 1], x[:, 2]) < -tol)
    return np.where(on_robot, best, -1)


def _dirichlet_weights(geometry, cells, d_cell, d_dir) -> np.ndarray:
    """Per Dirichlet face, its value relative to c_bnd: 1, or on the box faces of a kind
    with an exact far field (``geometry.box_value``) that field at the face centre."""
    w = np.ones(len(d_cell))
    if geometry.box_value is None or not geometry.dirichlet_box or not len(d_cell):
        return w
    grid = geometry.grid
    ijk = np.unravel_index(cells[d_cell], grid.shape)
    x = np.column_stack([grid.centers(q)[ijk[q]] for q in range(3)])
    axis, sign = np.abs(d_dir) - 1, np.sign(d_dir)
    x[np.arange(len(x)), axis] += sign * 0.5 * np.asarray(grid.spacing)[axis]
    return np.asarray(geometry.box_value(x[:, 0], x[:, 1], x[:, 2]), float)


def _owners(geometry, fluid: np.ndarray, num: np.ndarray, apert) -> np.ndarray:
    """Per grid cell (flat), the control volume it belongs to, or -1.

    Fluid cells are their own control volumes.  A cell whose centre lies outside the vessel
    (and outside every robot) but some of whose faces are partly inside it holds a sliver of
    fluid: it is merged into the fluid neighbour with which it shares the largest aperture.
    """
    grid = geometry.grid
    shape = grid.shape
    owner = np.full(grid.n_cells, -1, index_dtype(len(num.flat)))
    owner[fluid.ravel()] = num[fluid]
    outside = ~fluid  # narrowed below to cells whose centre is outside the vessel
    best_a = np.zeros(shape)
    best = np.full(shape, -1, owner.dtype)
    for b in range(3):
        for s in (-1, 1):
            here = [slice(None)] * 3
            there = [slice(None)] * 3
            face = [slice(None)] * 3
            here[b], there[b] = (slice(1, None), slice(0, -1)) if s == -1 else \
                (slice(0, -1), slice(1, None))
            face[b] = slice(1, -1)
            a = apert[b][tuple(face)]
            take = outside[tuple(here)] & fluid[tuple(there)] & (a > best_a[tuple(here)])
            best_a[tuple(here)] = np.where(take, a, best_a[tuple(here)])
            best[tuple(here)] = np.where(take, num[tuple(there)], best[tuple(here)])
    # of the non-fluid cells next to fluid, keep those outside the vessel (not robot cells,
    # which lie inside it): phi is evaluated at these few centres only
    cand = np.flatnonzero((outside & (best >= 0)).ravel())
    i, j, k = np.unravel_index(cand, shape)
    out = geometry.vessel_phi(grid.centers(0)[i], grid.centers(1)[j], grid.centers(2)[k]) >= 0
    owner[cand[out]] = best.ravel()[cand[out]]
    return owner


def _faces(geometry, flow, fluid, num, owner, apert) -> dict:
    """The faces of the module docstring, each kind's arrays concatenated over the three
    axes (a function of its own so that its box-sized temporaries are freed on return)."""
    grid = geometry.grid
    shape = grid.shape
    h = np.asarray(grid.spacing)
    area = grid.cell_volume / h
    cid = np.arange(grid.n_cells, dtype=index_dtype(grid.n_cells)).reshape(shape)
    fluid_flat = fluid.ravel()
    box = geometry.dirichlet_box
    P, N, AX, G, F, UU, DD = [], [], [], [], [], [], []
    strides = np.array([shape[1] * shape[2], shape[2], 1])
    r_cell, r_g, r_id, r_dir = [], [], [], []
    d_cell, d_g, d_F, d_dir = [], [], [], []
    o_cell, o_F = [], []
    for b in range(3):
        uf = flow.velocity_faces[b] if flow is not None else None
        lo, hi, inner = [slice(None)] * 3, [slice(None)] * 3, [slice(None)] * 3
        lo[b], hi[b], inner[b] = slice(0, -1), slice(1, None), slice(1, -1)
        low, high = cid[tuple(lo)].ravel(), cid[tuple(hi)].ravel()
        a = apert[b][tuple(inner)].ravel()
        # a fluid cell facing a non-fluid one: a robot surface between them is a Dirichlet
        # face at the true surface (theta h_b away)
        blocked = np.zeros(len(low), bool)
        if geometry.robots:
            for s, me, other in ((1, low, high), (-1, high, low)):
                cand = np.flatnonzero(fluid_flat[me] & ~fluid_flat[other])
                if not len(cand):
                    continue
                c = me[cand]
                p = np.column_stack([grid.centers(q)[np.unravel_index(c, shape)[q]]
                                     for q in range(3)])
                theta = geometry.wall_step(p, b, s * h[b])
                xc = p.copy()
                xc[:, b] += theta * s * h[b]
                rid = _robot_at(geometry, xc)
                on = rid >= 0
                for rb in geometry.robots:  # on a robot with patches only they absorb: the
                    if rb.patches:          # rest of its surface is a wall (no face, no flux)
                        mine = np.flatnonzero(rid == rb.index)
                        on[mine[~rb.absorbs(xc[mine])]] = False
                blocked[cand[on]] = True
                r_cell.append(num.ravel()[c[on]])
                r_g.append(area[b] / (np.maximum(theta[on], THETA_MIN) * h[b]))
                r_id.append(rid[on])
                r_dir.append(np.full(int(on.sum()), s * (b + 1)))
        oL, oH = owner[low], owner[high]
        conn = (oL >= 0) & (oH >= 0) & (oL != oH) & (a > 0) & ~blocked
        P.append(oL[conn])
        N.append(oH[conn])
        AX.append(np.full(int(conn.sum()), b, np.int8))
        # far neighbours for the limited schemes: the control volumes of the grid cells one
        # step beyond the face's two cells along b (geometric, so a merged control volume's
        # several faces on one side each see their own row, and mirror images stay mirrors)
        lc, hc = low[conn], high[conn]
        del low, high, oL, oH, blocked
        lb = np.unravel_index(lc, shape)[b]
        hb = np.unravel_index(hc, shape)[b]
        UU.append(np.where(lb >= 1, owner[np.where(lb >= 1, lc - strides[b], lc)], -1))
        DD.append(np.where(hb <= shape[b] - 2,
                           owner[np.where(hb <= shape[b] - 2, hc + strides[b], hc)], -1))
        G.append(a[conn] * area[b] / h[b])
        F.append(uf[tuple(inner)].ravel()[conn] * area[b] if uf is not None
                 else np.zeros(int(conn.sum())))
        del a, conn, lc, hc, lb, hb
        # the two end planes of the box along b
        for s, k_cell, k_face in ((-1, 0, 0), (1, shape[b] - 1, shape[b])):
            cs, fs = [slice(None)] * 3, [slice(None)] * 3
            cs[b], fs[b] = k_cell, k_face
            end = cid[tuple(cs)].ravel()
            ae = apert[b][tuple(fs)].ravel()
            oe = owner[end]
            if box:
                on = fluid_flat[end]
                d_cell.append(oe[on])
                d_g.append(2 * ae[on] * area[b] / h[b])
                d_F.append(np.zeros(int(on.sum())))
                d_dir.append(np.full(int(on.sum()), s * (b + 1)))
            elif b == 2 and geometry.open_ends:
                on = (oe >= 0) & (ae > 0)
                flux = (flow.velocity_faces[2][tuple(fs)].ravel()[on] * area[2]
                        if flow is not None else np.zeros(int(on.sum())))
                if s == -1:
                    d_cell.append(oe[on])
                    d_g.append(2 * ae[on] * area[2] / h[2])
                    d_F.append(flux)
                    d_dir.append(np.full(int(on.sum()), -3))
                else:
                    o_cell.append(oe[on])
                    o_F.append(flux)

    def cat(parts, dt=float):
        out = np.concatenate(parts).astype(dt, copy=False) if parts else np.zeros(0, dt)
        parts.clear()  # the pieces go as soon as they are joined
        return out

    idx = index_dtype(int(fluid.sum()))
    return dict(P=cat(P, idx), N=cat(N, idx), axis=cat(AX, np.int8), g=cat(G),
                F=cat(F), UU=cat(UU, idx), DD=cat(DD, idx),
                robot_cell=cat(r_cell, idx), robot_g=cat(r_g), robot_id=cat(r_id, np.int64),
                robot_dir=cat(r_dir, np.int64), dir_cell=cat(d_cell, idx), dir_g=cat(d_g),
                dir_F=cat(d_F), dir_dir=cat(d_dir, np.int64), out_cell=cat(o_cell, idx),
                out_F=cat(o_F))


def build_mesh(geometry, flow=None, *, project: bool = True) -> OxygenMesh:
    """Control volumes, faces and (projected) fluxes of the module docstring.  ``project``
    False: the Stokes fluxes as they are (a PETSc rank's slab, which projects on all ranks
    together: :mod:`fvsolver.petsc_backend.oxygen`)."""
    grid = geometry.grid
    shape = grid.shape
    fluid = geometry.fluid_mask()
    n_fluid = int(fluid.sum())
    num = np.full(shape, -1, index_dtype(n_fluid))
    num[fluid] = np.arange(n_fluid)
    cells = np.flatnonzero(fluid)
    n = len(cells)
    apert = list(geometry.face_aperture_arrays())  # box-sized: freed once the mesh is built
    owner = _owners(geometry, fluid, num, apert)
    f = _faces(geometry, flow, fluid, num, owner, apert)
    del num
    P, N, AX, G, F = f.pop("P"), f.pop("N"), f.pop("axis"), f.pop("g"), f.pop("F")
    uu, dd = f.pop("UU"), f.pop("DD")
    values = np.array([rb.value for rb in geometry.robots] or [0.0])
    mesh = dict(f, robot_c=values[f["robot_id"]],
                dir_w=_dirichlet_weights(geometry, cells, f["dir_cell"], f["dir_dir"]))
    # volumes: the fluid fraction of each cell (the mean of its z-face apertures, exact for a
    # vessel that does not vary along z), summed over the cells a control volume holds
    held = np.flatnonzero(owner >= 0)
    kappa = 0.5 * (apert[2][:, :, :-1].ravel()[held] + apert[2][:, :, 1:].ravel()[held])
    volume = grid.cell_volume * np.bincount(owner[held], kappa, n)
    del owner, held, kappa, apert
    # connected components of the interior-face graph (used by the projection and the solver)
    _, component = connected_components(
        sp.coo_matrix((np.ones(len(P)), (P, N)), shape=(n, n)), directed=False)
    if flow is not None and project:
        F = _project(n, P, N, G, F, mesh, fluid, component)
    on_inlet = np.zeros(n, bool)
    if geometry.open_ends:
        on_inlet[np.unravel_index(cells, shape)[2] == 0] = True
    inlet_face = (AX == 2) & on_inlet[P] & (uu < 0)
    return OxygenMesh(cells, volume, P, N, AX, G, F, UU_P=uu, DD_N=dd, inlet_face=inlet_face,
                      component=component, shape=shape, **mesh)


def divergence(n, P, N, F, mesh) -> np.ndarray:
    """Net outflow of each control volume [m^3/s] (inlet inflow counted negative)."""
    div = np.bincount(P, F, n) - np.bincount(N, F, n)
    div -= np.bincount(mesh["dir_cell"], mesh["dir_F"], n)
    div += np.bincount(mesh["out_cell"], mesh["out_F"], n)
    return div


def _spd_solve(A, b, mask):
    """CG with a geometric multigrid V-cycle to ``PROJECTION_RTOL`` (A may be singular with b
    in its range: CG then converges to a solution)."""
    M = amg_hierarchy(A, mask, smoothing="symmetric").aspreconditioner()
    res = krylov_solve(A, b, M, method="cg", rtol=PROJECTION_RTOL, maxiter=500)
    if res.residual > 10 * PROJECTION_RTOL:
        raise ConvergenceError("flux projection CG", res.iterations, res.residual,
                               PROJECTION_RTOL)
    return res.x


def graph_laplacian(n, P, N, G) -> sp.csr_matrix:
    """L of the projection: sum over the interior faces of g (e_P - e_N)(e_P - e_N)^T."""
    diag = np.bincount(P, G, n) + np.bincount(N, G, n)
    return sp.csr_matrix((np.concatenate([-G, -G, diag]),
                          (np.concatenate([P, N, np.arange(n)]),
                           np.concatenate([N, P, np.arange(n)]))), shape=(n, n))


def _project(n, P, N, G, F, mesh, mask, labels) -> np.ndarray:
    """Make F divergence-free on the control volumes: F += g (phi_P - phi_N), L phi = -div."""
    div = divergence(n, P, N, F, mesh)
    scale = max(np.abs(F).max(initial=0.0), 1e-300)
    if np.abs(div).max() <= 1e-14 * scale:
        return F
    L = graph_laplacian(n, P, N, G)
    # L is singular (constants per connected component); make the right-hand side exactly
    # compatible (zero sum per component) and solve the consistent system with CG
    ncomp = int(labels.max()) + 1 if n else 0
    rhs = -div
    rhs -= (np.bincount(labels, rhs, ncomp) / np.bincount(labels, minlength=ncomp))[labels]
    phi = _spd_solve(L, rhs, mask)
    Fn = F + G * (phi[P] - phi[N])
    after = divergence(n, P, N, Fn, mesh)
    log.debug("flux projection: max|div| %.2e -> %.2e (max|F| %.2e)", np.abs(div).max(),
              np.abs(after).max(), scale)
    return Fn
