"""Convection schemes: one record per scheme, selected by name (``oxygen.scheme``).

For an interior face with diffusive conductance G = D_eff A/h and volume flux F (from the
low-side cell P to the high-side cell N) the face flux is

    J = G (c_P - c_N)  +  a q_P - b q_N  [ + F psi(r) (q_D - q_U) / 2 ]

(q the convected quantity: c, or F(c) with red cells).  A scheme is its convective weights
(a, b) = ``weights(G, F)``, an optional ``limiter`` psi for the bracketed high-order part
(applied by deferred correction, so the scheme is not linear), and whether the weights hold
only when q = c (``linear_only``):

    upwind        a = max(F, 0),  b = max(-F, 0)                          first order, bounded
    exponential   a = G (B(-Pe) - 1),  b = G (B(Pe) - 1),  Pe = F / G,  B(x) = x / (e^x - 1)
                  i.e. J = G B(-Pe) c_P - G B(Pe) c_N (Scharfetter-Gummel / FiPy's
                  exponential scheme): the exact flux of 1-D steady convection-diffusion
                  between two nodes; central, second order, for |Pe| << 1, upwind for
                  |Pe| >> 1; bounded; it blends diffusion into the weights, so it needs q = c
    tvd_vanleer   upwind plus the limited part with r = (q_U - q_UU) / (q_D - q_U) and
                  psi(r) = (r + |r|) / (1 + |r|)  (van Leer 1974): second order where the
                  solution is smooth, bounded (TVD)
    tvd_vanalbada the same with psi(r) = (r^2 + r) / (r^2 + 1), r > 0 (van Albada 1982),
                  smooth in r, which helps the deferred correction converge
    vanalbada_smooth  upwind plus F phi(a, b) / 2 with van Albada's limiter in its original
                  slope form, a = q_D - q_U, b = q_U - q_UU, and a smooth switch:
                      phi = [a (b^2 + e) + b (a^2 + e)] / (a^2 + b^2 + 2 e) w,
                      w = (1 + a b / sqrt((a b)^2 + e^2)) / 2,
                      e = SMOOTH_EPS^2 (q_U^2 + q_D^2) + (SMOOTH_FLOOR q_in)^2:
                  where |a b| >> e it is the r-form van Albada (w = 1 where ab > 0, 0 at
                  extrema), in between smooth in q (Fromm's linear scheme where both
                  differences are below sqrt(e), a scale relative to the local values, so
                  depleted regions keep the full limiter).  Second order where smooth;
                  bounded to the blend's width: 0.06-0.08 % above c_in at the Y-vein's
                  wall_avoid wall (0.4-1.2 % without the switch w).  Solved by Newton with
                  its exact Jacobian from the first step (docs/solver-notes.md: 11-15 steps
                  at 100 um where tvd_vanalbada's deferred correction takes 73 to > 150)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..registries import SCHEMES
from .faceblocks import add_counts, face_blocks


def bernoulli(x: np.ndarray) -> np.ndarray:
    """B(x) = x / (e^x - 1), with B(0) = 1, evaluated without overflow or cancellation."""
    x = np.asarray(x, float)
    out = np.empty_like(x)
    small = np.abs(x) < 1e-6
    out[small] = 1.0 - 0.5 * x[small]
    big = x > 700
    out[big] = x[big] * np.exp(-x[big])
    rest = ~(small | big)
    out[rest] = x[rest] / np.expm1(x[rest])
    return out


def upwind(G, F):
    """Upwind convective weights: the face carries the upstream cell's q."""
    return np.maximum(F, 0.0), np.maximum(-F, 0.0)


def exponential(G, F):
    """Scharfetter-Gummel weights, less the diffusive part G (module docstring)."""
    pe = np.where(G > 0, F / np.where(G > 0, G, 1.0), 0.0)
    return G * (bernoulli(-pe) - 1.0), G * (bernoulli(pe) - 1.0)


