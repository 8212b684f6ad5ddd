"""How fast is ``acrobat sweep``? Runs/s of diver co-simulations and closed-form states, in one table.

    python bench/bench_sweep.py [--runs 1000] [--states 1000000] [--fmu-dir build/fmus] [--json FILE]

The cosim runs are the paper's diver (section III-B) at the problem's 10 ms step, event master,
the plant's M drawn around 30 kg (``relative_normal = 0.05``), one sweep file for every row:

* serial loop: ``acrobat.simulation.simulate_problem`` once per run in this process, as a user's
  own loop would (each run loads and instantiates both FMUs);
* serial, instances reused: the same runs through ``acrobat.sweep.work.run_chunk`` in this process
  (``cosim.reuse_instances``: fmi2Reset instead of a new instance), the cost of a run on a worker;
* multiprocessing.Pool(2): the serial loop's function over the runs on two processes;
* dask, 1 and 2 workers: the whole engine (a LocalCluster, chunks as tasks, a Parquet part per
  chunk), timed from the first task to the last part on disk (the cluster's start is printed apart).

The engine's own cost per run is measured on the sweep itself: (workers x the sweep's wall time -
the sum of the runs' own wall times, each row's ``wall_time_s``) / runs, i.e. everything a worker's
core spends outside the runs (task dispatch, the spec and FMUs arriving, the table and its Parquet
part, idle gaps). The difference (dask 1 worker per run) - (serial, reused, per run) is printed
too; it compares other runs measured at another moment, so the machine's drift enters it. The
closed_form row times 10^6 states on 2 workers, from the first task to runs.parquet written.
Every row is measured ``--repeat`` times, interleaved, and the best kept (the load of a shared
machine drifts between rows). Prints the table (ratios against the serial loop of the same process); asserts nothing: timings on
a shared 2-core machine are not a test. docs/sweeps.md quotes a run of it.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

DIVER = ROOT / "examples" / "diver.toml"


def cosim_sweep(folder: Path, runs: int, chunk: int = 50) -> Path:
    path = folder / "bench_cosim.toml"
    path.write_text(f'problem = "{DIVER}"\n[sweep]\nsamples = {runs}\nseed = 1\nchunk = {chunk}\n'
                    '[vary]\n"plant_body.M" = { relative_normal = 0.05 }\n')
    return path


def closed_form_sweep(folder: Path, states: int) -> Path:
    path = folder / "bench_closed_form.toml"
    side = int(round(states ** 0.5))
    path.write_text(f'problem = "{DIVER}"\n[sweep]\nkind = "closed_form"\nchunk = {states // 8}\n[vary]\n'
                    f'"motion.q0[0]" = {{ grid = [-3.0, 3.0, {side}] }}\n"motion.q0[1]" = {{ grid = [-6.0, 6.0, {side}] }}\n')
    return path


_POOL_STATE: dict = {}


def _pool_init(sweep: str, fmus: dict) -> None:
    from acrobat.sweep.spec import load_sweep

    _POOL_STATE.update(spec=load_sweep(sweep), fmus=fmus)


def _plain_run(run: int) -> float:
    """One run as a user's loop makes it: a new problem, simulate_problem, the arrival error."""
    from acrobat.simulation import simulate_problem
    from acrobat.sweep.runs import run_problem, run_values

    spec = _POOL_STATE["spec"]
    result = simulate_problem(run_problem(spec, run_values(spec, run)), _POOL_STATE["fmus"], keep_samples=False)
    return result.summary["arrival_error"]


def serial_loop(sweep: Path, fmus: dict, runs: int) -> dict:
    import cosim

    cosim.reuse_instances(False)  # a user's loop: a new instance every run (serial_reused turns reuse on)
    _pool_init(str(sweep), fmus)
    _plain_run(0)
    t, cpu = time.perf_counter(), time.process_time()
    for r in range(runs):
        _plain_run(r)
    return {"runs_per_s": runs / (time.perf_counter() - t), "cpu_per_run_s": (time.process_time() - cpu) / runs}


