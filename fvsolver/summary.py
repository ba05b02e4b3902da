"""A run's results: :class:`Summary` (summary.json, fields.vti, figures) and its kinds for
the axisymmetric mode and the PETSc backend.  Built by :mod:`fvsolver.pipeline`.
"""

from __future__ import annotations

import copy
import logging
import resource
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from . import axisymmetric
from .case import Case
from .flow import FlowField
from .geometry import Geometry, build_geometry
from .oxygen import OxygenField
from .post import oxygen_summary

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
    backend: dict | None = None  # the PETSc backend's solver statistics and reduced totals

    def to_dict(self) -> dict:
        """The content of summary.json (built once: the profiles cost a wall search)."""
        return copy.deepcopy(self._dict)

    @cached_property
    def _dict(self) -> dict:
        g = self.geometry
        return {
            "case": self.case.to_dict(),
            "grid": {"shape": list(g.grid.shape), "spacing": list(g.grid.spacing),
                     "origin": list(g.grid.origin), "fluid_cells": self._fluid_cells(),
                     "cells": g.grid.n_cells},
            "robots": [{"index": r.index, "center": list(r.center), "radius": r.radius}
                       for r in g.robots],
            "flow": self._flow_dict(),
            "oxygen": self._oxygen_dict(),
            "timing": self.timing,
            "peak_memory": self.peak_memory,
        }

    def _fluid_cells(self) -> int:
        return self.geometry.fluid_cells

    def _flow_dict(self) -> dict | None:
        return self.flow.summary() if self.flow is not None else None

    def _oxygen_dict(self) -> dict | None:
        if self.oxygen is None:
            return None
        return oxygen_summary(self.geometry, self.flow, self.oxygen)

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
                written.append(plots.flow_figure(self, out_dir / "flow_slice.png"))
            if self.oxygen is not None and "concentration_slice" in figures:
                written.append(plots.concentration_figure(self,
                                                          out_dir / "concentration_slice.png"))
                if "wall_profile" in self.geometry.vessel.figures and self.flow is not None:
                    written.append(plots.wall_profile_figure(
                        [(f"strategy {self.case.population.strategy}", self.to_dict())],
                        out_dir / "wall_profile.png", title=profile_title(self.to_dict())))
        return written


