"""Every command guarded like `run` (issue: reliability, second round), through the command
line: exit 2 with one line naming the key, no traceback, nothing written."""

import os
import subprocess
import sys
import time

import pytest

from fvsolver.errors import GeometryError
from fvsolver.io.outdir import STAGING_PREFIX, OutputFolder

CASE = ["--set", "geometry.length=8e-6", "--set", "robots.count=0",
        "--set", "grid.spacing=0.5e-6", "--set", "output.vtk=false",
        "--set", "output.plots=false"]


def _fvsolver(root, *args):
    return subprocess.run([sys.executable, "-m", "fvsolver", *args], cwd=root,
                          capture_output=True, text=True, timeout=300)


def _refused(r, key):
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert lines[0].startswith(f"fvsolver: error: {key}"), lines[0]


def _dead_pid():
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_an_include_cycle_is_refused_naming_include(root, tmp_path):
    (tmp_path / "a.toml").write_text('include = "b.toml"\nname = "a"\n')
    (tmp_path / "b.toml").write_text('include = "a.toml"\n')
    out = tmp_path / "out"
    r = _fvsolver(root, "run", str(tmp_path / "a.toml"), "--out", str(out))
    _refused(r, "include")
    assert "a.toml -> b.toml -> a.toml" in r.stderr and not out.exists()
    (tmp_path / "gone.toml").write_text('include = "nonexistent.toml"\n')
    r = _fvsolver(root, "run", str(tmp_path / "gone.toml"), "--out", str(out))
    _refused(r, "include")
    assert "nonexistent.toml (included by" in r.stderr and not out.exists()
    (tmp_path / "self.toml").write_text('include = "self.toml"\n')
    _refused(_fvsolver(root, "run", str(tmp_path / "self.toml"), "--out", str(out)),
             "include")


@pytest.mark.slow
@pytest.mark.parametrize("command", [["validate", "--quick"], ["bench", "--quick"]])
def test_validate_and_bench_check_their_folder_before_any_work(root, tmp_path, command):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    theirs = tmp_path / "theirs"
    theirs.mkdir()
    (theirs / "notes.txt").write_text("mine")
    for out in (a_file, a_file / "below", theirs, "/", "/proc/fvsolver-probe"):
        r = _fvsolver(root, *command, "--out", str(out), "--quiet")
        _refused(r, "--out")
        assert "checks passed" not in r.stdout and "machine reference" not in r.stdout
    assert sorted(p.name for p in theirs.iterdir()) == ["notes.txt"]
    assert not os.path.exists("/summary.json") and not os.path.exists("/bench.json")


def test_a_second_writer_is_refused_at_once_naming_the_holder(root, tmp_path):
    out = tmp_path / "run"
    lock = OutputFolder(out).lock_path
    lock.parent.mkdir(parents=True, exist_ok=True)
    lock.write_text(f"{os.getpid()} {out}\n")  # a live holder: this test's process
    try:
        r = _fvsolver(root, "run", "cases/capillary.toml", "--out", str(out), *CASE)
        _refused(r, "--out")
        assert f"pid {os.getpid()}" in r.stderr and not out.exists()
        lock.write_text(f"{_dead_pid()} {out}\n")  # a killed run's lock is taken over
        r = _fvsolver(root, "run", "cases/capillary.toml", "--out", str(out), *CASE,
                      "--quiet")
        assert r.returncode == 0, r.stderr
        assert (out / "summary.json").is_file() and not lock.exists()
    finally:
        lock.unlink(missing_ok=True)


