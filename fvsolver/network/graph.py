"""A vessel network as arrays: nodes with coordinates, segments between them, boundary nodes.

Everything is SI inside (m, Pa, m^3/s); the readers (:mod:`.formats`) convert.  A segment is
a straight cylinder from ``start`` to ``end`` (node indices) of ``diameter`` and ``length``
(the distance of its nodes unless the file gives one).  A boundary node ends exactly one
segment and carries a pressure or an inflow (positive into the network), the discharge
hematocrit and the PO2 of blood that enters there.

:func:`check_network` refuses what no solve can mean, naming the element: dangling or
repeated names, zero or negative diameters and lengths, segments that join a node to itself,
boundary nodes inside the network, connected pieces without a pressure condition, and
lengths or diameters whose size says the units are off (a blood vessel is 2 um to 5 cm wide;
a segment shorter than 1e-3 of its diameter or longer than 1e5 of it says the coordinates
and the diameters are in different units).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..errors import CaseError

PRESSURE, FLOW = 0, 2  # boundary kinds (the Secomb format's codes)
DIAMETER_RANGE = (2e-6, 5e-2)  # m: capillaries (rat and human) to the vena cava
ASPECT_RANGE = (1e-3, 1e5)  # plausible segment length / diameter


@dataclass
class Network:
    """Nodes, segments and boundary conditions (module docstring).  ``source`` names the
    file for messages; ``where_segment`` / ``where_node`` map an index to how the file
    names it ("line 12", "cell 3")."""

    node_names: np.ndarray  # (n,) int64 or str, as the file names them
    xyz: np.ndarray  # (n, 3) m
    seg_names: np.ndarray  # (m,)
    start: np.ndarray  # (m,) node index
    end: np.ndarray  # (m,) node index
    diameter: np.ndarray  # (m,) m
    length: np.ndarray  # (m,) m
    bc_node: np.ndarray  # (b,) node index
    bc_kind: np.ndarray  # (b,) PRESSURE | FLOW
    bc_value: np.ndarray  # (b,) Pa or m^3/s into the network
    bc_hd: np.ndarray  # (b,) inflow discharge hematocrit
    bc_po2: np.ndarray  # (b,) inflow PO2, Pa
    source: str = "network"
    seg_where: list = field(default_factory=list)  # per segment: "line 12"
    node_where: list = field(default_factory=list)
    bc_where: list = field(default_factory=list)
    reference: dict = field(default_factory=dict)  # the file's own flow [m^3/s] and hd

    @property
    def n_nodes(self) -> int:
        return len(self.xyz)

    @property
    def n_segments(self) -> int:
        return len(self.start)

    def segment(self, i: int) -> str:
        where = f" ({self.seg_where[i]})" if self.seg_where else ""
        return f"segment {self.seg_names[i]}{where}"

    def node(self, i: int) -> str:
        where = f" ({self.node_where[i]})" if self.node_where else ""
        return f"node {self.node_names[i]}{where}"

    def incidence(self) -> sp.csr_matrix:
        """A (m x n): +1 at a segment's start node, -1 at its end node."""
        m, n = self.n_segments, self.n_nodes
        rows = np.repeat(np.arange(m), 2)
        cols = np.column_stack([self.start, self.end]).ravel()
        vals = np.tile([1.0, -1.0], m)
        return sp.csr_matrix((vals, (rows, cols)), shape=(m, n))

    def degree(self) -> np.ndarray:
        return np.bincount(np.concatenate([self.start, self.end]), minlength=self.n_nodes)

    def subset(self, keep: np.ndarray) -> Network:
        """The network of the segments where ``keep`` (bool per segment) holds, with the
        nodes they use (boundary nodes that lose their segment are dropped)."""
        used = np.zeros(self.n_nodes, bool)
        used[self.start[keep]] = used[self.end[keep]] = True
        new = -np.ones(self.n_nodes, np.int64)
        new[used] = np.arange(used.sum())
        bc = used[self.bc_node]
        pick = np.flatnonzero(keep)
        return Network(
            self.node_names[used], self.xyz[used], self.seg_names[keep], new[self.start[keep]],
            new[self.end[keep]], self.diameter[keep], self.length[keep], new[self.bc_node[bc]],
            self.bc_kind[bc], self.bc_value[bc], self.bc_hd[bc], self.bc_po2[bc], self.source,
            [self.seg_where[i] for i in pick] if self.seg_where else [],
            [w for w, u in zip(self.node_where, used) if u] if self.node_where else [],
            [w for w, k in zip(self.bc_where, bc) if k] if self.bc_where else [],
            {k: v[keep] for k, v in self.reference.items()})


