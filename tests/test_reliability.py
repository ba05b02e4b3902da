"""Bad input, interruptions and output folders, driven through the command line as a user
would: one line and exit 2 for what cannot run, nothing written, no process left behind."""

import json
import os
import signal
import subprocess
import sys
import time

import psutil
import pytest

CAPILLARY = ["run", "cases/capillary.toml"]
SMALL = ["--set", "geometry.length=6e-6", "--set", "robots.count=1",
         "--set", "robots.layout='explicit'", "--set", "robots.centers=[[2.9e-6, 0, 3e-6]]",
         "--set", "output.plots=false"]


def _fvsolver(root, *args, **kw):
    return subprocess.run([sys.executable, "-m", "fvsolver", *args], cwd=root,
                          capture_output=True, text=True, timeout=300, **kw)


@pytest.fixture(scope="module")
def stl_files(tmp_path_factory):
    """A capillary lumen written in micrometres instead of metres, and a file that is no STL."""
    import trimesh

    from fvsolver.case import case_from_dict
    from fvsolver.geometry import build_geometry
    from fvsolver.geometry.surface import surface_mesh

    d = tmp_path_factory.mktemp("stl")
    g = build_geometry(case_from_dict({"robots": {"count": 0}, "grid": {"spacing": 0.5e-6},
                                       "geometry": {"length": 8e-6}}))
    mesh = surface_mesh(g)
    mesh.apply_scale(1e6)
    mesh.export(d / "micrometres.stl")
    (d / "garbage.stl").write_text("this is not a surface\n")
    assert isinstance(trimesh.load(d / "micrometres.stl"), trimesh.Trimesh)
    return d


def _probes(tmp, stl):
    bad_toml = tmp / "latin1.toml"
    bad_toml.write_bytes('name = "caf\xe9"\n'.encode("latin-1"))
    a_file = tmp / "a_file"
    a_file.write_text("x")
    stl_toml = tmp / "lumen.toml"
    stl_toml.write_text('[geometry]\nkind = "stl"\n[grid]\nspacing = 0.5e-6\n')
    stl_case = ["run", str(stl_toml)]
    return {
        "spacing 1e-8": (CAPILLARY + ["--set", "grid.spacing=1e-8"], "grid.spacing"),
        "spacing 1e-9": (CAPILLARY + ["--set", "grid.spacing=1e-9"], "grid.spacing"),
        "tiny memory limit": (CAPILLARY + ["--max-memory", "100M"], "grid.spacing"),
        "bad memory limit": (CAPILLARY + ["--max-memory", "lots"], "--max-memory"),
        "STL in micrometres": (stl_case + ["--set", f"geometry.path='{stl}/micrometres.stl'"],
                               None),
        "STL garbage": (stl_case + ["--set", f"geometry.path='{stl}/garbage.stl'"],
                        "geometry.path"),
        "--out is a file": (CAPILLARY + ["--out", str(a_file)], "--out"),
        "--out under a file": (CAPILLARY + ["--out", str(a_file / "x")], "--out"),
        "case not UTF-8": (["run", str(bad_toml)], "case"),
        "case is a folder": (["run", str(tmp)], "case"),
        "Y-vein branches flat": (["run", "cases/y_vein.toml", "--set",
                                  "geometry.branch_angles_deg=[89.9, 89.9]"],
                                 "geometry.branch_angles_deg"),
        "Y-vein branches coincide": (["run", "cases/y_vein.toml", "--set",
                                      "geometry.branch_angles_deg=[0.001, 0.001]"],
                                     "geometry.branch_angles_deg"),
    }


@pytest.mark.slow  # minutes of the fast tier: the full suite runs it
def test_probe_battery(root, tmp_path, stl_files):
    rows = []
    for name, (args, key) in _probes(tmp_path, stl_files).items():
        out = tmp_path / f"out_{len(rows)}"
        if "--out" not in args:
            args = args + ["--out", str(out)]
        proc = _fvsolver(root, *args)
        lines = proc.stderr.strip().splitlines()
        rows.append((name, proc.returncode, lines[:1]))
        assert proc.returncode == 2, (name, proc.stderr)
        assert len(lines) == 1 and "Traceback" not in proc.stderr, (name, proc.stderr)
        if key is None:  # the STL in micrometres: its key is the file
            key = "geometry.path"
            assert "spans" in lines[0] and "metres" in lines[0]
        assert lines[0].startswith(f"fvsolver: error: {key}:"), (name, lines[0])
        assert "np.float" not in lines[0]
        assert not out.exists(), name
    assert (tmp_path / "a_file").read_text() == "x"


