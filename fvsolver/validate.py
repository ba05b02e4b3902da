"""``fvsolver validate``: the verification cases, measured against what they must give."""

from __future__ import annotations

import logging
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import gallery

log = logging.getLogger(__name__)

#: the invariants (div u, mirror symmetry, flow and O2 balances, the red-cell model's limit)
#: hold to this, relative: far above the solver tolerances (Stokes 1e-9, oxygen 1e-10), far
#: below any error of the discretisation
INVARIANT_TOL = 1e-8
LESS = f"< {INVARIANT_TOL:g}"


@dataclass(frozen=True)
class Check:
    name: str
    measured: float
    expected: str  # what is required, as text ("< 1e-8", "~1.2 (paper)", ...)
    error: float | None
    passed: bool | None  # None: reported, not judged
    note: str = ""

    def row(self) -> dict:
        return {"name": self.name, "measured": self.measured, "expected": self.expected,
                "error": self.error, "pass": self.passed, "note": self.note}


CONVERGING = ("~1.2 (paper: within 10 %); converging under refinement (3 grids: the "
              "changes shrink; 2: they change by <= 2 %)")


def converging(ratios: list[float]) -> bool:
    """The C1 resistance ratios on grids refined in turn: near the paper's ~1.2 (within
    10 %), and converging: on three grids the second change no larger than the first, on two
    a change of at most 2 % (the measured change from 0.25 to 0.2 um is ~0.5 %)."""
    near = all(abs(r / 1.2 - 1) <= 0.1 for r in ratios)
    d = [abs(b - a) for a, b in zip(ratios[:-1], ratios[1:])]
    if len(d) >= 2:
        return near and d[1] <= d[0]
    return near and len(d) == 1 and d[0] <= 0.02 * abs(ratios[0])


def flow_checks(quick: bool) -> list[Check]:
    checks = []
    radii = (5, 8, 10) if quick else (5, 8, 10, 16, 20)
    conv = gallery.poiseuille_convergence(radii)
    at10 = next(r for r in conv["rows"] if r["R/dx"] == 10)
    checks.append(Check("poiseuille resistance, R/dx=10", at10["resistance"],
                        f"{at10['exact']:.6g} (8 mu L / pi R^4) within 1 %", at10["error"],
                        abs(at10["error"]) < 0.01))
    checks.append(Check(f"poiseuille order, R/dx={list(radii)}", conv["order"], ">= 1.5",
                        None, conv["order"] >= 1.5,
                        "errors " + ", ".join(f"{r['error']:.2e}" for r in conv["rows"])))
    f, g = at10["flow"], at10["geometry"]
    checks.append(Check("empty tube mirror symmetry max|du|/U",
                        gallery.mirror_asymmetry(f, g, at10["mean_speed"]), LESS, None,
                        gallery.mirror_asymmetry(f, g, at10["mean_speed"]) < INVARIANT_TOL))
    dxs = (0.25e-6, 0.2e-6) if quick else (0.25e-6, 0.2e-6, 0.5e-6 / 3)
    for theta in (0.0, 180.0):
        ratios = []
        for dx in dxs:
            r = gallery.robot_resistance(dx, theta)
            ratios.append(r["ratio"])
            if dx == dxs[0]:
                checks.append(Check(f"C1 theta={theta:g}: max|div u| / (U/dx)", r["divergence"],
                                    LESS, None, r["divergence"] < INVARIANT_TOL))
                checks.append(Check(f"C1 theta={theta:g}: max|u| on solid faces",
                                    r["solid_velocity"], "0", None, r["solid_velocity"] == 0.0))
        note = ", ".join(f"dx={dx * 1e6:.3g}um: {q:.4f}" for dx, q in zip(dxs, ratios))
        checks.append(Check(f"C1 theta={theta:g}: dp / dp_empty", ratios[-1],
                            CONVERGING, None, converging(ratios), note))
    y = gallery.y_vein_flow(0.2e-3 if quick else 0.1e-3)
    checks.append(Check("Y-vein total flow balance |Qin-Qout|/Q", y["balance"], LESS, None,
                        y["balance"] < INVARIANT_TOL,
                        "split " + ", ".join(f"{k} {v:.4f}" for k, v in y["split"].items())))
    checks.append(Check("Y-vein max|div u| / (U/dx)", y["divergence"], LESS, None,
                        y["divergence"] < INVARIANT_TOL))
    return checks


