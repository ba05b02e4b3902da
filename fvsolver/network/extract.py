"""From a network to 3-D: one piece of a solved network as a 3-D vessel case, solved by the
3-D pipeline beside the 1-D model of the same piece (``fvsolver network CASE --extract S``).

A piece is one segment (a ``straight_vein`` tube of its diameter and length) or the three
segments of one bifurcation (a :mod:`~fvsolver.geometry.junction`: diverging when one segment
brings the blood to the node and two take it away, converging when two bring it).  The
junction's trunk is the odd segment out; each branch keeps its diameter, its length and its
angle to the trunk, theta_i = arccos(b_i . t) with t the unit vector from the trunk's far
node to the junction node and b_i from the junction node to the branch's far node; the two
branches are laid in one plane with the trunk, on the same side of it when their components
normal to t point the same way (b_0n . b_1n > 0), else on opposite sides.

What the piece carries from the network:
    flow       the trunk's blood flow, as a fully developed profile on the trunk's end; the
               branches' ends at one pressure (so the 3-D splits the flow by its own
               resistances: the 1-D side takes the 3-D's split, and the network's is shown)
    oxygen     the red-cell model with one hematocrit, the trunk's tube hematocrit H_T,
               uniform in the lumen (the 3-D model's), so the 1-D side has HD = HT = H_T in
               every segment of the piece; the inflow's plasma c, the network's at the
               trunk's upstream end (converging: the branches' flow-weighted mean, in both
               branches); the network's diffusivity and red-cell parameters
    robots     distributed sinks k c per volume, k = nu_T 4 pi D a with nu_T the network's
               robot density in the trunk (robots with the cells: nu H_T / h_sys), uniform,
               uncapped (the 3-D sink has no cap), no tissue uptake (the 3-D walls take
               none)

so the 1-D and 3-D sides differ only in transport: the 1-D model's well-mixed cross-section
(uptake k c_mean with c_mean the cup-mixed c, a point junction) against the 3-D field.  The
1-D side is :func:`fvsolver.network.oxygen.solve_oxygen` on the piece with the 3-D's flows
and the segment lengths as built (a junction's cut branch is shorter than given).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import CaseError
from ..oxygen.blood import RedCells
from .graph import PRESSURE, Network
from .hemodynamics import FlowSolution
from .oxygen import OxygenModel, solve_oxygen

CELLS_PER_DIAMETER = 12  # grid spacing of the piece: the smallest diameter / this
KEY = "--extract"


@dataclass(frozen=True)
class Piece:
    kind: str  # "segment", "diverging" or "converging"
    trunk: int  # segment index
    branches: tuple  # segment indices (a junction: two)
    angles: tuple  # degrees, signed (+: the +x side)
    c_in: float  # plasma c of the inflow [molecules/m^3]
    hematocrit: float  # H_T of the trunk
    robots_per_volume: float  # nu_T [1/m^3]


def parse_segments(text: str, net: Network) -> list[int]:
    """Segment indices of comma-separated segment names (as the network file names them)."""
    names = [s.strip() for s in str(text).split(",") if s.strip()]
    index = {str(n): i for i, n in enumerate(net.seg_names)}
    if not names:
        raise CaseError(KEY, "give one segment or the three of a bifurcation, by name")
    missing = [n for n in names if n not in index]
    if missing:
        raise CaseError(KEY, f"no segment named {', '.join(missing)} in {net.source}")
    if len(set(names)) != len(names):
        raise CaseError(KEY, f"a segment named twice: {text}")
    return [index[n] for n in names]


def junction_node(net: Network, segments: list[int]) -> int | None:
    """The node the three ``segments`` of a bifurcation meet at (None: one segment), or
    CaseError naming --extract."""
    if len(segments) == 1:
        return None
    nodes = [{int(net.start[s]), int(net.end[s])} for s in segments]
    common = set.intersection(*nodes) if len(segments) == 3 else set()
    if len(common) != 1:
        raise CaseError(KEY, f"{len(segments)} segments: a piece is one segment or the three "
                        "segments of one bifurcation (three segments meeting at one node)")
    return common.pop()


def check_extract(case, text: str) -> None:
    """Refuse an --extract that names no piece of the case's network before solving it."""
    from .report import read_network

    net = read_network(case)
    junction_node(net, parse_segments(text, net))


