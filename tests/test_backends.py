"""The registry of backends and modes (fvsolver.backends): a backend is one registration,
run_case runs it end to end, and a case's backend is not part of its hash."""

import time

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from fvsolver import load_case, run_case
from fvsolver.backends import BACKENDS, Backend, register_backend, unregister_backend
from fvsolver.errors import CaseError
from fvsolver.io.outdir import case_hash
from fvsolver.linalg import SolveInfo
from fvsolver.serial import VoxelStages

# a short capillary on a coarse grid (16 x 16 x 16 voxels), no resolved robots but the
# distributed sinks of 1e12 in the body: sparse LU of its 3-D saddle system takes a second
SMALL = {"output.vtk": False, "output.plots": False, "geometry.length": 8e-6,
         "grid.spacing": 0.5e-6, "robots.count": 0, "population.count": 1e12}


def spsolve_saddle(A_blocks, B, rhs, *, rtol, maxiter, callback=None, coarse=None,
                   workers=1, masks=None):
    """The Stokes saddle-point system [A B^T; B 0] x = rhs by sparse LU."""
    t0 = time.perf_counter()
    K = sp.bmat([[sp.block_diag(A_blocks), sp.csr_matrix(B).T], [B, None]], format="csc")
    x = spla.spsolve(K, rhs)
    res = float(np.linalg.norm(rhs - K @ x) / np.linalg.norm(rhs))
    return x, SolveInfo("spsolve", 1, res, rtol, 0.0, time.perf_counter() - t0, (res,))


class SpsolveSolver:
    """Every linear solve of the oxygen steps by scipy's spsolve (the interface of
    fvsolver.oxygen.iteration.LinearSolver)."""

    def __init__(self):
        self.iterations = []

    def __call__(self, J, rhs, changed, rtol=None):
        self.iterations.append(1)
        return spla.spsolve(sp.csc_matrix(J), rhs)


class ToyStages(VoxelStages):
    saddle_solver = staticmethod(spsolve_saddle)
    oxygen_solver = SpsolveSolver


@pytest.fixture
def toy():
    register_backend(Backend("toy", {"voxel": ToyStages}, "spsolve for every linear solve"))
    yield "toy"
    unregister_backend("toy")


@pytest.mark.slow
def test_a_registered_toy_backend_runs_a_case_end_to_end(root, toy):
    case = load_case(root / "cases" / "capillary.toml", SMALL)
    ref = run_case(case)
    mine = run_case(load_case(root / "cases" / "capillary.toml",
                              {**SMALL, "solver.backend": toy}))
    assert mine.flow.info.method == "spsolve"
    assert ref.flow.info.method != "spsolve"
    assert mine.flow.pressure_drop == pytest.approx(ref.flow.pressure_drop, rel=1e-7)
    assert ref.oxygen.sink_total > 0.01 * ref.oxygen.inflow
    assert mine.oxygen.sink_total == pytest.approx(ref.oxygen.sink_total, rel=1e-7)
    assert mine.oxygen.outflow == pytest.approx(ref.oxygen.outflow, rel=1e-7)
    assert abs(mine.to_dict()["oxygen"]["balance_relative_error"]) < 1e-8


def test_a_backend_is_refused_for_a_mode_it_does_not_implement(root, toy):
    with pytest.raises(CaseError, match="grid.mode"):
        load_case(root / "cases" / "straight_vein.toml", {"solver.backend": toy})
    with pytest.raises(CaseError, match="grid.mode"):
        load_case(root / "cases" / "straight_vein.toml", {"solver.backend": "petsc"})


def test_an_unregistered_backend_is_refused_naming_the_key(root):
    assert "toy" not in BACKENDS
    with pytest.raises(CaseError, match="solver.backend.*scipy, petsc"):
        load_case(root / "cases" / "capillary.toml", {"solver.backend": "toy"})


def test_execution_settings_are_not_part_of_the_case_hash(root, toy):
    base = load_case(root / "cases" / "capillary.toml")
    digest = case_hash(base.to_dict())
    for over in ({"solver.backend": "petsc"}, {"solver.backend": toy}, {"flow.workers": 1},
                 {"solver.pc": "hypre", "solver.maxiter": 50}):
        assert case_hash(base.with_overrides(over).to_dict()) == digest, over
    # ... and the physics is
    assert case_hash(base.with_overrides({"flow.mean_speed": 2e-3}).to_dict()) != digest
    assert case_hash(base.with_overrides({"oxygen.rtol": 1e-9}).to_dict()) != digest


def test_every_path_returns_one_typed_record_and_summary_json_is_its_dict(root):
    from fvsolver.result import FlowTotals, OxygenTotals, Profile, RunResult

    voxel = run_case(load_case(root / "cases" / "capillary.toml", SMALL))
    rz = run_case(load_case(root / "cases" / "straight_vein.toml", SMALL))
    for s in (voxel, rz):
        rec = s.record
        assert isinstance(rec, RunResult) and isinstance(rec.flow, FlowTotals)
        assert isinstance(rec.oxygen, OxygenTotals)
        assert all(isinstance(p, Profile) for p in rec.oxygen.profiles.values())
        assert s.to_dict() == rec.to_dict()
    assert rz.record.grid.mode == "axisymmetric" and voxel.record.grid.mode is None
    assert rz.record.oxygen.total_uptake == pytest.approx(rz.record.oxygen.volumetric_sink)
