"""Network readers: the Secomb network format, a plain CSV pair, VTK polydata lines.

All three give a :class:`~.graph.Network` in SI and are checked by
:func:`~.graph.check_network`; a reader refuses what it cannot parse naming the line (or the
VTK cell) and the field.

**Secomb format** (NetFlow, GreensV4; ``fvsolver/network/data/SOURCE.md`` describes it):
lengths in um, flows in nl/min, pressures and PO2 in mmHg; only segments of type 4 and 5 are
vessels (others are ignored, as NetFlow does); the file's stored flows and HD are kept as
``reference`` (NetFlow writes its results there).

**CSV** (``network.path`` the segments, ``network.nodes`` the nodes), a header row first:

    segments: name, from, to, diameter [, length]       (length unit network.length_unit)
    nodes:    name, x, y, z [, bc, value, hd, po2]
              bc "pressure" (value in mmHg) or "flow" (nl/min, positive into the network),
              empty for an interior node; hd inflow discharge hematocrit, po2 in mmHg

**VTP** (``.vtp``/``.vtk`` polydata of lines or polylines, as VMTK, Amira and graph
extractions export): the points are nodes, each line of k points k - 1 segments, the
diameter a point or cell array (``network.diameter_array``; a name containing "radius" is
doubled); boundary conditions come from the case (``[[network.boundary]]``), at nodes given
by point index.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ..errors import CaseError
from .graph import FLOW, PRESSURE, Network, index_names

MMHG = 133.322387415  # Pa
NL_PER_MIN = 1e-12 / 60  # m^3/s
LENGTH_UNITS = {"m": 1.0, "mm": 1e-3, "um": 1e-6, "nm": 1e-9}
FORMATS = ("auto", "secomb", "csv", "vtp", "vtk")  # vtk: the same reader as vtp
KEY = "network.path"


def format_of(path: Path, fmt: str) -> str:
    if fmt != "auto":
        return "vtp" if fmt == "vtk" else fmt
    ext = path.suffix.lower()
    if ext in (".vtp", ".vtk"):
        return "vtp"
    if ext == ".csv":
        return "csv"
    return "secomb"


def _fields(line: str) -> list[str]:
    """A data line's fields: whitespace separated, a '*' ends the data."""
    return line.split("*", 1)[0].split()


def _count(lines, i, what, src):
    if i >= len(lines):
        raise CaseError(KEY, f"{src}: ends before the {what} count")
    f = _fields(lines[i])
    try:
        return int(f[0])
    except (IndexError, ValueError):
        raise CaseError(KEY, f"{src} line {i + 1}: expected the {what} count, got "
                        f"{lines[i].strip()[:60]!r}") from None


def _rows(lines, i, n, ncols, what, src):
    """n data lines from line i (0-based), each at least ncols numbers."""
    if i + n > len(lines):
        raise CaseError(KEY, f"{src}: says {n} {what} but ends after {len(lines) - i}")
    out = []
    for k in range(i, i + n):
        f = _fields(lines[k])
        try:
            if len(f) < ncols:
                raise ValueError
            out.append([float(x) for x in f[:ncols]])
        except ValueError:
            raise CaseError(KEY, f"{src} line {k + 1}: expected {ncols} numbers for a "
                            f"{what[:-1]}, got {lines[k].strip()[:60]!r}") from None
    return np.array(out).reshape(n, ncols)


def _names(col, what, src, where):
    names = col.astype(np.int64)
    if not np.array_equal(names, col):
        k = int(np.flatnonzero(names != col)[0])
        raise CaseError(KEY, f"{src} {where[k]}: {what} name {col[k]:g} is not an integer")
    return names


def _link(net_names, node_index, src, seg_names, seg_where, col, end_word):
    out = np.empty(len(col), np.int64)
    for k, nm in enumerate(col):
        j = node_index.get(nm)
        if j is None:
            raise CaseError(KEY, f"{src} {seg_where[k]}: segment {seg_names[k]} {end_word} at "
                            f"node {nm}, which the node list does not have")
        out[k] = j
    return out


