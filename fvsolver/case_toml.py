"""Reading case files: TOML text -> a raw case dict, with its ``include``d files merged
(the including file wins); dotted-key overrides (``--set KEY=VALUE``) into a raw case."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path
from typing import Any

from .errors import CaseError


def _read_toml(path: Path, included_by: Path | None = None) -> dict:
    """The TOML table in ``path``; a file that cannot be read is refused naming ``case``, or
    ``include`` (and the file that includes it) for an included one."""
    key = "case" if included_by is None else "include"
    where = "" if included_by is None else f" (included by {included_by})"
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise CaseError(key, f"file not found: {path}{where}") from None
    except IsADirectoryError:
        raise CaseError(key, f"{path} is a folder, not a case file{where}") from None
    except UnicodeDecodeError as err:
        raise CaseError(key, f"{path} is not UTF-8 text (byte {err.start}): a case file "
                        f"is TOML{where}") from None
    except OSError as err:
        raise CaseError(key, f"cannot read {path}: {err.strerror}{where}") from None
    except tomllib.TOMLDecodeError as err:
        raise CaseError(key, f"{path}: invalid TOML: {err}{where}") from None


def _deep_merge(base: dict, top: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in top.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


#: includes nested deeper than this are refused (a chain, not a cycle, that long is an error)
MAX_INCLUDE_DEPTH = 16


def load_raw(path: str | Path, _chain: tuple = ()) -> dict:
    """Read a case file and merge its ``include`` (a path or list, relative to the file).
    An include cycle (a file including itself, directly or through others) or a chain
    deeper than MAX_INCLUDE_DEPTH is refused naming ``include`` and the files."""
    path = Path(path)
    key = path.resolve()
    if key in _chain:
        cycle = " -> ".join(p.name for p in (*_chain[_chain.index(key):], key))
        raise CaseError("include", f"includes form a cycle: {cycle}")
    if len(_chain) >= MAX_INCLUDE_DEPTH:
        raise CaseError("include", f"nested more than {MAX_INCLUDE_DEPTH} files deep "
                        f"(from {_chain[0].name})")
    raw = _read_toml(path, _chain[-1] if _chain else None)
    includes = raw.pop("include", [])
    if isinstance(includes, str):
        includes = [includes]
    if not isinstance(includes, list):
        raise CaseError("include", "must be a path or a list of paths")
    merged: dict = {}
    for inc in includes:
        if not isinstance(inc, str):
            raise CaseError("include", f"must be a path string (got {inc!r})")
        merged = _deep_merge(merged, load_raw(path.parent / inc, (*_chain, key)))
    return _deep_merge(merged, raw)


def _key_parts(key: str) -> list[str]:
    """The parts of a dotted key, with TOML's quoting: ``optimize.variables."robots.gaps"``
    is optimize / variables / robots.gaps."""
    if '"' not in key and "'" not in key:
        return key.split(".")
    try:
        node = tomllib.loads(f"{key} = 0")
    except tomllib.TOMLDecodeError:
        raise CaseError("--set", f"not a dotted key: {key!r}") from None
    parts = []
    while isinstance(node, dict):
        (name, node), = node.items()
        parts.append(name)
    return parts


def _set_dotted(raw: dict, key: str, value: Any) -> None:
    parts = _key_parts(key)
    node = raw
    for p in parts[:-1]:
        nxt = node.setdefault(p, {})
        if not isinstance(nxt, dict):
            raise CaseError(key, f"'{p}' is not a section")
        node = nxt
    node[parts[-1]] = value


def apply_overrides(raw: dict, overrides: dict[str, Any] | None) -> None:
    """``--set`` overrides into a raw case, in place: ``sweep.<dotted key>`` is one swept
    key (its dots are the swept key's own), every other key a dotted path."""
    for key, value in (overrides or {}).items():
        if key.startswith("sweep."):
            raw.setdefault("sweep", {})[key[len("sweep."):]] = value
        else:
            _set_dotted(raw, key, value)


def _has_dotted(raw: dict, key: str) -> bool:
    node = raw
    for p in _key_parts(key):
        if not isinstance(node, dict) or p not in node:
            return False
        node = node[p]
    return True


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
