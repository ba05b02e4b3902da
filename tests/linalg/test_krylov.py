"""MINRES and the saddle-point solve against a direct solve."""

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

from fvsolver.errors import ConvergenceError
from fvsolver.linalg import minres_p, solve_saddle


def _saddle(n_u=(40, 30), n_p=25, seed=0):
    rng = np.random.default_rng(seed)
    blocks = []
    for n in n_u:
        M = sp.random(n, n, density=0.1, random_state=rng)
        blocks.append((M @ M.T + n * sp.identity(n)).tocsr())
    B = sp.random(n_p, sum(n_u), density=0.2, random_state=rng).tocsr()
    B = B + sp.hstack([sp.identity(n_p), sp.csr_matrix((n_p, sum(n_u) - n_p))])
    K = sp.bmat([[sp.block_diag(blocks), B.T], [B, None]]).tocsr()
    return blocks, B.tocsr(), K, rng.random(K.shape[0])


def test_minres_reaches_the_true_residual():
    blocks, B, K, b = _saddle()
    d = 1.0 / np.abs(K.diagonal() + (K.diagonal() == 0))

    def P(r, out):
        np.multiply(d, r, out=out)
        return out

    def Kx(x, out):
        np.copyto(out, K @ x)
        return out

    x, its, res, hist = minres_p(Kx, b, P, rtol=1e-10, maxiter=500)
    assert res <= 1e-10
    assert np.linalg.norm(b - K @ x) / np.linalg.norm(b) == pytest.approx(res, rel=1e-6)
    assert np.allclose(x, spsolve(K.tocsc(), b), rtol=1e-7, atol=1e-9)
    assert len(hist) == its + 1


@pytest.mark.parametrize("workers", [1, 2])
def test_solve_saddle_matches_direct_solve(workers):
    """Also checks the blockwise product K x (serial, and split over helper processes)."""
    blocks, B, K, b = _saddle(n_u=(60, 50, 40), n_p=45, seed=3)
    x, info = solve_saddle(blocks, B, b, rtol=1e-10, workers=workers)
    assert info.residual <= 1e-10
    assert np.allclose(x, spsolve(K.tocsc(), b), rtol=1e-7, atol=1e-9)


def test_solve_saddle_raises_when_maxiter_is_too_small():
    blocks, B, K, b = _saddle(seed=4)
    with pytest.raises(ConvergenceError):
        solve_saddle(blocks, B, b, rtol=1e-12, maxiter=3)


def test_minres_agrees_with_scipys_minres():
    """The same preconditioned MINRES recurrence as scipy.sparse.linalg.minres: the same
    solution and, to within an iteration or two, the same count."""
    from scipy.sparse.linalg import LinearOperator, minres

    blocks, B, K, b = _saddle(seed=5)
    d = 1.0 / np.abs(K.diagonal() + (K.diagonal() == 0))
    x, its, res, _ = minres_p(lambda v, out: np.copyto(out, K @ v) or out, b,
                              lambda r, out: np.multiply(d, r, out=out), rtol=1e-11,
                              maxiter=500)
    M = LinearOperator(K.shape, matvec=lambda r: d * r)
    counted = []
    y, info = minres(K, b, M=M, rtol=1e-11, maxiter=500, callback=lambda _: counted.append(1))
    assert info == 0 and res <= 1e-11
    np.testing.assert_allclose(x, y, rtol=1e-8, atol=1e-10 * np.abs(y).max())
    assert abs(its - len(counted)) <= 3


def _poisson(n=400):
    e = np.ones(n)
    return sp.diags([-e[:-1], 2 * e, -e[:-1]], [-1, 0, 1], format="csr"), np.ones(n)


@pytest.mark.parametrize("method", ["gmres", "cg"])
def test_krylov_solve_reports_the_iterations_it_ran(method):
    from fvsolver.linalg import krylov_solve

    A, b = _poisson()
    short = krylov_solve(A, b, None, method=method, rtol=1e-10, maxiter=7)
    assert short.iterations == 7 and short.residual > 1e-3
    assert short.residual == pytest.approx(np.linalg.norm(b - A @ short.x) / np.linalg.norm(b))
    full = krylov_solve(A, b, None, method=method, rtol=1e-10, maxiter=2000, restart=400)
    assert full.residual < 1e-9 and 7 < full.iterations <= 2000


def test_helpers_change_nothing_to_the_last_bit():
    """The saddle product sums its block pieces in block order, with or without helpers, so
    a study's numbers do not depend on how a point was run."""
    blocks, B, K, b = _saddle(n_u=(60, 50, 40), n_p=45, seed=3)
    x1, i1 = solve_saddle(blocks, B, b, rtol=1e-10, workers=1)
    x2, i2 = solve_saddle(blocks, B, b, rtol=1e-10, workers=2)
    assert i1.iterations == i2.iterations
    np.testing.assert_array_equal(x1, x2)
