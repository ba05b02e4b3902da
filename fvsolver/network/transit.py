"""Oxygen along segments by separation of variables: the outlet found by Newton on a
Gauss-Legendre quadrature, not by stepping.

Along a segment the sinks depend on c alone (robots k c, tissue t(c)), so the steady balance
Q dG(c)/dx = -(k c + t(c)) is autonomous and separates.  With u = ln(c / c_in) and
r(c) = k + t(c) / c (the sink per length over c, bounded as c -> 0),

    x(u)  = Q int_u^0 G'(c) / r(c) du'              (the distance at which c = c_in e^u),
    E_r   = Q int_u1^0 G'(c) k c / r(c) du',   E_t = Q int_u1^0 G'(c) (t(c) / c) c / r(c) du',
    I L   = Q int_u1^0 G'(c) c / r(c) du'           (I the mean c along the segment),

every integrand smooth in u (G' and t(c)/c are smooth in ln c).  The outlet u1 solves
x(u1) = L: x decreases monotonically in u, x'(u) = -Q G'/r, so safeguarded Newton (kept in
a bracket, bisecting when a step leaves it) converges quadratically; the samples of the
profile solve x(u_j) = j L / 8 the same way.  The quadrature is 16-point Gauss-Legendre on
panels at most one unit of u wide (the integrands change on the scale of 1 / n in u, n the
Hill exponent: 16 points per unit are exact to round-off), so each segment's balance
Q (G(c_in) - G(c_out)) = E_r + E_t holds to ~1e-15 and no step count grows with how
strongly a segment depletes.  A segment whose c would fall below ``floor`` before its end is
depleted: c = 0 beyond that point (what it carries there is below 1e-30 c_half).

The profile (u at x = j L / 8, for the trips' energies, time below a threshold and the
figures) does not need the integrand again for every Newton step: on each panel, mapped to
t in [-1, 1], the 16 values f_i = (Q G' / r)(t_i) at the Gauss nodes define the degree-15
interpolant sum_k a_k P_k(t), a_k = (2k + 1) / 2 sum_i W_i P_k(t_i) f_i (Legendre
polynomials P_k, Gauss weights W_i: discrete orthogonality), and its antiderivative from
t = -1 is again a Legendre series (17 terms, exact).  So x at the panel ends is a running
sum, and x(u_j) = x_j is solved by safeguarded Newton on the panel's polynomials alone
(F(t) = tau, F' the interpolant, > 0): no exponentials, and no evaluation of the integrand
beyond the one the segment's own integrals take at its outlet.  The interpolant agrees with
the integrand to ~1e-12 on panels of one unit of u (test), far below what the samples
feed.

A power cap makes the robots' sink min(k c, cap): a kink the quadrature would not resolve;
capped runs keep the RK4 path of :mod:`.oxygen`.
"""

from __future__ import annotations

import numpy as np
from numpy.polynomial import legendre

GL_T, GL_W = legendre.leggauss(16)
# the Legendre coefficients of the interpolant through the 16 nodes' values, and of its
# antiderivative from t = -1 (module docstring): coefficient arrays = f @ matrix.T
_ANALYSIS = (np.arange(16) + 0.5)[:, None] * (legendre.legvander(GL_T, 15) * GL_W[:, None]).T
_ANTIDERIVATIVE = legendre.legint(np.eye(16), lbnd=-1, axis=0) @ _ANALYSIS
PANEL = 1.0  # widest panel in u
MAX_PANELS = 128
NEWTON = 200  # bisection halves the bracket: ~45 steps reach round-off from any start
DEEP = 2.0  # a first guess below u = -DEEP: checked against the floor before Newton