def read_secomb(path: Path, length_unit: float) -> Network:
    src = path.name
    try:
        lines = path.read_text(errors="replace").replace("\r", "").splitlines()
    except OSError as err:
        raise CaseError(KEY, f"cannot read {path}: {err.strerror}") from None
    i = 6
    nseg = _count(lines, i, "segment", src)
    seg = _rows(lines, i + 2, nseg, 5, "segments", src)
    full = [_fields(lines[k]) for k in range(i + 2, i + 2 + nseg)]
    ref = np.array([[float(f[5]), float(f[6])] if len(f) >= 7 else [np.nan, np.nan]
                    for f in full])
    i += 2 + nseg
    nnod = _count(lines, i, "node", src)
    nod = _rows(lines, i + 2, nnod, 4, "nodes", src)
    node_where = [f"line {k + 1}" for k in range(i + 2, i + 2 + nnod)]
    i += 2 + nnod
    nbc = _count(lines, i, "boundary node", src)
    bc = _rows(lines, i + 2, nbc, 4, "boundary nodes", src)
    bc_where = [f"line {k + 1}" for k in range(i + 2, i + 2 + nbc)]
    po2 = [(_fields(lines[k]) + ["nan"] * 5)[4] for k in range(i + 2, i + 2 + nbc)]
    seg_where = [f"line {k + 9}" for k in range(nseg)]
    vessel = np.isin(seg[:, 1], (4, 5))
    seg_where = [w for w, v in zip(seg_where, vessel) if v]
    seg, ref = seg[vessel], ref[vessel]
    seg_names = _names(seg[:, 0], "segment", src, seg_where)
    index_names(seg_names, "segment", src, seg_where)
    node_names = _names(nod[:, 0], "node", src, node_where)
    node_index = index_names(node_names, "node", src, node_where)
    start = _link(node_names, node_index, src, seg_names, seg_where,
                  _names(seg[:, 2], "node", src, seg_where), "starts")
    end = _link(node_names, node_index, src, seg_names, seg_where,
                _names(seg[:, 3], "node", src, seg_where), "ends")
    bc_names = _names(bc[:, 0], "node", src, bc_where)
    bc_node = np.array([node_index.get(nm, -1) for nm in bc_names], np.int64)
    if (bc_node < 0).any():
        k = int(np.flatnonzero(bc_node < 0)[0])
        raise CaseError(KEY, f"{src} {bc_where[k]}: boundary node {bc_names[k]} is not in "
                        "the node list")
    kinds = bc[:, 1]
    if not np.isin(kinds, (PRESSURE, FLOW)).all():
        k = int(np.flatnonzero(~np.isin(kinds, (PRESSURE, FLOW)))[0])
        raise CaseError(KEY, f"{src} {bc_where[k]}: boundary type {kinds[k]:g} (0: pressure, "
                        "2: flow)")
    xyz = nod[:, 1:4] * length_unit
    length = np.linalg.norm(xyz[start] - xyz[end], axis=1)
    value = np.where(kinds == PRESSURE, bc[:, 2] * MMHG, bc[:, 2] * NL_PER_MIN)
    try:
        po2 = np.array([float(p) for p in po2]) * MMHG
    except ValueError:
        raise CaseError(KEY, f"{src}: a boundary node's PO2 is not a number") from None
    return Network(node_names, xyz, seg_names, start, end, seg[:, 4] * length_unit, length,
                   bc_node, kinds.astype(int), value, bc[:, 3], po2, src, seg_where,
                   node_where, bc_where,
                   {"flow": ref[:, 0] * NL_PER_MIN, "hd": ref[:, 1]})


