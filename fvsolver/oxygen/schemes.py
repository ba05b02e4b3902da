"""Convection schemes: face coefficients selected by name (``oxygen.scheme``).

For an interior face with diffusive conductance G = D_eff A/h and volume flux F (from the
low-side cell P to the high-side cell N), a scheme gives the face flux

    J = alpha q_P - beta q_N        (q the convected quantity: c, or F(c) with red cells)

for the linear (matrix) part; ``tvd_vanleer`` adds an explicit deferred correction.

    upwind        alpha = G + max(F, 0),  beta = G + max(-F, 0)         first order, bounded
    exponential   alpha = G B(-Pe),       beta = G B(Pe),  Pe = F / G,  B(x) = x / (e^x - 1)
                  (Scharfetter-Gummel / FiPy's exponential scheme: the exact flux of 1-D
                  steady convection-diffusion between two nodes; central, second order, for
                  |Pe| << 1, upwind for |Pe| >> 1; bounded; linear problems only)
    tvd_vanleer   upwind plus  F psi(r) (q_D - q_U) / 2,  r = (q_U - q_UU) / (q_D - q_U),
                  psi(r) = (r + |r|) / (1 + |r|)  (van Leer 1974), applied by deferred
                  correction: second order where the solution is smooth, bounded (TVD)
    tvd_vanalbada the same with psi(r) = (r^2 + r) / (r^2 + 1), r > 0 (van Albada 1982),
                  smooth in r, which helps the deferred correction converge
"""

from __future__ import annotations

import numpy as np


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
    return G + np.maximum(F, 0.0), G + np.maximum(-F, 0.0)


def exponential(G, F):
    pe = np.where(G > 0, F / np.where(G > 0, G, 1.0), 0.0)
    return G * bernoulli(-pe), G * bernoulli(pe)


SCHEMES = {"upwind": upwind, "exponential": exponential, "tvd_vanleer": upwind,
           "tvd_vanalbada": upwind}
DEFERRED = {"tvd_vanleer", "tvd_vanalbada"}


def van_leer(r: np.ndarray) -> np.ndarray:
    return (r + np.abs(r)) / (1.0 + np.abs(r))


def van_albada(r: np.ndarray) -> np.ndarray:
    """psi(r) = (r^2 + r) / (r^2 + 1) for r > 0, else 0: smooth in r (van Albada 1982)."""
    return np.where(r > 0, (r * r + r) / (r * r + 1.0), 0.0)


LIMITERS = {"tvd_vanleer": van_leer, "tvd_vanalbada": van_albada}


def tvd_correction(q: np.ndarray, mesh, F: np.ndarray, limiter=van_leer,
                   q_inlet: float | None = None) -> np.ndarray:
    """Per interior face, the high-order part F psi(r) (q_D - q_U) / 2 of the flux P -> N.

    Where the upwind cell U lies on the inlet plane (no far-upwind cell, flow along +z), the
    far-upwind value is the ghost 2 q_inlet - q_U, the linear extrapolation through the
    Dirichlet value held h/2 upstream of U.  Other faces without a far-upwind cell (next to a
    wall) get no correction.  (Tried and dropped: a Newton Jacobian with psi frozen stalls,
    since the limiter is not smooth; the exact Jacobian of the van Albada flux cut the Y-vein
    wall_avoid run from 269 to 49 steps but, preconditioned by the upwind hierarchy, its GMRES
    solves made the run 6x slower.)
    """
    P, N = mesh.P, mesh.N
    fwd = F >= 0
    U = np.where(fwd, P, N)
    D = np.where(fwd, N, P)
    UU = np.where(fwd, mesh.UU_P, mesh.DD_N)
    ok = UU >= 0
    qU, qD = q[U], q[D]
    qUU = np.where(ok, q[np.maximum(UU, 0)], qU)
    if q_inlet is not None and mesh.inlet_face.any():
        ghost = mesh.inlet_face & fwd & ~ok
        qUU = np.where(ghost, 2.0 * q_inlet - qU, qUU)
        ok = ok | ghost
    num = qU - qUU
    den = qD - qU
    tiny = 1e-300
    r = np.where(np.abs(den) > tiny, num / np.where(np.abs(den) > tiny, den, 1.0), 0.0)
    psi = np.where(ok, limiter(r), 0.0)
    return 0.5 * F * psi * den
