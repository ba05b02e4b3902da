"""Post-processing: per-robot results, O2 balance and vessel profiles -> plain dicts."""

from __future__ import annotations

import numpy as np

from .result import OxygenTotals, Profile, robot_results


def wall_value(c1, c2, d1, d2):
    """c on an impermeable wall from the values c1, c2 at distances d1 < d2 from it: with
    zero normal gradient c ~ c_w + a d^2 near the wall, so a = (c2 - c1) / (d2^2 - d1^2) and
    c_w = c1 - a d1^2 (second order; clipped at 0)."""
    a = (c2 - c1) / (d2 * d2 - d1 * d1)
    return np.clip(c1 - a * d1 * d1, 0.0, None)


def wall_line(geometry, concentration) -> tuple[np.ndarray, np.ndarray]:
    """c on the vessel wall along the geometry's :class:`~fvsolver.geometry.WallLine`: in the
    grid row nearest y = 0, on the ``side`` of x (for the Y-vein's +x side: the outer wall of
    branch 0, then the main vessel), against arc length s [m].

    In each z-layer the outermost fluid cell (centre x_1) and its inner neighbour (x_2) of
    the row are used, with the wall at x_w found on the true surface (sub-voxel).  The wall
    is impermeable, so c ~ c_w + a (x - x_w)^2 near it; the two cells give

        a = (c_2 - c_1) / (d_2^2 - d_1^2),  c_w = c_1 - a d_1^2,   d_i = x_w - x_i,

    a wall value that does not zigzag with the staircase of an inclined wall.
    """
    return wall_arc(geometry, wall_samples(geometry, concentration))


def wall_samples(geometry, concentration, own: np.ndarray | None = None) -> np.ndarray:
    """Per z-layer of ``geometry``'s grid (:func:`wall_line`): (global x index of the
    outermost fluid cell of the row among the x-layers ``own`` (a mask over the grid's
    x-layers; default all), x_w, c_w), NaN where those layers have no fluid in the row.
    The inner neighbour may lie outside ``own`` (a PETSc slab's ghost layer); ranks combine
    their samples with :func:`combine_wall_samples`."""
    grid = geometry.grid
    side = geometry.wall_line.side
    j = grid.nearest(1)
    fluid = geometry.fluid_mask()[:, j, :]
    mine = fluid if own is None else fluid & np.asarray(own)[:, None]
    x, y, z = grid.centers(0), grid.centers(1)[j], grid.centers(2)
    out = np.full((grid.shape[2], 3), np.nan)
    ks = np.flatnonzero(mine.any(axis=0))
    if side > 0:  # outermost fluid row on the wall's side, and its inner neighbour
        i1 = mine.shape[0] - 1 - np.argmax(mine[::-1, ks], axis=0)
    else:
        i1 = np.argmax(mine[:, ks], axis=0)
    i2 = np.clip(i1 - side, 0, fluid.shape[0] - 1)
    p = np.column_stack([x[i1], np.full(len(ks), y), z[ks]])
    hx = side * grid.spacing[0]
    xw = p[:, 0] + geometry.wall_step(p, 0, hx) * hx
    c1 = concentration[i1, j, ks]
    has2 = (i2 != i1) & fluid[i2, ks]
    c2 = np.where(has2, concentration[i2, j, ks], c1)
    d1 = np.abs(xw - x[i1])
    out[ks] = np.column_stack([i1 + grid.first[0], xw,
                               wall_value(c1, c2, d1, d1 + grid.spacing[0])])
    return out


def combine_wall_samples(samples: np.ndarray, side: int) -> np.ndarray:
    """The whole row's samples from every rank's (shape (ranks, nz, 3)): per z-layer the
    one of the outermost cell on the wall's side."""
    key = np.where(np.isnan(samples[..., 0]), -np.inf, side * samples[..., 0])
    best = np.argmax(key, axis=0)
    return samples[best, np.arange(samples.shape[1])]


