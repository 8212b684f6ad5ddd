"""Endurance and concurrency of the acrobat co-simulation (controller FMU + plant FMU under cosim).

The issue: 1,000 co-simulations of the diver in one process with no crash, no growth of
``sys.path`` / ``sys.modules`` per run, resident memory growth under 50 MB in all; bit-identical
results across repeated runs and across processes; several co-simulations at once (threads in
one process, separate processes) equal to one at a time. The loop and the concurrent runs are the
functions of ``bench/bench_endurance.py`` (the benchmark runs the full 1000; here ``RUNS``).

References and bounds:

- ``RUNS = 200`` runs in a fresh spawned process (leaks measured without pytest's history). RSS
  from ``/proc/self/statm`` after a ``gc.collect()``, from the end of run 1 on. Measured here
  (2 shared cores): about 1.5 MB in the first ~10 runs (allocator and caches warming up), then a
  slope of about 5-11 KB/run. ``PER_RUN_KB = 25``: bound on the slope over the second half of
  the runs (before the pythonfmu work-around in fmu_src/acrobat_fmu_workarounds.py it was 45-56 KB/run;
  the issue's 50 MB / 1000 runs is 50 KB/run). ``TOTAL_MB = 50`` (the issue): growth measured
  over RUNS runs plus that slope for the remaining runs up to 1000.
- ``sys.path`` and ``sys.modules``: exactly the counts after run 1, at every later run (the issue).
- Bit-identical: ``samples.tobytes()`` (every field of every row of the structured array) equal,
  or the sha256 of those bytes across processes.
- Live slave classes: pythonfmu re-runs the controller's slave script at every instantiation; with
  the work-around exactly one ``AcrobatController`` class stays alive and the reference count of
  the script module's globals does not move (too few would free the globals: segfault; too many is
  a leak). The plant is compiled C and has no Python class.
- The paper's printed diver numbers (section III-B, 4 decimals): ``T = 1.1878`` s, one switch at
  ``0.5939`` s; ``PAPER_TOL = 1e-4`` (rounding of the printed values).
"""
from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

import pytest

from fmu_fixtures import built_fmus  # noqa: F401  (fixture)

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT / "bench") not in sys.path:  # spawned children get this sys.path too
    sys.path.insert(0, str(ROOT / "bench"))

import bench_endurance as be  # noqa: E402

from acrobat.problem import diver_problem  # noqa: E402
from acrobat.simulation import PAPER, simulate_problem  # noqa: E402

RUNS = 200
PER_RUN_KB = 25.0
TOTAL_MB = 50.0
PAPER_TOL = 1e-4
CHILD_TIMEOUT = 300.0  # s: a hung child fails the test instead of the CI job


@pytest.fixture(scope="module")
def fmus(built_fmus):  # noqa: F811
    return {k: str(v) for k, v in built_fmus.items()}


@pytest.fixture(scope="module")
def reference(fmus):
    """The diver run once in this (pytest's) process, per mode: the across-processes reference."""
    return {mode: be.digest(simulate_problem(diver_problem(), fmus, mode=mode).result.samples)
            for mode in ("schedule", "feedback")}


def test_endurance_loop_in_a_clean_process(fmus, reference):
    e = be.in_child(be.endurance, fmus, RUNS, "schedule", 20, None, timeout=CHILD_TIMEOUT)
    assert e["runs"] == RUNS
    assert e["mismatching_runs"] == [], "runs whose samples differ from run 1"
    assert e["digest"] == reference["schedule"], "the child process's result differs from this process's"
    for key in ("sys_path", "sys_modules"):
        counts = e[key]
        assert counts["max"] == counts["end"] == counts["after_first"], f"{key} grew: {counts}"
    slope = e["slope_second_half_KB"]
    total = e["growth_MB"] + max(0.0, slope) * (1000 - RUNS) / 1e3
    assert slope < PER_RUN_KB, f"RSS grows {slope:.1f} KB/run (trace {e['trace']})"
    assert total < TOTAL_MB, f"RSS growth for 1000 runs ~ {total:.1f} MB (trace {e['trace']})"
    assert e["leak_probe_end"]["slave_classes"] == {"AcrobatController": 1}
    assert e["leak_probe_end"]["globals_refcounts"] == e["leak_probe_after_first"]["globals_refcounts"]
    assert len(e["extraction_dirs"]) == 2, "each FMU extracted once per process"
    assert e["cwd_unchanged"]
    s = e["summary"]
    assert s["switch_times"] == pytest.approx(PAPER["switch_times"], abs=PAPER_TOL)
    assert s["arrival_time"] == pytest.approx(PAPER["T"], abs=PAPER_TOL)


