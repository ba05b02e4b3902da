"""The scipy backend: the solving stages in this process, in the voxel and the axisymmetric
mode (registered in :mod:`fvsolver.backends`).

    VoxelStages          the 3-D voxel grid: Stokes on the MAC grid (:mod:`fvsolver.flow`),
                         the oxygen balance on its control volumes (:mod:`fvsolver.oxygen`),
                         the veins' wall layer after it (:mod:`fvsolver.walllayer`)
    AxisymmetricStages   the rings of a straight tube (:mod:`fvsolver.axisymmetric`): exact
                         Poiseuille flow, the same oxygen balance on r-z control volumes
    AxisymmetricSummary  its result: summary.json with the r-z grid, fields.vti sampled
                         from the rings, fields_rz.vtr

A stage's linear solvers are attributes of its class (``saddle_solver`` for Stokes,
``oxygen_solver`` for the oxygen steps: None picks the multigrid-preconditioned Krylov
solver of :func:`fvsolver.oxygen.solve_oxygen`), so a backend that changes only the linear
algebra subclasses these stages and sets them.
"""

from __future__ import annotations

import logging
from dataclasses import replace
from functools import cached_property
from pathlib import Path

import numpy as np

from . import axisymmetric, walllayer
from .flow import solve_flow
from .geometry import Geometry, build_geometry
from .linalg import solve_saddle
from .oxygen import build_mesh, solve_oxygen
from .summary import Summary

log = logging.getLogger(__name__)


def _callback(progress, stage: str):
    return None if progress is None else (lambda it, res: progress(stage, it, res))


class VoxelStages:
    """The scipy backend's stages on the voxel grid (:class:`fvsolver.backends.Stages`)."""

    #: the Stokes saddle-point solve: :func:`fvsolver.linalg.solve_saddle`'s signature
    saddle_solver = staticmethod(solve_saddle)
    #: a factory () -> linear solver of the oxygen steps, or None (module docstring)
    oxygen_solver = None

    def __init__(self, options=None):
        self.options = options

    def check_geometry(self, case) -> None:
        build_geometry(case)  # (what a geometry can refuse, before any solve)

    def geometry(self, case) -> Geometry:
        geometry = build_geometry(case)
        log.info("geometry: %s, grid %s, %d fluid cells, %d robots", geometry.kind,
                 "x".join(map(str, geometry.grid.shape)), geometry.fluid_cells,
                 len(geometry.robots))
        return geometry

    def flow(self, case, geometry, progress=None):
        if case.flow.model == "none" or not geometry.open_ends:
            return None
        return solve_flow(geometry, case.flow, callback=_callback(progress, "stokes"),
                          saddle=type(self).saddle_solver)

    def shared(self, case, geometry, flow):
        """The oxygen mesh (control volumes, faces, projected fluxes): it depends on the
        geometry and the flow only, linearly on the flow."""
        return build_mesh(geometry, flow) if case.oxygen.enabled else None

    def scaled(self, mesh, factor: float):
        return None if mesh is None else mesh.scaled(factor)

    def oxygen(self, case, geometry, flow, mesh=None, progress=None):
        factory = type(self).oxygen_solver
        return solve_oxygen(geometry, flow, case, callback=_callback(progress, "oxygen"),
                            mesh=mesh, solver=None if factory is None else factory())

    def post(self, case, geometry, flow, oxygen):
        if oxygen is None or not walllayer.wanted(case, geometry, flow):
            return oxygen, {}
        layer = walllayer.solve_wall_layer(
            geometry, walllayer.plane_data(geometry, flow, oxygen.concentration), case)
        if layer is None:
            return oxygen, {}
        return replace(oxygen, wall_layer=layer), {"wall_layer": layer.seconds}

    def result(self, case, geometry, flow, oxygen, timing, peak_memory) -> Summary:
        return Summary(case, geometry, flow, oxygen, timing, peak_memory)


class AxisymmetricStages:
    """The scipy backend's stages on the rings of a straight tube."""

    def __init__(self, options=None):
        self.options = options

    def check_geometry(self, case) -> None:
        axisymmetric.build_rz(case)

    def geometry(self, case):
        geometry = axisymmetric.build_rz(case)
        log.info("geometry: %s (axisymmetric), %d x %d rings", geometry.kind,
                 *geometry.grid.shape)
        return geometry

    def flow(self, case, geometry, progress=None):
        return None if case.flow.model == "none" else axisymmetric.poiseuille_rz(geometry,
                                                                                 case.flow)

    def shared(self, case, geometry, flow):
        return None

    def scaled(self, shared, factor: float):
        return None

    def oxygen(self, case, geometry, flow, shared=None, progress=None):
        return axisymmetric.solve_oxygen_rz(geometry, flow, case,
                                            callback=_callback(progress, "oxygen"))

    def post(self, case, geometry, flow, oxygen):
        return oxygen, {}

    def result(self, case, geometry, flow, oxygen, timing, peak_memory):
        return AxisymmetricSummary(case, geometry, flow, oxygen, timing, peak_memory)


class AxisymmetricSummary(Summary):
    """The Summary of an axisymmetric run (:mod:`fvsolver.axisymmetric`): the same
    summary.json keys (grid.mode = axisymmetric, the r-z grid) and files, with fields.vti
    sampled from the r-z solution onto the voxels of grid.spacing, the r-z field itself as
    fields_rz.vtr, the concentration on the mirrored r-z plane, and no flow figure (the flow
    is the exact Poiseuille profile)."""

    draws_flow = False

    @cached_property
    def record(self):
        return axisymmetric.run_record(self.case, self.geometry, self.flow, self.oxygen,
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