def test_two_runs_into_one_folder_at_once_one_refused_the_other_complete(root, tmp_path):
    out = tmp_path / "run"
    args = [sys.executable, "-m", "fvsolver", "run", "cases/capillary.toml", "--out",
            str(out), *CASE, "--quiet"]
    procs = [subprocess.Popen(args, cwd=root, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    results = [(p.wait(timeout=300), p.stderr.read()) for p in procs]
    for p in procs:
        p.stdout.close()
        p.stderr.close()
    codes = sorted(c for c, _ in results)
    assert codes in ([0, 0], [0, 2]), results  # (the first may finish before the second)
    if codes == [0, 2]:
        assert "being written by another fvsolver process" in \
            next(e for c, e in results if c == 2)
    assert (out / "summary.json").is_file() and not list(out.glob(STAGING_PREFIX + "*"))


def test_a_run_refused_after_claiming_a_new_folder_leaves_nothing(root, tmp_path):
    out = tmp_path / "new"
    r = _fvsolver(root, "run", "cases/capillary.toml", "--out", str(out), *CASE,
                  "--set", "robots.count=1", "--set", "robots.radius=5e-6")
    _refused(r, "robots.radius")
    assert not out.exists()


def test_publish_removes_a_killed_runs_staging_but_not_a_live_ones(tmp_path):
    out = tmp_path / "run"
    OutputFolder(out).publish({"name": "t"}, lambda staging: [])
    live = out / f"{STAGING_PREFIX}{os.getpid() + 0}"
    other_live = out / f"{STAGING_PREFIX}{os.getppid()}"
    dead = out / f"{STAGING_PREFIX}{_dead_pid()}"
    for d in (other_live, dead):
        d.mkdir()
        (d / "summary.json").write_text("{}")
    OutputFolder(out).publish({"name": "t"}, lambda staging: [])
    assert other_live.is_dir() and not dead.exists() and not live.exists()


def test_a_folder_that_cannot_take_a_file_is_refused(tmp_path):
    from fvsolver.errors import CaseError

    with pytest.raises(CaseError, match="cannot write"):
        OutputFolder("/proc/fvsolver-probe/run")


@pytest.mark.parametrize("option", [["--jobs", "2"], ["--scheduler", "tcp://127.0.0.1:1"]])
def test_study_options_on_one_run_are_refused(root, tmp_path, option):
    r = _fvsolver(root, "run", "cases/capillary.toml", "--out", str(tmp_path / "o"), *CASE,
                  *option)
    _refused(r, option[0])
    assert not (tmp_path / "o").exists()


def test_jobs_are_capped_at_the_tasks_and_cores(caplog):
    from fvsolver.cluster import local_workers
    from fvsolver.errors import CaseError

    cores = os.cpu_count() or 1
    assert local_workers(None, 100) == cores and local_workers(None, 1) == 1
    assert local_workers(1000, 2) == min(2, cores)
    assert "--jobs 1000" in caplog.text
    with pytest.raises(CaseError, match="--jobs"):
        local_workers(0, 5)


def test_local_workers_are_no_more_than_fit_in_memory(caplog):
    """Each worker holds a point (the largest's estimate) beside a Dask worker's own memory,
    with the driver's: a limit for one such worker runs one, said once."""
    from fvsolver.cluster import DRIVER_MEMORY, WORKER_MEMORY, local_workers

    cores = os.cpu_count() or 1
    one = int(DRIVER_MEMORY + 1.5 * (1e9 + WORKER_MEMORY))
    assert local_workers(None, 100, int(1e9), one) == 1
    assert "memory: " in caplog.text and "running 1" in caplog.text
    assert local_workers(None, 100, int(1e9), 100 * one) == cores
    assert local_workers(None, 100, 0, 1) == cores  # no estimate (a scheduler's cluster)


def test_a_long_study_is_announced_with_its_estimated_time(root, caplog):
    """The 10 000-point sweep of the probes (~31 h) started without a word: one point of
    the default capillary is estimated at 1.1 s of oxygen (1.4e5 cells; measured 0.6-0.9
    s), so 10 000 points sharing one flow on 2 workers are estimated at 1.5 h, with a
    warning; the shipped 56-point study at a minute (measured 65 s), without one."""
    import logging

    from fvsolver.case import load_case
    from fvsolver.pipeline import flow_key
    from fvsolver.study import _say_how_long, plan

    point = plan(load_case(root / "cases" / "capillary.toml",
                           {"sweep": {"flow.mean_speed": [1e-3]}}))[0]
    with caplog.at_level(logging.INFO):
        _say_how_long({"g": [point] * 10000}, {}, 2, "2 local workers")
    warned = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warned) == 1 and " h on 2 local workers" in warned[0].getMessage()
    assert "resumes" in warned[0].getMessage()
    caplog.clear()
    points = plan(load_case(root / "cases" / "capillary_theta.toml"))
    groups = {}
    for p in points:
        groups.setdefault(flow_key(p.case), []).append(p)
    with caplog.at_level(logging.INFO):
        _say_how_long(groups, {}, 2, "2 local workers")
    (record,) = caplog.records
    assert record.levelno == logging.INFO and record.getMessage().endswith((" s", " min"))


@pytest.mark.slow
def test_a_study_runs_as_many_workers_as_fit_in_its_memory_limit(root, tmp_path):
    """--jobs 2 under a --max-memory that holds the largest point once: one worker, said."""
    out = tmp_path / "study"
    r = _fvsolver(root, "run", "cases/capillary.toml", *CASE, "--set",
                  'sweep."flow.mean_speed"=[2e-4, 1e-3]', "--jobs", "2", "--max-memory",
                  "700M", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "fit in the limit" in r.stderr and "running 1" in r.stderr
    assert "on 1 local worker" in r.stderr


@pytest.mark.parametrize("count", ["100000000", "1000000000000000000000000000000"])
def test_more_robots_than_the_vessel_holds_are_refused_before_any_allocation(root, tmp_path,
                                                                            count):
    out = tmp_path / "o"
    r = _fvsolver(root, "run", "cases/capillary.toml", "--out", str(out), "--set",
                  f"robots.count={count}")
    _refused(r, "robots.count")
    assert "at most" in r.stderr and not out.exists()


def test_an_out_of_memory_error_names_where_it_was_allocated():
    from fvsolver.cli_report import where_raised as _where

    def allocate():
        raise MemoryError

    try:
        allocate()
    except MemoryError as err:
        assert _where(err) == "(outside fvsolver's code)"  # this test's own frame
    import numpy as np

    from fvsolver.petsc_backend.comm import balance_layers

    with pytest.raises(ValueError) as info:
        balance_layers(np.ones(3), 4)
    assert _where(info.value) == "in balance_layers (fvsolver.petsc_backend.comm)"


def test_a_speed_far_past_the_stokes_regime_is_refused_and_one_past_it_warned(root,
                                                                              tmp_path):
    out = tmp_path / "o"
    r = _fvsolver(root, "run", "cases/capillary.toml", "--out", str(out),
                  "--set", "flow.mean_speed=1e6")
    _refused(r, "flow.mean_speed")
    assert "Reynolds number" in r.stderr and not out.exists()
    from fvsolver import load_case
    from fvsolver.resources import check_flow_regime

    vein = load_case(root / "cases" / "straight_vein.toml")
    assert 1 < check_flow_regime(vein, 2e-3) < 10  # the paper's vein: no warning
    fast = load_case(root / "cases" / "straight_vein.toml", {"flow.mean_speed": 0.05})
    import logging

    class Seen(logging.Handler):
        messages = []

        def emit(self, record):
            self.messages.append(record.getMessage())

    h = Seen()
    logging.getLogger("fvsolver.resources").addHandler(h)
    try:
        assert check_flow_regime(fast, 2e-3) > 10
    finally:
        logging.getLogger("fvsolver.resources").removeHandler(h)
    assert any("Reynolds number" in m for m in h.messages)


def test_a_surface_of_two_separate_bodies_is_refused(tmp_path):
    import trimesh

    from fvsolver.case import case_from_dict
    from fvsolver.errors import GeometryError
    from fvsolver.geometry import build_geometry

    a = trimesh.creation.cylinder(radius=1e-3, height=6e-3)
    b = a.copy()
    b.apply_translation((0.5e-3, 0, 0))  # two overlapping closed tubes in one file
    path = tmp_path / "two.stl"
    trimesh.util.concatenate([a, b]).export(path)
    with pytest.raises(GeometryError, match="2 separate surfaces") as err:
        build_geometry(case_from_dict({"geometry": {"kind": "stl", "path": str(path)},
                                       "grid": {"spacing": 0.25e-3}}))
    assert err.value.key == "geometry.path"


@pytest.mark.slow
def test_a_self_intersecting_surface_of_one_body_is_refused(tmp_path):
    """Two overlapping closed tubes sharing a vertex: one body, watertight, but the overlap
    enclosed twice; refused naming geometry.path.  The tubes apart (no overlap) pass."""
    import trimesh

    from fvsolver.geometry.stl import _check_simple

    a = trimesh.creation.cylinder(radius=1e-3, height=6e-3, sections=64)

    def glued(shift):
        b = a.copy()
        b.apply_translation((shift, 0, 0))
        m = trimesh.util.concatenate([a, b])
        v = m.vertices.copy()
        v[len(a.vertices)] = v[0]  # one vertex shared: a single connected body
        return trimesh.Trimesh(v, m.faces, process=True)

    for shift in (0.5e-3, 1.9e-3):  # overlaps of 75 % and 5 % of the width
        m = glued(shift)
        assert m.body_count == 1 and m.is_watertight
        with pytest.raises(GeometryError, match="self-intersecting") as err:
            _check_simple(m, "x.stl")
        assert err.value.key == "geometry.path"
    _check_simple(a, "a.stl")
    _check_simple(trimesh.creation.icosphere(4, 1e-3), "s.stl")
    glued(0.5e-3).export(tmp_path / "glued.stl")  # through the command line
    (tmp_path / "glued.toml").write_text('[geometry]\nkind = "stl"\npath = "glued.stl"\n'
                                         '[grid]\nspacing = 0.25e-3\n')
    r = _fvsolver(tmp_path, "run", "glued.toml", "--out", str(tmp_path / "o"))
    _refused(r, "geometry.path")
    assert "self-intersecting" in r.stderr and not (tmp_path / "o").exists()


SWEEP = [*CASE, "--set", 'sweep."flow.mean_speed"=[1e-3, 2e-3]']


@pytest.mark.parametrize("address", ["not an address", "tcp://host", "tcp://h:99999",
                                     "http://127.0.0.1:8786/x"])
def test_a_malformed_scheduler_address_is_refused(root, tmp_path, address):
    out = tmp_path / "o"
    r = _fvsolver(root, "run", "cases/capillary.toml", "--out", str(out), *SWEEP,
                  "--scheduler", address)
    _refused(r, "--scheduler")
    assert "not a scheduler address" in r.stderr and not out.exists()


@pytest.mark.slow
def test_a_server_that_is_not_dask_is_given_up_in_bounded_time(root, tmp_path):
    """Something listens and accepts but never speaks Dask's protocol: refused naming
    --scheduler within the connect bound, not a hang."""
    import socket
    import threading

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen()
    held = []
    stop = threading.Event()

    def accept():
        server.settimeout(0.5)
        while not stop.is_set():
            try:
                held.append(server.accept()[0])  # accepted, never answered
            except OSError:
                pass

    t = threading.Thread(target=accept, daemon=True)
    t.start()
    try:
        t0 = time.monotonic()
        r = _fvsolver(root, "run", "cases/capillary.toml", "--out", str(tmp_path / "o"),
                      *SWEEP, "--quiet",
                      "--scheduler", f"tcp://127.0.0.1:{server.getsockname()[1]}")
        took = time.monotonic() - t0
    finally:
        stop.set()
        t.join()
        for c in held:
            c.close()
        server.close()
    _refused(r, "--scheduler")
    assert took < 60, took


def test_a_server_answering_in_another_protocol_is_one_line_without_quiet(root, tmp_path):
    """An HTTP server where the scheduler should be: its bytes read as a Dask frame length
    (exabytes); refused in one line naming --scheduler, and the study's plan is not said
    before it (it is said once the cluster answers)."""
    import socket
    import threading

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen()

    def answer():
        try:
            c, _ = server.accept()
            c.sendall(b"HTTP/1.0 200 OK\r\n\r\nhello\r\n")
            time.sleep(2)
            c.close()
        except OSError:
            pass

    threading.Thread(target=answer, daemon=True).start()
    try:
        r = _fvsolver(root, "run", "cases/capillary.toml", "--out", str(tmp_path / "o"),
                      *SWEEP, "--scheduler", f"tcp://127.0.0.1:{server.getsockname()[1]}")
    finally:
        server.close()
    _refused(r, "--scheduler")
    assert "not a Dask scheduler" in r.stderr and "EiB" not in r.stderr


def test_a_refused_case_says_nothing_before_its_error(root, tmp_path):
    """A spacing that is fitted to the length and then too coarse for the robots: the one
    error line, not the fitted spacing's note before it (said only once a build succeeds)."""
    r = _fvsolver(root, "run", "cases/capillary.toml", "--out", str(tmp_path / "o"),
                  "--set", "grid.spacing=1e-5")
    _refused(r, "grid.spacing")
    assert "voxels per radius" in r.stderr


def test_a_quoted_dotted_key_on_the_command_line_names_its_own_key(root, tmp_path):
    """--set 'optimize.variables."robots.theta_deg"=[90, 0]': the quoted part is one key (it
    was split at its dot), and the bad bounds are named as the optimiser's key (they were
    blamed on the case's sweep)."""
    out = tmp_path / "o"
    r = _fvsolver(root, "optimize", "cases/capillary_optimize.toml", "--set",
                  'optimize.variables."robots.theta_deg"=[90, 0]', "--out", str(out))
    _refused(r, "optimize.variables.robots.theta_deg")
    assert "low < high" in r.stderr and not out.exists()
    r = _fvsolver(root, "optimize", "cases/capillary_optimize.toml", "--set",
                  'optimize.variables."robots.theta_deg=[90, 0]', "--out", str(out))
    _refused(r, "--set")


@pytest.mark.parametrize("option, value", [("--backend", "cuda"), ("--workers", "0")])
def test_a_bad_run_option_is_named_as_typed(root, tmp_path, option, value):
    out = tmp_path / "o"
    r = _fvsolver(root, "run", "cases/capillary.toml", "--out", str(out), option, value)
    _refused(r, option)
    assert not out.exists()
