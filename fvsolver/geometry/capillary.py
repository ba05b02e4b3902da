"""C1: the 8 um capillary with anchored robots (MODEL.md, "C1")."""

from __future__ import annotations

from dataclasses import dataclass

from ..params import param, positive
from .tube import StraightTube
from .vessel import register


@register
@dataclass(frozen=True)
class Capillary(StraightTube):
    kind = "capillary"
    case_defaults = {"robots.count": 5, "flow.mean_speed": 1e-3, "grid.spacing": 0.25e-6,
                     "oxygen.inlet": 1.0}
    diameter: float = param(8e-6, positive, "tube diameter [m]")
    length: float = param(34e-6, positive, "tube length along z [m]")