def van_leer(r: np.ndarray) -> np.ndarray:
    return (r + np.abs(r)) / (1.0 + np.abs(r))


def van_albada(r: np.ndarray) -> np.ndarray:
    """psi(r) = (r^2 + r) / (r^2 + 1) for r > 0, else 0: smooth in r (van Albada 1982)."""
    return np.where(r > 0, (r * r + r) / (r * r + 1.0), 0.0)


def d_van_leer(r: np.ndarray) -> np.ndarray:
    """psi'(r) of van Leer: 2 / (1 + r)^2 for r > 0, else 0."""
    return np.where(r > 0, 2.0 / (1.0 + np.abs(r)) ** 2, 0.0)


def d_van_albada(r: np.ndarray) -> np.ndarray:
    """psi'(r) of van Albada: (1 + 2 r - r^2) / (r^2 + 1)^2 for r > 0, else 0."""
    return np.where(r > 0, (1.0 + 2.0 * r - r * r) / (r * r + 1.0) ** 2, 0.0)


@dataclass(frozen=True)
class Scheme:
    name: str
    weights: Callable  # (G, F) -> convective weights (a, b) per face
    limiter: Callable | None = None  # psi(r) of the deferred high-order part
    dlimiter: Callable | None = None  # psi'(r), for the Newton tail of the iteration
    linear_only: bool = False  # the weights hold only for q = c (no red cells)
    smooth: bool = False  # the smooth slope limiter (vanalbada_smooth): Newton throughout
    doc: str = ""

    @property
    def deferred(self) -> bool:
        """Solved by deferred correction (the r-limited flux is not linear in q)."""
        return self.limiter is not None

    @property
    def limited(self) -> bool:
        """Has a high-order limited part (deferred, or smooth and solved by Newton)."""
        return self.limiter is not None or self.smooth


# by name; the case schema reads the names (fvsolver.registries)
SCHEMES.update({s.name: s for s in (
    Scheme("upwind", upwind, doc="first order, bounded"),
    Scheme("exponential", exponential, linear_only=True,
           doc="exact for 1-D convection-diffusion; plasma-only problems"),
    Scheme("tvd_vanleer", upwind, van_leer, d_van_leer,
           doc="bounded second order (van Leer limiter)"),
    Scheme("tvd_vanalbada", upwind, van_albada, d_van_albada,
           doc="bounded second order (van Albada limiter)"),
    Scheme("vanalbada_smooth", upwind, smooth=True,
           doc="second order, smooth van Albada slope limiter, Newton"),
)})

SMOOTH_EPS = 1e-2  # vanalbada_smooth: the limiter is linear below 1 % of the local values
SMOOTH_FLOOR = 1e-6  # ... and below 1e-6 of the inlet value (where the values vanish)


def _stencil(q, mesh, F, q_inlet):
    """Per interior face: upwind U, downwind D and far-upwind UU cells, whether the face
    has a far-upwind value (``ok``), which of those is the inlet ghost, and the ratio
    r = (q_U - q_UU) / (q_D - q_U) with its denominator (r = 0 where that vanishes)."""
    U, D, UU, ok, ghost, num, den = _differences(q, mesh, F, q_inlet)
    nonzero = np.abs(den) > 1e-300
    r = np.where(nonzero, num / np.where(nonzero, den, 1.0), 0.0)
    return U, D, UU, ok & nonzero, ghost, r, den


def _differences(q, mesh, F, q_inlet):
    """Per interior face: U, D, UU, ``ok``, ``ghost`` as in :func:`_stencil`, and the
    differences num = q_U - q_UU, den = q_D - q_U."""
    P, N = mesh.P, mesh.N
    fwd = F >= 0
    U = np.where(fwd, P, N)
    D = np.where(fwd, N, P)
    UU = np.where(fwd, mesh.UU_P, mesh.DD_N)
    ok = UU >= 0
    qUU = np.where(ok, q[np.maximum(UU, 0)], q[U])
    ghost = np.zeros(len(P), bool)
    if q_inlet is not None and mesh.inlet_face.any():
        ghost = mesh.inlet_face & fwd & ~ok
        qUU = np.where(ghost, 2.0 * q_inlet - q[U], qUU)
        ok = ok | ghost
    return U, D, UU, ok, ghost, q[U] - qUU, q[D] - q[U]


