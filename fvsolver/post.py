"""Post-processing: per-robot results, O2 balance and vessel profiles -> plain dicts."""

from __future__ import annotations

import numpy as np


def wall_line(geometry) -> tuple[np.ndarray, np.ndarray]:
    """Cells along the wall in the symmetry plane y ~ 0: for each z-layer the fluid cell with
    the largest x (the +x wall: the outer wall of the +x branch, then the main vessel, for the
    Y-vein).  Returns (flat cell indices, arc length s [m]) for the layers that have fluid."""
    grid = geometry.grid
    j = int(np.argmin(np.abs(grid.centers(1))))
    fluid = geometry.fluid_mask()[:, j, :]
    x, z = grid.centers(0), grid.centers(2)
    ks = np.flatnonzero(fluid.any(axis=0))
    i = np.array([np.flatnonzero(fluid[:, k]).max() for k in ks], dtype=int)
    pts = np.column_stack([x[i], z[ks]])
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    flat = np.ravel_multi_index((i, np.full(len(ks), j), ks), grid.shape)
    return flat, s + (z[ks[0]] - grid.origin[2])


def cup_mixed(geometry, flow, concentration) -> tuple[np.ndarray, np.ndarray]:
    """Flow-weighted mean sum(u_z c) / sum(u_z) over each z-layer's fluid cells, vs z [m]."""
    grid = geometry.grid
    uz = flow.cell_velocity()[..., 2] * geometry.fluid_mask()
    flux = uz.sum(axis=(0, 1))
    ok = flux > 0
    cm = (uz * concentration).sum(axis=(0, 1))[ok] / flux[ok]
    return grid.centers(2)[ok] - grid.origin[2], cm


def oxygen_summary(geometry, flow, ox) -> dict:
    robots = [{"index": rb.index, "center": list(rb.center),
               "uptake": float(ox.robot_uptake[k]), "power": float(ox.robot_power[k])}
              for k, rb in enumerate(geometry.robots)]
    out = {"units": "relative (uptake in m^3/s per unit inlet concentration; power at "
                    "c_in = c_lung = 7e22)" if ox.relative else "molecules/m^3, molecules/s",
           "robots": robots, "inflow": ox.inflow, "inflow_diffusive": ox.inflow_diffusive,
           "outflow": ox.outflow, "total_uptake": ox.total_uptake,
           "robot_uptake_total": float(ox.robot_uptake.sum()),
           "volumetric_sink": ox.sink_total,
           "balance_relative_error": ox.balance_relative_error,
           "c_min": float(ox.c.min()), "c_max": float(ox.c.max()),
           "hematocrit": ox.hematocrit, "scheme": ox.scheme,
           "newton_residuals": list(ox.newton_residuals),
           "linear_iterations": list(ox.linear_iterations)}
    if robots:
        out["uptake_mean"] = float(ox.robot_uptake.mean())
    if flow is not None and geometry.open_ends:
        flat, s = wall_line(geometry)
        zs, cm = cup_mixed(geometry, flow, ox.concentration)
        out["profiles"] = {"wall": {"s": s.tolist(),
                                    "c": ox.concentration.ravel()[flat].tolist()},
                           "cup_mixed": {"s": zs.tolist(), "c": cm.tolist()}}
    return out
