"""Case files: TOML -> frozen dataclasses.

A case is a TOML file with the sections of ``INTERFACE.md``.  Loading goes

    raw TOML  ->  merge ``include``d geometry files (the case wins)
              ->  apply ``--set`` overrides (dotted keys, TOML literal values)
              ->  fill the defaults of the geometry kind (paper values, see ``KIND_DEFAULTS``)
              ->  check every key and value  ->  :class:`Case`

Unknown keys and bad values raise :class:`~fvsolver.errors.CaseError` naming the dotted key.
Every parameter's default is the paper's value (MODEL.md, table "parameters").
"""

from __future__ import annotations

import copy
import itertools
import math
import tomllib
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from .errors import CaseError

GEOMETRY_KINDS = ("capillary", "straight_vein", "y_vein", "sphere_in_box", "stl")
LAYOUTS = ("uniform", "quadratic", "explicit")
STRATEGIES = ("full", "wall_avoid", "fraction")
FLOW_MODELS = ("stokes", "poiseuille", "none")
FLOW_BCS = ("profile", "pressure")
SCHEMES = ("auto", "upwind", "exponential", "tvd_vanleer", "tvd_vanalbada")


def _positive(v):
    return None if v > 0 else "must be > 0"


def _nonnegative(v):
    return None if v >= 0 else "must be >= 0"


def _fraction(v):
    return None if 0 <= v <= 1 else "must be in [0, 1]"


def _one_of(options):
    def check(v):
        return None if v in options else f"must be one of {', '.join(options)}"

    return check


def _spec(default, check=None, doc=""):
    return field(default=default, metadata={"check": check, "doc": doc})


@dataclass(frozen=True)
class GeometryConfig:
    kind: str = _spec("capillary", _one_of(GEOMETRY_KINDS), "vessel kind")
    diameter: float = _spec(8e-6, _positive, "tube diameter [m] (capillary, straight_vein)")
    length: float = _spec(34e-6, _positive, "tube length along z [m]")
    size: float = _spec(16e-6, _positive, "sphere_in_box: cube edge [m]")
    branch_diameter: float = _spec(2e-3, _positive, "y_vein branch diameter [m]")
    main_diameter: float = _spec(2.5e-3, _positive, "y_vein main-vessel diameter [m]")
    branch_length: float = _spec(8e-3, _positive, "y_vein branch length along its axis [m]")
    main_length: float = _spec(8e-3, _positive, "y_vein main-vessel length [m]")
    branch_angles_deg: tuple = _spec((30.0, 45.0), None, "y_vein branch angles to the main axis")
    path: str = _spec("", None, "stl: closed STL surface of the lumen (inlet at min z)")


@dataclass(frozen=True)
class RobotsConfig:
    count: int = _spec(5, _nonnegative, "number of resolved (absorbing) robots")
    radius: float = _spec(1e-6, _positive, "robot radius a [m]")
    layout: str = _spec("uniform", _one_of(LAYOUTS), "axial placement rule")
    spacing: float = _spec(5.5e-6, _positive, "uniform: centre-to-centre distance along z [m]")
    first_gap: float = _spec(2.5e-6, _positive, "quadratic: first centre gap [m]")
    theta_deg: float = _spec(0.0, None, "azimuth step between successive robots [deg]")
    standoff: float = _spec(0.0, _nonnegative, "gap between robot surface and wall [m]")
    centers: tuple = _spec((), None, "explicit: robot centres [[x, y, z], ...] [m]")


@dataclass(frozen=True)
class PopulationConfig:
    count: float = _spec(0.0, _nonnegative, "distributed robots in the body")
    blood_volume: float = _spec(5.4e-3, _positive, "V_blood [m^3]")
    strategy: str = _spec("full", _one_of(STRATEGIES), "consumption rule q(x)")
    wall_distance: float = _spec(0.3e-3, _nonnegative, "wall_avoid: no uptake within w [m]")
    fraction: float = _spec(0.5, _fraction, "fraction: constant q")


@dataclass(frozen=True)
class FlowConfig:
    model: str = _spec("stokes", _one_of(FLOW_MODELS), "stokes | poiseuille | none")
    mean_speed: float = _spec(1e-3, _positive, "mean speed over the inlet (outlet: y_vein) [m/s]")
    viscosity: float = _spec(1.2e-3, _positive, "mu [Pa s]")
    inlet: str = _spec("profile", _one_of(FLOW_BCS), "inlet condition")
    outlet: str = _spec("pressure", _one_of(FLOW_BCS), "outlet condition")
    rtol: float = _spec(1e-9, _positive, "relative residual tolerance of the Stokes solve")
    maxiter: int = _spec(2000, _positive, "MINRES iteration limit")
    workers: int = _spec(2, _positive, "processes applying the AMG blocks (2 = both cores)")


