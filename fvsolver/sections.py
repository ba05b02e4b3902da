"""The sections of a case file: one frozen dataclass per table, each key declared with
:func:`~fvsolver.params.param` (default = the paper's value, check, meaning).

:mod:`fvsolver.case` assembles them, with the vessel kind's ``[geometry]`` keys, into a
:class:`~fvsolver.case.Case`.  ``[sweep]`` and ``[optimize]`` are not sections of the
resolved case a point is solved with: they say which cases to solve.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .backends import check_backend_name
from .errors import CaseError
from .params import fraction, nonnegative, number_list, one_of, param, positive
from .registries import SCHEMES, names_doc, registered

LAYOUTS = ("uniform", "quadratic", "gaps", "explicit")
STRATEGIES = ("full", "wall_avoid", "fraction")
FLOW_MODELS = ("stokes", "poiseuille", "none")
FLOW_BCS = ("profile", "pressure")
GRID_MODES = ("voxel", "axisymmetric")


def _grading(v):
    return None if 1 <= v <= 2 else "must be in [1, 2]"


def _spacing(key, value):
    v = number_list(key, value)
    if len(v) == 1:
        v = v * 3
    if len(v) != 3:
        raise CaseError(key, f"must be one number or [dx, dy, dz] (got {len(v)} entries)")
    if min(v) <= 0:
        raise CaseError(key, "must be > 0")
    return v


def _centers(key, value):
    if not isinstance(value, (list, tuple)):
        raise CaseError(key, "must be a list of [x, y, z]")
    return tuple(number_list(key, c, 3) for c in value)


def _gaps(key, value):
    v = number_list(key, value)
    if min(v, default=1.0) <= 0:
        raise CaseError(key, f"every gap must be > 0 (got {list(v)})")
    return v


def _values(key, value):
    v = number_list(key, value) if value != [] and value != () else ()
    if min(v, default=0.0) < 0:
        raise CaseError(key, f"every surface value must be >= 0 (got {list(v)})")
    return v


def _hematocrit(key, v):
    if isinstance(v, str):
        if v != "pries":
            raise CaseError(key, f'must be "pries" or a number in [0, 1) (got {v!r})')
        return v
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v < 1:
        raise CaseError(key, f'must be "pries" or a number in [0, 1) (got {v!r})')
    return float(v)


def _open_unit(v):
    return None if 0 < v < 1 else "must be in (0, 1)"


@dataclass(frozen=True)
class RobotsConfig:
    count: int = param(5, nonnegative, "number of resolved (absorbing) robots")
    radius: float = param(1e-6, positive, "robot radius a [m]")
    layout: str = param("uniform", one_of(LAYOUTS), "axial placement rule")
    spacing: float = param(5.5e-6, positive, "uniform: centre-to-centre distance along z [m]")
    first_gap: float = param(2.5e-6, positive, "quadratic: first centre gap [m]")
    theta_deg: float = param(0.0, None, "azimuth step between successive robots [deg]")
    standoff: float = param(0.0, nonnegative, "gap between robot surface and wall [m]")
    gaps: tuple = param((), None, "gaps: the count - 1 axial centre-to-centre gaps [m]",
                        parse=_gaps)
    centers: tuple = param((), None, "explicit: robot centres [[x, y, z], ...] [m]",
                           parse=_centers)
    patches: int = param(0, nonnegative, "absorbing patches per robot (pumps), the rest of "
                         "its surface reflecting; 0: all of it absorbs")
    patch_fraction: float = param(0.05, _open_unit, "patches: the share of the surface they "
                                  "cover (spherical caps at Fibonacci-sphere points)")
    values: tuple = param((), None, "surface concentration of each resolved robot relative "
                          "to oxygen.inlet (empty: every robot absorbs, 0; > 0: a source "
                          "that holds its surface there and releases oxygen)", parse=_values)


@dataclass(frozen=True)
class PopulationConfig:
    count: float = param(0.0, nonnegative, "distributed robots in the body")
    blood_volume: float = param(5.4e-3, positive, "V_blood [m^3]")
    strategy: str = param("full", one_of(STRATEGIES), "consumption rule q(x)")
    wall_distance: float = param(0.3e-3, nonnegative, "wall_avoid: no uptake within w [m]")
    fraction: float = param(0.5, fraction, "fraction: constant q")


@dataclass(frozen=True)
class FlowConfig:
    model: str = param("stokes", one_of(FLOW_MODELS),
                       "stokes, poiseuille (exact, straight tubes) or none")
    mean_speed: float = param(1e-3, positive, "mean speed over the inlet (outlet: y_vein) [m/s]")
    viscosity: float = param(1.2e-3, positive, "mu [Pa s]")
    inlet: str = param("profile", one_of(FLOW_BCS), "inlet condition")
    outlet: str = param("pressure", one_of(FLOW_BCS), "outlet condition")
    rtol: float = param(1e-9, positive, "relative residual tolerance of the Stokes solve")
    maxiter: int = param(2000, positive, "Stokes GMRES iteration limit")
    workers: int = param(2, positive, "processes applying the AMG blocks (2 = both cores)")


@dataclass(frozen=True)
class OxygenConfig:
    enabled: bool = param(True, None, "solve the oxygen field")
    diffusivity: float = param(2e-9, positive, "D [m^2/s]")
    inlet: float = param(1.0, positive, "inlet concentration (relative or molecules/m^3)")
    inlet_from: str = param("", None, "a loop run's summary.json: the inlet becomes its "
                            "plasma c where the loop's vein starts, for population.count "
                            "robots (replaces inlet; needs red_cells)")
    red_cells: bool = param(False, None, "red-cell equilibrium model")
    hematocrit: Any = param("pries", None, '"pries" or a number in [0, 1)', parse=_hematocrit)
    scheme: str = param("auto", registered(SCHEMES, "auto"),
                        names_doc("convection scheme: ", SCHEMES, "; auto: by the grid mode, "
                                  "the red cells and the flow's direction (docs/interface.md)"))
    c_max: float = param(1e25, nonnegative, "O2 in a saturated red cell [molecules/m^3]")
    c_half: float = param(2.1875e22, positive, "P50 / H [molecules/m^3]")
    hill_n: float = param(2.7, positive, "Hill exponent n")
    hematocrit_systemic: float = param(0.45, fraction, "h_full")
    energy_per_glucose: float = param(4e-18, positive, "e [J]")
    efficiency: float = param(0.5, fraction, "fuel-cell efficiency f")
    dispersion: float = param(0.0, nonnegative, "k of the shear-induced dispersion of bound O2, "
                              "D_b = k shear_rate a_rbc^2 (0: off; axisymmetric, red cells)")
    rbc_radius: float = param(4e-6, positive, "a_rbc of the dispersion term [m]")
    bound_diffusivity: float = param(0.0, nonnegative, "a model variant: bound O2 diffusing "
                                     "with this D [m^2/s] (0: off, the paper's model; D: an "
                                     "unbuffered bound; axisymmetric, red cells)")
    rtol: float = param(1e-10, positive, "Newton / linear tolerance ||R|| <= rtol ||b||")
    max_newton: int = param(400, positive, "Newton (or deferred-correction) step limit")


@dataclass(frozen=True)
class GridConfig:
    spacing: tuple = param((0.25e-6,) * 3, None, "voxel edge [m], one number or [dx, dy, dz]"
                           "; axisymmetric: dz and the coarsest radial width dx",
                           parse=_spacing)
    mode: str = param("voxel", one_of(GRID_MODES), "voxel (3-D) or axisymmetric (r-z: "
                      "straight tubes without resolved robots)")
    wall_spacing: float = param(2e-6, positive, "axisymmetric: radial width of the wall cell [m]")
    grading: float = param(1.1, _grading, "axisymmetric: growth of radial widths inward")


WALL_LAYER_DEPTH = 3e-4  # wall_layer.depth = 0 (auto): at least this [m]


@dataclass(frozen=True)
class WallLayerConfig:
    """[wall_layer]: the wall profile of voxel vein runs resolved on a fine strip along the
    wall line, with the 3-D solution as its outer value (:mod:`fvsolver.walllayer`)."""

    enabled: bool = param(True, None, "solve the wall layer of voxel runs of vessels with a "
                          "wall profile and no resolved robots (profiles.wall_layer)")
    depth: float = param(0.0, nonnegative, "the strip's extent from the wall [m], where the "
                         "3-D solution is its outer value; 0: auto, max(0.3 mm, 2 voxel "
                         "edges)")
    wall_spacing: float = param(1e-6, positive, "the strip's wall cell width [m]")
    grading: float = param(1.05, _grading, "growth of the strip's cell widths away from the "
                           "wall")
    spacing: float = param(2.5e-5, positive, "the strip's cell length along the wall [m]")


PETSC_PCS = ("auto", "gamg", "hypre")


@dataclass(frozen=True)
class SolverConfig:
    """Which linear-algebra engine solves the case (:mod:`fvsolver.petsc_backend`)."""

    backend: str = param("scipy", check_backend_name, "scipy (this process), or petsc (PETSc "
                         "under MPI: mpiexec -n N fvsolver run ...), or another registered "
                         "in fvsolver.backends; not part of the case hash")
    pc: str = param("auto", one_of(PETSC_PCS), "petsc: the AMG preconditioner, PETSc's GAMG "
                    "or hypre BoomerAMG; auto: GAMG for the symmetric problems, BoomerAMG "
                    "for the oxygen with flow")
    maxiter: int = param(2000, positive, "petsc: Krylov iteration limit")


@dataclass(frozen=True)
class OutputConfig:
    vtk: bool = param(True, None, "write fields.vti")
    plots: bool = param(True, None, "write PNG figures")
    stl: bool = param(False, None, "write the fluid-domain surface as surface.stl")


OBJECTIVES = ("min_power", "mean_power", "mix")
OPTIMIZERS = ("differential_evolution",)


def _variables(key, value):
    """{dotted key: [low, high]} -> ((key, low, high), ...), in the table's order."""
    if not isinstance(value, dict) or not value:
        raise CaseError(key, "must be a table of dotted keys -> [low, high]")
    out = []
    for k, b in value.items():
        lo, hi = number_list(f"{key}.{k}", b, 2)
        if not lo < hi:
            raise CaseError(f"{key}.{k}", f"needs low < high (got [{lo:g}, {hi:g}])")
        out.append((k, lo, hi))
    return tuple(out)


@dataclass(frozen=True)
class OptimizeConfig:
    """``fvsolver optimize`` (:mod:`fvsolver.optimize`): what is maximised, over what, how."""

    objective: str = param("min_power", one_of(OBJECTIVES), "maximised: min_power (the worst "
                           "robot's), mean_power, or mix = weight min + (1 - weight) mean")
    weight: float = param(0.5, fraction, "mix: the weight of the worst robot's power")
    method: str = param("differential_evolution", one_of(OPTIMIZERS),
                        "scipy.optimize global method")
    popsize: int = param(2, positive, "population = popsize x number of variables")
    generations: int = param(4, nonnegative, "generations after the initial population")
    seed: int = param(1, nonnegative, "random seed: a rerun asks for the same candidates")
    polish: int = param(12, nonnegative, "evaluations of the Nelder-Mead polish (0: none)")
    variables: tuple = param((), None, "{dotted key = [low, high]}; robots.gaps bounds each "
                             "axial gap, their total fixed", parse=_variables)


SECTIONS = {
    "robots": RobotsConfig,
    "population": PopulationConfig,
    "flow": FlowConfig,
    "oxygen": OxygenConfig,
    "grid": GridConfig,
    "output": OutputConfig,
}
