"""Studies on dask.distributed: the same numbers however they run, resumable, failures kept."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

pytestmark = pytest.mark.slow

TINY = ["run", "cases/capillary.toml", "--set", "geometry.length=12e-6", "--set",
        "robots.count=2", "--set", "output.vtk=false", "--set", "output.plots=false",
        "--set", 'sweep."robots.theta_deg"=[0, 180]',
        "--set", 'sweep."flow.mean_speed"=[2e-4, 1e-3]']


def _env(root):
    return {**os.environ, "PYTHONPATH": str(root)}


def _fvsolver(root, *args):
    return subprocess.run([sys.executable, "-m", "fvsolver", *args], cwd=root, env=_env(root),
                          capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def serial(root, tmp_path_factory):
    out = tmp_path_factory.mktemp("serial") / "study"
    proc = _fvsolver(root, *TINY, "--jobs", "1", "--out", str(out), "--quiet")
    assert proc.returncode == 0, proc.stderr
    return out


def test_one_stokes_solve_per_geometry(serial):
    study = json.loads((serial / "study.json").read_text())
    assert study == {**study, "points": 4, "computed": 4, "reused": 0, "failed": 0,
                     "stokes_solves": 2}
    fast = json.loads((serial / "runs/theta_deg=0_mean_speed=0.001/summary.json").read_text())
    slow = json.loads((serial / "runs/theta_deg=0_mean_speed=0.0002/summary.json").read_text())
    solved = [d for d in (fast, slow) if "scaled_from_mean_speed" not in d["flow"]]
    assert len(solved) == 1


def test_a_scaled_flow_is_the_flow_solved_at_that_speed():
    from fvsolver import gallery
    from fvsolver.flow import solve_flow
    from fvsolver.geometry import build_geometry

    slow, fast = (gallery.capillary_case(0.25e-6, robots=1, length=8e-6, mean_speed=u)
                  for u in (2e-4, 1e-3))
    g = build_geometry(slow)
    scaled = solve_flow(g, slow.flow).scaled_to(1e-3)
    direct = solve_flow(g, fast.flow)
    for a, b in zip(scaled.velocity_faces, direct.velocity_faces):
        assert np.abs(a - b).max() <= 1e-9 * np.abs(b).max()
    assert np.abs(scaled.pressure - direct.pressure).max() <= 1e-9 * np.abs(direct.pressure).max()
    for key in ("flow_rate", "pressure_drop", "pressure_drop_empty"):
        assert getattr(scaled, key) == pytest.approx(getattr(direct, key), rel=1e-9)
    assert scaled.summary()["scaled_from_mean_speed"] == 2e-4


def test_a_shared_oxygen_mesh_scaled_is_the_mesh_built_at_that_speed():
    """A group builds the oxygen mesh once: scaled to another speed it is the mesh built from
    the flow at that speed, and a point solved on it has the same uptakes."""
    from fvsolver import gallery
    from fvsolver.oxygen import build_mesh
    from fvsolver.pipeline import run_case, shared_stages

    slow, fast = (gallery.capillary_case(0.25e-6, robots=1, length=8e-6, mean_speed=u)
                  for u in (2e-4, 1e-3))
    geometry, flow, mesh = shared_stages(slow)
    direct = build_mesh(geometry, flow.scaled_to(1e-3))
    scaled = mesh.scaled(1e-3 / 2e-4)
    for name in ("F", "dir_F", "out_F"):
        a, b = getattr(scaled, name), getattr(direct, name)
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max(), name
    for name in ("P", "N", "UU_P", "DD_N", "inlet_face", "g", "volume"):
        np.testing.assert_array_equal(getattr(scaled, name), getattr(direct, name))
    shared = run_case(fast, given=(geometry, flow, mesh)).oxygen
    alone = run_case(fast, given=(geometry, flow, None)).oxygen
    np.testing.assert_allclose(shared.robot_uptake, alone.robot_uptake, rtol=1e-9)


def test_two_local_workers_give_the_same_csv(root, serial, tmp_path):
    proc = _fvsolver(root, *TINY, "--jobs", "2", "--out", str(tmp_path / "s"), "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "s" / "sweep.csv").read_text() == (serial / "sweep.csv").read_text()


@pytest.fixture
def cluster(root, tmp_path):
    """A Dask scheduler and two workers on 127.0.0.1, as subprocesses; torn down after."""
    dask = str(Path(sys.executable).parent / "dask")
    sched_file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", str(sched_file)],
                              env=_env(root), cwd=root, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)]
    try:
        deadline = time.time() + 60
        while not sched_file.exists() and time.time() < deadline:
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        for _ in range(2):
            procs.append(subprocess.Popen([dask, "worker", address, "--nthreads", "1",
                                           "--host", "127.0.0.1", "--no-dashboard"],
                                          env=_env(root), cwd=root, stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_a_scheduler_and_two_workers_give_the_same_csv(root, serial, tmp_path, cluster):
    proc = _fvsolver(root, *TINY, "--scheduler", cluster, "--out", str(tmp_path / "c"),
                     "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "c" / "sweep.csv").read_text() == (serial / "sweep.csv").read_text()


def test_a_killed_study_resumes_where_it_stopped(root, serial, tmp_path):
    out = tmp_path / "k"
    proc = psutil.Popen([sys.executable, "-m", "fvsolver", *TINY, "--jobs", "1", "--out",
                         str(out), "--quiet"], cwd=root, env=_env(root),
                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                        start_new_session=True)
    deadline = time.time() + 120
    while not list(out.glob("runs/*/summary.json")) and time.time() < deadline:
        assert proc.poll() is None
        time.sleep(0.05)
    kids = {k.pid for k in proc.children(recursive=True)}
    proc.kill()
    proc.wait()
    done = len(list(out.glob("runs/*/summary.json")))
    assert 1 <= done < 4
    time.sleep(2)
    alive = [p.pid for p in psutil.process_iter() if p.pid in kids
             and p.status() != psutil.STATUS_ZOMBIE]
    assert not alive, "workers of the killed study survived"
    again = _fvsolver(root, *TINY, "--jobs", "1", "--out", str(out), "--quiet")
    assert again.returncode == 0, again.stderr
    study = json.loads((out / "study.json").read_text())
    assert (study["computed"], study["reused"]) == (4 - done, done)
    assert (out / "sweep.csv").read_text() == (serial / "sweep.csv").read_text()
    assert not list(out.rglob(".*.tmp-*"))


def test_ctrl_c_ends_a_study_with_one_line_and_keeps_the_finished_points(root, tmp_path):
    """SIGINT to the whole process group, as a terminal's Ctrl-C: the driver stops the
    cluster and says one line; the workers say nothing (each printed ~20 lines of
    traceback); no process survives; the finished points are kept."""
    out = tmp_path / "c"
    # 16 points: still running when the first lands (with TINY's 4 the study could end
    # before the signal: exit 0, a finished study, seen once on a clean clone)
    many = [*TINY[:-4], "--set", 'sweep."robots.theta_deg"=[0, 30, 60, 90, 120, 150, 180, 210]',
            "--set", 'sweep."flow.mean_speed"=[2e-4, 1e-3]']
    # as from a terminal: SIGINT at its default (a test run started in the background by
    # a non-interactive shell has it ignored, and a program started so keeps ignoring it)
    proc = psutil.Popen([sys.executable, "-m", "fvsolver", *many, "--jobs", "2", "--out",
                         str(out), "--quiet"], cwd=root, env=_env(root),
                        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                        start_new_session=True,
                        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 120
    while not list(out.glob("runs/*/summary.json")) and time.time() < deadline:
        assert proc.poll() is None
        time.sleep(0.05)
    kids = {k.pid for k in proc.children(recursive=True)}
    assert len(kids) >= 2  # the workers are up
    os.killpg(proc.pid, signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert stderr.splitlines() == ["fvsolver: interrupted; finished points are kept: rerun "
                                   "the command to go on"], stderr
    assert list(out.glob("runs/*/summary.json"))
    time.sleep(2)
    alive = [p.pid for p in psutil.process_iter() if p.pid in kids
             and p.status() != psutil.STATUS_ZOMBIE]
    assert not alive, "workers of the interrupted study survived"


def test_a_failing_point_is_recorded_and_the_others_finish(root, tmp_path):
    out = tmp_path / "f"
    proc = _fvsolver(root, *TINY[:-4], "--set", 'sweep."flow.maxiter"=[2, 2000]',
                     "--jobs", "2", "--out", str(out), "--quiet")
    assert proc.returncode == 3
    assert proc.stderr.strip().splitlines()[-1].startswith("fvsolver: 1 of 2 points failed")
    rows = (out / "sweep.csv").read_text().splitlines()
    header = rows[0].split(",")
    assert "error" in header and len(rows) == 3
    failed = [r for r in rows[1:] if "ConvergenceError" in r]
    assert len(failed) == 1 and failed[0].startswith("2,")
    assert sorted(p.parent.name for p in out.glob("runs/*/summary.json")) == ["maxiter=2000"]


def test_a_partly_finished_group_gives_the_same_numbers(root, serial, tmp_path):
    """A rerun that has only the faster point of a speed group left still solves the group's
    flow at its first point's speed and scales it, as the full run did: identical CSV."""
    import shutil

    out = tmp_path / "p"
    shutil.copytree(serial, out)
    (out / "runs/theta_deg=0_mean_speed=0.001/summary.json").unlink()
    proc = _fvsolver(root, *TINY, "--jobs", "1", "--out", str(out), "--quiet")
    assert proc.returncode == 0, proc.stderr
    study = json.loads((out / "study.json").read_text())
    assert (study["computed"], study["reused"], study["stokes_solves"]) == (1, 3, 1)
    assert (out / "sweep.csv").read_text() == (serial / "sweep.csv").read_text()


def _faults_per_array():
    """Minor page faults per 4 MB temporary array, in this process."""
    import resource

    import numpy as np

    x = np.ones(1 << 19)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(50):
        x = (x + 1.0) * 0.5  # fresh temporaries of 4 MB
    return (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 50


def test_workers_reuse_freed_memory():
    """Dask starts workers with MALLOC_TRIM_THRESHOLD_=65536, under which every temporary
    array is a fresh mmap (1024 page faults per 4 MB); the worker plugin undoes that."""
    from fvsolver.cluster import client

    with client(1, None) as c:
        faults = list(c.run(_faults_per_array).values())[0]
        env = list(c.run(lambda: os.environ.get("MALLOC_TRIM_THRESHOLD_")).values())[0]
    assert env is not None  # the condition the plugin is there for is present
    assert faults < 50, f"{faults:.0f} page faults per temporary array"
