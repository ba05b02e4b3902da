"""PNG figures of studies: the capillary placement study (relative power against theta),
its comparison with another study, the placement optimiser, the cell-robot gap study."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .plots import _draw_slice, _plt, _save, _save_untight


def relative_power_layout_figure(rows: list[dict], layout: str, path: str | Path) -> Path:
    """One layout of the paper's relative-power figure: against theta, the average of the
    robots (solid) and the last robot (dashed) per mean speed, each relative to the uniform
    theta = 0 point at the same speed (rows of :func:`fvsolver.post.relative_power_rows`)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    mine = [r for r in rows if r["layout"] == layout]
    for speed in sorted({r["mean_speed"] for r in mine}, reverse=True):
        pts = sorted((r for r in mine if r["mean_speed"] == speed), key=lambda r: r["theta_deg"])
        th = [r["theta_deg"] for r in pts]
        line, = ax.plot(th, [r["average"] for r in pts], "-", marker="o", ms=3,
                        label=f"{speed * 1e3:g} mm/s, average")
        ax.plot(th, [r["last"] for r in pts], "--", marker="s", ms=3, color=line.get_color(),
                label=f"{speed * 1e3:g} mm/s, robot {pts[0]['robots']}")
    ax.set_xlabel("offset angle theta [deg]")
    ax.set_ylabel("power relative to uniform theta = 0")
    ax.set_title(f"{layout} spacing")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(plt, fig, path)


def relative_power_figure(rows: list[dict], path: str | Path) -> Path:
    """Every layout and speed of a capillary study in one figure: average (solid) and last
    robot (dashed) against theta (rows of :func:`fvsolver.post.relative_power_rows`)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(10, 4.5))
    for layout, speed in sorted({(r["layout"], r["mean_speed"]) for r in rows}):
        pts = sorted((r for r in rows if (r["layout"], r["mean_speed"]) == (layout, speed)),
                     key=lambda r: r["theta_deg"])
        name = f"{layout}, {speed * 1e3:g} mm/s"
        th = [r["theta_deg"] for r in pts]
        line, = ax.plot(th, [r["average"] for r in pts], "o-", label=f"average ({name})")
        ax.plot(th, [r["last"] for r in pts], "s--", color=line.get_color(),
                label=f"last robot ({name})")
    ax.set_xlabel("offset angle theta [deg]")
    ax.set_ylabel("power relative to uniform theta = 0")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, bbox_to_anchor=(1.02, 1.0), loc="upper left")
    return _save(plt, fig, path)


def optimize_convergence_figure(history: list[dict], path: str | Path) -> Path:
    """Each optimisation's objective per evaluation (dots) and the best so far (line), in
    the order the optimiser asked (rows of history.csv, :mod:`fvsolver.optimize`), relative
    to the run's best reference (the paper's layouts) so that runs at different speeds share
    one axis."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    for run in dict.fromkeys(r["run"] for r in history):
        rows = [r for r in history if r["run"] == run]
        f = np.array([r.get("objective") if r.get("objective") is not None else -np.inf
                      for r in rows], float)
        ref = max((v for r, v in zip(rows, f) if r["phase"] == "reference"), default=1.0)
        f = f / (ref if np.isfinite(ref) and ref > 0 else 1.0)
        i = np.arange(len(f))
        line, = ax.plot(i, np.maximum.accumulate(np.where(np.isfinite(f), f, -np.inf)), "-",
                        label=f"{run}: best so far")
        ax.plot(i, np.where(np.isfinite(f), f, np.nan), ".", ms=3, color=line.get_color())
        polish = [k for k, r in enumerate(rows) if r["phase"] == "polish"]
        if polish:
            ax.axvline(polish[0], color=line.get_color(), ls=":", lw=0.8)
    ax.set_xlabel("evaluation (dotted line: local polish starts)")
    ax.set_ylabel("objective / best paper layout")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(plt, fig, path)


