"""Vessel geometries on a voxel grid: the fluid domain, its robots and open ends.

The fluid is ``lumen minus robots`` inside the computational box; its signed distance is

    phi(x) = max( phi_lumen(x), phi_sides(x), -min_j phi_robot_j(x) )

where ``phi_sides`` closes the box laterally (x and y sides are walls).  The two z-planes of
the box are the open ends: z = z_min is the inlet, z = z_max the outlet.  A cell, or a face, is
fluid when ``phi`` at its centre is < 0.  The true wall position between two grid points is
found from the sign change of phi (:func:`~fvsolver.geometry.shapes.crossing_fraction`): that
sub-voxel information is what makes the boundary conditions second-order accurate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from ..errors import GeometryError
from ..grid import VoxelGrid
from .robots import Robot, check_robots, tube_robots
from .shapes import Box, Capsule, Everything, Sphere, Tube, Union, crossing_fraction


@dataclass(frozen=True)
class Geometry:
    kind: str
    grid: VoxelGrid
    lumen: object  # sdf of the vessel lumen (robots not removed)
    robots: tuple[Robot, ...]
    open_ends: bool  # z-min / z-max planes carry inflow / outflow
    inlet_area: float  # exact area of the inlet cross-section(s) [m^2]
    outlet_area: float
    length: float  # axial length between the open ends [m]
    radius: float = 0.0  # tube radius (straight tubes) [m]
    inlet_branches: tuple = ()  # y_vein: ((name, x_sign), ...) splitting the inlet plane
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    # ---- signed distances -------------------------------------------------------------
    def _sides(self, x, y, z):
        lo, hi = self.grid.origin, self.grid.upper
        return np.maximum(np.abs(x - 0.5 * (lo[0] + hi[0])) - 0.5 * (hi[0] - lo[0]),
                          np.abs(y - 0.5 * (lo[1] + hi[1])) - 0.5 * (hi[1] - lo[1]))

    def robot_phi(self, x, y, z):
        """min_j phi_robot_j: < 0 inside some robot (+inf when there are none)."""
        out = np.full(np.broadcast(x, y, z).shape, np.inf)
        for rb in self.robots:
            out = np.minimum(out, Sphere(rb.center, rb.radius)(x, y, z))
        return out

    def phi(self, x, y, z):
        """Signed distance of the fluid domain (< 0 in fluid)."""
        vessel = np.maximum(self.lumen(x, y, z), self._sides(x, y, z))
        if not self.robots:
            return vessel
        return np.maximum(vessel, -self.robot_phi(x, y, z))

    # ---- masks ------------------------------------------------------------------------
    def fluid_mask(self, axis: int | None = None) -> np.ndarray:
        """Boolean array: fluid cells (axis None, shape grid.shape) or fluid faces normal to axis.

        Faces normal to x or y on the box sides are never fluid (the sides are walls).
        """
        key = ("mask", axis)
        if key not in self._cache:
            m = self.phi(*self.grid.points(axis)) < 0
            m = np.broadcast_to(m, self.grid.face_shape(axis) if axis is not None
                                else self.grid.shape).copy()
            if axis in (0, 1):
                sl = [slice(None)] * 3
                for end in (0, -1):
                    sl[axis] = end
                    m[tuple(sl)] = False
            if not self.open_ends and axis == 2:
                m[:, :, 0] = m[:, :, -1] = False
            self._cache[key] = m
        return self._cache[key]

    def robot_labels(self) -> np.ndarray:
        """int array of grid.shape: index of the robot containing the cell centre, else -1."""
        x, y, z = self.grid.points()
        lab = np.full(self.grid.shape, -1, dtype=np.int32)
        for rb in self.robots:
            inside = Sphere(rb.center, rb.radius)(x, y, z) < 0
            lab[np.broadcast_to(inside, lab.shape)] = rb.index
        return lab

    def wall_fraction(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Fraction t in (0, 1] of the segment p -> q (p fluid, q not) where the wall sits."""
        return crossing_fraction(self.phi, p, q)

    @cached_property
    def fluid_cells(self) -> int:
        return int(self.fluid_mask().sum())


