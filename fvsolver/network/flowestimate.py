"""A network that FlowEstimate wrote, made into a NetFlow-format input fvsolver reads.

T. W. Secomb's FlowEstimate estimates the flows of a network whose boundary conditions are
partly unknown (Fry et al., Microcirculation 19 (2012) 530) and writes the result as
``NetworkNew.dat``: the Secomb format (:mod:`.formats`) with, on every boundary line, the
flow into the network (nl/min) and, in the bctype column, a class code (4-9: in- or outflow
arteriole, capillary or venule) instead of NetFlow's 0 (pressure) or 2 (flow).

:func:`to_netflow` turns every boundary line into a flow condition (bctype 2, the same
value) and, in each connected piece of the network, the boundary node of largest outflow
into a pressure condition (bctype 0, ``pressure`` mmHg): flows fixed at every other
boundary fix the flow everywhere, and one pressure per piece fixes its pressure level (a
piece with flow conditions only has its pressures undetermined, which fvsolver refuses).
The given flows of a piece sum to the rounding of the file (3e-5 nl/min of ~1e3 on the
cortex network of docs/networks.md); its pressure node takes the difference.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from .formats import _count, _fields


def to_netflow(src: Path, dst: Path, pressure: float = 10.0) -> Path:
    """Write ``dst``, the FlowEstimate output ``src`` with NetFlow boundary conditions
    (module docstring); ``pressure`` in mmHg.  The sections are found as
    :func:`.formats.read_secomb` finds them (the same count lines and errors)."""
    src, dst = Path(src), Path(dst)
    lines = src.read_text().splitlines()
    i_seg = 6
    n_seg = _count(lines, i_seg, "segment", src.name)
    i_nod = i_seg + 2 + n_seg
    n_nod = _count(lines, i_nod, "node", src.name)
    i_bc = i_nod + 2 + n_nod
    n_bc = _count(lines, i_bc, "boundary node", src.name)
    segs = [_fields(lines[i_seg + 2 + k]) for k in range(n_seg)]
    index = {_fields(lines[i_nod + 2 + k])[0]: k for k in range(n_nod)}
    bcs = [_fields(lines[i_bc + 2 + k]) for k in range(n_bc)]
    a = np.array([index[s[2]] for s in segs])
    b = np.array([index[s[3]] for s in segs])
    graph = sp.coo_matrix((np.ones(n_seg), (a, b)), shape=(n_nod, n_nod))
    _, piece = connected_components(graph, directed=False)
    bc_piece = np.array([piece[index[r[0]]] for r in bcs])
    inflow = np.array([float(r[2]) for r in bcs])
    fixed = {int(np.flatnonzero(bc_piece == p)[np.argmin(inflow[bc_piece == p])])
             for p in np.unique(bc_piece)}
    out = lines[:i_bc + 2]
    for k, r in enumerate(bcs):
        kind, value = (0, f"{pressure:g}") if k in fixed else (2, r[2])
        out.append(" ".join([r[0], str(kind), value, *r[3:]]))
    dst.write_text("\n".join(out + lines[i_bc + 2 + n_bc:]) + "\n")
    return dst
