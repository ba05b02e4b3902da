"""Geometry stage: vessel kinds (one module each), robot placement, voxel masks, STL surfaces.

Importing the package registers the shipped kinds; :func:`build_geometry` voxelizes a case.
"""

# registration order is the order of the key table: the paper's cases, then the others
from . import capillary, straight_vein, y_vein  # noqa: F401, I001
from . import sphere_in_box, cell_robot, stl, junction  # noqa: F401, I001
from .domain import Geometry, WallLine
from .robots import Robot, axial_positions
from .vessel import VESSELS, Vessel, register, unregister, vessel_class


def build_geometry(case) -> Geometry:
    """The voxel geometry of a case (raises GeometryError for impossible placements)."""
    from .domain import say_fitted

    geometry = case.geometry.build(case)
    if case.robots.values:  # sources among the robots
        from .robots import with_values

        geometry.robots = with_values(geometry.robots, case.robots.values,
                                      case.robots.patches)
    if case.robots.patches:  # pumps on part of each robot's surface, the rest reflecting
        from .robots import with_patches

        geometry.robots = with_patches(geometry.robots, case.robots.patches,
                                       case.robots.patch_fraction, max(geometry.grid.spacing))
    say_fitted()
    return geometry


__all__ = ["Geometry", "Robot", "VESSELS", "Vessel", "WallLine", "axial_positions",
           "build_geometry", "register", "unregister", "vessel_class"]
