"""Synthetic networks for scaling studies: an arterial binary tree by Murray's law, its
capillaries, and a mirrored venous tree back to one outlet.

Generation k of the arterial tree has 2^k segments of diameter d_k = d_0 2^(-k/3) (Murray:
d_parent^3 = sum of d_child^3 for two equal children), each ``aspect`` diameters long, times
a seeded jitter of +-``jitter`` on diameter and length so that bifurcations are uneven and
phase separation acts.  Each terminal artery feeds one capillary (its diameter, jittered),
and the venous tree follows the arterial one back (diameters ``venous_scale`` times
wider) to one outlet; inlet and outlet carry pressures.  Arterial nodes lie in the plane
z = 0 (each child turned +-``angle`` from its parent), the venous tree is their copy in the
plane z = capillary length (``aspect`` times the terminal arteries' mean diameter), and the
capillaries join each terminal artery straight up to its twin: lengths are the nodes'
distances, as every network file has them.  Segments: 2 (2^(g+1) - 1) + 2^g for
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
    # venous nodes: the arterial tree's copy one capillary length above it (z), so that a
    # capillary runs straight up from a terminal artery to its venous twin
    terminal = np.arange(2 ** g - 1, n_art)
    cap_len = aspect * d[terminal].mean()
    off = n_art + 1  # venous node j: off + j (the copy of arterial node j)
    nodes = np.vstack([np.column_stack([xy, np.zeros(len(xy))]),
                       np.column_stack([xy, np.full(len(xy), cap_len)])])
    start = np.concatenate([art_start, terminal + 1, art_end + off])  # veins flow back
    end = np.concatenate([art_end, terminal + 1 + off, art_start + off])
    cap_d = d[terminal] * (1 + jitter * rng.uniform(-1, 1, terminal.size))
    diameter = np.concatenate([d, cap_d, d * venous_scale])
    xyz = nodes
    length = np.linalg.norm(xyz[start] - xyz[end], axis=1)
    m = len(start)
    return Network(np.arange(len(nodes)), xyz, np.arange(m), start, end, diameter, length,
                   np.array([0, off]), np.array([PRESSURE, PRESSURE]),
                   np.array([inlet_pressure, outlet_pressure]), np.array([hd, hd]),
                   np.array([po2, po2]), f"murray_tree(generations={g}, seed={seed})")

