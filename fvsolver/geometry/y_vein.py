"""C3: two branches merging into a main vein (MODEL.md, "C3").

The main vessel runs along +z from the junction at the origin, z in [0, main_length]; the two
branches lie in the x-z plane at ``branch_angles_deg`` to the main axis, branch 0 on the +x
side.  Both branch inlets are cut by one grid plane z_in = -branch_length cos(min angle), so
the branch at the smaller angle is ``branch_length`` long and the other longer (equal-pressure
inlets then share one plane).  The axial extent main_length - z_in is divided into whole
voxels (:func:`~fvsolver.geometry.domain.fitted_grid`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..errors import CaseError
from ..params import number_list, param, positive
from .domain import Geometry, fitted_grid
from .robots import check_robots, explicit_robots
from .shapes import Capsule, Union
from .vessel import BASIC_FIGURES, Vessel, register


def _angles(key, value):
    v = number_list(key, value, 2)
    if not all(0 < a < 90 for a in v):
        raise CaseError(key, "angles must be in (0, 90) degrees")
    return v


@register
@dataclass(frozen=True)
class YVein(Vessel):
    kind = "y_vein"
    case_defaults = {"robots.count": 0, "population.count": 1e12, "flow.mean_speed": 2.5e-3,
                     "flow.inlet": "pressure", "flow.outlet": "profile",
                     "grid.spacing": 0.1e-3, "oxygen.red_cells": True, "oxygen.inlet": 0.5e22}
    grid_aligned_flow: ClassVar[bool] = False
    figures = BASIC_FIGURES | {"wall_profile"}
    branch_diameter: float = param(2e-3, positive, "branch diameter [m]")
    main_diameter: float = param(2.5e-3, positive, "main-vessel diameter [m]")
    branch_length: float = param(8e-3, positive, "branch length along its axis [m]")
    main_length: float = param(8e-3, positive, "main-vessel length [m]")
    branch_angles_deg: tuple = param((30.0, 45.0), None, "branch angles to the main "
                                     "axis [deg]", parse=_angles)

    def check(self, case) -> None:
        if case.robots.count and case.robots.layout != "explicit":
            raise CaseError("robots.layout", "y_vein takes only explicit robot centres")

    def build(self, case) -> Geometry:
        h = case.grid.spacing
        Rb, Rm = 0.5 * self.branch_diameter, 0.5 * self.main_diameter
        a1, a2 = np.deg2rad(self.branch_angles_deg)
        z_in = -self.branch_length * math.cos(min(a1, a2))
        d1 = np.array([math.sin(a1), 0.0, -math.cos(a1)])
        d2 = np.array([-math.sin(a2), 0.0, -math.cos(a2)])
        ext = 2.0 * max(Rb, Rm)
        parts = [Capsule((0.0, 0.0, 0.0), (0.0, 0.0, self.main_length + ext), Rm)]
        xs = []
        for d, a in ((d1, a1), (d2, a2)):
            t_end = (abs(z_in) + ext) / math.cos(a)
            parts.append(Capsule((0.0, 0.0, 0.0), tuple(t_end * d), Rb))
            x_axis = d[0] * abs(z_in) / math.cos(a)
            xs += [x_axis + Rb / math.cos(a), x_axis - Rb / math.cos(a)]
        lumen = Union(tuple(parts))
        lo = (min(min(xs), -Rm), -max(Rb, Rm), z_in)
        hi = (max(max(xs), Rm), max(Rb, Rm), self.main_length)
        grid = fitted_grid(lo, hi, h)
        robots = explicit_robots(case.robots) if case.robots.count else ()
        check_robots(robots, lumen, grid.origin, grid.upper, grid.spacing)
        inlet_area = math.pi * Rb * Rb * (1 / math.cos(a1) + 1 / math.cos(a2))
        side = np.sign(grid.centers(0))[:, None] * np.ones(grid.shape[1])
        return Geometry(self, grid, lumen, robots, open_ends=True, inlet_area=inlet_area,
                        outlet_area=math.pi * Rm * Rm, length=self.main_length - z_in,
                        hydraulic_diameter=self.main_diameter,
                        inlet_sections={"branch_0": side > 0, "branch_1": side < 0})
