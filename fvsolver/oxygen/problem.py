"""The oxygen problem of every solver path: the blood model, the convection scheme (with
``oxygen.scheme = "auto"`` resolved by one table) and the assembled balance.

The voxel mode (scipy and PETSc backends), the axisymmetric mode and the wall layer each
build their control volumes (an :class:`~.mesh.OxygenMesh`) and their distributed robot
sinks K V per control volume their own way; :func:`build_problem` makes the rest the same
for all of them:

    hematocrit h and carriage F(c)    :func:`blood_model` (Pries at the vessel's hydraulic
                                      diameter, or the case's number; plasma: F(c) = c)
    effective diffusivity             D_eff = (1 - h) D
    scheme                            :func:`resolve_scheme`
    balance R(c) = C q + L c + K c - b and its Jacobian    :func:`.assembly.assemble`

The automatic scheme, by where it is solved and what the problem is (:data:`AUTO_TABLE`;
docs/interface.md shows this table, and a test holds the two equal):
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .assembly import assemble
from .blood import Plasma, RedCells, pries_hematocrit
from .schemes import SCHEMES, Scheme

#: (where, problem, flow, scheme) rows: the automatic choice, measured (the reasons are in
#: :func:`resolve_scheme`'s notes and docs/veins.md).  "where" is the grid mode, or
#: "wall layer" (its strip always takes this scheme, whatever oxygen.scheme says).
AUTO_TABLE = (
    ("voxel", "plasma only", "any", "exponential"),
    ("voxel", "red cells", "along a grid axis (straight tubes)", "upwind"),
    ("voxel", "red cells", "oblique to the grid (Y-vein, STL lumens)", "tvd_vanalbada"),
    ("axisymmetric", "any", "any", "tvd_vanalbada"),
    ("wall layer", "any", "any", "tvd_vanalbada"),
)


def auto_table_markdown() -> str:
    """:data:`AUTO_TABLE` as the Markdown table of docs/interface.md."""
    rows = ["| solved on | problem | flow | `auto` scheme |", "|---|---|---|---|"]
    rows += [f"| {w} | {p} | {f} | `{s}` |" for w, p, f, s in AUTO_TABLE]
    return "\n".join(rows)


def resolve_scheme(name: str, where: str, red_cells: bool, grid_aligned_flow: bool) -> Scheme:
    """The scheme record of ``oxygen.scheme = name`` for a problem solved ``where`` (a grid
    mode or "wall layer"): the named one, or for "auto" the row of :data:`AUTO_TABLE` (the
    wall layer always takes its row).

    Why these, measured.  Linear (plasma-only) problems: ``exponential``, one linear
    solve.  On gallery.convection_diffusion_1d at Pe = 50 (cell Peclet 2 to 0.25) it
    converges at order
    2.2 (max error 1.1e-2 to 1.2e-4), tvd_vanleer at 1.5 with smaller errors (8e-4 to 3e-5)
    after ~7 deferred-correction solves, upwind at 1.2 (3e-2 to 2.6e-3).  In C1 (cell Peclet
    <= 0.13) exponential and tvd_vanleer uptakes agree within 0.1 %, so the single solve wins.
    Red cells (the exponential weights need a linear problem): where the flow runs along a
    grid axis (straight tubes) ``upwind``, whose Newton iteration converges quadratically
    (7 steps on C2, against 23 deferred-correction steps for tvd_vanleer, for a cup-mixed
    profile within 0.2 %).  Where the flow crosses the grid obliquely (Y-vein branches, STL
    lumens) upwind's cross-stream numerical diffusion (~U h / 4, some 50 times (1 - h) D at
    100 um) puts the Y-vein's outlet cup-mixed O2 28 % below that of the two TVD schemes,
    which agree within 2 %; ``tvd_vanalbada`` is taken there because its smooth limiter lets
    the deferred correction converge in all three consumption strategies (73-185 steps at
    100 um), where van Leer's stalled at 3e-4 for wall_avoid.
    The axisymmetric mode and the wall layer take ``tvd_vanalbada`` for every problem:
    second order along the flow, bounded (docs/veins.md)."""
    if name != "auto" and where != "wall layer":
        return SCHEMES[name]
    problem = "red cells" if red_cells else "plasma only"
    for w, p, f, scheme in AUTO_TABLE:
        if w == where and p in (problem, "any") and (
                f == "any" or f.startswith("along") == grid_aligned_flow):
            return SCHEMES[scheme]
    raise KeyError(f"no automatic scheme for {where!r}, {problem}")


def blood_model(geometry, ox):
    """(hematocrit, carriage model): the Pries hematocrit at the vessel's hydraulic
    diameter, or the case's number."""
    if not ox.red_cells:
        return 0.0, Plasma()
    if ox.hematocrit == "pries":
        h = pries_hematocrit(geometry.hydraulic_diameter, ox.hematocrit_systemic)
    else:
        h = float(ox.hematocrit)
    return h, RedCells(h, ox.c_max, ox.c_half, ox.hill_n)


@dataclass(frozen=True)
class OxygenProblem:
    """What :func:`build_problem` returns: the assembled balance ``system``
    (:class:`~.assembly.OxygenSystem`), the carriage model ``blood``, the hematocrit and
    the effective diffusivity."""

    system: object
    blood: object
    hematocrit: float
    D_eff: float

    @property
    def scheme(self) -> Scheme:
        return self.system.scheme


def build_problem(mesh, geometry, ox, sinks: np.ndarray | None, where: str, *,
                  open_ends: bool = True, open_cells=None) -> OxygenProblem:
    """The oxygen problem of the module docstring on ``mesh`` of ``geometry`` with the
    case's ``[oxygen]`` settings ``ox``; ``sinks``: k V per control volume (None: none);
    ``where``: the grid mode or "wall layer"; ``open_ends`` and ``open_cells`` as
    :func:`.assembly.assemble` takes them."""
    h, blood = blood_model(geometry, ox)
    D_eff = (1 - h) * ox.diffusivity
    scheme = resolve_scheme(ox.scheme, where, ox.red_cells,
                            getattr(geometry.vessel, "grid_aligned_flow", True))
    K = np.zeros(mesh.n) if sinks is None else sinks
    system = assemble(mesh, scheme, D_eff, blood, ox.inlet, K, open_ends, open_cells)
    return OxygenProblem(system, blood, h, D_eff)


__doc__ += "\n" + "\n".join("    " + row for row in auto_table_markdown().splitlines()) + "\n"
