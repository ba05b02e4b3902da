"""The loop's figures as the paper draws them (matplotlib, imported only here)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..io.plots import _plt, _save


def _number(n: float) -> str:
    """1e10 as $10^{10}$, 3e10 as $3 \\times 10^{10}$ (mathtext)."""
    e = int(np.floor(np.log10(n) + 1e-9))
    m = n / 10.0 ** e
    return f"$10^{{{e}}}$" if abs(m - 1) < 1e-9 else f"${m:.3g} \\times 10^{{{e}}}$"


def _label(n: float) -> str:
    return "no robots" if n == 0 else f"{_number(n)} robots"


def _legend(ax, lines: int, beside=None) -> None:
    """Inside ``ax`` for a few curves; for more (they would cover them) beside ``beside``
    (default ``ax``: the rightmost panel of a figure takes the legend of ``ax``'s lines)."""
    if lines > 4:
        (beside or ax).legend(*ax.get_legend_handles_labels(), fontsize=8, loc="upper left",
                              bbox_to_anchor=(1.02, 1.0))
    else:
        ax.legend()


def _capillary_lines(ax, tr):
    """The body capillary's time on the axis, shaded and named in the legend."""
    ax.axvspan(*tr.capillary_span, color="0.88", lw=0, zorder=0, label="body capillary")


def power_figure(result, path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    for tr in result.circulating[1:]:
        ax.plot(tr.t, tr.power * 1e12, label=_label(tr.scenario.robots))
    _capillary_lines(ax, result.circulating[0])
    ax.set(xlabel="time since leaving the lung [s]", ylabel="robot power [pW]",
           title="Power per robot during a circulation loop", ylim=(0, None))
    _legend(ax, len(result.circulating))  # (and the capillary)
    return _save(plt, fig, path)


def oxygen_figure(result, path) -> Path:
    plt = _plt()
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    for tr in result.circulating:
        style = {"color": "k", "ls": "--"} if tr.scenario.robots == 0 else {}
        a.plot(tr.t, tr.c / 1e22, label=_label(tr.scenario.robots), **style)
        b.plot(tr.t, tr.saturation, **style)
    for ax in (a, b):
        _capillary_lines(ax, result.circulating[0])
        ax.set_xlabel("time since leaving the lung [s]")
    a.set(ylabel="plasma O$_2$ [$10^{22}$ molecules/m$^3$]", title="(a) plasma", ylim=(0, None))
    b.set(ylabel="red-cell saturation", title="(b) saturation", ylim=(0, 1))
    _legend(a, len(result.circulating) + 1, beside=b)  # (b)'s lines carry no labels
    return _save(plt, fig, path)


def tissue_figure(result, path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    c_t = result.case.tissue.c_half
    for tr in result.circulating:
        t0, t1 = tr.capillary_span
        m = (tr.t >= t0) & (tr.t <= t1)
        style = {"color": "k", "ls": "--"} if tr.scenario.robots == 0 else {}
        ax.plot(tr.t[m] - t0, tr.c[m] / (c_t + tr.c[m]), label=_label(tr.scenario.robots),
                **style)
    ax.set(xlabel="time in the body capillary [s]",
           ylabel="tissue power / power with unlimited O$_2$",
           title="Tissue power along the capillary")
    ax.legend()
    return _save(plt, fig, path)


def capillary_figure(result, path) -> Path:
    plt = _plt()
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    L = result.case.loop.capillary_length
    for tr in result.capillaries:
        x = L * tr.t / tr.t[-1] * 1e3
        a.plot(x, tr.power * 1e12, label=_label(tr.scenario.robots))
        b.plot(x, tr.c / 1e22)
    a.set(xlabel="distance along the capillary [mm]", ylabel="robot power [pW]",
          title="(a) robot power", ylim=(0, None))
    b.set(xlabel="distance along the capillary [mm]",
          ylabel="plasma O$_2$ [$10^{22}$ molecules/m$^3$]", title="(b) plasma", ylim=(0, None))
    a.legend()
    fig.suptitle("Robots only in capillaries "
                 f"({1 / result.case.loop.capillary_fraction:g}x denser there)")
    return _save(plt, fig, path)


def diameters_figure(result, path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    t = 0.0
    for s in result.segments:
        if s.diameter is not None:
            ax.plot([t, t + s.blood_time], [s.diameter * 1e6] * 2, color="C3" if "arter"
                    in s.part else ("k" if s.capillary else "C0"), lw=2)
        t += s.blood_time
    ax.set(yscale="log", xlabel="blood time since leaving the lung [s]",
           ylabel="vessel diameter [um]",
           title="Small vessels of the circuit (large vessels: h = h_full)")
    return _save(plt, fig, path)


BASAL_METABOLISM = 100.0  # W: the paper's comparison for the robots' dissipation


def robots_figure(result, path) -> Path:
    """Table "power" as a figure over the robot numbers of the run: (a) average (solid) and
    minimum (dashed; absent where the plasma is depleted) power per robot, circulating and
    anchored in capillaries, with the paper's table as crosses when the case has its
    parameters; (b) the robots' total dissipation against basal metabolism."""
    plt = _plt()
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    rows = result.scenario_rows()
    n = [r["robots"] for r in rows]
    a.plot(n, [r["average_power"] * 1e12 for r in rows], "o-", color="C0",
           label="average, circulating")
    low = [(r["robots"], r["minimum_power"]) for r in rows if r["minimum_power"] is not None]
    a.plot([x for x, _ in low], [v * 1e12 for _, v in low], "s--", color="C0",
           label="minimum, circulating")
    if result.capillaries:
        cap = result.capillary_scenario_rows()
        a.plot([r["robots"] for r in cap], [r["average_power"] * 1e12 for r in cap], "^:",
               color="C1", label="average, in capillaries")
    paper = [r for r in rows if "paper" in r]
    if paper:
        for key, name, mark in (("average_power", "average", "kx"),
                                ("minimum_power", "minimum", "k+")):
            pts = [(r["robots"], r["paper"][key]) for r in paper if r["paper"][key]]
            a.plot([x for x, _ in pts], [v * 1e12 for _, v in pts], mark, ms=9,
                   label=f"paper, {name}")
        b.plot([r["robots"] for r in paper], [r["paper"]["dissipation"] for r in paper],
               "kx", ms=8, label="paper")
    b.plot(n, [r["dissipation"] for r in rows], "o-", color="C0", label="circulating robots")
    b.axhline(BASAL_METABOLISM, color="0.5", ls="--", lw=1, label="basal metabolism")
    a.set(xscale="log", xlabel="robots in the body", ylabel="power per robot [pW]",
          title="(a) robot power over the loop", ylim=(0, None))
    b.set(xscale="log", yscale="log", xlabel="robots in the body",
          ylabel="total dissipation [W]", title="(b) heat from the robots")
    for ax in (a, b):
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    return _save(plt, fig, path)


def _unlimited(result, n):
    return next(tr for tr in result.circulating if tr.scenario.robots == n)


def _steady(result, n):
    """The limits without a duty cycle for ``n`` robots (duty cycles: :func:`duty_figure`)."""
    return [r for r in result.limited if r.robots == n and r.limit.duty_every == 1]


def limited_power_figure(result, path) -> Path:
    """The paper's figure "limited power": per robot number, the power of unlimited robots
    and of each limit (solid), with each limit's available power (dashed: what one robot
    would get using all oxygen reaching it); the body capillary shaded."""
    plt = _plt()
    numbers = sorted({r.robots for r in result.limited})
    fig, axes = plt.subplots(1, len(numbers), figsize=(6.5 * len(numbers), 4.2),
                             squeeze=False)
    for ax, n in zip(axes[0], numbers):
        free = _unlimited(result, n)
        ax.plot(free.t, free.power * 1e12, color="k", label="unlimited")
        for i, r in enumerate(_steady(result, n)):
            tr = r.active
            line, = ax.plot(tr.t, tr.power * 1e12, color=f"C{i}", label=r.limit.name)
            ax.plot(tr.t, tr.available * 1e12, "--", lw=1, color=line.get_color(),
                    label=f"available, {r.limit.name}")
        _capillary_lines(ax, free)
        ax.set(xlabel="time since leaving the lung [s]", ylabel="robot power [pW]",
               title=f"Power for {_label(n)}", ylim=(0, None))
        _legend(ax, len(ax.get_lines()) + 1)
    return _save(plt, fig, path)


def limited_oxygen_figure(result, path) -> Path:
    """The paper's figure "limited power oxygen": plasma O2 for the same runs."""
    plt = _plt()
    numbers = sorted({r.robots for r in result.limited})
    fig, axes = plt.subplots(1, len(numbers), figsize=(6.5 * len(numbers), 4.2),
                             squeeze=False)
    for ax, n in zip(axes[0], numbers):
        free = _unlimited(result, n)
        ax.plot(result.circulating[0].t, result.circulating[0].c / 1e22, "k:",
                label="no robots")
        ax.plot(free.t, free.c / 1e22, color="k", label="unlimited")
        for i, r in enumerate(_steady(result, n)):
            ax.plot(r.active.t, r.active.c / 1e22, color=f"C{i}", label=r.limit.name)
        _capillary_lines(ax, free)
        ax.set(xlabel="time since leaving the lung [s]",
               ylabel="plasma O$_2$ [$10^{22}$ molecules/m$^3$]",
               title=f"Oxygen for {_label(n)}", ylim=(0, None))
        _legend(ax, len(ax.get_lines()) + 1)
    return _save(plt, fig, path)


def duty_figure(result, path) -> Path:
    """Duty cycles over their k circuits in sequence: the plasma O2 of a synchronized cycle
    (one loop with every robot active, k - 1 without: the blood oscillates) beside an
    independent one's (every loop with N / k active)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 4))
    cycles = [r for r in result.limited if r.limit.duty_every > 1]
    for i, r in enumerate(cycles):
        k, period = r.limit.duty_every, r.active.t[-1]
        loops = [r.active] + [r.idle if r.limit.duty_mode == "synchronized" else r.active] * (
            k - 1)
        t = np.concatenate([tr.t + j * period for j, tr in enumerate(loops)])
        c = np.concatenate([tr.c for tr in loops])
        ax.plot(t, c / 1e22, color=f"C{i}", label=f"{r.limit.name}: {_label(r.robots)}, "
                f"{r.limit.duty_mode}, 1 circuit in {k}")
    ax.set(xlabel="time [s] (circuits in sequence)",
           ylabel="plasma O$_2$ [$10^{22}$ molecules/m$^3$]",
           title="Duty cycles: the plasma over their circuits", ylim=(0, None))
    ax.legend(fontsize=8)
    return _save(plt, fig, path)


def figure_tasks(result, folder: Path) -> list:
    """The loop's figures as zero-argument callables, each drawing one PNG into ``folder``
    and returning its path (the loop command shares them out over both cores)."""
    def task(fn, name):
        return lambda: fn(result, folder / name)
    out = [task(power_figure, "power.png"), task(oxygen_figure, "oxygen.png"),
           task(tissue_figure, "tissue.png"), task(diameters_figure, "diameters.png")]
    if result.capillaries:
        out.append(task(capillary_figure, "capillary.png"))
    if len(result.circulating) > 2:  # two robot numbers or more
        out.append(task(robots_figure, "power_vs_robots.png"))
    if any(r.limit.duty_every == 1 for r in result.limited):
        out += [task(limited_power_figure, "limited_power.png"),
                task(limited_oxygen_figure, "limited_oxygen.png")]
        if any(r.limit.duty_every > 1 for r in result.limited):
            out.append(task(duty_figure, "duty.png"))
    return out


def sweep_figure(rows: list[dict], key: str, path) -> Path:
    """Average (solid) and minimum (dashed) robot power against the swept ``key``, one
    colour per robot number (one curve when the robot number is what is swept); a log
    axis for a key that spans more than a decade."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    groups = [(None, rows)] if key == "loop.robots" else [
        (n, [r for r in rows if r["robots"] == n]) for n in sorted({r["robots"] for r in rows})]
    for i, (n, group) in enumerate(groups):
        sel = sorted(group, key=lambda r: r[key])
        x = [r[key] for r in sel]
        ax.plot(x, [r["average_power"] * 1e12 for r in sel], "o-", color=f"C{i}",
                label="average" if n is None else _label(n))
        # the minimum where the plasma is not depleted (None: the paper's "none")
        low = [(xi, r["minimum_power"]) for xi, r in zip(x, sel) if r["minimum_power"]]
        ax.plot([a for a, _ in low], [b * 1e12 for _, b in low], "s--", color=f"C{i}",
                label="minimum" if n is None else None)
    xs = [r[key] for r in rows]
    if min(xs) > 0 and max(xs) >= 10 * min(xs):
        ax.set_xscale("log")
    ax.set(xlabel=key, ylabel="robot power [pW]",
           title="Average (solid) and minimum (dashed) power over the loop", ylim=(0, None))
    ax.legend()
    return _save(plt, fig, path)