@dataclass(frozen=True)
class PetscSummary(Summary):
    """The Summary of a PETSc-backend run on one rank (:mod:`fvsolver.petsc_backend`).

    ``flow`` holds the flow's totals (no fields), ``backend`` the solver statistics with
    the totals and profiles reduced over the ranks: summary.json is built from these, on
    every rank, without the whole grid.  ``gathered``, on rank 0 when the output asks for
    fields and they fit (:func:`~fvsolver.petsc_backend.reduced.gather_fits`), is the
    serial Summary of the gathered fields, which writes fields.vti, surface.stl and the
    figures.  ``write`` is collective: every rank writes its piece of ``fields.pvti``
    (``fields/piece_<rank>.vti``, its own x-layers: fluid, robot, concentration), then rank
    0 the rest and the index."""

    piece: tuple | None = None  # (grid, arrays) of this rank's layers
    gathered: Summary | None = None

    def _fluid_cells(self) -> int:
        return self.backend["fluid_cells"]

    def _flow_dict(self) -> dict | None:
        out = super()._flow_dict()
        if out is not None and not self.case.oxygen.enabled:  # else in oxygen.petsc.flow
            out["petsc"] = self.backend["flow"]
        return out

    def _oxygen_dict(self) -> dict | None:
        if not self.case.oxygen.enabled:
            return None
        from .oxygen import blood_model
        from .oxygen.field import robot_power
        from .petsc_backend.oxygen import _scheme
        from .post import oxygen_dict

        b, ox = self.backend, self.case.oxygen
        up = np.asarray(b["uptakes"], float)
        out = oxygen_dict(self.geometry, not ox.red_cells, up, robot_power(ox, up), {
            "inflow": b["inflow"], "inflow_diffusive": b["inflow_diffusive"],
            "outflow": b["outflow"], "total_uptake": float(up.sum() + b["sink"]),
            "volumetric_sink": b["sink"], "balance_relative_error": b["balance_relative_error"],
            "c_min": b["c_min"], "c_max": b["c_max"],
            "hematocrit": blood_model(self.geometry, ox)[0],
            "scheme": _scheme(self.geometry, self.case).name,
            "newton_residuals": list(b["history"]),
            "linear_iterations": list(b["linear_iterations"])}, b.get("profiles"))
        out["petsc"] = {k: v for k, v in b.items() if k not in ("profiles", "wall_layer")}
        if "wall_layer" in b:
            out["wall_layer"] = b["wall_layer"]
        return out

    def write(self, out_dir: str | Path, *, force: bool = False) -> list[Path]:
        from . import petsc_backend
        from .errors import CaseError
        from .io.outdir import OutputFolder

        vtk = self.case.output.vtk
        folder = error = None
        if petsc_backend.rank() == 0:  # (rank 0 alone checks and claims the folder)
            try:
                folder = OutputFolder(out_dir, force=force)
                folder.claim()
            except CaseError as e:
                error = e
        if petsc_backend.any_rank(error is not None):  # all ranks stop, none waits
            raise error or CaseError("--out", "rank 0 could not claim the output folder")
        failed = None
        if vtk:
            try:
                petsc_backend.write_piece(out_dir, self.piece)
            except OSError as e:
                failed = e
        if petsc_backend.any_rank(failed is not None):
            raise failed or OSError("another rank could not write its piece of fields.pvti")
        if petsc_backend.rank() != 0:
            return []
        keep = petsc_backend.piece_files(self.backend["ranks"]) if vtk else []
        return folder.publish(self.case.to_dict(), self.write_files, keep=keep)

    def field_files(self, out_dir: Path) -> list[Path]:
        from .io.vtk import write_pvti
        from .petsc_backend import piece_arrays, piece_files

        written = []
        if self.case.output.vtk:
            b, g = self.backend["slabs"], self.geometry.grid
            pieces = [(g.part((b[r], 0, 0), (b[r + 1], g.shape[1], g.shape[2])), f)
                      for r, f in enumerate(piece_files(len(b) - 1))]
            written.append(write_pvti(out_dir / "fields.pvti", g, pieces,
                                      piece_arrays(self.case)))
        if self.gathered is not None:
            written += self.gathered.field_files(out_dir)
        elif self.case.output.plots and self.flow is not None and self.case.oxygen.enabled \
                and "wall_profile" in self.geometry.vessel.figures:
            from .io import plots  # (drawn from summary.json's profiles alone)

            written.append(plots.wall_profile_figure(
                [(f"strategy {self.case.population.strategy}", self.to_dict())],
                out_dir / "wall_profile.png", title=profile_title(self.to_dict())))
        return written


class AxisymmetricSummary(Summary):
    """The Summary of an axisymmetric run (:mod:`fvsolver.axisymmetric`): the same
    summary.json keys (grid.mode = axisymmetric, the r-z grid) and files, with fields.vti
    sampled from the r-z solution onto the voxels of grid.spacing, the r-z field itself as
    fields_rz.vtr, the concentration on the mirrored r-z plane, and no flow figure (the flow
    is the exact Poiseuille profile)."""

    draws_flow = False

    @cached_property
    def _dict(self) -> dict:
        return axisymmetric.summary_dict(self.case, self.geometry, self.flow, self.oxygen,
                                         self.timing, self.peak_memory)

    def voxel_fields(self):
        return axisymmetric.voxel_fields(self.geometry, self.flow, self.oxygen,
                                         self.case.grid.spacing)

    def fields(self) -> dict[str, np.ndarray]:
        return self.voxel_fields()[1]

    def voxel_geometry(self) -> Geometry:
        return build_geometry(self.case)

    def extra_field_files(self, out_dir: Path) -> list[Path]:
        return [axisymmetric.write_fields(out_dir / "fields_rz.vtr", self.geometry, self.flow,
                                          self.oxygen)]

    def plane_slice(self) -> dict[str, np.ndarray]:
        return axisymmetric.plane_slice(self.geometry, self.flow, self.oxygen)


def profile_title(d: dict, name: str | None = None) -> str:
    """The wall-profile figure's title from a summary.json content: case (or study) name
    and the radial spacing (axisymmetric: that of the wall ring)."""
    if d["grid"].get("mode") == "axisymmetric":
        dr, dz = d["grid"]["spacing"][0], d["grid"]["spacing"][2]
        return (f"{name or d['case']['name']}: r-z, wall ring dr = {dr * 1e6:.3g} um, "
                f"dz = {dz * 1e6:.3g} um")
    return f"{name or d['case']['name']}: dx = {d['grid']['spacing'][0] * 1e6:.3g} um"
