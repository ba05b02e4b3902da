"""PNG figures (matplotlib, imported only here, with the non-interactive Agg backend)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, path) -> Path:
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _length_unit(span: float) -> tuple[float, str]:
    """(scale, unit) for lengths on a figure whose extent is ``span`` [m]."""
    return (1e6, "um") if span < 1e-3 else (1e3, "mm")


def _draw_robots(plt, ax, centers, radii, y: float, scale: float, **style) -> str:
    """The robots on a plane y (axes z horizontal, x vertical): the disc the plane cuts out
    of each robot it meets, in ``style``; each it misses as its outline projected onto the
    plane, dashed.  Returns what a title should add when some are missed."""
    off = 0
    for (cx, cy, cz), r in zip(centers, radii):
        at = (cz * scale, cx * scale)
        if abs(cy - y) < r:
            ax.add_patch(plt.Circle(at, np.sqrt(r * r - (cy - y) ** 2) * scale, **style))
        else:
            off += 1
            ax.add_patch(plt.Circle(at, r * scale, fill=False, ls="--", lw=0.8,
                                    color=style.get("color", "w")))
    return f"; dashed: {off} of {len(radii)} robots off the plane, projected" if off else ""


def _log_if_decades(ax, values, decades: float = 1.5, floor: float = 1e-6) -> None:
    """A log y axis where the positive ``values`` span more than ``decades`` decades (the
    depleted wall values a vein's profile exists for sat on zero on a linear one), down to
    ``floor`` x the largest."""
    pos = values[np.isfinite(values) & (values > 0)]
    if pos.size and pos.max() > 10 ** decades * pos.min():
        ax.set_yscale("log")
        ax.set_ylim(max(pos.min(), floor * pos.max()) / 2, 2 * pos.max())


def flow_figure(plane: dict, path: str | Path, name: str = "") -> Path:
    """The figure of :func:`flow_panels`, written to ``path``."""
    return _save(_plt(), flow_panels(plane, name), path)


def flow_panels(plane: dict, name: str = ""):
    """Speed on the mid plane (x-z) with robot outlines, and below it the mean pressure
    along z on the same z axis, from the arrays of ``plane``
    (:meth:`fvsolver.summary.Summary.flow_plane`: x, z, y, speed, fluid, robot_centers,
    robot_radii, mean_pressure, length).  Returns the matplotlib figure.

    Equal scale, both panels the figure's width over one z range: the speed panel's
    height is measured after a first layout and the figure grown to fit the plane (up to
    8 in; a taller one narrows the panel), the margins across what equal scale leaves."""
    plt = _plt()
    x, z, y = plane["x"], plane["z"], float(plane["y"])
    hx, hz = (float(a[1] - a[0]) if len(a) > 1 else 1.0 for a in (x, z))
    scale, unit = _length_unit(plane["length"])
    x_lo, x_hi = (x[0] - hx / 2) * scale, (x[-1] + hx / 2) * scale
    z_lo, z_hi = (z[0] - hz / 2) * scale, (z[-1] + hz / 2) * scale
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(9, 4.7), sharex=True,
                                 gridspec_kw={"height_ratios": [1.5, 2.0]})
    im = ax.pcolormesh(z * scale, x * scale, np.where(plane["fluid"], plane["speed"], np.nan)
                       * 1e3, shading="auto", cmap="viridis")
    off = _draw_robots(plt, ax, plane["robot_centers"], plane["robot_radii"], y, scale,
                       fill=False, color="w", lw=1)
    ax.set_ylabel(f"x [{unit}]")
    # the colour bar beside the speed panel only (an inset: the panels stay aligned in z)
    fig.colorbar(im, cax=ax.inset_axes([1.01, 0.0, 0.02, 1.0]), label="|u| [mm/s]")
    ax.set_title(f"{name}: speed on the plane y = {y * scale:.3g} {unit}{off}")
    bx.plot(z * scale, plane["mean_pressure"], "k-")
    bx.set_xlim(z_lo, z_hi)
    ax.set_ylim(x_lo, x_hi)
    bx.set_xlabel(f"z [{unit}]")
    bx.set_ylabel("pressure [Pa]")
    bx.set_title("mean pressure over each z-layer's fluid cells", fontsize=9)
    bx.grid(alpha=0.3)
    fig.tight_layout()
    fig.canvas.draw()
    box = ax.get_window_extent().transformed(fig.dpi_scale_trans.inverted())
    needed = box.width * (x_hi - x_lo) / (z_hi - z_lo)  # inches at equal scale
    grow = min(needed, 8.0) - box.height
    if grow > 0:
        h = fig.get_figheight() + grow
        fig.set_figheight(h)
        top, bottom = box.height + grow, fig.get_figheight() - box.height - grow
        ax.get_gridspec().set_height_ratios([top, max(bottom - 1.2, 1.5)])
        fig.tight_layout()
    if needed > 8.0:  # too tall for the page: the panel narrows at equal scale
        ax.set_aspect("equal", adjustable="box")
        return fig
    fig.canvas.draw()  # equal scale by the limits across: the plane plus margins
    box = ax.get_window_extent().transformed(fig.dpi_scale_trans.inverted())
    half = 0.5 * (z_hi - z_lo) * box.height / box.width
    mid = 0.5 * (x_lo + x_hi)
    ax.set_ylim(mid - max(half, 0.5 * (x_hi - x_lo)), mid + max(half, 0.5 * (x_hi - x_lo)))
    return fig


def _stretch(sl: dict, longest: float = 3.0) -> float:
    """How much a slice's x axis is stretched so that it shows no longer than ``longest``
    : 1 along z: 1 (equal scale) up to that, else the largest of 2, 5, 10, 20, ... that
    keeps it within (the straight vein, 40 by 2 mm, was a 1:20 strip at equal scale)."""
    aspect = (sl["z"][-1] - sl["z"][0]) / max(sl["x"][-1] - sl["x"][0], 1e-30)
    nice = [m * 10 ** e for e in range(4) for m in (1, 2, 5)]
    return max(k for k in nice if k <= max(aspect / longest, 1.0))


def _panel_size(sl: dict, width: float) -> tuple[float, float]:
    """(width, height) [in] of one slice panel ``width`` wide: the plane at its shown
    aspect (:func:`_stretch`) plus room for its title and axis labels, so a grid of panels
    has no empty bands between them."""
    aspect = (sl["z"][-1] - sl["z"][0]) / max(sl["x"][-1] - sl["x"][0], 1e-30) / _stretch(sl)
    return width, width / aspect + 0.9


def _fit_height(fig, ax, rows: int, room: float = 0.7, top: float = 0.4) -> None:
    """Set the height of a figure of ``rows`` rows of equal-aspect panels (constrained
    layout) to what they use: the first panel's drawn height plus ``room`` for its title and
    labels per row, ``top`` for the figure's title (the width fixes each panel's height)."""
    fig.canvas.draw()
    drawn = ax.get_window_extent().transformed(fig.dpi_scale_trans.inverted()).height
    fig.set_figheight(rows * (drawn + room) + top)


def _draw_slice(plt, ax, sl: dict, title: str, *, stream_color="w"):
    """One concentration panel from the arrays of a plane slice
    (:meth:`~fvsolver.summary.Summary.plane_slice`): c on
    the plane with the streamlines of the in-plane O2 flux and the robots it cuts; a long
    vessel's x axis stretched (:func:`_stretch`), said in the title."""
    x, z, y = sl["x"], sl["z"], float(sl["y"])
    scale, unit = _length_unit(max(z[-1] - z[0], x[-1] - x[0]))
    im = ax.pcolormesh(z * scale, x * scale, np.where(sl["fluid"], sl["c"], np.nan),
                       shading="auto", cmap="magma", vmin=0.0,
                       vmax=float(sl["c_scale"]) if "c_scale" in sl else None)
    fz = np.where(sl["fluid"], np.nan_to_num(sl["flux_z"]), 0.0)
    fx = np.where(sl["fluid"], np.nan_to_num(sl["flux_x"]), 0.0)
    try:
        # plain white curves as the paper draws them; arrowheads (one patch per line) were
        # measured to cost 3x the lines themselves (0.91 + 0.36 s against 0.27 + 0.10 s to
        # draw and save one capillary panel)
        ax.streamplot(z * scale, x * scale, fz, fx, color=stream_color, linewidth=0.5,
                      density=1.0,
                      num_arrows=0)
    except ValueError:  # non-uniform axes from rounding: skip the streamlines
        pass
    off = _draw_robots(plt, ax, sl["robot_centers"], sl["robot_radii"], y, scale, fill=True,
                       color="0.6", lw=0)
    stretch = _stretch(sl)
    ax.set_aspect(stretch)
    ax.set_xlabel(f"z [{unit}]")
    ax.set_ylabel(f"x [{unit}]" + (f", stretched {stretch:g}x" if stretch > 1 else ""))
    ax.set_title(title + off, fontsize=9)
    return im


