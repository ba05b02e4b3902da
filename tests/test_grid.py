import numpy as np

from fvsolver.grid import VoxelGrid


def test_covering_grid_is_centred_and_covers():
    g = VoxelGrid.covering((-1.0, -1.0, 0.0), (1.0, 1.0, 3.0), (0.3, 0.5, 1.0))
    assert g.shape == (7, 4, 3)
    np.testing.assert_allclose(np.asarray(g.origin) + 0.5 * np.asarray(g.shape) * g.spacing,
                               [0.0, 0.0, 1.5])
    assert g.face_shape(0) == (8, 4, 3)
    np.testing.assert_allclose(g.nodes(2), [0.0, 1.0, 2.0, 3.0])
    np.testing.assert_allclose(g.centers(1), [-0.75, -0.25, 0.25, 0.75])
