"""The command line ``acrobat``: parse, call the library, write the output. Nothing else.

    acrobat solve [FILE] [--json] [--debug]     the time-optimal solution (section III) of a problem file
                                                (no FILE: the paper's diver, section III-B)
    acrobat simulate [FILE] [--out DIR] [--step H] [--mode schedule|feedback] [--master event|fixed]
                     [--stop-time T] [--plot] [--animate] [--fmu-dir DIR] [--debug]
                                                co-simulate the two FMUs; results.csv, events.csv,
                                                summary.json (and pictures) in DIR (default results)
    acrobat cosim SSPFILE [--out DIR] [--step H] [--stop-time T] [--max-wall-time S] [--debug]
                                                run any SSP system through the cosim master (child process);
                                                results.csv, events.csv, summary.json in DIR, also on failure
    acrobat build [--out DIR] [--debug]         build the FMUs and acrobat.ssp into DIR (default build/fmus)
    acrobat compare RESULT.csv [--case NAME | --reference FILE] [--plot] [--debug]
                                                check another tool's result against a cross-check
                                                reference; exit 0 pass, 1 fail, 2 bad input

Bad input (a problem file field, a missing file, bad TOML) is one line on stderr naming the field,
its value and what is allowed, and exit status 2; any other failure is one line and exit status 1.
``--debug`` adds the traceback. A new subcommand is one ``_add_<name>`` function registered in
:data:`COMMANDS` plus its ``_run_<name>``.
"""
from __future__ import annotations

import argparse
import os
import sys
import traceback
from pathlib import Path
from typing import Callable, Sequence

from controller.body import ParameterError

from .problem import ProblemError, load_problem, solve_problem
from .report import solution_json, solution_table

__all__ = ["main", "build_parser"]

#: Exit statuses: 0 done, 1 failed while running, 2 bad input (same as argparse's usage errors).
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--debug", action="store_true", help="on error, also print the Python traceback")


def _problem_file(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "file",
        metavar="FILE",
        nargs="?",
        type=Path,
        help="TOML problem file ([body], [motion], optional [flight], [options]); "
        "default: the paper's diver example (section III-B), as in examples/diver.toml",
    )


# --- acrobat solve ----------------------------------------------------------------------------------

def _add_solve(sub) -> None:
    p = sub.add_parser(
        "solve",
        help="print the time-optimal solution of a problem file",
        description="Solve the time-optimal posture-control problem (section III of Mita, Hyon, Nam 2001): "
        "case, switch times and states, terminal time T, arcs.",
    )
    _problem_file(p)
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    _common(p)
    p.set_defaults(run=_run_solve)


def _run_solve(args: argparse.Namespace) -> int:
    problem = load_problem(args.file)
    solution = solve_problem(problem)
    if args.json:
        print(solution_json(solution))
    else:
        title = str(args.file) if args.file is not None else "the paper's diver example (section III-B)"
        print(solution_table(problem, solution, title))
    return EXIT_OK


# --- acrobat build ----------------------------------------------------------------------------------

def _add_build(sub) -> None:
    p = sub.add_parser(
        "build",
        help="build the controller and plant FMUs",
        description="Build the FMI 2.0 co-simulation FMUs from the sources in fmu_src/.",
    )
    p.add_argument("--out", metavar="DIR", type=Path, default=Path("build", "fmus"), help="output folder (default: build/fmus)")
    _common(p)
    p.set_defaults(run=_run_build)


def _run_build(args: argparse.Namespace) -> int:
    from build_scripts.build import build_all  # lazy: pythonfmu is only needed here

    built = build_all(args.out)  # {name: path}: the two FMUs and the SSP system file
    for name, path in built.items():
        print(f"{name}: {path}")
    return EXIT_OK


# --- acrobat simulate -------------------------------------------------------------------------------