def find_piece(result, segments: list[int]) -> Piece:
    """The piece of ``result`` (a :class:`~fvsolver.network.report.NetworkResult`) made of
    ``segments``, or CaseError naming --extract."""
    net, flow, ox = result.net, result.flow, result.oxygen
    dead = [net.segment(s) for s in segments if not flow.flowing[s]]
    if dead:
        raise CaseError(KEY, f"{', '.join(dead)} carries no flow")
    up = np.where(flow.q > 0, net.start, net.end)
    down = np.where(flow.q > 0, net.end, net.start)
    nu = _robot_density(result)
    if len(segments) == 1:
        s = segments[0]
        return Piece("segment", s, (), (), float(ox.c_in[s]), float(flow.ht[s]), nu[s])
    node = junction_node(net, segments)
    into = [s for s in segments if down[s] == node]
    kind = "diverging" if len(into) == 1 else "converging"
    trunk = into[0] if kind == "diverging" else next(s for s in segments if up[s] == node)
    branches = tuple(s for s in segments if s != trunk)
    far = lambda s: net.end[s] if net.start[s] == node else net.start[s]  # noqa: E731
    t = _unit(net.xyz[node] - net.xyz[far(trunk)], net, trunk)
    b = [_unit(net.xyz[far(s)] - net.xyz[node], net, s) for s in branches]
    angles = [math.degrees(math.acos(np.clip(v @ t, -1.0, 1.0))) for v in b]
    for s, a in zip(branches, angles):
        if not 0 < a <= 80:
            raise CaseError(KEY, f"{net.segment(s)} makes {a:.0f} degrees with the trunk "
                            f"{net.segment(trunk)}: the 3-D piece needs branches within 80 "
                            "degrees of the trunk's axis")
    normal = [v - (v @ t) * t for v in b]
    same = float(normal[0] @ normal[1]) > 0
    signed = (angles[0], angles[1] if same else -angles[1])
    if kind == "diverging":
        c_in = float(ox.c_in[trunk])
    else:
        q = np.abs(flow.q[list(branches)])
        c_in = float(np.sum(q * ox.c_in[list(branches)]) / q.sum())
    return Piece(kind, trunk, branches, signed, c_in, float(flow.ht[trunk]), nu[trunk])


def _unit(v, net, s):
    n = float(np.linalg.norm(v))
    if n == 0:
        raise CaseError(KEY, f"{net.segment(s)} has both ends at one point: no direction")
    return v / n


def _robot_density(result) -> np.ndarray:
    """Robots per m^3 of blood in every segment (the network's lambda / A, free robots)."""
    lam = result.oxygen.robots_per_length - result.model.anchored_per_length
    return lam / (math.pi * result.net.diameter ** 2 / 4)


