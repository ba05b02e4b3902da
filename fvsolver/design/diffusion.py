"""The 3-D solver where the paper's storage section argues by diffusion (docs/storage.md).

Release.  A transport robot releasing oxygen a distance d from a main robot's centre: how
much of the release the main robot (radius a, absorbing) takes.  The source is a sphere of
radius b held at c = 1 in plasma with c -> 0 far away (the cell_robot kind with a spherical
"cell" and ``far_field = "release"``: the exact two-sphere field on the box faces, so the box
does not bias the answer).  The share taken is J_robot / J_source; exactly (the two-sphere
capacitance coefficients, :mod:`fvsolver.geometry.two_spheres`) it is -C_12 / C_11, which
tends to a / d as b / d -> 0 (a point source: the probability that a molecule released at d
ever reaches an absorbing sphere of radius a is a / d) and is within 0.2 % of a / d already
for b = a / 2 at d >= 3 a.

Groups.  n = k^3 absorbing robots on a cubic lattice (centre spacing 2 a + gap) at the centre
of a cube of edge L held at c = 1 (the sphere_in_box kind with several robots).  A compact
absorber of capacitance C at the centre of such a cube takes, to leading order in C / L,

    J = 4 pi D C / (1 - M C / L),     M = 1.7476 (the NaCl Madelung constant)

(:func:`fvsolver.gallery.sphere_in_box_exact` for a sphere; for a cubic group the cube's
symmetry removes the quadrupole term as for the sphere), so the unbounded group's total
uptake is 4 pi D C with C = C_box / (1 + M C_box / L), C_box = J / (4 pi D).  Per robot it is
C / n against a for an isolated robot; the paper's estimate, a group of radius R ~ a n^(1/3)
taking as one sphere of that radius, gives n^(-2/3).
"""

from __future__ import annotations

import math
import time

import numpy as np


def release_share(d: float, dx: float, *, a: float = 1e-6, b: float = 0.5e-6,
                  margin: float = 1e-6) -> dict:
    """The share of a spherical source's release (radius b, centre d from the robot's)
    that an absorbing robot of radius a takes, on a grid of spacing dx, beside -C_12 / C_11
    and a / d (module docstring)."""
    from ..case import case_from_dict
    from ..geometry import build_geometry
    from ..geometry.two_spheres import capacitance
    from ..oxygen import solve_oxygen

    t0 = time.perf_counter()
    case = case_from_dict({"geometry": {"kind": "cell_robot", "cell": "sphere",
                                        "far_field": "release", "cell_diameter": 2 * b,
                                        "gap": d - a - b, "size": d + a + b + 2 * margin},
                           "robots": {"radius": a}, "grid": {"spacing": dx},
                           "output": {"vtk": False, "plots": False}})
    geom = build_geometry(case)
    ox = solve_oxygen(geom, None, case)
    taken, released = float(ox.robot_uptake[0]), float(-ox.robot_uptake[1])
    c11, _, c12 = capacitance(b, a, d)
    share, exact = taken / released, -c12 / c11
    return {"d": d, "dx": dx, "a/dx": a / dx, "share": share, "exact": exact, "a/d": a / d,
            "error_exact": share / exact - 1, "error_point": share / (a / d) - 1,
            "balance": ox.balance_relative_error, "cells": geom.fluid_cells,
            "seconds": time.perf_counter() - t0}


def lattice_centers(k: int, spacing: float) -> list:
    """k^3 centres of a cubic lattice of the given spacing, centred on the origin."""
    x = (np.arange(k) - (k - 1) / 2) * spacing
    return [[float(a), float(b), float(c)] for a in x for b in x for c in x]


def robot_group(k: int, dx: float, *, a: float = 1e-6, gap: float = 0.25e-6,
                edge: float | None = None) -> dict:
    """n = k^3 robots on a cubic lattice in a cube at c = 1: total and per-robot uptake,
    corrected to the unbounded medium (module docstring), against an isolated robot's
    4 pi D a and the estimate n^(-2/3)."""
    from ..case import case_from_dict
    from ..gallery import MADELUNG_NACL
    from ..geometry import build_geometry
    from ..oxygen import solve_oxygen

    t0 = time.perf_counter()
    n = k ** 3
    spacing = 2 * a + gap
    extent = (k - 1) * spacing + 2 * a
    L = edge if edge is not None else max(4 * extent, 12 * a)
    case = case_from_dict({"geometry": {"kind": "sphere_in_box", "size": L},
                           "robots": {"count": n, "radius": a, "layout": "explicit",
                                      "centers": lattice_centers(k, spacing)},
                           "grid": {"spacing": dx}, "output": {"vtk": False, "plots": False}})
    geom = build_geometry(case)
    ox = solve_oxygen(geom, None, case)
    D = case.oxygen.diffusivity
    C_box = float(ox.robot_uptake.sum()) / (4 * math.pi * D)
    C = C_box / (1 + MADELUNG_NACL * C_box / L)
    return {"k": k, "n": n, "dx": dx, "edge": L, "extent": extent,
            "per_robot": C / n / a, "per_robot_box": C_box / n / a,
            "estimate": n ** (-2 / 3), "total": C / a,
            "enclosing_radius": math.sqrt(3) * (k - 1) * spacing / 2 + a,
            "spread": float(ox.robot_uptake.max() / ox.robot_uptake.min()),
            "balance": ox.balance_relative_error, "cells": geom.fluid_cells,
            "seconds": time.perf_counter() - t0}


def group_exponent(rows: list[dict]) -> float:
    """The least-squares slope of log(per-robot uptake) against log n."""
    n = np.log([r["n"] for r in rows])
    u = np.log([r["per_robot"] for r in rows])
    return float(np.polyfit(n, u, 1)[0])


