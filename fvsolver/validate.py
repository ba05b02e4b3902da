"""``fvsolver validate``: the verification cases, measured against what they must give."""

from __future__ import annotations

import logging
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from . import gallery

log = logging.getLogger(__name__)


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
                        gallery.mirror_asymmetry(f, g, at10["mean_speed"]), "< 1e-8", None,
                        gallery.mirror_asymmetry(f, g, at10["mean_speed"]) < 1e-8))
    dxs = (0.25e-6,) if quick else (0.25e-6, 0.2e-6, 0.5e-6 / 3)
    for theta in (0.0, 180.0):
        ratios = []
        for dx in dxs:
            r = gallery.robot_resistance(dx, theta)
            ratios.append(r["ratio"])
            if dx == dxs[0]:
                checks.append(Check(f"C1 theta={theta:g}: max|div u| / (U/dx)", r["divergence"],
                                    "< 1e-8", None, r["divergence"] < 1e-8))
                checks.append(Check(f"C1 theta={theta:g}: max|u| on solid faces",
                                    r["solid_velocity"], "0", None, r["solid_velocity"] == 0.0))
        note = ", ".join(f"dx={dx * 1e6:.3g}um: {q:.4f}" for dx, q in zip(dxs, ratios))
        converging = len(ratios) < 3 or abs(ratios[2] - ratios[1]) <= abs(ratios[1] - ratios[0])
        checks.append(Check(f"C1 theta={theta:g}: dp / dp_empty", ratios[-1],
                            "~1.2 (paper); converging under refinement", None,
                            converging, note))
    y = gallery.y_vein_flow(0.2e-3 if quick else 0.1e-3)
    checks.append(Check("Y-vein total flow balance |Qin-Qout|/Q", y["balance"], "< 1e-8", None,
                        y["balance"] < 1e-8,
                        "split " + ", ".join(f"{k} {v:.4f}" for k, v in y["split"].items())))
    checks.append(Check("Y-vein max|div u| / (U/dx)", y["divergence"], "< 1e-8", None,
                        y["divergence"] < 1e-8))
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
    from .io.results import write_json

    t0 = time.perf_counter()
    logging.getLogger("fvsolver.flow").setLevel(logging.WARNING)  # one table, not 20 solve logs
    checks = flow_checks(quick)
    print(format_table(checks))
    failed = [c for c in checks if c.passed is False]
    print(f"\n{len(checks) - len(failed)}/{len(checks)} checks passed in "
          f"{time.perf_counter() - t0:.0f} s")
    out_dir = Path(out) if out else Path("output") / "validate"
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json(out_dir / "summary.json", {"quick": quick, "checks": [c.row() for c in checks],
                                          "passed": not failed})
    log.info("wrote %s", out_dir / "summary.json")
    sys.stdout.flush()
    return 1 if failed else 0
