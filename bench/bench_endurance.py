"""Endurance and concurrency of the acrobat co-simulation: many runs of the paper's diver.

    python bench/bench_endurance.py [--runs 1000] [--mode schedule|feedback] [--fmu-dir build/fmus]
                                    [--threads 2] [--processes 2] [--json]

One process runs the diver (controller FMU + plant FMU under :mod:`cosim`, event master, the
problem's 10 ms step) ``--runs`` times, each run's samples compared bit for bit with the first
run's, and prints runs per second, the resident memory (RSS, ``/proc/self/statm``) after the
first run and its growth per run and in all (also extrapolated to 1000 runs), and ``len(sys.path)``
/ ``len(sys.modules)`` after the first and the last run. Then the same runs in ``--threads`` threads
of one process and in ``--processes`` spawned processes, compared with a run done alone.

A change that slows the runs or leaks per run shows in these numbers; tests/test_endurance.py runs
the same functions with a smaller count and asserts the bounds of the issue (growth under 50 MB
for 1000 runs, no growth of sys.path / sys.modules, bit-identical results).
"""
from __future__ import annotations

import argparse
import gc
import hashlib
import json
import multiprocessing
import os
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

_PAGE = os.sysconf("SC_PAGE_SIZE")
SLAVE_CLASSES = ("AcrobatController",)  # the plant is compiled C: no Python class
SLAVE_MODULES = ("acrobat_controller_fmu",)


def rss_bytes() -> int:
    """Resident set size now (``/proc/self/statm``; ``ru_maxrss`` is a maximum, not the current size)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * _PAGE


def digest(samples) -> str:
    """sha256 of a result's structured array (every field, every row, bit for bit)."""
    return hashlib.sha256(samples.tobytes()).hexdigest()


def _problem():
    from acrobat.problem import diver_problem

    return diver_problem()


def one_run(fmus: dict, mode: str = "schedule", suffix: str = "", reverse: bool = False):
    """``(samples, logs)`` of one co-simulation of the diver, exactly as ``simulate_problem`` runs it
    (same system, step, events, record order), with the components named ``controller<suffix>`` and
    ``plant<suffix>`` so that runs side by side can be told apart; ``logs`` is each unit's log.
    ``reverse``: the plant listed (so instantiated) first, the same result."""
    from cosim import Component, Connection, Master, System

    from acrobat.problem import solve_problem
    from acrobat.simulation import CONTROLLER_OUTPUTS, PLANT_OUTPUTS, acrobat_system, default_stop_time

    problem = _problem()
    solution = solve_problem(problem)
    base = acrobat_system(problem, fmus, mode=mode)
    name = {"controller": f"controller{suffix}", "plant": f"plant{suffix}"}
    components = base.components[::-1] if reverse else base.components
    system = System(tuple(Component(name[c.name], c.fmu_path, dict(c.parameters)) for c in components),
                    tuple(Connection(name[c.src_comp], c.src_var, name[c.dst_comp], c.dst_var) for c in base.connections),
                    name="acrobat")
    ctrl, plant = name["controller"], name["plant"]
    master = Master(system, start_time=problem.start_time, stop_time=default_stop_time(solution, problem.start_time),
                    step_size=problem.step,
                    record=[f"{plant}.{v}" for v in PLANT_OUTPUTS] + [f"{ctrl}.{v}" for v in CONTROLLER_OUTPUTS],
                    events=True, time_event_outputs={ctrl: ["t_next_switch", "t_arrival"]},
                    state_event_outputs={ctrl: {"switching_function": +1}})
    result = master.run()
    return result.samples, {u.name.removesuffix(suffix) if suffix else u.name: list(u.log) for u in master.units}


def leak_probe() -> dict:
    """What pythonfmu's re-run of the slave scripts would leave behind: the number of live slave
    classes (1 each when nothing leaks) and the reference counts of the script modules' globals."""
    classes = {n: 0 for n in SLAVE_CLASSES}
    for obj in gc.get_objects():
        if isinstance(obj, type) and obj.__name__ in classes:
            classes[obj.__name__] += 1
    refs = {m: sys.getrefcount(sys.modules[m].__dict__) for m in SLAVE_MODULES if m in sys.modules}
    return {"slave_classes": classes, "globals_refcounts": refs}


