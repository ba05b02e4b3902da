"""``fvsolver bench``: time the standard workloads, each in a fresh process.

Every workload runs in its own child process so its peak memory is its own: the reported
peak is the largest total proportional set size (PSS, read with psutil) of the
workload process and its multigrid helpers, sampled every 0.1 s by a thread.  PSS charges a
page shared by k processes 1/k to each, so the sum is the physical memory the process tree
holds; forked helpers share most of their pages with their parent, and summing resident
sets would count those twice.  (Where /proc is unavailable the peak falls back to the
process's maximum resident set plus its largest finished child's.)  Oxygen workloads also report
the peak of the memory allocated during the oxygen stage alone (tracemalloc, which sees
numpy's allocations).  Stokes stages: geometry (masks), flow assembly (matrices, inlet
profile, coarse space), multigrid setup, Krylov solve.  Oxygen workloads time the oxygen
stage (mesh, flux projection, assembly, Newton/GMRES) after a Stokes (or exact Poiseuille)
flow.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

WORKLOADS = {
    "c1_stokes_dx0.25um": {"kind": "capillary", "dx": 0.25e-6, "quick": True},
    "c1_stokes_dx0.125um": {"kind": "capillary", "dx": 0.125e-6, "quick": False},
    "c1_oxygen_dx0.25um": {"kind": "capillary", "dx": 0.25e-6, "quick": True, "oxygen": True},
    "c1_oxygen_dx0.125um": {"kind": "capillary", "dx": 0.125e-6, "quick": False,
                            "oxygen": True},
    # red cells, full consumption, exact Poiseuille flow (the straight tube's Stokes
    # solution) so that only the Newton solve is measured: 40 x 40 x 800 voxels
    "c2_redcell_newton_dx50um": {"kind": "straight_vein", "dx": 0.05e-3, "quick": False,
                                 "oxygen": True, "flow": "poiseuille"},
    "c2_redcell_newton_dx200um": {"kind": "straight_vein", "dx": 0.2e-3, "quick": True,
                                  "oxygen": True, "flow": "poiseuille"},
    # red cells, full consumption, the limited scheme's deferred correction on the Y-vein's
    # half domain (its mirror plane): 135 x 13 x 149 voxels, 4.6e4 fluid cells
    "c3_deferred_half_dx100um": {"kind": "y_vein", "dx": 0.1e-3, "quick": False,
                                 "oxygen": True, "geometry": {"half_domain": True}},
    # the same at 50 um: 3.7e5 fluid cells, where the per-cell memory is not masked by the
    # fixed costs (minutes)
    "c3_deferred_half_dx50um": {"kind": "y_vein", "dx": 0.05e-3, "quick": False,
                                "oxygen": True, "geometry": {"half_domain": True}},
    # the smooth limiter's Newton (AMG-preconditioned GMRES, pseudo-transient continuation)
    # on the same half domain at 50 um and at 25 um (3.0e6 fluid cells, ~8 GB, tens of
    # minutes)
    "c3_smooth_half_dx50um": {"kind": "y_vein", "dx": 0.05e-3, "quick": False, "oxygen": True,
                              "geometry": {"half_domain": True},
                              "settings": {"oxygen": {"scheme": "vanalbada_smooth"}}},
    "c3_smooth_half_dx25um": {"kind": "y_vein", "dx": 0.025e-3, "quick": False,
                              "oxygen": True, "geometry": {"half_domain": True},
                              "settings": {"oxygen": {"scheme": "vanalbada_smooth"}}},
    # the 2-D solves on sparse LU (fvsolver.linalg.direct), through the whole pipeline; the
    # time reported is their stage's: the straight vein on rings (41 x 400, red cells, full
    # consumption, tvd_vanalbada), and the wall layer of the 100 um half Y-vein (a 639 x 57
    # strip) after its voxel solve
    "c2_axisymmetric": {"kind": "straight_vein", "dx": 0.1e-3, "quick": True, "oxygen": True,
                        "stage": "oxygen",
                        "settings": {"grid": {"mode": "axisymmetric", "wall_spacing": 2e-6,
                                              "grading": 1.1}}},
    "c3_wall_layer_half_dx100um": {"kind": "y_vein", "dx": 0.1e-3, "quick": False,
                                   "oxygen": True, "geometry": {"half_domain": True},
                                   "stage": "wall_layer"},
    # networks (fvsolver network): the shipped mesentery (1130 segments) with phase
    # separation, oxygen and the robots' trips; synthetic Murray trees of 4.1e4 and 1.3e6
    # segments (fvsolver.network.synthetic), flow with phase separation plus oxygen
    "network_mesentery": {"network": "mesentery", "quick": True},
    "network_tree_4e4": {"network": "tree", "generations": 13, "quick": True},
    "network_tree_1e6": {"network": "tree", "generations": 18, "quick": False},
}


def _tree_pss_bytes(pid: int) -> int | None:
    """Sum of the PSS of process ``pid`` and all its descendants [bytes] (psutil; None where
    the system does not report PSS).  A process that ends while it is read is skipped."""
    import psutil

    try:
        root = psutil.Process(pid)
        procs = [root] + root.children(recursive=True)
        total = int(root.memory_full_info().pss)
    except (psutil.Error, AttributeError):  # no such process, or no PSS on this system
        return None
    for p in procs[1:]:
        try:
            total += int(p.memory_full_info().pss)
        except psutil.Error:
            continue
    return total


class TreeMemorySampler:
    """Peak of :func:`_tree_pss_bytes` of this process tree while the context is open."""

    def __init__(self, interval: float = 0.1):
        self.interval = interval
        self.peak: int | None = _tree_pss_bytes(os.getpid())
        self.samples = 0  # samples taken after the first
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._stop.wait(self.interval):
            now = _tree_pss_bytes(os.getpid())
            if now is None:
                return
            self.peak = max(self.peak or 0, now)
            self.samples += 1

    def __enter__(self):
        if self.peak is not None:
            self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()


def _workload(name: str) -> dict:
    """Run one workload in this process and return its measurements."""
    with TreeMemorySampler() as mem:
        out = _measure(name)
    if mem.peak is not None:
        out["peak_memory"] = max(mem.peak, _tree_pss_bytes(os.getpid()) or 0)
        out["peak_memory_method"] = "sum of PSS of the process tree, sampled every 0.1 s"
    else:
        out["peak_memory_method"] = "max RSS of the process + largest child's"
    return out


def _measure(name: str) -> dict:
    """The stages of one workload, timed."""
    import tracemalloc

    from .case import case_from_dict
    from .flow import solve_flow
    from .geometry import build_geometry
    from .oxygen import solve_oxygen
    from .pipeline import peak_memory_bytes

    spec = WORKLOADS[name]
    if "network" in spec:
        return _network_workload(name, spec)
    raw = {"geometry": {"kind": spec["kind"], **spec.get("geometry", {})},
           "grid": {"spacing": spec["dx"]},
           "output": {"vtk": False, "plots": False}}
    if "flow" in spec:
        raw["flow"] = {"model": spec["flow"]}
    for section, values in spec.get("settings", {}).items():
        raw.setdefault(section, {}).update(values)
    case = case_from_dict(raw)
    if "stage" in spec:
        return _pipeline_stage(name, case, spec["stage"])
    t0 = time.perf_counter()
    geom = build_geometry(case)
    for a in (None, 0, 1, 2):
        geom.fluid_mask(a)
    t1 = time.perf_counter()
    flow = solve_flow(geom, case.flow)
    t2 = time.perf_counter()
    out = {"workload": name, "cells": geom.grid.n_cells, "fluid_cells": geom.fluid_cells}
    if not spec.get("oxygen"):
        info = flow.info
        out.update({"stages": {"geometry": t1 - t0,
                               "flow_assembly": (t2 - t1) - info.setup_seconds
                               - info.solve_seconds,
                               "amg_setup": info.setup_seconds,
                               "krylov_solve": info.solve_seconds},
                    "seconds": t2 - t0, "iterations": info.iterations,
                    "residual": info.residual, "peak_memory": peak_memory_bytes(),
                    "pressure_drop_ratio": flow.pressure_drop / flow.pressure_drop_empty})
        return out
    tracemalloc.start()
    ox = solve_oxygen(geom, flow, case)
    t3 = time.perf_counter()
    traced = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    out.update({"stages": {"geometry": t1 - t0, "flow": t2 - t1, "oxygen": t3 - t2},
                "seconds": t3 - t2, "iterations": len(ox.newton_residuals) - 1,
                "linear_iterations": list(ox.linear_iterations),
                "residual": ox.newton_residuals[-1], "peak_memory": peak_memory_bytes(),
                "oxygen_stage_memory": traced,
                "balance_relative_error": ox.balance_relative_error})
    return out


def _network_workload(name: str, spec: dict) -> dict:
    """A network workload: its stages timed (read or build, flow, oxygen, trips)."""
    from .network import network_case_from_dict, run_network
    from .network.hemodynamics import FlowSettings, solve_flow
    from .network.oxygen import solve_oxygen
    from .network.report import oxygen_model, rheology_of
    from .pipeline import peak_memory_bytes

    base = {"network": {"path": "mesentery_546.dat"}, "output": {"plots": False,
                                                                  "vtk": False}}
    if spec["network"] == "mesentery":
        case = network_case_from_dict({**base, "rheology": {"mean_cell_volume": 55.0}})
        r = run_network(case)
        return {"workload": name, "segments": r.net.n_segments, "stages": {
            k: v for k, v in r.timing.items() if k != "total"},
            "seconds": r.timing["flow"] + r.timing["oxygen"],
            "seconds_with_trips": r.timing["total"], "iterations": r.flow.iterations,
            "balance_relative_error": r.oxygen.balance_relative_error,
            "peak_memory": peak_memory_bytes()}
    from .network.synthetic import murray_tree

    case = network_case_from_dict(base)
    t0 = time.perf_counter()
    net = murray_tree(spec["generations"])
    t1 = time.perf_counter()
    flow = solve_flow(net, rheology_of(case), FlowSettings())
    t2 = time.perf_counter()
    ox = solve_oxygen(net, flow, oxygen_model(case))
    t3 = time.perf_counter()
    return {"workload": name, "segments": net.n_segments,
            "stages": {"build": t1 - t0, "flow": t2 - t1, "oxygen": t3 - t2},
            "seconds": t3 - t1, "iterations": flow.iterations,
            "balance_relative_error": ox.balance_relative_error,
            "peak_memory": peak_memory_bytes()}


def _pipeline_stage(name: str, case, stage: str) -> dict:
    """A workload timed through :func:`~fvsolver.pipeline.run_case`: every stage's time,
    ``seconds`` the one named ``stage``, iterations that stage's steps."""
    from .pipeline import run_case

    d = run_case(case).to_dict()
    ox = d["oxygen"]
    steps = (ox["wall_layer"]["deferred_correction_steps"] if stage == "wall_layer"
             else len(ox["newton_residuals"]) - 1)
    return {"workload": name, "cells": int(np.prod(d["grid"]["shape"])),
            "fluid_cells": d["grid"]["fluid_cells"],
            "stages": {k: v for k, v in d["timing"].items() if k != "total"},
            "seconds": d["timing"][stage], "iterations": steps,
            "peak_memory": d["peak_memory"],
            "balance_relative_error": (ox["wall_layer"] if stage == "wall_layer"
                                       else ox)["balance_relative_error"]}