def wall_arc(geometry, samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(arc length s [m] along the sampled wall points (x_w, z), c_w) of the z-layers that
    have samples."""
    ks = np.flatnonzero(~np.isnan(samples[:, 0]))
    z = geometry.grid.centers(2)
    pts = np.column_stack([samples[ks, 1], z[ks]])
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    return s + (z[ks[0]] - geometry.grid.origin[2]), samples[ks, 2]


def cup_sums(uz: np.ndarray, fluid: np.ndarray, concentration: np.ndarray) -> np.ndarray:
    """(sum(u_z), sum(u_z c)) over each z-layer's fluid cells, shape (2, nz): the parts of
    :func:`cup_mixed` that ranks sum over their own layers."""
    uz = uz * fluid
    return np.stack([uz.sum(axis=(0, 1)), (uz * concentration).sum(axis=(0, 1))])


def cup_profile(geometry, sums: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    flux, uc = sums
    ok = flux > 0
    return geometry.grid.centers(2)[ok] - geometry.grid.origin[2], uc[ok] / flux[ok]


def cup_mixed(geometry, flow, concentration) -> tuple[np.ndarray, np.ndarray]:
    """Flow-weighted mean sum(u_z c) / sum(u_z) over each z-layer's fluid cells, vs z [m]."""
    sums = cup_sums(flow.cell_velocity()[..., 2], geometry.fluid_mask(), concentration)
    return cup_profile(geometry, sums)


def oxygen_totals(geometry, flow, ox) -> OxygenTotals:
    """The oxygen part of a voxel run's record from its field ``ox``: the balance, per-robot
    uptake and power, and, in flow through open ends, the cup-mixed and wall profiles (and
    the wall layer's)."""
    profiles = None
    if flow is not None and geometry.open_ends:
        zs, cm = cup_mixed(geometry, flow, ox.concentration)
        profiles = {"cup_mixed": Profile(tuple(zs.tolist()), tuple(cm.tolist()))}
        if geometry.wall_line is not None:
            s, cw = wall_line(geometry, ox.concentration)
            profiles["wall"] = Profile(tuple(s.tolist()), tuple(cw.tolist()))
        if ox.wall_layer is not None:
            profiles["wall_layer"] = ox.wall_layer.profile()
    return OxygenTotals(
        ox.relative, robot_results(geometry.robots, ox.robot_uptake, ox.robot_power),
        ox.inflow, ox.inflow_diffusive, ox.outflow, ox.total_uptake, ox.sink_total,
        ox.balance_relative_error, float(ox.c.min()), float(ox.c.max()), ox.hematocrit,
        ox.scheme, tuple(ox.newton_residuals), tuple(ox.linear_iterations), profiles,
        None if ox.wall_layer is None else ox.wall_layer.stats())


def oxygen_summary(geometry, flow, ox) -> dict:
    """summary.json's ``oxygen`` table of a voxel run (:func:`oxygen_totals`)."""
    return oxygen_totals(geometry, flow, ox).to_dict()


def relative_power_rows(runs) -> list[dict]:
    """Rows of relative_power.csv from (point values, summary.json content) pairs of a
    capillary study: per point its layout, mean speed and theta, and the average and
    last-robot uptake relative to those of the uniform theta = 0 point at the same speed
    (power is proportional to uptake; None where the sweep has no such point), and the
    average and last-robot power [W] themselves."""
    def uptake(d):
        return np.array([r["uptake"] for r in d["oxygen"]["robots"]])

    def power(d):
        return np.array([r["power"] for r in d["oxygen"]["robots"]])

    ref = {d["case"]["flow"]["mean_speed"]: uptake(d) for _, d in runs
           if d["case"]["robots"]["theta_deg"] == 0
           and d["case"]["robots"]["layout"] == "uniform"}
    rows = []
    for _, d in runs:
        speed, u = d["case"]["flow"]["mean_speed"], uptake(d)
        base = ref.get(speed)
        rows.append({"layout": d["case"]["robots"]["layout"], "mean_speed": speed,
                     "theta_deg": d["case"]["robots"]["theta_deg"], "robots": len(u),
                     "average": float(u.mean() / base.mean()) if base is not None else None,
                     "last": float(u[-1] / base[-1]) if base is not None else None,
                     "average_power": float(power(d).mean()), "last_power": float(power(d)[-1])})
    return sorted(rows, key=lambda r: (r["layout"], r["mean_speed"], r["theta_deg"]))


def profile_rows(runs) -> list[dict]:
    """Rows of profiles.csv from (name, summary.json content) pairs of a vein study: per
    point and profile (wall, cup_mixed) the distance s [m] and c, one row per sample."""
    rows = []
    for name, d in runs:
        for key, prof in d["oxygen"].get("profiles", {}).items():
            rows += [{"point": name, "profile": key, "s": s, "c": c}
                     for s, c in zip(prof["s"], prof["c"])]
    return rows
