"""A bifurcation of three straight vessels: one trunk and two branches, converging or
diverging (the 3-D piece a network run extracts, :mod:`fvsolver.network.extract`).

The junction is at the origin and the trunk lies on the z axis; the branches lie in the x-z
plane at ``branch_angles_deg`` to it (signed: a positive angle puts the branch on the +x side;
both may lie on one side).  ``converging``: the branches carry blood into the junction from
the inlet plane z_in < 0 and the trunk carries it to the outlet at z = trunk_length.
``diverging``: the mirror image in z, the trunk from the inlet at z = -trunk_length into the
junction and the branches to the outlet plane z_out > 0.  The lumen is the union of the three
capsules (exact signed distances, smooth round joins); the end plane of the branches is at the
smaller of their projected lengths, min_i L_i cos(a_i), so one branch is as long as given and
the other is cut by that plane (:meth:`Junction.branch_axis_lengths` gives both lengths as
built).  The axial extent is divided into whole voxels
(:func:`~fvsolver.geometry.domain.fitted_grid`).  Each branch's part of its end plane is a
named section: the flow through it is reported separately (``flow.branch_flows``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..errors import CaseError
from ..params import number_list, one_of, param, positive
from .domain import Geometry, fitted_grid, sampled_fluid_fraction
from .robots import check_robots, explicit_robots
from .shapes import Capsule, Union
from .vessel import BASIC_FIGURES, Vessel, register

MAX_ANGLE = 80.0  # degrees: a branch nearer perpendicular to the trunk never reaches a plane


def _angles(key, value):
    v = number_list(key, value, 2)
    if not all(0 < abs(a) <= MAX_ANGLE for a in v):
        raise CaseError(key, f"angles must be nonzero and at most {MAX_ANGLE:g} degrees from "
                        "the trunk (signed: + on the +x side)")
    return v


def _positive_pair(key, value):
    v = number_list(key, value, 2)
    if not all(x > 0 for x in v):
        raise CaseError(key, "both values must be > 0")
    return v


@register
@dataclass(frozen=True)
class Junction(Vessel):
    kind = "junction"
    case_defaults = {"robots.count": 0, "flow.inlet": "pressure", "flow.outlet": "profile",
                     "grid.spacing": 2e-6}
    grid_aligned_flow: ClassVar[bool] = False
    figures = BASIC_FIGURES
    trunk_diameter: float = param(20e-6, positive, "trunk diameter [m]")
    trunk_length: float = param(100e-6, positive, "trunk length from the junction [m]")
    branch_diameters: tuple = param((15e-6, 15e-6), None, "the two branches' diameters [m]",
                                    parse=_positive_pair)
    branch_lengths: tuple = param((100e-6, 100e-6), None, "the two branches' lengths along "
                                  "their axes [m] (the longer in z is cut at the other's end "
                                  "plane)", parse=_positive_pair)
    branch_angles_deg: tuple = param((30.0, -30.0), None, "the branches' angles to the trunk "
                                     "[deg], + on the +x side", parse=_angles)
    direction: str = param("converging", one_of(("converging", "diverging")),
                           "converging (branches in, trunk out) or diverging (trunk in)")
    section_names: tuple = param(("branch_0", "branch_1"), None, "the names of the two "
                                 "branches' end sections in flow.branch_flows",
                                 parse=lambda k, v: _names(k, v))

    @property
    def sign(self) -> float:
        """+1 when the branches run towards +z from the junction (diverging), else -1."""
        return 1.0 if self.direction == "diverging" else -1.0

    def _directions(self):
        s = self.sign
        return [np.array([math.sin(a), 0.0, s * math.cos(a)])
                for a in np.deg2rad(self.branch_angles_deg)]

    def branch_plane(self) -> float:
        """|z| of the branches' end plane: the smaller projected branch length."""
        return min(L * math.cos(math.radians(a))
                   for L, a in zip(self.branch_lengths, self.branch_angles_deg))

    def branch_axis_lengths(self) -> tuple[float, float]:
        """Each branch's axis length from the junction to its end plane, as built."""
        zb = self.branch_plane()
        return tuple(zb / math.cos(math.radians(a)) for a in self.branch_angles_deg)

    def _cuts(self):
        """Per branch: (x of its axis on the end plane, half-width of its cut there)."""
        zb = self.branch_plane()
        return [(zb * math.tan(math.radians(a)), 0.5 * d / math.cos(math.radians(a)))
                for a, d in zip(self.branch_angles_deg, self.branch_diameters)]

    def _layout(self):
        """(lumen, box lo, box hi)."""
        Rt = 0.5 * self.trunk_diameter
        zb, s = self.branch_plane(), self.sign
        ext = 2.0 * max(self.trunk_diameter, *self.branch_diameters)
        parts = [Capsule((0.0, 0.0, 0.0), (0.0, 0.0, -s * (self.trunk_length + ext)), Rt)]
        for d, dia, L in zip(self._directions(), self.branch_diameters,
                             self.branch_axis_lengths()):  # each through its end plane
            parts.append(Capsule((0.0, 0.0, 0.0), tuple((L + ext / abs(d[2])) * d), 0.5 * dia))
        xs = [Rt, -Rt] + [x + w * k for x, w in self._cuts() for k in (1, -1)] \
            + [r * k for r in (0.5 * d for d in self.branch_diameters) for k in (1, -1)]
        width = max(Rt, *(0.5 * d for d in self.branch_diameters))
        z_lo, z_hi = sorted((-s * self.trunk_length, s * zb))
        return Union(tuple(parts)), (min(xs), -width, z_lo), (max(xs), width, z_hi)

    def check(self, case) -> None:
        if case.robots.count and case.robots.layout != "explicit":
            raise CaseError("robots.layout", "junction takes only explicit robot centres")
        zb = self.branch_plane()
        reach = 0.5 * self.trunk_diameter + max(self.branch_diameters)
        if zb < reach:
            raise CaseError("geometry.branch_lengths", f"{list(self.branch_lengths)}: the "
                            f"branches' end plane lies {zb:.3g} m from the junction, less than "
                            f"the trunk's radius plus a branch diameter ({reach:.3g} m); use "
                            "longer branches or smaller angles")
        (x0, w0), (x1, w1) = self._cuts()
        if abs(x0 - x1) <= w0 + w1:
            raise CaseError("geometry.branch_angles_deg", f"{list(self.branch_angles_deg)}: "
                            "the two branches overlap on their end plane; use angles further "
                            "apart")
        if self.section_names[0] == self.section_names[1]:
            raise CaseError("geometry.section_names", "the two names must differ")

    def grid(self, case):
        _, lo, hi = self._layout()
        return fitted_grid(lo, hi, case.grid.spacing)

    def fluid_fraction(self, case) -> float:
        return sampled_fluid_fraction(self._layout()[0], self.grid(case))

    def build(self, case) -> Geometry:
        lumen, _, _ = self._layout()
        grid = self.grid(case)
        robots = explicit_robots(case.robots) if case.robots.count else ()
        check_robots(robots, lumen, grid.origin, grid.upper, grid.spacing)
        (x0, _), (x1, _) = self._cuts()
        first = (grid.centers(0) - 0.5 * (x0 + x1)) * np.sign(x0 - x1) > 0
        side = first[:, None] * np.ones(grid.shape[1], bool)
        sections = {self.section_names[0]: side, self.section_names[1]: ~side}
        trunk_area = math.pi * self.trunk_diameter ** 2 / 4
        branch_area = sum(math.pi * d * d / 4 / math.cos(math.radians(a))
                          for d, a in zip(self.branch_diameters, self.branch_angles_deg))
        diverging = self.direction == "diverging"
        return Geometry(self, grid, lumen, robots, open_ends=True,
                        inlet_area=trunk_area if diverging else branch_area,
                        outlet_area=branch_area if diverging else trunk_area,
                        length=self.trunk_length + self.branch_plane(),
                        hydraulic_diameter=self.trunk_diameter,
                        inlet_sections={} if diverging else sections,
                        outlet_sections=sections if diverging else {})


def _names(key, value) -> tuple:
    if (not isinstance(value, (list, tuple)) or len(value) != 2
            or not all(isinstance(v, str) and v for v in value)):
        raise CaseError(key, f"must be two non-empty names (got {value!r})")
    return tuple(value)
