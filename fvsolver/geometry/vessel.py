"""Vessel kinds: the protocol every kind implements, and the registry of kinds by name.

A kind is a frozen dataclass whose fields are its ``[geometry]`` case keys, declared with
:func:`fvsolver.params.param` (defaults are the paper's values); the resolved case holds an
instance as ``case.geometry``.  The class answers everything the later stages would otherwise
ask of the kind's name:

    kind               the ``geometry.kind`` name it is registered under
    case_defaults      paper values of keys outside [geometry] for this kind (applied under
                       the keys a case sets)
    check(case)        refuse (CaseError) inputs this kind cannot take
    grid(case)         the voxel grid it will use, without voxelizing (resources are
                       estimated from it before anything is allocated)
    fluid_fraction     (case) -> the fluid share of that grid's box, sampled without
                       voxelizing, or None (kinds whose box is mostly fluid)
    build(case)        voxelize -> :class:`~fvsolver.geometry.domain.Geometry`, which carries
                       the boundary roles, hydraulic diameter, inlet sections and wall line
    straight_tube      a z-invariant circular tube (``radius``): exact Poiseuille flow exists
                       and the empty-vessel pressure drop follows from one cross-section
    grid_aligned_flow  the flow runs along a grid axis everywhere (the choice of convection
                       scheme depends on it, :data:`fvsolver.oxygen.problem.AUTO_TABLE`)
    figures            the per-run figures that apply (names of :mod:`fvsolver.io.plots`)
    study_figures      the study files a sweep of this kind writes beside sweep.csv
                       (:mod:`fvsolver.study_files`): "relative_power" (robots along a
                       vessel) or "gap_uptake" (the cell_robot kind)

Adding a kind is one module with one class decorated by :func:`register`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from ..errors import CaseError
from ..registries import VESSELS as _VESSELS

#: per-run figures: "flow_slice", "concentration_slice", "wall_profile"
BASIC_FIGURES = frozenset({"flow_slice", "concentration_slice"})


@dataclass(frozen=True)
class Vessel:
    """Base of the vessel kinds (see the module docstring)."""

    kind: ClassVar[str] = ""
    case_defaults: ClassVar[dict[str, Any]] = {}
    straight_tube: ClassVar[bool] = False
    grid_aligned_flow: ClassVar[bool] = True
    figures: ClassVar[frozenset] = BASIC_FIGURES
    study_figures: ClassVar[frozenset] = frozenset({"relative_power"})

    def check(self, case) -> None:
        """Raise CaseError for a case this kind cannot take (default: accept)."""

    def grid(self, case):
        """The voxel grid of :meth:`build` (default: build it; override when building is
        not cheap before the masks are asked for)."""
        return self.build(case).grid

    def build(self, case):
        raise NotImplementedError(f"{type(self).__name__}.build")

    def fluid_fraction(self, case) -> float | None:
        """The fraction of the grid's box that is fluid, estimated without voxelizing (for
        the memory estimate of :mod:`fvsolver.resources`), or None: unknown (the estimate
        then charges every box cell as fluid, which is right for boxes fitted to a tube)."""
        return None


VESSELS: dict[str, type[Vessel]] = _VESSELS  # the case schema reads it (fvsolver.registries)


def register(cls: type[Vessel]) -> type[Vessel]:
    """Class decorator: make ``cls`` the vessel of ``geometry.kind = cls.kind``."""
    if not cls.kind:
        raise ValueError(f"{cls.__name__} has no kind name")
    VESSELS[cls.kind] = cls
    return cls


def unregister(kind: str) -> None:
    VESSELS.pop(kind, None)


def vessel_class(kind: Any) -> type[Vessel]:
    """The registered class of ``kind``, or CaseError naming ``geometry.kind``."""
    if not isinstance(kind, str) or kind not in VESSELS:
        raise CaseError("geometry.kind", f"must be one of {', '.join(VESSELS)} (got {kind!r})")
    return VESSELS[kind]
