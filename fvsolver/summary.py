"""A run's results: :class:`Summary` (summary.json, fields.vti, figures).  Built by the
stages of a backend (:mod:`fvsolver.backends`); a mode or backend whose fields are not the
voxel grid's subclasses it (:class:`fvsolver.serial.AxisymmetricSummary`,
:class:`fvsolver.petsc_backend.stages.PetscSummary`).
"""

from __future__ import annotations

import copy
import logging
import resource
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from .case import Case
from .flow import FlowField
from .geometry import Geometry
from .oxygen import OxygenField
from .post import oxygen_totals
from .result import FlowTotals, GridInfo, OxygenTotals, RobotGeometry, RunResult

log = logging.getLogger(__name__)


def peak_memory_bytes() -> int:
    """Peak resident set of this process plus that of its largest finished child [bytes]
    (getrusage; ``fvsolver bench`` measures the process tree's proportional set size)."""
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return int((own + kids) * 1024)


@dataclass(frozen=True)
class Summary:
    """Everything one run computed; ``to_dict()`` is the content of summary.json."""

    case: Case
    geometry: Geometry
    flow: FlowField | None
    oxygen: OxygenField | None
    timing: dict
    peak_memory: int
    backend: dict | None = None  # a backend's own statistics and reduced totals

    def to_dict(self) -> dict:
        """The content of summary.json: :meth:`RunResult.to_dict` of :attr:`record`."""
        return copy.deepcopy(self._dict)

    @cached_property
    def record(self) -> RunResult:
        """The typed record of this run (built once: the profiles cost a wall search)."""
        g = self.geometry
        grid = GridInfo(tuple(g.grid.shape), tuple(g.grid.spacing), tuple(g.grid.origin),
                        self._fluid_cells(), g.grid.n_cells)
        robots = tuple(RobotGeometry(r.index, tuple(r.center), r.radius) for r in g.robots)
        return RunResult(self.case.to_dict(), grid, robots, self._flow_totals(),
                         self._oxygen_totals(), dict(self.timing), self.peak_memory)

    @cached_property
    def _dict(self) -> dict:
        return self.record.to_dict()

    def _fluid_cells(self) -> int:
        return self.geometry.fluid_cells

    def _flow_totals(self) -> FlowTotals | None:
        return self.flow.totals() if self.flow is not None else None

    def _oxygen_totals(self) -> OxygenTotals | None:
        if self.oxygen is None:
            return None
        return oxygen_totals(self.geometry, self.flow, self.oxygen)

    def fields(self) -> dict[str, np.ndarray]:
        """Cell arrays for fields.vti (docs/interface.md names).  Velocity, pressure,
        concentration and oxygen_flux are NaN in the cells that are not fluid (``fluid`` = 0),
        so a viewer shows them only where they mean something."""
        g = self.geometry
        fluid = g.fluid_mask()
        arrays = {"fluid": fluid.astype(np.uint8), "robot": g.robot_labels()}
        if self.flow is not None:
            arrays["velocity"] = np.where(fluid[..., None], self.flow.cell_velocity(), np.nan)
            arrays["pressure"] = np.where(fluid, self.flow.pressure, np.nan)
        if self.oxygen is not None:
            arrays["concentration"] = np.where(fluid, self.oxygen.concentration, np.nan)
            arrays["oxygen_flux"] = self.oxygen.flux_grid()
        return arrays

    def plane_slice(self) -> dict[str, np.ndarray]:
        """The plane through the axis nearest y = 0 (the robots at theta = 0 and 180 lie in
        it): cell-centre x and z, c and the in-plane O2 flux (z, x components) there, the
        fluid mask and the robots; what the concentration figures draw."""
        g, ox = self.geometry, self.oxygen
        j = g.grid.nearest(1)
        flux = ox.flux_grid()[:, j, :, :]
        x, y, z = g.grid.centers(0), g.grid.centers(1)[j], g.grid.centers(2)
        out = {"x": x, "z": z, "y": y,
               "c": ox.concentration[:, j, :], "flux_z": flux[..., 2],
               "flux_x": flux[..., 0], "fluid": g.fluid_mask()[:, j, :],
               # the spheres, drawn as discs
               "robot_centers": np.array([r.center for r in g.robots
                                          if r.shape is None]).reshape(-1, 3),
               "robot_radii": np.array([r.radius for r in g.robots if r.shape is None])}
        shaped = [r.shape for r in g.robots if r.shape is not None]
        if shaped:  # a red cell: its signed level on the plane, for its true outline
            X, Z = np.meshgrid(x, z, indexing="ij")
            out["solid_level"] = np.min([f(X, np.full_like(X, y), Z) for f in shaped], axis=0)
        return out

    def flow_plane(self) -> dict[str, np.ndarray]:
        """The flow on the plane through the axis nearest y = 0, for the flow figure: cell
        x and z, the speed and fluid mask there, the robots, and the mean pressure of each
        z-layer's fluid cells."""
        g, flow = self.geometry, self.flow
        grid = g.grid
        j = grid.nearest(1)
        fluid = g.fluid_mask()
        speed = np.linalg.norm(flow.cell_velocity()[:, j, :], axis=-1)
        cells = flow.pressure_cells & fluid
        counts = cells.sum(axis=(0, 1))
        mean_p = np.where(counts > 0, (flow.pressure * cells).sum(axis=(0, 1))
                          / np.maximum(counts, 1), np.nan)
        return {"x": grid.centers(0), "z": grid.centers(2), "y": grid.centers(1)[j],
                "speed": speed, "fluid": fluid[:, j, :], "mean_pressure": mean_p,
                "length": grid.upper[2] - grid.origin[2],
                "robot_centers": [r.center for r in g.robots],
                "robot_radii": [r.radius for r in g.robots]}

    def write(self, out_dir: str | Path, *, force: bool = False) -> list[Path]:
        """Write summary.json, fields.vti (output.vtk), surface.stl (output.stl) and figures
        (output.plots) into ``out_dir``, an output folder fvsolver owns
        (:mod:`fvsolver.io.outdir`; ``force``: write into a foreign folder too).  Returns the
        paths written, the manifest last."""
        from .io.outdir import OutputFolder

        return OutputFolder(out_dir, force=force).publish(self.case.to_dict(),
                                                          self.write_files)

    #: write flow_slice.png (the voxel flow); the axisymmetric mode's flow is exact
    draws_flow = True

    def voxel_fields(self):
        """(voxel grid, cell arrays) of fields.vti."""
        return self.geometry.grid, self.fields()

    def voxel_geometry(self) -> Geometry:
        """The voxel geometry whose fluid surface surface.stl holds."""
        return self.geometry

    def extra_field_files(self, out_dir: Path) -> list[Path]:
        """Field files beside fields.vti (none here)."""
        return []

    def write_files(self, out_dir: Path) -> list[Path]:
        """The files of :meth:`write`, into the existing folder ``out_dir``."""
        from .io.results import write_json

        out_dir = Path(out_dir)
        return [write_json(out_dir / "summary.json", self.to_dict())] + \
            self.field_files(out_dir)

    def field_files(self, out_dir: Path) -> list[Path]:
        """The files beside summary.json that ``output`` asks for: fields.vti, surface.stl,
        the figures."""
        written = []
        if self.case.output.vtk:
            from .io.vtk import write_vti

            written.append(write_vti(out_dir / "fields.vti", *self.voxel_fields()))
            written += self.extra_field_files(out_dir)
        if self.case.output.stl:
            from .geometry.surface import export_stl

            written.append(export_stl(self.voxel_geometry(), out_dir / "surface.stl"))
        if self.case.output.plots:
            from .io import plots

            figures = self.geometry.vessel.figures
            if self.flow is not None and "flow_slice" in figures and self.draws_flow:
                written.append(plots.flow_figure(self.flow_plane(), out_dir / "flow_slice.png",
                                                 self.case.name))
            if self.oxygen is not None and "concentration_slice" in figures:
                written.append(plots.concentration_figure(
                    self.plane_slice(), out_dir / "concentration_slice.png", self.case.name,
                    self.oxygen.relative))
                if "wall_profile" in self.geometry.vessel.figures and self.flow is not None:
                    written.append(plots.wall_profile_figure(
                        [(f"strategy {self.case.population.strategy}", self.to_dict())],
                        out_dir / "wall_profile.png", title=profile_title(self.to_dict())))
        return written


def profile_title(d: dict, name: str | None = None) -> str:
    """The wall-profile figure's title from a summary.json content: case (or study) name
    and the radial spacing (axisymmetric: that of the wall ring)."""
    if d["grid"].get("mode") == "axisymmetric":
        dr, dz = d["grid"]["spacing"][0], d["grid"]["spacing"][2]
        return (f"{name or d['case']['name']}: r-z, wall ring dr = {dr * 1e6:.3g} um, "
                f"dz = {dz * 1e6:.3g} um")
    return f"{name or d['case']['name']}: dx = {d['grid']['spacing'][0] * 1e6:.3g} um"