def oxygen_checks(quick: bool) -> list[Check]:
    checks = []
    balances = []
    radii = (4, 5) if quick else (4, 5, 6, 8)
    rows = [gallery.sphere_in_box(r) for r in radii]
    balances += [("sphere in box", r["balance"]) for r in rows]
    at5 = next(r for r in rows if r["a/dx"] == 5)
    checks.append(Check("sphere in box uptake, a/dx=5, cube 8a", at5["uptake"],
                        f"{at5['exact']:.6g} = 4 pi D a / (1 - 1.7476 a/L) within 2 %",
                        at5["error"], abs(at5["error"]) < 0.02))
    order = gallery.observed_order([r["dx"] for r in rows], [r["error"] for r in rows])
    checks.append(Check(f"sphere in box order, a/dx={list(radii)}", order, ">= 1.5", None,
                        order >= 1.5, "errors " + ", ".join(f"{r['error']:.2e}" for r in rows)))
    dxs = (0.25e-6, 0.5e-6 / 3) if quick else (0.25e-6, 0.2e-6, 0.5e-6 / 3, 0.125e-6, 0.1e-6)
    pair = [gallery.two_spheres(dx) for dx in dxs]
    balances += [("two spheres", r["balance"]) for r in pair]
    checks.append(Check("two spheres (cell at 1, robot at 0): robot uptake, a/dx=4",
                        pair[0]["uptake"], f"{pair[0]['exact']:.6g} = 4 pi D C_22 "
                        "(bispherical series) within 1 %", pair[0]["error"],
                        abs(pair[0]["error"]) < 0.01,
                        f"cell release error {pair[0]['release_error']:+.2e}"))
    order = gallery.observed_order([r["dx"] for r in pair], [r["error"] for r in pair])
    checks.append(Check(f"two spheres order, a/dx={[round(r['a/dx'], 2) for r in pair]}",
                        order, ">= 1.8", None, order >= 1.8,
                        "errors " + ", ".join(f"{r['error']:.2e}" for r in pair)))
    n_cells = (25, 50, 100) if quick else (25, 50, 100, 200)
    expect = {"upwind": 0.9, "exponential": 1.8, "tvd_vanleer": 1.3, "tvd_vanalbada": 1.3}
    for scheme, lo in expect.items():
        rs = [gallery.convection_diffusion_1d(n, scheme) for n in n_cells]
        balances += [(f"1-D {scheme}", r["balance"]) for r in rs]
        o = gallery.observed_order([r["h"] for r in rs], [r["error"] for r in rs])
        checks.append(Check(f"1-D conv-diff Pe=50 {scheme}: order", o, f">= {lo}", None,
                            o >= lo, "max errors " + ", ".join(f"{r['error']:.2e}" for r in rs)))
    lin = gallery.capillary_oxygen(0.25e-6, scheme="upwind")
    rc = gallery.capillary_oxygen(0.25e-6, scheme="upwind", red_cells=True, c_max=0.0,
                                  hematocrit=0.34, inlet=7e22)
    # with C_max = 0, F(c) = (1 - h) c: the same problem as plasma scaled by (1 - h) c_in
    scaled = rc["uptake"] / ((1 - 0.34) * 7e22)
    d = float(np.max(np.abs(scaled / lin["uptake"] - 1)))
    checks.append(Check("red cells, C_max=0 vs linear (C1 uptakes)", d, LESS + " relative",
                        None, d < INVARIANT_TOL))
    balances += [("C1 linear", lin["balance"]), ("C1 red cells C_max=0", rc["balance"])]
    one = [[3e-6, 0.0, 17e-6]]
    moving = gallery.capillary_oxygen(0.25e-6, centers=one)
    still = gallery.capillary_oxygen(0.25e-6, centers=one, flow_model="none")
    checks.append(Check("one robot: uptake in flow / in still fluid",
                        float(moving["uptake"][0] / still["uptake"][0]), "> 1", None,
                        bool(moving["uptake"][0] > still["uptake"][0])))
    balances += [("one robot, flow", moving["balance"]), ("one robot, still", still["balance"])]
    group = gallery.capillary_oxygen(0.25e-6)
    worst = -np.inf
    members = (0, 4) if quick else range(5)
    for k in members:
        alone = gallery.capillary_oxygen(0.25e-6, centers=[list(group["geometry"].robots[k]
                                                                .center)])
        worst = max(worst, float(group["uptake"][k] / alone["uptake"][0]))
        balances.append((f"robot {k} alone", alone["balance"]))
    checks.append(Check(f"C1: max over robots {list(members)} of group / alone", worst,
                        "<= 1", None, worst <= 1.0))
    bounds = min(group["c_min"], 1 - group["c_max"])
    checks.append(Check("C1: c within [0, c_in] (min of c_min, 1 - c_max)", bounds, ">= 0",
                        None, bounds >= 0))
    if not quick:
        study = gallery.capillary_grid_study()
        grids = ", ".join(f"{dx * 1e6:.3g}" for dx in study["spacings"])
        for U in study["error"]:
            err = float(np.max(np.abs(study["error"][U])))
            checks.append(Check(
                f"C1 U={U * 1e3:g}mm/s: per-robot uptake error at dx 0.25 um (fit u0 + C h^2, "
                f"dx {grids} um)", err, "< 1 %", None, err < 0.01,
                "robots: " + ", ".join(f"{100 * e:+.2f}%" for e in study["error"][U])
                + "; fit scatter up to " + f"{100 * float(np.max(study['residual'][U])):.2f}%"
                + "; 3-grid orders " + ", ".join(f"{p:.2f}" for p in study["order"][U])))
        wall = gallery.robot_at_wall_order()
        p, err = wall["order"], wall["error"]
        checks.append(Check(
            "C1 robot at the wall, still: observed order (nested dx 0.25/0.125/0.0625 um)",
            p, ">= 1.8", None, bool(p >= 1.8 and abs(err) < 0.01),
            f"error at dx 0.25 um {100 * err:+.3f}% (Richardson limit; < 1 % required); "
            "uptakes " + ", ".join(f"{u:.6f}" for u in wall["uptake"])))
    worst_bal = max(balances, key=lambda t: abs(t[1]))
    checks.append(Check("O2 balance, worst of all oxygen cases", abs(worst_bal[1]), LESS,
                        None, abs(worst_bal[1]) < INVARIANT_TOL, f"worst: {worst_bal[0]}"))
    return checks


