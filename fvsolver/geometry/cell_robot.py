"""A robot beside a red cell in still plasma (paper figure "cell robot concentration").

The cube of edge ``size`` centred on the origin holds a red cell (axis z) held at c =
oxygen.inlet (relative 1: its haemoglobin buffers the plasma at its
surface) and one absorbing robot (c = 0) at the smallest surface-to-surface distance
``gap`` from it, either beside the cell's rim (``side = "rim"``: centre on +x in the cell's
plane) or facing its dimple (``"face"``: centre on +z); the pair, from the cell's far side
to the robot's, is centred in the box.  No flow.  The cell's shape is

- ``"biconcave"``: the Evans-Fung (1972) disc, scaled to the diameter D,
      z(r) = +-(1/2) sqrt(1 - rho^2) (c0 + c1 rho^2 + c2 rho^4),   rho = 2 r / D,
      (c0, c1, c2) = (0.81, 7.83, -4.39) um x D / 7.82 um
  (thickness 0.81 um at the centre, 2.57 um at the thickest, rho = 0.7, for D = 7.82 um);
- ``"sphere"``: a sphere of diameter D, for the verification against the exact two-sphere
  problem (:mod:`.two_spheres`).

The far field: the six faces hold c = oxygen.inlet (``far_field = "plasma"``: plasma in
equilibrium with the cells around, a box of finite size; its effect on the uptake is
measured in docs/cell_robot.md), or, for the sphere only, the exact two-sphere solution
that tends to oxygen.inlet at infinity (``"exact"``: the discrete solution in the box then
converges to the unbounded problem's, which is what the verification needs), or to 0
(``"release"``: the sphere, held at oxygen.inlet, is a source releasing oxygen into plasma
that has none, as a transport robot emptying its tank beside a main robot; the share of the
release the robot takes, -C_12 / C_11 exactly, tends to a / d for a point source at a
distance d from the robot's centre: docs/storage.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import CaseError, GeometryError
from ..params import one_of, param, positive
from .domain import Geometry, fitted_grid
from .robots import MIN_VOXELS_PER_RADIUS, Robot
from .shapes import Everything
from .two_spheres import images
from .vessel import Vessel, register

EVANS_FUNG = (0.81e-6, 7.83e-6, -4.39e-6)  # c0, c1, c2 for D = 7.82 um
EVANS_FUNG_D = 7.82e-6


@dataclass(frozen=True)
class Biconcave:
    """Evans-Fung red cell, axis z through ``center``: phi < 0 inside, 0 on the surface (not a
    distance inside the disc; the exact distance to the rim circle outside it)."""

    center: tuple[float, float, float]
    diameter: float

    def half_thickness(self, r):
        rho2 = np.minimum((2 * np.asarray(r) / self.diameter) ** 2, 1.0)
        c0, c1, c2 = (c * self.diameter / EVANS_FUNG_D for c in EVANS_FUNG)
        return 0.5 * np.sqrt(1 - rho2) * (c0 + c1 * rho2 + c2 * rho2 ** 2)

    def __call__(self, x, y, z):
        cx, cy, cz = self.center
        r = np.sqrt((x - cx) ** 2 + (y - cy) ** 2)
        dz = np.abs(z - cz)
        R = 0.5 * self.diameter
        return np.where(r < R, dz - self.half_thickness(r), np.sqrt((r - R) ** 2 + dz ** 2))

    def distance_from_axis_point(self, zc: float) -> float:
        """Smallest distance from (0, 0, zc) (above the cell) to its surface."""
        from scipy.optimize import minimize_scalar  # (imported here: 0.6 s at every start)

        R = 0.5 * self.diameter
        f = lambda r: np.hypot(r, zc - self.half_thickness(r))  # noqa: E731
        rs = np.linspace(0, R, 801)
        k = int(np.argmin(f(rs)))
        lo, hi = rs[max(k - 1, 0)], rs[min(k + 1, len(rs) - 1)]
        return float(minimize_scalar(f, bounds=(lo, hi), method="bounded",
                                     options={"xatol": 1e-14}).fun)


@register
@dataclass(frozen=True)
class CellRobot(Vessel):
    kind = "cell_robot"
    case_defaults = {"robots.count": 1, "flow.model": "none", "grid.spacing": 0.25e-6}
    figures = frozenset({"concentration_slice"})
    study_figures = frozenset({"gap_uptake"})
    size: float = param(24e-6, positive, "cube edge [m], the pair centred in it")
    cell: str = param("biconcave", one_of(("biconcave", "sphere")),
                      "red cell: Evans-Fung biconcave disc, or a sphere (verification)")
    cell_diameter: float = param(7.8e-6, positive, "red-cell diameter D [m]")
    gap: float = param(0.5e-6, positive, "robot surface to cell surface, smallest [m]")
    side: str = param("rim", one_of(("rim", "face")),
                      "robot beside the cell's rim (+x) or facing its dimple (+z)")
    far_field: str = param("plasma", one_of(("plasma", "exact", "release")),
                           "box faces: c = oxygen.inlet, or (sphere) the exact two-sphere "
                           "field tending to oxygen.inlet ('exact') or to 0 ('release': "
                           "the sphere a source in plasma without oxygen)")

    def check(self, case) -> None:
        if case.robots.count != 1:
            raise CaseError("robots.count", "cell_robot holds exactly one robot")
        if case.flow.model != "none":
            raise CaseError("flow.model", "cell_robot is still plasma: 'none'")
        if case.oxygen.red_cells:
            raise CaseError("oxygen.red_cells", "cell_robot solves the plasma between one "
                            "cell and one robot: false")
        if self.far_field != "plasma" and self.cell != "sphere":
            raise CaseError("geometry.far_field", f"{self.far_field!r} exists for "
                            "geometry.cell = 'sphere' only")

    def grid(self, case):
        s = 0.5 * self.size
        return fitted_grid((-s,) * 3, (s,) * 3, case.grid.spacing, fit=(True, True, True))

    def robot_center(self, a: float) -> tuple[float, float, float]:
        """The robot's centre with the cell's centre at the origin."""
        R = 0.5 * self.cell_diameter
        if self.cell == "sphere" or self.side == "rim":
            d = R + self.gap + a
            return (d, 0.0, 0.0) if self.side == "rim" else (0.0, 0.0, d)
        from scipy.optimize import brentq

        body = Biconcave((0.0, 0.0, 0.0), self.cell_diameter)
        zc = brentq(lambda z: body.distance_from_axis_point(z) - a - self.gap,
                    a, R + a + self.gap, xtol=1e-15)
        return (0.0, 0.0, float(zc))

    def centers(self, a: float) -> tuple[np.ndarray, np.ndarray]:
        """(cell centre, robot centre) in the box: the pair's extent along the line of
        centres, from the cell's far side to the robot's, is centred on the box."""
        rc = np.array(self.robot_center(a))
        axis = int(np.argmax(np.abs(rc)))
        far = -0.5 * self.cell_diameter if (self.cell == "sphere" or self.side == "rim") \
            else -float(Biconcave((0.0, 0.0, 0.0), self.cell_diameter).half_thickness(0.0))
        shift = np.zeros(3)
        shift[axis] = -0.5 * (far + rc[axis] + a)
        return shift, rc + shift

    def build(self, case) -> Geometry:
        s = 0.5 * self.size
        grid = self.grid(case)
        a = case.robots.radius
        c_c, c_r = self.centers(a)
        c_c, c_r = tuple(map(float, c_c)), tuple(map(float, c_r))
        R = 0.5 * self.cell_diameter
        shape = None if self.cell == "sphere" else Biconcave(c_c, self.cell_diameter)
        bodies = (Robot(0, c_r, a), Robot(1, c_c, R, value=1.0, shape=shape))
        h = max(grid.spacing)
        if a / h < MIN_VOXELS_PER_RADIUS * (1 - 1e-9):
            raise GeometryError("grid.spacing", f"{h:g} m resolves the robot radius {a:g} m "
                                f"with {a / h:.2f} voxels; use spacing <= "
                                f"{a / MIN_VOXELS_PER_RADIUS:g}")
        if max(np.abs(c_r)) + a > s - 2 * h or max(np.abs(c_c)) + R > s - 2 * h:
            raise GeometryError("geometry.size", f"{self.size:g} m does not hold the cell "
                                "and the robot with two voxels to spare")
        box_value = None
        if self.far_field == "exact":
            phi = images(c_c, R, 0.0, c_r, a, -1.0)  # c = 1 + phi
            box_value = lambda x, y, z: 1.0 + phi(x, y, z)  # noqa: E731
        elif self.far_field == "release":  # the source at 1, the robot at 0, 0 far away
            box_value = images(c_c, R, 1.0, c_r, a, 0.0)
        return Geometry(self, grid, Everything(), bodies, open_ends=False, dirichlet_box=True,
                        inlet_area=0.0, outlet_area=0.0, length=self.size,
                        hydraulic_diameter=self.size, wall_line=None, box_value=box_value)
