"""The README's worked examples and the tables of docs/loop.md, docs/storage.md,
docs/mitigation.md and docs/networks.md, generated
from real runs (so they cannot go stale).

    python docs/generate.py            rerun the quick examples, rewrite the files
    python docs/generate.py --all      also the study and the optimiser (~5 min)
    python docs/generate.py --check    rerun the quick examples, report what differs

A console block (of README.md or docs/loop.md) is a fenced ``console`` block whose first line is
``$ .venv/bin/fvsolver ARGS``: the command is run from a scratch folder that links the
checkout's ``cases`` and ``geometries`` (so ``output/...`` in what it prints is the same as a
reader's), with the output it prints (stderr and stdout, in order) as the block's body.
Times, the machine's memory limit and the study engine's progress lines differ from run to
run and machine to machine: they are compared as placeholders (:func:`normalised`), and a
long example (``LONG``) is rerun only with ``--all``.  Between the markers
``<!-- generated: NAME -->`` and ``<!-- end: NAME -->`` is a paragraph made from a run's
summary.json (:data:`PARAGRAPHS`).  tests/test_readme.py runs ``--check``'s comparison.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
COMMAND = "$ .venv/bin/fvsolver "
#: examples too long to rerun on every check: the study and the optimiser
LONG = ("run cases/capillary_theta.toml", "optimize cases/capillary_optimize.toml")
BLOCK = re.compile(r"```console\n(\$ \.venv/bin/fvsolver [^\n]*)\n(.*?)```", re.S)
# what differs between runs: durations, the machine's memory limit, a study's progress, and
# residuals and balance errors at round-off (below 1e-8: their digits move with the memory
# alignment of numpy's SIMD sums, 1.216e-12 here and 1.220e-12 in a fresh environment)
_VARIABLE = [(re.compile(r"\b\d+(\.\d+)? s\b"), "<t> s"),
             (re.compile(r"\(limit [0-9.]+ GB\)"), "(limit <m> GB)"),
             (re.compile(r"(residual|balance error) -?\d(\.\d+)?e-(0?9|[1-9]\d)\b"),
              r"\1 <round-off>")]
_PROGRESS = re.compile(r"^\d+/\d+ (points|evaluations) .*$\n?", re.M)


def normalised(text: str) -> str:
    for pattern, placeholder in _VARIABLE:
        text = pattern.sub(placeholder, text)
    return text


def run(command: str, scratch: Path) -> str:
    """What ``fvsolver ARGS`` prints, run from ``scratch`` (module docstring)."""
    args = command[len(COMMAND):].split()
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    r = subprocess.run([sys.executable, "-m", "fvsolver", *args], cwd=scratch, env=env,
                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                       timeout=3600)
    if r.returncode != 0:
        raise RuntimeError(f"{command} exited {r.returncode}:\n{r.stdout}")
    return _PROGRESS.sub("", r.stdout)


def scratch_folder() -> tempfile.TemporaryDirectory:
    tmp = tempfile.TemporaryDirectory(prefix="fvsolver-readme-")
    for name in ("cases", "geometries"):
        (Path(tmp.name) / name).symlink_to(ROOT / name)
    return tmp


def capillary_paragraph(scratch: Path) -> str:
    """The worked example's paragraph, from the capillary run's summary.json and one more run
    with the robots on alternating sides."""
    d = json.loads((scratch / "output" / "capillary" / "summary.json").read_text())
    out = scratch / "output" / "capillary_180"
    run(f"{COMMAND}run cases/capillary.toml --set robots.theta_deg=180 --set output.vtk=false "
        f"--set output.plots=false --out {out} --quiet", scratch)
    d180 = json.loads((out / "summary.json").read_text())
    ox = d["oxygen"]
    powers = [r["power"] * 1e12 for r in ox["robots"]]
    taken = ox["robot_uptake_total"] / ox["inflow"]
    ox_case = d["case"]["oxygen"]
    alone = (ox_case["efficiency"] * ox_case["energy_per_glucose"] / 6 * 4 * math.pi
             * ox_case["diffusivity"] * d["case"]["robots"]["radius"] * 7e22 * 1e12)

    def extra(s):
        return 100 * (s["flow"]["resistance_ratio"] - 1)

    return (f"At 1 mm/s the five robots take {100 * taken:.0f} % of the oxygen entering the "
            f"capillary; the first gets\n{powers[0]:.0f} pW (an isolated robot at c_lung "
            f"would get {alone:.0f} pW), the last {powers[-1]:.0f} pW.  The robots raise the\n"
            f"capillary's resistance by {extra(d):.1f} % ({extra(d180):.1f} % when they "
            "alternate sides, `--set\nrobots.theta_deg=180`); the paper reports about 20 % "
            "for both layouts.  Relative runs\n(plasma only, inlet 1) report uptake in m^3/s "
            "per unit inlet concentration and power at\nc_in = c_lung = 7e22 molecules/m^3.\n")


#: the loop's open choices, as in docs/loop.md's table: (label, --set overrides)
LOOP_CHOICES = [
    ("paper's parameters (default)", {}),
    ('`loop.transit = "cell"`', {"loop.transit": "cell"}),
    ("`loop.lung_capillary_time = 0`", {"loop.lung_capillary_time": 0.0}),
    ("`loop.venous_ratio = 1`", {"loop.venous_ratio": 1.0}),
    ("`loop.small_diameter = 2e-3`", {"loop.small_diameter": 2e-3}),
    ("`loop.period = 64.8` (5 L/min)", {"loop.period": 64.8}),
    ("`loop.capillary_time = 0.5`", {"loop.capillary_time": 0.5}),
    ("`loop.capillary_time = 2`", {"loop.capillary_time": 2.0}),
    ("`tissue.power_max = 1.6e3` (0.4x)", {"tissue.power_max": 1.6e3}),
]


def _loop_rows(over: dict) -> dict:
    from fvsolver.loop import load_loop_case, run_loop

    case = load_loop_case(ROOT / "cases" / "circulation.toml",
                          {"loop.placements": ["circulating"], **over})
    return {r["robots"]: r for r in run_loop(case).scenario_rows()}


def loop_choices_table(_scratch: Path) -> str:
    """docs/loop.md's table of table "power" under each open choice of the loop."""
    from fvsolver.loop.report import PAPER_POWER

    def cells(avg, low, heat):
        low = "none" if low is None else f"{low * 1e12:.0f}"
        return [f"{avg * 1e12:.0f}", low, f"{heat:.1f}"]

    head = ["run"] + [f"{k} {n}" for n in ("1e10", "1e11", "1e12")
                      for k in ("avg", "min", "heat")]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    paper = [x for n in (1e10, 1e11, 1e12) for x in cells(*PAPER_POWER[n][:2], 0.0)]
    for i, n in enumerate((1e10, 1e11, 1e12)):
        paper[3 * i + 2] = f"{PAPER_POWER[n][2]:g}"
    lines.append("| **paper** | " + " | ".join(paper) + " |")
    for label, over in LOOP_CHOICES:
        rows = _loop_rows(over)
        vals = [x for n in (1e10, 1e11, 1e12) for x in cells(
            rows[n]["average_power"], rows[n]["minimum_power"], rows[n]["dissipation"])]
        lines.append(f"| {label} | " + " | ".join(vals) + " |")
    return "\n".join(lines) + "\n"


