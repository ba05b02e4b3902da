"""The registry of backends and modes: which code solves a case's stages.

A *mode* is how a case's domain is discretised (``grid.mode``): ``voxel`` (the 3-D voxel
grid) or ``axisymmetric`` (the rings of a straight tube).  A *backend* is the engine that runs
the solving stages (``solver.backend``): ``scipy`` (this process) or ``petsc`` (PETSc under
MPI).  A backend implements some of the modes; for each it names the class of its
:class:`Stages`, as ``"module:attribute"``, imported only when a case asks for it (so that
nothing imports petsc4py, or a backend's package at all, unless that backend runs).

:func:`fvsolver.pipeline.run_case` is one forward pass over whatever :func:`stages_for`
returns,

    check -> geometry -> flow -> oxygen -> post -> result,

with no branch on the backend or the mode.  Adding a backend is one package with a
:class:`Stages` class per mode and one :func:`register_backend` call; ``solver.backend``
accepts every registered name, and :func:`check_case` refuses a mode the backend does not
implement, or what its own ``check`` refuses, naming the key.

This module sits below the stages it names (it imports none of them): the case schema reads
it, the pipeline asks it for the stages.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

from .errors import CaseError


class Stages(Protocol):
    """The solving stages of one backend in one mode, for one run (a new instance per run:
    an instance may keep what one stage hands the next, such as a rank's slab of the flow).

    ``check_geometry(case)``
        build the domain only to refuse (GeometryError) what cannot be built, before a
        study solves anything (no cell counts, no log).
    ``geometry(case)``
        the discretised domain: a :class:`~fvsolver.geometry.Geometry` or the mode's own.
    ``flow(case, geometry, progress)``
        the flow field, or None (``flow.model = "none"``, or a closed vessel).
    ``shared(case, geometry, flow)``
        what a study's cases of one :func:`~fvsolver.pipeline.flow_key` may share beyond
        geometry and flow (the oxygen mesh), or None; and ``scaled(shared, factor)`` of it
        for another mean speed (Stokes flow is linear in it).
    ``oxygen(case, geometry, flow, shared, progress)``
        the oxygen field (``oxygen.enabled``), or None.
    ``post(case, geometry, flow, oxygen)``
        (oxygen with what is computed from the solved fields, {timing name: seconds}): the
        wall layer of veins.
    ``result(case, geometry, flow, oxygen, timing, peak_memory)``
        the run's result, a :class:`~fvsolver.summary.Summary`.
    """

    def check_geometry(self, case) -> None: ...

    def geometry(self, case): ...

    def flow(self, case, geometry, progress): ...

    def shared(self, case, geometry, flow): ...

    def scaled(self, shared, factor: float): ...

    def oxygen(self, case, geometry, flow, shared, progress): ...

    def post(self, case, geometry, flow, oxygen): ...

    def result(self, case, geometry, flow, oxygen, timing: dict, peak_memory: int): ...


@dataclass(frozen=True)
class Backend:
    """One registered backend: its name, the :class:`Stages` of each mode it implements
    (``"module:attribute"``, imported on first use, or the class itself), a one-line
    description, and an optional ``check(case)`` raising CaseError for cases it cannot
    solve."""

    name: str
    modes: dict[str, Any]
    help: str = ""
    check: Callable[[Any], None] | None = field(default=None, compare=False)

    def stages_class(self, mode: str):
        target = self.modes[mode]
        if not isinstance(target, str):  # a class given directly (a plug-in's, a test's)
            return target
        module, attr = target.split(":")
        return getattr(importlib.import_module(module), attr)


#: the registered backends by name, in the order they were registered
BACKENDS: dict[str, Backend] = {}

#: the modes of ``grid.mode``
MODES = ("voxel", "axisymmetric")


def register_backend(backend: Backend) -> Backend:
    """Register (or replace) ``backend`` under its name; returns it."""
    unknown = set(backend.modes) - set(MODES)
    if unknown:
        raise ValueError(f"backend {backend.name!r}: unknown modes {sorted(unknown)}")
    BACKENDS[backend.name] = backend
    return backend


def unregister_backend(name: str) -> None:
    """Remove a registered backend (tests register toy ones)."""
    BACKENDS.pop(name, None)


def check_backend_name(value) -> str | None:
    """The check of ``solver.backend``: a registered name (read when the case is checked, so
    a backend registered after import is accepted)."""
    return None if value in BACKENDS else f"must be one of {', '.join(BACKENDS)}"


def check_case(case) -> None:
    """Refuse (CaseError) a case its backend cannot solve: a mode it does not implement, or
    what the backend's own check refuses."""
    backend = BACKENDS[case.solver.backend]
    if case.grid.mode not in backend.modes:
        raise CaseError("grid.mode", f"the {backend.name!r} backend (solver.backend) solves "
                        f"{' and '.join(repr(m) for m in backend.modes)} grids, not "
                        f"{case.grid.mode!r}")
    if backend.check is not None:
        backend.check(case)


def stages_for(case, options=None) -> Stages:
    """A new :class:`Stages` instance of the case's backend and mode, with the run's
    ``options`` (:class:`fvsolver.pipeline.RunOptions`, or None)."""
    return BACKENDS[case.solver.backend].stages_class(case.grid.mode)(options)


def _check_petsc(case) -> None:
    if not case.oxygen.enabled and case.flow.model == "none":
        raise CaseError("oxygen.enabled", "the 'petsc' backend (solver.backend) solves cases "
                        "with a flow or an oxygen field so far")


register_backend(Backend(
    "scipy", {"voxel": "fvsolver.serial:VoxelStages",
              "axisymmetric": "fvsolver.serial:AxisymmetricStages"},
    "this process: sparse scipy linear algebra, multigrid, both cores for Stokes"))
register_backend(Backend(
    "petsc", {"voxel": "fvsolver.petsc_backend.stages:PetscStages"},
    "PETSc under MPI (mpiexec -n N fvsolver run ...): each rank solves its slab",
    check=_check_petsc))
