"""The multigrid V-cycle: the operator the Krylov solvers rely on."""

import numpy as np
import pytest
import scipy.sparse as sp

from fvsolver.linalg.multigrid import VCycle, geometric_hierarchy


def _ball_poisson(n=24):
    """7-point Dirichlet Laplacian on the grid points inside a ball (cut-off stencil)."""
    c = (np.arange(n) - (n - 1) / 2) / (n / 2)
    x, y, z = np.meshgrid(c, c, c, indexing="ij")
    active = x * x + y * y + z * z < 0.9
    number = np.full(active.shape, -1)
    number[active] = np.arange(int(active.sum()))
    rows, cols = [], []
    idx = np.nonzero(active)
    for a in range(3):
        for step in (-1, 1):
            nb = list(idx)
            nb[a] = nb[a] + step
            ok = (nb[a] >= 0) & (nb[a] < n)
            j = np.full(len(idx[0]), -1)
            j[ok] = number[tuple(v[ok] for v in nb)]
            keep = j >= 0
            rows.append(number[idx][keep])
            cols.append(j[keep])
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    m = int(active.sum())
    off = sp.csr_matrix((-np.ones(len(rows)), (rows, cols)), shape=(m, m))
    return (off + 6.0 * sp.identity(m)).tocsr(), active


@pytest.mark.parametrize("smoothing, bound", [("forward-backward", 0.32), ("symmetric", 0.12)])
def test_vcycle_is_symmetric_and_contracts(smoothing, bound):
    A, active = _ball_poisson()
    V = geometric_hierarchy(A, active, smoothing=smoothing, max_coarse=50)
    assert len(V.levels) >= 2
    rng = np.random.default_rng(1)
    x, y = rng.random(A.shape[0]), rng.random(A.shape[0])
    xVy, yVx = x @ V.matvec(y), y @ V.matvec(x)
    assert abs(xVy - yVx) <= 1e-12 * abs(xVy)
    # contraction of the error propagation I - V A (power iteration)
    e = rng.random(A.shape[0])
    for _ in range(20):
        e_new = e - V.matvec(A @ e)
        rho = np.linalg.norm(e_new) / np.linalg.norm(e)
        e = e_new
    assert 0 < rho < bound


def test_vcycle_matches_pyamg_cycle():
    """The same levels and smoothers give pyamg's V-cycle to rounding."""
    from pyamg.multilevel import MultilevelSolver
    from pyamg.relaxation.smoothing import change_smoothers

    A, active = _ball_poisson(16)
    V = geometric_hierarchy(A, active, smoothing="symmetric", max_coarse=30)
    levels = []
    for Al, P, R in V.levels:
        lvl = MultilevelSolver.Level()
        lvl.A, lvl.P, lvl.R = Al, P, R
        levels.append(lvl)
    last = MultilevelSolver.Level()
    last.A = (V.levels[-1][2] @ V.levels[-1][0] @ V.levels[-1][1]).tocsr()
    levels.append(last)
    ml = MultilevelSolver(levels, coarse_solver="pinv")
    sweep = ("gauss_seidel", {"sweep": "symmetric"})
    change_smoothers(ml, presmoother=sweep, postsmoother=sweep)
    b = np.random.default_rng(2).random(A.shape[0])
    ref = ml.aspreconditioner(cycle="V").matvec(b)
    assert np.allclose(V.matvec(b), ref, rtol=1e-12, atol=1e-14 * np.abs(ref).max())


def test_single_level_is_an_exact_solve():
    A, _ = _ball_poisson(6)
    V = VCycle([], A)
    b = np.arange(A.shape[0], dtype=float)
    assert np.allclose(A @ V.matvec(b), b, rtol=1e-12, atol=1e-12)


def test_unknown_smoothing_is_refused():
    A, _ = _ball_poisson(6)
    with pytest.raises(ValueError, match="smoothing"):
        VCycle([], A, "jacobi")