def loop_paper_table(_scratch: Path) -> str:
    """docs/loop.md's table of our table "power" beside the paper's, with the differences."""
    from fvsolver.loop.report import PAPER_POWER

    rows = _loop_rows({})
    lines = ["| number | paper | ours | difference | within 5 % |", "|---|---|---|---|---|"]
    within = 0
    for n in (1e10, 1e11, 1e12):
        avg, low, heat = PAPER_POWER[n]
        ours = rows[n]
        for name, theirs, mine, unit, scale in (
                ("average", avg, ours["average_power"], "pW", 1e12),
                ("minimum", low, ours["minimum_power"], "pW", 1e12),
                ("heat", heat, ours["dissipation"], "W", 1.0)):
            if theirs is None:
                lines.append(f"| {n:.0e} {name} | none | "
                             f"{'none' if mine is None else f'{mine * scale:.0f} {unit}'} | | "
                             "yes (not counted) |")
                continue
            d = mine / theirs - 1
            within += abs(d) <= 0.05
            fmt = ".0f" if unit == "pW" else ".1f"
            lines.append(f"| {n:.0e} {name} | {theirs * scale:g} {unit} | "
                         f"{mine * scale:{fmt}} {unit} | {100 * d:+.1f} % | "
                         f"{'yes' if abs(d) <= 0.05 else 'no'} |")
    return "\n".join(lines) + f"\n\nSo the 5 % goal is met for {within} of the 8 numbers.\n"


