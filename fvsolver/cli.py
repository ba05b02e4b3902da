"""Command line (``fvsolver run | optimize | loop | design | network | validate | bench``),
a thin layer over the Python API.

Exit codes: 0 success, 2 invalid input (one line naming the key, nothing written),
3 a solver did not converge (nothing written as if valid), 130 interrupted (Ctrl-C),
143 terminated (SIGTERM), 1 anything else (one line, never a traceback).
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
from pathlib import Path

from . import __version__  # noqa: F401  (argparse --version)
from .cli_report import (
    LineHandler,
    LogFormatter,
    Progress,
    placement,
    print_design,
    print_loop,
    print_summary,
    say_written,
    where_raised,
)
from .errors import CaseError, ConvergenceError, GeometryError
from .resources import mpi_launch

log = logging.getLogger("fvsolver")


class _ArgumentParser(argparse.ArgumentParser):
    def error(self, message):  # usage errors are invalid input too: exit 2, one line
        sys.stderr.write(f"fvsolver: error: {message}\n")
        sys.exit(2)


def _parser() -> argparse.ArgumentParser:
    p = _ArgumentParser(prog="fvsolver", description="fvsolver: Stokes flow and oxygen transport "
                        "in blood vessels carrying microscopic robots")
    p.add_argument("--version", action="version", version=f"fvsolver {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_ArgumentParser)
    run = sub.add_parser("run", help="solve a case (or every point of its sweep)")
    run.add_argument("--compare", metavar="DIR",
                     help="capillary studies: draw the study in DIR beside this one "
                          "(power_vs_<name>_<layout>.png)")
    opt = sub.add_parser("optimize", help="optimise a case's robot placement ([optimize])")
    loop = sub.add_parser("loop", help="the 1-D circulation loop (robot power over a loop)")
    design = sub.add_parser("design", help="oxygen storage and transport robots (the "
                            "paper's storage estimates)")
    network = sub.add_parser("network", help="a microvascular network: flow, hematocrit, "
                             "oxygen and robot power (docs/networks.md)")
    network.add_argument("--extract", metavar="SEGMENTS", help="one segment or the three of "
                         "a bifurcation (names, comma-separated): solve it in 3-D beside the "
                         "1-D model (piece.toml, piece/, piece_check.csv)")
    for sp in (run, opt, loop, design, network):
        sp.add_argument("case", help="case file (TOML)")
        sp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a dotted key with a TOML literal (repeatable)")
        sp.add_argument("--out", help="output folder (default output/<case name>)")
        sp.add_argument("--force", action="store_true",
                        help="write into an output folder fvsolver did not create; recompute "
                             "a study's finished points")
    for sp in (run, opt, loop):
        sp.add_argument("--jobs", type=int, metavar="N",
                        help="studies: local worker processes (default: the cores)")
        sp.add_argument("--scheduler", metavar="ADDRESS",
                        help="studies: run on the Dask cluster at ADDRESS (tcp://host:8786)")
    for sp in (run, opt):
        sp.add_argument("--max-memory", metavar="SIZE",
                        help="refuse runs estimated to need more (e.g. 8G; default 80%% of "
                             "this machine's memory)")
        # how the run executes, not what it computes: outside the case hash
        sp.add_argument("--backend", metavar="NAME",
                        help="the solver backend (sets solver.backend: scipy, petsc, ...)")
        sp.add_argument("--workers", type=int, metavar="N",
                        help="processes of the Stokes solve (sets flow.workers; 1 or 2)")
    for name, helptext in (("validate", "verification cases: measured vs expected"),
                           ("bench", "time the standard workloads")):
        sp = sub.add_parser(name, help=helptext)
        sp.add_argument("--quick", action="store_true", help="coarse grids only (seconds)")
        sp.add_argument("--out", help=f"output folder (default output/{name})")
    sub.choices["bench"].add_argument("--only", action="append", default=[], metavar="NAME",
                                      help="run only this workload (repeatable)")
    sub.choices["bench"].add_argument("--repeat", type=int, default=1, metavar="N",
                                      help="run each workload N times, report the median")
    for sp in sub.choices.values():
        sp.add_argument("--quiet", action="store_true", help="no progress or log on stderr")
    return p


def _load(args):
    """(case, output folder, memory limit or None) from the options ``run`` and ``optimize``
    share."""
    from .case import load_case, parse_override
    from .resources import parse_size

    overrides = dict(parse_override(s) for s in args.set)
    if getattr(args, "backend", None) is not None:
        overrides["solver.backend"] = args.backend
    if getattr(args, "workers", None) is not None:
        overrides["flow.workers"] = args.workers
    limit = parse_size("--max-memory", args.max_memory) if args.max_memory else None
    try:
        case = load_case(args.case, overrides)
    except CaseError as err:  # a bad --backend / --workers is named as the option typed
        option = {"solver.backend": "backend", "flow.workers": "workers"}.get(err.key)
        if option and getattr(args, option, None) is not None:
            raise CaseError(f"--{option}", f"(sets {err.key}) {err.problem}") from None
        raise
    return case, Path(args.out) if args.out else Path("output") / case.name, limit


def _one_process_unless_petsc(command: str, case=None) -> None:
    """Under mpiexec with more than one rank only ``run`` of one case on the PETSc backend
    uses the ranks; anything else would run once per rank into the same output folder (a
    study: one Dask cluster per rank), so it is refused, naming what to change."""
    n = mpi_launch().size  # this process's own launch (not a batch allocation)
    if n <= 1:
        return
    if command != "run":
        raise CaseError(command, f"runs in one process, not under mpiexec ({n} ranks): only "
                        "`fvsolver run` of one case with solver.backend = 'petsc' uses MPI")
    if case.sweep:
        raise CaseError("sweep", f"a study runs its points on Dask, not under mpiexec ({n} "
                        "ranks): start it without mpiexec (points on the PETSc backend then "
                        "run on one rank each)")
    if case.solver.backend != "petsc":
        raise CaseError("solver.backend", f"{case.solver.backend!r} under mpiexec ({n} "
                        "ranks) would solve and write the case once per rank: set "
                        "solver.backend = 'petsc'")


def _writing(out: Path, force: bool):
    """The output folder's lock for a command's work (:meth:`OutputFolder.locked`): held by
    the process that writes (rank 0 under mpiexec), before any work is done."""
    import contextlib

    from .io.outdir import OutputFolder

    if mpi_launch().rank != 0:
        return contextlib.nullcontext()
    return OutputFolder(out, force=force).locked()


def _run(args, progress) -> int:
    case, out, limit = _load(args)
    _one_process_unless_petsc("run", case)
    if args.compare and not case.sweep:
        raise CaseError("--compare", "is for studies (a case with a [sweep] table)")
    _study_options_need_a_sweep(args, case)
    with _writing(out, args.force):
        return _run_locked(args, progress, case, out, limit)


def _study_options_need_a_sweep(args, case) -> None:
    """--jobs and --scheduler say where a study's points run: refused for one case (they
    would be ignored); a scheduler address that is none is refused before any work."""
    if case.sweep:
        if args.scheduler is not None:
            from .cluster import check_address

            check_address(args.scheduler)
        return
    for key, value in (("--jobs", args.jobs), ("--scheduler", args.scheduler)):
        if value is not None:
            raise CaseError(key, "is for studies (a case with a [sweep] table); this case "
                            "is one run")


def _run_locked(args, progress, case, out, limit) -> int:
    from .io.outdir import OutputFolder
    from .pipeline import run_case

    if case.sweep:
        from .study import run_study

        args.study = True
        r = run_study(case, out, jobs=args.jobs, scheduler=args.scheduler, force=args.force,
                      max_memory=limit, quiet=args.quiet, compare=args.compare)
        written, code = r.written, 3 if r.failed else 0
        if not args.quiet:
            print(f"{case.name}: {r.points} points ({r.computed} solved, {r.reused} finished "
                  f"before, {r.failed} failed), {r.stokes_solves} Stokes solves, "
                  f"{r.seconds:.1f} s")
        if r.failed:
            sys.stderr.write(f"fvsolver: {r.failed} of {r.points} points failed (their "
                             f"errors are in {out / 'sweep.csv'})\n")
    else:
        OutputFolder(out, force=args.force)  # a folder we may not write: refused before solving
        summary = run_case(case, progress=progress, max_memory=limit)
        progress.done()
        written, code = summary.write(out, force=args.force), 0
        if mpi_launch().rank != 0:  # the PETSc backend's other ranks: rank 0 writes and prints
            return 0
        if not args.quiet:
            print_summary(case.name, summary)
    say_written(written, out)
    return code


def _optimize(args) -> int:
    from .optimize import run_optimize

    args.study = True
    case, out, limit = _load(args)
    with _writing(out, args.force):
        r = run_optimize(case, out, jobs=args.jobs, scheduler=args.scheduler,
                         force=args.force, max_memory=limit, quiet=args.quiet)
    if not args.quiet:
        print(f"{case.name}: {r['evaluations']} evaluations ({r['computed']} solved, "
              f"{r['reused']} finished before, {r['failed']} failed), {r['seconds']:.1f} s")
        for run in r["runs"]:
            if run["objective"] is None:
                continue
            best = max((v["objective"] or 0.0) for v in run["references"].values())
            print(f"  {run['label']}: {case.optimize.objective} {run['objective'] * 1e12:.3f} "
                  f"pW ({100 * run['gain_over_best_reference']:+.1f} % over the best paper "
                  f"layout, {best * 1e12:.3f} pW) at {placement(run['optimum'])}")
    say_written(r["written"], out)
    missing = [run["label"] for run in r["runs"] if run["objective"] is None]
    if missing:
        sys.stderr.write(f"fvsolver: no valid optimum for {', '.join(missing)} (every "
                         f"evaluation failed; errors in {out / 'history.csv'})\n")
        return 3
    return 0


def _loop(args) -> int:
    from .case import parse_override
    from .loop import load_loop_case

    case = load_loop_case(args.case, dict(parse_override(s) for s in args.set))
    out = Path(args.out) if args.out else Path("output") / case.name
    _study_options_need_a_sweep(args, case)
    with _writing(out, args.force):
        return _loop_locked(args, case, out)


def _loop_locked(args, case, out) -> int:
    from .io.outdir import OutputFolder
    from .loop import run_loop

    if case.sweep:
        from .loop.study import run_loop_study

        args.study = True
        r = run_loop_study(case, out, jobs=args.jobs, scheduler=args.scheduler,
                           force=args.force, quiet=args.quiet)
        if not args.quiet:
            print(f"{case.name}: {r['points']} points ({r['computed']} solved, {r['reused']} "
                  f"finished before, {r['failed']} failed), {r['seconds']:.1f} s")
        say_written(r["written"], out)
        if r["failed"]:
            sys.stderr.write(f"fvsolver: {r['failed']} of {r['points']} points failed (their "
                             f"errors are in {out / 'sweep.csv'})\n")
        return 3 if r["failed"] else 0
    OutputFolder(out, force=args.force)  # refused before solving
    result = run_loop(case)
    written = result.write(out, force=args.force)
    if not args.quiet:
        print_loop(case, result)
    say_written(written, out)
    return 0


def _one_result(args) -> int:
    """A command that computes one result from its case and writes it (design, network)."""
    from .case import parse_override

    if args.command == "design":
        from .design import load_design_case as load
        from .design import run_design as run
        show = print_design
    else:
        from .network import load_network_case as load
        from .network import print_network as show
        from .network import run_network as run
    case = load(args.case, dict(parse_override(s) for s in args.set))
    out = Path(args.out) if args.out else Path("output") / case.name
    if getattr(args, "extract", None):
        from .network.extract import check_extract, check_piece, print_check

        check_extract(case, args.extract)  # names a piece of the network (before solving)
    with _writing(out, args.force):  # claimed and checked before computing
        result = run(case)
        if getattr(args, "extract", None):
            result = check_piece(result, args.extract, out, force=args.force)
            show = print_check
        written = result.write(out, force=args.force)
        if not args.quiet:
            show(result)
        say_written(written, out)
    return 0


def _kept(args) -> str:
    if getattr(args, "study", False):
        return "finished points are kept: rerun the command to go on"
    return "no results written"


class _Terminated(Exception):
    """SIGTERM, raised in the main thread so that every solver and helper is unwound."""


def _on_sigterm(signum, frame):
    raise _Terminated()


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if mpi_launch().rank != 0:  # under mpiexec only rank 0 reports
        args.quiet = True
    progress = Progress(not args.quiet)
    handler = LineHandler(progress)
    handler.setFormatter(LogFormatter())
    logging.basicConfig(level=logging.WARNING if args.quiet else logging.INFO,
                        handlers=[handler], force=True)
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _on_sigterm) if main_thread else None
    try:
        if args.command != "run":
            _one_process_unless_petsc(args.command)
        if args.command == "run":
            return _run(args, progress)
        if args.command == "optimize":
            return _optimize(args)
        if args.command == "loop":
            return _loop(args)
        if args.command in ("design", "network"):
            return _one_result(args)
        if args.command == "validate":
            from .validate import main as validate_main

            out = Path(args.out) if args.out else Path("output") / "validate"
            with _writing(out, False):
                return validate_main(quick=args.quick, out=out, progress=progress)
        if args.command == "bench":
            from .bench import main as bench_main

            out = Path(args.out) if args.out else Path("output") / "bench"
            with _writing(out, False):
                return bench_main(quick=args.quick, out=out, only=args.only,
                                  repeat=args.repeat)
    except (CaseError, GeometryError) as err:
        progress.done()
        sys.stderr.write(f"fvsolver: error: {err}\n")
        return 2
    except ConvergenceError as err:
        progress.done()
        sys.stderr.write(f"fvsolver: {err}; no results written\n")
        return 3
    except KeyboardInterrupt:
        progress.done()
        sys.stderr.write(f"fvsolver: interrupted; {_kept(args)}\n")
        return 130
    except _Terminated:
        progress.done()
        sys.stderr.write(f"fvsolver: terminated (SIGTERM); {_kept(args)}\n")
        return 143
    except MemoryError as err:
        progress.done()
        sys.stderr.write(f"fvsolver: error: out of memory {where_raised(err)} (the memory "
                         "estimate fell short); use a coarser grid (grid.spacing) or "
                         "fewer points, or a smaller --max-memory\n")
        return 2
    except OSError as err:
        progress.done()
        sys.stderr.write(f"fvsolver: error: cannot write {err.filename or ''}: "
                         f"{err.strerror or err}\n")
        return 1
    except Exception as err:  # a bug: one line, not a traceback (FVSOLVER_DEBUG=1 shows it)
        progress.done()
        if os.environ.get("FVSOLVER_DEBUG"):
            raise
        sys.stderr.write(f"fvsolver: internal error: {type(err).__name__}: {err} (please "
                         "report it; FVSOLVER_DEBUG=1 shows the traceback)\n")
        return 1
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)
    return 1


if __name__ == "__main__":
    sys.exit(main())