def test_an_impossible_grid_is_refused_fast_and_small(root, tmp_path):
    # "fast" means before any grid-sized work: the peak memory says so; the time bound only
    # guards against a hang (a timing belongs to the bench, and this machine's speed drifts)
    proc = psutil.Popen([sys.executable, "-m", "fvsolver", *CAPILLARY, "--set",
                         "grid.spacing=1e-8", "--out", str(tmp_path / "o")], cwd=root,
                        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0, peak = time.perf_counter(), 0
    while proc.poll() is None:
        try:
            peak = max(peak, proc.memory_info().rss)
        except psutil.Error:
            break
        time.sleep(0.02)
    _, err = proc.communicate()
    assert proc.returncode == 2 and time.perf_counter() - t0 < 60
    assert peak < 1e9  # 2.2e9 box cells were never allocated
    # 800 x 800 x 3400 box cells at resources.STOKES bytes each, plus resources.BASE
    from fvsolver.resources import BASE, STOKES, gb

    assert f"estimated {gb(BASE + 800 * 800 * 3400 * STOKES)} of memory" in err


def test_a_foreign_folder_is_refused_unless_forced(root, tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    proc = _fvsolver(root, *CAPILLARY, *SMALL, "--out", str(out), "--quiet")
    assert proc.returncode == 2 and proc.stderr.startswith("fvsolver: error: --out:")
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    proc = _fvsolver(root, *CAPILLARY, *SMALL, "--out", str(out), "--quiet", "--force")
    assert proc.returncode == 0, proc.stderr
    assert (out / "notes.txt").read_text() == "keep me"
    assert "notes.txt" not in json.loads((out / "manifest.json").read_text())["files"]


def _listing(folder):
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file())


@pytest.mark.slow  # minutes of the fast tier: the full suite runs it
def test_a_second_run_replaces_what_the_first_wrote(root, tmp_path):
    out = tmp_path / "run"
    first = _fvsolver(root, *CAPILLARY, *SMALL, "--set", "output.plots=true", "--out",
                      str(out), "--quiet")
    assert first.returncode == 0, first.stderr
    assert _listing(out) == ["concentration_slice.png", "fields.vti", "flow_slice.png",
                             "manifest.json", "summary.json"]
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (out / f".fvsolver-staging-{dead.pid}").mkdir()  # left by a killed run (its pid gone)
    second = _fvsolver(root, *CAPILLARY, *SMALL, "--set", "robots.theta_deg=180",
                       "--set", "output.vtk=false", "--out", str(out), "--quiet")
    assert second.returncode == 0 and second.stdout == ""
    manifest = json.loads((out / "manifest.json").read_text())
    assert _listing(out) == sorted(manifest["files"] + ["manifest.json"]) == \
        ["manifest.json", "summary.json"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["case"]["robots"]["theta_deg"] == 180
    assert not list(out.glob(".fvsolver-staging-*"))


def _start_run(root, tmp_path):
    """A run with its two multigrid helpers up (returns the psutil process)."""
    proc = psutil.Popen([sys.executable, "-m", "fvsolver", *CAPILLARY, "--set",
                         "grid.spacing=0.2e-6", "--out", str(tmp_path / "o"), "--quiet"],
                        cwd=root, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                        start_new_session=True)
    deadline = time.time() + 60
    while time.time() < deadline:
        kids = proc.children(recursive=True)
        if len(kids) >= 2:
            return proc, kids
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    raise AssertionError("the helpers never started")


def _survivors(pgid, pids):
    alive = []
    for p in psutil.process_iter(["pid", "ppid"]):
        try:
            if p.pid in pids or os.getpgid(p.pid) == pgid:
                if p.status() != psutil.STATUS_ZOMBIE:
                    alive.append(p.pid)
        except (psutil.Error, ProcessLookupError):
            continue
    return alive


@pytest.mark.parametrize("sig, code", [(signal.SIGKILL, -9), (signal.SIGTERM, 143)])
def test_no_process_of_a_killed_run_survives(root, tmp_path, sig, code):
    proc, kids = _start_run(root, tmp_path)
    pids = {proc.pid} | {k.pid for k in kids}
    pgid = os.getpgid(proc.pid)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == code
    if sig == signal.SIGTERM:
        assert err.strip().splitlines()[-1] == \
            "fvsolver: terminated (SIGTERM); no results written"
        assert "Traceback" not in err
    deadline = time.time() + 10
    while _survivors(pgid, pids) and time.time() < deadline:
        time.sleep(0.1)
    assert not _survivors(pgid, pids)
    assert not (tmp_path / "o").exists()


def test_the_petsc_backend_is_checked_per_rank_and_per_machine(root, monkeypatch):
    """The half Y-vein at 12.5 um: refused on one machine's ranks, accepted when the MPI
    launcher spreads 20 ranks over machines, 2 on each; the estimate falls with the ranks."""
    import pytest

    from fvsolver import load_case
    from fvsolver.errors import CaseError
    from fvsolver.resources import check_resources, estimate_rank_memory

    case = load_case(root / "cases" / "y_vein.toml",
                     {"grid.spacing": 12.5e-6, "geometry.half_domain": True,
                      "solver.backend": "petsc"})
    limit = 19 * 10**9
    for size, local in ((1, 1), (2, 2), (20, 20)):
        monkeypatch.setenv("OMPI_COMM_WORLD_SIZE", str(size))
        monkeypatch.setenv("OMPI_COMM_WORLD_LOCAL_SIZE", str(local))
        with pytest.raises(CaseError, match="grid.spacing"):
            check_resources(case, limit)
    monkeypatch.setenv("OMPI_COMM_WORLD_SIZE", "20")
    monkeypatch.setenv("OMPI_COMM_WORLD_LOCAL_SIZE", "2")
    need, _ = check_resources(case, limit)
    grid = case.geometry.grid(case)
    assert need == 2 * estimate_rank_memory(case, grid, 20) <= limit
    assert estimate_rank_memory(case, grid, 4) < estimate_rank_memory(case, grid, 2) / 1.9