def concentration_figure(sl: dict, path: str | Path, name: str = "",
                         relative: bool = True) -> Path:
    """Concentration on the plane y ~ 0 through the axis (and the robots at theta = 0), with
    streamlines of the in-plane O2 flux u F(c) - D_eff grad c (they end on the absorbing
    robots, as the paper draws them), from the arrays of ``sl``
    (:meth:`fvsolver.summary.Summary.plane_slice`); ``relative``: c in units of c_in."""
    plt = _plt()
    aspect = (sl["z"][-1] - sl["z"][0]) / max(sl["x"][-1] - sl["x"][0], 1e-30) / _stretch(sl)
    fig, ax = plt.subplots(figsize=(10, max(2.5, min(8, 10 / aspect + 1.2))))
    scale, unit = _length_unit(max(sl["z"][-1] - sl["z"][0], sl["x"][-1] - sl["x"][0]))
    im = _draw_slice(plt, ax, sl, f"{name}: O2 on the plane y = "
                     f"{float(sl['y']) * scale:.3g} {unit}")
    label = "c / c_in" if relative else "c [molecules/m^3]"
    fig.colorbar(im, ax=ax, label=label, shrink=0.8)
    return _save(plt, fig, path)


def concentration_panels(panels: dict, path: str | Path, title: str) -> Path:
    """The paper's panel figure (:func:`panels_figure`), written to ``path``."""
    plt = _plt()
    return _save_untight(plt, panels_figure(panels, title), path)


