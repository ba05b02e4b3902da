"""Vessel kinds as objects: a new kind is one class, and the rules every kind shares."""

import logging
import math
from dataclasses import dataclass

import numpy as np
import pytest

from fvsolver import run_case
from fvsolver.case import case_from_dict, parameter_table
from fvsolver.errors import CaseError, GeometryError
from fvsolver.geometry import Geometry, Vessel, build_geometry, register, unregister
from fvsolver.geometry.domain import fitted_grid
from fvsolver.geometry.shapes import Box
from fvsolver.params import param, positive


@dataclass(frozen=True)
class SquareDuct(Vessel):
    """A square duct of side ``width`` along z: the whole of a new kind."""

    kind = "square_duct"
    case_defaults = {"robots.count": 0, "grid.spacing": 0.5e-6}
    width: float = param(4e-6, positive, "duct side [m]")
    length: float = param(8e-6, positive, "duct length along z [m]")

    def build(self, case) -> Geometry:
        w, L = self.width, self.length
        grid = fitted_grid((-w / 2, -w / 2, 0.0), (w / 2, w / 2, L), case.grid.spacing)
        lumen = Box((-w / 2, -w / 2, -L), (w / 2, w / 2, 2 * L))
        return Geometry(self, grid, lumen, (), open_ends=True, inlet_area=w * w,
                        outlet_area=w * w, length=L, hydraulic_diameter=w)


@pytest.fixture
def duct():
    register(SquareDuct)
    yield SquareDuct
    unregister(SquareDuct.kind)


def square_duct_resistance(mu, length, width):
    """dp / Q of fully developed flow in a square duct: Q = w^4 G / (12 mu) (1 - 192 / pi^5
    sum_{n odd} tanh(n pi / 2) / n^5) (e.g. White, Viscous Fluid Flow, eq. 3-48)."""
    s = sum(math.tanh(n * math.pi / 2) / n ** 5 for n in range(1, 200, 2))
    return 12 * mu * length / (width ** 4 * (1 - 192 / math.pi ** 5 * s))


def test_a_new_kind_is_one_class_and_runs_end_to_end(duct):
    case = case_from_dict({"geometry": {"kind": "square_duct"},
                           "output": {"vtk": False, "plots": False}})
    assert case.geometry == SquareDuct() and case.robots.count == 0
    assert "`geometry.width`" in parameter_table()
    with pytest.raises(CaseError) as err:
        case_from_dict({"geometry": {"kind": "square_duct", "widht": 1e-6}})
    assert err.value.key == "geometry.widht" and "square_duct" in str(err.value)
    s = run_case(case)
    exact = square_duct_resistance(case.flow.viscosity, 8e-6, 4e-6)
    fine = run_case(case.with_overrides({"grid.spacing": 0.25e-6, "oxygen.enabled": False}))
    errors = [r.flow.pressure_drop / r.flow.flow_rate / exact - 1 for r in (s, fine)]
    # measured: -5.55 % at 8 voxels across, -1.47 % at 16 (order 1.91; -0.37 % at 32)
    assert abs(errors[1]) < 0.02 and math.log2(errors[0] / errors[1]) > 1.8
    assert s.flow.divergence_max * 0.5e-6 / case.flow.mean_speed < 1e-8
    ox = s.oxygen
    assert ox.scheme == "exponential" and abs(ox.balance_relative_error) < 1e-8
    assert 0 <= ox.c.min() and ox.c.max() <= 1 + 1e-12
    assert s.to_dict()["oxygen"]["profiles"]["wall"]["c"]


def test_unknown_kind_lists_the_registered_ones():
    with pytest.raises(CaseError) as err:
        case_from_dict({"geometry": {"kind": "torus"}})
    assert err.value.key == "geometry.kind"
    assert "capillary, straight_vein, y_vein, sphere_in_box, cell_robot, stl" in str(err.value)


def test_spacing_that_does_not_divide_the_length_is_fitted(caplog):
    """One rule for every kind: an extent fixed by the vessel is divided into whole voxels,
    and the spacing used is reported.  (Before, tubes and the cube refused such a spacing.)"""
    caplog.set_level(logging.INFO, logger="fvsolver.geometry.domain")
    g = build_geometry(case_from_dict({"robots": {"count": 0}, "grid": {"spacing": 0.3e-6}}))
    assert g.grid.shape[2] == 113 and g.grid.spacing == (0.3e-6, 0.3e-6, 34e-6 / 113)
    assert "dz = 3.00885e-07 m used" in caplog.text
    g = build_geometry(case_from_dict({"geometry": {"kind": "sphere_in_box", "size": 8e-6},
                                       "grid": {"spacing": 0.23e-6}}))
    assert g.grid.shape == (35, 35, 35)
    np.testing.assert_allclose(g.grid.spacing, 8e-6 / 35, rtol=1e-15)
    np.testing.assert_allclose(g.grid.origin, -4e-6, rtol=1e-15)
    # a spacing that divides is kept exactly
    g = build_geometry(case_from_dict({}))
    assert g.grid.spacing == (0.25e-6,) * 3 and g.grid.shape == (32, 32, 136)


def test_y_vein_branch_is_its_length_and_hydraulic_diameter_is_the_main_vessel():
    g = build_geometry(case_from_dict({"geometry": {"kind": "y_vein"},
                                       "grid": {"spacing": 0.4e-3}}))
    assert g.grid.origin[2] == pytest.approx(-8e-3 * math.cos(math.radians(30)), rel=1e-12)
    assert g.grid.upper[2] == pytest.approx(8e-3, rel=1e-12)
    assert g.hydraulic_diameter == 2.5e-3
    assert set(g.inlet_sections) == {"branch_0", "branch_1"}