def _add_simulate(sub) -> None:
    p = sub.add_parser(
        "simulate",
        help="co-simulate the controller and plant FMUs (event-exact master)",
        description="Run the problem through AcrobatController.fmu and AcrobatPlant.fmu coupled by the cosim "
        "master (fmpy), write results.csv, events.csv and summary.json to DIR, and the pictures with --plot. "
        "Builds the FMUs first when they are missing or older than their sources. Options override the "
        "problem file's [simulation] section.",
    )
    _problem_file(p)
    p.add_argument("--out", metavar="DIR", type=Path, default=Path("results"), help="output folder (default: results)")
    p.add_argument("--step", metavar="H", help="communication step in s (default 0.01)")
    p.add_argument("--mode", help="controller mode: schedule (default) or feedback")
    p.add_argument("--master", help="event (default: switches hit exactly) or fixed (fixed-step baseline)")
    p.add_argument("--stop-time", metavar="T", help="stop time in s (default: the closed-form T plus 25 %%)")
    p.add_argument("--plot", action="store_true", help="write the pictures (Fig. 6 time responses, Figs. 3-5 phase plane, Fig. 7 strobe)")
    p.add_argument("--animate", action="store_true", help="also write the flight animation flight.gif (Fig. 7)")
    p.add_argument("--fmu-dir", metavar="DIR", type=Path, default=Path("build", "fmus"), help="where the FMUs are (built if stale; default build/fmus)")
    p.add_argument("--max-wall-time", metavar="S", help="stop a run that takes longer than S seconds of wall clock")
    _common(p)
    p.set_defaults(run=_run_simulate)


def _option(name: str, raw: str | None, check):
    """A command-line override checked like the file's key (one line naming ``--name`` on error)."""
    if raw is None:
        return None
    value: object = raw
    try:
        value = float(raw)
    except ValueError:
        pass
    return check(f"--{name}", value)