def piece_case(result, piece: Piece, cells: int = CELLS_PER_DIAMETER) -> dict:
    """The 3-D case of ``piece`` (a dict of TOML tables, :func:`write_toml`), on a grid of
    ``cells`` voxels across the smallest diameter."""
    net, case, m = result.net, result.case, result.model
    d = net.diameter
    name = f"{case.name}_piece_{net.seg_names[piece.trunk]}"
    q = abs(float(result.flow.q[piece.trunk]))
    speed = q / (math.pi * d[piece.trunk] ** 2 / 4)
    segs = (piece.trunk,) + piece.branches
    spacing = float(min(d[list(segs)])) / cells
    if piece.kind == "segment":
        geometry = {"kind": "straight_vein", "diameter": float(d[piece.trunk]),
                    "length": float(net.length[piece.trunk])}
        flow = {"inlet": "profile", "outlet": "pressure"}
        scheme = "auto"  # upwind along the grid axis (docs/interface.md)
    else:
        b = list(piece.branches)
        geometry = {"kind": "junction", "direction": piece.kind,
                    "trunk_diameter": float(d[piece.trunk]),
                    "trunk_length": float(net.length[piece.trunk]),
                    "branch_diameters": [float(v) for v in d[b]],
                    "branch_lengths": [float(v) for v in net.length[b]],
                    "branch_angles_deg": [round(a, 3) for a in piece.angles],
                    "section_names": [str(net.seg_names[s]) for s in b]}
        # the trunk's end carries the profile, the branches' ends one pressure
        flow = {"inlet": "profile", "outlet": "pressure"} if piece.kind == "diverging" \
            else {"inlet": "pressure", "outlet": "profile"}
        # oblique flow: second order; the smooth limiter, whose Newton steps converge where
        # tvd_vanalbada's stall on the nearly uniform c of a piece (measured)
        scheme = "vanalbada_smooth"
    ox = case.oxygen
    return {
        "name": name,
        "geometry": geometry,
        "grid": {"spacing": spacing},
        "flow": {"mean_speed": speed, **flow},
        "robots": {"count": 0, "radius": m.robot_radius},
        "population": {"count": piece.robots_per_volume * case.robots.blood_volume,
                       "blood_volume": case.robots.blood_volume},
        "oxygen": {"inlet": piece.c_in, "red_cells": True, "hematocrit": piece.hematocrit,
                   "scheme": scheme,
                   "diffusivity": m.diffusivity, "c_max": ox.c_max, "c_half": ox.c_half,
                   "hill_n": ox.hill_n, "hematocrit_systemic": ox.hematocrit_systemic,
                   "energy_per_glucose": ox.energy_per_glucose, "efficiency": ox.efficiency},
        "wall_layer": {"enabled": False},  # (a vein's wall strip; a piece has no use of it)
        "output": {"vtk": False},
    }


def write_toml(tables: dict, path: Path, comment: str) -> Path:
    """A case of scalar keys and tables of scalars and lists as TOML."""
    def lit(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(lit(x) for x in v) + "]"
        return repr(float(v)) if isinstance(v, float) else str(v)

    lines = [f"# {line}" for line in comment.splitlines()]
    lines += [f"{k} = {lit(v)}" for k, v in tables.items() if not isinstance(v, dict)]
    for k, v in tables.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]"] + [f"{kk} = {lit(vv)}" for kk, vv in v.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def one_d(result, piece: Piece, case3d, summary3d: dict) -> dict:
    """The 1-D model of the piece with the 3-D's flows and the lengths as built: robot
    uptake, outflow and its cup-mixed plasma c, per-segment flow (module docstring)."""
    g = case3d.geometry
    flows3d = summary3d["flow"]
    if piece.kind == "segment":
        lengths, q = [g.length], [flows3d["flow_rate"]]
        diam = [g.diameter]
        start, end = [0], [1]
    else:
        names = list(g.section_names)
        lengths = [g.trunk_length, *g.branch_axis_lengths()]
        diam = [g.trunk_diameter, *g.branch_diameters]
        q = [flows3d["flow_rate"], *(flows3d["branch_flows"][n] for n in names)]
        # node 0 the junction; the trunk from (diverging) or to (converging) node 1
        start, end = ([1, 0, 0], [0, 2, 3]) if piece.kind == "diverging" else \
            ([0, 2, 3], [1, 0, 0])
    n_nodes = max(start + end) + 1
    ends = [i for i in range(n_nodes) if (start + end).count(i) == 1]
    m = len(lengths)
    net = Network(np.arange(n_nodes), np.zeros((n_nodes, 3)), np.arange(m), np.array(start),
                  np.array(end), np.array(diam, float), np.array(lengths, float),
                  np.array(ends), np.full(len(ends), PRESSURE), np.zeros(len(ends)),
                  np.full(len(ends), piece.hematocrit), np.zeros(len(ends)), "the piece")
    model = _piece_model(result.model, piece)
    net.bc_po2[:] = piece.c_in * model.henry
    h = np.full(m, piece.hematocrit)
    flow = FlowSolution(np.zeros(n_nodes), np.abs(np.array(q, float)), h, h, np.zeros(m),
                        np.ones(m, bool), 0, 0.0, 0.0, 0.0, 1)
    sol = solve_oxygen(net, flow, model)
    q_out = float(sum(abs(v) for v, e in zip(q, end) if e in ends))
    return {"robot_uptake": float(sol.robot_uptake.sum()), "inflow": sol.inflow,
            "outflow": sol.outflow,
            "outflow_c": cup_mixed_c(sol.outflow / q_out, piece.hematocrit, model),
            "lengths": [float(v) for v in lengths], "flows": [float(v) for v in q],
            "volume": float(np.sum(math.pi * np.asarray(diam) ** 2 / 4 * np.asarray(lengths)))}