def index_names(names, what: str, source: str, where) -> dict:
    """name -> index, refusing a repeated name (naming both places)."""
    seen: dict = {}
    for i, nm in enumerate(names):
        if nm in seen:
            raise CaseError("network.path", f"{source}: {what} {nm} is defined twice "
                            f"({where[seen[nm]]} and {where[i]})")
        seen[nm] = i
    return seen


def check_network(net: Network) -> None:
    """Refuse a network no solve can mean (module docstring); one message naming the
    element and where the file has it."""
    key, src = "network.path", net.source
    if net.n_segments == 0:
        raise CaseError(key, f"{src}: no vessel segments")
    for arr, what in ((net.diameter, "diameter"), (net.length, "length")):
        bad = np.flatnonzero(~(np.isfinite(arr) & (arr > 0)))
        if bad.size:
            i = bad[0]
            raise CaseError(key, f"{src}: {net.segment(i)} has {what} {arr[i]:g} m (must be "
                            f"> 0; {bad.size} such segments)")
    loops = np.flatnonzero(net.start == net.end)
    if loops.size:
        raise CaseError(key, f"{src}: {net.segment(loops[0])} starts and ends at "
                        f"{net.node(net.start[loops[0]])}")
    d_med = float(np.median(net.diameter))
    lo, hi = DIAMETER_RANGE
    if not lo <= d_med <= hi:
        factor = "1e3 or 1e6" if d_med < lo else "1e-3 or 1e-6"
        raise CaseError(key, f"{src}: the median diameter is {d_med:.3g} m, outside any "
                        f"blood vessel's {lo:g} ... {hi:g} m: are the units off by {factor}? "
                        "(network.length_unit)")
    for i in (int(np.argmin(net.diameter)), int(np.argmax(net.diameter))):
        if not lo / 10 <= net.diameter[i] <= hi * 10:
            raise CaseError(key, f"{src}: {net.segment(i)} has diameter {net.diameter[i]:.3g}"
                            " m, off the network's scale by 1e3 or more (units?)")
    aspect = float(np.median(net.length / net.diameter))
    if not ASPECT_RANGE[0] <= aspect <= ASPECT_RANGE[1]:
        raise CaseError(key, f"{src}: segments are a median {aspect:.3g} diameters long: "
                        "the coordinates and the diameters cannot be in the same units "
                        "(network.length_unit, network.diameter_unit)")
    deg = net.degree()
    if net.bc_node.size == 0:
        raise CaseError(key, f"{src}: no boundary nodes (at least one pressure condition "
                        "is needed)")
    dup = index_names(net.bc_node, "boundary node", src,
                      net.bc_where or [f"entry {i}" for i in range(len(net.bc_node))])
    del dup
    inner = np.flatnonzero(deg[net.bc_node] != 1)
    if inner.size:
        b = inner[0]
        raise CaseError(key, f"{src}: boundary {net.node(net.bc_node[b])} joins "
                        f"{deg[net.bc_node[b]]} segments (a boundary node ends one segment)")
    for arr, what, rng in ((net.bc_hd, "inflow HD", (0, 1)), (net.bc_po2, "inflow PO2",
                                                            (0, np.inf))):
        bad = np.flatnonzero(~((arr >= rng[0]) & (arr < rng[1])))
        if bad.size:
            b = bad[0]
            raise CaseError(key, f"{src}: boundary {net.node(net.bc_node[b])} has {what} "
                            f"{arr[b]:g} (must be in [{rng[0]}, {rng[1]}))")
    bad = np.flatnonzero(~np.isfinite(net.bc_value))
    if bad.size:
        raise CaseError(key, f"{src}: boundary {net.node(net.bc_node[bad[0]])} has no "
                        "finite value")
    n_pieces, label = connected_components(
        sp.coo_matrix((np.ones(net.n_segments), (net.start, net.end)),
                      shape=(net.n_nodes,) * 2), directed=False)
    unused = np.flatnonzero(deg == 0)
    with_pressure = np.zeros(n_pieces, bool)
    with_pressure[label[net.bc_node[net.bc_kind == PRESSURE]]] = True
    with_pressure[label[unused]] = True  # a node no segment uses is no piece of the network
    lonely = np.flatnonzero(~with_pressure)
    if lonely.size:
        piece = np.flatnonzero(label == lonely[0])
        seg = np.flatnonzero(np.isin(net.start, piece))[0]
        what = ("has no pressure condition" if n_pieces - unused.size == 1 else
                f"is one of {n_pieces - unused.size} disconnected pieces and has no pressure "
                "condition")
        raise CaseError(key, f"{src}: the network's piece with {piece.size} nodes (with "
                        f"{net.segment(seg)}) {what}: its pressures are undetermined")