def _smooth_limiter(q, mesh, F, q_inlet, derivatives: bool = True, scale=None):
    """The vanalbada_smooth limiter per face (module docstring) and, if ``derivatives``,
    dphi/da, dphi/db and dphi/de times de/dq_U, de/dq_D (e depends on q_U and q_D).

    phi = phi_0 w: phi_0 the regularised slope form, w = (1 + t / sqrt(t^2 + e^2)) / 2 with
    t = a b the smooth switch (w -> 1 where t >> e, -> 0 where -t >> e).  With
    den = a^2 + b^2 + 2 e:  dphi_0/da = (b^2 + e + 2ab - 2a phi_0) / den,  dphi_0/db the
    same with a, b exchanged, dphi_0/de = (a + b - 2 phi_0) / den;  dw/dt = e^2 / (2 root^3),
    dw/de = -t e / (2 root^3), root = sqrt(t^2 + e^2).  Face-sized temporaries are freed as
    soon as they are used (they set the oxygen stage's peak memory)."""
    U, D, UU, ok, ghost, b, a = _differences(q, mesh, F, q_inlet)
    if scale is None:
        scale = _limiter_scale(q, q_inlet)
    qU, qD = q[U], q[D]
    e = qU * qU
    e += qD * qD
    e *= SMOOTH_EPS ** 2
    e += (SMOOTH_FLOOR * scale) ** 2
    np.maximum(e, 1e-300, out=e)
    ab = a * b
    den = a * a + b * b + 2.0 * e
    phi0 = (a * (b * b + e) + b * (a * a + e)) / den
    root = np.sqrt(ab * ab + e * e)
    w = 0.5 * (1.0 + ab / root)
    if not derivatives:
        phi0 *= w
        return U, D, UU, ok, ghost, phi0
    w_t = 0.5 * e * e / root ** 3
    del root
    d_a = (b * b + e + 2.0 * ab - 2.0 * a * phi0) / den * w + phi0 * w_t * b
    d_b = (a * a + e + 2.0 * ab - 2.0 * b * phi0) / den * w + phi0 * w_t * a
    # d/de of phi_0 w: (a + b - 2 phi_0) / den w + phi_0 dw/de, dw/de = -t w_t / e
    k = ((a + b - 2.0 * phi0) / den * w - phi0 * ab * w_t / e) * (2.0 * SMOOTH_EPS ** 2)
    del den, w_t, ab, e
    phi0 *= w
    return U, D, UU, ok, ghost, phi0, d_a, d_b, k * qU, k * qD


def _limiter_scale(q, q_inlet) -> float:
    """The smooth limiter's floor scale: the inlet value, else the largest |q|."""
    return q_inlet if q_inlet else float(np.abs(q).max(initial=0.0))


def limited_correction(scheme, q, mesh, F, q_inlet=None) -> np.ndarray:
    """Per interior face the scheme's limited part of the flux P -> N."""
    out = np.empty(len(mesh.P))
    scale = _limiter_scale(q, q_inlet)
    for s, faces, Fs in face_blocks(mesh, F):
        if scheme.smooth:
            *_, ok, _, phi = _smooth_limiter(q, faces, Fs, q_inlet, derivatives=False,
                                             scale=scale)
            out[s] = 0.5 * Fs * np.where(ok, phi, 0.0)
        else:
            out[s] = tvd_correction(q, faces, Fs, scheme.limiter, q_inlet)
    return out