def _piece_model(m: OxygenModel, piece: Piece) -> OxygenModel:
    """The network's model with the piece's robots: density nu_T in every segment (with the
    plasma at h_sys = H_T, whose share (1 - HT)/(1 - h_sys) is then 1), uncapped, no tissue,
    none anchored."""
    from dataclasses import replace

    return replace(m, robots_per_volume=piece.robots_per_volume, follow="plasma",
                   hematocrit_systemic=piece.hematocrit, anchored_per_length=0.0,
                   uptake_fraction=1.0, power_cap=math.inf, tissue="none")


def cup_mixed_c(g: float, h: float, m: OxygenModel) -> float:
    """The plasma c whose carriage G(c) = (1 - h) c + h C_max S(c) is ``g``."""
    return RedCells(h, m.c_max, m.c_half, m.hill_n).plasma(g)


@dataclass
class PieceCheck:
    """A piece solved in 3-D beside the 1-D model (:func:`check_piece`)."""

    network: object  # the NetworkResult it came from
    piece: Piece
    tables: dict  # the 3-D case, as written to piece.toml
    summary: object  # the 3-D run's Summary
    record: dict  # piece_check.json

    def write(self, out: Path, *, force: bool = False) -> list[Path]:
        """piece.toml (the 3-D case), piece/ (its run), piece_check.json and .csv, published
        together into the output folder ``out`` (:mod:`fvsolver.io.outdir`)."""
        from ..io.outdir import OutputFolder
        from ..io.results import write_csv, write_json

        names = ", ".join(self.record["segments"])

        def files(staging: Path) -> list[Path]:
            (staging / "piece").mkdir()
            return self.summary.write_files(staging / "piece") + [
                write_toml(self.tables, staging / "piece.toml", f"the {self.piece.kind} "
                           f"piece (segments {names}) of {self.network.case.name}, "
                           "extracted by fvsolver network --extract\nrun it with: "
                           "fvsolver run piece.toml"),
                write_json(staging / "piece_check.json", self.record),
                write_csv(staging / "piece_check.csv", [
                    {k: r[k] for k in ("quantity", "unit", "network_1d", "piece_1d",
                                       "piece_3d", "relative_difference")}
                    for r in self.record["rows"]])]

        return OutputFolder(out, force=force).publish(
            {"network": self.network.case.to_dict(), "extract": self.record["segments"]},
            files)


def check_piece(result, text: str, out: Path, *, force: bool = False,
                cells: int = CELLS_PER_DIAMETER) -> PieceCheck:
    """Extract the piece ``text`` names from a solved network and solve it in 3-D and, beside
    it, in 1-D (module docstring).  Writes nothing (:meth:`PieceCheck.write`)."""
    from ..case import case_from_dict
    from ..io.outdir import OutputFolder
    from ..pipeline import run_case

    piece = find_piece(result, parse_segments(text, result.net))
    tables = piece_case(result, piece, cells)
    try:
        case3d = case_from_dict(tables)
    except CaseError as err:  # a piece the 3-D kinds cannot take: say it of --extract
        raise CaseError(KEY, f"the 3-D piece is refused: {err}") from None
    OutputFolder(out, force=force)  # a folder we may not write: refused before solving
    summary = run_case(case3d)
    s3 = summary.to_dict()
    one = one_d(result, piece, case3d, s3)
    volume = float(summary.oxygen.mesh.volume.sum())  # the 3-D lumen, as its sinks see it
    return PieceCheck(result, piece, tables, summary,
                      _record(result, piece, case3d, s3, one, volume))