@dataclass(frozen=True)
class OxygenConfig:
    enabled: bool = _spec(True, None, "solve the oxygen field")
    diffusivity: float = _spec(2e-9, _positive, "D [m^2/s]")
    inlet: float = _spec(1.0, _positive, "inlet concentration (relative or molecules/m^3)")
    red_cells: bool = _spec(False, None, "red-cell equilibrium model")
    hematocrit: Any = _spec("pries", None, '"pries" or a number in [0, 1)')
    scheme: str = _spec("auto", _one_of(SCHEMES), "convection scheme; auto: see "
                        "fvsolver.oxygen.auto_scheme")
    c_max: float = _spec(1e25, _nonnegative, "O2 in a saturated red cell [molecules/m^3]")
    c_half: float = _spec(2.1875e22, _positive, "P50 / H [molecules/m^3]")
    hill_n: float = _spec(2.7, _positive, "Hill exponent n")
    hematocrit_systemic: float = _spec(0.45, _fraction, "h_full")
    energy_per_glucose: float = _spec(4e-18, _positive, "e [J]")
    efficiency: float = _spec(0.5, _fraction, "fuel-cell efficiency f")
    rtol: float = _spec(1e-10, _positive, "Newton / linear tolerance ||R|| <= rtol ||b||")
    max_newton: int = _spec(400, _positive, "Newton (or deferred-correction) step limit")


@dataclass(frozen=True)
class GridConfig:
    spacing: tuple = _spec((0.25e-6,) * 3, None, "voxel edge [m], one number or [dx, dy, dz]")


@dataclass(frozen=True)
class OutputConfig:
    vtk: bool = _spec(True, None, "write fields.vti")
    plots: bool = _spec(True, None, "write PNG figures")
    stl: bool = _spec(False, None, "write the fluid-domain surface as surface.stl")


SECTIONS = {
    "geometry": GeometryConfig,
    "robots": RobotsConfig,
    "population": PopulationConfig,
    "flow": FlowConfig,
    "oxygen": OxygenConfig,
    "grid": GridConfig,
    "output": OutputConfig,
}


@dataclass(frozen=True)
class Case:
    """A fully resolved case: every parameter set, checked and typed."""

    name: str = "case"
    geometry: GeometryConfig = GeometryConfig()
    robots: RobotsConfig = RobotsConfig()
    population: PopulationConfig = PopulationConfig()
    flow: FlowConfig = FlowConfig()
    oxygen: OxygenConfig = OxygenConfig()
    grid: GridConfig = GridConfig()
    output: OutputConfig = OutputConfig()
    sweep: tuple = ()  # ((dotted_key, (values...)), ...)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["sweep"] = {k: list(v) for k, v in self.sweep}
        return d

    def with_overrides(self, overrides: dict[str, Any]) -> "Case":
        """A new case with dotted-key overrides applied (re-validated, kind defaults kept)."""
        raw = self.to_dict()
        raw.pop("sweep")
        for key, value in overrides.items():
            _set_dotted(raw, key, value)
        return _build(raw, explicit=raw)

    def sweep_points(self) -> list[dict[str, Any]]:
        """The cartesian product of the sweep table, as a list of {dotted_key: value}."""
        if not self.sweep:
            return []
        keys = [k for k, _ in self.sweep]
        return [dict(zip(keys, combo)) for combo in itertools.product(*(v for _, v in self.sweep))]


# Paper values that differ by vessel kind (MODEL.md "Reference cases").  Applied under the
# user's keys: anything the case sets wins.
KIND_DEFAULTS: dict[str, dict[str, Any]] = {
    "capillary": {
        "geometry.diameter": 8e-6, "geometry.length": 34e-6,
        "robots.count": 5, "flow.mean_speed": 1e-3, "grid.spacing": 0.25e-6,
        "oxygen.inlet": 1.0,
    },
    "straight_vein": {
        "geometry.diameter": 2e-3, "geometry.length": 40e-3,
        "robots.count": 0, "population.count": 1e12, "flow.mean_speed": 2.5e-3,
        "grid.spacing": 0.1e-3, "oxygen.red_cells": True, "oxygen.inlet": 0.5e22,
    },
    "y_vein": {
        "robots.count": 0, "population.count": 1e12, "flow.mean_speed": 2.5e-3,
        "flow.inlet": "pressure", "flow.outlet": "profile",
        "grid.spacing": 0.1e-3, "oxygen.red_cells": True, "oxygen.inlet": 0.5e22,
    },
    "sphere_in_box": {
        "geometry.size": 16e-6, "robots.count": 1, "robots.layout": "explicit",
        "robots.centers": ((0.0, 0.0, 0.0),), "flow.model": "none", "grid.spacing": 0.2e-6,
    },
    "stl": {"robots.count": 0},
}