def format_table(checks: list[Check]) -> str:
    lines = [f"{'check':44s} {'measured':>12s} {'error':>10s}  {'pass':4s}  expected"]
    for c in checks:
        err = "" if c.error is None else f"{c.error:.2e}"
        ok = {True: "ok", False: "FAIL", None: "-"}[c.passed]
        lines.append(f"{c.name:44s} {c.measured:12.5g} {err:>10s}  {ok:4s}  {c.expected}")
        if c.note:
            lines.append(f"{'':44s}   {c.note}")
    return "\n".join(lines)


def main(*, quick: bool = False, out: str | None = None, progress=None) -> int:
    """Run the checks, print their table, and write summary.json into ``out`` (an output
    folder fvsolver owns, checked before any check runs)."""
    from .io.outdir import OutputFolder
    from .io.results import write_json

    out_dir = Path(out) if out else Path("output") / "validate"
    folder = OutputFolder(out_dir)  # refused before the checks run
    t0 = time.perf_counter()
    for name in ("fvsolver.flow", "fvsolver.oxygen"):  # one table, not 50 solve logs
        logging.getLogger(name).setLevel(logging.WARNING)
    checks = flow_checks(quick) + oxygen_checks(quick)
    print(format_table(checks))
    failed = [c for c in checks if c.passed is False]
    print(f"\n{len(checks) - len(failed)}/{len(checks)} checks passed in "
          f"{time.perf_counter() - t0:.0f} s")
    result = {"quick": quick, "checks": [c.row() for c in checks], "passed": not failed}
    folder.publish({"command": "validate", "quick": quick},
                   lambda staging: [write_json(staging / "summary.json", result)])
    log.info("wrote %s", out_dir / "summary.json")
    sys.stdout.flush()
    return 1 if failed else 0