def print_check(check: PieceCheck) -> None:
    r = check.record
    print(f"{check.network.case.name}: {r['kind']} piece {', '.join(r['segments'])} "
          f"(3-D: {r['fluid_cells']} fluid cells at {r['grid_spacing'] * 1e6:.3g} um; "
          f"O2 balance {r['oxygen_balance_3d']:.1e})")
    print(f"  {'':34s}{'network':>12s}{'piece 1-D':>12s}{'piece 3-D':>12s}{'1-D/3-D':>9s}")
    for row in r["rows"]:
        cells = "".join(f"{'':>12s}" if row[k] is None else f"{row[k]:12.5g}"
                        for k in ("network_1d", "piece_1d", "piece_3d"))
        d = row["relative_difference"]
        print(f"  {row['quantity']:34s}{cells}{'' if d is None else f'{100 * d:+8.2f}%'}")


def _record(result, piece, case3d, s3: dict, one: dict, volume3: float) -> dict:
    """The check's table for the network, the piece in 1-D and the piece in 3-D: robot
    uptake, the lumen volume and the uptake per volume (k times the mean plasma c: where
    the 1-D model's well-mixed c shows), outflow O2 and its cup-mixed plasma c and the drop
    of c across the piece, and (a junction) the first branch's share of the flow."""
    net, ox = result.net, result.oxygen
    segs = [piece.trunk, *piece.branches]
    ox3, fl3 = s3["oxygen"], s3["flow"]
    q_out3 = fl3["outflow_rate"]
    out3 = ox3["outflow"]
    c3 = cup_mixed_c(out3 / q_out3, piece.hematocrit, _piece_model(result.model, piece))
    rows = [("robot uptake", "molecules/s", float(ox.robot_uptake[segs].sum()),
             one["robot_uptake"], ox3["volumetric_sink"]),
            ("lumen volume", "m^3", float(np.sum(math.pi * net.diameter[segs] ** 2 / 4
                                                 * net.length[segs])), one["volume"], volume3),
            ("robot uptake per volume", "molecules/(s m^3)", None,
             one["robot_uptake"] / one["volume"], ox3["volumetric_sink"] / volume3),
            ("outflow O2", "molecules/s", None, one["outflow"], out3),
            ("plasma c drop across the piece", "molecules/m^3", None,
             piece.c_in - one["outflow_c"], piece.c_in - c3),
            ("outflow plasma c (cup-mixed)", "molecules/m^3", None, one["outflow_c"], c3)]
    if piece.branches:
        b0 = str(net.seg_names[piece.branches[0]])
        q = np.abs(result.flow.q)
        rows.append((f"flow share of segment {b0}", "1",
                     float(q[piece.branches[0]] / q[piece.trunk]),
                     one["flows"][1] / one["flows"][0],
                     fl3["branch_flows"][b0] / fl3["flow_rate"]))
    table = [{"quantity": n, "unit": u, "network_1d": a, "piece_1d": b, "piece_3d": c,
              "relative_difference": (b - c) / c if c else None} for n, u, a, b, c in rows]
    return {"kind": piece.kind, "segments": [str(net.seg_names[s]) for s in segs],
            "angles_deg": list(piece.angles), "lengths_as_built": one["lengths"],
            "hematocrit": piece.hematocrit, "inflow_c": piece.c_in,
            "robots_per_volume": piece.robots_per_volume,
            "grid_spacing": case3d.grid.spacing[0],
            "fluid_cells": s3["grid"]["fluid_cells"],
            "oxygen_balance_3d": ox3["balance_relative_error"], "rows": table}
