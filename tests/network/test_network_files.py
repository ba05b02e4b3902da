"""What `fvsolver network` writes, as the interface promises: summary.json keys,
segments.csv columns in the file's order and units, network.vtp that VTK reads back."""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

pytestmark = pytest.mark.slow  # through the command line: the full suite

@pytest.fixture(scope="module")
def run_folder(root, tmp_path_factory):
    out = tmp_path_factory.mktemp("net") / "out"
    r = subprocess.run([sys.executable, "-m", "fvsolver", "network", "cases/mesentery.toml",
                        "--out", str(out), "--quiet"], cwd=root, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return out


def test_summary_has_the_interface_keys(run_folder):
    s = json.loads((run_folder / "summary.json").read_text())
    n = s["network"]
    assert n["segments"] == 1130 and n["nodes"] == 972 and n["converged"] is True
    assert n["iterations"] > 1 and n["flow_balance"] < 1e-12
    assert s["oxygen"]["balance_relative_error"] < 1e-10
    assert s["reference"]["flow_max_relative"] < 0.01
    assert s["paths"]["exact"]["mean_energy"] > 0


def test_segments_csv_follows_the_file(root, run_folder):
    from fvsolver.network.config import DATA
    from fvsolver.network.formats import read_secomb

    rows = list(csv.DictReader((run_folder / "segments.csv").open()))
    cols = rows[0].keys()
    for c in ("name", "from", "to", "diameter_um", "length_um", "flow_nl_min", "hd",
              "pressure_from_mmhg", "pressure_to_mmhg", "c_from", "c_to", "power_from_pw",
              "power_to_pw"):
        assert c in cols, c
    net = read_secomb(DATA / "mesentery_546.dat", 1e-6)
    assert [r["name"] for r in rows] == [str(x) for x in net.seg_names]
    assert [r["from"] for r in rows] == [str(net.node_names[i]) for i in net.start]
    q = np.array([float(r["flow_nl_min"]) for r in rows])
    ref = np.array([float(r["reference_flow_nl_min"]) for r in rows])
    big = np.abs(ref) > 1e-3 * np.abs(ref).max()
    assert np.all(np.sign(q[big]) == np.sign(ref[big]))  # signed from -> to, as NetFlow's
    dp = np.array([float(r["pressure_from_mmhg"]) - float(r["pressure_to_mmhg"])
                   for r in rows])
    assert np.all(np.sign(dp[big]) == np.sign(q[big]))
    assert float(rows[0]["diameter_um"]) == pytest.approx(27.65, rel=1e-6)


def test_the_vtp_reads_back_with_every_array(run_folder):
    import pyvista as pv

    poly = pv.read(run_folder / "network.vtp")
    assert poly.n_cells == 1130 and poly.n_points == 972
    for name in ("flow_nl_min", "hd", "po2_to_mmhg", "power_to_pw", "radius"):
        assert name in poly.cell_data, name
    tubes = poly.cell_data_to_point_data().tube(scalars="radius", absolute=True)
    assert tubes.n_cells > 1130
    assert (run_folder / "network.png").stat().st_size > 10_000
    assert (run_folder / "trips.png").stat().st_size > 10_000
