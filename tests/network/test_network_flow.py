"""Network flow and hematocrit: against NetFlowV2 on the shipped mesentery (with and
without phase separation), against Poiseuille, and the laws' invariants."""

import csv
import math

import numpy as np
import pytest

from fvsolver.network import run_network
from fvsolver.network.config import DATA
from fvsolver.network.formats import MMHG, NL_PER_MIN, read_secomb
from fvsolver.network.graph import check_network
from fvsolver.network.hemodynamics import FlowSettings, solve_flow
from fvsolver.network.rheology import Rheology

NETFLOW = Rheology(mcv=55.0)  # RheolParams.dat: rat cells


@pytest.fixture(scope="module")
def mesentery():
    net = read_secomb(DATA / "mesentery_546.dat", 1e-6)
    check_network(net)
    return net


def _compare(q, q_ref):
    big = np.abs(q_ref) > 1e-3 * np.abs(q_ref).max()
    rel = np.abs(np.abs(q) - np.abs(q_ref))[big] / np.abs(q_ref)[big]
    return big, rel


def test_mesentery_flow_and_hd_match_netflow_with_phase_separation(mesentery):
    sol = solve_flow(mesentery, NETFLOW, FlowSettings())
    big, rel = _compare(sol.q, mesentery.reference["flow"])
    assert big.sum() > 900 and rel.max() < 0.01  # the 1 %: measured 4e-5
    assert np.all(np.sign(sol.q[big]) == np.sign(mesentery.reference["flow"][big]))
    assert np.nanmax(np.abs(sol.hd - mesentery.reference["hd"])[big]) < 0.005  # 1e-5
    assert sol.node_residual < 1e-12 and sol.hd_residual <= 1e-9


def test_mesentery_flow_matches_netflow_without_phase_separation(mesentery):
    rows = list(csv.DictReader((DATA / "mesentery_546_no_separation.csv").open()))
    assert [r["name"] for r in rows] == [str(n) for n in mesentery.seg_names]
    q_ref = np.array([float(r["flow_nl_min"]) for r in rows]) * NL_PER_MIN
    sol = solve_flow(mesentery, NETFLOW, FlowSettings(hematocrit=0.4))
    big, rel = _compare(sol.q, q_ref)
    assert rel.max() < 0.01  # measured 2e-5
    assert np.all(sol.hd[sol.flowing] == 0.4)


def test_a_single_tube_is_poiseuille(tmp_path, write_network, case_of):
    seg = write_network(tmp_path, [("a", 0, 0, 0, "pressure", 30, 0.45, 95),
                                       ("b", 1000, 0, 0, "pressure", 10, "", "")],
                            [("s", "a", "b", 10.0)])
    r = run_network(case_of(seg, {"rheology.viscosity": "constant"}))
    mu, D, L, dp = 3e-3, 10e-6, 1e-3, 20 * MMHG
    assert r.flow.q[0] == pytest.approx(math.pi * D ** 4 * dp / (128 * mu * L), rel=1e-12)
    assert r.flow.wall_shear(r.net)[0] == pytest.approx(D * dp / (4 * L), rel=1e-12)


def test_red_cells_are_conserved_at_every_node(mesentery):
    sol = solve_flow(mesentery, NETFLOW, FlowSettings())
    cells = np.abs(sol.q) * sol.hd
    A = mesentery.incidence().T.tocsr()
    sign = np.sign(sol.q)
    net_out = A @ (sign * cells)  # red-cell flux leaving each node along its segments
    inner = np.ones(mesentery.n_nodes, bool)
    inner[mesentery.bc_node] = False
    assert np.max(np.abs(net_out[inner])) <= 1e-12 * cells.max()


def test_the_bifurcation_law_is_symmetric_and_even_for_equal_daughters():
    r = Rheology()
    fqb = np.linspace(0.05, 0.95, 19)
    a = r.cell_fraction(fqb, 0.45, 20.0, 12.0, 9.0)
    b = r.cell_fraction(1 - fqb, 0.45, 20.0, 9.0, 12.0)
    assert np.allclose(a + b, 1, atol=1e-14)
    assert r.cell_fraction(np.array(0.5), 0.45, 20.0, 10.0, 10.0) == pytest.approx(0.5)
    # the plasma-skimming direction: the smaller flow share gets a smaller cell share
    assert np.all(np.diff(r.cell_fraction(fqb, 0.45, 10.0, 8.0, 8.0)) > 0)
    assert r.cell_fraction(np.array(0.1), 0.45, 10.0, 8.0, 8.0) < 0.1


def test_a_symmetric_bifurcation_splits_cells_and_robots_evenly(y_network, case_of):
    r = run_network(case_of(y_network))
    q, hd = np.abs(r.flow.q), r.flow.hd
    assert q[1] == pytest.approx(q[2], rel=1e-12) and q[1] == pytest.approx(q[0] / 2)
    assert hd[1] == pytest.approx(hd[2], rel=1e-12) and hd[1] == pytest.approx(0.45)
    up = r.oxygen.robot_uptake
    assert up[1] == pytest.approx(up[2], rel=1e-12)
    assert r.oxygen.robots_per_length[1] == pytest.approx(r.oxygen.robots_per_length[2])


