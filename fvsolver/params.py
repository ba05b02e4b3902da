"""Case parameters: how a section of a case file declares, parses and checks its keys.

A section is a frozen dataclass whose fields are made with :func:`param`: the default (the
paper's value), an optional ``parse`` (TOML value -> typed value, raising CaseError), an
optional ``check`` (typed value -> problem text or None) and the one-line meaning shown in the
key table.  :func:`section` turns a TOML table into such a dataclass, refusing unknown keys and
bad values with a :class:`~fvsolver.errors.CaseError` that names the dotted key.  The vessel
kinds (:mod:`fvsolver.geometry`) declare their ``[geometry]`` keys this way too, which is why
this module sits below every stage.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import field, fields
from typing import Any, Callable

from .errors import CaseError

Check = Callable[[Any], "str | None"]
Parse = Callable[[str, Any], Any]


def param(default, check: Check | None = None, doc="", parse: Parse | None = None):
    """A dataclass field declaring one case key (see the module docstring); ``doc`` is its
    meaning, or a function returning it when the key table is made."""
    return field(default=default, metadata={"check": check, "doc": doc, "parse": parse})


def positive(v):
    return None if v > 0 else "must be > 0"


def nonnegative(v):
    return None if v >= 0 else "must be >= 0"


def fraction(v):
    return None if 0 <= v <= 1 else "must be in [0, 1]"


def one_of(options):
    options = tuple(options)

    def check(v):
        return None if v in options else f"must be one of {', '.join(options)}"

    return check


def number_list(key: str, value: Any, length: int | None = None) -> tuple:
    """A number or a list of numbers -> tuple of floats (``length`` entries when given)."""
    seq = value if isinstance(value, (list, tuple)) else [value]
    out = []
    for v in seq:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise CaseError(key, f"must be a number or a list of numbers (got {value!r})")
        out.append(float(v))
    if length is not None and len(out) != length:
        raise CaseError(key, f"must have {length} entries (got {len(out)})")
    return tuple(out)


def coerce(key: str, value: Any, default: Any) -> Any:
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


def section(name: str, cls, raw: dict, *, ignore: tuple[str, ...] = (), what: str = ""):
    """The dataclass ``cls`` from the TOML table ``raw`` of section ``name`` (keys in
    ``ignore`` are handled by the caller; ``what`` qualifies the unknown-key message)."""
    if not isinstance(raw, dict):
        raise CaseError(name, "must be a table")
    known = {f.name: f for f in fields(cls)}
    for key in raw:
        if key not in known and key not in ignore:
            raise CaseError(f"{name}.{key}", f"unknown key{what} (known: "
                            f"{', '.join([*ignore, *known])})")
    values = {}
    for fname, f in known.items():
        if fname not in raw:
            continue
        key = f"{name}.{fname}"
        parse = f.metadata.get("parse")
        v = parse(key, raw[fname]) if parse is not None else coerce(key, raw[fname], f.default)
        check = f.metadata.get("check")
        if check is not None:
            problem = check(v)
            if problem:
                raise CaseError(key, f"{problem} (got {v!r})")
        values[fname] = v
    return cls(**values)


def rows(name: str, cls) -> list[tuple[str, Any, str]]:
    """(dotted key, default, meaning) of every key of a section."""
    def doc(f):  # a meaning may be computed when read (a registry's names)
        d = f.metadata.get("doc", "")
        return d() if callable(d) else d

    return [(f"{name}.{f.name}", f.default, doc(f)) for f in fields(cls)]


def parse_sweep(raw: Any, sections: tuple[str, ...], example: str,
                build: Callable[[str, Any], object]) -> tuple:
    """A [sweep] table -> ((dotted key, (values...)), ...).  Each key must start with one of
    ``sections`` (``example`` shows one in the message) and hold a non-empty list, and each
    value must make a valid case on its own: ``build(key, value)`` raises CaseError if not."""
    if not isinstance(raw, dict):
        raise CaseError("sweep", "must be a table of dotted keys -> lists")
    out = []
    for key, values in raw.items():
        if not isinstance(values, list) or not values:
            raise CaseError(f"sweep.{key}", "must be a non-empty list of values")
        if "." not in key or key.split(".")[0] not in sections:
            raise CaseError(f"sweep.{key}", f"must name a dotted key such as {example}")
        for v in values:
            try:
                build(key, v)
            except CaseError as err:
                raise CaseError(f"sweep.{key}", f"value {v!r}: {err.problem}") from None
        out.append((key, tuple(values)))
    return tuple(out)


def sweep_points(sweep: tuple) -> list[dict[str, Any]]:
    """The cartesian product of a parsed sweep, as a list of {dotted key: value}."""
    if not sweep:
        return []
    keys = [k for k, _ in sweep]
    return [dict(zip(keys, combo)) for combo in itertools.product(*(v for _, v in sweep))]


COMMANDS = {"geometry": "run", "loop": "loop", "design": "design", "network": "network"}


def command_case(raw: dict, what: str, known: tuple, default_name: str,
                 oxygen_keys: tuple) -> tuple[str, dict]:
    """The checks every command's case file shares: a table of another command's case
    names that command; an unknown top-level key, a bad ``name`` and an ``[oxygen]`` key the
    model does not use are refused.  ``what`` is this command's table ("loop", "design",
    "network").  Returns (name, the raw [oxygen] table)."""
    for key, command in COMMANDS.items():
        if key != what and key in raw:
            kind = "vessel" if key == "geometry" else key
            raise CaseError(key, f"a {what} case has no [{key}]: this is a {kind} case, "
                            f"run it with `fvsolver {command}`")
    for key in raw:
        if key not in known:
            raise CaseError(key, f"unknown key for a {what} case (known: name, include, "
                            f"{', '.join(k for k in known if k != 'name')})")
    name = raw.get("name", default_name)
    if not isinstance(name, str) or not name or "/" in name:
        raise CaseError("name", f"must be a non-empty string without '/' (got {name!r})")
    ox_raw = raw.get("oxygen", {})
    if isinstance(ox_raw, dict):
        for key in ox_raw:
            if key not in oxygen_keys:
                raise CaseError(f"oxygen.{key}", f"not a key of the {what} model (known: "
                                f"{', '.join(oxygen_keys)})")
    return name, ox_raw