def machine_reference() -> dict:
    """Speed of this machine right now: a 7-point Laplacian matvec on 1e6 rows (best of 20).

    Printed with every bench so that numbers taken on a busy or throttled machine can be
    told apart (the issue's reference: ~10 ms per 1e6 rows).
    """
    import scipy.sparse as sp

    n = 100
    e = np.ones(n)
    T = sp.diags([-e[:-1], 2 * e, -e[:-1]], [-1, 0, 1])
    eye = sp.identity(n)
    A = (sp.kron(sp.kron(T, eye), eye) + sp.kron(sp.kron(eye, T), eye)
         + sp.kron(sp.kron(eye, eye), T)).tocsr()
    x = np.ones(A.shape[0])
    best = np.inf
    for _ in range(20):
        t = time.perf_counter()
        A @ x
        best = min(best, time.perf_counter() - t)
    return {"matvec_7pt_1e6_rows_ms": best * 1e3}


def run_workload(name: str) -> dict:
    """Run a workload in a fresh Python process and return its measurements."""
    code = ("import json, sys; from fvsolver.bench import _workload; "
            f"print(json.dumps(_workload({name!r})))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"workload {name} failed:\n{proc.stderr}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _size(r: dict) -> int:
    """A workload's size: grid cells, or a network's segments."""
    return r["cells"] if "cells" in r else r["segments"]


def main(*, quick: bool = False, out: str | None = None, only=(), repeat: int = 1) -> int:
    """Run the workloads, each ``repeat`` times in fresh processes; the run with the median
    total time (the lower middle one for an even count) is reported, and every run's total
    is kept in ``bench.json`` (``all_seconds``)."""
    from .errors import CaseError
    from .io.outdir import OutputFolder
    from .io.results import write_json

    out_dir = Path(out) if out else Path("output") / "bench"
    folder = OutputFolder(out_dir)  # refused before any workload runs
    if repeat < 1:
        raise CaseError("--repeat", f"must be >= 1, not {repeat}")
    for name in only:
        if name not in WORKLOADS:
            raise CaseError("--only", f"unknown workload {name!r}; known: "
                            + ", ".join(WORKLOADS))
    if only:
        names = [n for n in WORKLOADS if n in only]
    else:
        names = [n for n, s in WORKLOADS.items() if s["quick"] or not quick]
    ref = machine_reference()
    print(f"machine reference: 7-point matvec {ref['matvec_7pt_1e6_rows_ms']:.1f} ms per 1e6 rows")
    results = []
    print(f"{'workload':28s} {'size':>9s} {'stage seconds':40s} {'total':>7s} {'iters':>5s} "
          f"{'peak MB':>8s}")
    for name in names:
        runs = sorted((run_workload(name) for _ in range(repeat)), key=lambda r: r["seconds"])
        r = runs[(len(runs) - 1) // 2]
        r["all_seconds"] = [x["seconds"] for x in runs]
        results.append(r)
        stages = " ".join(f"{k}={v:.2f}" for k, v in r["stages"].items())
        extra = (f"  (oxygen stage alone {r['oxygen_stage_memory'] / 1e6:.0f} MB)"
                 if "oxygen_stage_memory" in r else "")
        if repeat > 1:
            extra += "  (median of " + ", ".join(f"{t:.2f}" for t in r["all_seconds"]) + " s)"
        print(f"{name:28s} {_size(r):9d} {stages:40s} {r['seconds']:7.2f} "
              f"{r['iterations']:5d} {r['peak_memory'] / 1e6:8.0f}{extra}", flush=True)
    extra = {}
    byname = {r["workload"]: r for r in results}
    for a, b in (("c1_stokes_dx0.25um", "c1_stokes_dx0.125um"),
                 ("c1_oxygen_dx0.25um", "c1_oxygen_dx0.125um"),
                 ("network_tree_4e4", "network_tree_1e6")):
        if a in byname and b in byname:
            ra, rb = byname[a], byname[b]
            e = math.log(rb["seconds"] / ra["seconds"]) / math.log(_size(rb) / _size(ra))
            extra[f"{a.rsplit('_', 1)[0]}_time_exponent"] = e
            print(f"{a.rsplit('_', 1)[0]}: time grows as N^{e:.2f} between {_size(ra)} and "
                  f"{_size(rb)} {'segments' if 'segments' in ra else 'cells'}")
    data = {"quick": quick, "repeat": repeat, "machine": ref, "workloads": results, **extra}
    folder.publish({"command": "bench", "quick": quick, "only": sorted(only)},
                   lambda staging: [write_json(staging / "bench.json", data)])
    return 0
