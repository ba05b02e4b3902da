"""C3: two branches merging into a main vein (MODEL.md, "C3").

The main vessel runs along +z from the junction at the origin, z in [0, main_length]; the two
branches lie in the x-z plane at ``branch_angles_deg`` to the main axis, branch 0 on the +x
side.  Both branch inlets are cut by one grid plane z_in = -branch_length cos(min angle), so
the branch at the smaller angle is ``branch_length`` long and the other longer (equal-pressure
inlets then share one plane).  The axial extent main_length - z_in is divided into whole
voxels (:func:`~fvsolver.geometry.domain.fitted_grid`).  The vessel is symmetric about the
x-z plane: ``half_domain`` solves y >= 0 only, with that plane a mirror plane (half the cells;
the same fields, half the flow rates and O2 totals).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from ..errors import CaseError
from ..params import number_list, param, positive
from .domain import Geometry, fitted_grid, sampled_fluid_fraction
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
    half_domain: bool = param(False, None, "solve the half y >= 0 (the x-z plane is a mirror "
                              "plane); flow rates and O2 totals are then those of the half")

    def _layout(self):
        """(lumen, box lo, box hi, z_in, inlet half-widths and axis positions per branch)."""
        Rb, Rm = 0.5 * self.branch_diameter, 0.5 * self.main_diameter
        a1, a2 = np.deg2rad(self.branch_angles_deg)
        z_in = -self.branch_length * math.cos(min(a1, a2))
        ext = 2.0 * max(Rb, Rm)
        parts = [Capsule((0.0, 0.0, 0.0), (0.0, 0.0, self.main_length + ext), Rm)]
        cuts = []  # per branch: (x of its axis on the inlet plane, half-width of its cut)
        for sign, a in ((1.0, a1), (-1.0, a2)):
            d = np.array([sign * math.sin(a), 0.0, -math.cos(a)])
            parts.append(Capsule((0.0, 0.0, 0.0), tuple((abs(z_in) + ext) / math.cos(a) * d),
                                 Rb))
            cuts.append((d[0] * abs(z_in) / math.cos(a), Rb / math.cos(a)))
        xs = [x + s * w for x, w in cuts for s in (1, -1)]
        lo = (min(min(xs), -Rm), 0.0 if self.half_domain else -max(Rb, Rm), z_in)
        hi = (max(max(xs), Rm), max(Rb, Rm), self.main_length)
        return Union(tuple(parts)), lo, hi, z_in, cuts

    def check(self, case) -> None:
        if case.robots.count and self.half_domain:
            raise CaseError("geometry.half_domain", "the mirror plane needs a vessel without "
                            f"resolved robots (robots.count = {case.robots.count})")
        if case.robots.count and case.robots.layout != "explicit":
            raise CaseError("robots.layout", "y_vein takes only explicit robot centres")
        _, _, _, z_in, ((x0, w0), (x1, w1)) = self._layout()
        key = "geometry.branch_angles_deg"
        if -z_in < 0.5 * self.main_diameter:
            raise CaseError(key, f"{list(self.branch_angles_deg)}: the inlet plane lies "
                            f"{-z_in:.3g} m below the junction, less than the main vessel's "
                            "radius (the branches are nearly perpendicular to it); use "
                            "smaller angles or longer branches")
        if x0 - w0 <= x1 + w1:
            raise CaseError(key, f"{list(self.branch_angles_deg)}: the two branches overlap "
                            "on the inlet plane; use larger angles")

    def grid(self, case):
        _, lo, hi, _, _ = self._layout()
        grid = fitted_grid(lo, hi, case.grid.spacing)
        if not self.half_domain:
            return grid
        # the mirror plane y = 0 is the grid's low y side: whole voxels of dy from y = 0
        dy = grid.spacing[1]
        ny = max(1, math.ceil(hi[1] / dy - 1e-9))
        return replace(grid, shape=(grid.shape[0], ny, grid.shape[2]),
                       origin=(grid.origin[0], 0.0, grid.origin[2]))

    def fluid_fraction(self, case) -> float:
        """The share of the box inside the lumen, from the lumen's signed distance at the
        centres of a lattice of at most 64^3 points over the box (the inclined branches
        leave ~5 box cells per fluid cell)."""
        return sampled_fluid_fraction(self._layout()[0], self.grid(case))

    def build(self, case) -> Geometry:
        lumen, _, _, z_in, _ = self._layout()
        grid = self.grid(case)
        robots = explicit_robots(case.robots) if case.robots.count else ()
        check_robots(robots, lumen, grid.origin, grid.upper, grid.spacing)
        Rb, Rm = 0.5 * self.branch_diameter, 0.5 * self.main_diameter
        a1, a2 = np.deg2rad(self.branch_angles_deg)
        part = 0.5 if self.half_domain else 1.0
        inlet_area = part * math.pi * Rb * Rb * (1 / math.cos(a1) + 1 / math.cos(a2))
        side = np.sign(grid.centers(0))[:, None] * np.ones(grid.shape[1])
        return Geometry(self, grid, lumen, robots, open_ends=True, inlet_area=inlet_area,
                        outlet_area=part * math.pi * Rm * Rm, length=self.main_length - z_in,
                        hydraulic_diameter=self.main_diameter,
                        inlet_sections={"branch_0": side > 0, "branch_1": side < 0},
                        mirror_y=self.half_domain)
