"""The storage section's figures: "pump surface fraction", "transport robot constraints" and
"transport robot" (cross sections, and one main robot among its transport robots and red
cells in a 20 um cube of blood)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..io.plots import _plt, _save
from .physics import pump_fraction_needed
from .transport import constraint_map

UM = 1e6


def pump_fraction_figure(result, path) -> Path:
    """s(r) = clip(D c / (F r), s_min, s_max) against r, log-log: shaded left where even the
    whole surface cannot pump what arrives (s_need > 1), hatched where s_need > s_max (the
    robot collects 4 pi r^2 s_max F < J), shaded right where s_min suffices."""
    plt = _plt()
    p = result.case.pumps
    ab = result.values["absorption"]
    r = np.geomspace(0.2 * ab["radius_all_surface"], 5e-6, 400)
    need = pump_fraction_needed(result.model.blood.D, result.model.blood.c, p.capacity, r)
    s = np.clip(need, p.min_fraction, p.max_fraction)
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    ax.loglog(r * UM, np.minimum(need, 1.0), color="0.5", ls=":", label="D c / (F r): pumps "
              "catching all that arrives")
    ax.loglog(r * UM, s, color="C0", lw=2, label="pump surface fraction s(r)")
    lo, hi = r[0] * UM, r[-1] * UM
    ax.axvspan(lo, ab["radius_all_surface"] * UM, color="C3", alpha=0.25,
               label="too fast even for a surface of pumps")
    ax.axvspan(ab["radius_all_surface"] * UM, ab["radius_max_fraction"] * UM, facecolor="none",
               hatch="//", edgecolor="C3", alpha=0.5,
               label=f"pumps limited to {p.max_fraction:.0%}: capacity-limited")
    ax.axvspan(ab["radius_min_fraction"] * UM, hi, color="C2", alpha=0.18,
               label=f"{p.min_fraction:.0%} catches most (Berg & Purcell)")
    ax.axvline(result.case.design.robot_radius * UM, color="k", lw=0.8, ls="--")
    ax.text(result.case.design.robot_radius * UM, 1.2, " main robot", fontsize=8, va="bottom")
    if result.transport is not None:
        ax.axvline(result.transport.radius * UM, color="k", lw=0.8, ls="-.")
        ax.text(result.transport.radius * UM, 0.6, " transport robot", fontsize=8, rotation=90,
                va="top")
    ax.set_xlim(lo, hi)
    ax.set_ylim(0.01, 2.0)
    ax.set_xlabel("robot radius (um)")
    ax.set_ylabel("surface fraction covered by pumps")
    c = result.case.design.c_lung
    ax.set_title(f"Pumps for a lung capillary (c = {c:.2g} /m^3, F = {p.capacity:.0e} /m^2/s)",
                 fontsize=10)
    ax.legend(fontsize=7, loc="lower left")
    return _save(plt, fig, path)


CONSTRAINTS = {"fill": ("C0", "cannot fill in one lung transit"),
               "room": ("C1", "no room for the other components"),
               "power": ("C4", "too little oxygen for its own power")}


def constraint_figure(result, path) -> Path:
    """The (r, f) plane with each constraint's violated region shaded in its colour (regions
    overlap where several fail), the boundary of each drawn, and the least-volume design as a
    black point."""
    plt = _plt()
    r, f, g = constraint_map(result.model)
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    X, Y = np.meshgrid(r * UM, f)
    handles = []
    for k, (color, label) in CONSTRAINTS.items():
        if (g[k] < 0).any():
            ax.contourf(X, Y, g[k], levels=[float(g[k].min()) - 1.0, 0.0], colors=[color],
                        alpha=0.3)
        if (g[k] < 0).any() and (g[k] >= 0).any():
            ax.contour(X, Y, g[k], levels=[0], colors=[color], linewidths=1.2)
        handles.append(plt.Rectangle((0, 0), 1, 1, color=color, alpha=0.3, label=label))
    d = result.transport
    if d is not None:
        ax.plot(d.radius * UM, d.volume_fraction, "ko", ms=7)
        ax.annotate(f"least total volume\nr = {d.radius * UM:.3f} um, f = {d.volume_fraction:.3f}"
                    f"\n{d.robots_per_main:.1f} per main robot", (d.radius * UM, d.volume_fraction),
                    xytext=(12, 18), textcoords="offset points", fontsize=8,
                    arrowprops={"arrowstyle": "-", "lw": 0.6})
    ax.set_xscale("log")
    ax.set_xlabel("transport robot radius r (um)")
    ax.set_ylabel("tank volume fraction f")
    ax.set_title(f"Transport robot constraints ({result.case.design.power * 1e12:.0f} pW for "
                 f"{result.case.design.period:.0f} s per main robot)", fontsize=10)
    ax.legend(handles=handles, fontsize=7, loc="upper left")
    return _save(plt, fig, path)


def _robot(ax, x, y, radius, tank, face, wall=0.0):
    from matplotlib.patches import Circle

    ax.add_patch(Circle((x, y), radius, facecolor=face, edgecolor="k", lw=0.8))
    if tank > 0:
        ax.add_patch(Circle((x, y), tank + wall, facecolor="0.35", edgecolor="none"))
        ax.add_patch(Circle((x, y), tank, facecolor="C0", edgecolor="none"))


def transport_robot_figure(result, path, seed: int = 3) -> Path:
    """(a) the main robot and the optimal transport robot to scale, its tank (blue) inside
    its wall (grey); (b) a 20 um cube of blood seen along one axis: the main robot at its
    centre, the transport robots that go with one main robot and the red cells of hematocrit
    0.45 (100 um^3 each, 7.8 um across, seen at a random tilt) at uniform random positions:
    an illustration of numbers, not a computed arrangement."""
    from matplotlib.patches import Ellipse

    plt = _plt()
    d, a = result.transport, result.case.design.robot_radius
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(9.6, 4.4), gridspec_kw={"width_ratios": [1, 1.3]})
    _robot(ax, 0, 0, a * UM, 0, "C1")
    ax.text(0, -a * UM - 0.15, f"main robot\nr = {a * UM:g} um", ha="center", va="top",
            fontsize=8)
    if d is not None:
        x = a * UM + 0.4 + d.radius * UM
        wall = result.case.transport.wall_per_radius * d.radius
        _robot(ax, x, 0, d.radius * UM, math.cbrt(d.volume_fraction) * d.radius * UM, "white",
               wall * UM)
        ax.text(x, -d.radius * UM - 0.15, f"transport robot\nr = {d.radius * UM:.2f} um, "
                f"f = {d.volume_fraction:.2f}", ha="center", va="top", fontsize=8)
        ax.set_xlim(-a * UM - 0.2, x + d.radius * UM + 0.3)
    ax.set_ylim(-a * UM - 0.8, a * UM + 0.2)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title("(a) cross sections, to scale", fontsize=10)
    rng = np.random.default_rng(seed)
    side = 20.0
    cells = round(0.45 * side ** 3 / 100.0)  # hematocrit x volume / a cell's volume
    for _ in range(cells):
        cx, cy = rng.uniform(0, side, 2)
        tilt = abs(rng.uniform(-1, 1))  # cos of the disc's normal against the view
        bx.add_patch(Ellipse((cx, cy), 7.8, max(7.8 * tilt, 2.2), angle=rng.uniform(0, 180),
                             facecolor="C3", alpha=0.18, edgecolor="C3", lw=0.4))
    if d is not None:
        n = round(d.robots_per_main)
        for cx, cy in rng.uniform(0, side, (n, 2)):
            _robot(bx, cx, cy, d.radius * UM, 0, "white")
    _robot(bx, side / 2, side / 2, a * UM, 0, "C1")
    bx.set_xlim(0, side)
    bx.set_ylim(0, side)
    bx.set_aspect("equal")
    bx.set_xlabel("um")
    bx.set_title(f"(b) a {side:g} um cube of blood: 1 main robot, "
                 f"{0 if d is None else d.robots_per_main:.0f} transport robots, "
                 f"{cells} red cells", fontsize=9)
    return _save(plt, fig, path)


def all_figures(result, staging: Path) -> list[Path]:
    return [pump_fraction_figure(result, staging / "pump_fraction.png"),
            constraint_figure(result, staging / "transport_constraints.png"),
            transport_robot_figure(result, staging / "transport_robot.png")]
