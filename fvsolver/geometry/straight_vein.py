"""C2: the 2 mm straight vein with red cells and distributed robots (MODEL.md, "C2")."""

from __future__ import annotations

from dataclasses import dataclass

from ..params import param, positive
from .tube import StraightTube
from .vessel import BASIC_FIGURES, register


@register
@dataclass(frozen=True)
class StraightVein(StraightTube):
    kind = "straight_vein"
    case_defaults = {"robots.count": 0, "population.count": 1e12, "flow.mean_speed": 2.5e-3,
                     "grid.spacing": 0.1e-3, "oxygen.red_cells": True, "oxygen.inlet": 0.5e22}
    figures = BASIC_FIGURES | {"wall_profile"}
    diameter: float = param(2e-3, positive, "tube diameter [m]")
    length: float = param(40e-3, positive, "tube length along z [m]")
