"""Standard problems with known answers, shared by the tests, ``fvsolver validate`` and docs.

Each function builds a small case, solves it and returns plain numbers; nothing is written.
"""

from __future__ import annotations

import math

import numpy as np

from .case import case_from_dict
from .flow import solve_flow
from .geometry import build_geometry


def capillary_case(dx: float, *, robots: int = 5, theta_deg: float = 0.0, length=None,
                   mean_speed: float = 1e-3, **flow):
    raw = {"geometry": {"kind": "capillary"}, "robots": {"count": robots, "theta_deg": theta_deg},
           "grid": {"spacing": dx}, "flow": {"mean_speed": mean_speed, **flow},
           "output": {"vtk": False, "plots": False}}
    if length is not None:
        raw["geometry"]["length"] = length
    return case_from_dict(raw)


def poiseuille_resistance(radius_cells: float, *, length_cells: int = 8, **flow) -> dict:
    """Empty 8 um capillary at R/dx = radius_cells, solved in 3-D: resistance dp/Q against the
    exact 8 mu L / (pi R^4).  A short tube suffices (the discrete solution is z-invariant)."""
    R = 4e-6
    dx = R / radius_cells
    case = capillary_case(dx, robots=0, length=length_cells * dx, **flow)
    geom = build_geometry(case)
    f = solve_flow(geom, case.flow)
    exact = 8 * case.flow.viscosity * geom.length / (math.pi * R ** 4)
    measured = f.pressure_drop / f.flow_rate
    return {"dx": dx, "R/dx": radius_cells, "resistance": measured, "exact": exact,
            "error": measured / exact - 1.0, "geometry": geom, "flow": f,
            "mean_speed": case.flow.mean_speed}


def observed_order(h, err) -> float:
    """Slope of log|err| against log h by least squares (np.polyfit)."""
    return float(np.polyfit(np.log(h), np.log(np.abs(err)), 1)[0])


def poiseuille_convergence(radii=(5, 8, 10, 16, 20)) -> dict:
    rows = [poiseuille_resistance(r) for r in radii]
    h = [r["dx"] for r in rows]
    e = [r["error"] for r in rows]
    return {"rows": rows, "order": observed_order(h, e)}


def mirror_asymmetry(flow, geometry, mean_speed: float) -> float:
    """max |u_z(x, y) - u_z(-x, y)|, |u_z(x, -y)|, |u_z(y, x)| differences over U, for an
    empty tube (the voxelization is symmetric under x -> -x, y -> -y and x <-> y)."""
    uz = flow.velocity_faces[2]
    d = max(np.abs(uz - uz[::-1, :, :]).max(), np.abs(uz - uz[:, ::-1, :]).max())
    if uz.shape[0] == uz.shape[1]:
        d = max(d, np.abs(uz - uz.transpose(1, 0, 2)).max())
    return float(d / mean_speed)


def solid_velocity(flow, geometry) -> float:
    """max |u| over faces whose centre is not in the fluid (must be exactly 0)."""
    out = 0.0
    for a in range(3):
        solid = ~geometry.fluid_mask(a)
        if solid.any():
            out = max(out, float(np.abs(flow.velocity_faces[a][solid]).max()))
    return out


def robot_resistance(dx: float, theta_deg: float) -> dict:
    """C1 with 5 robots: pressure drop with robots / without, at equal flow."""
    case = capillary_case(dx, theta_deg=theta_deg)
    geom = build_geometry(case)
    f = solve_flow(geom, case.flow)
    return {"dx": dx, "theta_deg": theta_deg, "ratio": f.pressure_drop / f.pressure_drop_empty,
            "pressure_drop": f.pressure_drop, "pressure_drop_empty": f.pressure_drop_empty,
            "divergence": f.divergence_max * dx / case.flow.mean_speed,
            "solid_velocity": solid_velocity(f, geom), "iterations": f.info.iterations,
            "flow": f, "geometry": geom}


def y_vein_flow(dx: float = 0.2e-3) -> dict:
    """C3 merging vein: outlet profile, equal-pressure inlets.  Flow split and balance."""
    case = case_from_dict({"geometry": {"kind": "y_vein"}, "grid": {"spacing": dx}})
    geom = build_geometry(case)
    f = solve_flow(geom, case.flow)
    q_out = f.outflow_rate
    q_in = sum(f.branch_flows.values())
    return {"dx": dx, "branch_flows": f.branch_flows, "outflow": q_out,
            "split": {k: v / q_out for k, v in f.branch_flows.items()},
            "balance": abs(q_in - q_out) / q_out,
            "divergence": f.divergence_max * dx / case.flow.mean_speed,
            "flow": f, "geometry": geom}