def panels_figure(panels: dict, title: str):
    """{(theta, speed): (slice, label)} as a grid of concentration panels: rows theta = 180
    above theta = 0, columns the slow speed left of the fast one; one colour scale (c / c_in
    from 0 to 1) for all."""
    plt = _plt()
    rows = sorted({r for r, _ in panels}, reverse=True)
    cols = sorted({c for _, c in panels})
    width, height = _panel_size(next(iter(panels.values()))[0], 5.0)
    fig, axes = plt.subplots(len(rows), len(cols), squeeze=False, layout="constrained",
                             figsize=(width * len(cols) + 1.0, height * len(rows) + 0.4))
    im = None
    for (r, c), (sl, label) in panels.items():
        im = _draw_slice(plt, axes[rows.index(r)][cols.index(c)], {**sl, "c_scale": 1.0},
                         label)
    fig.suptitle(title)
    fig.colorbar(im, ax=axes, label="c / c_in", shrink=0.8)
    _fit_height(fig, axes[0][0], len(rows))
    return fig


def wall_profile_figure(runs, path: str | Path, title: str = "") -> Path:
    """c along the wall line and the cup-mixed mean (dashed) along the vessel, for each
    (label, summary dict) of ``runs`` (the content of summary.json).  The wall is the wall
    layer's (solid, :mod:`fvsolver.walllayer`) where the run has one, with the voxels' own
    wall samples dotted beside it; else the voxels' (solid)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9.5, 4))
    shown = []
    for label, d in runs:
        prof = d["oxygen"]["profiles"]
        layer = prof.get("wall_layer")
        wall = layer or prof["wall"]
        line, = ax.plot(np.asarray(wall["s"]) * 1e3, wall["c"], label=f"wall, {label}")
        if layer is not None:
            ax.plot(np.asarray(prof["wall"]["s"]) * 1e3, prof["wall"]["c"], ":", lw=1,
                    color=line.get_color(), label=f"wall on the voxels, {label}")
        ax.plot(np.asarray(prof["cup_mixed"]["s"]) * 1e3, prof["cup_mixed"]["c"], "--",
                color=line.get_color(), label=f"cup-mixed, {label}")
        shown += [wall["c"], prof["cup_mixed"]["c"]]
    _log_if_decades(ax, np.concatenate([np.ravel(v) for v in shown]))
    ax.set_xlabel("distance along the vessel [mm]")
    ax.set_ylabel("plasma O2 [molecules/m^3]")
    ax.set_title(title)
    ax.legend(fontsize=7, bbox_to_anchor=(1.02, 1.0), loc="upper left")
    ax.grid(alpha=0.3)
    return _save(plt, fig, path)


def slices_figure(slices: list, path: str | Path, title: str = "") -> Path:
    """[(label, slice)] of a vein study (one per point, e.g. the consumption strategies) as
    concentration panels on the plane through the axis with one colour scale (0 to the
    largest c of all), stacked for long thin vessels, side by side otherwise."""
    plt = _plt()
    sl0 = slices[0][1]
    n = len(slices)
    width, height = _panel_size(sl0, 9.0)
    stacked = width / height > 2
    if not stacked:
        width, height = _panel_size(sl0, 4.0)
    fig, axes = plt.subplots(n if stacked else 1, 1 if stacked else n, squeeze=False,
                             layout="constrained", figsize=(
                                 (width + 1.0, 0.4 + n * height) if stacked
                                 else (n * width + 1.0, height + 0.4)))
    top = max(float(np.nanmax(np.where(s["fluid"], s["c"], np.nan))) for _, s in slices)
    im = None
    for i, (ax, (label, sl)) in enumerate(zip(axes.ravel(), slices)):
        im = _draw_slice(plt, ax, {**sl, "c_scale": top}, label)
        if not stacked and i > 0:
            ax.set_ylabel("")  # side by side: one axis label, on the left panel
    fig.suptitle(title)
    fig.colorbar(im, ax=axes, label="plasma O2 [molecules/m^3]", shrink=0.8)
    _fit_height(fig, axes[0][0], n if stacked else 1)
    return _save_untight(plt, fig, path)


def _save_untight(plt, fig, path) -> Path:
    """Save a figure whose colour bar spans several axes (tight_layout cannot place it)."""
    path = Path(path)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path
