"""The one nonlinear driver (fvsolver.oxygen.iteration) against its protocols, on small
problems whose answers are known: Anderson mixing on a linear fixed point, Newton's
quadratic convergence in a toy vector space, and the non-convergence error."""

from types import SimpleNamespace

import numpy as np
import pytest
import scipy.sparse as sp

from fvsolver.errors import ConvergenceError
from fvsolver.linalg.direct import DirectSolver
from fvsolver.oxygen.iteration import Anderson, iterate


def _contraction(n=6, rho=0.95, seed=3):
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    M = Q @ np.diag(np.linspace(-rho, rho, n)) @ Q.T
    return M, rng.normal(size=n)


def test_anderson_mixing_solves_a_linear_fixed_point_in_n_plus_one_steps():
    """On G(c) = M c + g with n unknowns, type-II Anderson with depth >= n is GMRES on
    (I - M) c = g: exact after n + 1 steps, where the plain iteration (rho = 0.95) has
    barely started."""
    M, g = _contraction()
    n = len(g)
    exact = np.linalg.solve(np.eye(n) - M, g)
    c_plain = c = np.zeros(n)
    acc = Anderson(depth=n)
    for _ in range(n + 1):
        dc = M @ c + g - c
        c = acc.step(c, dc)
        c = c if c is not None else M @ np.zeros(n) + g
        c_plain = M @ c_plain + g
    assert np.linalg.norm(c - exact) <= 1e-9 * np.linalg.norm(exact)
    assert np.linalg.norm(c_plain - exact) > 0.3 * np.linalg.norm(exact)
    acc.reset()
    assert acc.step(c, M @ c + g - c) is None  # one pair after a reset: no mixing yet


def test_anderson_takes_the_spaces_least_squares():
    seen = []

    def lstsq(dF, f):
        seen.append(dF.shape)
        return np.linalg.lstsq(dF, f, rcond=1e-12)[0]

    M, g = _contraction(n=4)
    acc, c = Anderson(depth=2, lstsq=lstsq), np.zeros(4)
    for _ in range(5):
        out = acc.step(c, M @ c + g - c)
        c = out if out is not None else c + (M @ c + g - c)
    assert seen and all(s[0] == 4 and s[1] <= 2 for s in seen)


class CubicSpace:
    """R(c) = A c + c^3 - b: a toy vector space of the driver's protocol (plain Newton)."""

    label = "toy"
    scheme = SimpleNamespace(deferred=False, smooth=False, dlimiter=None)

    def __init__(self, n=50):
        self.A = sp.diags([-1.0, 2.5, -1.0], [-1, 0, 1], shape=(n, n), format="csr")
        self.b = np.linspace(1.0, 3.0, n)

    def residual(self, c):
        return self.A @ c + c ** 3 - self.b

    norm = staticmethod(lambda v: float(np.linalg.norm(v)))
    lstsq = staticmethod(lambda dF, f: np.linalg.lstsq(dF, f, rcond=1e-12)[0])

    def jacobian(self, c=None):
        return (self.A + sp.diags(3 * c ** 2)).tocsr()


def test_the_driver_runs_newton_in_any_vector_space_quadratically():
    space = CubicSpace()
    c, history = iterate(space, np.zeros(50), DirectSolver(), linear=False, rtol=1e-12,
                         max_steps=30)
    assert history[-1] <= 1e-12
    assert np.linalg.norm(space.residual(c)) <= 1e-12 * np.linalg.norm(space.b)
    tail = [(a, b) for a, b in zip(history[:-1], history[1:]) if a < 1e-2 and b > 1e-14]
    assert tail and all(b <= 10 * a * a for a, b in tail)


def test_the_driver_says_when_it_does_not_converge():
    with pytest.raises(ConvergenceError, match="toy Newton"):
        iterate(CubicSpace(), np.zeros(50), DirectSolver(), linear=False, rtol=1e-12,
                max_steps=1)
