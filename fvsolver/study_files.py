"""The files a study writes beside sweep.csv, from its finished points on disk: per kind of
vessel (its ``study_figures``) the capillary's relative-power tables and figures, the veins'
profiles, the cell-robot uptake against the gap."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .io.results import write_csv
from .pipeline import point_name
from .summary import profile_title


def study_label(case, folder: Path) -> str:
    """What a study's figures call it: its folder's name (what --out named; by default the
    case's name), with the case's name beside it when they differ (the same case run twice
    with other keys into two folders: two studies a reader must tell apart)."""
    name = Path(folder).name
    return case.name if name == case.name else f"{name} ({case.name})"


def _slices(finished, folder: Path) -> list:
    """[(point, slice)] of the finished points whose slice.npz exists."""
    out = []
    for p in finished:
        if (folder / p.slice_file).exists():
            with np.load(folder / p.slice_file) as z:
                out.append((p, dict(z)))
    return out


def vein_files(out: Path, case, finished, runs, folder: Path, first) -> list[Path]:
    """profiles.csv (every point's wall and cup-mixed profiles) and, with plots,
    wall_profile.png (all points on one plot) and concentration_slices.png (every point's
    plane through the axis, one colour scale)."""
    from .io.plots import slices_figure, wall_profile_figure
    from .post import profile_rows

    named = [(point_name(v), d) for v, d in runs]
    title = profile_title(first, study_label(case, folder))
    written = [write_csv(out / "profiles.csv", profile_rows(named))]
    if not case.output.plots:
        return written
    written.append(wall_profile_figure(named, out / "wall_profile.png", title=title))
    slices = [(point_name(p.values), sl) for p, sl in _slices(finished, folder)]
    if slices:
        written.append(slices_figure(slices, out / "concentration_slices.png", title))
    return written


def capillary_files(out: Path, case, finished, runs, folder: Path,
                     other=None) -> list[Path]:
    """relative_power.csv, and with plots relative_power.png, relative_power_<layout>.png,
    concentration_panels_<layout>.png (theta = 180 above 0, slow speed left of fast) and,
    given another study ``other`` = (name, rows), power_vs_<name>_<layout>.png."""
    from .io.plots import concentration_panels
    from .io.study_plots import (
        power_comparison_figure,
        relative_power_figure,
        relative_power_layout_figure,
    )
    from .post import relative_power_rows

    table = relative_power_rows(runs)
    written = [write_csv(out / "relative_power.csv", table)]
    if not case.output.plots:
        return written
    written.append(relative_power_figure(table, out / "relative_power.png"))
    for layout in sorted({r["layout"] for r in table}):
        written.append(relative_power_layout_figure(table, layout,
                                                    out / f"relative_power_{layout}.png"))
        if other is not None:
            written.append(power_comparison_figure(
                {study_label(case, folder): table, other[0]: other[1]}, layout,
                out / f"power_vs_{other[0]}_{layout}.png"))
        panels = {}
        speeds = sorted({p.case.flow.mean_speed for p in finished})
        for p in finished:
            r = p.case.robots
            if r.layout == layout and r.theta_deg in (0, 180) and \
                    p.case.flow.mean_speed in (speeds[0], speeds[-1]) and \
                    (folder / p.slice_file).exists():
                with np.load(folder / p.slice_file) as z:
                    sl = dict(z)
                panels[(r.theta_deg, p.case.flow.mean_speed)] = (
                    sl, f"theta = {r.theta_deg:g} deg, {p.case.flow.mean_speed * 1e3:g} mm/s")
        if panels:
            written.append(concentration_panels(panels, out / f"concentration_panels_{layout}.png",
                                                f"{study_label(case, folder)}: {layout} spacing"))
    return written


def cell_robot_files(out: Path, case, finished, runs, folder: Path) -> list[Path]:
    """uptake_vs_gap.csv (per point: gap, robot uptake, the same over 4 pi D a c_in, the
    cell's release, and for a source sphere its share taken beside a / d) and, with plots,
    uptake_vs_gap.png and concentration_slices.png."""
    from .io.study_plots import cell_robot_figure, gap_uptake_figure
    from .oxygen import isolated_uptake

    rows = []
    for p, (values, d) in zip(finished, runs):
        g, ox = p.case.geometry, p.case.oxygen
        robot, cell = d["oxygen"]["robots"][0], d["oxygen"]["robots"][1]
        alone = isolated_uptake(ox.diffusivity, p.case.robots.radius) * ox.inlet
        rows.append({"point": point_name(values), "cell": g.cell, "side": g.side,
                     "gap": g.gap, "size": g.size, "spacing": d["grid"]["spacing"][0],
                     "robot_uptake": robot["uptake"], "relative_uptake": robot["uptake"] / alone,
                     "cell_release": -cell["uptake"],
                     # the robot's share of what the cell (a source, far_field "release")
                     # gives off, beside a / d (docs/storage.md)
                     **({"share_of_release": robot["uptake"] / -cell["uptake"],
                         "a_over_d": p.case.robots.radius / (
                             g.cell_diameter / 2 + g.gap + p.case.robots.radius)}
                        if g.far_field == "release" else {})})
    written = [write_csv(out / "uptake_vs_gap.csv", rows)]
    if not case.output.plots:
        return written
    label = study_label(case, folder)
    written.append(gap_uptake_figure(rows, out / "uptake_vs_gap.png",
                                     f"{label}: a robot's uptake beside "
                                     + ("a releasing sphere" if case.geometry.far_field
                                        == "release" else "a red cell")))
    slices = [(p.case.geometry.gap, sl) for p, sl in _slices(finished, folder)]
    if slices:
        title = f"{label}: O2 around an absorbing robot beside a red cell"
        written.append(cell_robot_figure(slices, out / "concentration_slices.png", title))
    return written