def _integrands(segs, idx, u):
    """Q G'/r and its products with the robots' k c, the tissue's t(c), and c, at u
    (an array (problems, nodes)); ``idx`` the segment of each problem."""
    m = segs.m
    c = segs.c0[idx, None] * np.exp(u)
    x = c / m.c_half
    xn1 = x ** (m.hill_n - 1)
    dG = (1 - segs.h[idx, None]) + segs.hill[idx, None] * xn1 / (1 + x * xn1) ** 2
    tissue = segs.tissue[idx, None] / (m.tissue_c_half + c)  # t(c) / c
    robots = segs.robots[idx, None]
    base = segs.Q[idx, None] * dG / (robots + tissue)
    return base, base * robots * c, base * tissue * c, base * c


def _panels(u: np.ndarray) -> np.ndarray:
    return np.clip(np.ceil(np.abs(u) / PANEL), 1, MAX_PANELS).astype(int)


def integrals(segs, idx, u1, xi=None):
    """(x, E_r, E_t, int c dx) from u = 0 down to u1 (per problem), by panels of 16-point
    Gauss-Legendre; with ``xi`` (fractions in (0, 1)) also u at x = xi L from the same
    nodes' values (:func:`_profile`; -inf beyond a depleted segment's end u1)."""
    out = np.zeros((4, len(idx)))
    prof = None if xi is None else np.empty((len(idx), len(xi)))
    P = _panels(u1)
    for p in np.unique(P):
        k = np.flatnonzero(P == p)
        frac = ((np.arange(p)[:, None] + (GL_T[None, :] + 1) / 2) / p).ravel()
        u = u1[k, None] * frac[None, :]
        w = np.tile(GL_W / 2, p)[None, :] / p * (-u1[k])[:, None]
        values = _integrands(segs, idx[k], u)
        for j, v in enumerate(values):
            out[j, k] = (v * w).sum(axis=1)
        if xi is not None:
            prof[k] = _profile(values[0].reshape(len(k), p, 16), u1[k],
                               segs.L[idx[k]], xi)
    return out if xi is None else (out, prof)


def solve_u(segs, idx, target, floor_u, guess=None, reaches=None):
    """u with x(u) = target for each problem (safeguarded Newton, module docstring); -inf
    where the segment depletes below the floor first.  ``guess``: starting points (else the
    first-order u = -target / (Q G'/r at the inlet)); ``reaches``: problems known to get
    there above the floor (no floor check)."""
    lo, hi = floor_u.copy(), np.zeros(len(idx))
    if guess is None:
        guess = -target / _integrands(segs, idx, np.zeros((len(idx), 1)))[0][:, 0]
    u = np.clip(guess, lo, hi)
    depleted = np.zeros(len(idx), bool)
    deep = np.flatnonzero((u < -DEEP) & (True if reaches is None else ~reaches))
    if deep.size:
        depleted[deep] = integrals(segs, idx[deep], lo[deep])[0] < target[deep]
    live = np.flatnonzero(~depleted)
    for _ in range(NEWTON):
        if live.size == 0:
            break
        x = integrals(segs, idx[live], u[live])[0]
        slope = _integrands(segs, idx[live], u[live, None])[0][:, 0]  # -dx/du
        F = x - target[live]
        hi[live] = np.where(F < 0, u[live], hi[live])
        lo[live] = np.where(F > 0, u[live], lo[live])
        step = u[live] + F / slope
        inside = (step > lo[live]) & (step < hi[live])
        new = np.where(inside, step, 0.5 * (lo[live] + hi[live]))
        at_floor = (F < 0) & (u[live] <= floor_u[live] + 1e-12)
        depleted[live[at_floor]] = True
        done = (np.abs(F) <= 1e-14 * np.maximum(target[live], 1e-300)) | at_floor
        u[live] = np.where(done, u[live], new)
        live = live[~done]
    if live.size:
        raise RuntimeError("transit: Newton did not converge")  # bracketed: cannot happen
    u[depleted] = -np.inf
    return u, depleted


_RECUR = [((2 * k + 1) / (k + 1), k / (k + 1)) for k in range(17)]