def _tube(case, kind: str) -> Geometry:
    g, h = case.geometry, case.grid.spacing
    R, L = 0.5 * g.diameter, g.length
    grid = VoxelGrid.covering((-R, -R, 0.0), (R, R, L), h)
    # z must start exactly at the inlet plane: shift the covering so z0 = 0
    grid = VoxelGrid(grid.shape, grid.spacing, (grid.origin[0], grid.origin[1], 0.0))
    if abs(grid.shape[2] * h[2] - L) > 1e-6 * L:
        raise GeometryError("grid.spacing", f"dz = {h[2]:g} m does not divide the length "
                            f"{L:g} m into whole voxels")
    lumen = Tube((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), R)
    robots = tube_robots(case.robots, R, L)
    check_robots(robots, lumen, grid.origin, grid.upper, h)
    return Geometry(kind, grid, lumen, robots, True, math.pi * R * R, math.pi * R * R, L, R)


def _y_vein(case) -> Geometry:
    g, h = case.geometry, case.grid.spacing
    Rb, Rm = 0.5 * g.branch_diameter, 0.5 * g.main_diameter
    a1, a2 = np.deg2rad(g.branch_angles_deg)
    # Both branch inlets lie in one grid plane z = z_in, chosen so the branch with the smaller
    # angle is branch_length long (to within dz/2: z_in is rounded to whole voxels below the
    # outlet plane) and the steeper one longer: equal-pressure inlets then share one plane.
    nz = max(1, round((g.main_length + g.branch_length * math.cos(min(a1, a2))) / h[2]))
    z_in = g.main_length - nz * h[2]
    d1 = np.array([math.sin(a1), 0.0, -math.cos(a1)])
    d2 = np.array([-math.sin(a2), 0.0, -math.cos(a2)])
    ext = 2.0 * max(Rb, Rm)
    parts = [Capsule((0.0, 0.0, 0.0), (0.0, 0.0, g.main_length + ext), Rm)]
    xs = []
    for d, a in ((d1, a1), (d2, a2)):
        t_end = (abs(z_in) + ext) / math.cos(a)
        parts.append(Capsule((0.0, 0.0, 0.0), tuple(t_end * d), Rb))
        x_axis = d[0] * abs(z_in) / math.cos(a)
        xs += [x_axis + Rb / math.cos(a), x_axis - Rb / math.cos(a)]
    lumen = Union(tuple(parts))
    lo = (min(min(xs), -Rm), -max(Rb, Rm), z_in)
    hi = (max(max(xs), Rm), max(Rb, Rm), g.main_length)
    grid = VoxelGrid.covering(lo, hi, h)
    grid = VoxelGrid((grid.shape[0], grid.shape[1], nz), grid.spacing,
                     (grid.origin[0], grid.origin[1], z_in))
    if case.robots.count and case.robots.layout != "explicit":
        raise GeometryError("robots.layout", "y_vein takes only explicit robot centres")
    robots = tube_robots(case.robots, Rb, 0.0) if case.robots.count else ()
    check_robots(robots, lumen, grid.origin, grid.upper, h)
    inlet_area = math.pi * Rb * Rb * (1 / math.cos(a1) + 1 / math.cos(a2))
    return Geometry("y_vein", grid, lumen, robots, True, inlet_area, math.pi * Rm * Rm,
                    g.main_length - z_in, Rm,
                    inlet_branches=(("branch_0", 1.0), ("branch_1", -1.0)))


def _sphere_in_box(case) -> Geometry:
    g, h = case.geometry, case.grid.spacing
    s = 0.5 * g.size
    grid = VoxelGrid.covering((-s, -s, -s), (s, s, s), h)
    if np.any(np.abs(np.asarray(grid.shape) * np.asarray(h) - g.size) > 1e-6 * g.size):
        raise GeometryError("grid.spacing", f"{list(h)} does not divide the cube edge "
                            f"{g.size:g} m into whole voxels")
    robots = tuple(Robot(i, tuple(c), case.robots.radius)
                   for i, c in enumerate(case.robots.centers))
    check_robots(robots, Box((-s,) * 3, (s,) * 3), grid.origin, grid.upper, h)
    return Geometry("sphere_in_box", grid, Everything(), robots, False, 0.0, 0.0, g.size)


def build_geometry(case) -> Geometry:
    """The voxel geometry of a case (raises GeometryError for impossible placements)."""
    kind = case.geometry.kind
    if kind in ("capillary", "straight_vein"):
        return _tube(case, kind)
    if kind == "y_vein":
        return _y_vein(case)
    if kind == "sphere_in_box":
        return _sphere_in_box(case)
    if kind == "stl":
        from .surface import stl_geometry
        return stl_geometry(case)
    raise GeometryError("geometry.kind", f"unknown kind {kind!r}")