def _face_jacobian(mesh, n: int, F, stencil, weights, col_scale=None):
    """The (n, n) matrix of a face flux's derivative: the weights (w_U, w_D, w_UU) at the
    columns of the faces' cells (U, D, UU), + on row P and - on row N, on the faces ``ok``
    (the far-upwind column only where it is a cell, not the inlet ghost), each column j
    times ``col_scale[j]`` if given (the chain rule's diag(dq/dc) on the right).
    ``stencil(faces, F)`` gives a block of faces' (U, D, UU, ok, ghost), ``weights(faces,
    F)`` those and their (w_U, w_D, w_UU) (:func:`face_blocks`).

    Written straight into CSR arrays with 32-bit indices, block by block of faces (no
    face-sized array of weights or cells), with no triplet list: a first pass counts each
    row's off-diagonal entries (indptr), a second sums the diagonal ones into the row's
    first slot and places the others, part by part (a row kind, a column kind, an axis:
    within one part of a block a control volume is the row of one face, or of a few where
    cells were merged, which are ranked by a sort of those few); duplicates are then summed
    in place and the arrays cut to the entries left.  A triplet list and its conversion
    were 0.5 kB per cell of the oxygen stage's peak; summing the diagonal first (each face
    gives two of its six entries there) cut the arrays from 18 to 13 entries per cell before
    the merge (9.75 after) on the half Y-vein, and the blocks the face arrays' 0.13 kB; the
    merged arrays are cut to size in place (a copy of them was 0.11 kB per cell above the
    13 entries)."""
    import scipy.sparse as sp

    def parts(s, faces, cells, w=(None, None, None)):
        U, D, UU, ok, ghost = cells
        axis = mesh.axis[s]
        columns = ((U, w[0], ok), (D, w[1], ok), (UU, w[2], ok & ~ghost))
        for b in range(3):
            on_b = axis == b
            for col, wc, m in columns:
                sel = np.flatnonzero(m & on_b)
                c = col[sel]
                for sign, row in ((1.0, faces.P), (-1.0, faces.N)):
                    yield row[sel], c, None if wc is None else sign * wc[sel]

    per_row = np.ones(n, np.int64)  # the diagonal's slot
    for s, faces, Fs in face_blocks(mesh, F):
        for rows, cols, _ in parts(s, faces, stencil(faces, Fs)):
            add_counts(per_row, rows[rows != cols])
    idx = np.int32 if n < 2 ** 31 and per_row.sum() < 2 ** 31 else np.int64
    indptr = np.zeros(n + 1, idx)
    np.cumsum(per_row, out=indptr[1:])
    del per_row
    indices, data = np.empty(int(indptr[-1]), idx), np.empty(int(indptr[-1]))
    indices[indptr[:-1]] = np.arange(n, dtype=idx)
    diag = np.zeros(n)
    fill = indptr[:-1].astype(np.int64) + 1  # each row's next free slot
    for s, faces, Fs in face_blocks(mesh, F):
        cells, w = weights(faces, Fs)
        for rows, cols, vals in parts(s, faces, cells, w):
            if col_scale is not None:
                vals = vals * col_scale[cols]
            on = rows == cols
            add_counts(diag, rows[on], vals[on])
            off = ~on
            rows, cols, vals = rows[off], cols[off], vals[off]
            if not len(rows):
                continue
            lo = int(rows.min())  # the part's rows span [lo, lo + len(k))
            k = np.bincount(rows - lo)
            pos = fill[rows]
            again = np.flatnonzero(k[rows - lo] > 1)  # rows with several faces in this part
            if len(again):
                order = again[np.argsort(rows[again], kind="stable")]
                r = rows[order]
                run = np.arange(len(r))
                start = np.maximum.accumulate(np.where(np.r_[True, r[1:] != r[:-1]], run, 0))
                pos[order] += run - start
            indices[pos] = cols
            data[pos] = vals
            fill[lo:lo + len(k)] += k
        del cells, w
    data[indptr[:-1]] = diag
    del fill, diag
    T = sp.csr_matrix((data, indices, indptr), shape=(n, n))
    T.sum_duplicates()  # in data and indices: sorted and merged into their first T.nnz
    nnz = T.nnz
    del T  # and the views of the merged entries it holds
    try:
        data.resize(nnz)  # in place (realloc): nothing else refers to these arrays now
        indices.resize(nnz)
    except ValueError:  # a tracer or profiler refers to them (fvsolver.linalg.buffers)
        data, indices = data[:nnz].copy(), indices[:nnz].copy()
    return sp.csr_matrix((data, indices, indptr), shape=(n, n))