def _csv_table(path: Path, required: tuple, optional: tuple):
    try:
        with path.open(newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError as err:
        raise CaseError(KEY, f"cannot read {path}: {err.strerror}") from None
    if not rows:
        raise CaseError(KEY, f"{path.name}: empty")
    head = [h.strip().lower() for h in rows[0]]
    missing = [c for c in required if c not in head]
    if missing:
        raise CaseError(KEY, f"{path.name} line 1: no column {', '.join(missing)} (columns: "
                        f"{', '.join(required)} [, {', '.join(optional)}])")
    col = {h: k for k, h in enumerate(head)}
    return [(n + 2, r) for n, r in enumerate(rows[1:]) if any(x.strip() for x in r)], col


def _num(path, line, row, col, name, default=None):
    k = col.get(name)
    txt = row[k].strip() if k is not None and k < len(row) else ""
    if txt == "" and default is not None:
        return default
    try:
        return float(txt)
    except ValueError:
        raise CaseError(KEY, f"{path.name} line {line}: {name} {txt!r} is not a number"
                        ) from None


def read_csv(seg_path: Path, node_path: Path, length_unit: float,
             diameter_unit: float) -> Network:
    rows, col = _csv_table(node_path, ("name", "x", "y", "z"), ("bc", "value", "hd", "po2"))
    node_names = np.array([r[col["name"]].strip() for _, r in rows])
    node_where = [f"{node_path.name} line {n}" for n, _ in rows]
    node_index = index_names(node_names, "node", node_path.name, node_where)
    xyz = np.array([[_num(node_path, n, r, col, c) for c in "xyz"] for n, r in rows]
                   ).reshape(-1, 3) * length_unit
    bc_node, kinds, values, hd, po2, bc_where = [], [], [], [], [], []
    for k, (n, r) in enumerate(rows):
        kind = r[col["bc"]].strip().lower() if "bc" in col and col["bc"] < len(r) else ""
        if not kind:
            continue
        if kind not in ("pressure", "flow"):
            raise CaseError(KEY, f"{node_path.name} line {n}: bc {kind!r} (pressure, flow or "
                            "empty)")
        v = _num(node_path, n, r, col, "value")
        bc_node.append(k)
        kinds.append(PRESSURE if kind == "pressure" else FLOW)
        values.append(v * (MMHG if kind == "pressure" else NL_PER_MIN))
        hd.append(_num(node_path, n, r, col, "hd", 0.45))
        po2.append(_num(node_path, n, r, col, "po2", 100.0) * MMHG)
        bc_where.append(f"{node_path.name} line {n}")
    srows, scol = _csv_table(seg_path, ("name", "from", "to", "diameter"), ("length",))
    seg_names = np.array([r[scol["name"]].strip() for _, r in srows])
    seg_where = [f"{seg_path.name} line {n}" for n, _ in srows]
    index_names(seg_names, "segment", seg_path.name, seg_where)
    ends = []
    for (n, r), nm in zip(srows, seg_names):
        pair = []
        for c, word in (("from", "starts"), ("to", "ends")):
            j = node_index.get(r[scol[c]].strip())
            if j is None:
                raise CaseError(KEY, f"{seg_path.name} line {n}: segment {nm} {word} at node "
                                f"{r[scol[c]].strip()}, which {node_path.name} does not have")
            pair.append(j)
        ends.append(pair)
    ends = np.array(ends, np.int64).reshape(-1, 2)
    diameter = np.array([_num(seg_path, n, r, scol, "diameter") for n, r in srows])
    straight = np.linalg.norm(xyz[ends[:, 0]] - xyz[ends[:, 1]], axis=1)
    length = np.array([_num(seg_path, n, r, scol, "length", np.nan) for n, r in srows])
    length = np.where(np.isnan(length), straight, length * length_unit)
    return Network(node_names, xyz, seg_names, ends[:, 0], ends[:, 1],
                   diameter * diameter_unit, length, np.array(bc_node, np.int64),
                   np.array(kinds, int), np.array(values), np.array(hd), np.array(po2),
                   seg_path.name, seg_where, node_where, bc_where)


def read_vtk(path: Path, length_unit: float, diameter_unit: float, array: str) -> Network:
    import meshio

    try:
        mesh = meshio.read(path)
    except Exception as err:  # meshio raises many kinds on a bad file
        raise CaseError(KEY, f"{path.name}: not a VTK file meshio can read ({err})") from None
    pairs, cell_of = [], []
    k = 0
    for block in mesh.cells:
        if block.type not in ("line", "polyline") and not block.type.startswith("line"):
            k += len(block.data)
            continue
        for cell in block.data:
            cell = np.asarray(cell)
            pairs += [(cell[j], cell[j + 1]) for j in range(len(cell) - 1)]
            cell_of += [k] * (len(cell) - 1)
            k += 1
    if not pairs:
        raise CaseError(KEY, f"{path.name}: no line cells (a network is lines or polylines)")
    pairs = np.array(pairs, np.int64)
    cell_of = np.array(cell_of)
    names = {**mesh.point_data, **{n: v for n, v in mesh.cell_data.items()}}
    if array not in names:
        cand = [n for n in names if "diam" in n.lower() or "radius" in n.lower()]
        if array != "auto" or not cand:
            raise CaseError("network.diameter_array", f"{path.name} has no array {array!r} "
                            f"(arrays: {', '.join(names) or 'none'})")
        array = cand[0]
    scale = (2.0 if "radius" in array.lower() else 1.0) * diameter_unit
    if array in mesh.point_data:
        v = np.asarray(mesh.point_data[array], float).reshape(len(mesh.points), -1)[:, 0]
        diameter = 0.5 * (v[pairs[:, 0]] + v[pairs[:, 1]]) * scale
    else:
        blocks = mesh.cell_data[array]
        per_cell = np.concatenate([np.asarray(b, float).reshape(len(b), -1)[:, 0]
                                   for b in blocks])
        diameter = per_cell[cell_of] * scale
    xyz = np.asarray(mesh.points, float)[:, :3] * length_unit
    n = len(xyz)
    seg_where = [f"cell {c}" for c in cell_of]
    return Network(np.arange(n), xyz, np.arange(len(pairs)), pairs[:, 0], pairs[:, 1],
                  diameter, np.linalg.norm(xyz[pairs[:, 0]] - xyz[pairs[:, 1]], axis=1),
                  np.zeros(0, np.int64), np.zeros(0, int), np.zeros(0), np.zeros(0),
                  np.zeros(0), path.name, seg_where, [f"point {i}" for i in range(n)], [])


def with_boundaries(net: Network, entries: tuple) -> Network:
    """Boundary conditions from the case (``[[network.boundary]]``) replacing the file's."""
    index = {nm: i for i, nm in enumerate(net.node_names.tolist())}
    node, kind, value, hd, po2, where = [], [], [], [], [], []
    for k, e in enumerate(entries):
        j = index.get(e.node)
        if j is None and isinstance(e.node, (int, float)) and net.node_names.dtype.kind == "U":
            j = index.get(str(e.node))
        if j is None:
            raise CaseError(f"network.boundary[{k}].node", f"{net.source} has no node "
                            f"{e.node!r}")
        node.append(j)
        kind.append(PRESSURE if e.pressure is not None else FLOW)
        value.append(e.pressure * MMHG if e.pressure is not None else e.flow * NL_PER_MIN)
        hd.append(e.hd)
        po2.append(e.po2 * MMHG)
        where.append(f"network.boundary[{k}]")
    net.bc_node, net.bc_kind = np.array(node, np.int64), np.array(kind, int)
    net.bc_value, net.bc_hd, net.bc_po2 = np.array(value), np.array(hd), np.array(po2)
    net.bc_where = where
    return net


def write_secomb(net: Network, path: Path, title: str = "") -> Path:
    """``net`` in the Secomb format (the reader's units: um, nl/min, mmHg): what NetFlow
    and GreensV4 read.  Segment flows and HD are written as 0 and 0.45 (inputs NetFlow
    ignores)."""
    lines = [title or net.source, "1000 1000 10 box dimensions in microns",
             "10 10 1 number of tissue points in x,y,z directions", "100. outer bound distance",
             "150. max. segment length", "4 maximum number of segments per node",
             f"{net.n_segments} total number of segments",
             "SegName Type StartNode EndNode Diam Flow[nl/min] Hd"]
    names = net.node_names
    lines += [f"{net.seg_names[i]} 5 {names[net.start[i]]} {names[net.end[i]]} "
              f"{net.diameter[i] * 1e6:.6f} 0 0.45 *" for i in range(net.n_segments)]
    lines += [f"{net.n_nodes} number of nodes", "Name x y z"]
    lines += [f"{names[i]} " + " ".join(f"{v * 1e6:.6f}" for v in net.xyz[i]) + " *"
              for i in range(net.n_nodes)]
    lines += [f"{net.bc_node.size} total number of boundary nodes",
              "Node Bctype Press/Flow HD PO2"]
    for j, n in enumerate(net.bc_node):
        value = net.bc_value[j] / (MMHG if net.bc_kind[j] == PRESSURE else NL_PER_MIN)
        lines.append(f"{names[n]} {net.bc_kind[j]} {value:.6f} {net.bc_hd[j]:.6f} "
                     f"{net.bc_po2[j] / MMHG:.6f} *")
    Path(path).write_text("\n".join(lines) + "\n")
    return Path(path)
