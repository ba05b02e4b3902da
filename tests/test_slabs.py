"""The PETSc backend's slab balancing (petsc_backend.comm.balance_layers), on counts alone:
no MPI needed."""

import numpy as np
import pytest

from fvsolver.petsc_backend.comm import balance_layers


def _check(bounds, n, size):
    assert bounds[0] == 0 and bounds[-1] == n and len(bounds) == size + 1
    assert np.all(np.diff(bounds) >= 1)


@pytest.mark.parametrize("size", [1, 2, 3, 5])
def test_even_counts_give_even_slabs(size):
    b = balance_layers(np.full(60, 10.0), size)
    _check(b, 60, size)
    assert np.ptp(np.diff(b)) <= 1


def test_skewed_counts_share_the_fluid_not_the_layers():
    counts = np.r_[np.full(10, 100.0), np.full(30, 10.0)]  # a wide inlet, a narrow tube
    b = balance_layers(counts, 2)
    _check(b, 40, 2)
    shares = [counts[b[r]:b[r + 1]].sum() for r in range(2)]
    assert abs(shares[0] - shares[1]) <= counts.max()  # within one layer of even
    assert b[1] < 20  # the even split of the layers (20) would leave 1100 against 200


def test_every_rank_keeps_a_layer_when_the_fluid_sits_in_one():
    counts = np.zeros(8)
    counts[0] = 500.0
    b = balance_layers(counts, 4)
    _check(b, 8, 4)
    with pytest.raises(ValueError, match="fewer layers than ranks"):
        balance_layers(np.ones(3), 4)
