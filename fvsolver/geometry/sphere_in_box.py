"""Absorbing robots in a cube whose six faces hold c = oxygen.inlet, no flow: one at the
centre is the verification case with an exact answer
(:func:`fvsolver.gallery.sphere_in_box_exact`); several (``robots.centers``) are a group of
robots competing for oxygen in still plasma (:func:`fvsolver.gallery.robot_group`)."""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import CaseError
from ..params import param, positive
from .domain import Geometry, fitted_grid
from .robots import check_robots, explicit_robots
from .shapes import Box, Everything
from .vessel import Vessel, register


@register
@dataclass(frozen=True)
class SphereInBox(Vessel):
    kind = "sphere_in_box"
    case_defaults = {"robots.count": 1, "robots.layout": "explicit",
                     "robots.centers": ((0.0, 0.0, 0.0),), "flow.model": "none",
                     "grid.spacing": 0.2e-6}
    size: float = param(16e-6, positive, "cube edge [m]")

    def check(self, case) -> None:
        if case.robots.layout != "explicit":
            raise CaseError("robots.layout", "sphere_in_box places its robots at "
                            "robots.centers: 'explicit'")
        if case.robots.count < 1:
            raise CaseError("robots.count", "sphere_in_box holds at least one robot")

    def grid(self, case):
        s = 0.5 * self.size
        return fitted_grid((-s,) * 3, (s,) * 3, case.grid.spacing, fit=(True, True, True))

    def build(self, case) -> Geometry:
        s = 0.5 * self.size
        grid = self.grid(case)
        robots = explicit_robots(case.robots)
        check_robots(robots, Box((-s,) * 3, (s,) * 3), grid.origin, grid.upper, grid.spacing)
        # hydraulic diameter of a square section of edge s: 4 s^2 / 4 s
        return Geometry(self, grid, Everything(), robots, open_ends=False, dirichlet_box=True,
                        inlet_area=0.0, outlet_area=0.0, length=self.size,
                        hydraulic_diameter=self.size, wall_line=None)
