"""Synthetic networks for scaling studies: an arterial binary tree by Murray's law, its
capillaries, and a mirrored venous tree back to one outlet.

Generation k of the arterial tree has 2^k segments of diameter d_k = d_0 2^(-k/3) (Murray:
d_parent^3 = sum of d_child^3 for two equal children), each ``aspect`` diameters long, times
a seeded jitter of +-``jitter`` on diameter and length so that bifurcations are uneven and
phase separation acts.  Each terminal artery feeds one capillary (its diameter, jittered),
and the venous tree mirrors the arterial one (diameters ``venous_scale`` times wider),
meeting at one outlet; inlet and outlet carry pressures.  Nodes lie in the plane (each child
turned +-``angle`` from its parent), so the tree draws; segment lengths are the generated
ones (the drawing stretches the capillaries across the mirror).  Segments: 2 (2^(g+1) - 1) + 2^g for
``generations`` = g; g = 18 is about 1.3e6.
"""

from __future__ import annotations

import numpy as np

from .formats import MMHG
from .graph import PRESSURE, Network


def murray_tree(generations: int, *, root_diameter: float = 500e-6, aspect: float = 10.0,
                jitter: float = 0.1, venous_scale: float = 1.2, angle: float = 0.5,
                inlet_pressure: float = 80 * MMHG, outlet_pressure: float = 10 * MMHG,
                hd: float = 0.45, po2: float = 95 * MMHG, seed: int = 0) -> Network:
    rng = np.random.Generator(np.random.PCG64(seed))
    g = generations
    n_art = 2 ** (g + 1) - 1  # arterial segments: heap order, children of i: 2i+1, 2i+2
    gen = np.floor(np.log2(np.arange(n_art) + 1)).astype(int)
    d = root_diameter * 2.0 ** (-gen / 3) * (1 + jitter * rng.uniform(-1, 1, n_art))
    L = aspect * d * (1 + jitter * rng.uniform(-1, 1, n_art))
    # arterial nodes: node 0 the inlet, node i + 1 the end of segment i
    xy = np.zeros((n_art + 1, 2))
    heading = np.zeros(n_art)
    for k in range(g + 1):
        seg = np.arange(2 ** k - 1, 2 ** (k + 1) - 1)
        parent = (seg - 1) // 2
        if k == 0:
            heading[seg] = 0.0
            start = np.zeros((1, 2))
        else:
            side = np.where(seg % 2 == 1, 1.0, -1.0)
            heading[seg] = heading[parent] + side * angle
            start = xy[parent + 1]
        xy[seg + 1] = start + L[seg, None] * np.column_stack([np.cos(heading[seg]),
                                                              np.sin(heading[seg])])
    art_start = np.concatenate([[0], (np.arange(1, n_art) - 1) // 2 + 1])
    art_end = np.arange(n_art) + 1
    # venous nodes: the mirror image (x -> 2 X - x), offset by the capillary length
    terminal = np.arange(2 ** g - 1, n_art)
    cap_len = aspect * d[terminal].mean()
    span = xy[:, 0].max()
    vxy = np.column_stack([2 * span + 2 * cap_len - xy[:, 0], xy[:, 1]])
    off = n_art + 1  # venous node j: off + j (mirror of arterial node j)
    ven_start = art_end + off  # venous segments flow from the mirrored end to the root
    ven_end = art_start + off
    cap_start = terminal + 1
    cap_end = terminal + 1 + off
    cap_d = d[terminal] * (1 + jitter * rng.uniform(-1, 1, terminal.size))
    nodes = np.vstack([xy, vxy])
    start = np.concatenate([art_start, cap_start, ven_start])
    end = np.concatenate([art_end, cap_end, ven_end])
    diameter = np.concatenate([d, cap_d, d * venous_scale])
    xyz = np.column_stack([nodes, np.zeros(len(nodes))])
    # lengths as generated (a capillary aspect diameters long), not the drawing's distances
    length = np.concatenate([L, aspect * cap_d, L])
    m = len(start)
    return Network(np.arange(len(nodes)), xyz, np.arange(m), start, end, diameter, length,
                   np.array([0, off]), np.array([PRESSURE, PRESSURE]),
                   np.array([inlet_pressure, outlet_pressure]), np.array([hd, hd]),
                   np.array([po2, po2]), f"murray_tree(generations={g}, seed={seed})")

