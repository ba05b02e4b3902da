"""Geometry stage: signed-distance shapes, robot placement, voxel masks, STL surfaces."""

from .robots import Robot, axial_positions
from .vessels import Geometry, build_geometry

__all__ = ["Geometry", "Robot", "axial_positions", "build_geometry"]
