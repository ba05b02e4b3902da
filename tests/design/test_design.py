"""Oxygen storage and transport robots (`fvsolver design`): the formulas against independent
evaluations, the optimiser against a scan, the paper's numbers, the command's contract."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from fvsolver.design import design_case_from_dict, run_design
from fvsolver.design.physics import ATM, AVOGADRO, R_GAS, Tanks, vdw_density
from fvsolver.errors import CaseError

O2 = {"T": 310.0, "a": 0.1382, "b": 3.186e-5}


@pytest.fixture(scope="module")
def result():
    return run_design(design_case_from_dict({}))


@pytest.mark.parametrize("atm", [1, 10, 300, 1000, 3000])
def test_van_der_waals_density_is_the_cubics_gas_root(atm):
    p = atm * ATM
    roots = np.roots([p, -(p * O2["b"] + R_GAS * O2["T"]), O2["a"], -O2["a"] * O2["b"]])
    real = roots[np.abs(roots.imag) < 1e-12 * np.abs(roots)].real
    assert vdw_density(p, **O2) == pytest.approx(AVOGADRO / real.max(), rel=1e-10)


def test_van_der_waals_is_ideal_at_low_pressure_and_denser_than_its_covolume_allows_never():
    n = vdw_density(ATM * 1e-3, **O2)
    assert n == pytest.approx(ATM * 1e-3 / (1.380649e-23 * O2["T"]), rel=1e-5)
    dense = vdw_density(1e12, **O2)
    assert dense < AVOGADRO / O2["b"]  # V_m > b always


def test_a_tank_radius_holding_n_molecules_holds_them():
    tanks = Tanks(1e10, 1 / 3, **{"temperature": 310.0, "vdw_a": O2["a"], "vdw_b": O2["b"]})
    r = tanks.radius_holding(1.8e10, 10e-9)
    assert float(tanks.molecules(r, 10e-9)) == pytest.approx(1.8e10, rel=1e-9)


def test_filling_time_scales_as_the_radius_squared(result):
    """The paper's argument for small transport robots: J ~ r, capacity ~ r^3 at a fixed f
    (the wall scales with r, so the pressure is the same), so the time to fill ~ r^2."""
    m = result.model
    t1 = float(m.molecules(0.4e-6, 0.2)) / (4 * math.pi * m.blood.D * m.blood.c * 0.4e-6)
    t2 = float(m.molecules(0.2e-6, 0.2)) / (4 * math.pi * m.blood.D * m.blood.c * 0.2e-6)
    assert t1 / t2 == pytest.approx(4.0, rel=1e-12)


def test_the_optimum_is_feasible_and_no_scanned_design_is_smaller(result):
    d, m = result.transport, result.model
    assert np.all(m.scaled(d.radius, d.volume_fraction) >= -1e-8)
    r = np.geomspace(0.1e-6, 1e-6, 400)
    f = np.linspace(0.01, 0.9, 400)
    R, F = np.meshgrid(r, f)
    ok = np.all(m.scaled(R, F) >= 0, axis=0)
    V = m.total_volume(R, F)[ok] / (4 / 3 * math.pi * 1e-18)
    assert d.total_volume_ratio <= V.min() * (1 + 1e-6)
    assert V.min() <= d.total_volume_ratio * 1.01  # the scan's resolution
    assert set(d.binding) == {"fill", "room"}  # the paper: where the two meet
    assert d.fill_time == pytest.approx(result.case.design.lung_transit, rel=1e-6)


def test_no_feasible_transport_robot_is_said_not_hidden():
    res = run_design(design_case_from_dict({"transport": {"component_volume": 1e-15}}))
    assert res.transport is None
    assert res.to_dict()["design"]["transport_robot"] is None


def test_every_number_of_the_papers_storage_section_is_reproduced(result):
    """Where the paper gives a number we compute it from the paper's inputs: within 5 %
    where it states digits, within 20 % where it says "about" or "near" or where the row
    says why it differs (the table in docs/storage.md)."""
    rows = result.paper_rows()
    assert len(rows) >= 30
    for r in rows:
        loose = r["why"] or any(w in r["paper_says"] for w in ("about", "near"))
        assert abs(r["relative_difference"]) < (0.2 if loose else 0.05), r


@pytest.mark.slow  # minutes of the fast tier: the full suite runs it
def test_the_design_command_writes_the_contract_and_refuses_bad_keys(root, tmp_path):
    out = tmp_path / "t"
    proc = subprocess.run([sys.executable, "-m", "fvsolver", "design",
                           "cases/transport_robots.toml", "--out", str(out)], cwd=root,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "optimal transport robot" in proc.stdout
    d = json.loads((out / "summary.json").read_text())["design"]["transport_robot"]
    for key in ("radius", "volume_fraction", "robots_per_main", "total_volume_ratio",
                "manufactured_volume_ratio", "nanocrit_ratio"):
        assert isinstance(d[key], float), key
    assert d["robots_per_main"] == pytest.approx(43, rel=0.05)
    for name in ("pump_fraction.png", "transport_constraints.png", "transport_robot.png",
                 "paper.csv"):
        assert (out / name).stat().st_size > 0
    for over, key in ((["--set", "pumps.max_fraction=0.01"], "pumps.max_fraction"),
                      (["--set", "tanks.colour=1"], "tanks.colour"),
                      (["--set", "design.period=-1"], "design.period"),
                      (["--set", "reservoir.wall=1e-6"], "reservoir.wall"),
                      (["--out", "/proc/fvsolver-probe"], "--out")):
        bad = tmp_path / "bad"
        args = ["design", "cases/transport_robots.toml", *over]
        if "--out" not in over:
            args += ["--out", str(bad)]
        proc = subprocess.run([sys.executable, "-m", "fvsolver", *args], cwd=root,
                              capture_output=True, text=True, timeout=120)
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(lines) == 1, proc.stderr
        assert lines[0].startswith(f"fvsolver: error: {key}"), lines[0]
        assert not bad.exists()


@pytest.mark.parametrize("raw, key", [({"geometry": {}}, "geometry"), ({"loop": {}}, "loop"),
                                      ({"pumps": {"min_fraction": 0}}, "pumps.min_fraction"),
                                      ({"transport": {"radius_max": 1e-8}},
                                       "transport.radius_max")])
def test_cases_of_other_commands_and_bad_values_are_refused_by_name(raw, key):
    with pytest.raises(CaseError) as err:
        design_case_from_dict(raw)
    assert err.value.key == key
