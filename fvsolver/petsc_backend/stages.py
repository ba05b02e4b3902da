"""The PETSc backend's stages (:class:`fvsolver.backends.Stages`) in the voxel mode, and
the result of a PETSc run on one rank (:class:`PetscSummary`).

Every rank voxelizes only its slab (:meth:`~fvsolver.geometry.Geometry.slab`); the flow
stage returns a :class:`PetscFlow`, the flow's totals reduced over the ranks with this
rank's slab of the solution, which the oxygen stage reads.  Rank 0 gathers the fields for
the files that draw them where they fit (:func:`~.reduced.gather_fits`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..geometry import build_geometry
from ..resources import gb
from ..summary import Summary, profile_title
from .comm import any_rank, rank
from .oxygen import (
    oxygen_field,
    piece_arrays,
    piece_files,
    scheme_of,
    solve_oxygen_petsc,
    write_piece,
)
from .reduced import gather_fits
from .stokes import SlabFlow, solve_flow_petsc

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PetscFlow:
    """The flow stage's result on one rank: ``totals`` (a FlowField without fields, the
    same on every rank), ``slab`` (this rank's :class:`~.stokes.SlabFlow`), the solver's
    ``stats`` and, on rank 0 when gathered, the whole FlowField ``full``."""

    totals: object
    slab: SlabFlow
    stats: dict
    full: object | None = None

    @property
    def mean_speed(self) -> float:
        return self.totals.mean_speed

    def scaled_to(self, mean_speed: float) -> "PetscFlow":
        """This flow at another mean speed (Stokes flow is linear in it: velocities and
        pressures scale by U' / U, as :meth:`fvsolver.flow.FlowField.scaled_to`)."""
        if mean_speed == self.mean_speed:
            return self
        k = mean_speed / self.mean_speed
        piece = self.slab.piece
        if piece is not None:
            g, arrays = piece
            piece = (g, {**arrays, "velocity": k * arrays["velocity"],
                         "pressure": k * arrays["pressure"]})
        slab = replace(self.slab, velocity_faces=tuple(k * u for u in self.slab.velocity_faces),
                       piece=piece)
        return replace(self, totals=self.totals.scaled_to(mean_speed), slab=slab,
                       full=None if self.full is None else self.full.scaled_to(mean_speed))


class PetscStages:
    """The PETSc backend's stages in the voxel mode (module docstring)."""

    def __init__(self, options=None):
        self.max_memory = getattr(options, "max_memory", None)
        self._gather = None

    def gathers(self, case, geometry) -> bool:
        """Whether rank 0 gathers the fields of this run: when the output draws them
        (fields.vti, surface.stl, figures) and they fit; said once when they do not."""
        if self._gather is None:
            self._gather = _gathers(case, geometry, self.max_memory)
        return self._gather

    def check_geometry(self, case) -> None:
        build_geometry(case)

    def geometry(self, case):
        return build_geometry(case)

    def flow(self, case, geometry, progress=None) -> PetscFlow | None:
        if case.flow.model == "none":
            return None
        return PetscFlow(*solve_flow_petsc(geometry, case, self.gathers(case, geometry)))

    def shared(self, case, geometry, flow):
        return None

    def scaled(self, shared, factor: float):
        return None

    def oxygen(self, case, geometry, flow, shared=None, progress=None):
        """(c gathered on rank 0 or None, stats, this rank's piece, the wall layer or None):
        :func:`~.oxygen.solve_oxygen_petsc`."""
        return solve_oxygen_petsc(geometry, case, None if flow is None else flow.slab,
                                  self.gathers(case, geometry))

    def post(self, case, geometry, flow, oxygen):
        if oxygen is None or oxygen[3] is None:  # the wall layer is solved with the oxygen
            return oxygen, {}
        return oxygen, {"wall_layer": oxygen[3].seconds}  # (inside the oxygen stage's time)

    def result(self, case, geometry, flow, oxygen, timing, peak_memory) -> "PetscSummary":
        flow_stats = None if flow is None else flow.stats
        full = None if flow is None else flow.full
        gathered = None
        if oxygen is None:  # flow only: the Stokes totals of the ranks
            stats = {"flow": flow_stats, "fluid_cells": flow_stats["fluid_cells"],
                     "ranks": flow_stats["ranks"], "slabs": flow_stats["slabs"]}
            piece = flow.slab.piece
            if full is not None:  # rank 0, gathered for the files that draw the fields
                gathered = Summary(case, geometry, full, None, {}, 0)
        else:
            c, stats, piece, layer = oxygen
            if flow_stats is not None:
                stats["flow"] = flow_stats
            if layer is not None:  # the wall layer, solved on every rank from their plane
                stats["profiles"]["wall_layer"] = layer.profile()
                stats["wall_layer"] = layer.stats()
            if c is not None:  # rank 0, gathered for the files that draw the fields
                field = oxygen_field(geometry, case, full, c, stats)
                gathered = Summary(case, geometry, full, replace(field, wall_layer=layer),
                                   {}, 0)
        return PetscSummary(case, geometry, None if flow is None else flow.totals, None,
                            timing, peak_memory, stats, piece, gathered)


def _gathers(case, geometry, max_memory: int | None) -> bool:
    if not (case.output.vtk or case.output.stl or case.output.plots):
        return False
    fits, need = gather_fits(case, geometry.grid, max_memory)
    if not fits and rank() == 0:
        log.warning("output: fields.vti, surface.stl and the slice figures need the whole grid "
                    "on rank 0 (an estimated %s, more than its share of this machine): "
                    "written are summary.json%s and the figures drawn from it", gb(need),
                    ", the pieces of fields.pvti" if case.output.vtk else "")
    return fits


@dataclass(frozen=True)
class PetscSummary(Summary):
    """The Summary of a PETSc-backend run on one rank.

    ``flow`` holds the flow's totals (no fields), ``backend`` the solver statistics with
    the totals and profiles reduced over the ranks: summary.json is built from these, on
    every rank, without the whole grid.  ``gathered``, on rank 0 when the output asks for
    fields and they fit (:func:`~.reduced.gather_fits`), is the serial Summary of the
    gathered fields, which writes fields.vti, surface.stl and the figures.  ``write`` is
    collective: every rank writes its piece of ``fields.pvti`` (``fields/piece_<rank>.vti``,
    its own x-layers: fluid, robot, concentration), then rank 0 the rest and the index."""

    piece: tuple | None = None  # (grid, arrays) of this rank's layers
    gathered: Summary | None = None

    def _fluid_cells(self) -> int:
        return self.backend["fluid_cells"]

    def _flow_totals(self):
        if self.flow is None:
            return None
        flow_only = not self.case.oxygen.enabled  # else in oxygen.petsc.flow
        return self.flow.totals(self.backend["flow"] if flow_only else None)

    def _oxygen_totals(self):
        if not self.case.oxygen.enabled:
            return None
        from ..oxygen import blood_model
        from ..oxygen.field import robot_power
        from ..result import OxygenTotals, Profile, robot_results

        b, ox = self.backend, self.case.oxygen
        up = np.asarray(b["uptakes"], float)
        profiles = b.get("profiles")
        if profiles is not None:  # the reduced ones as dicts, the wall layer's as a Profile
            profiles = {k: p if isinstance(p, Profile) else Profile(tuple(p["s"]), tuple(p["c"]))
                        for k, p in profiles.items()}
        layer = b.get("wall_layer")
        return OxygenTotals(
            not ox.red_cells, robot_results(self.geometry.robots, up, robot_power(ox, up)),
            b["inflow"], b["inflow_diffusive"], b["outflow"], float(up.sum() + b["sink"]),
            b["sink"], b["balance_relative_error"], b["c_min"], b["c_max"],
            blood_model(self.geometry, ox)[0], scheme_of(self.geometry, self.case).name,
            tuple(b["history"]), tuple(b["linear_iterations"]), profiles,
            layer,
            {k: v for k, v in b.items() if k not in ("profiles", "wall_layer")})

    def write(self, out_dir: str | Path, *, force: bool = False) -> list[Path]:
        from ..errors import CaseError
        from ..io.outdir import OutputFolder

        vtk = self.case.output.vtk
        folder = error = None
        if rank() == 0:  # (rank 0 alone checks and claims the folder)
            try:
                folder = OutputFolder(out_dir, force=force)
                folder.claim()
            except CaseError as e:
                error = e
        if any_rank(error is not None):  # all ranks stop, none waits
            raise error or CaseError("--out", "rank 0 could not claim the output folder")
        failed = None
        if vtk:
            try:
                write_piece(out_dir, self.piece)
            except OSError as e:
                failed = e
        if any_rank(failed is not None):
            raise failed or OSError("another rank could not write its piece of fields.pvti")
        if rank() != 0:
            return []
        keep = piece_files(self.backend["ranks"]) if vtk else []
        return folder.publish(self.case.to_dict(), self.write_files, keep=keep)

    def field_files(self, out_dir: Path) -> list[Path]:
        from ..io.vtk import write_pvti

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
            from ..io import plots  # (drawn from summary.json's profiles alone)

            written.append(plots.wall_profile_figure(
                [(f"strategy {self.case.population.strategy}", self.to_dict())],
                out_dir / "wall_profile.png", title=profile_title(self.to_dict())))
        return written