def serial_reused(sweep: Path, fmus: dict, runs: int) -> float:
    from acrobat.sweep.spec import load_sweep
    from acrobat.sweep.work import bundle_fmus, run_chunk

    spec, bundle = load_sweep(sweep), bundle_fmus(fmus)
    run_chunk(spec, bundle, 0, 1)  # the FMUs written, the instances made once
    t, cpu = time.perf_counter(), time.process_time()
    for start in range(0, runs, 50):
        run_chunk(spec, bundle, start, min(start + 50, runs))
    return {"runs_per_s": runs / (time.perf_counter() - t), "cpu_per_run_s": (time.process_time() - cpu) / runs}


def pool(sweep: Path, fmus: dict, runs: int, processes: int = 2) -> float:
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(processes, initializer=_pool_init, initargs=(str(sweep), fmus)) as p:
        p.map(_plain_run, range(processes))  # the processes up and warm
        t = time.perf_counter()
        p.map(_plain_run, range(runs), chunksize=10)
        return runs / (time.perf_counter() - t)


def engine(sweep: Path, fmus: dict | None, workers: int, merge: bool = False) -> dict:
    """The engine on a LocalCluster of ``workers``: runs/s from the first task to the last part."""
    from acrobat.sweep.engine import Engine
    from acrobat.sweep.spec import load_sweep
    from acrobat.sweep.store import PartStore
    from acrobat.sweep.work import bundle_fmus

    import pyarrow.parquet as pq

    import cosim

    spec = load_sweep(sweep)
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as out:
        store = PartStore(Path(out), spec)
        store.open(resume=False)
        t0 = time.perf_counter()
        with Engine(None, workers) as eng:
            started = time.perf_counter() - t0
            bundle = bundle_fmus(fmus) if fmus else None
            if bundle is not None:  # every worker's FMUs written and instances made before the clock starts
                from acrobat.sweep.work import run_chunk

                spec_one = spec
                eng.client.run(run_chunk, spec_one, bundle, 0, 1)
            cpu_workers = eng.client.run(time.process_time)
            t, cpu = time.perf_counter(), time.process_time()
            progress = eng.run(spec, store, list(range(store.n_chunks)), bundle, cosim.StopRequest())
            ran = time.perf_counter() - t
            cpu_here = time.process_time() - cpu  # this process: the client and the local scheduler
            after = eng.client.run(time.process_time)
            cpu_work = sum(after[w] - cpu_workers[w] for w in after)
            parts = list(store.parts.glob("chunk-*.parquet"))
            part_bytes = sum(f.stat().st_size for f in parts)
            # the runs' own wall time (each row's wall_time_s: problem, co-simulation, summary)
            inside = sum(float(pq.read_table(f, columns=["wall_time_s"]).column(0).to_numpy().sum()) for f in parts)
            if merge:
                store.merge(Path(out) / "runs.parquet")
            total = time.perf_counter() - t
    done = max(progress.done, 1)
    return {"workers": progress.workers, "runs": progress.done, "cluster_start_s": started, "run_s": ran,
            "run_wall_per_run_s": inside / done, "outside_runs_per_run_s": (ran * progress.workers - inside) / done,
            "with_output_s": total, "runs_per_s": progress.done / ran, "failed": progress.failed,
            "part_bytes_per_run": part_bytes / max(progress.done, 1), "chunks": store.n_chunks,
            "cpu_per_run_s": (cpu_work + cpu_here) / max(progress.done, 1),
            "worker_cpu_per_run_s": cpu_work / max(progress.done, 1)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=1000, help="cosim runs per engine row (default 1000)")
    parser.add_argument("--states", type=int, default=1_000_000, help="closed-form states (default 10^6)")
    parser.add_argument("--fmu-dir", type=Path, default=ROOT / "build" / "fmus")
    parser.add_argument("--repeat", type=int, default=2, help="rounds of every row, the best kept (default 2)")
    parser.add_argument("--json", type=Path, help="also write the numbers here")
    args = parser.parse_args(argv)

    from acrobat.simulation import ensure_fmus

    fmus = {k: str(v) for k, v in ensure_fmus(args.fmu_dir).items()}
    folder = Path(tempfile.mkdtemp(prefix="bench_sweep_files_"))
    sweep = cosim_sweep(folder, args.runs)
    small = max(100, args.runs // 3)
    rows: dict[str, float] = {}
    runs: dict[str, dict] = {}
    for _ in range(args.repeat):  # interleaved, the best of each kept: the load of a shared machine drifts
        for name, measure in (("serial loop", lambda: serial_loop(sweep, fmus, small)),
                              ("serial, instances reused", lambda: serial_reused(sweep, fmus, small)),
                              ("multiprocessing.Pool(2)", lambda: pool(sweep, fmus, small)),
                              ("dask, 1 worker", lambda: engine(sweep, fmus, 1)),
                              ("dask, 2 workers", lambda: engine(sweep, fmus, 2))):
            got = measure()
            got = got if isinstance(got, dict) else {"runs_per_s": got}
            if got["runs_per_s"] > rows.get(name, 0.0):
                rows[name], runs[name] = got["runs_per_s"], got
    one, two = runs["dask, 1 worker"], runs["dask, 2 workers"]
    base = rows["serial loop"]
    print(f"diver co-simulations at 10 ms steps ({os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}; "
          f"{small} runs serial and Pool, {args.runs} on dask; best of {args.repeat} interleaved rounds)")
    print(f"{'':28s} {'runs/s':>9s} {'x serial loop':>14s} {'CPU ms/run':>11s}")
    for name, rate in rows.items():
        cpu = runs[name].get("cpu_per_run_s")
        print(f"{name:28s} {rate:9.1f} {rate / base:14.2f} {'-' if cpu is None else f'{cpu * 1e3:.2f}':>11s}")
    per_run = 1.0 / rows["serial, instances reused"]
    overhead = 1.0 / rows["dask, 1 worker"] - per_run
    cpu_run = runs["serial, instances reused"]["cpu_per_run_s"]
    cpu_engine = one["cpu_per_run_s"] - cpu_run
    print(f"CPU per run (the machine's load does not count): a worker's run {one['worker_cpu_per_run_s'] * 1e3:.2f} ms "
          f"(= {1.0 / one['worker_cpu_per_run_s']:.0f} runs/s on a core of its own); the engine's own CPU per run "
          f"(workers + client + scheduler - serial reused) {cpu_engine * 1e3:.2f} ms = {100 * cpu_engine / cpu_run:.1f} % "
          f"of a run")
    print(f"speed-up 1 -> 2 workers: {two['runs_per_s'] / one['runs_per_s']:.2f}x; "
          f"cluster start {one['cluster_start_s']:.1f} s (1 worker), {two['cluster_start_s']:.1f} s (2 workers)")
    for row in (one, two):
        own, run = row["outside_runs_per_run_s"], row["run_wall_per_run_s"]
        print(f"engine's own cost per run, {row['workers']} worker{'s' if row['workers'] > 1 else ''} (workers x wall "
              f"- the runs' own wall time, same sweep): {own * 1e3:.2f} ms = {100 * own / run:.1f} % of a run "
              f"({run * 1e3:.2f} ms in a worker)")
    print(f"dask 1 worker against serial reused (other runs, measured at another moment): "
          f"{overhead * 1e3:+.2f} ms per run = {100 * overhead / per_run:+.1f} %")
    cf = max((engine(closed_form_sweep(folder, args.states), None, 2, merge=True) for _ in range(args.repeat)),
             key=lambda r: -r["with_output_s"])
    print(f"closed_form: {cf['runs']} states on {cf['workers']} workers: {cf['run_s']:.2f} s to the last part, "
          f"{cf['with_output_s']:.2f} s with runs.parquet written ({cf['runs'] / cf['with_output_s']:,.0f} states/s); "
          f"cluster start {cf['cluster_start_s']:.1f} s")
    print(f"result bytes per run (Parquet parts): cosim {two['part_bytes_per_run']:.0f} B ({two['chunks']} chunks of "
          f"50), closed_form {cf['part_bytes_per_run']:.1f} B")
    numbers = {"cosim": rows, "details": runs, "dask_1": one, "dask_2": two, "closed_form": cf, "per_run_s": per_run,
               "engine_overhead_s": overhead}
    if args.json:
        args.json.write_text(json.dumps(numbers, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