def berg_purcell(n: int, fraction: float) -> float:
    """Berg & Purcell's (1977) estimate of the uptake of a sphere with n absorbing discs of
    radius s on a reflecting surface, over the fully absorbing sphere's:
    n s / (n s + pi a), the caps' radius s = a sin(alpha), 1 - cos(alpha) = 2 fraction / n."""
    s = math.sin(math.acos(1 - 2 * fraction / n))
    return n * s / (n * s + math.pi)


def patched_robot(n: int, fraction: float, dx: float, *, a: float = 1e-6,
                  edge: float = 8e-6) -> dict:
    """One robot with n absorbing patches covering ``fraction`` of its surface at the
    centre of a cube at c = 1 (the rest of its surface reflecting): its uptake corrected
    to the open medium (as for the groups) over 4 pi D a, beside :func:`berg_purcell`."""
    from ..case import case_from_dict
    from ..gallery import MADELUNG_NACL
    from ..geometry import build_geometry
    from ..oxygen import solve_oxygen

    t0 = time.perf_counter()
    case = case_from_dict({"geometry": {"kind": "sphere_in_box", "size": edge},
                           "robots": {"radius": a, "patches": n, "patch_fraction": fraction},
                           "grid": {"spacing": dx}, "output": {"vtk": False, "plots": False}})
    geom = build_geometry(case)
    ox = solve_oxygen(geom, None, case)
    C_box = float(ox.robot_uptake[0]) / (4 * math.pi * case.oxygen.diffusivity)
    C = C_box / (1 + MADELUNG_NACL * C_box / edge)
    return {"n": n, "fraction": fraction, "dx": dx, "a/dx": a / dx,
            "patch_radius_cells": a * math.sin(math.acos(1 - 2 * fraction / n)) / dx,
            "uptake": C / a, "berg_purcell": berg_purcell(n, fraction),
            "balance": ox.balance_relative_error, "cells": geom.fluid_cells,
            "seconds": time.perf_counter() - t0}


def robot_group_in_flow(k: int, mean_speed: float, dx: float, *, a: float = 1e-6,
                        gap: float = 0.25e-6, diameter: float = 16e-6,
                        length: float = 24e-6) -> dict:
    """The same k^3 lattice at the middle of a tube (the capillary kind, ``diameter`` and
    ``length``) with Stokes flow of ``mean_speed`` and c = 1 coming in: the mean uptake of a
    robot of the group (to be set beside one robot's in the same tube and flow, which is
    k = 1), over 4 pi D a."""
    from ..case import case_from_dict
    from ..pipeline import run_case

    t0 = time.perf_counter()
    centers = [[x, y, z + length / 2] for x, y, z in lattice_centers(k, 2 * a + gap)]
    case = case_from_dict({"geometry": {"kind": "capillary", "diameter": diameter,
                                        "length": length},
                           "robots": {"count": len(centers), "layout": "explicit",
                                      "centers": centers, "radius": a},
                           "flow": {"mean_speed": mean_speed}, "grid": {"spacing": dx},
                           "output": {"vtk": False, "plots": False}})
    d = run_case(case).to_dict()
    uptake = np.array([r["uptake"] for r in d["oxygen"]["robots"]])
    alone = 4 * math.pi * case.oxygen.diffusivity * a * case.oxygen.inlet
    return {"k": k, "n": k ** 3, "mean_speed": mean_speed, "dx": dx,
            "per_robot": float(uptake.mean()) / alone,
            "peclet": mean_speed * a / case.oxygen.diffusivity,
            "balance": d["oxygen"]["balance_relative_error"],
            "cells": d["grid"]["fluid_cells"], "seconds": time.perf_counter() - t0}


def release_share_in_flow(d: float, dx: float, *, red_cells: bool, mean_speed: float = 1e-3,
                          value: float = 2.0, a: float = 1e-6, diameter: float = 8e-6,
                          length: float = 34e-6, upstream: float = 8e-6) -> dict:
    """A source robot in a capillary (the C1 tube, ``diameter``), its surface held at
    ``value`` times the inflow's plasma c (``robots.values``), and an absorbing robot d
    downstream on the axis, in Stokes flow of ``mean_speed`` with or without red cells (the
    Pries hematocrit): of the oxygen the source gives out over being an absorber like the
    other, the share the other robot gains,

        s = (J_1(source) - J_1(absorber)) / (J_0(absorber) - J_0(source)).

    With plasma alone the problem is linear and s is the released oxygen's share exactly
    (superposition; independent of ``value``); with red cells, which bind what is released,
    it is the share at that value."""
    from ..case import case_from_dict
    from ..pipeline import run_case

    t0 = time.perf_counter()
    out = []
    for values in ([0.0, 0.0], [value, 0.0]):
        case = case_from_dict({
            "geometry": {"kind": "capillary", "diameter": diameter, "length": length},
            "robots": {"count": 2, "layout": "explicit", "radius": a, "values": values,
                       "centers": [[0.0, 0.0, upstream], [0.0, 0.0, upstream + d]]},
            "flow": {"mean_speed": mean_speed}, "grid": {"spacing": dx},
            "oxygen": {"red_cells": red_cells, "inlet": 3.5e22 if red_cells else 1.0},
            "output": {"vtk": False, "plots": False}})
        s = run_case(case).to_dict()["oxygen"]
        out.append(([r["uptake"] for r in s["robots"]], s["balance_relative_error"]))
    (off, b0), (on, b1) = out
    return {"d": d, "dx": dx, "red_cells": red_cells, "mean_speed": mean_speed,
            "value": value, "share": (on[1] - off[1]) / (off[0] - on[0]),
            "released": -on[0], "balance": max(abs(b0), abs(b1)),
            "seconds": time.perf_counter() - t0}
