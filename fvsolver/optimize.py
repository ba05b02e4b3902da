"""Placement optimisation: scipy.optimize over a case's robot placement, every evaluation a
cached, resumable study point solved on the study engine's Dask workers.

    variables    ``[optimize.variables]``: dotted key = [low, high]; ``robots.gaps`` bounds
                 each axial gap with their total fixed (the map from the optimiser's vector
                 to case keys is :mod:`fvsolver.placement`).
    objective    maximised [W]: ``min_power`` the worst robot's power, ``mean_power`` the
                 robots' mean, ``mix`` weight * worst + (1 - weight) * mean.  A candidate
                 that fails (no convergence, a placement that cannot be built) scores
                 -inf and is recorded with its error.
    method       ``scipy.optimize.differential_evolution`` (bounded, derivative-free,
                 global): population popsize x (number of variables) (at least 5), seeded
                 with the better of the two paper layouts when it lies inside the bounds
                 (so the optimum is never worse than it), ``generations`` generations,
                 ``updating="deferred"`` with ``workers`` = a map that solves a whole
                 generation at once on Dask; then, when ``polish`` > 0,
                 ``scipy.optimize.minimize(method="Nelder-Mead", bounds=...)`` from the
                 best candidate for at most ``polish`` evaluations (the objective is a
                 discretised field: finite-difference gradients would see the grid, not
                 the physics, so the polish is derivative-free too).
    evaluations  the base case with the variables set, its hash the resolved case's; each
                 is written to ``runs/<hash[:16]>/summary.json`` atomically as it finishes.
                 The optimiser is seeded, so a rerun asks for the same candidates in the
                 same order and reads the finished ones back (``force`` recomputes): a
                 killed optimisation resumes where it stopped, with the same result.
    sweep        a case with a ``[sweep]`` table runs one optimisation per sweep point (e.g.
                 per mean speed); each also evaluates the paper's two layouts (uniform and
                 quadratic, theta = 0, the base standoff) as references.

Output: ``optimum.json`` (per optimisation: the optimum's values, per-robot powers, the
references, the gain), ``history.csv`` (every evaluation in the order asked),
``convergence.png`` (best objective against evaluations) and ``optimum_powers.png``
(per-robot power of the optimum against the references).
"""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path

import numpy as np

from .case import Case
from .cluster import client, collect, local_workers
from .errors import CaseError, GeometryError
from .io.outdir import OutputFolder, case_hash
from .io.results import write_csv, write_json
from .pipeline import check_points, point_name, run_case
from .placement import GAPS, Space, gaps_from_weights  # noqa: F401  (part of this API)
from .study import Progress, single_process, stored_summary

log = logging.getLogger(__name__)



def objective(d: dict | None, opt) -> float:
    """The maximised objective [W] of a summary.json content (-inf for a failed point)."""
    p = np.array(_robot_powers(d))
    if not p.size:
        return -math.inf
    if opt.objective == "min_power":
        return float(p.min())
    if opt.objective == "mean_power":
        return float(p.mean())
    return float(opt.weight * p.min() + (1 - opt.weight) * p.mean())


def _evaluate(case: Case, digest: str) -> dict:
    """One evaluation on a worker: the whole run (geometry, flow, oxygen), summary.json."""
    d = run_case(case).to_dict()
    d["case_hash"] = digest
    return d


class Evaluator:
    """Candidates -> summaries: read back when finished before, else solved on Dask (a
    batch at once) and written as each finishes.  Keeps headline numbers only."""

    def __init__(self, folder: OutputFolder, dask_client, force: bool, progress: Progress,
                 parallel: bool):
        self.folder, self.client, self.force = folder, dask_client, force
        self.progress, self.parallel = progress, parallel
        self.cache: dict[str, dict | None] = {}  # hash -> summary (None: failed)
        self.errors: dict[str, str] = {}
        self.computed = self.reused = 0

    @staticmethod
    def file(digest: str) -> str:
        return f"runs/{digest[:16]}/summary.json"

    def _stored(self, digest: str) -> dict | None:
        return None if self.force else stored_summary(self.folder.path / self.file(digest), digest)

    def batch(self, cases: list[Case]) -> list[tuple[str, dict | None]]:
        """(hash, summary or None) per case, solving the new ones in parallel."""
        digests = [case_hash(c.to_dict()) for c in cases]
        futures = {}
        for c, h in zip(cases, digests):
            if h in self.cache or any(f == h for f in futures.values()):
                continue
            if (d := self._stored(h)) is not None:
                self.cache[h] = d
                self.reused += 1
                self.progress(h[:16], True)
                continue
            run = single_process(c, self.parallel)
            futures[self.client.submit(_evaluate, run, h, key=f"eval-{h[:16]}", pure=False)] = h
        def done(h, d):
            self.folder.write_file(self.file(h), lambda tmp, d=d: write_json(tmp, d))
            self.cache[h] = _headline(d)
            self.computed += 1
            self.progress(h[:16], True)

        def failed(h, err):  # the candidate's own error, or its worker was lost
            self.cache[h] = None
            self.errors[h] = f"{type(err).__name__}: {err}"
            log.warning("optimize: evaluation %s failed: %s", h[:16], err)
            self.progress(h[:16], False)

        collect(futures, done, failed)
        return [(h, self.cache[h]) for h in digests]


