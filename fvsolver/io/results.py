"""JSON, CSV and NPZ results."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from .._version import __version__


def _clean(obj):
    """JSON-safe copy: numpy scalars/arrays to Python, non-finite floats to None."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    return obj


def write_json(path: str | Path, data: dict) -> Path:
    """Write ``data`` as JSON (numpy values made plain, non-finite floats null), headed by
    ``fvsolver_version``: every JSON record fvsolver writes says which version wrote it."""
    path = Path(path)
    record = {"fvsolver_version": __version__, **data} if isinstance(data, dict) else data
    path.write_text(json.dumps(_clean(record), indent=2) + "\n")
    return path


def write_csv(path: str | Path, rows: list[dict]) -> Path:
    """Write rows (dicts with the same keys, in order) as CSV."""
    path = Path(path)
    keys = list(dict.fromkeys(k for r in rows for k in r))  # first-seen order

    def cell(v):
        if isinstance(v, float):  # the common case, without _clean's type ladder
            return v if math.isfinite(v) else None
        return _clean(v)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(keys)
        w.writerows([cell(r[k]) if k in r else "" for k in keys] for r in rows)
    return path


def read_csv(path: str | Path) -> list[dict]:
    """Rows of a CSV written by :func:`write_csv`: numbers as floats, empty cells as None."""
    def value(v: str):
        if v == "":
            return None
        try:
            return float(v)
        except ValueError:
            return v

    with open(path, newline="") as fh:
        return [{k: value(v) for k, v in row.items()} for row in csv.DictReader(fh)]


def write_npz(path: str | Path, arrays: dict) -> Path:
    """Write numpy arrays to a compressed .npz (to ``path`` exactly, any suffix)."""
    path = Path(path)
    with open(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)
    return path