class _Progress:
    """A one-line progress bar on stderr, for long runs on a terminal."""

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.last = -1

    def __call__(self, t: float, stop: float) -> None:
        if not self.enabled:
            return
        pct = int(100 * min(max(t / stop, 0.0), 1.0)) if stop > 0 else 100
        if pct != self.last:
            self.last = pct
            bar = "#" * (pct // 4)
            print(f"\r  [{bar:<25}] {pct:3d}%  t = {t:.3f} s", end="" if pct < 100 else "\n", file=sys.stderr, flush=True)


def _run_simulate(args: argparse.Namespace) -> int:
    import dataclasses

    from cosim import MasterError

    from . import problem as pf
    from .report import simulation_table
    from .simulation import PAPER, ensure_fmus, simulate_problem

    problem = load_problem(args.file)
    overrides = {
        "step": _option("step", args.step, pf.positive),
        "mode": _option("mode", args.mode, pf.choice("schedule", "feedback")),
        "master": _option("master", args.master, pf.choice("event", "fixed")),
        "stop_time": _option("stop-time", args.stop_time, pf.positive),
    }
    problem = dataclasses.replace(problem, **{k: v for k, v in overrides.items() if v is not None})
    if problem.stop_time and problem.stop_time <= problem.start_time:
        raise ProblemError("--stop-time", problem.stop_time, f"must be > the start time {problem.start_time!r} s")
    max_wall = _option("max-wall-time", args.max_wall_time, pf.positive)
    fmus = ensure_fmus(args.fmu_dir)
    expected_steps = (problem.stop_time or 2.0) / problem.step
    progress = _Progress(sys.stderr.isatty() and expected_steps > 20_000)
    try:
        run = simulate_problem(problem, fmus, progress=progress, max_wall_time=max_wall)
        failure = None
    except MasterError as err:
        run, failure = getattr(err, "run", None), err
        if run is None:
            raise
    paths = run.write(args.out)
    if args.plot or args.animate:
        paths.update(run.pictures(args.out, animate=args.animate))
    paper = PAPER if args.file is None else None
    print(simulation_table(run.summary, paper=paper, paths=paths))
    if failure is not None:
        raise RuntimeError(f"the co-simulation stopped: {failure} (results up to t = {run.result.samples['time'][-1] if len(run.result.samples) else 'start'!r} s are in {args.out})")
    return EXIT_OK


# --- acrobat cosim ---------------------------------------------------------------------------------

def _add_cosim(sub) -> None:
    p = sub.add_parser(
        "cosim",
        help="run any SSP system file through the cosim master",
        description="Read an SSP 1.0 system file (FMUs inside, ParameterBindings applied), run it through the "
        "cosim master in a child process (a crashing or hung FMU cannot take this command down) and write "
        "results.csv, events.csv and summary.json (status, message, steps, rollbacks, events, wall_time_s) to "
        "DIR, also when the run stops early. No event outputs are declared: fixed grid, fmi2Discard retried.",
    )
    p.add_argument("ssp", metavar="SSPFILE", type=Path, help="the .ssp file")
    p.add_argument("--out", metavar="DIR", type=Path, default=Path("results"), help="output folder (default: results)")
    p.add_argument("--step", metavar="H", help="communication step in s (default 0.01)")
    p.add_argument("--stop-time", metavar="T", help="stop time in s (default: the file's DefaultExperiment stopTime)")
    p.add_argument("--max-wall-time", metavar="S", help="stop the run after S seconds of wall clock (a hung FMU is "
                   "killed 2 s later)")
    _common(p)
    p.set_defaults(run=_run_cosim)


def _run_cosim(args: argparse.Namespace) -> int:
    import json
    import tempfile

    import cosim
    from cosim.ssp import read_default_experiment

    from . import problem as pf

    step = _option("step", args.step, pf.positive) or 0.01
    stop = _option("stop-time", args.stop_time, pf.positive)
    max_wall = _option("max-wall-time", args.max_wall_time, pf.positive)
    with tempfile.TemporaryDirectory(prefix="acrobat_cosim_") as unzipped:  # the FMUs, removed afterwards
        try:
            system = cosim.read_ssp(args.ssp, extract_to=unzipped)
            start, file_stop = read_default_experiment(args.ssp)
            start = start or 0.0
            if stop is None and file_stop is None:
                raise ProblemError("--stop-time", None, "needed: the SSP file has no DefaultExperiment stopTime")
            stop = stop if stop is not None else file_stop
            if stop <= start:
                raise ProblemError("--stop-time", stop, f"must be > the start time {start!r} s")
            progress = _Progress(sys.stderr.isatty() and (stop - start) / step > 20_000)
            try:
                result, failure = cosim.simulate_isolated(system, start_time=start, stop_time=stop, step_size=step,
                                                          max_wall_time=max_wall, progress=progress), None
            except cosim.MasterError as err:
                result, failure = err.result, err
        except cosim.ConfigurationError as err:  # bad input: the same one line and exit status 2 as a problem file
            raise ProblemError(err.field, err.value, err.allowed) from err
    args.out.mkdir(parents=True, exist_ok=True)
    summary = {"ssp": str(args.ssp), "system": system.name, "start_time": start, "stop_time": stop, "step": step,
               **result.summary_dict()}
    if failure is not None:
        summary.update(status=failure.status, message=str(failure), component=failure.component,
                       function=failure.function, failure_time=failure.time)
    paths = {"results": result.write_csv(args.out / "results.csv"),
             "events": result.write_events_csv(args.out / "events.csv"), "summary": args.out / "summary.json"}
    paths["summary"].write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    print(f"{system.name}: {summary['status']}: {summary['rows']} rows up to t = {summary['last_time']!r} s, "
          f"{summary['steps']} steps, {summary['rollbacks']} rollbacks, {summary['wall_time_s']:.3f} s")
    for name, path in paths.items():
        print(f"{name}: {path}")
    if failure is not None:
        raise RuntimeError(f"the co-simulation stopped: {failure} (results up to t = {summary['last_time']!r} s "
                           f"are in {args.out})")
    return EXIT_OK


# --- acrobat compare ---------------------------------------------------------------------------------

def _add_compare(sub) -> None:
    p = sub.add_parser(
        "compare",
        help="check another tool's result against a cross-check reference (exit 0 pass, 1 fail)",
        description="Compare RESULT.csv (cross-check CSV: header of names, time first) with a reference of "
        "acrobat build's cross-check cases: every reference signal by the cross-check band (fmpy.util.validate_signal), "
        "the arrival and the switch times against the closed form. One line per check; exit 0 if all pass, 1 if "
        "one fails, 2 on bad input. See docs/verify-import.md.",
    )
    p.add_argument("result", metavar="RESULT.csv", type=Path, help="the result to check")
    p.add_argument("--case", metavar="NAME", help="diver, singular, psi_r_nonzero, shifted_target, feedback_mismatch "
                   "(the coupled pair), or NAME/AcrobatPlant, NAME/AcrobatController (one FMU); default diver")
    p.add_argument("--reference", metavar="FILE", type=Path,
                   help="a <Model>_ref.csv written by acrobat build (its _ref.opt and ../case.json beside it) "
                   "instead of --case")
    p.add_argument("--plot", action="store_true", help="write a picture of each failing signal against its band "
                   "beside RESULT.csv")
    _common(p)
    p.set_defaults(run=_run_compare)


def _run_compare(args: argparse.Namespace) -> int:
    from .compare import CompareError, case_reference, compare, load_reference, plot_failures

    if args.case is not None and args.reference is not None:
        raise CompareError("--case", args.case, "give --case or --reference, not both")
    ref = load_reference(args.reference) if args.reference is not None else case_reference(args.case or "diver")
    report = compare(args.result, ref)
    print("\n".join(report.lines()))
    if args.plot:
        for path in plot_failures(report):
            print(f"picture: {path}")
    return EXIT_OK if report.passed else EXIT_FAILED


#: subcommand name -> function adding its parser (in the order of ``acrobat --help``).
COMMANDS: dict[str, Callable] = {"solve": _add_solve, "simulate": _add_simulate, "cosim": _add_cosim,
                                 "build": _add_build, "compare": _add_compare}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="acrobat",
        description="Time-optimal posture control of a two-link free-flying acrobat (Mita, Hyon, Nam, IEEE T-RA 2001).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add in COMMANDS.values():
        add(sub)
    return parser


def _is_input_error(err: BaseException) -> bool:
    """A refusal of the input that names it (``field``, ``value``, ``allowed``): ProblemError,
    controller.ParameterError and cosim.ConfigurationError all are (cosim is not imported here: it
    loads fmpy, which ``acrobat solve`` does not need)."""
    return isinstance(err, ValueError) and all(hasattr(err, a) for a in ("field", "value", "allowed"))


def _fail(args: argparse.Namespace, err: BaseException, status: int) -> int:
    if getattr(args, "debug", False):
        traceback.print_exception(err)
    prog = f"acrobat {args.command}"
    if isinstance(err, ProblemError):
        source = err.source or getattr(args, "file", None)
        where = f"{source}: " if source and err.field != "FILE" else ""
        line = f"{where}{err}"
    elif isinstance(err, ParameterError) or _is_input_error(err):
        line = str(err)
    else:
        line = f"{type(err).__name__}: {err}"
        if not getattr(args, "debug", False):
            line += " (run with --debug for the traceback)"
    print(f"{prog}: error: {' '.join(line.split())}", file=sys.stderr)
    return status


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except BrokenPipeError:  # `acrobat solve | head`: the reader left; say nothing more
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_FAILED
    except (ProblemError, ParameterError) as err:
        return _fail(args, err, EXIT_BAD_INPUT)
    except ValueError as err:
        if _is_input_error(err):  # cosim.ConfigurationError: a bad FMU or system file
            return _fail(args, err, EXIT_BAD_INPUT)
        return _fail(args, err, EXIT_FAILED)
    except Exception as err:  # one line, not a traceback, unless --debug
        return _fail(args, err, EXIT_FAILED)


if __name__ == "__main__":
    sys.exit(main())