@pytest.mark.slow
def test_pries_hematocrit_uses_the_vessel_hydraulic_diameter(tmp_path):
    """"pries" reads the hydraulic diameter of the vessel (4 A / P), whatever the kind: a
    2 mm STL lumen gets pries(2 mm) = 0.45, not the capillary's pries(8 um) = 0.34."""
    from fvsolver.geometry.surface import export_stl
    from fvsolver.oxygen.blood import pries_hematocrit

    tube = build_geometry(case_from_dict({"geometry": {"kind": "straight_vein",
                                                       "length": 2e-3},
                                          "grid": {"spacing": 0.125e-3}}))
    path = export_stl(tube, tmp_path / "vein.stl")
    case = case_from_dict({"geometry": {"kind": "stl", "path": str(path)},
                           "grid": {"spacing": 0.125e-3}, "flow": {"model": "none"},
                           "oxygen": {"red_cells": True, "inlet": 5e21},
                           "output": {"vtk": False, "plots": False}})
    s = run_case(case)
    assert s.geometry.hydraulic_diameter == pytest.approx(2e-3, rel=0.05)
    assert s.oxygen.hematocrit == pytest.approx(
        pries_hematocrit(s.geometry.hydraulic_diameter), rel=1e-12)
    assert s.oxygen.hematocrit == pytest.approx(0.45, abs=1e-3)
    assert pries_hematocrit(8e-6) == pytest.approx(0.3385, abs=1e-4)  # the old value


def test_y_vein_with_a_robot_reports_its_own_empty_vessel_drop():
    """A Y-vein with a robot reports its own empty-vessel drop (the vessel solved again
    without its robots): the robot raises the resistance."""
    case = case_from_dict({"geometry": {"kind": "y_vein"}, "grid": {"spacing": 0.2e-3},
                           "robots": {"count": 1, "layout": "explicit", "radius": 0.8e-3,
                                      "centers": [[0.0, 0.0, 4e-3]]},
                           "oxygen": {"enabled": False},
                           "output": {"vtk": False, "plots": False}})
    s = run_case(case)
    ratio = s.flow.pressure_drop / s.flow.pressure_drop_empty
    assert 1.05 < ratio < 3.0
    empty = run_case(case.with_overrides({"robots.count": 0, "robots.centers": []}))
    assert s.flow.pressure_drop_empty == pytest.approx(empty.flow.pressure_drop, rel=1e-7)


@pytest.mark.parametrize("suffix", [".vtu", ".msh", ".vtk"])
def test_a_lumen_surface_in_another_format_is_the_stl_one(tmp_path, suffix):
    """The lumen's surface written by meshio as VTK XML, Gmsh or legacy VTK voxelizes to
    the STL's geometry: the same fluid cells and hydraulic diameter."""
    import meshio
    import trimesh

    from fvsolver.geometry.surface import export_stl

    tube = build_geometry(case_from_dict({"geometry": {"kind": "straight_vein",
                                                       "length": 2e-3},
                                          "grid": {"spacing": 0.25e-3}}))
    stl = export_stl(tube, tmp_path / "vein.stl")
    mesh = trimesh.load(stl, force="mesh")
    cells = [("triangle", np.asarray(mesh.faces))]
    other = tmp_path / f"vein{suffix}"
    meshio.write(other, meshio.Mesh(np.asarray(mesh.vertices), cells),
                 **({"file_format": "gmsh22", "binary": False} if suffix == ".msh" else {}))
    a, b = (build_geometry(case_from_dict({"geometry": {"kind": "stl", "path": str(p)},
                                           "grid": {"spacing": 0.25e-3}}))
            for p in (stl, other))
    assert a.fluid_cells == b.fluid_cells > 0
    assert np.array_equal(a.fluid_mask(), b.fluid_mask())
    assert b.hydraulic_diameter == pytest.approx(a.hydraulic_diameter, rel=1e-12)


def test_a_volume_mesh_without_its_surface_is_refused_naming_the_path(tmp_path):
    import meshio

    path = tmp_path / "tet.vtu"
    pts = np.array([[0, 0, 0], [1e-3, 0, 0], [0, 1e-3, 0], [0, 0, 1e-3]], float)
    meshio.write(path, meshio.Mesh(pts, [("tetra", np.array([[0, 1, 2, 3]]))]))
    case = case_from_dict({"geometry": {"kind": "stl", "path": str(path)},
                           "grid": {"spacing": 0.25e-3}})
    with pytest.raises(GeometryError, match="tetra") as err:
        build_geometry(case)
    assert err.value.key == "geometry.path"


def test_quadrilateral_surfaces_are_split_into_a_closed_triangulation(tmp_path):
    import meshio

    from fvsolver.geometry.stl import _read_meshio

    pts = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], float)
    quads = np.array([[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2],
                      [1, 3, 7, 5]])  # the unit cube, outward normals
    path = tmp_path / "cube.vtk"
    meshio.write(path, meshio.Mesh(pts, [("quad", quads)]))
    mesh = _read_meshio(path)
    assert len(mesh.faces) == 12 and mesh.is_watertight
    assert abs(mesh.volume) == pytest.approx(1.0, rel=1e-12)