def _headline(d: dict) -> dict:
    """What the driver keeps of a summary: the case and the robots' numbers."""
    keep = {"case": d["case"], "case_hash": d["case_hash"], "flow": d.get("flow")}
    ox = d.get("oxygen")
    keep["oxygen"] = None if ox is None else {"robots": ox["robots"]}
    return keep


class _Run:
    """One optimisation (one sweep point): the objective the scipy methods call, and the
    evaluations in the order they asked for them."""

    def __init__(self, base: Case, space: Space, opt, ev: Evaluator):
        self.base, self.space, self.opt, self.ev = base, space, opt, ev
        self.asked: list[tuple[str, str, dict | None]] = []  # (phase, hash, summary)
        self.phase = "de"
        self.scores: dict[tuple, float] = {}

    def evaluate(self, xs) -> None:
        """Solve the candidates xs at once (those not solved yet) and remember their scores."""
        xs = [np.asarray(x, float) for x in xs]
        todo = [x for x in xs if tuple(x) not in self.scores]
        out = self.ev.batch([self.base.with_overrides(self.space.overrides(x)) for x in todo])
        for x, (h, d) in zip(todo, out):
            self.scores[tuple(x)] = -objective(d, self.opt)  # minimised
            self.asked.append((self.phase, h, d))

    def references(self, cases: list[Case]) -> list[dict | None]:
        """Solve the reference cases (history phase "reference"); their summaries."""
        out = self.ev.batch(cases)
        self.asked += [("reference", h, d) for h, d in out]
        return [d for _, d in out]

    def __call__(self, x) -> float:
        """The minimised objective -power [W] of one candidate."""
        x = np.asarray(x, float)
        if tuple(x) not in self.scores:
            self.evaluate([x])
        return self.scores[tuple(x)]

    def map(self, func, xs):
        """differential_evolution's ``workers``: one generation solved at once, then read."""
        xs = list(xs)
        self.evaluate(xs)
        return [func(x) for x in xs]