def _legendre_sums(t, a, b):
    """sum_k a_k P_k(t) and sum_k b_k P_k(t) for coefficient rows a (17, n), b (16, n)
    (Bonnet's recurrence (k + 1) P_{k+1} = (2k + 1) t P_k - k P_{k-1})."""
    p_prev, p = np.ones_like(t), t
    fa = a[0] + a[1] * t
    fb = b[0] + b[1] * t
    for k in range(1, len(a) - 1):
        c1, c2 = _RECUR[k]
        p_prev, p = p, c1 * t * p - c2 * p_prev
        fa += a[k + 1] * p
        if k + 1 < len(b):
            fb += b[k + 1] * p
    return fa, fb


def _profile(f, ends, L, xi):
    """u at x = xi L for problems with one panel count p, from the integrand Q G'/r at the
    panels' Gauss nodes ``f`` (n, p, 16) down to ``ends``, by the panels' Legendre series
    (module docstring); -inf beyond the end (a depleted segment)."""
    n, p, J = f.shape[0], f.shape[1], len(xi)
    half = -ends / (2 * p)  # dx = half f dt on every panel
    anti, interp = f @ _ANTIDERIVATIVE.T, f @ _ANALYSIS.T  # (n, p, 17), (n, p, 16)
    x_end = np.cumsum(half[:, None] * anti.sum(axis=2), axis=1)  # P_k(1) = 1
    x_start = np.column_stack([np.zeros(n), x_end[:, :-1]])
    target = (L[:, None] * np.asarray(xi)[None, :]).ravel()  # (n J,)
    rows = np.repeat(np.arange(n), J)
    panel = np.minimum((x_end[rows] < target[:, None]).sum(axis=1), p - 1)
    a = np.ascontiguousarray(anti[rows, panel].T)  # (17, n J): rows contiguous
    b = np.ascontiguousarray(interp[rows, panel].T)
    tau = (target - x_start[rows, panel]) / half[rows]  # F(t) = tau on that panel
    total = a.sum(axis=0)
    reach = tau < total * (1 + 1e-12)  # beyond: the segment depleted before
    t = np.clip(2 * tau / total - 1, -1.0, 1.0)
    lo, hi = np.full(n * J, -1.0), np.ones(n * J)
    live = np.flatnonzero(reach)
    for _ in range(NEWTON):
        if live.size == 0:
            break
        whole = live.size == n * J  # no gathers while every problem is live
        F, dF = _legendre_sums(t if whole else t[live], a if whole else a[:, live],
                               b if whole else b[:, live])
        r = F - tau[live]
        hi[live] = np.where(r > 0, t[live], hi[live])
        lo[live] = np.where(r < 0, t[live], lo[live])
        step = t[live] - r / dF
        inside = (step > lo[live]) & (step < hi[live])
        done = np.abs(r) <= 1e-14 * np.maximum(np.abs(tau[live]), total[live] * 1e-3)
        t[live] = np.where(done, t[live], np.where(inside, step, 0.5 * (lo[live] + hi[live])))
        live = live[~done]
    u_j = ends[rows] * (panel + (t + 1) / 2) / p
    return np.where(reach, u_j, -np.inf).reshape(n, J)


def integrate(segs, floor: float, samples: int):
    """Every segment of ``segs``: (u_out, E_r, E_t, I) and u at ``samples`` + 1 points."""
    k = len(segs.c0)
    idx = np.arange(k)
    floor_u = np.log(floor / segs.c0)
    u1, depleted = solve_u(segs, idx, segs.L.copy(), floor_u)
    ends = np.where(depleted, floor_u, u1)
    (x, e_r, e_t, cx), uj = integrals(segs, idx, ends, np.arange(1, samples) / samples)
    out = np.stack([u1, e_r, e_t, cx / segs.L])
    prof = np.column_stack([np.zeros(k), uj, u1])
    return out, prof, np.full(k, 16 * _panels(ends))