def loop_limits_table(_scratch: Path) -> str:
    """docs/loop.md's table of cases/circulation_limits.toml: every limit for 1e12 robots."""
    from fvsolver.loop import load_loop_case, run_loop

    case = load_loop_case(ROOT / "cases" / "circulation_limits.toml")
    res = run_loop(case)
    free = next(tr for tr in res.circulating if tr.scenario.robots == 1e12)

    def pw(v):
        return "none" if v is None else f"{v * 1e12:.0f} pW"

    lines = ["| 1e12 robots | average per robot | minimum (active circuit) | power at the "
             "loop's end | heat | plasma at the loop's end |", "|---|---|---|---|---|---|",
             f"| unlimited | {pw(free.average_power)} | none | {pw(free.power[-1])} | "
             f"{free.dissipation:.1f} W | {free.c[-1]:.2e} |"]
    for r in res.limited:
        row = r.row(case)
        lines.append(f"| {row['limit']['name']} | {pw(row['average_power'])} | "
                     f"{pw(row['minimum_power'])} | {pw(row['final_power'])} | "
                     f"{row['dissipation']:.1f} W | {row['c_end']:.2e} |")
    return "\n".join(lines) + "\n"


def storage_paper_table(scratch: Path) -> str:
    """docs/storage.md: every number of the paper's storage section beside ours, and why
    where they differ."""
    from fvsolver.design import design_case_from_dict, run_design

    res = run_design(design_case_from_dict({}))
    lines = ["| | what | the paper | fvsolver | difference | why |",
             "|---|---|---|---|---|---|"]
    for r in res.paper_rows():
        lines.append(f"| {r['section'].replace('_', ' ')} | {r['what']} | {r['paper_says']} | "
                     f"{r['ours_shown']} | {100 * r['relative_difference']:+.1f} % | "
                     f"{r['why']} |")
    return "\n".join(lines) + "\n"


def storage_keys_table(scratch: Path) -> str:
    """docs/storage.md: every key of a design case with its default and meaning."""
    from fvsolver.design.config import design_parameter_rows

    lines = ["| key | default | meaning |", "|---|---|---|"]
    for key, default, doc in design_parameter_rows():
        lines.append(f"| `{key}` | {default:.4g} | {doc} |" if isinstance(default, float)
                     else f"| `{key}` | {default} | {doc} |")
    return "\n".join(lines) + "\n"


def storage_3d_tables(scratch: Path) -> str:
    """docs/storage.md: the release share against a / d and the group's per-robot uptake,
    3-D solves on two grids (``--all`` only: about two minutes)."""
    from fvsolver.design.diffusion import (
        group_exponent,
        release_share,
        robot_group,
        robot_group_in_flow,
    )

    lines = ["| d / a | a / d | exact (b = a/2) | a/h = 4 | a/h = 8 | error vs a / d (a/h = 8) |",
             "|---|---|---|---|---|---|"]
    for d in (2.5e-6, 3e-6, 4e-6, 6e-6, 8e-6):
        c, f = release_share(d, 0.25e-6), release_share(d, 0.125e-6)
        lines.append(f"| {d / 1e-6:g} | {f['a/d']:.4f} | {f['exact']:.4f} | {c['share']:.4f} "
                     f"| {f['share']:.4f} | {100 * f['error_point']:+.2f} % |")
    lines += ["", "| robots n (k^3) | per robot, a/h = 4 | a/h = 5 | the paper's n^(-2/3) | "
              "whole group / isolated robot | least / most a robot takes | cells (a/h = 4) |",
              "|---|---|---|---|---|---|---|"]
    rows = []
    for k in (1, 2, 3, 4, 5):
        r = robot_group(k, 0.25e-6)
        fine = robot_group(k, 0.2e-6) if k <= 3 else None
        rows.append(r)
        lines.append(f"| {r['n']} | {r['per_robot']:.4f} | "
                     f"{'-' if fine is None else format(fine['per_robot'], '.4f')} | "
                     f"{r['estimate']:.4f} | {r['total']:.2f} | {1 / r['spread']:.4f} | "
                     f"{r['cells']:,} |")
    lines += ["", f"Fitted exponent of the per-robot uptake against n: "
              f"{group_exponent(rows[1:]):.3f} over n = 8 ... 125, "
              f"{group_exponent(rows[2:]):.3f} over n = 27 ... 125 (the paper: -2/3)."]
    lines += ["", "| mean speed | Peclet U a / D | one robot, over 4 pi D a | per robot of 8, over "
              "one robot's | per robot of 27, over one robot's | still plasma (8, 27) |",
              "|---|---|---|---|---|---|"]
    for U in (1e-3, 1e-2):
        one, eight, many = (robot_group_in_flow(k, U, 0.25e-6) for k in (1, 2, 3))
        lines.append(f"| {U * 1e3:g} mm/s | {one['peclet']:.2g} | {one['per_robot']:.3f} | "
                     f"{eight['per_robot'] / one['per_robot']:.3f} | "
                     f"{many['per_robot'] / one['per_robot']:.3f} | "
                     f"{rows[1]['per_robot']:.3f}, {rows[2]['per_robot']:.3f} |")
    return "\n".join(lines) + "\n"