@pytest.mark.parametrize("mode, threads, runs", [("schedule", 3, 2), ("feedback", 2, 2)])
def test_threads_at_once_equal_one_at_a_time(fmus, reference, mode, threads, runs):
    """Threads started together in a fresh process (so the very first instantiations race too)."""
    t = be.in_child(be.threaded, fmus, threads, runs, mode, timeout=CHILD_TIMEOUT)
    assert t["hung"] == [] and t["errors"] == []
    assert t["samples_differ"] == [], "(thread, run) whose samples differ from a run alone"
    assert t["digest"] == reference[mode]
    # each unit got its own messages, no other run's (fmpy's logger proxy has one global target)
    assert any("ARRIVED" in line for line in t["reference_logs"]["controller"])
    assert t["logs_differ"] == []
    assert t["cwd_unchanged"], "fmpy's chdir around dlopen raced between threads"


def test_processes_at_once_equal_one_at_a_time(fmus, reference):
    p = be.in_processes(fmus, 3, ("schedule", "feedback"))
    assert len({r["pid"] for r in p["results"]}) == 3
    for r in p["results"]:
        assert r["schedule"] == reference["schedule"]
        assert r["feedback"] == reference["feedback"]


def test_extraction_is_shared_refreshed_when_the_file_changes_and_cleared(fmus, reference, tmp_path):
    from cosim import ConfigurationError
    from cosim import fmu as cosim_fmu

    copies = {k: str(shutil.copy2(v, tmp_path / Path(v).name)) for k, v in fmus.items()}

    def run():
        return be.digest(simulate_problem(diver_problem(), copies).result.samples)

    def folders():
        return {str(p.path): p.unzipdir for p in cosim_fmu._CACHE.values() if str(p.path) in copies.values()}

    assert run() == reference["schedule"]
    first = folders()
    assert len(first) == 2 and all(os.path.isdir(d) for d in first.values())
    assert run() == reference["schedule"] and folders() == first  # no new extraction
    # a rewritten file (new mtime and inode) is checked and extracted again
    plant = copies["AcrobatPlant"]
    data = Path(plant).read_bytes()
    os.remove(plant)
    Path(plant).write_bytes(data)
    assert run() == reference["schedule"]
    assert folders()[plant] != first[plant]
    assert not os.path.exists(first[plant]), "the older version's folder is removed"
    # ... and a damaged one is refused, not run from the old folder
    os.remove(plant)
    Path(plant).write_bytes(data[: len(data) // 2])
    with pytest.raises(ConfigurationError, match="AcrobatPlant.fmu"):
        run()
    Path(plant).write_bytes(data)
    cached = list(folders().values())
    cosim_fmu.clear_cache()
    assert not any(os.path.exists(d) for d in cached)
    assert run() == reference["schedule"]


def test_a_forked_child_leaves_the_parents_extraction_alone(fmus, reference):
    """The folders are removed at interpreter exit by the process that extracted them only."""
    import subprocess

    from cosim import fmu as cosim_fmu

    assert be.digest(simulate_problem(diver_problem(), fmus).result.samples) == reference["schedule"]
    folders = [p.unzipdir for p in cosim_fmu._CACHE.values() if p.unzipdir]
    assert folders
    pid = os.fork()
    if pid == 0:  # child: what cosim registers with atexit (only that: other handlers are pytest's)
        try:
            cosim_fmu.clear_cache(only_own=True)
        finally:
            os._exit(0)
    assert os.waitpid(pid, 0)[1] == 0
    assert all(os.path.isdir(d) for d in folders)
    # and a process that extracted its folders removes them when it exits
    code = ("import sys; sys.path[:0] = %r; from acrobat.problem import diver_problem; "
            "from acrobat.simulation import simulate_problem; from cosim import fmu; "
            "simulate_problem(diver_problem(), %r); print(*[p.unzipdir for p in fmu._CACHE.values()])"
            % ([str(ROOT)], fmus))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=CHILD_TIMEOUT)
    assert out.returncode == 0, out.stderr[-2000:]
    child_folders = out.stdout.split()
    assert len(child_folders) == 2 and not any(os.path.exists(d) for d in child_folders)


def test_at_most_max_prepared_files_stay_extracted(fmus, reference, tmp_path, monkeypatch):
    from cosim import fmu as cosim_fmu

    cosim_fmu.clear_cache()
    monkeypatch.setattr(cosim_fmu, "MAX_PREPARED", 2)
    seen = []
    for k in range(3):  # three copies of the pair in three folders: six files
        folder = tmp_path / f"copy{k}"
        folder.mkdir()
        copies = {n: str(shutil.copy2(v, folder / Path(v).name)) for n, v in fmus.items()}
        assert be.digest(simulate_problem(diver_problem(), copies).result.samples) == reference["schedule"]
        seen += [p.unzipdir for p in cosim_fmu._CACHE.values()]
        assert len(cosim_fmu._CACHE) <= 2
    live = {p.unzipdir for p in cosim_fmu._CACHE.values()}
    assert len(live) == 2 and all(os.path.isdir(d) for d in live)
    assert not any(os.path.exists(d) for d in set(seen) - live), "evicted folders are removed"
