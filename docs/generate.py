"""The README's worked examples, generated from real runs (so they cannot go stale).

    python docs/generate.py            rerun the quick examples, rewrite README.md
    python docs/generate.py --all      also the study and the optimiser (~20 min)
    python docs/generate.py --check    rerun the quick examples, report what differs

A console block of README.md is a fenced ``console`` block whose first line is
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
# what differs between runs: durations, the machine's memory limit, a study's progress
_VARIABLE = [(re.compile(r"\b\d+(\.\d+)? s\b"), "<t> s"),
             (re.compile(r"\(limit [0-9.]+ GB\)"), "(limit <m> GB)")]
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


#: generated paragraphs: name -> (the command whose run it reads, the function making it)
PARAGRAPHS = {"capillary": ("run cases/capillary.toml", capillary_paragraph)}


def generate(text: str, *, long: bool = False) -> tuple[dict, dict]:
    """Fresh runs of the console blocks of ``text`` (long ones only with ``long``) and of
    its paragraphs: ({command: what it printed}, {paragraph name: its text})."""
    printed, paragraphs = {}, {}
    with scratch_folder() as tmp:
        scratch = Path(tmp)
        for m in BLOCK.finditer(text):
            command = m.group(1)
            if long or not any(c in command for c in LONG):
                printed[command] = run(command, scratch)
        for name, (command, make) in PARAGRAPHS.items():
            if f"{COMMAND}{command}" in printed:
                paragraphs[name] = make(scratch)
    return printed, paragraphs


def apply(text: str, printed: dict, paragraphs: dict) -> str:
    """``text`` with the console blocks of the commands in ``printed`` and the paragraphs
    in ``paragraphs`` replaced (applied to the file as it is when the runs end)."""
    text = BLOCK.sub(lambda m: f"```console\n{m.group(1)}\n{printed[m.group(1)]}```"
                     if m.group(1) in printed else m.group(0), text)
    for name, body in paragraphs.items():
        start, end = f"<!-- generated: {name} -->\n", f"<!-- end: {name} -->"
        i, j = text.index(start) + len(start), text.index(end)
        text = text[:i] + body + text[j:]
    return text


def differences(old: str, new: str) -> list[str]:
    """Lines of ``old`` that differ from ``new`` once normalised (what a check reports)."""
    import difflib

    a, b = normalised(old).splitlines(), normalised(new).splitlines()
    return [line for line in difflib.unified_diff(a, b, "README.md", "a fresh run", n=0,
                                                  lineterm="")]


def main(argv: list[str]) -> int:
    printed, paragraphs = generate(README.read_text(), long="--all" in argv)
    old = README.read_text()
    new = apply(old, printed, paragraphs)
    if "--check" in argv:
        diff = differences(old, new)
        print("\n".join(diff) if diff else f"README.md is current ({len(printed)} examples)")
        return 1 if diff else 0
    README.write_text(new)
    print(f"README.md: {len(printed)} examples regenerated")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
