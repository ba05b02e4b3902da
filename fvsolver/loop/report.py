"""A loop run: every scenario solved, the paper's tables, summary.json, CSV and figures.

    run_loop(case)            -> LoopResult (no printing, no writing)
    LoopResult.write(out)     summary.json, loop.csv, capillary.csv, circuit.csv and, with
                              matplotlib, power.png, oxygen.png, tissue.png, capillary.png,
                              diameters.png (the paper's figures "power", "oxygen", "tissue",
                              "capillary", "diameters")
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import CaseError
from ..io.outdir import OutputFolder
from ..io.results import write_csv, write_json
from .circuit import build_circuit, huang_orders, order_blood_time
from .limits import Limit, run_limits
from .markov import markov_figure, solve_markov
from .model import Scenario, Trajectory, solve_scenario

DEPLETED = 1e-6  # c_end / c_lung below this: the paper's minimum power "none"

# the paper's table "power" (average, minimum [W], total dissipation [W])
PAPER_POWER = {1e10: (460e-12, 380e-12, 9.0), 1e11: (325e-12, 240e-12, 65.0),
               1e12: (120e-12, None, 240.0)}


@dataclass(frozen=True)
class LoopResult:
    """Every scenario of a loop case, solved (:func:`run_loop`): the circuit's segments, a
    :class:`~fvsolver.loop.model.Trajectory` per robot number circulating and anchored in
    capillaries, the limited runs, the Markov chain and the body paths; ``to_dict`` is
    summary.json, ``write`` the output folder.  Nothing is written until asked."""

    case: object
    segments: list
    circulating: list  # Trajectory per robot number (the first without robots)
    capillaries: list  # Trajectory per robot number, robots anchored in capillaries
    seconds: float
    limited: list = ()  # LimitedRun per [[loop.limits]] and robot number (:mod:`.limits`)
    markov: object = None  # MarkovResult of the case's [markov] table (:mod:`.markov`)
    body: object = None  # BodyResult of the case's [body] table (:mod:`.body_report`)

    def scenario_rows(self) -> list[dict]:
        """Table "power": one row per robot number (circulating robots)."""
        return [_power_row(self.case, tr) for tr in self.circulating if tr.scenario.robots > 0]

    def capillary_scenario_rows(self) -> list[dict]:
        """The same rows for the robots anchored in capillaries, one per robot number."""
        return [_power_row(self.case, tr) for tr in self.capillaries]

    def to_dict(self) -> dict:
        """The content of summary.json (docs/interface.md): the case, ``loop`` with the
        scenarios, the capillary scenarios, the circuit and the vein inlet; ``markov`` and ``body``
        when the case has them; the timing."""
        lp = self.case.loop
        return {"case": self.case.to_dict(),
                "loop": {"scenarios": self.scenario_rows()
                         + [r.row(self.case) for r in self.limited],
                         "no_robots": _power_row(self.case, self.circulating[0]),
                         "capillary_scenarios": self.capillary_scenario_rows(),
                         "robot_spacing": spacing_table(self.case),
                         "vein_inlet": self.vein_inlet(),
                         "circuit": [_segment_row(self.case, s) for s in self.segments],
                         "period": lp.period, "transit": lp.transit,
                         **({} if self.body is None else
                            {"paths": self.body.path_table()})},
                **({} if self.markov is None else
                   {"markov": self.markov.to_dict(max(self.case.loop.robots))}),
                "timing": {"total": self.seconds}} | self._body_tables()

    def _body_tables(self) -> dict:
        """loop.paths and the body table of a [body] case (merged in by to_dict)."""
        return {} if self.body is None else {"body": self.body.to_dict(self.case)["body"]}

    def vein_inlet(self) -> list[dict]:
        """Plasma concentration where the systemic veins reach ``loop.vein_diameter`` (the
        start of the nearest Huang vein order, inside the large venous side), per robot
        number, and when c falls to 0.5e22 (the vein cases' inlet)."""
        lp = self.case.loop
        Q = lp.blood_volume / lp.period
        veins = sorted((o for o in huang_orders() if o.tree == "vein"), key=lambda o: o.order)
        target = min(veins, key=lambda o: abs(math.log(o.diameter / lp.vein_diameter)))
        extra = sum(order_blood_time(o, Q) for o in veins
                    if lp.small_diameter <= o.diameter and o.order < target.order)
        venous = next(j for j, s in enumerate(self.segments) if s.part == "large venous side")
        out = []
        for tr in self.circulating:
            start = tr.t[np.argmax(tr.segment == venous)]
            t = start + extra  # h = h_full there: the clock is the blood's
            below = np.nonzero(tr.c < 0.5e22)[0]
            out.append({"robots": tr.scenario.robots, "diameter": target.diameter,
                        "time": t, "c": tr.at(t),
                        "time_c_0.5e22": float(tr.t[below[0]]) if below.size else None})
        return out

    def write(self, out_dir: str | Path, *, force: bool = False, plots: bool = True) -> list:
        """Write summary.json, the CSV tables and (``plots``) the figures into ``out_dir``, an
        output folder fvsolver owns (``force``: a foreign folder too).  Returns the paths."""
        folder = OutputFolder(out_dir, force=force)

        def files(staging: Path) -> list[Path]:
            d = self.to_dict()
            written = [write_json(staging / "summary.json", d),
                       write_csv(staging / "loop.csv", self.loop_rows()),
                       write_csv(staging / "capillary.csv", self.capillary_rows()),
                       write_csv(staging / "circuit.csv", d["loop"]["circuit"])]
            if self.limited:
                written.append(write_csv(staging / "limits.csv", self.limit_rows()))
            if self.body is not None:
                written.append(write_csv(staging / "paths.csv", self.body.sample_rows()))
            if plots:
                from ..forked import forked_map
                from . import figures

                tasks = figures.figure_tasks(self, staging)
                if self.body is not None:
                    from .body_figures import figure_tasks as body_tasks

                    tasks += body_tasks(self.body, self.case, staging)
                if self.markov is not None:
                    tasks.append(lambda: markov_figure(self.markov, staging / "markov.png"))
                written += forked_map(tasks)  # on both cores (single-threaded Agg each)
            return written

        return folder.publish(self.case.to_dict(), files)

    def loop_rows(self) -> list[dict]:
        """loop.csv: time, part, and per robot number c, saturation and robot power."""
        ref = self.circulating[0]
        rows = []
        for i, t in enumerate(ref.t):
            row = {"time": t, "part": self.segments[ref.segment[i]].part}
            for tr in self.circulating:
                n = f"{tr.scenario.robots:g}"
                row[f"c_{n}"] = tr.c[i]
                row[f"saturation_{n}"] = tr.saturation[i]
                row[f"power_{n}"] = tr.power[i] if tr.scenario.robots > 0 else ""
            rows.append(row)
        return rows

    def limit_rows(self) -> list[dict]:
        """limits.csv: time, part, and per limit and robot number the active circuit's c,
        robot power and available power (a robot using all oxygen reaching it)."""
        ref = self.limited[0].active
        rows = []
        for i, t in enumerate(ref.t):
            row = {"time": t, "part": self.segments[ref.segment[i]].part}
            for r in self.limited:
                tag = f"{r.limit.name}_{r.robots:g}".replace(" ", "_")
                row[f"c_{tag}"] = r.active.c[i]
                row[f"power_{tag}"] = r.active.power[i]
                row[f"available_{tag}"] = r.active.available[i]
            rows.append(row)
        return rows

    def capillary_rows(self) -> list[dict]:
        """capillary.csv: distance along the body capillary, c and power per robot number
        (robots anchored in the capillaries)."""
        if not self.capillaries:
            return []
        ref = self.capillaries[0]
        L = self.case.loop.capillary_length
        rows = []
        for i, t in enumerate(ref.t):
            row = {"distance": L * t / ref.t[-1]}
            for tr in self.capillaries:
                n = f"{tr.scenario.robots:g}"
                row[f"c_{n}"], row[f"power_{n}"] = tr.c[i], tr.power[i]
            rows.append(row)
        return rows


def _power_row(case, tr: Trajectory) -> dict:
    depleted = tr.c[-1] < DEPLETED * case.loop.c_lung
    row = {"robots": tr.scenario.robots, "placement": tr.scenario.placement, "limit": None,
           "average_power": tr.average_power,
           "minimum_power": None if depleted else tr.minimum_power,
           "final_power": float(tr.power[-1]) if tr.scenario.robots > 0 else None,
           "dissipation": tr.dissipation, "robot_uptake": tr.robot_uptake,
           "robots_held": tr.robots_held, "robots_in_lung": tr.robots_in_lung,
           "tissue_uptake": tr.tissue_uptake,
           "tissue_relative_power": tr.tissue_relative_power,
           "c_end": float(tr.c[-1]), "saturation_end": float(tr.saturation[-1]),
           "c_capillary_entry": tr.at(tr.capillary_span[0]),
           "c_capillary_exit": tr.at(tr.capillary_span[1]),
           "oxygen_lost": tr.lost, "balance_relative_error": tr.balance_relative_error}
    paper = PAPER_POWER.get(tr.scenario.robots)
    if paper and tr.scenario.placement == "circulating" and case.has_paper_parameters:
        row["paper"] = {"average_power": paper[0], "minimum_power": paper[1],
                        "dissipation": paper[2]}
    return row


def _segment_row(case, s) -> dict:
    rho = 1.0 if case.loop.transit == "blood" else s.cell_speed_ratio(
        case.oxygen.hematocrit_systemic)
    return {"name": s.name, "part": s.part, "diameter": s.diameter, "length": s.length,
            "hematocrit": s.hematocrit, "blood_time": s.blood_time,
            "robot_time": s.blood_time / rho}


def spacing_table(case) -> list[dict]:
    """Table "scenarios": nanocrit, number density and typical robot spacings."""
    lp = case.loop
    out = []
    for n in lp.robots:
        nu = n / lp.blood_volume
        per_capillary = 1 / (nu * math.pi * (lp.capillary_diameter / 2) ** 2)
        out.append({"robots": n, "nanocrit": n * 4 / 3 * math.pi * lp.robot_radius ** 3
                    / lp.blood_volume, "number_density": nu,
                    "spacing_large_vessels": nu ** (-1 / 3),
                    "spacing_capillaries": per_capillary if per_capillary
                    <= lp.capillary_length else None,
                    "spacing_body": (lp.body_volume / n) ** (1 / 3)})
    return out


def run_loop(case) -> LoopResult:
    """Solve every scenario of a loop case (no printing, no writing)."""
    t0 = time.perf_counter()
    lp = case.loop
    try:
        segments = build_circuit(lp, case.oxygen.hematocrit_systemic, lp.blood_volume)
    except ValueError as err:
        raise CaseError("loop.period", str(err)) from None
    kw = {"subdivide": lp.subdivide}
    circulating = [solve_scenario(case, segments, Scenario("no robots", 0.0), **kw)]
    capillaries = []
    for n in lp.robots:
        if "circulating" in lp.placements:
            circulating.append(solve_scenario(case, segments, Scenario(f"{n:g}", n), **kw))
        if "capillaries" in lp.placements:
            capillaries.append(solve_scenario(case, segments,
                                              Scenario(f"{n:g}", n, "capillaries"), **kw))
    markov = None
    if case.markov is not None:  # the data robots: the active share the chain leaves
        markov = solve_markov(case.markov)
        data = Limit(name="data collection (Markov)", active_fraction=markov.active_fraction)
        case_run = replace(case, limits=(*case.limits, data))
    else:
        case_run = case
    limited = run_limits(case_run, segments, solve_scenario, **kw)
    body = None
    if case.body is not None:
        from .body_report import run_body

        body = run_body(case, segments)
    return LoopResult(case, segments, circulating, capillaries, time.perf_counter() - t0,
                      limited, markov, body)
