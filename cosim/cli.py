"""The master's command line: run any SSP system file.

    python -m cosim SSPFILE [--out DIR] [--step H] [--stop-time T] [--max-wall-time S] [--debug]

The system runs in a child process (:func:`cosim.simulate_isolated`: a crashing or hung FMU cannot
take the command down); ``results.csv``, ``events.csv`` and ``summary.json`` go to DIR (default
``results``), also when the run stops early. DIR is a transaction (:mod:`cosim.output`). No event
outputs are declared: the fixed grid, fmi2Discard retried.

Exit status: 0 done, 1 the run failed (one line on stderr), 2 bad input (a file, an option, an
FMU the master refuses: one line naming it, before anything runs), 130 / 143 / 129 when SIGINT /
SIGTERM / SIGHUP stopped the run at a step boundary (its rows kept). ``--debug`` adds the
traceback. Like fmpy's command line it only parses, calls the library and writes files.

An application can offer the same command under its own name (``acrobat cosim``): it adds
:func:`add_arguments` to its parser and calls :func:`run` with its ``prog``, which names its
messages and its output folders' lock (``<first word of prog>``).
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shutil
import sys
import tempfile
import time
import traceback
from pathlib import Path
from typing import Sequence

from .errors import UsageError
from .output import EXIT_SIGNAL, OutputFolder, check_out_dir, stop_on_signals

__all__ = ["main", "run", "add_arguments", "build_parser", "HELP", "DESCRIPTION"]

#: Exit statuses: 0 done, 1 failed while running, 2 bad input (same as argparse's usage errors).
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2

HELP = "run any SSP system file through the cosim master"
DESCRIPTION = ("Read an SSP 1.0 system file (FMUs inside, ParameterBindings applied), run it through the "
               "cosim master in a child process (a crashing or hung FMU cannot take this command down) and write "
               "results.csv, events.csv and summary.json (status, message, steps, rollbacks, events, wall_time_s) to "
               "DIR, also when the run stops early. No event outputs are declared: fixed grid, fmi2Discard retried.")

#: the master's option names as the command line spells them (in its one-line refusals)
MASTER_OPTION = {"step_size": "--step", "stop_time": "--stop-time", "max_wall_time": "--max-wall-time",
                 "start_time": "start time"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """SSPFILE and the options of the command (``--debug`` included)."""
    parser.add_argument("ssp", metavar="SSPFILE", type=Path, help="the .ssp file")
    parser.add_argument("--out", metavar="DIR", type=Path, default=Path("results"),
                        help="output folder (default: results)")
    parser.add_argument("--step", metavar="H", help="communication step in s (default 0.01)")
    parser.add_argument("--stop-time", metavar="T",
                        help="stop time in s (default: the file's DefaultExperiment stopTime)")
    parser.add_argument("--max-wall-time", metavar="S", help="stop the run after S seconds of wall clock (a hung "
                        "FMU is killed 2 s later)")
    parser.add_argument("--debug", action="store_true", help="on error, also print the Python traceback")


def build_parser(prog: str = "cosim") -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description=DESCRIPTION)
    add_arguments(parser)
    return parser


# --- helpers of a command that runs a simulation into a folder -------------------------------------

def positive_option(name: str, raw: str | None) -> float | None:
    """``--name``'s value as a finite number > 0 (None when not given), or a UsageError naming it."""
    if raw is None:
        return None
    try:
        value = float(raw)
    except ValueError:
        raise UsageError(f"--{name}", raw, "must be a finite number > 0 (got a string)") from None
    if not math.isfinite(value) or not value > 0.0:
        raise UsageError(f"--{name}", value, "must be a finite number > 0")
    return value


def progress_bar(enabled: bool, start: float, stop: float):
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


