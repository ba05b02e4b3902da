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