def storage_patches_table(scratch: Path) -> str:
    """docs/storage.md: a robot with n absorbing patches (pumps) against Berg & Purcell
    (``--all`` only)."""
    from fvsolver.design.diffusion import patched_robot

    lines = ["| patches n | surface fraction s | patch radius / a | a/h | voxels per patch "
             "radius | uptake / fully absorbing | Berg & Purcell | ratio |",
             "|---|---|---|---|---|---|---|---|"]
    for n, f, dx in ((6, 0.1, 0.125e-6), (6, 0.1, 0.0625e-6), (6, 0.05, 0.0625e-6),
                     (6, 0.025, 0.0625e-6), (6, 0.025, 1e-6 / 24), (12, 0.1, 0.0625e-6),
                     (12, 0.05, 0.0625e-6), (12, 0.05, 1e-6 / 24)):
        r = patched_robot(n, f, dx, edge=6e-6)
        lines.append(f"| {n} | {f:g} | {r['patch_radius_cells'] * dx / 1e-6:.3f} | "
                     f"{r['a/dx']:.0f} | {r['patch_radius_cells']:.1f} | {r['uptake']:.4f} | "
                     f"{r['berg_purcell']:.4f} | {r['uptake'] / r['berg_purcell']:.3f} |")
    return "\n".join(lines) + "\n"


def storage_cap_tables(scratch: Path) -> str:
    """docs/storage.md: one cap converged on the (r, theta) grid against the flat disc and
    Berg & Purcell, and the voxel solver's patched robot beside it (``--all`` only)."""
    import math

    from fvsolver.design.cap import cap_convergence
    from fvsolver.design.diffusion import patched_robot

    lines = ["| cap radius s / a | converged uptake / fully absorbing | observed order | "
             "finest grid's error | flat disc s / (pi a) | Berg & Purcell s / (s + pi a) | "
             "converged / disc | converged / Berg & Purcell |",
             "|---|---|---|---|---|---|---|---|"]
    limits = {}
    for s in (0.01, 0.02, 0.05, 0.1, 0.129, 0.2, 1.0):
        r = cap_convergence(math.asin(s))
        first = r["rows"][0]
        limits[s] = r["limit"]
        name = "1 (hemisphere)" if s == 1.0 else f"{s:g}"
        lines.append(f"| {name} | {r['limit']:.5f} | {r['order']:.2f} | "
                     f"{100 * r['error']:+.2f} % | {first['disc']:.5f} | "
                     f"{first['berg_purcell']:.5f} | {r['limit'] / first['disc']:.4f} | "
                     f"{r['limit'] / first['berg_purcell']:.4f} |")
    lines += ["", "| cap | a/h | voxels per cap radius | voxel uptake / fully absorbing | "
              "against the converged cap |", "|---|---|---|---|---|"]
    for s, fraction, spacings in ((1.0, 0.5, (1e-6 / 12, 1e-6 / 24)),
                                  (0.129, (1 - math.cos(math.asin(0.129))) / 2,
                                   (1e-6 / 16, 1e-6 / 24))):
        for dx in spacings:
            v = patched_robot(1, fraction, dx, edge=6e-6)
            lines.append(f"| s = {s:g} a | {v['a/dx']:.0f} | {v['patch_radius_cells']:.1f} | "
                         f"{v['uptake']:.4f} | {100 * (v['uptake'] / limits[s] - 1):+.1f} % |")
    return "\n".join(lines) + "\n"


#: the release share in flow: per distance d / a, the voxels per radius of the red-cell runs
RELEASE_FLOW_GRIDS = {3: (4, 5, 6, 8, 10, 12, 14), 10: (4, 5, 6, 8, 10, 12)}