def optimum_powers_figure(runs: list[dict], path: str | Path) -> Path:
    """Per-robot power of each optimum beside the paper's layouts (optimum.json's runs)."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(runs), figsize=(5 * len(runs), 4), squeeze=False)
    for ax, run in zip(axes[0], runs):
        bars = {"optimum": run["power"], **{f"{k}, theta = 0": v["power"]
                                             for k, v in run["references"].items()}}
        width = 0.8 / len(bars)
        for j, (name, p) in enumerate(bars.items()):
            ax.bar(np.arange(len(p)) + (j - (len(bars) - 1) / 2) * width,
                   np.asarray(p) * 1e12, width, label=name)
        ax.set_xlabel("robot (upstream first)")
        ax.set_ylabel("power [pW]")
        ax.set_title(run["label"])
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3, axis="y")
    return _save(plt, fig, path)


def power_comparison_figure(studies: dict, layout: str, path: str | Path) -> Path:
    """Absolute power against theta of several capillary studies, one layout: per study and
    speed the robots' average (solid) and the last robot (dashed); ``studies`` maps a name
    to its relative_power.csv rows (one line style per study)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    colours = {}
    for s_idx, (name, rows) in enumerate(studies.items()):
        mine = [r for r in rows if r["layout"] == layout]
        for speed in sorted({r["mean_speed"] for r in mine}, reverse=True):
            pts = sorted((r for r in mine if r["mean_speed"] == speed),
                         key=lambda r: r["theta_deg"])
            th = [r["theta_deg"] for r in pts]
            colour = colours.setdefault(speed, f"C{len(colours)}")
            marker = "os^v"[s_idx % 4]
            ax.plot(th, [r["average_power"] * 1e12 for r in pts], "-", marker=marker, ms=3,
                    color=colour, alpha=1.0 if s_idx == 0 else 0.55,
                    label=f"{name}, {speed * 1e3:g} mm/s, average")
            ax.plot(th, [r["last_power"] * 1e12 for r in pts], "--", marker=marker, ms=3,
                    color=colour, alpha=1.0 if s_idx == 0 else 0.55,
                    label=f"{name}, {speed * 1e3:g} mm/s, robot {int(pts[0]['robots'])}")
    ax.set_xlabel("offset angle theta [deg]")
    ax.set_ylabel("power [pW]")
    ax.set_title(f"{layout} spacing")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, bbox_to_anchor=(1.02, 1.0), loc="upper left")
    return _save(plt, fig, path)


def cell_robot_figure(slices: list, path: str | Path, title: str = "") -> Path:
    """[(gap, slice)] of a cell-robot study: the paper's figure "cell robot concentration"
    for each gap, side by side on one scale (c relative to the cell's surface, 0 at the
    robot), the red cell filled red inside its true outline (the zero contour of its level
    function, ``solid_level`` of the slice), the robot grey, the flux lines from the cell
    and the far field to the robot; every panel the same square window around the pair
    (its solids and 2.5 um about them)."""
    plt = _plt()
    n = len(slices)
    fig, axes = plt.subplots(1, n, squeeze=False, figsize=(3.2 * n + 1.2, 4.4),
                             layout="constrained")
    lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
    for _, sl in slices:  # the window: every panel's solids, robots included
        x, z = np.meshgrid(sl["x"], sl["z"], indexing="ij")
        solid = ~sl["fluid"]
        lo = np.minimum(lo, [z[solid].min(), x[solid].min()])
        hi = np.maximum(hi, [z[solid].max(), x[solid].max()])
    mid, half = (lo + hi) / 2, (hi - lo).max() / 2 + 2.5e-6  # a square window
    lo, hi = (mid - half) * 1e6, (mid + half) * 1e6
    im = None
    for i, (ax, (gap, sl)) in enumerate(zip(axes[0], slices)):
        # solid voxels take their body's value (cell 1, robot 0), so the voxels the smooth
        # outlines drawn over them leave uncovered blend with the plasma beside them
        level = sl.get("solid_level", np.full(sl["c"].shape, np.inf))
        x, z = np.meshgrid(sl["x"], sl["z"], indexing="ij")
        robot = np.full(level.shape, np.inf)
        for cen, r in zip(sl["robot_centers"], sl["robot_radii"]):
            robot = np.minimum(robot, np.hypot(x - cen[0], z - cen[2]) - r)
        shown = np.where(sl["fluid"], sl["c"], np.where(robot < level, 0.0, 1.0))
        im = _draw_slice(plt, ax, {**sl, "c": shown, "fluid": np.ones_like(sl["fluid"]),
                                   "c_scale": 1.0}, f"gap {gap * 1e6:g} um",
                         stream_color="#3b8fd9")
        if "solid_level" in sl:
            ax.contourf(sl["z"] * 1e6, sl["x"] * 1e6, level, levels=[-np.inf, 0.0],
                        colors=["#b3261e"])
        ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]))
        if i > 0:
            ax.set_ylabel("")
    fig.suptitle(title)
    fig.colorbar(im, ax=axes, label="O2 relative to the cell's surface, c / c_cell",
                 shrink=0.8)
    return _save_untight(plt, fig, path)


def gap_uptake_figure(rows: list[dict], path: str | Path, title: str = "") -> Path:
    """Robot uptake (over 4 pi D a c_in) against the gap to the red cell, one curve per
    cell shape and side."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    for key in sorted({(r["cell"], r["side"]) for r in rows}):
        sel = sorted((r for r in rows if (r["cell"], r["side"]) == key), key=lambda r: r["gap"])
        ax.plot([r["gap"] * 1e6 for r in sel], [r["relative_uptake"] for r in sel], "o-",
                label=f"{key[0]} cell, robot at its {key[1]}")
    ax.axhline(1.0, color="0.6", lw=0.8, ls="--",
               label="robot alone in unbounded plasma, 4 pi D a c")
    ax.set(xlabel="gap between robot and cell [um]",
           ylabel="robot uptake / 4 pi D a c", title=title, ylim=(0.9, None))
    ax.legend()
    return _save(plt, fig, path)