def limited_jacobian(scheme, q, mesh, F, q_inlet=None, col_scale=None):
    """d/dq of the limited part of the residual (row P +, row N -): :func:`tvd_jacobian`,
    or for the smooth limiter

        d corr = F/2 [ phi_a (dq_D - dq_U) + phi_b (dq_U - dq_UU) + phi_e (de/dq_U dq_U
                       + de/dq_D dq_D) ]

    (the inlet ghost q_UU = 2 q_in - q_U folds its column into U's).  Checked against finite
    differences in the tests."""
    if not scheme.smooth:
        return tvd_jacobian(q, mesh, F, scheme.limiter, scheme.dlimiter, q_inlet, col_scale)
    scale = _limiter_scale(q, q_inlet)

    def stencil(faces, Fs):
        return _differences(q, faces, Fs, q_inlet)[:5]

    def weights(faces, Fs):
        U, D, UU, ok, ghost, _, d_a, d_b, e_u, e_d = _smooth_limiter(
            q, faces, Fs, q_inlet, scale=scale)
        half = 0.5 * Fs
        w_u = half * (d_b - d_a + e_u) + np.where(ghost, half * d_b, 0.0)
        return (U, D, UU, ok, ghost), (w_u, half * (d_a + e_d), -half * d_b)

    return _face_jacobian(mesh, len(q), F, stencil, weights, col_scale)


def tvd_jacobian(q: np.ndarray, mesh, F: np.ndarray, limiter, dlimiter,
                 q_inlet: float | None = None, col_scale=None):
    """d/dq of the limited part of the residual, sum over faces of +-corr (row P +, row N -),
    corr = F psi(r) (q_D - q_U) / 2, r = (q_U - q_UU) / (q_D - q_U):

        d corr = F/2 [ psi' (d q_U - d q_UU) + (psi - psi' r) (d q_D - d q_U) ]

    (the inlet ghost q_UU = 2 q_in - q_U folds its column into U's).  Checked against
    finite differences in the tests."""
    def stencil(faces, Fs):
        return _stencil(q, faces, Fs, q_inlet)[:5]

    def weights(faces, Fs):
        U, D, UU, good, ghost, r, _ = _stencil(q, faces, Fs, q_inlet)
        psi = np.where(good, limiter(r), 0.0)
        dpsi = np.where(good, dlimiter(r), 0.0)
        half = 0.5 * Fs
        w_uu = -half * dpsi
        w_d = half * (psi - dpsi * r)
        w_u = half * dpsi - w_d
        w_u = np.where(ghost, w_u - w_uu, w_u)
        return (U, D, UU, good, ghost), (w_u, w_d, w_uu)

    return _face_jacobian(mesh, len(q), F, stencil, weights, col_scale)


def tvd_correction(q: np.ndarray, mesh, F: np.ndarray, limiter=van_leer,
                   q_inlet: float | None = None) -> np.ndarray:
    """Per interior face, the high-order part F psi(r) (q_D - q_U) / 2 of the flux P -> N.

    Where the upwind cell U lies on the inlet plane (no far-upwind cell, flow along +z), the
    far-upwind value is the ghost 2 q_inlet - q_U, the linear extrapolation through the
    Dirichlet value held h/2 upstream of U.  Other faces without a far-upwind cell (next to a
    wall) get no correction.
    """
    *_, ok, _, r, den = _stencil(q, mesh, F, q_inlet)
    return 0.5 * F * np.where(ok, limiter(r), 0.0) * den
