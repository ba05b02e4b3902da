"""The Y-vein's fluid share, sampled without voxelizing, for the memory estimate."""

import pytest


@pytest.mark.parametrize("half", [False, True])
def test_y_vein_fluid_fraction_matches_the_voxelized_geometry(root, half):
    from fvsolver import load_case
    from fvsolver.geometry import build_geometry
    from fvsolver.resources import BASE, STOKES, estimate_peak_memory

    case = load_case(root / "cases" / "y_vein.toml",
                     {"grid.spacing": 0.25e-3, "geometry.half_domain": half})
    f = case.geometry.fluid_fraction(case)
    geom = build_geometry(case)
    assert f == pytest.approx(geom.fluid_cells / geom.grid.n_cells, rel=0.03)
    grid = case.geometry.grid(case)
    # the estimate charges the solid part of the box far less than a fluid cell
    assert estimate_peak_memory(case, grid) - BASE < 0.4 * grid.n_cells * STOKES