def _set_dotted(raw: dict, key: str, value: Any) -> None:
    parts = key.split(".")
    node = raw
    for p in parts[:-1]:
        nxt = node.setdefault(p, {})
        if not isinstance(nxt, dict):
            raise CaseError(key, f"'{p}' is not a section")
        node = nxt
    node[parts[-1]] = value


def _has_dotted(raw: dict, key: str) -> bool:
    node = raw
    for p in key.split("."):
        if not isinstance(node, dict) or p not in node:
            return False
        node = node[p]
    return True


def _coerce(key: str, value: Any, default: Any) -> Any:
    """Convert a TOML value to the type of the field's default, or raise CaseError."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise CaseError(key, f"must be true or false (got {value!r})")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value != int(value):
            raise CaseError(key, f"must be an integer (got {value!r})")
        return int(value)
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise CaseError(key, f"must be a number (got {value!r})")
        if not math.isfinite(value):
            raise CaseError(key, f"must be finite (got {value!r})")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise CaseError(key, f"must be a string (got {value!r})")
        return value
    return value


def _number_list(key: str, value: Any, length: int | None = None) -> tuple:
    seq = value if isinstance(value, (list, tuple)) else [value]
    out = []
    for v in seq:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise CaseError(key, f"must be a number or a list of numbers (got {value!r})")
        out.append(float(v))
    if length is not None and len(out) != length:
        raise CaseError(key, f"must have {length} entries (got {len(out)})")
    return tuple(out)


def _section(name: str, cls, raw: dict) -> Any:
    if not isinstance(raw, dict):
        raise CaseError(name, "must be a table")
    known = {f.name: f for f in fields(cls)}
    for key in raw:
        if key not in known:
            raise CaseError(f"{name}.{key}", f"unknown key (known: {', '.join(known)})")
    values = {}
    for fname, f in known.items():
        key = f"{name}.{fname}"
        if fname not in raw:
            continue
        v = raw[fname]
        if key == "grid.spacing":
            v = _number_list(key, v)
            if len(v) == 1:
                v = v * 3
            if len(v) != 3:
                raise CaseError(key, f"must be one number or [dx, dy, dz] (got {len(v)} entries)")
            if min(v) <= 0:
                raise CaseError(key, "must be > 0")
        elif fname == "branch_angles_deg":
            v = _number_list(key, v, 2)
            if not all(0 < a < 90 for a in v):
                raise CaseError(key, "angles must be in (0, 90) degrees")
        elif fname == "centers":
            if not isinstance(v, (list, tuple)):
                raise CaseError(key, "must be a list of [x, y, z]")
            v = tuple(_number_list(key, c, 3) for c in v)
        elif fname == "hematocrit":
            if isinstance(v, str):
                if v != "pries":
                    raise CaseError(key, f'must be "pries" or a number in [0, 1) (got {v!r})')
            elif isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v < 1:
                raise CaseError(key, f'must be "pries" or a number in [0, 1) (got {v!r})')
            else:
                v = float(v)
        else:
            v = _coerce(key, v, f.default)
        check = f.metadata.get("check")
        if check is not None:
            problem = check(v)
            if problem:
                raise CaseError(key, f"{problem} (got {v!r})")
        values[fname] = v
    return cls(**values)


def _build(raw: dict, explicit: dict) -> Case:
    raw = copy.deepcopy(raw)
    for key in raw:
        if key not in SECTIONS and key not in ("name", "sweep", "include"):
            raise CaseError(key, "unknown key (known: name, include, sweep, "
                            f"{', '.join(SECTIONS)})")
    kind = raw.get("geometry", {}).get("kind", "capillary") if isinstance(
        raw.get("geometry", {}), dict) else "capillary"
    if kind not in GEOMETRY_KINDS:
        raise CaseError("geometry.kind", f"must be one of {', '.join(GEOMETRY_KINDS)} "
                        f"(got {kind!r})")
    for key, value in KIND_DEFAULTS[kind].items():
        if not _has_dotted(explicit, key):
            _set_dotted(raw, key, value)
    name = raw.get("name", kind)
    if not isinstance(name, str) or not name or "/" in name:
        raise CaseError("name", f"must be a non-empty string without '/' (got {name!r})")
    sections = {s: _section(s, cls, raw.get(s, {})) for s, cls in SECTIONS.items()}
    case = Case(name=name, **sections)
    _check_consistency(case)
    sweep_raw = raw.get("sweep", {})
    if not isinstance(sweep_raw, dict):
        raise CaseError("sweep", "must be a table of dotted keys -> lists")
    sweep = []
    for key, values in sweep_raw.items():
        if not isinstance(values, list) or not values:
            raise CaseError(f"sweep.{key}", "must be a non-empty list of values")
        if key.split(".")[0] not in SECTIONS:
            raise CaseError(f"sweep.{key}", "must name a dotted key such as robots.theta_deg")
        for v in values:  # each value must make a valid case on its own
            trial = copy.deepcopy(raw)
            trial.pop("sweep", None)
            _set_dotted(trial, key, v)
            try:
                _build(trial, explicit=trial)
            except CaseError as err:
                raise CaseError(f"sweep.{key}", f"value {v!r}: {err.problem}") from None
        sweep.append((key, tuple(values)))
    return replace(case, sweep=tuple(sweep))


def _check_consistency(case: Case) -> None:
    r = case.robots
    if r.layout == "explicit" and r.count and len(r.centers) != r.count:
        raise CaseError("robots.centers", f"has {len(r.centers)} centres but robots.count = "
                        f"{r.count}")
    g = case.geometry
    if g.kind == "stl" and not g.path:
        raise CaseError("geometry.path", "is required for kind = 'stl'")
    if g.kind == "sphere_in_box" and r.count != 1:
        raise CaseError("robots.count", "sphere_in_box holds exactly one robot")
    if case.flow.model == "poiseuille" and g.kind not in ("capillary", "straight_vein"):
        raise CaseError("flow.model", "'poiseuille' is exact only for straight tubes")
    if case.oxygen.scheme == "exponential" and case.oxygen.red_cells:
        raise CaseError("oxygen.scheme", "'exponential' is for linear (plasma-only) problems; "
                        "use 'upwind', 'tvd_vanleer' or 'tvd_vanalbada' with red cells")
    if case.flow.inlet == "pressure" and case.flow.outlet == "pressure":
        raise CaseError("flow.outlet", "one of flow.inlet / flow.outlet must be 'profile' "
                        "(it sets the flow rate)")


def _read_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise CaseError("case", f"file not found: {path}") from None
    except tomllib.TOMLDecodeError as err:
        raise CaseError("case", f"{path}: invalid TOML: {err}") from None


def _deep_merge(base: dict, top: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in top.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def load_raw(path: str | Path) -> dict:
    """Read a case file and merge its ``include`` (a path or list, relative to the file)."""
    path = Path(path)
    raw = _read_toml(path)
    includes = raw.pop("include", [])
    if isinstance(includes, str):
        includes = [includes]
    if not isinstance(includes, list):
        raise CaseError("include", "must be a path or a list of paths")
    merged: dict = {}
    for inc in includes:
        if not isinstance(inc, str):
            raise CaseError("include", f"must be a path string (got {inc!r})")
        merged = _deep_merge(merged, load_raw(path.parent / inc))
    return _deep_merge(merged, raw)


def parse_override(text: str) -> tuple[str, Any]:
    """Parse ``KEY=VALUE`` where VALUE is a TOML literal (bare words are taken as strings)."""
    if "=" not in text:
        raise CaseError("--set", f"expected KEY=VALUE (got {text!r})")
    key, value = text.split("=", 1)
    key = key.strip()
    if key.startswith('sweep.'):
        key = "sweep." + key[len("sweep."):].strip().strip('"')
    try:
        parsed = tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        if value.strip().replace("_", "").isalnum():
            parsed = value.strip()
        else:
            raise CaseError(key, f"value is not a TOML literal: {value!r}") from None
    return key, parsed


def case_from_dict(raw: dict, overrides: dict[str, Any] | None = None) -> Case:
    """Build a case from a nested dict (as TOML gives it), then dotted-key overrides."""
    raw = copy.deepcopy(raw)
    for key, value in (overrides or {}).items():
        if key.startswith("sweep."):
            raw.setdefault("sweep", {})[key[len("sweep."):]] = value
        else:
            _set_dotted(raw, key, value)
    return _build(raw, explicit=raw)


def load_case(path: str | Path, overrides: dict[str, Any] | None = None) -> Case:
    """Load a case file: includes merged, ``overrides`` ({dotted key: value}) applied, checked.

    >>> case = load_case("cases/capillary.toml", {"robots.theta_deg": 180})
    """
    return case_from_dict(load_raw(path), overrides)


def parameter_table() -> str:
    """Markdown table of every case key with its default and meaning (used in README.md).

    Defaults that depend on the geometry kind are listed after the table.
    """
    lines = ["| key | default | meaning |", "|---|---|---|"]
    for section, cls in SECTIONS.items():
        for f in fields(cls):
            default = f.default
            if isinstance(default, tuple):
                default = list(default)
            text = repr(default) if isinstance(default, str) else str(default)
            lines.append(f"| `{section}.{f.name}` | `{text}` | {f.metadata.get('doc', '')} |")
    lines.append("")
    lines.append("Kind-specific defaults (applied under the keys a case sets):")
    lines.append("")
    for kind, d in KIND_DEFAULTS.items():
        items = ", ".join(f"`{k}` = {v!r}" for k, v in d.items())
        lines.append(f"- `{kind}`: {items}")
    return "\n".join(lines)