def test_viscosity_laws_reduce_to_plasma_and_grow_with_hematocrit():
    d = np.array([6.0, 10.0, 40.0, 200.0])
    for law in ("vivo", "vitro"):
        r = Rheology(viscosity=law, mcv=92.0, esl_width=0.0)
        assert np.allclose(r.viscosity_of(d, np.zeros(4)), r.plasma_viscosity)
        assert np.all(r.viscosity_of(d, np.full(4, 0.6)) > r.viscosity_of(d, np.full(4, 0.3)))
    # the in-vitro law's Fahraeus-Lindqvist minimum near 7 um; large tubes near 3.2 x plasma
    vitro = Rheology(viscosity="vitro", mcv=92.0)
    eta = vitro.viscosity_of(np.array([4.0, 7.0, 1000.0]), np.full(3, 0.45)) / 1.0466e-3
    assert eta[1] < eta[0] and eta[1] < eta[2] and eta[2] == pytest.approx(3.2, abs=0.05)


def test_fahraeus_tube_hematocrit_matches_the_model_page():
    r = Rheology(mcv=92.0)
    ht = r.tube_hematocrit(np.array([8.0]), np.array([0.45]))[0]
    assert ht / 0.45 == pytest.approx(0.45 + 0.55 * (1 + 1.7 * math.exp(-2.8)
                                                     - 0.6 * math.exp(-0.08)))


def test_a_network_that_does_not_converge_exits_3_naming_segments(root, tmp_path):
    import subprocess
    import sys

    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "fvsolver", "network", "cases/mesentery.toml",
                        "--set", "rheology.max_iterations=3", "--out", str(out)],
                       cwd=root, capture_output=True, text=True, timeout=120)
    assert r.returncode == 3, r.stderr
    assert "worst segments" in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()



def test_the_synthetic_tree_follows_murray_and_conserves(tmp_path):
    from fvsolver.network.synthetic import murray_tree

    net = murray_tree(6, jitter=0.0)
    check_network(net)
    n_art = 2 ** 7 - 1
    d = net.diameter[:n_art]
    # Murray: a parent's d^3 is its two children's
    assert np.allclose(d[:63] ** 3, d[1:127:2] ** 3 + d[2:127:2] ** 3, rtol=1e-12)
    sol = solve_flow(net, Rheology(), FlowSettings())
    assert sol.node_residual < 1e-12 and sol.flowing.all()
    # no jitter: a symmetric tree splits flow evenly and keeps HD at the inflow's
    assert np.allclose(np.abs(sol.q[1:3]), np.abs(sol.q[0]) / 2, rtol=1e-10)
    assert np.allclose(sol.hd[sol.flowing], 0.45, atol=1e-9)


def test_a_network_written_in_the_secomb_format_reads_back(tmp_path):
    from fvsolver.network.formats import write_secomb
    from fvsolver.network.synthetic import murray_tree

    net = murray_tree(5)
    net.node_names, net.seg_names = net.node_names + 1, net.seg_names + 1
    back = read_secomb(write_secomb(net, tmp_path / "tree.dat"), 1e-6)
    check_network(back)
    assert np.array_equal(back.start, net.start) and np.array_equal(back.end, net.end)
    assert np.allclose(back.diameter, net.diameter, rtol=1e-6)
    assert np.allclose(back.length, net.length, rtol=1e-6)
    a = solve_flow(net, Rheology(), FlowSettings())
    b = solve_flow(back, Rheology(), FlowSettings())
    assert np.allclose(a.q, b.q, rtol=1e-5)


def test_a_flowestimate_network_becomes_flow_conditions_with_one_pressure_per_piece(tmp_path):
    """fvsolver.network.flowestimate: a solved tree written as FlowEstimate writes its
    output (every boundary's inflow, a class code as bctype) runs again, to the same flows."""
    from fvsolver.network.flowestimate import to_netflow
    from fvsolver.network.formats import write_secomb
    from fvsolver.network.graph import FLOW
    from fvsolver.network.synthetic import murray_tree

    net = murray_tree(5)
    net.node_names, net.seg_names = net.node_names + 1, net.seg_names + 1
    a = solve_flow(net, Rheology(), FlowSettings())
    seg_of = {int(n): i for i, n in enumerate(net.start)} | {int(n): i for i, n in
                                                              enumerate(net.end)}
    inflow = []
    for n in net.bc_node:  # flow into the network at each boundary node
        s = seg_of[int(n)]
        inflow.append(a.q[s] if net.start[s] == n else -a.q[s])
    net.bc_kind, net.bc_value = np.full(net.bc_node.size, FLOW), np.array(inflow)
    text = write_secomb(net, tmp_path / "estimated.dat").read_text().splitlines()
    i = next(k for k, line in enumerate(text) if "boundary nodes" in line)
    for k in range(net.bc_node.size):  # FlowEstimate's class codes in the bctype column
        f = text[i + 2 + k].split()
        text[i + 2 + k] = " ".join([f[0], "9" if float(f[2]) > 0 else "4", *f[2:]])
    (tmp_path / "estimated.dat").write_text("\n".join(text) + "\n")
    back = read_secomb(to_netflow(tmp_path / "estimated.dat", tmp_path / "net.dat"), 1e-6)
    check_network(back)
    assert (back.bc_kind != FLOW).sum() == 1
    b = solve_flow(back, Rheology(), FlowSettings())
    assert np.allclose(b.q, a.q, rtol=1e-5, atol=1e-6 * np.abs(a.q).max())
    assert np.nanmax(np.abs(b.hd - a.hd)) < 1e-5