def estimate(prog: str, steps: float, columns: int, out: Path, rate: float | None) -> None:
    """Say the size of a large run before it starts: steps, results.csv size, time at the
    measured rate, free space where it goes (stderr, one line)."""
    if steps < 1e6:
        return
    size = steps * (columns + 1) * 19
    free = shutil.disk_usage(out).free
    parts = [f"{steps:.3g} steps", f"results.csv about {size_text(size)} ({size_text(free)} free in {out})"]
    if rate:
        parts.append(f"about {duration_text(steps / rate)} at ~{rate:,.0f} steps/s")
    warn = "; more than the free space: the run will stop when the disk is full" if size > free else ""
    print(f"{prog}: a large run: {', '.join(parts)}{warn} (memory stays bounded: rows go to disk as "
          "they are made)", file=sys.stderr, flush=True)


def size_text(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if n < 1000 or unit == "PB":
            return f"{n:.3g} {unit}"
        n /= 1000.0
    return f"{n:.3g} PB"  # pragma: no cover


def duration_text(seconds: float) -> str:
    for unit, size in (("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if seconds >= size:
            return f"{seconds / size:.3g} {unit}"
    return f"{seconds:.3g} s"


class Watch:
    """Called with the simulated time at every hand-over of rows (by wall clock): moves the
    progress bar, and once, after the first second, says the time still to go at the measured
    rate when it is more than a minute."""

    def __init__(self, prog: str, start: float, stop: float, step: float, bar=None, budget=None):
        self.prog, self.start, self.stop, self.step, self.bar = prog, start, stop, step, bar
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
            print(f"{self.prog}: {rate / self.step:,.0f} steps/s measured over the first "
                  f"{elapsed:.1f} s: about {duration_text(left)} to go (t = {t:.6g} of {self.stop:.6g} s)",
                  file=sys.stderr, flush=True)


def interrupted(prog: str, reason: str, t, t_stop, out: Path) -> int:
    print(f"{prog}: interrupted by {reason} at t = {plain(t)} s of {plain(t_stop)} s; the results so far "
          f"are in {out} (summary.json status interrupted)", file=sys.stderr, flush=True)
    return EXIT_SIGNAL.get(reason, EXIT_FAILED)


def plain(x) -> str:
    """A number as a plain float (``0.53``, not ``np.float64(0.53)``), or '-'."""
    return "-" if x is None else repr(float(x))


@contextlib.contextmanager
def writing(out):
    """A failing write into the staging folder as one line naming the file and the errno; nothing
    is published then, the folder's earlier results stay as they were."""
    try:
        yield
    except OSError as err:
        where = err.filename or out.staging
        raise RuntimeError(f"cannot write {where}: [Errno {err.errno}] {err.strerror or err}; nothing was published, "
                           "the folder's earlier results are unchanged") from err


def output_error(err: BaseException):
    """A one-line error for a run that ended because a result file could not be written (the
    earlier results in the folder stay as they were: nothing is published), or None."""
    if getattr(err, "status", None) != "output-error":
        return None
    return RuntimeError(f"{str(err).split(' at t = ')[0]}; nothing was published, the folder's earlier results "
                        "are unchanged")


# --- the command ------------------------------------------------------------------------------------

def run(args: argparse.Namespace, prog: str = "cosim") -> int:
    """Run ``args.ssp`` (the parsed :func:`add_arguments`) into ``args.out``; the exit status.
    Bad input raises :class:`UsageError` (or another ConfigurationError), a failed run
    RuntimeError: :func:`main` turns them into one line and an exit status."""
    import cosim
    from cosim.ssp import read_default_experiment

    tool = prog.split()[0]
    step = positive_option("step", args.step) or 0.01
    stop_t = positive_option("stop-time", args.stop_time)
    max_wall = positive_option("max-wall-time", args.max_wall_time)
    if not args.ssp.is_file():  # a folder, a FIFO, nothing: say which before anything else
        what = "no such file" if not args.ssp.exists() else "is not a regular file (give the .ssp archive)"
        raise UsageError("read_ssp.path", str(args.ssp), what)
    check_out_dir(args.out)  # before anything runs or is written
    stop = cosim.StopRequest()
    with stop_on_signals(stop), tempfile.TemporaryDirectory(prefix=prog.replace(" ", "_") + "_") as unzipped:
        try:  # the FMUs go to `unzipped`, removed on every way out but SIGKILL
            system = cosim.read_ssp(args.ssp, extract_to=unzipped)
            start, file_stop = read_default_experiment(args.ssp)
            start = start or 0.0
            if stop_t is None and file_stop is None:
                raise UsageError("--stop-time", None, "needed: the SSP file has no DefaultExperiment stopTime")
            stop_t = stop_t if stop_t is not None else file_stop
            if stop_t <= start:
                raise UsageError("--stop-time", stop_t, f"must be > the start time {start!r} s")
            steps = (stop_t - start) / step
            columns = cosim.Master(system, start_time=start, stop_time=stop_t, step_size=step).record_names
        except UsageError:
            raise
        except cosim.ConfigurationError as err:  # bad input: one line naming the option or the file, exit status 2
            raise UsageError(MASTER_OPTION.get(err.field, err.field), err.value, err.allowed) from err
        with OutputFolder(args.out, tool=tool) as out:  # created and locked; files published when complete
            estimate(prog, steps, len(columns), out.path, None)
            bar = progress_bar(sys.stderr.isatty() and steps > 20_000, start, stop_t)
            watch = Watch(prog, start, stop_t, step, bar, max_wall)
            try:
                result, failure = cosim.simulate_isolated(
                    system, start_time=start, stop_time=stop_t, step_size=step, max_wall_time=max_wall,
                    progress=lambda t, _stop: watch(t),
                    stream_to=out.file("results.csv"), stop=stop), None
            except cosim.MasterError as err:
                result, failure = err.result, err
            except cosim.ConfigurationError as err:
                raise UsageError(err.field, err.value, err.allowed) from err
            finally:
                if bar is not None:
                    bar.bar.close()
            if failure is not None and output_error(failure) is not None:
                raise output_error(failure)
            if not out.file("results.csv").exists():  # the child died before it opened the file
                result.write_csv(out.file("results.csv"))
            summary = {"ssp": str(args.ssp), "system": system.name, "start_time": start, "stop_time": stop_t,
                       "step": step, **result.summary_dict()}
            if failure is not None:
                summary.update(status=failure.status, message=str(failure), component=failure.component,
                               function=failure.function,
                               failure_time=None if failure.time is None else float(failure.time))
            with writing(out):
                result.write_events_csv(out.file("events.csv"))
                out.file("summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
                published = out.publish(["results.csv", "events.csv", "summary.json"],
                                        known=["results.csv", "events.csv", "summary.json"])
    print(f"{system.name}: {summary['status']}: {summary['rows']} rows up to t = {plain(summary['last_time'])} s, "
          f"{summary['steps']} steps, {summary['rollbacks']} rollbacks, {summary['wall_time_s']:.3f} s")
    for name, path in published.items():
        print(f"{name.rsplit('.', 1)[0]}: {path}")
    if stop.requested:
        return interrupted(prog, stop.reason, summary["last_time"], stop_t, args.out)
    if failure is not None:
        raise RuntimeError(f"the co-simulation stopped: {failure} (results up to t = {plain(summary['last_time'])} s "
                           f"are in {args.out})")
    return EXIT_OK


def is_input_error(err: BaseException) -> bool:
    """A refusal of the input that names it (``field``, ``value``, ``allowed``)."""
    return isinstance(err, ValueError) and all(hasattr(err, a) for a in ("field", "value", "allowed"))


def error_line(prog: str, err: BaseException, debug: bool) -> str:
    """The one line on stderr for ``err`` (the traceback is the caller's, with ``--debug``)."""
    if is_input_error(err):
        line = str(err)
    else:
        line = f"{type(err).__name__}: {err}"
        if not debug:
            line += " (run with --debug for the traceback)"
    return f"{prog}: error: {' '.join(line.split())}"


def main(argv: Sequence[str] | None = None, prog: str = "cosim") -> int:
    args = build_parser(prog).parse_args(argv)
    try:
        return run(args, prog)
    except BrokenPipeError:  # `python -m cosim ... | head`: the reader left; say nothing more
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_FAILED
    except Exception as err:  # one line, not a traceback, unless --debug
        if args.debug:
            traceback.print_exception(err)
        print(error_line(prog, err, args.debug), file=sys.stderr)
        return EXIT_BAD_INPUT if is_input_error(err) else EXIT_FAILED
