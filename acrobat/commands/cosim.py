"""``acrobat cosim SSPFILE ...``: any SSP system through the cosim master in a child process;
results.csv, events.csv and summary.json published in ``--out``, also when the run stops early.

This subcommand is the generic master's, not the acrobat's: it runs no acrobat model and uses only
:mod:`cosim`, the option checks of :mod:`acrobat.problem` and the command line's shared pieces
(:mod:`._common`, :mod:`._progress`); it is one module so that it can be handed to ``cosim`` whole.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from ..problem import ProblemError
from ._common import EXIT_OK, MASTER_OPTION, add_debug, interrupted, option, output_error, plain, writing
from ._progress import Watch, estimate, progress_bar

NAME = "cosim"


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        NAME,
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
    add_debug(p)
    return p


def run(args: argparse.Namespace) -> int:
    import cosim
    from cosim.ssp import read_default_experiment

    from .. import problem as pf
    from ..output import OutputFolder, check_out_dir, stop_on_signals

    step = option("step", args.step, pf.positive) or 0.01
    stop_t = option("stop-time", args.stop_time, pf.positive)
    max_wall = option("max-wall-time", args.max_wall_time, pf.positive)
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
            raise ProblemError(MASTER_OPTION.get(err.field, err.field), err.value, err.allowed) from err
        with OutputFolder(args.out) as out:  # created and locked; files published when complete
            estimate("cosim", steps, len(columns), out.path, None)
            progress = progress_bar(sys.stderr.isatty() and steps > 20_000, start, stop_t)
            watch = Watch("cosim", start, stop_t, step, progress, max_wall)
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
            if failure is not None and output_error(failure) is not None:
                raise output_error(failure)
            if not out.file("results.csv").exists():  # the child died before it opened the file
                result.write_csv(out.file("results.csv"))
            summary = {"ssp": str(args.ssp), "system": system.name, "start_time": start, "stop_time": stop_t,
                       "step": step, **result.summary_dict()}
            if failure is not None:
                summary.update(status=failure.status, message=str(failure), component=failure.component,
                               function=failure.function, failure_time=number_or_none(failure.time))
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
        return interrupted("cosim", stop.reason, summary["last_time"], stop_t, args.out)
    if failure is not None:
        raise RuntimeError(f"the co-simulation stopped: {failure} (results up to t = {plain(summary['last_time'])} s "
                           f"are in {args.out})")
    return EXIT_OK


def number_or_none(x):
    return None if x is None else float(x)
