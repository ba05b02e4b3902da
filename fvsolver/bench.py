"""``fvsolver bench``: time the standard workloads, each in a fresh process.

Every workload runs in its own child process so its peak memory is its own: the reported
peak is the child's maximum resident set plus that of its AMG helper process (an upper
bound: the forked helper shares pages with its parent).  Stages: geometry (masks), flow
assembly (matrices, inlet profile, coarse space), AMG setup, Krylov solve.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

WORKLOADS = {
    "c1_stokes_dx0.25um": {"kind": "capillary", "dx": 0.25e-6, "quick": True},
    "c1_stokes_dx0.125um": {"kind": "capillary", "dx": 0.125e-6, "quick": False},
}


def _workload(name: str) -> dict:
    """Run one workload in this process and return its measurements."""
    from .case import case_from_dict
    from .geometry import build_geometry
    from .flow import solve_flow
    from .pipeline import peak_memory_bytes

    spec = WORKLOADS[name]
    case = case_from_dict({"geometry": {"kind": spec["kind"]}, "grid": {"spacing": spec["dx"]},
                           "output": {"vtk": False, "plots": False}})
    t0 = time.perf_counter()
    geom = build_geometry(case)
    for a in (None, 0, 1, 2):
        geom.fluid_mask(a)
    t1 = time.perf_counter()
    flow = solve_flow(geom, case.flow)
    t2 = time.perf_counter()
    info = flow.info
    return {"workload": name, "cells": geom.grid.n_cells, "fluid_cells": geom.fluid_cells,
            "stages": {"geometry": t1 - t0,
                       "flow_assembly": (t2 - t1) - info.setup_seconds - info.solve_seconds,
                       "amg_setup": info.setup_seconds, "krylov_solve": info.solve_seconds},
            "stokes_seconds": t2 - t0, "iterations": info.iterations,
            "residual": info.residual, "peak_memory": peak_memory_bytes(),
            "pressure_drop_ratio": flow.pressure_drop / flow.pressure_drop_empty}


def run_workload(name: str) -> dict:
    """Run a workload in a fresh Python process and return its measurements."""
    code = ("import json, sys; from fvsolver.bench import _workload; "
            f"print(json.dumps(_workload({name!r})))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"workload {name} failed:\n{proc.stderr}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(*, quick: bool = False, out: str | None = None) -> int:
    from .io.results import write_json

    names = [n for n, s in WORKLOADS.items() if s["quick"] or not quick]
    results = []
    print(f"{'workload':24s} {'cells':>9s} {'geometry':>9s} {'assembly':>9s} {'amg':>7s} "
          f"{'solve':>7s} {'total':>7s} {'iters':>5s} {'peak MB':>8s}")
    for name in names:
        r = run_workload(name)
        results.append(r)
        s = r["stages"]
        print(f"{name:24s} {r['cells']:9d} {s['geometry']:9.2f} {s['flow_assembly']:9.2f} "
              f"{s['amg_setup']:7.2f} {s['krylov_solve']:7.2f} {r['stokes_seconds']:7.2f} "
              f"{r['iterations']:5d} {r['peak_memory'] / 1e6:8.0f}", flush=True)
    extra = {}
    if len(results) >= 2:
        a, b = results[0], results[1]
        extra["stokes_time_exponent"] = (math.log(b["stokes_seconds"] / a["stokes_seconds"])
                                         / math.log(b["cells"] / a["cells"]))
        print(f"\nStokes time grows as N^{extra['stokes_time_exponent']:.2f} between "
              f"{a['cells']} and {b['cells']} cells")
    out_dir = Path(out) if out else Path("output") / "bench"
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json(out_dir / "bench.json", {"quick": quick, "workloads": results, **extra})
    return 0
