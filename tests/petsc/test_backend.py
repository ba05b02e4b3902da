"""The PETSc backend against the scipy path, on 1 and 2 MPI ranks started with mpiexec
(skipped where petsc4py or mpiexec is missing: the README's 'PETSc backend' steps)."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from fvsolver.case import case_from_dict
from fvsolver.errors import CaseError
from fvsolver.pipeline import run_case

petsc4py = pytest.importorskip("petsc4py")
MPIEXEC = shutil.which("mpiexec")
pytestmark = pytest.mark.skipif(MPIEXEC is None, reason="needs mpiexec")

CASES = {
    "sphere_in_box": {"geometry": {"kind": "sphere_in_box", "size": 8e-6},
                      "grid": {"spacing": 0.25e-6}},
    "two_spheres": {"geometry": {"kind": "cell_robot", "cell": "sphere", "far_field": "exact",
                                 "cell_diameter": 3e-6, "size": 10e-6},
                    "grid": {"spacing": 0.25e-6}},
}


def _mpirun(n, case_file, out, *sets, timeout=300):
    cmd = [MPIEXEC, "--allow-run-as-root", "--oversubscribe", "-n", str(n), sys.executable,
           "-m", "fvsolver", "run", str(case_file), "--out", str(out), "--quiet",
           "--set", 'solver.backend="petsc"', *(a for s in sets for a in ("--set", s))]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def _write_case(tmp_path, name, raw):
    import tomllib  # noqa: F401  (the case is written as TOML by hand: flat tables)

    lines = [f'name = "{name}"']
    for table, keys in {**raw, "output": {"vtk": False, "plots": False}}.items():
        lines.append(f"[{table}]")
        for k, v in keys.items():
            lines.append(f"{k} = {json.dumps(v)}")
    path = tmp_path / f"{name}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("name", sorted(CASES))
@pytest.mark.parametrize("ranks", [1, 2])
def test_petsc_equals_scipy(tmp_path, name, ranks):
    raw = CASES[name]
    ref = run_case(case_from_dict({**raw, "output": {"vtk": False, "plots": False}}))
    path = _write_case(tmp_path, name, raw)
    r = _mpirun(ranks, path, tmp_path / "out")
    assert r.returncode == 0, r.stderr
    d = json.loads((tmp_path / "out" / "summary.json").read_text())
    got = np.array([rb["uptake"] for rb in d["oxygen"]["robots"]])
    assert np.allclose(got, ref.oxygen.robot_uptake, rtol=1e-6, atol=0)
    assert abs(d["oxygen"]["balance_relative_error"]) < 1e-8
    assert d["case"]["solver"]["backend"] == "petsc"
    # the totals every rank reduces from its own rows (no rank holds the whole field)
    par = d["oxygen"]["petsc"]
    assert par["ranks"] == ranks
    assert np.allclose(par["uptakes"], got, rtol=1e-10, atol=0)
    assert par["inflow"] == pytest.approx(d["oxygen"]["inflow"], rel=1e-10)
    assert abs(par["balance_relative_error"]) < 1e-8


def test_a_solve_that_does_not_converge_exits_3_on_two_ranks(tmp_path):
    path = _write_case(tmp_path, "sphere_in_box", CASES["sphere_in_box"])
    r = _mpirun(2, path, tmp_path / "out", "solver.maxiter=1", timeout=120)
    assert r.returncode == 3, (r.returncode, r.stderr)
    assert "did not converge" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "out" / "summary.json").exists()


def test_what_the_backend_does_not_solve_yet_is_refused_by_name():
    for raw, key in (({"oxygen": {"enabled": False}, "flow": {"model": "none"}},
                      "oxygen.enabled"),
                     ({"geometry": {"kind": "straight_vein"},
                       "grid": {"mode": "axisymmetric"}}, "grid.mode")):
        with pytest.raises(CaseError, match=key):
            case_from_dict({"solver": {"backend": "petsc"}, **raw})


FLOW_CASES = {
    # C1: the capillary with its 5 robots at the default grid
    "capillary": {"geometry": {"kind": "capillary"}},
    # C1 with red cells (Pries hematocrit): Newton by SNES, upwind convection
    "capillary_redcells": {"geometry": {"kind": "capillary"}, "oxygen": {"red_cells": True}},
    # the coarse symmetric Y-vein in plasma, and with red cells and the smooth limiter
    # (Newton with pseudo-transient continuation on the ranks)
    "y_vein": {"geometry": {"kind": "y_vein", "half_domain": True},
               "oxygen": {"red_cells": False}},
    "y_vein_redcells": {"geometry": {"kind": "y_vein", "half_domain": True},
                        "oxygen": {"scheme": "vanalbada_smooth"}},
    # ... and with its default scheme, tvd_vanalbada: deferred correction on the ranks
    "y_vein_redcells_tvd": {"geometry": {"kind": "y_vein", "half_domain": True},
                            "grid": {"spacing": 0.2e-3}},
    # ... and upwind: SNES Newton on concentrations ~1e21 (its default step cap of 1e8 once
    # stalled it at the first step)
    "y_vein_redcells_upwind": {"geometry": {"kind": "y_vein", "half_domain": True},
                               "grid": {"spacing": 0.3e-3}, "oxygen": {"scheme": "upwind"}},
    # a diverging junction: its branches' flows reported from the outlet plane's sections
    "junction_diverging": {"geometry": {"kind": "junction", "direction": "diverging"},
                           "grid": {"spacing": 2.5e-6}, "oxygen": {"red_cells": False},
                           "flow": {"inlet": "profile", "outlet": "pressure"}},
}


def _profile_values(d):
    prof = d["oxygen"].get("profiles", {})
    return {name: np.asarray(p["c"], float) for name, p in prof.items()
            if isinstance(p, dict) and "c" in p}


@pytest.mark.parametrize("name, ranks", [(n, r) for n in sorted(FLOW_CASES) for r in (1, 2)]
                         + [("y_vein", 3)])
def test_petsc_with_flow_equals_scipy(tmp_path, name, ranks):
    """Stokes (field split) and the oxygen in its flow (the flux projection on the ranks):
    per-robot uptake, pressure drop and profiles equal the scipy path's to 1e-6.  On 3
    ranks the middle slab of the Y-vein cuts a branch between its ends (its fluid has no
    boundary data within the slab and is no pocket)."""
    raw = FLOW_CASES[name]
    ref = run_case(case_from_dict({**raw, "output": {"vtk": False, "plots": False}}))
    ref_d = json.loads(json.dumps(ref.to_dict(), default=float))
    path = _write_case(tmp_path, name, raw)
    r = _mpirun(ranks, path, tmp_path / "out")
    assert r.returncode == 0, r.stderr
    d = json.loads((tmp_path / "out" / "summary.json").read_text())
    got = np.array([rb["uptake"] for rb in d["oxygen"]["robots"]])
    assert len(got) == len(ref.oxygen.robot_uptake)
    assert np.allclose(got, ref.oxygen.robot_uptake, rtol=1e-6, atol=0)
    for key in ("pressure_drop", "pressure_drop_empty", "flow_rate", "outflow_rate"):
        assert d["flow"][key] == pytest.approx(ref_d["flow"][key], rel=1e-6), key
    assert d["flow"].get("branch_flows", {}).keys() == ref_d["flow"].get("branch_flows",
                                                                         {}).keys()
    for name, q in ref_d["flow"].get("branch_flows", {}).items():
        assert d["flow"]["branch_flows"][name] == pytest.approx(q, rel=1e-6), name
    # summary.json from the ranks' reductions alone (no output here gathers the fields)
    assert d["grid"]["fluid_cells"] == ref_d["grid"]["fluid_cells"]
    for key in ("total_uptake", "inflow", "inflow_diffusive", "outflow", "c_max",
                "hematocrit"):
        assert d["oxygen"][key] == pytest.approx(ref_d["oxygen"][key], rel=1e-6), key
    assert d["oxygen"]["c_min"] == pytest.approx(ref_d["oxygen"]["c_min"], rel=1e-6,
                                                 abs=1e-6 * ref_d["oxygen"]["c_max"])
    assert d["oxygen"]["scheme"] == ref_d["oxygen"]["scheme"]
    assert np.allclose([rb["power"] for rb in d["oxygen"]["robots"]],
                       ref.oxygen.robot_power, rtol=1e-6, atol=0)
    mine, theirs = _profile_values(d), _profile_values(ref_d)
    # the wall layer (fvsolver.walllayer) from the plane the ranks sum: the serial one's,
    # where the grid is fine enough for one
    assert ("wall_layer" in d["oxygen"]) == ("wall_layer" in ref_d["oxygen"])
    if "wall_layer" in ref_d["oxygen"]:
        assert d["oxygen"]["wall_layer"]["cells"] == ref_d["oxygen"]["wall_layer"]["cells"]
        assert abs(d["oxygen"]["wall_layer"]["balance_relative_error"]) < 1e-10
    assert mine.keys() == theirs.keys()
    assert mine or not name.startswith("y_vein")
    for k in mine:  # to 1e-6 of the profile's scale (the far tail of a depleted vein is
        # the solver's rtol 1e-10 times c_in, i.e. not a relative match entry by entry)
        assert np.abs(mine[k] - theirs[k]).max() <= 1e-6 * np.abs(theirs[k]).max(), k
    par = d["oxygen"]["petsc"]
    assert par["ranks"] == ranks and par["flow"]["iterations"] > 0
    # (the serial path closes it to ~1e-12; a slab that misses a coupling does not)
    assert abs(par["balance_relative_error"]) < 1e-10
    # the slabs share the fluid cells evenly (the Y-vein's fluid is not even along x)
    per_layer = ref.geometry.fluid_mask().sum(axis=(1, 2))
    b = par["slabs"]
    shares = [per_layer[b[r]:b[r + 1]].sum() for r in range(ranks)]
    assert max(shares) <= 1.1 * sum(shares) / ranks, shares


@pytest.mark.parametrize("name", ["capillary", "y_vein"])
def test_a_flow_only_case_equals_scipy_on_two_ranks(tmp_path, name):
    """oxygen.enabled = false: the Stokes solve alone, its totals reduced over the ranks
    (pressure drops with and without the robots, flow rates, the branch split) as the
    scipy path's to 1e-6; oxygen null; with output on, rank 0's gathered fields.vti and
    flow_slice.png."""
    raw = {**FLOW_CASES[name], "oxygen": {"enabled": False}}
    ref = json.loads(json.dumps(run_case(case_from_dict(
        {**raw, "output": {"vtk": False, "plots": False}})).to_dict(), default=float))
    path = _write_case(tmp_path, name, raw)
    r = _mpirun(2, path, tmp_path / "out", "output.vtk=true", "output.plots=true")
    assert r.returncode == 0, r.stderr
    d = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert d["oxygen"] is None and d["grid"]["fluid_cells"] == ref["grid"]["fluid_cells"]
    for key in ("pressure_drop", "pressure_drop_empty", "flow_rate", "outflow_rate"):
        assert d["flow"][key] == pytest.approx(ref["flow"][key], rel=1e-6), key
    for branch, q in ref["flow"].get("branch_flows", {}).items():
        assert d["flow"]["branch_flows"][branch] == pytest.approx(q, rel=1e-6), branch
    assert d["flow"]["petsc"]["ranks"] == 2 and d["flow"]["petsc"]["iterations"] > 0
    for f in ("fields.vti", "fields.pvti", "fields/piece_1.vti", "flow_slice.png"):
        assert (tmp_path / "out" / f).exists(), f
    _pieces_hold_the_gathered_fields(tmp_path / "out", ("velocity", "pressure"))


def _pieces_hold_the_gathered_fields(out, names):
    """fields.pvti (every rank's own layers) against rank 0's gathered fields.vti."""
    import pyvista as pv

    whole, parallel = pv.read(out / "fields.vti"), pv.read(out / "fields.pvti")
    assert parallel.n_cells == whole.n_cells
    for name in names:
        a = np.asarray(whole.cell_data[name])
        b = np.asarray(parallel.cell_data[name])
        assert a.shape == b.shape and np.array_equal(np.isnan(a), np.isnan(b)), name
        ok = ~np.isnan(a)
        assert np.allclose(a[ok], b[ok], rtol=1e-12, atol=1e-12 * np.abs(a[ok]).max()), name


@pytest.mark.parametrize("what", ["study", "scipy case", "loop"])
def test_what_mpiexec_would_run_once_per_rank_is_refused(tmp_path, root, what):
    """Under mpiexec -n 2 a study (a Dask cluster per rank), a case on the scipy backend
    (solved and written twice) and the other commands exit 2 on every rank, naming what to
    change, before writing anything."""
    path = _write_case(tmp_path, "sphere_in_box", CASES["sphere_in_box"])
    out = tmp_path / "out"
    if what == "loop":
        cmd = ["loop", str(root / "cases" / "circulation.toml"), "--out", str(out)]
        key = "loop: runs in one process"
    else:
        if what == "study":
            path.write_text(path.read_text() + '[sweep]\n"grid.spacing" = [2.5e-7, 2e-7]\n')
        cmd = ["run", str(path), "--out", str(out)]
        key = "sweep: a study runs its points on Dask" if what == "study" else \
            "solver.backend: 'scipy' under mpiexec"
    r = subprocess.run([MPIEXEC, "--allow-run-as-root", "--oversubscribe", "-n", "2",
                        sys.executable, "-m", "fvsolver", *cmd], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert key in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()


@pytest.mark.parametrize("key", ["solver.maxiter=1", "flow.maxiter=1"])
def test_a_flow_case_that_does_not_converge_exits_3_on_two_ranks(tmp_path, key):
    path = _write_case(tmp_path, "y_vein", FLOW_CASES["y_vein"])
    r = _mpirun(2, path, tmp_path / "out", key, timeout=120)
    assert r.returncode == 3, (r.returncode, r.stderr)
    assert "did not converge" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "out" / "summary.json").exists()


def test_losing_a_rank_ends_the_run_without_a_hang(tmp_path):
    """SIGKILL one of two ranks mid-run: mpiexec ends the other, exits non-zero, nothing is
    written as valid."""
    import os
    import signal
    import time

    import psutil

    raw = {"geometry": {"kind": "sphere_in_box", "size": 16e-6}, "grid": {"spacing": 0.2e-6}}
    path = _write_case(tmp_path, "sphere_in_box", raw)
    cmd = [MPIEXEC, "--allow-run-as-root", "--oversubscribe", "-n", "2", sys.executable,
           "-m", "fvsolver", "run", str(path), "--out", str(tmp_path / "out"), "--quiet",
           "--set", 'solver.backend="petsc"']
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        ranks = []
        deadline = time.monotonic() + 60
        while len(ranks) < 2 and time.monotonic() < deadline:
            time.sleep(0.2)
            ranks = [p for p in psutil.Process(proc.pid).children(recursive=True)
                     if "fvsolver" in " ".join(p.cmdline())]
        assert len(ranks) == 2, "the two ranks did not start"
        time.sleep(2.0)  # inside the solve
        victim = next(p for p in ranks
                      if p.environ().get("OMPI_COMM_WORLD_RANK") == "1")
        os.kill(victim.pid, signal.SIGKILL)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode != 0
    assert not (tmp_path / "out" / "summary.json").exists()

    def alive():
        out = []
        for p in ranks:
            try:
                if p.is_running() and p.status() not in (psutil.STATUS_ZOMBIE,
                                                         psutil.STATUS_DEAD):
                    out.append(p)
            except psutil.NoSuchProcess:
                pass
        return out

    deadline = time.monotonic() + 10  # the other rank is being torn down as mpiexec exits
    while alive() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not alive(), [p.pid for p in alive()]


def test_each_rank_writes_its_piece_of_a_parallel_vti(tmp_path):
    import pyvista as pv

    path = _write_case(tmp_path, "sphere_in_box", CASES["sphere_in_box"])
    text = path.read_text().replace("vtk = false", "vtk = true")
    path.write_text(text)
    r = _mpirun(2, path, tmp_path / "out")
    assert r.returncode == 0, r.stderr
    out = tmp_path / "out"
    manifest = json.loads((out / "manifest.json").read_text())["files"]
    for f in ("fields.pvti", "fields/piece_0.vti", "fields/piece_1.vti", "fields.vti"):
        assert f in manifest and (out / f).is_file(), f
    _pieces_hold_the_gathered_fields(out, ("concentration",))
    whole, parallel = pv.read(out / "fields.vti"), pv.read(out / "fields.pvti")
    assert np.array_equal(whole.cell_data["robot"], parallel.cell_data["robot"])


STALLED_RUN = """
import json, sys
import fvsolver.oxygen.iteration as it
from fvsolver.case import case_from_dict
from fvsolver.pipeline import run_case
it.STALL_STEP, it.TAIL_BELOW = 2.0, 1.0  # switch at the first step
raw = json.loads(sys.argv[1])
print(json.dumps(run_case(case_from_dict(raw)).to_dict()["oxygen"], default=float))
"""


def test_deferred_correction_that_stalls_goes_on_by_newton_to_the_same_solution(tmp_path):
    """Forced to switch at its first step (as it does when it stalls), the backend's
    deferred correction goes on with Newton on the limited flux (one rank, in a child
    process: PETSc initialised in this one would spoil the mpiexec runs after it) and
    reaches the serial solution."""
    raw = {"geometry": {"kind": "y_vein", "half_domain": True},
           "grid": {"spacing": 0.3e-3}, "population": {"strategy": "wall_avoid"},
           "output": {"vtk": False, "plots": False}}
    ref = run_case(case_from_dict(raw)).to_dict()["oxygen"]
    r = subprocess.run([sys.executable, "-c", STALLED_RUN,
                        json.dumps({**raw, "solver": {"backend": "petsc"}})],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    par = got["petsc"]
    assert par["method"] == "deferred-correction+gmres"
    assert len(par["history"]) < len(ref["newton_residuals"])  # one deferred step, then Newton
    for key in ("wall", "cup_mixed"):
        a, b = np.asarray(got["profiles"][key]["c"]), np.asarray(ref["profiles"][key]["c"])
        assert np.abs(a - b).max() <= 1e-8 * np.abs(b).max(), key
    assert got["total_uptake"] == pytest.approx(ref["total_uptake"], rel=1e-8)
    assert abs(par["balance_relative_error"]) < 1e-8


def test_fields_too_large_for_rank_0_are_not_gathered(tmp_path):
    """With a memory limit that holds the ranks but not the gathered grid on rank 0, the run
    writes summary.json (the same numbers) and the pieces of fields.pvti, not fields.vti."""
    from fvsolver.petsc_backend import gather_fits
    from fvsolver.resources import BASE, estimate_rank_memory

    raw = {"geometry": {"kind": "sphere_in_box", "size": 16e-6},
           "grid": {"spacing": 0.25e-6}}
    case = case_from_dict({**raw, "solver": {"backend": "petsc"}})
    grid = case.geometry.grid(case)
    ranks_need = 2 * estimate_rank_memory(case, grid, 2)
    gather_need = gather_fits(case, grid, 1)[1]
    assert ranks_need < 2 * gather_need  # (the estimates leave room for the test)
    limit = (ranks_need + 2 * gather_need) // 2
    assert limit > 2 * BASE
    path = _write_case(tmp_path, "sphere_in_box", raw)
    path.write_text(path.read_text().replace("vtk = false", "vtk = true"))
    full = _mpirun(2, path, tmp_path / "full")
    assert full.returncode == 0, full.stderr
    r = subprocess.run(
        [MPIEXEC, "--allow-run-as-root", "--oversubscribe", "-n", "2", sys.executable, "-m",
         "fvsolver", "run", str(path), "--out", str(tmp_path / "out"),
         "--max-memory", str(limit), "--set", 'solver.backend="petsc"'],
        capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "need the whole grid on rank 0" in r.stderr + r.stdout
    out = tmp_path / "out"
    files = json.loads((out / "manifest.json").read_text())["files"]
    assert "fields.vti" not in files and not (out / "fields.vti").exists()
    assert {"fields.pvti", "fields/piece_0.vti", "fields/piece_1.vti"} <= set(files)
    a = json.loads((out / "summary.json").read_text())["oxygen"]
    b = json.loads((tmp_path / "full" / "summary.json").read_text())["oxygen"]
    assert [x["uptake"] for x in a["robots"]] == pytest.approx(
        [x["uptake"] for x in b["robots"]], rel=1e-10)


def test_a_foreign_output_folder_ends_every_rank_with_exit_2(tmp_path):
    """Rank 0 alone checks and claims the folder; its refusal ends the other ranks too
    (none checks it itself: it could see rank 0's claim in progress)."""
    path = _write_case(tmp_path, "sphere_in_box", CASES["sphere_in_box"])
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    r = _mpirun(2, path, out, timeout=120)
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "notes.txt" in r.stderr and "Traceback" not in r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


def test_a_petsc_study_solves_stokes_once_per_geometry_and_reuses_a_serial_one(tmp_path):
    """A study on the PETSc backend shares one Stokes solve among the speeds of a geometry
    (the second point's flow is the first's scaled), agrees with the scipy study to 1e-6,
    and a serial study rerun on the PETSc backend is reused point for point (the backend is
    not part of the case hash)."""
    raw = {"geometry": {"kind": "capillary", "length": 8e-6}, "robots": {"count": 0},
           "population": {"count": 1e12}, "grid": {"spacing": 0.5e-6}}
    path = _write_case(tmp_path, "speeds", raw)
    path.write_text(path.read_text() + '[sweep]\n"flow.mean_speed" = [1e-3, 2e-3]\n')

    def study(out, *sets):
        cmd = [sys.executable, "-m", "fvsolver", "run", str(path), "--out", str(out),
               "--quiet", "--jobs", "1", *(a for s in sets for a in ("--set", s))]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr
        return json.loads((out / "study.json").read_text())

    def points(out):
        return [json.loads(p.read_text()) for p in sorted((out / "runs").glob("*/summary.json"))]

    petsc = study(tmp_path / "petsc", 'solver.backend="petsc"')
    assert (petsc["computed"], petsc["stokes_solves"]) == (2, 1)
    got = points(tmp_path / "petsc")
    assert got[0]["case"]["solver"]["backend"] == "petsc"
    assert sum("scaled_from_mean_speed" in d["flow"] for d in got) == 1
    serial = study(tmp_path / "serial")
    assert (serial["computed"], serial["stokes_solves"]) == (2, 1)
    for a, b in zip(points(tmp_path / "serial"), got):
        assert b["flow"]["pressure_drop"] == pytest.approx(a["flow"]["pressure_drop"], rel=1e-6)
        assert b["oxygen"]["volumetric_sink"] == pytest.approx(a["oxygen"]["volumetric_sink"],
                                                               rel=1e-6)
    again = study(tmp_path / "serial", 'solver.backend="petsc"')
    assert (again["computed"], again["reused"]) == (0, 2)
