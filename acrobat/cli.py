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

Bad input (a problem file field, a missing file, bad TOML, an ``--out`` that cannot be written) is
one line on stderr naming the field, its value and what is allowed, and exit status 2, before
anything runs; any other failure is one line and exit status 1; SIGINT / SIGTERM stop a run at its
next step boundary with its rows kept and exit status 130 / 143. ``--debug`` adds the traceback.
Output folders are transactions (:mod:`acrobat.output`). A new subcommand is one ``_add_<name>`` function registered in
:data:`COMMANDS` plus its ``_run_<name>``.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import sys
import time
import traceback
from pathlib import Path
from typing import Callable, Sequence

from controller.body import ParameterError

from .output import EXIT_SIGNAL
from .problem import ProblemError, load_problem, solve_problem
from .report import solution_json, solution_table
from .sweep import cli as sweep_cli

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

    from .output import OutputFolder

    with OutputFolder(args.out) as out:  # checked and locked before the build; published when complete
        built = build_all(out.staging)  # {name: path}: the two FMUs and the SSP system file
        names = {name: Path(path).relative_to(out.staging).as_posix() for name, path in built.items()}
        for staged in out.staging.iterdir():  # the builder's own scratch files stay behind
            if staged.name not in names.values():
                shutil.rmtree(staged, ignore_errors=True) if staged.is_dir() else staged.unlink()
        published = out.publish(names.values())
    for name, rel in names.items():
        print(f"{name}: {published[rel]}")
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


def _progress_bar(enabled: bool, start: float, stop: float):
    """A tqdm bar on stderr over simulated time, redrawn by wall clock (tqdm's own ``mininterval``;
    the master hands rows over at least every 0.25 s). None when disabled."""
    if not enabled:
        return None
    from tqdm import tqdm

    bar = tqdm(total=stop - start, file=sys.stderr, mininterval=0.5, leave=True,
               bar_format="  {desc} {percentage:3.0f}%|{bar}| [{elapsed}<{remaining}]")
    bar.set_description_str(f"t = {start:.6g} s", refresh=False)

    def update(t: float) -> None:
        bar.n = min(max(t - start, 0.0), stop - start)
        bar.set_description_str(f"t = {t:.6g} s", refresh=False)
        bar.update(0)
    update.bar = bar
    return update


#: bytes per result row in results.csv (23 columns of repr floats, measured on the diver: 430 B)
ROW_BYTES = 440
#: steps per second of the acrobat pair on the event master (bench/bench_cosim.py: 48 us per step)
STEPS_PER_S = 20_000


def _estimate(command: str, steps: float, columns: int, out: Path, rate: float | None) -> None:
    """Say the size of a large run before it starts: steps, results.csv size, time at the
    measured rate, free space where it goes (stderr, one line)."""
    if steps < 1e6:
        return
    size = steps * (columns + 1) * 19
    free = shutil.disk_usage(out).free
    parts = [f"{steps:.3g} steps", f"results.csv about {_bytes(size)} ({_bytes(free)} free in {out})"]
    if rate:
        parts.append(f"about {_duration(steps / rate)} at ~{rate:,.0f} steps/s")
    warn = "; more than the free space: the run will stop when the disk is full" if size > free else ""
    print(f"acrobat {command}: a large run: {', '.join(parts)}{warn} (memory stays bounded: rows go to disk as "
          "they are made)", file=sys.stderr, flush=True)


