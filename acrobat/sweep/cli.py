"""``acrobat sweep``: parse, call the engine, write runs.parquet and summary.json. Registered in
:mod:`acrobat.cli` by :func:`add_parser` (its ``run`` is :func:`run`)."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..commands._common import EXIT_FAILED, EXIT_OK, add_debug
from ..problem import ProblemError

__all__ = ["NAME", "add_parser", "run"]

NAME = "sweep"
#: every file ``acrobat sweep`` may publish into its output folder (an earlier sweep's extra pictures go)
OUTPUT_NAMES = ("runs.parquet", "summary.json", "distribution.png", "by_parameter.png", "map.png", "region.png")


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        NAME,
        help="run a Monte Carlo or grid study of the co-simulation (or of the closed form) on Dask",
        description="Run every run of SWEEPFILE (a base problem and what varies; docs/sweeps.md) on a Dask cluster: "
        "a local one (one worker process per core) or --scheduler's. Rows go to DIR/parts as chunks finish; at the "
        "end DIR/runs.parquet (a row per run) and DIR/summary.json. --resume finishes an interrupted sweep without "
        "redoing a run; --run ID runs one row again here.",
    )
    p.add_argument("sweep", metavar="SWEEPFILE", type=Path, help="the TOML sweep file")
    p.add_argument("--out", metavar="DIR", type=Path, help="output folder (default: sweep)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler (tcp://HOST:PORT) instead of a "
                   "local cluster")
    p.add_argument("--workers", metavar="N", help="worker processes of the local cluster (default: one per core); with "
                   "--scheduler, wait for N workers")
    p.add_argument("--resume", action="store_true", help="finish the sweep in DIR: the chunks on disk are not run again")
    p.add_argument("--plot", action="store_true", help="also write the pictures (distribution, by parameter, 2-D maps)")
    p.add_argument("--run", dest="run_id", metavar="ID", help="run row ID alone in this process and print it (nothing is written to DIR)")
    p.add_argument("--problem-out", metavar="FILE", type=Path, help="with --run: write the row's problem as a problem file")
    p.add_argument("--json", action="store_true", help="with --run: print the row as one JSON object")
    p.add_argument("--fmu-dir", metavar="DIR", type=Path, default=Path("build", "fmus"),
                   help="where the FMUs are (built if stale; default build/fmus)")
    add_debug(p)
    p.set_defaults(run=run)
    return p


def _whole(option: str, raw: str | None, low: int, high: int | None = None) -> int | None:
    if raw is None:
        return None
    try:
        value = int(raw, 10)
    except ValueError:
        value = None
    if value is None or value < low or (high is not None and value > high):
        allowed = f"a whole number in [{low}, {high}]" if high is not None else f"a whole number >= {low}"
        raise ProblemError(option, raw, f"must be {allowed}")
    return value


def run(args: argparse.Namespace) -> int:
    from .spec import load_sweep

    spec = load_sweep(args.sweep)
    workers = _whole("--workers", args.workers, 1, 4096)
    if args.run_id is not None:
        given = {"--out": args.out, "--scheduler": args.scheduler, "--workers": args.workers,
                 "--resume": args.resume or None, "--plot": args.plot or None}
        for option, value in given.items():
            if value is not None:  # --run writes nothing into a folder and uses no cluster
                raise ProblemError(option, str(value), "does not go with --run ID (one row, here, printed)")
        return _run_one(args, spec)
    args.out = args.out if args.out is not None else Path("sweep")
    if args.problem_out is not None or args.json:
        raise ProblemError("--problem-out" if args.problem_out is not None else "--json", "given", "goes with --run ID")
    return _run_sweep(args, spec, workers)


def _fmus(args, spec):
    from ..simulation import ensure_fmus
    from .work import bundle_fmus

    return bundle_fmus(ensure_fmus(args.fmu_dir)) if spec.kind == "cosim" else None


def _run_one(args, spec) -> int:
    from .runs import problem_toml, run_document
    from .store import PartStore
    from .work import run_chunk

    run_id = _whole("--run", args.run_id, 0, spec.runs - 1)
    if spec.kind == "closed_form":  # the row's own chunk: the same arrays as the sweep solved
        start, stop = PartStore(Path("."), spec).chunk_range(run_id // spec.chunk_size)
    else:
        start, stop = run_id, run_id + 1
    row = {name: _plain(value) for name, value in run_chunk(spec, _fmus(args, spec), start, stop).to_pylist()[run_id - start].items()}
    if args.problem_out is not None:
        from ..output import check_out_dir

        check_out_dir(args.problem_out.parent if str(args.problem_out.parent) else Path("."), "--problem-out")
        doc = run_document(spec, {name: row[name] for name in spec.columns})
        args.problem_out.write_text(f"# run {run_id} of {spec.source}\n" + problem_toml(doc))
    if args.json:
        print(json.dumps(row, allow_nan=False))
    else:
        width = max(len(k) for k in row)
        for key, value in row.items():
            print(f"{key:<{width}}  {value}")
        if args.problem_out is not None:
            print(f"{'problem':<{width}}  {args.problem_out}")
    return EXIT_OK if row["status"] == "ok" else EXIT_FAILED


def _plain(value):
    import math

    import numpy as np

    if isinstance(value, np.ndarray):
        return [float(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, tuple):
        return list(value)
    return value


def _run_sweep(args, spec, workers) -> int:
    import cosim

    from ..output import EXIT_SIGNAL, OutputFolder, stop_on_signals
    from .engine import Engine, SchedulerLost
    from .store import PartStore

    stop = cosim.StopRequest()
    with OutputFolder(args.out) as folder, stop_on_signals(stop):
        store = PartStore(folder.path, spec)
        if args.resume and store.complete_before() and (folder.path / "runs.parquet").is_file():
            print(f"acrobat sweep: the sweep in {args.out} is complete ({spec.runs} runs); nothing to run",
                  file=sys.stderr)
            names = _pictures(folder, spec) if args.plot else []  # --plot: from the runs on disk
            return _report(json.loads((folder.path / "summary.json").read_text()),
                           {name: args.out / name for name in names})
        done = store.open(args.resume)
        todo = [c for c in range(store.n_chunks) if c not in done]
        before = sum(b - a for a, b in map(store.chunk_range, done))
        bundle = _fmus(args, spec)
        bar = _bar(spec.runs, before)
        failed = [0]

        def on_chunk(rows: int, bad: int) -> None:
            failed[0] += bad
            if bar is not None:
                bar.set_postfix_str(f"failed {failed[0]}", refresh=False)
                bar.update(rows)

        try:
            with Engine(args.scheduler, workers) as engine:
                progress = engine.run(spec, store, todo, bundle, stop, on_chunk) if todo else None
                n_workers = progress.workers if progress is not None else engine.workers()
                described = engine.description
        except SchedulerLost as err:
            print(f"acrobat sweep: error: {err}; {store.runs_on_disk()} of {spec.runs} runs are on disk in "
                  f"{store.parts}; run the same command with --resume when it is back", file=sys.stderr, flush=True)
            return EXIT_FAILED
        finally:
            if bar is not None:
                bar.close()
        if stop.requested:
            on_disk = store.runs_on_disk()  # the local workers finish the chunks they hold as they stop
            print(f"acrobat sweep: interrupted by {stop.reason}: {on_disk} of {spec.runs} runs are on disk in "
                  f"{store.parts}; run the same command with --resume to finish", file=sys.stderr, flush=True)
            return EXIT_SIGNAL.get(stop.reason, EXIT_FAILED)
        names = _publish(folder, store, spec, described, n_workers, progress, args.plot)
    summary = json.loads((args.out / "summary.json").read_text())
    return _report(summary, {name: args.out / name for name in names})


def _summary_columns(path, spec):
    """The columns of runs.parquet that the summary and the pictures read (not the counters: 10^7 rows
    stay small)."""
    import pyarrow.parquet as pq

    needed = ["run", *spec.columns, "status", "message", "case", "k_shift", "T", "arrival_error"]
    return pq.read_table(path, columns=needed)


def _publish(folder, store, spec, engine: str, workers: int, progress, plot: bool) -> list[str]:
    from .summary import summarize_runs

    store.merge(folder.file("runs.parquet"))
    table = _summary_columns(folder.file("runs.parquet"), spec)
    wall = progress.wall_time_s if progress is not None else 0.0
    summary = summarize_runs(table, spec, engine=engine, workers=workers, wall_time_s=wall)
    folder.file("summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    names = ["runs.parquet", "summary.json"]
    if plot:
        from .plots import sweep_pictures

        names += [p.name for p in sweep_pictures(table, spec, folder.staging)]
    folder.publish(names, known=OUTPUT_NAMES)
    store.finish()
    return names


def _pictures(folder, spec) -> list[str]:
    """The pictures of a finished sweep, drawn from its ``runs.parquet``."""
    from .plots import sweep_pictures

    table = _summary_columns(folder.path / "runs.parquet", spec)
    names = [p.name for p in sweep_pictures(table, spec, folder.staging)]
    folder.publish(names)  # beside the runs and the summary, which stay
    return names


def _report(summary: dict, paths: dict) -> int:
    statuses = ", ".join(f"{n} {s}" for s, n in summary["by_status"].items())
    line = f"{summary['runs']} runs ({statuses}) on {summary['workers']} workers in {summary['wall_time_s']:.2f} s"
    print(line)
    for key in ("arrival_error", "T"):
        s = summary[key]
        if s["count"]:
            print(f"{key}: p50 {s['p50']:.6g}, p90 {s['p90']:.6g}, p99 {s['p99']:.6g}, max {s['max']:.6g} "
                  f"({s['count']} runs)")
    for name, path in paths.items():
        print(f"{name.rsplit('.', 1)[0]}: {path}")
    return EXIT_OK


def _bar(total: int, initial: int):
    """A tqdm bar on stderr (runs done, failed, runs/s, ETA) when stderr is a terminal; None otherwise."""
    if not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="run", file=sys.stderr, mininterval=0.5, smoothing=0.1,
                dynamic_ncols=True)
