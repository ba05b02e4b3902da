"""What the command line prints: progress and log lines on stderr, and after a run the
one-case summary, the loop's table "power", the design's numbers beside the paper's, a
placement (:mod:`fvsolver.cli`)."""

from __future__ import annotations

import logging
import sys


class Progress:
    """Solver iterations on one rewritten stderr line, only when stderr is a terminal."""

    def __init__(self, enabled: bool):
        self.enabled = enabled and sys.stderr.isatty()
        self.active = False

    def __call__(self, stage: str, iteration: int, residual: float) -> None:
        if self.enabled and iteration % 5 == 0:
            sys.stderr.write(f"\r{stage}: iteration {iteration:4d}, residual {residual:.2e}  ")
            sys.stderr.flush()
            self.active = True

    def done(self) -> None:
        if self.active:
            sys.stderr.write("\n")
            self.active = False


class LogFormatter(logging.Formatter):
    """Log lines as they are, warnings marked: ``fvsolver: warning: <message>``."""

    def format(self, record):
        text = record.getMessage()
        return f"fvsolver: warning: {text}" if record.levelno >= logging.WARNING else text


class LineHandler(logging.StreamHandler):
    """Log lines on stderr; a progress line in flight is ended first."""

    def __init__(self, progress: Progress):
        super().__init__(sys.stderr)
        self.progress = progress

    def emit(self, record):
        if not record.getMessage().strip():  # (a library's empty warning: no blank line)
            return
        self.progress.done()
        super().emit(record)


def print_summary(name: str, summary) -> None:
    """The headline numbers of one run on stdout, from summary.json's content (which a
    PETSc run has on rank 0 without the whole grid)."""
    d = summary.to_dict()
    f, ox = d["flow"], d["oxygen"]
    head = f"{name}: {d['grid']['fluid_cells']} fluid cells"
    if f is None:
        head += ", still fluid"
    else:
        head += f", Q = {f['flow_rate']:.4e} m^3/s, pressure drop {f['pressure_drop']:.4e} Pa"
        if d["robots"]:
            head += f" ({f['pressure_drop'] / f['pressure_drop_empty']:.4f} x empty vessel)"
        head += "".join(f", {k} {v:.4f}" for k, v in f.get("branch_split", {}).items())
    print(head + f", {summary.timing['total']:.1f} s")
    if ox is not None:
        relative = ox["units"].startswith("relative")
        if ox["robots"]:
            print("  robot power [pW]: " + ", ".join(f"{r['power'] * 1e12:.1f}"
                                                     for r in ox["robots"])
                  + ("  (relative run, scaled to c_in = c_lung)" if relative else ""))
        unit = "m^3/s per unit c_in" if relative else "molecules/s"
        print(f"  O2: inflow {ox['inflow']:.4e}, outflow {ox['outflow']:.4e}, uptake "
              f"{ox['total_uptake']:.4e} ({unit}), balance error "
              f"{ox['balance_relative_error']:.1e}")


def print_loop(case, result) -> None:
    """Table "power" beside the paper's, on stdout."""
    def pw(v):
        return "none" if v is None else f"{v * 1e12:.0f} pW"

    print(f"{case.name}: circulation loop, {case.loop.period:g} s, transit {case.loop.transit}"
          f", {result.seconds:.2f} s")
    rows = result.scenario_rows()
    note = ("   (paper in brackets)" if any("paper" in r for r in rows) else
            "   (not the paper's parameters: its table is not shown)")
    print(f"  {'robots':>8}  {'average':>17}  {'minimum':>17}  {'dissipation':>15}{note}")
    for row in rows:
        paper = row.get("paper", {})
        avg = f"{pw(row['average_power'])} ({pw(paper['average_power'])})" if paper else pw(
            row["average_power"])
        low = f"{pw(row['minimum_power'])} ({pw(paper['minimum_power'])})" if paper else pw(
            row["minimum_power"])
        dis = f"{row['dissipation']:.1f} W" + (f" ({paper['dissipation']:g} W)" if paper else "")
        print(f"  {row['robots']:8.0e}  {avg:>17}  {low:>17}  {dis:>15}")
    for v in result.vein_inlet():
        if v["robots"] > 0:
            print(f"  {v['robots']:.0e} robots: c = {v['c']:.3e} where a "
                  f"{v['diameter'] * 1e3:.2f} mm vein starts (t = {v['time']:.1f} s)")
    if result.limited:
        print(f"  {'limited robots':<42} {'robots':>6}  {'average':>8}  {'min (on)':>8}  "
              f"{'heat':>7}  {'c_end':>9}")
    for r in (x.row(case) for x in result.limited):
        print(f"  {r['limit']['name']:<42} {r['robots']:6.0e}  {pw(r['average_power']):>8}  "
              f"{pw(r['minimum_power']):>8}  {r['dissipation']:5.1f} W  {r['c_end']:9.3e}")
    if getattr(result, "body", None) is not None:
        from .loop.body_report import print_body

        print_body(case, result.body)


def placement(values: dict) -> str:
    out = []
    for k, v in values.items():
        if k == "robots.layout":
            continue
        name = k.split(".")[-1]
        if isinstance(v, list):
            out.append(f"{name} = [" + ", ".join(f"{x * 1e6:.2f}" for x in v) + "] um")
        elif name == "standoff":
            out.append(f"{name} = {v * 1e6:.3f} um")
        else:
            out.append(f"{name} = {v:.4g}")
    return ", ".join(out)


def say_written(paths, out) -> None:
    """The files a run wrote, one log line each; a study's per-point files under
    ``out``/runs as one line (a 56-point study wrote 112 of them)."""
    import logging
    from pathlib import Path

    log = logging.getLogger("fvsolver.cli")
    runs = Path(out) / "runs"
    points = [Path(p) for p in paths if runs in Path(p).parents]
    for p in paths:
        if Path(p) not in points:
            log.info("wrote %s", p)
    if points:
        n = len({p.relative_to(runs).parts[0] for p in points})
        names = sorted({p.name for p in points})
        log.info("wrote %s/<point>/: %s for %d point%s", runs, ", ".join(names), n,
                 "s" * (n != 1))


def print_design(result) -> None:
    """Every number of the paper's storage section beside ours (docs/storage.md)."""
    print(f"{result.case.name}: oxygen storage and transport robots "
          f"({result.seconds:.2f} s)")
    print(f"  {'':<54} {'the paper':>20} {'fvsolver':>12} {'diff':>7}")
    section = None
    for r in result.paper_rows():
        if r["section"] != section:
            section = r["section"]
            print(f"  {section.replace('_', ' ')}")
        diff = "" if r["relative_difference"] is None else f"{100 * r['relative_difference']:+.1f}%"
        print(f"    {r['what'][:52]:<52} {r['paper_says'][:20]:>20} {r['ours_shown']:>12} "
              f"{diff:>7}")
    d = result.transport
    if d is None:
        print("  no transport robot satisfies the three constraints (design figure)")


def where_raised(err: BaseException) -> str:
    """Where in fvsolver ``err`` was raised: "in <function> (<module>)", from the deepest
    frame of the package in its traceback (what was being allocated)."""
    import traceback
    from pathlib import Path

    here = str(Path(__file__).resolve().parent)
    frames = [f for f in traceback.extract_tb(err.__traceback__)
              if str(Path(f.filename).resolve()).startswith(here)]
    if not frames:
        return "(outside fvsolver's code)"
    f = frames[-1]
    module = Path(f.filename).resolve().relative_to(Path(here).parent).with_suffix("")
    return f"in {f.name} ({'.'.join(module.parts)})"