def test_prolongation_is_the_tensor_product_interpolation_on_the_active_points():
    """P equals the rows of P_0 (x) P_1 (x) P_2 (1-D linear interpolation: weight 1 at i/2
    for even i, 1/2 at its two coarse neighbours for odd i) at the active fine points, with
    the coarse points that no active point uses dropped: built directly, it never forms the
    whole box's product."""
    from fvsolver.linalg.multigrid import prolongation

    rng = np.random.default_rng(0)
    for shape in [(7, 6, 9), (8, 8, 8), (13, 5, 4), (1, 6, 7)]:
        active = rng.random(shape) < 0.6
        full = None
        for n in shape:
            i = np.arange(n)
            odd = i % 2 == 1
            p1 = sp.csr_matrix((np.concatenate([np.where(odd, 0.5, 1.0),
                                                np.full(int(odd.sum()), 0.5)]),
                                (np.concatenate([i, i[odd]]),
                                 np.concatenate([i // 2, i[odd] // 2 + 1]))),
                               shape=(n, n // 2 + 1))
            full = p1 if full is None else sp.kron(full, p1, format="csr")
        ref = full[np.flatnonzero(active)]
        used = np.diff(ref.tocsc().indptr) > 0
        ref = ref[:, np.flatnonzero(used)]
        P, coarse = prolongation(active)
        assert P.shape == ref.shape and np.array_equal(coarse.ravel(), used)
        assert abs(P - ref).max() == 0.0


def _convection_diffusion(n=40):
    """An upwind convection-diffusion M-matrix on an n^3 grid (nonsymmetric, as the oxygen
    Jacobians are)."""
    e = np.ones(n)
    T1 = sp.diags([-1.3 * e[:-1], 2.4 * e, -1.1 * e[:-1]], [-1, 0, 1])
    eye = sp.identity(n)
    return (sp.kron(sp.kron(T1, eye), eye) + sp.kron(sp.kron(eye, T1), eye)
            + sp.kron(sp.kron(eye, eye), T1)).tocsr()


def _mixed_signs(n=30):
    """_convection_diffusion with positive off-diagonal couplings, a row without strong
    couplings and stored zeros (as the oxygen Newton steps' preconditioning matrices have)."""
    A = _convection_diffusion(n).tolil()
    rng = np.random.default_rng(3)
    for i in rng.choice(A.shape[0], 200, replace=False):
        A[i, (i + 2 * n) % A.shape[0]] = 0.4
    A[5, :] = 0.0
    A[5, 5] = 1.0
    A = A.tocsr()
    A.data[A.indptr[7]] = 0.0  # a stored zero
    return A


@pytest.mark.parametrize("matrix", [_convection_diffusion, _mixed_signs])
@pytest.mark.parametrize("coarsening", ["RS", "PMIS"])
def test_ruge_stuben_levels_are_pyamgs_and_the_same_in_every_run(coarsening, matrix):
    """ruge_stuben_levels builds pyamg's ruge_stuben_solver hierarchy: the same C/F
    splitting on every level, the finest level's interpolation to the last bit, the coarse
    operators to rounding (1e-12 of their largest entry: their rows are summed in sorted
    order here), given the same
    random state; and PMIS's random tie-breaking is seeded: the same matrix gives the same
    levels whatever numpy's global generator holds, which it leaves as it found it."""
    import pyamg

    from fvsolver.linalg.classical import PMIS_SEED, ruge_stuben_levels

    A = matrix()
    b = np.random.default_rng(1).random(A.shape[0])
    np.random.seed(PMIS_SEED)
    cf = ("RS", {"second_pass": False}) if coarsening == "RS" else "PMIS"
    ml = pyamg.ruge_stuben_solver(A, max_coarse=400, CF=cf)
    ref = VCycle([(lv.A, lv.P, None) for lv in ml.levels[:-1]], ml.levels[-1].A).matvec(b)
    outputs = []
    for seed in (1, 2):
        np.random.seed(seed)
        before = np.random.get_state()[1].copy()
        # pyamg's draws (numpy's global state seeded so) from a generator of their own
        levels, coarse = ruge_stuben_levels(A, coarsening,
                                            rng=np.random.RandomState(PMIS_SEED))
        assert np.array_equal(np.random.get_state()[1], before)
        outputs.append(VCycle(levels, coarse).matvec(b))
    # the default generator: the same levels on every call, numpy's global state untouched
    before = np.random.get_state()[1].copy()
    first = VCycle(*ruge_stuben_levels(A, coarsening)).matvec(b)
    assert np.array_equal(VCycle(*ruge_stuben_levels(A, coarsening)).matvec(b), first)
    assert np.array_equal(np.random.get_state()[1], before)
    assert len(levels) + 1 == len(ml.levels) >= 3
    assert abs(levels[0][1] - ml.levels[0].P).max() == 0.0
    for (A_l, P_l, _), lv in zip(levels, ml.levels):
        assert A_l.shape == lv.A.shape and P_l.shape == lv.P.shape
        assert abs(A_l - lv.A).max() <= 1e-12 * abs(lv.A).max()
        assert abs(P_l - lv.P).max() <= 1e-11 * abs(lv.P).max()
    assert abs(coarse - ml.levels[-1].A).max() <= 1e-12 * abs(ml.levels[-1].A).max()
    assert np.array_equal(outputs[0], outputs[1])
    assert np.abs(outputs[0] - ref).max() <= 1e-12 * np.abs(ref).max()


def test_galerkin_levels_on_kept_coarse_spaces():
    """classical.galerkin_levels: on the matrix the prolongations were built for it gives
    that hierarchy's operators; for the matrix with its diagonal moved (as F'(c) moves the
    oxygen Jacobian's) its Galerkin operators, and a V-cycle that still preconditions."""
    from fvsolver.linalg.classical import galerkin_levels, ruge_stuben_levels
    from fvsolver.linalg.krylov import krylov_solve

    A = _convection_diffusion(24)
    levels, coarse = ruge_stuben_levels(A)
    Ps = [P for _, P, _ in levels]
    again, coarse2 = galerkin_levels(A, Ps)
    assert len(again) == len(levels)
    for (A1, P1, _), (A2, P2, _) in zip(levels, again):
        assert P1 is P2 or abs(P1 - P2).max() == 0.0
        assert abs(A1 - A2).max() <= 1e-14 * abs(A1).max()
    assert abs(coarse - coarse2).max() <= 1e-14 * abs(coarse).max()
    rng = np.random.default_rng(5)
    B = (A + sp.diags(rng.uniform(0.0, 3.0, A.shape[0]))).tocsr()  # the diagonal up to 2x
    moved, coarse_b = galerkin_levels(B, Ps)
    P0 = Ps[0]
    assert abs(moved[1][0] - (P0.T @ B @ P0)).max() <= 1e-13 * abs(moved[1][0]).max()
    b = rng.random(A.shape[0])
    res = krylov_solve(B, b, VCycle(moved, coarse_b).aspreconditioner(),
                       method="gmres_right", rtol=1e-8, maxiter=30, restart=30)
    assert res.residual <= 1e-8 and res.iterations <= 12
