"""The body paths' figures: concentration along every path (a fan of curves, with the veins'
mixing), and the robots' power over the population."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..io.plots import _plt, _save


def paths_figure(result, case, path: Path) -> Path:
    """paths.png: plasma c against the robot's time for every path, without robots and for
    up to two robot numbers (the line's width grows with the path's share; a dot where the
    path's c is lowest; the dashed line the mixed-venous c after the right heart)."""
    plt = _plt()
    runs = [result.runs[0]] + _picked(result.runs[1:])
    fig, axes = plt.subplots(1, len(runs), figsize=(5.2 * len(runs), 4.6), sharey=True,
                             squeeze=False)
    colors = plt.get_cmap("tab10")
    for ax, r in zip(axes[0], runs):
        for k, p in enumerate(r.paths):
            ax.plot(p.t, p.c / 1e22, color=colors(k % 10), lw=0.8 + 10 * p.share,
                    label=f"{p.name} ({100 * p.share:.1f} %)")
            i = int(np.argmin(p.c))
            ax.plot(p.t[i], p.c[i] / 1e22, "o", color=colors(k % 10), ms=4)
        ax.axhline(r.c_mixed_venous / 1e22, color="k", ls="--", lw=0.8)
        ax.set_title("no robots" if not r.robots else f"{r.robots:g} robots")
        ax.set_xlabel("time since the lung [s]")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("plasma O2 [1e22 molecules/m^3]")
    axes[0][-1].legend(fontsize=7, loc="upper right")
    fig.suptitle(f"{case.name}: oxygen along each path (dashed: mixed venous; dots: each "
                 "path's lowest)", fontsize=10)
    return _save(plt, fig, path)


def _picked(runs):
    """Up to two robot numbers to draw: the middle and the largest."""
    if len(runs) <= 2:
        return list(runs)
    return [runs[len(runs) // 2], runs[-1]]


def population_figure(result, case, path: Path) -> Path:
    """population.png: the distribution of the robots' instantaneous power (weights: the
    share of robots at each point of each path, and in the lung) per robot number, with the
    threshold."""
    plt = _plt()
    from .body_report import weighted_power

    fig, ax = plt.subplots(figsize=(7, 4.4))
    runs = result.runs[1:]
    top = max(max(p.power.max() for p in r.paths) for r in runs) * 1e12
    bins = np.linspace(0, top * 1.02, 60)
    for k, r in enumerate(runs):
        P, w = weighted_power(r)
        ax.hist(P * 1e12, bins=bins, weights=w, histtype="step", lw=1.4,
                label=f"{r.robots:g} robots",
                color=plt.get_cmap("viridis")(k / max(1, len(runs) - 1)))
    ax.axvline(case.body.threshold * 1e12, color="k", ls=":", lw=1)
    ax.set_xlabel("robot power [pW]")
    ax.set_ylabel("share of the robots")
    ax.set_title(f"{case.name}: power over the robots at any instant (dotted: "
                 f"{case.body.threshold * 1e12:g} pW)", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(plt, fig, path)


def figure_tasks(result, case, staging: Path) -> list:
    """The body paths' figures as zero-argument callables (as
    :func:`fvsolver.loop.figures.figure_tasks`)."""
    out = [lambda: paths_figure(result, case, staging / "paths.png")]
    if len(result.runs) > 1:
        out.append(lambda: population_figure(result, case, staging / "population.png"))
    return out