def run_optimize(case: Case, out_dir: str | Path, *, jobs: int | None = None,
                 scheduler: str | None = None, force: bool = False,
                 max_memory: int | None = None, quiet: bool = False) -> dict:
    """Optimise ``case``'s placement (module docstring) into ``out_dir``; returns the content
    of optimum.json.  Bad input is refused before anything is solved or written."""
    from scipy.optimize import differential_evolution, minimize

    if case.optimize is None or not case.optimize.variables:
        raise CaseError("optimize.variables", "the case has no [optimize.variables] table")
    if jobs is not None and jobs < 1:
        raise CaseError("--jobs", f"must be >= 1 (got {jobs})")
    t0 = time.perf_counter()
    opt = case.optimize
    folder = OutputFolder(out_dir, force=force)
    starts = case.sweep_points() or [{}]
    bases = [case.with_overrides(v) for v in starts]
    spaces = [Space.of(opt, b) for b in bases]
    refs = {lay: {"robots.layout": lay, "robots.theta_deg": 0.0}
            for lay in ("uniform", "quadratic")}
    largest = check_points([*bases, *(b.with_overrides(r) for b in bases
                                      for r in refs.values())], max_memory)
    for b, s in zip(bases, spaces):  # the bounds' corners must make placements too
        for corner in ([lo for lo, _ in s.de_bounds], [hi for _, hi in s.de_bounds]):
            try:
                check_points([b.with_overrides(s.overrides(corner))], max_memory)
            except (CaseError, GeometryError) as err:
                raise CaseError("optimize.variables", f"the bounds allow a placement that "
                                f"cannot be built ({err})") from None
    dim = len(spaces[0].de_bounds)
    popsize = max(5, opt.popsize * dim)  # scipy's population size
    # a generation's evaluations run at once
    jobs = local_workers(jobs, popsize, 0 if scheduler else largest, max_memory)
    per_run = popsize * (opt.generations + 1) + opt.polish + len(refs)
    progress = Progress(per_run * len(bases), 0, quiet, unit="evaluation")
    parallel = bool(scheduler) or jobs > 1
    results, history = [], []
    with client(jobs, scheduler) as dask_client:
        folder.claim()
        ev = Evaluator(folder, dask_client, force, progress, parallel)
        for values, base, space in zip(starts, bases, spaces):
            label = point_name(values) if values else case.name
            log.info("optimize %s: %d variables, population %d, %d generations, polish %d",
                     label, dim, popsize, opt.generations, opt.polish)
            run = _Run(base, space, opt, ev)
            ref_cases = [base.with_overrides(r) for r in refs.values()]
            ref = dict(zip(refs, run.references(ref_cases)))
            # the best paper layout inside the bounds is a member of the first population
            # (DE keeps a member until a better one replaces it)
            seeds = sorted(((objective(d, opt), i) for i, d in enumerate(ref.values())
                            if space.point(ref_cases[i]) is not None), reverse=True)
            x0 = space.point(ref_cases[seeds[0][1]]) if seeds and \
                math.isfinite(seeds[0][0]) else None
            de = differential_evolution(run, space.de_bounds, popsize=opt.popsize,
                                        maxiter=opt.generations, rng=opt.seed, polish=False,
                                        updating="deferred", workers=run.map, tol=0.0, x0=x0)
            best_x, best_f = de.x, de.fun
            if opt.polish and math.isfinite(best_f):
                run.phase = "polish"
                ev.parallel = bool(scheduler)  # one candidate at a time: helpers may run
                nm = minimize(run, best_x, method="Nelder-Mead", bounds=space.de_bounds,
                              options={"maxfev": opt.polish, "xatol": 1e-6, "fatol": 0.0})
                ev.parallel = parallel
                if nm.fun < best_f:
                    best_x, best_f = nm.x, nm.fun
            results.append(_result(label, values, run, best_x, ref))
            history += [_history_row(label, i, phase, h, d, ev, opt)
                        for i, (phase, h, d) in enumerate(run.asked)]
    progress.close()
    summary = {"objective": opt.objective, "runs": results,
               "evaluations": len(history), "computed": ev.computed, "reused": ev.reused,
               "failed": len(ev.errors), "seconds": time.perf_counter() - t0}
    files = [f for f in sorted({Evaluator.file(r["hash"]) for r in history})
             if (folder.path / f).exists()]
    written = folder.publish({"optimize": case.to_dict()},
                             lambda staging: _files(staging, summary, history), keep=files)
    summary["written"] = [str(p) for p in written]
    return summary


def _robot_powers(d: dict | None) -> list[float]:
    """Per-robot power [W] of a summary.json content (none for a failed point)."""
    return [] if d is None or not d.get("oxygen") else [r["power"] for r in d["oxygen"]["robots"]]


def _result(label: str, values: dict, run: _Run, x, ref: dict) -> dict:
    """optimum.json's entry for one optimisation."""
    over = run.space.overrides(x)
    h = case_hash(run.base.with_overrides(over).to_dict())
    d = run.ev.cache[h]
    best = objective(d, run.opt)
    refs = {lay: {"objective": objective(r, run.opt), "power": _robot_powers(r)}
            for lay, r in ref.items()}
    best_ref = max(r["objective"] for r in refs.values())
    gain = best / best_ref - 1 if math.isfinite(best) and best_ref > 0 else None
    for r in refs.values():
        r["objective"] = r["objective"] if math.isfinite(r["objective"]) else None
    return {"label": label, "point": values, "optimum": over, "hash": h,
            "folder": str(Path(Evaluator.file(h)).parent),
            "objective": best if math.isfinite(best) else None, "power": _robot_powers(d),
            "references": refs, "gain_over_best_reference": gain,
            "evaluations": len(run.asked)}


def _history_row(label, i, phase, h, d, ev, opt) -> dict:
    """One row of history.csv."""
    row = {"run": label, "evaluation": i, "phase": phase, "hash": h}
    if d is not None:
        r = d["case"]["robots"]
        row.update(theta_deg=r["theta_deg"], standoff=r["standoff"])
        gaps = r["gaps"] if r["layout"] == "gaps" else []
        row.update({f"gap_{k}": g for k, g in enumerate(gaps)})
        row["objective"] = objective(d, opt) if d.get("oxygen") else None
        row.update({f"power_{k}": p for k, p in enumerate(_robot_powers(d))})
    else:
        row["error"] = ev.errors.get(h, "failed")
    return row


def _files(out: Path, summary: dict, history: list[dict]) -> list[Path]:
    written = [write_json(out / "optimum.json", summary), write_csv(out / "history.csv", history)]
    from .io.study_plots import optimize_convergence_figure, optimum_powers_figure

    written.append(optimize_convergence_figure(history, out / "convergence.png"))
    written.append(optimum_powers_figure(summary["runs"], out / "optimum_powers.png"))
    return written
