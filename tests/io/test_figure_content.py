"""What each figure must show, checked on the figure objects (synthetic inputs, fast): robots
off the plane marked, long vessels stretched and said so, a log axis where values span
decades, no empty bands between panels, distinct paper markers, the capillary named."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from fvsolver.io import plots  # noqa: E402


@pytest.fixture
def figures(monkeypatch):
    """The figures the writers would save, kept open instead."""
    from fvsolver.loop import figures as loop_figures  # (imported unpatched: it binds _save)

    kept = []

    def keep(_plt, fig, path):
        kept.append(fig)
        return path

    monkeypatch.setattr(plots, "_save", keep)
    monkeypatch.setattr(plots, "_save_untight", keep)
    monkeypatch.setattr(loop_figures, "_save", keep)
    yield kept
    plt.close("all")


def _slice(length=34e-6, radius=4e-6, centers=(), r=1e-6, n=(33, 137)):
    x = np.linspace(-radius, radius, n[0])
    z = np.linspace(0, length, n[1])
    X, Z = np.meshgrid(x, z, indexing="ij")
    return {"x": x, "z": z, "y": 0.0, "fluid": np.ones(X.shape, bool),
            "c": np.exp(-Z / length), "flux_x": 0 * X, "flux_z": 1 + 0 * X,
            "robot_centers": list(centers), "robot_radii": [r] * len(centers)}


def _dashed(ax):
    return [p for p in ax.patches if p.get_linestyle() in ("--", "dashed")]


def test_robots_off_the_plane_are_drawn_dashed_and_counted(figures, tmp_path):
    """theta = 90: robots 0, 2, 4 on the plane y = 0, robots 1 and 3 off it."""
    rc, a = 3e-6, 1e-6
    centers = [(rc * np.cos(k * np.pi / 2), rc * np.sin(k * np.pi / 2), (6 + 5.5 * k) * 1e-6)
               for k in range(5)]
    plots.concentration_figure(_slice(centers=centers, r=a), tmp_path / "c.png", "cap")
    ax = figures[0].axes[0]
    assert len(ax.patches) == 5 and len(_dashed(ax)) == 2
    assert "2 of 5 robots off the plane" in ax.get_title()
    plots.concentration_figure(_slice(centers=centers[::2], r=a), tmp_path / "d.png", "cap")
    assert not _dashed(figures[1].axes[0]) and "off the plane" not in figures[1].axes[0].get_title()


def test_a_long_vessel_is_stretched_across_and_says_so(figures, tmp_path):
    vein = _slice(length=40e-3, radius=1e-3)  # the straight vein, 40 by 2 mm
    plots.concentration_figure(vein, tmp_path / "v.png", "vein")
    ax = figures[0].axes[0]
    assert ax.get_aspect() == 5.0 and "stretched 5x" in ax.get_ylabel()
    box = ax.get_window_extent()
    assert box.width / box.height <= 4.1  # was 20: a strip
    plots.concentration_figure(_slice(), tmp_path / "c.png", "cap")  # 34 by 8 um
    assert figures[1].axes[0].get_aspect() == 1.0


def _profile(wall, cup):
    s = np.linspace(0, 0.04, len(wall))
    return {"oxygen": {"profiles": {"wall": {"s": s, "c": wall},
                                    "cup_mixed": {"s": s, "c": cup}}}}


def test_the_wall_profile_is_on_a_log_axis_when_it_spans_decades(figures, tmp_path):
    depleted = _profile(5e21 * np.exp(-np.linspace(0, 25, 50)), np.full(50, 4e21))
    plots.wall_profile_figure([("full", depleted)], tmp_path / "w.png")
    ax = figures[0].axes[0]
    assert ax.get_yscale() == "log"
    lo, hi = ax.get_ylim()
    assert lo < 5e21 * np.exp(-12) and hi > 5e21  # the depleted values are on the figure
    mild = _profile(np.linspace(5e21, 3e21, 50), np.linspace(5e21, 4e21, 50))
    plots.wall_profile_figure([("none", mild)], tmp_path / "m.png")
    assert figures[1].axes[0].get_yscale() == "linear"


def test_panel_grids_have_no_empty_bands(figures):
    sl = _slice()
    fig = plots.panels_figure({(t, u): (sl, f"{t} {u}") for t in (0, 180) for u in (2e-4, 1e-3)},
                              "study")
    fig.canvas.draw()
    upper, lower = fig.axes[0], fig.axes[2]  # theta = 180 above theta = 0, left column
    a, b = upper.get_window_extent(), lower.get_window_extent()
    inch = fig.dpi
    assert a.y0 - b.y1 < 0.9 * inch  # between the rows: a title and the axis labels only
    assert fig.get_figheight() * inch - a.y1 < 0.9 * inch  # above: the figure's title
    assert b.y0 < 0.7 * inch  # below: the axis labels


def test_the_loops_figures_mark_the_paper_apart_and_name_the_capillary(figures, tmp_path):
    from fvsolver.loop import figures as loop_figures
    from fvsolver.loop import loop_case_from_dict, run_loop

    result = run_loop(loop_case_from_dict({}, {"loop.placements": ["circulating"]}))
    loop_figures.robots_figure(result, tmp_path / "r.png")
    ax = figures[0].axes[0]
    marks = {line.get_label(): line.get_marker() for line in ax.get_lines()}
    assert marks["paper, average"] != marks["paper, minimum"]
    loop_figures.power_figure(result, tmp_path / "p.png")
    labels = figures[1].axes[0].get_legend_handles_labels()[1]
    assert "body capillary" in labels


def test_a_study_renamed_by_its_folder_is_called_by_it():
    """The same case run into two folders (say with and without red cells) made figures
    titled alike; each is now called by its folder, the case's name beside it."""
    from pathlib import Path

    from fvsolver.case import case_from_dict
    from fvsolver.study_files import study_label

    case = case_from_dict({"name": "capillary_theta"})
    assert study_label(case, Path("output/capillary_theta")) == "capillary_theta"
    assert study_label(case, Path("output/theta_rbc")) == "theta_rbc (capillary_theta)"