def endurance(fmus: dict, runs: int, mode: str = "schedule", trace_points: int = 20,
              progress=None) -> dict:
    """``runs`` co-simulations of the diver through :func:`acrobat.simulation.simulate_problem` in
    this process; the numbers the benchmark prints and the test asserts (see the module docstring)."""
    from cosim import fmu as cosim_fmu

    from acrobat.simulation import simulate_problem

    problem = _problem()
    cwd = os.getcwd()
    t_first = time.perf_counter()
    first = simulate_problem(problem, fmus, mode=mode)
    t_first = time.perf_counter() - t_first
    ref = first.result.samples.tobytes()
    ref_summary = {k: first.summary[k] for k in ("arrival_time", "switch_times", "arrival_error", "steps", "rollbacks")}
    del first
    gc.collect()
    rss1 = rss_bytes()
    path1, mods1 = len(sys.path), len(sys.modules)
    probe1 = leak_probe()
    every = max(1, (runs - 1) // max(1, trace_points))
    trace = [(1, rss1)]
    mismatches, path_max, mods_max = [], path1, mods1
    unzipdirs = set()
    t0 = time.perf_counter()
    for i in range(2, runs + 1):
        run = simulate_problem(problem, fmus, mode=mode)
        if run.result.samples.tobytes() != ref:
            mismatches.append(i)
        path_max, mods_max = max(path_max, len(sys.path)), max(mods_max, len(sys.modules))
        del run
        if i % every == 0 or i == runs:
            unzipdirs.update(p.unzipdir for p in list(cosim_fmu._CACHE.values()) if p.unzipdir)
            gc.collect()
            trace.append((i, rss_bytes()))
            if progress is not None:
                progress(i, runs)
    seconds = time.perf_counter() - t0
    gc.collect()
    rss_end = rss_bytes()
    growth = rss_end - rss1
    per_run = growth / max(1, runs - 1)
    # least-squares slope over the second half of the trace (after allocator warm-up)
    half = trace[len(trace) // 2:]
    if len(half) >= 2:
        xs, ys = [x for x, _ in half], [y for _, y in half]
        mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
        den = sum((x - mx) ** 2 for x in xs)
        slope = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / den if den else 0.0
    else:
        slope = per_run
    return {
        "runs": runs,
        "mode": mode,
        "first_run_s": t_first,
        "seconds": seconds,
        "runs_per_s": (runs - 1) / seconds if seconds > 0 else float("inf"),
        "rss_after_first_MB": rss1 / 1e6,
        "rss_end_MB": rss_end / 1e6,
        "growth_MB": growth / 1e6,
        "growth_per_run_KB": per_run / 1e3,
        "slope_second_half_KB": slope / 1e3,
        "extrapolated_1000_MB": per_run * 999 / 1e6,
        "sys_path": {"after_first": path1, "max": path_max, "end": len(sys.path)},
        "sys_modules": {"after_first": mods1, "max": mods_max, "end": len(sys.modules)},
        "mismatching_runs": mismatches,
        "digest": hashlib.sha256(ref).hexdigest(),
        "summary": ref_summary,
        "cwd_unchanged": os.getcwd() == cwd,
        "extraction_dirs": sorted(unzipdirs),
        "leak_probe_after_first": probe1,
        "leak_probe_end": leak_probe(),
        "trace": [(i, r / 1e6) for i, r in trace],
    }


def threaded(fmus: dict, threads: int, runs_per_thread: int, mode: str = "schedule") -> dict:
    """``threads`` threads of this process each running ``runs_per_thread`` co-simulations at once
    (started together, before any run in this process when called first; odd threads instantiate
    the plant first, so both FMUs' first instantiations run at the same time), then one run alone;
    every run's samples and every unit's log compared with the lone run's."""
    cwd = os.getcwd()
    barrier = threading.Barrier(threads)
    out: dict[int, list] = {}

    def work(k: int) -> None:
        try:
            barrier.wait(60)
            out[k] = [one_run(fmus, mode, suffix=f"_{k}", reverse=k % 2 == 1) for _ in range(runs_per_thread)]
        except BaseException as e:  # reported, not swallowed: the caller asserts on it
            out[k] = [f"{type(e).__name__}: {e}"]

    ts = [threading.Thread(target=work, args=(k,), name=f"cosim-{k}") for k in range(threads)]
    t0 = time.perf_counter()
    for t in ts:
        t.start()
    for t in ts:
        t.join(300)
    seconds = time.perf_counter() - t0
    hung = [t.name for t in ts if t.is_alive()]
    cwd_after_threads = os.getcwd()
    t1 = time.perf_counter()
    ref_samples, ref_logs = one_run(fmus, mode)
    alone_s = time.perf_counter() - t1
    ref = ref_samples.tobytes()
    errors, samples_differ, logs_differ = [], [], []
    for k, runs in sorted(out.items()):
        for j, r in enumerate(runs):
            if isinstance(r, str):
                errors.append(f"thread {k}: {r}")
                continue
            samples, logs = r
            if samples.tobytes() != ref:
                samples_differ.append((k, j))
            if logs != ref_logs:
                logs_differ.append((k, j, logs))
    return {
        "threads": threads, "runs_per_thread": runs_per_thread, "mode": mode, "seconds": seconds,
        "runs_per_s": threads * runs_per_thread / seconds, "alone_s": alone_s, "hung": hung,
        "errors": errors, "samples_differ": samples_differ, "logs_differ": logs_differ[:3],
        "reference_logs": ref_logs, "cwd_unchanged": cwd_after_threads == cwd and os.getcwd() == cwd,
        "digest": hashlib.sha256(ref).hexdigest(),
    }


def process_run(args) -> dict:
    """One co-simulation in a (spawned) worker process: ``{mode: digest}`` and the process id."""
    fmus, modes = args
    return {"pid": os.getpid(), **{mode: digest(one_run(fmus, mode)[0]) for mode in modes}}


def in_processes(fmus: dict, processes: int, modes=("schedule",)) -> dict:
    """``processes`` spawned processes each running one co-simulation per mode at once."""
    ctx = multiprocessing.get_context("spawn")
    t0 = time.perf_counter()
    with ctx.Pool(processes) as pool:
        results = pool.map(process_run, [({k: str(v) for k, v in fmus.items()}, tuple(modes))] * processes)
    return {"processes": processes, "seconds": time.perf_counter() - t0, "results": results}


def print_progress(i: int, n: int) -> None:
    """``endurance(progress=...)`` for the command line: RSS about every 10 % of the runs, on stderr."""
    if (10 * i) // n != (10 * (i - max(1, (n - 1) // 20))) // n or i == n:
        print(f"  run {i}/{n}: RSS {rss_bytes() / 1e6:.1f} MB", file=sys.stderr, flush=True)


def _child(target, args, queue):  # pragma: no cover - runs in the spawned process
    try:
        queue.put(("ok", target(*args)))
    except BaseException as e:
        queue.put(("error", f"{type(e).__name__}: {e}"))


def in_child(target, *args, timeout: float = 600.0):
    """``target(*args)`` in a fresh spawned process (a clean interpreter: leaks and first-run effects
    measured without this process's history; a crash cannot take this process down). Returns its
    result; a crash or a hang raises RuntimeError naming the exit code."""
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=_child, args=(target, args, queue))
    proc.start()
    try:
        status, value = queue.get(timeout=timeout)
    except Exception:
        proc.kill()
        proc.join(10)
        raise RuntimeError(f"{target.__name__} in a child process gave no result within {timeout} s "
                           f"(exit code {proc.exitcode}: negative = killed by that signal, -11 segfault)") from None
    proc.join(60)
    if status != "ok":
        raise RuntimeError(f"{target.__name__} in a child process failed: {value}")
    return value


def _fmus(fmu_dir: str | None) -> dict:
    from acrobat.simulation import ensure_fmus

    return {k: str(v) for k, v in ensure_fmus(fmu_dir or ROOT / "build" / "fmus").items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000, help="co-simulations in one process (default 1000)")
    ap.add_argument("--mode", choices=("schedule", "feedback"), default="schedule")
    ap.add_argument("--fmu-dir", default=None, help="folder of the two FMUs (default build/fmus, built when stale)")
    ap.add_argument("--threads", type=int, default=2, help="threads running at once (0: skip)")
    ap.add_argument("--processes", type=int, default=2, help="spawned processes running at once (0: skip)")
    ap.add_argument("--json", action="store_true", help="print the numbers as one JSON object")
    a = ap.parse_args(argv)
    fmus = _fmus(a.fmu_dir)

    # the loop in a fresh process, so its memory is this loop's, not the threads' below
    e = in_child(endurance, fmus, a.runs, a.mode, 20, None if a.json else print_progress)
    report = {"endurance": e}
    if a.threads:
        report["threads"] = in_child(threaded, fmus, a.threads, max(1, min(10, a.runs // 100)), a.mode)
    if a.processes:
        report["processes"] = in_processes(fmus, a.processes, (a.mode,))
    if a.json:
        print(json.dumps(report, indent=2, default=str))
        return 0
    print(f"endurance: {e['runs']} runs of the diver ({e['mode']}, 10 ms, event master) in one process")
    print(f"  first run {e['first_run_s']:.3f} s; then {e['runs_per_s']:.1f} runs/s ({e['seconds']:.1f} s)")
    print(f"  RSS after run 1: {e['rss_after_first_MB']:.1f} MB; growth {e['growth_MB']:.2f} MB in all, "
          f"{e['growth_per_run_KB']:.1f} KB/run (second half {e['slope_second_half_KB']:.1f} KB/run), "
          f"{e['extrapolated_1000_MB']:.1f} MB per 1000 runs (bound 50 MB)")
    print(f"  sys.path {e['sys_path']}; sys.modules {e['sys_modules']}")
    print(f"  bit-identical to run 1: {'all' if not e['mismatching_runs'] else e['mismatching_runs'][:10]}; "
          f"live slave classes {e['leak_probe_end']['slave_classes']}; extraction folders {len(e['extraction_dirs'])}")
    if "threads" in report:
        t = report["threads"]
        ok = not (t["errors"] or t["samples_differ"] or t["logs_differ"] or t["hung"]) and t["cwd_unchanged"]
        print(f"threads: {t['threads']} x {t['runs_per_thread']} runs at once: {t['runs_per_s']:.1f} runs/s "
              f"({t['seconds']:.2f} s; one alone {t['alone_s']:.3f} s); same as alone: {'yes' if ok else t}")
    if "processes" in report:
        p = report["processes"]
        same = len({r[a.mode] for r in p["results"]} | {e["digest"]}) == 1
        print(f"processes: {p['processes']} spawned at once: {p['seconds']:.2f} s (incl. start-up); "
              f"same as the loop's run: {'yes' if same else p['results']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