def _bytes(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if n < 1000 or unit == "PB":
            return f"{n:.3g} {unit}"
        n /= 1000.0
    return f"{n:.3g} PB"  # pragma: no cover


def _duration(seconds: float) -> str:
    for unit, size in (("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if seconds >= size:
            return f"{seconds / size:.3g} {unit}"
    return f"{seconds:.3g} s"


class _Watch:
    """Called with the simulated time at every hand-over of rows (by wall clock): moves the
    progress bar, and once, after the first second, says the time still to go at the measured
    rate when it is more than a minute."""

    def __init__(self, command: str, start: float, stop: float, step: float, bar=None, budget=None):
        self.command, self.start, self.stop, self.step, self.bar = command, start, stop, step, bar
        self.budget = budget  # --max-wall-time: a run it will stop anyway is not announced
        self.wall0 = time.perf_counter()
        self.said = False

    def __call__(self, t: float) -> None:
        if self.bar is not None:
            self.bar(t)
        if self.said:
            return
        elapsed = time.perf_counter() - self.wall0
        if elapsed < 1.0 or t <= self.start:
            return
        self.said = True
        rate = (t - self.start) / elapsed  # simulated seconds per second
        left = (self.stop - t) / rate
        if left > 60.0 and (self.budget is None or elapsed + left <= self.budget):
            print(f"acrobat {self.command}: {rate / self.step:,.0f} steps/s measured over the first "
                  f"{elapsed:.1f} s: about {_duration(left)} to go (t = {t:.6g} of {self.stop:.6g} s)",
                  file=sys.stderr, flush=True)


def _interrupted(command: str, reason: str, t, t_stop, out: Path) -> int:
    print(f"acrobat {command}: interrupted by {reason} at t = {_plain(t)} s of {_plain(t_stop)} s; the results so far "
          f"are in {out} (summary.json status interrupted)", file=sys.stderr, flush=True)
    return EXIT_SIGNAL.get(reason, EXIT_FAILED)


def _plain(x) -> str:
    """A number as a plain float (``0.53``, not ``np.float64(0.53)``), or '-'."""
    return "-" if x is None else repr(float(x))


def _run_simulate(args: argparse.Namespace) -> int:
    import dataclasses

    from cosim import ConfigurationError, CsvSink, MasterError, StopRequest

    from . import problem as pf
    from .output import OutputFolder, stop_on_signals
    from .report import simulation_table
    from .simulation import OUTPUT_NAMES, PAPER, PLANT_OUTPUTS, CONTROLLER_OUTPUTS, default_stop_time, ensure_fmus
    from .simulation import simulate_problem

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
    stop_time = problem.stop_time or default_stop_time(solve_problem(problem), problem.start_time)
    columns = [f"plant.{v}" for v in PLANT_OUTPUTS] + [f"controller.{v}" for v in CONTROLLER_OUTPUTS]
    stop = StopRequest()
    with OutputFolder(args.out) as out, stop_on_signals(stop):  # --out checked and locked before the run
        fmus = ensure_fmus(args.fmu_dir)
        steps = (stop_time - problem.start_time) / problem.step
        _estimate("simulate", steps, len(columns), out.path, STEPS_PER_S)
        progress = _progress_bar(sys.stderr.isatty() and steps > 20_000, problem.start_time, stop_time)
        csv = CsvSink(out.file("results.csv"), columns)
        sink = _Notify(csv, _Watch("simulate", problem.start_time, stop_time, problem.step, progress, max_wall))
        try:
            run = simulate_problem(problem, fmus, stop_time=stop_time, max_wall_time=max_wall, sink=sink,
                                   keep_samples=False, stop=stop)
            failure = None
        except ConfigurationError as err:  # the master refused an option (a time grid doubles cannot write)
            raise ProblemError(_MASTER_OPTION.get(err.field, err.field), err.value, err.allowed) from err
        except MasterError as err:
            run, failure = getattr(err, "run", None), err
            if run is None:
                raise
        finally:
            if progress is not None:
                progress.bar.close()
        if failure is not None and _output_error(failure) is not None:
            raise _output_error(failure)  # the disk is full: the earlier results stay as they were
        csv.close()
        if stop.requested and failure is not None and failure.status == "interrupted":
            run.summary["message"] = str(failure)
        with _writing(out):
            written = run.write(out.staging, results=False)
        names = ["results.csv", "events.csv", "summary.json"]
        picture_note = None
        if (args.plot or args.animate) and not stop.requested:
            from fmpy.util import read_csv

            try:
                with _writing(out):
                    pictures = run.pictures(out.staging, animate=args.animate,
                                            samples=read_csv(written["results"]), should_stop=lambda: stop.requested)
                names += [p.name for p in pictures.values()]
            except Exception as err:
                if failure is None:
                    raise
                picture_note = f"no pictures: {' '.join(str(err).split())}"  # the run's failure is the message
        with _writing(out):
            published = out.publish(names, known=OUTPUT_NAMES)
    paths = {_PATH_LABEL.get(name, name): published[name] for name in names}  # in the order they were made
    paper = PAPER if args.file is None else None
    print(simulation_table(run.summary, paper=paper, paths=paths))
    last_t = run.result.last_time
    if stop.requested and failure is None:  # the run was complete; the pictures were cut short
        cut = ", not every picture was written" if args.plot or args.animate else ""
        print(f"acrobat simulate: stopped by {stop.reason} after the run completed; the results are in "
              f"{args.out}{cut}", file=sys.stderr, flush=True)
        return EXIT_SIGNAL.get(stop.reason, EXIT_FAILED)
    if stop.requested:
        return _interrupted("simulate", stop.reason, last_t, stop_time, args.out)
    if failure is not None:
        note = f"; {picture_note}" if picture_note else ""
        raise RuntimeError(f"the co-simulation stopped: {failure} (results up to t = {_plain(last_t)} s are in "
                           f"{args.out}{note})")
    return EXIT_OK


@contextlib.contextmanager
def _writing(out):
    """A failing write into the staging folder as one line naming the file and the errno; nothing
    is published then, the folder's earlier results stay as they were."""
    try:
        yield
    except OSError as err:
        where = err.filename or out.staging
        raise RuntimeError(f"cannot write {where}: [Errno {err.errno}] {err.strerror or err}; nothing was published, "
                           "the folder's earlier results are unchanged") from err


#: the master's option names as the command line spells them (in its one-line refusals)
_MASTER_OPTION = {"step_size": "--step", "stop_time": "--stop-time", "max_wall_time": "--max-wall-time",
                  "start_time": "start time"}

_PATH_LABEL = {"results.csv": "results", "events.csv": "events", "summary.json": "summary",
               "time_responses.png": "time_responses", "phase_plane.png": "phase_plane", "strobe.png": "strobe",
               "flight.gif": "animation"}


class _Notify:
    """A master sink: rows to ``sink``, then the time reached to ``notify`` (a progress bar)."""

    def __init__(self, sink, notify):
        self.sink, self.notify = sink, notify

    def write(self, rows) -> None:
        self.sink.write(rows)
        if self.notify is not None and rows:
            self.notify(rows[-1][0])


def _output_error(err: BaseException):
    """A one-line error for a run that ended because a result file could not be written (the
    earlier results in the folder stay as they were: nothing is published), or None."""
    if getattr(err, "status", None) != "output-error":
        return None
    return RuntimeError(f"{str(err).split(' at t = ')[0]}; nothing was published, the folder's earlier results "
                        "are unchanged")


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

    import cosim
    from cosim.ssp import read_default_experiment

    import tempfile

    from . import problem as pf
    from .output import OutputFolder, check_out_dir, stop_on_signals

    step = _option("step", args.step, pf.positive) or 0.01
    stop_t = _option("stop-time", args.stop_time, pf.positive)
    max_wall = _option("max-wall-time", args.max_wall_time, pf.positive)
    if not args.ssp.is_file():  # a folder, a FIFO, nothing: say which before anything else
        what = "no such file" if not args.ssp.exists() else "is not a regular file (give the .ssp archive)"
        raise ProblemError("read_ssp.path", str(args.ssp), what)
    check_out_dir(args.out)  # before anything runs or is written
    stop = cosim.StopRequest()
    with stop_on_signals(stop), tempfile.TemporaryDirectory(prefix="acrobat_cosim_") as unzipped:
        try:  # the FMUs go to `unzipped`, removed on every way out but SIGKILL
            system = cosim.read_ssp(args.ssp, extract_to=unzipped)
            start, file_stop = read_default_experiment(args.ssp)
            start = start or 0.0
            if stop_t is None and file_stop is None:
                raise ProblemError("--stop-time", None, "needed: the SSP file has no DefaultExperiment stopTime")
            stop_t = stop_t if stop_t is not None else file_stop
            if stop_t <= start:
                raise ProblemError("--stop-time", stop_t, f"must be > the start time {start!r} s")
            steps = (stop_t - start) / step
            columns = cosim.Master(system, start_time=start, stop_time=stop_t, step_size=step).record_names
        except cosim.ConfigurationError as err:  # bad input: the same one line and exit status 2 as a problem file
            raise ProblemError(_MASTER_OPTION.get(err.field, err.field), err.value, err.allowed) from err
        with OutputFolder(args.out) as out:  # created and locked; files published when complete
            _estimate("cosim", steps, len(columns), out.path, None)
            progress = _progress_bar(sys.stderr.isatty() and steps > 20_000, start, stop_t)
            watch = _Watch("cosim", start, stop_t, step, progress, max_wall)
            try:
                result, failure = cosim.simulate_isolated(
                    system, start_time=start, stop_time=stop_t, step_size=step, max_wall_time=max_wall,
                    progress=lambda t, _stop: watch(t),
                    stream_to=out.file("results.csv"), stop=stop), None
            except cosim.MasterError as err:
                result, failure = err.result, err
            except cosim.ConfigurationError as err:
                raise ProblemError(err.field, err.value, err.allowed) from err
            finally:
                if progress is not None:
                    progress.bar.close()
            if failure is not None and _output_error(failure) is not None:
                raise _output_error(failure)
            if not out.file("results.csv").exists():  # the child died before it opened the file
                result.write_csv(out.file("results.csv"))
            summary = {"ssp": str(args.ssp), "system": system.name, "start_time": start, "stop_time": stop_t,
                       "step": step, **result.summary_dict()}
            if failure is not None:
                summary.update(status=failure.status, message=str(failure), component=failure.component,
                               function=failure.function, failure_time=_number_or_none(failure.time))
            with _writing(out):
                result.write_events_csv(out.file("events.csv"))
                out.file("summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
                published = out.publish(["results.csv", "events.csv", "summary.json"],
                                        known=["results.csv", "events.csv", "summary.json"])
    print(f"{system.name}: {summary['status']}: {summary['rows']} rows up to t = {_plain(summary['last_time'])} s, "
          f"{summary['steps']} steps, {summary['rollbacks']} rollbacks, {summary['wall_time_s']:.3f} s")
    for name, path in published.items():
        print(f"{name.rsplit('.', 1)[0]}: {path}")
    if stop.requested:
        return _interrupted("cosim", stop.reason, summary["last_time"], stop_t, args.out)
    if failure is not None:
        raise RuntimeError(f"the co-simulation stopped: {failure} (results up to t = {_plain(summary['last_time'])} s "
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


def _number_or_none(x):
    return None if x is None else float(x)


#: subcommand name -> function adding its parser (in the order of ``acrobat --help``).
COMMANDS: dict[str, Callable] = {"solve": _add_solve, "simulate": _add_simulate, "cosim": _add_cosim,
                                 "build": _add_build, "compare": _add_compare, "sweep": sweep_cli.add_parser}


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
