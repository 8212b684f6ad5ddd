"""``acrobat simulate [FILE] ...``: the problem through the two FMUs on the cosim master; results.csv,
events.csv, summary.json (and the pictures) published whole in ``--out``, the results streamed to disk
as they are made."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..output import EXIT_SIGNAL
from ..problem import ProblemError, load_problem, solve_problem
from ._common import (EXIT_FAILED, EXIT_OK, MASTER_OPTION, add_debug, add_problem_file, interrupted, option,
                      output_error, plain, writing)
from ._progress import STEPS_PER_S, Notify, Watch, estimate, progress_bar

NAME = "simulate"

#: the printed label of each file written
PATH_LABEL = {"results.csv": "results", "events.csv": "events", "summary.json": "summary",
              "time_responses.png": "time_responses", "phase_plane.png": "phase_plane", "strobe.png": "strobe",
              "flight.gif": "animation"}


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        NAME,
        help="co-simulate the controller and plant FMUs (event-exact master)",
        description="Run the problem through AcrobatController.fmu and AcrobatPlant.fmu coupled by the cosim "
        "master (fmpy), write results.csv, events.csv and summary.json to DIR, and the pictures with --plot. "
        "Builds the FMUs first when they are missing or older than their sources. Options override the "
        "problem file's [simulation] section.",
    )
    add_problem_file(p)
    p.add_argument("--out", metavar="DIR", type=Path, default=Path("results"), help="output folder (default: results)")
    p.add_argument("--step", metavar="H", help="communication step in s (default 0.01)")
    p.add_argument("--mode", help="controller mode: schedule (default) or feedback")
    p.add_argument("--master", help="event (default: switches hit exactly) or fixed (fixed-step baseline)")
    p.add_argument("--stop-time", metavar="T", help="stop time in s (default: the closed-form T plus 25 %%)")
    p.add_argument("--plot", action="store_true", help="write the pictures (Fig. 6 time responses, Figs. 3-5 phase plane, Fig. 7 strobe)")
    p.add_argument("--animate", action="store_true", help="also write the flight animation flight.gif (Fig. 7)")
    p.add_argument("--fmu-dir", metavar="DIR", type=Path, default=Path("build", "fmus"), help="where the FMUs are (built if stale; default build/fmus)")
    p.add_argument("--max-wall-time", metavar="S", help="stop a run that takes longer than S seconds of wall clock")
    add_debug(p)
    return p


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from cosim import ConfigurationError, CsvSink, MasterError, StopRequest

    from .. import problem as pf
    from ..output import OutputFolder, stop_on_signals
    from ..report import simulation_table
    from ..simulation import OUTPUT_NAMES, PAPER, PLANT_OUTPUTS, CONTROLLER_OUTPUTS, default_stop_time, ensure_fmus
    from ..simulation import simulate_problem

    problem = load_problem(args.file)
    overrides = {
        "step": option("step", args.step, pf.positive),
        "mode": option("mode", args.mode, pf.choice("schedule", "feedback")),
        "master": option("master", args.master, pf.choice("event", "fixed")),
        "stop_time": option("stop-time", args.stop_time, pf.positive),
    }
    problem = dataclasses.replace(problem, **{k: v for k, v in overrides.items() if v is not None})
    if problem.stop_time and problem.stop_time <= problem.start_time:
        raise ProblemError("--stop-time", problem.stop_time, f"must be > the start time {problem.start_time!r} s")
    max_wall = option("max-wall-time", args.max_wall_time, pf.positive)
    stop_time = problem.stop_time or default_stop_time(solve_problem(problem), problem.start_time)
    columns = [f"plant.{v}" for v in PLANT_OUTPUTS] + [f"controller.{v}" for v in CONTROLLER_OUTPUTS]
    stop = StopRequest()
    with OutputFolder(args.out) as out, stop_on_signals(stop):  # --out checked and locked before the run
        fmus = ensure_fmus(args.fmu_dir)
        steps = (stop_time - problem.start_time) / problem.step
        estimate("simulate", steps, len(columns), out.path, STEPS_PER_S)
        progress = progress_bar(sys.stderr.isatty() and steps > 20_000, problem.start_time, stop_time)
        csv = CsvSink(out.file("results.csv"), columns)
        sink = Notify(csv, Watch("simulate", problem.start_time, stop_time, problem.step, progress, max_wall))
        try:
            sim = simulate_problem(problem, fmus, stop_time=stop_time, max_wall_time=max_wall, sink=sink,
                                   keep_samples=False, stop=stop)
            failure = None
        except ConfigurationError as err:  # the master refused an option (a time grid doubles cannot write)
            raise ProblemError(MASTER_OPTION.get(err.field, err.field), err.value, err.allowed) from err
        except MasterError as err:
            sim, failure = getattr(err, "run", None), err
            if sim is None:
                raise
        finally:
            if progress is not None:
                progress.bar.close()
        if failure is not None and output_error(failure) is not None:
            raise output_error(failure)  # the disk is full: the earlier results stay as they were
        csv.close()
        if stop.requested and failure is not None and failure.status == "interrupted":
            sim.summary["message"] = str(failure)
        with writing(out):
            written = sim.write(out.staging, results=False)
        names = ["results.csv", "events.csv", "summary.json"]
        picture_note = None
        if (args.plot or args.animate) and not stop.requested:
            from fmpy.util import read_csv

            try:
                with writing(out):
                    pictures = sim.pictures(out.staging, animate=args.animate,
                                            samples=read_csv(written["results"]), should_stop=lambda: stop.requested)
                names += [p.name for p in pictures.values()]
            except Exception as err:
                if failure is None:
                    raise
                picture_note = f"no pictures: {' '.join(str(err).split())}"  # the run's failure is the message
        with writing(out):
            published = out.publish(names, known=OUTPUT_NAMES)
    paths = {PATH_LABEL.get(name, name): published[name] for name in names}  # in the order they were made
    paper = PAPER if args.file is None else None
    print(simulation_table(sim.summary, paper=paper, paths=paths))
    last_t = sim.result.last_time
    if stop.requested and failure is None:  # the run was complete; the pictures were cut short
        cut = ", not every picture was written" if args.plot or args.animate else ""
        print(f"acrobat simulate: stopped by {stop.reason} after the run completed; the results are in "
              f"{args.out}{cut}", file=sys.stderr, flush=True)
        return EXIT_SIGNAL.get(stop.reason, EXIT_FAILED)
    if stop.requested:
        return interrupted("simulate", stop.reason, last_t, stop_time, args.out)
    if failure is not None:
        note = f"; {picture_note}" if picture_note else ""
        raise RuntimeError(f"the co-simulation stopped: {failure} (results up to t = {plain(last_t)} s are in "
                           f"{args.out}{note})")
    return EXIT_OK