def storage_release_flow_table(scratch: Path, share=None) -> str:
    """docs/storage.md: the release share in a flowing capillary, plasma and red cells, on
    grids up to 14 voxels per robot radius, extrapolated from the last three (``--all``
    only: about an hour, 9 GB at the finest).  ``share(d, dx, red_cells)``: the solve (by
    default :func:`fvsolver.design.diffusion.release_share_in_flow`)."""
    from fvsolver.design.diffusion import release_share_in_flow
    from fvsolver.gallery import richardson

    if share is None:
        def share(d, dx, red_cells):
            return release_share_in_flow(d, dx, red_cells=red_cells)["share"]
    columns = max(RELEASE_FLOW_GRIDS.values(), key=len)  # every distance's grids among them
    header = ["d / a", "a / d (open still plasma)", "plasma, 1 mm/s (a/h = 4, 6)"]
    header += [f"red cells, a/h = {n}" for n in columns]
    header += ["observed order (last three)", "extrapolated"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for d, grids in RELEASE_FLOW_GRIDS.items():
        plasma = [share(d * 1e-6, 1e-6 / n, False) for n in (4, 6)]
        red = [share(d * 1e-6, 1e-6 / n, True) for n in grids]
        order, limit = richardson([1 / n for n in grids[-3:]], red[-3:])
        cells = [f"{d}", f"{1 / d:.3f}", ", ".join(f"{v:.3f}" for v in plasma)]
        cells += [f"{v:.4f}" for v in red] + ["-"] * (len(columns) - len(red))
        cells += [f"{order:.2f}", f"{limit:.3f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _group_row() -> str:
    """The 125-robot row and the fitted exponent of docs/storage.md's generated 3-D table
    (rerun by ``--all``): read from the file, not retyped."""
    text = (ROOT / "docs" / "storage.md").read_text()
    row = re.search(r"^\| 125 \| ([0-9.]+) \|", text, re.M)
    slope = re.search(r"n: (-[0-9.]+) over n = 8", text)
    if not (row and slope):
        return "see docs/storage.md"
    return (f"{100 * float(row.group(1)):.1f} % each for 125 robots on a lattice "
            f"(exponent {slope.group(1)} over 8 ... 125)")


def mitigation_table(scratch: Path) -> str:
    """docs/mitigation.md: every number of the paper's mitigation section beside ours, from
    runs of the shipped cases (the loop's limits and Markov model, the design, a coarse
    3-D release) and the generated 3-D tables of docs/storage.md."""
    import numpy as np

    from fvsolver.design import design_case_from_dict, run_design
    from fvsolver.design.diffusion import release_share
    from fvsolver.loop import load_loop_case, run_loop

    pw = 1e-12
    res = run_loop(load_loop_case(ROOT / "cases" / "circulation_limits.toml"))
    free = next(tr for tr in res.circulating if tr.scenario.robots == 1e12)
    lim = {r.limit.name: r for r in res.limited}

    def zero(tr):  # when the power first falls below 1e-3 pW
        return float(tr.t[np.argmax(tr.power < 1e-3 * pw)])

    cap = lim["200 pW cap"].active
    by_place = lim["20 / 200 / unlimited"].active
    tenth = lim["10 % of the oxygen"]
    mk = run_loop(load_loop_case(ROOT / "cases" / "data_collection.toml")).markov
    rel = release_share(3e-6, 0.25e-6)
    rows = [
        ("limits", "200 pW cap: extends the range with power, but power falls to zero "
         "before the lung", "yes",
         f"yes: zero at {zero(cap):.1f} s (unlimited: {zero(free):.1f} s), "
         f"{cap.power[-1] / pw:.0f} pW at the end",
         "`fvsolver loop cases/circulation_limits.toml`"),
        ("limits", "1e12 robots using 10 % of the oxygen: a few tens of pW each", "tens of pW",
         f"{tenth.row(res.case)['average_power'] / pw:.0f} pW average",
         "same"),
        ("limits", "20 / 200 / unlimited (arteries / capillaries / veins): power throughout",
         "yes", f"yes: at least {by_place.power.min() / pw:.0f} pW everywhere, "
         f"{by_place.power[-1] / pw:.0f} pW at the end", "same"),
        ("Markov", "robots with full data storage", "about 70 %",
         f"{100 * mk.stationary[-1]:.1f} %", "`fvsolver loop cases/data_collection.toml`"),
        ("Markov", "1e12 data robots comparable to unlimited ones", "3e11",
         f"{1e12 * mk.active_fraction:.2g}", "same"),
        ("grouping", "100 robots in a group: each gets about n^(-2/3)", "about 5 %",
         _group_row(), "`python docs/generate.py --all` (docs/storage.md)"),
        ("release", "diffusive delivery: the robot takes a / d of a release at d",
         "a / d (argument)", f"{rel['share']:.4f} at d = 3a (a / d = {rel['a/d']:.4f}, "
         "4 voxels per radius)", "`fvsolver run cases/release_share.toml`"),
    ]
    design = run_design(design_case_from_dict({}))
    rows.append(("pumps", "pumps on a few per cent of the surface catch most of the oxygen",
                 "most", f"{100 * design.values['absorption']['pump_capture']:.0f} % (5 % as "
                 "10 nm pumps, Berg & Purcell, checked in 3-D: docs/storage.md)",
                 "`fvsolver design cases/transport_robots.toml`"))
    for r in design.paper_rows():
        rows.append((r["section"].replace("_", " "), r["what"], r["paper_says"],
                     f"{r['ours_shown']} ({100 * r['relative_difference']:+.1f} %)"
                     + (f"; {r['why']}" if r["why"] else ""), "same"))
    lines = ["| part | the paper's statement | the paper | fvsolver | command |",
             "|---|---|---|---|---|"]
    lines += [f"| {a} | {b} | {c} | {d} | {e} |" for a, b, c, d, e in rows]
    return "\n".join(lines) + "\n"


def network_peer_table(_scratch: Path) -> str:
    """docs/networks.md: the shipped mesentery against NetFlowV2, with and without phase
    separation (the peer's stored results: fvsolver/network/data/SOURCE.md)."""
    import csv

    import numpy as np

    from fvsolver.network import load_network_case, run_network
    from fvsolver.network.config import DATA
    from fvsolver.network.formats import NL_PER_MIN

    lines = ["| setting | NetFlowV2 reference | segments compared | flow: largest / median "
             "difference | HD: largest / median difference | iterations |",
             "|---|---|---|---|---|---|"]
    off = [float(r["flow_nl_min"]) * NL_PER_MIN for r in
           csv.DictReader((DATA / "mesentery_546_no_separation.csv").open())]
    for label, over, ref in (("phase separation (in-vivo viscosity, MCV 55)", {}, None),
                             ("no phase separation (HD 0.4 everywhere)",
                              {"rheology.hematocrit": 0.4}, np.array(off))):
        r = run_network(load_network_case(ROOT / "cases" / "mesentery.toml",
                                          {**over, "output.plots": False}))
        q_ref = r.net.reference["flow"] if ref is None else ref
        hd_ref = r.net.reference["hd"] if ref is None else np.full(len(ref), 0.4)
        big = np.abs(q_ref) > 1e-3 * np.abs(q_ref).max()
        rel = (np.abs(np.abs(r.flow.q) - np.abs(q_ref)) / np.abs(q_ref))[big]
        dh = np.abs(r.flow.hd - hd_ref)[big]
        lines.append(f"| {label} | {'the file' if ref is None else 'rerun, phaseseparation 0'}"
                     f" | {big.sum()} | {100 * rel.max():.2g} % / {100 * np.median(rel):.2g} %"
                     f" | {dh.max():.2g} / {np.median(dh):.2g} | {r.flow.iterations} |")
    return "\n".join(lines) + "\n"


#: docs/networks.md's pieces: (what, segments) of the shipped mesentery
PIECES = (("straight segment (20 um)", "13"), ("diverging bifurcation (12 um)", "34,35,47"),
          ("converging bifurcation (14 um)", "1128,778,781"))
PIECE_GRIDS = (8, 12, 16)  # voxels across the piece's smallest diameter


def network_pieces_table(scratch: Path) -> str:
    """docs/networks.md: pieces of the mesentery in 3-D against the 1-D model of the same
    piece, on three grids (``fvsolver network --extract``; minutes: --all only)."""
    from fvsolver.network import load_network_case, run_network
    from fvsolver.network.extract import check_piece

    r = run_network(load_network_case(ROOT / "cases" / "mesentery.toml",
                                      {"output.plots": False, "paths.enabled": False}))
    lines = ["| piece | segments | voxels across | 3-D fluid cells | robot uptake | lumen "
             "volume | uptake per volume | plasma c drop | branch flow share (network / "
             "3-D) |", "|---|---|---|---|---|---|---|---|---|"]
    for what, segments in PIECES:
        for cells in PIECE_GRIDS:
            rec = check_piece(r, segments, scratch / "piece", cells=cells).record
            rows = {row["quantity"].split(" of segment")[0]: row for row in rec["rows"]}

            def d(q):
                return f"{100 * rows[q]['relative_difference']:+.2f} %"
            share = rows.get("flow share")
            split = f"{share['network_1d']:.3f} / {share['piece_3d']:.3f}" if share else "-"
            lines.append(f"| {what} | {segments.replace(',', ', ')} | {cells} | "
                         f"{rec['fluid_cells']} | {d('robot uptake')} | {d('lumen volume')} | "
                         f"{d('robot uptake per volume')} | "
                         f"{d('plasma c drop across the piece')} | {split} |")
    return "\n".join(lines) + "\n"


def body_paths_tables(scratch: Path) -> str:
    """docs/loop.md: cases/body_paths.toml's paths, population and the statements of the
    paper and its follow-up beside the numbers (--all: ~15 s)."""
    from fvsolver.loop import load_loop_case, run_loop
    from fvsolver.loop.body import ML_O2
    from fvsolver.loop.model import blood_content

    case = load_loop_case(ROOT / "cases" / "body_paths.toml")
    r = run_loop(case)
    b = r.body
    d = b.to_dict(case)["body"]
    thr = case.body.threshold * 1e12
    pw = lambda v: f"{v * 1e12:.0f} pW"  # noqa: E731
    lines = ["| robots | mean power | 5 % | median | robots below "
             f"{thr:g} pW | mixed-venous saturation | path with the lowest mean |",
             "|---|---|---|---|---|---|---|"]
    for row, run in zip(d["population"], b.runs[1:]):
        low = min(run.paths, key=lambda p: p.energy / p.time)
        pc = row["power_percentiles"]
        lines.append(f"| {row['robots']:.0e} | {pw(row['mean_power'])} | {pw(pc['p5'])} | "
                     f"{pw(pc['p50'])} | {100 * row['fraction_below_threshold']:.1f} % | "
                     f"{row['saturation_mixed_venous']:.3f} | {low.name}, "
                     f"{pw(low.energy / low.time)} |")
    mid = b.runs[len(b.runs) // 2]
    lines += ["", f"Each path with {mid.robots:.0e} robots:", "",
              "| path | share | circuit | mean power | its own lowest c [1e22/m^3] | where | "
              "then it joins, after |", "|---|---|---|---|---|---|---|"]
    for p in mid.paths:
        m = p.minimum(own=True)
        lines.append(f"| {p.name} | {100 * p.share:.1f} % | {p.time:.1f} s | "
                     f"{pw(p.energy / p.time)} | {m['minimum_concentration'] / 1e22:.3f} | "
                     f"{m['segment']} | {m['merge']}, {m['before_merge']:.1f} s |")
    none = d["no_robots"]
    k, o = d["keep_threshold"], d["organ_keep_threshold"][0]
    big = b.runs[-1]
    single = next(t for t in r.circulating if t.scenario.robots == big.robots)
    dry = [p.name for p in big.paths
           if p.minimum(own=True)["minimum_concentration"] < 1e-3 * case.loop.c_lung]
    small = b.runs[1]
    q_lung = case.loop.blood_volume / case.loop.period * float(
        blood_content(case).F(case.loop.c_lung))
    lines += ["", "| the paper or its follow-up | computed |", "|---|---|",
              f"| robot power varies among the paths | with {mid.robots:.0e} robots the mean "
              f"over a circuit runs from {pw(min(p.energy / p.time for p in mid.paths))} to "
              f"{pw(max(p.energy / p.time for p in mid.paths))} |",
              "| oxygen is lowest in veins near the ends of long paths, just before they "
              "merge | " + "; ".join(f"{p.name}: {p.minimum(own=True)['segment']}, "
                                     f"{p.minimum(own=True)['before_merge']:.1f} s before "
                                     f"{p.minimum(own=True)['merge']}" for p in
                                     sorted(mid.paths, key=lambda p: -p.time)[:3])
              + f" (the longest; the mixed venous c is {mid.c_mixed_venous / 1e22:.3f}e22) |",
              f"| tens of billions of robots keep hundreds of pW with little loss of total "
              f"oxygen | {small.robots:.0e}: every path's mean at least "
              f"{pw(min(p.energy / p.time for p in small.paths))}; the robots take "
              f"{100 * small.robot_uptake / q_lung:.1f} % of the oxygen leaving the lung |",
              f"| a trillion deplete it on long-path regions (legs, liver, slow spleen) | "
              f"{big.robots:.0e}: plasma below 0.1 % of c_lung before it mixes on "
              f"{', '.join(dry) or 'no path'} (of {len(big.paths)}) |",
              f"| (how many robots keep {thr:g} pW on every path) | a mean {thr:g} pW over a "
              f"circuit on every path up to {k['robots']:.2g} robots |",
              f"| venous mixing lets more robots run than the single loop predicts | not "
              f"here: the single loop's mean over its circuit falls to {thr:g} pW at "
              f"{k['robots_single_loop']:.2g} robots, the paths' lowest mean at "
              f"{k['robots']:.2g} ({k['robots'] / k['robots_single_loop']:.2f} x); at "
              f"{big.robots:.0e} the robots' mean power is {pw(d['population'][-1]['mean_power'])}"
              f", the single loop's {pw(single.average_power)}. The mixing restores oxygen "
              f"where the short paths' veins join, after the long paths' robots have spent "
              f"their extra time in depleted veins |",
              f"| organ-specific use tolerates more robots than all robots using power | "
              f"robots using power only in the {o['bed']}: a mean {thr:g} pW there up to "
              f"{o['robots_paths']:.2g} ({o['robots_paths'] / k['robots']:.1f} x); the single "
              f"loop's picture of them ({100 * o['time_share']:.1f} % of their time active) "
              f"says {o['robots_single_loop']:.2g} |",
              f"| (the resting body) | tissue {none['tissue_uptake'] * 60 / ML_O2:.0f} ml "
              f"O2/min, mixed-venous saturation {none['saturation_mixed_venous']:.3f} |"]
    return "\n".join(lines) + "\n"


#: parts rerun only with --all (minutes of 3-D solves)
LONG_PARTS = ("storage-3d", "storage-patches", "storage-cap", "storage-release-flow",
              "network-pieces", "body-paths")
#: generated paragraphs: name -> (file, the command whose run it reads or None, the function
#: making it from the scratch folder)
PARAGRAPHS = {"capillary": (README, "run cases/capillary.toml", capillary_paragraph),
              "loop-paper": (ROOT / "docs" / "loop.md", None, loop_paper_table),
              "loop-choices": (ROOT / "docs" / "loop.md", None, loop_choices_table),
              "loop-limits": (ROOT / "docs" / "loop.md", None, loop_limits_table),
              "storage-paper": (ROOT / "docs" / "storage.md", None, storage_paper_table),
              "storage-keys": (ROOT / "docs" / "storage.md", None, storage_keys_table),
              "storage-3d": (ROOT / "docs" / "storage.md", None, storage_3d_tables),
              "storage-patches": (ROOT / "docs" / "storage.md", None, storage_patches_table),
              "storage-cap": (ROOT / "docs" / "storage.md", None, storage_cap_tables),
              "storage-release-flow": (ROOT / "docs" / "storage.md", None,
                                       storage_release_flow_table),
              "mitigation-paper": (ROOT / "docs" / "mitigation.md", None, mitigation_table),
              "network-peer": (ROOT / "docs" / "networks.md", None, network_peer_table),
              "network-pieces": (ROOT / "docs" / "networks.md", None, network_pieces_table),
              "body-paths": (ROOT / "docs" / "loop.md", None, body_paths_tables)}
FILES = (README, ROOT / "docs" / "loop.md", ROOT / "docs" / "storage.md",
         ROOT / "docs" / "mitigation.md", ROOT / "docs" / "networks.md")


def generate(texts: dict, *, long: bool = False) -> tuple[dict, dict]:
    """Fresh runs of the console blocks of ``texts`` ({file: text}; long ones only with
    ``long``) and of their paragraphs: ({command: what it printed}, {name: its text})."""
    printed, paragraphs = {}, {}
    with scratch_folder() as tmp:
        scratch = Path(tmp)
        for text in texts.values():
            for m in BLOCK.finditer(text):
                command = m.group(1)
                if command not in printed and (long or not any(c in command for c in LONG)):
                    printed[command] = run(command, scratch)
        for name, (path, command, make) in PARAGRAPHS.items():
            if name in LONG_PARTS and not long:
                continue
            if path in texts and (command is None or f"{COMMAND}{command}" in printed):
                paragraphs[name] = make(scratch)
    return printed, paragraphs


def apply(text: str, printed: dict, paragraphs: dict) -> str:
    """``text`` with the console blocks of the commands in ``printed`` and the paragraphs
    in ``paragraphs`` it has replaced (applied to the file as it is when the runs end)."""
    text = BLOCK.sub(lambda m: f"```console\n{m.group(1)}\n{printed[m.group(1)]}```"
                     if m.group(1) in printed else m.group(0), text)
    for name, body in paragraphs.items():
        start, end = f"<!-- generated: {name} -->\n", f"<!-- end: {name} -->"
        if start in text:
            i, j = text.index(start) + len(start), text.index(end)
            text = text[:i] + body + text[j:]
    return text


def differences(old: str, new: str, name="README.md") -> list[str]:
    """Lines of ``old`` that differ from ``new`` once normalised (what a check reports)."""
    import difflib

    a, b = normalised(old).splitlines(), normalised(new).splitlines()
    return [line for line in difflib.unified_diff(a, b, str(name), "a fresh run", n=0,
                                                  lineterm="")]


def main(argv: list[str]) -> int:
    printed, paragraphs = generate({f: f.read_text() for f in FILES}, long="--all" in argv)
    diff = []
    for f in FILES:
        old = f.read_text()
        new = apply(old, printed, paragraphs)
        if "--check" in argv:
            diff += differences(old, new, f.relative_to(ROOT))
        else:
            f.write_text(new)
    if "--check" in argv:
        print("\n".join(diff) if diff else f"current ({len(printed)} examples, "
              f"{len(paragraphs)} generated parts)")
        return 1 if diff else 0
    print(f"{len(printed)} examples and {len(paragraphs)} parts regenerated")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
