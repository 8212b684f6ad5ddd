"""Nothing lost, nothing silently wrong: results streamed to disk, signals, output folders as
transactions, limits at every door, through the command line as a user runs it (real child
processes, real signals, a real full disk on a small tmpfs).

Long runs: the diver at h = 1e-5 s (160,000 steps, several seconds); a signal is sent once the
run has streamed rows to its staging folder. Reference for the rows: the communication grid
t_n = t0 + n h from an integer counter (cosim.master), so the streamed times are checked against
it exactly, and fmpy's own CSV reader must read every file left behind.
"""
from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from waiting import wait_for

from cosim import Component, ConfigurationError, Connection, MasterError, System, simulate
from fmu_fixtures import built_fmus  # noqa: F401  (the acrobat FMUs, built once per process)
from master_test_fmus import build_test_fmu

ROOT = Path(__file__).resolve().parents[1]
FMU_SRC = Path(__file__).resolve().parent / "fmus"
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
LONG = ("--step", "1e-5")  # 160,000 steps of the diver: several seconds


@pytest.fixture(scope="module")
def test_fmus(tmp_path_factory) -> dict[str, Path]:
    dest = tmp_path_factory.mktemp("output_fmus")
    scripts = {"integrator": "cosim_test_integrator.py", "gain": "cosim_test_gain.py",
               "faults": "cosim_test_faults.py"}
    return {key: build_test_fmu(FMU_SRC / script, dest=dest,
                                canGetAndSetFMUstate="true", canHandleVariableCommunicationStepSize="true")
            for key, script in scripts.items()}


@pytest.fixture(scope="module")
def fmu_dir(built_fmus) -> Path:  # noqa: F811
    return Path(built_fmus["AcrobatController"]).parent


def acrobat(*args, cwd=None, env=None, **popen) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "acrobat", *map(str, args)], cwd=cwd or ROOT, env={**ENV, **(env or {})},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **popen)


def run(*args, cwd=None, timeout=120, **popen) -> subprocess.CompletedProcess:
    proc = acrobat(*args, cwd=cwd, **popen)
    out, err = proc.communicate(timeout=timeout)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def staged_rows(out: Path) -> int:
    """Lines streamed so far into the run's staging folder (0 before it exists)."""
    for staging in out.glob(".acrobat-run-*"):
        f = staging / "results.csv"
        if f.exists():
            with open(f, "rb") as fh:
                return fh.read().count(b"\n")
    return 0


def assert_readable_grid(out: Path, h: float, t0: float = 0.0) -> np.ndarray:
    """results.csv read by fmpy; its grid rows exactly t0 + n h (event rows come in pairs)."""
    from fmpy.util import read_csv

    table = read_csv(out / "results.csv")
    t = table["time"]
    assert len(t) > 50 and np.all(np.diff(t) >= 0.0)  # time never goes backwards
    grid = np.unique(t)
    n = np.rint((grid - t0) / h)
    on_grid = grid[np.abs(grid - (t0 + n * h)) <= 1e-15 * np.maximum(1.0, np.abs(grid))]
    assert len(on_grid) >= len(grid) - 4  # all but the event instants (2 events, plus rounding of t0 + n*h)
    return table


# ---------------------------------------------------------------------------------- signals
@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130), (signal.SIGHUP, 129)])
def test_a_signal_ends_simulate_cleanly_and_keeps_the_rows(fmu_dir, tmp_path, sig, code):
    out = tmp_path / "out"
    proc = acrobat("simulate", "--fmu-dir", fmu_dir, "--out", out, *LONG)
    try:
        wait_for(lambda: staged_rows(out) > 2000, what="rows streamed to the staging folder")
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == code, err
    lines = err.strip().splitlines()
    name = signal.Signals(sig).name
    assert lines[-1].startswith(f"acrobat simulate: interrupted by {name} at t = ") and "Traceback" not in err
    assert "np.float64" not in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and name in summary["message"]
    table = assert_readable_grid(out, 1e-5)
    assert 0.0 < table["time"][-1] < 1.5  # stopped early, at a step boundary
    assert summary["steps"] >= len(np.unique(table["time"])) - 1
    assert summary["rows"] == len(table) and summary["last_time"] == table["time"][-1]  # every row made is on disk
    assert (out / "events.csv").exists()
    assert not list(out.glob(".acrobat-run-*"))  # the staging folder is gone


def test_sigterm_ends_cosim_cleanly_and_leaves_no_temporary_folder(test_fmus, tmp_path):
    """`acrobat cosim` runs the master in a child process: SIGTERM to the command asks the child
    to stop at its next step boundary; the rows it wrote are published, the FMU folders removed."""
    from cosim import write_ssp

    slow = System([Component("f", test_fmus["faults"], {"t_fail": 0.2, "mode": 5.0, "delay": 0.05}),
                   Component("plant", test_fmus["integrator"])], [Connection("f", "y", "plant", "u")])
    ssp = write_ssp(slow, tmp_path / "slow.ssp", stop_time=10.0)
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "acrobat", "cosim", str(ssp), "--out", str(out), "--step", "0.01"],
                            cwd=ROOT, env={**ENV, "TMPDIR": str(scratch)}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        wait_for(lambda: staged_rows(out) > 25, what="slow steps streamed")
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, err
    assert err.strip().splitlines()[-1].startswith("acrobat cosim: interrupted by SIGTERM at t = ")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["rows"] >= 25
    from fmpy.util import read_csv

    table = read_csv(out / "results.csv")
    assert len(table) == summary["rows"]
    np.testing.assert_allclose(table["time"], np.arange(len(table)) * 0.01, rtol=0, atol=1e-15)
    assert list(scratch.iterdir()) == []  # the child's FMU folders and the SSP's extraction: removed
    assert not list(out.glob(".acrobat-run-*"))


# ---------------------------------------------------------------------------------- output folders
def test_a_second_run_into_a_busy_folder_is_refused_and_the_first_is_untouched(fmu_dir, tmp_path):
    """Two real processes into one --out: the second is refused at once (exit 2, the holder's
    pid named); the first, stopped later by SIGTERM, publishes its own rows only."""
    out = tmp_path / "out"
    first = acrobat("simulate", "--fmu-dir", fmu_dir, "--out", out, *LONG)
    try:
        wait_for(lambda: staged_rows(out) > 100, what="the first run streaming")
        second = run("simulate", "--fmu-dir", fmu_dir, "--out", out, "--step", "0.02")
        assert second.returncode == 2, second.stderr
        assert second.stderr.startswith(f'acrobat simulate: error: `--out` = "{out}": another acrobat run (pid '
                                        f"{first.pid}) is writing into this folder")
        assert first.poll() is None  # still running, then stopped
        first.send_signal(signal.SIGTERM)
        _, err = first.communicate(timeout=60)
    finally:
        if first.poll() is None:
            first.kill()
    assert first.returncode == 143, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["step"] == 1e-5  # the first run's, not the second's
    assert_readable_grid(out, 1e-5)  # one grid: no rows of the other run
    assert run("simulate", "--fmu-dir", fmu_dir, "--out", out, "--step", "0.02").returncode == 0  # the lock is free


def test_runs_into_one_folder_one_after_the_other_never_mix(fmu_dir, tmp_path):
    out = tmp_path / "out"
    assert run("simulate", "--fmu-dir", fmu_dir, "--out", out, "--plot").returncode == 0
    assert (out / "strobe.png").exists()
    res = run("simulate", "--fmu-dir", fmu_dir, "--out", out, "--step", "0.02")
    assert res.returncode == 0, res.stderr
    assert not (out / "strobe.png").exists()  # the earlier run's picture does not stay beside the new results
    assert json.loads((out / "summary.json").read_text())["step"] == 0.02
    assert_readable_grid(out, 0.02)


@pytest.fixture()
def small_disk(tmp_path):
    """A 600 kB tmpfs (root in the test machine): a second, longer run fills it."""
    mount = tmp_path / "disk"
    mount.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=600k", "tmpfs", str(mount)], check=True)
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=True)


def test_a_full_disk_names_the_file_and_leaves_the_earlier_results(fmu_dir, small_disk):
    out = small_disk / "out"
    first = run("simulate", "--fmu-dir", fmu_dir, "--out", out)
    assert first.returncode == 0, first.stderr
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    res = run("simulate", "--fmu-dir", fmu_dir, "--out", out, "--step", "1e-4")  # ~7 MB of rows
    assert res.returncode == 1, res.stderr
    # on a loaded machine the run may first announce its time to go (cosim.cli.Watch), a line of its own
    lines = [line for line in res.stderr.strip().splitlines() if "steps/s measured over the first" not in line]
    assert len(lines) == 1 and "Traceback" not in res.stderr
    assert "cannot write " in lines[0] and "results.csv" in lines[0] and "[Errno 28] No space left on device" in lines[0]
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before  # untouched, byte for byte
    assert not list(out.glob(".acrobat-run-*"))  # the staging folder is gone, the space is free again


def test_a_file_size_limit_in_cosim_names_the_file(test_fmus, tmp_path):
    """RLIMIT_FSIZE in the command (and so in its simulation process): EFBIG, named, nothing published."""
    from cosim import write_ssp

    ssp = write_ssp(System([Component("plant", test_fmus["integrator"], {"y0": 1.0})]), tmp_path / "i.ssp",
                    stop_time=150.0)
    out = tmp_path / "out"
    cap = 700_000 + Path(test_fmus["integrator"]).stat().st_size  # the FMU is extracted first (and must fit)

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (cap, cap))

    res = run("cosim", ssp, "--out", out, "--step", "0.001", preexec_fn=limit)  # 150,000 rows: 1.9 MB
    assert res.returncode == 1, res.stderr
    line = res.stderr.strip().splitlines()[-1]
    assert "cannot write " in line and "results.csv" in line and "[Errno 27] File too large" in line
    assert not (out / "results.csv").exists() and not (out / "summary.json").exists()


@pytest.mark.parametrize("command", ["simulate", "cosim", "build"])
def test_out_that_is_a_file_or_under_one_is_bad_input_before_the_run(fmu_dir, test_fmus, tmp_path, command):
    from cosim import write_ssp

    (tmp_path / "taken").write_text("keep")
    ssp = write_ssp(System([Component("plant", test_fmus["integrator"])]), tmp_path / "i.ssp", stop_time=1.0)
    extra = {"simulate": ("--fmu-dir", fmu_dir), "cosim": (ssp,), "build": ()}[command]
    for out, text in (("taken", "is a file"), ("taken/sub", "is under taken, which is a file")):
        t0 = time.perf_counter()
        res = run(command, *extra, "--out", out, cwd=tmp_path)
        assert res.returncode == 2 and time.perf_counter() - t0 < 15, res.stderr  # before any build or run
        assert res.stderr == f'acrobat {command}: error: `--out` = "{out}": {text}; give a folder\n'
    assert (tmp_path / "taken").read_text() == "keep"


def test_out_on_a_read_only_file_system_is_bad_input(fmu_dir, tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k,ro", "tmpfs", str(ro)], check=True)
    try:
        res = run("simulate", "--fmu-dir", fmu_dir, "--out", ro / "out")
    finally:
        subprocess.run(["umount", "-l", str(ro)], check=True)
    assert res.returncode == 2 and "`--out`" in res.stderr and "not writable" in res.stderr, res.stderr


# ---------------------------------------------------------------------------------- bounded memory
def peak_rss_kb(*args) -> tuple[int, subprocess.CompletedProcess]:
    proc = acrobat(*args)
    _, status, usage = os.wait4(proc.pid, 0)
    out, err = proc.communicate()
    assert os.waitstatus_to_exitcode(status) == 0, err
    return usage.ru_maxrss, subprocess.CompletedProcess(proc.args, 0, out, err)


def test_a_long_run_streams_in_bounded_memory(fmu_dir, tmp_path):
    """Peak RSS of a 33x longer run (50,000 rows against 1,500) stays within a few MB of the
    short one's: rows go to disk as they are made (before: 176 MB at 3e4 steps, 659 MB at 3e5)."""
    short, _ = peak_rss_kb("simulate", "--fmu-dir", fmu_dir, "--out", tmp_path / "short", "--step", "1e-3")
    long_, _ = peak_rss_kb("simulate", "--fmu-dir", fmu_dir, "--out", tmp_path / "long", "--step", "3e-5")
    rows = sum(1 for _ in open(tmp_path / "long" / "results.csv"))
    assert rows > 50_000
    assert long_ - short < 10_000, (short, long_)  # kB: 50,000 rows held as Python lists would be ~50 MB


# ---------------------------------------------------------------------------------- messages
def test_plot_on_a_failed_run_reports_the_failure(fmu_dir, tmp_path):
    res = run("simulate", "--fmu-dir", fmu_dir, "--out", tmp_path / "out", "--plot", "--max-wall-time", "1e-9")
    assert res.returncode == 1
    line = res.stderr.strip().splitlines()[-1]
    assert "the co-simulation stopped" in line and "max_wall_time" in line and "series" not in line.split("no pictures")[0]
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["status"] == "timeout"


def test_an_output_that_overflows_is_an_error_of_that_fmu(test_fmus):
    """Input 10 through a gain of 1e308: the output is inf; the gain FMU is named with its output."""
    system = System([Component("src", test_fmus["integrator"], {"y0": 10.0}),
                     Component("g", test_fmus["gain"], {"k": 1e308})], [Connection("src", "y", "g", "u")])
    with pytest.raises(MasterError) as info:
        simulate(system, stop_time=1.0, step_size=0.1)
    err = info.value
    assert (err.status, err.component) == ("non-finite", "g") and "output `g.y` = inf" in str(err)
    assert "the FMU says: " in str(err) or "last FMU log: (the FMU logged nothing)" in str(err)


@pytest.mark.parametrize("t0, h, ok", [(1e14, 0.01, False), (1e16, 0.01, False), (1e6, 0.01, True),
                                       (1e9, 0.5, True), (1e9, 0.1, False)])
def test_a_time_grid_doubles_cannot_write_is_refused_saying_the_limit(test_fmus, t0, h, ok):
    """The step must be >= 2**20 spacings of doubles at the largest time (cosim.master.GRID_RESOLUTION)."""
    system = System([Component("plant", test_fmus["integrator"], {"y0": 1.0})])
    stop = t0 + max(10 * h, 100 * float(np.spacing(t0)))  # a stop time doubles can tell from t0
    if ok:
        r = simulate(system, start_time=t0, stop_time=stop, step_size=h)
        assert len(np.unique(r.samples["time"])) == 11  # every grid point distinct
        return
    with pytest.raises(ConfigurationError) as info:
        simulate(system, start_time=t0, stop_time=stop, step_size=h)
    err = info.value
    limit = 2 ** 20 * float(np.spacing(stop))
    assert err.field == "step_size" and f"needs h >= {limit!r} s" in err.allowed


# ---------------------------------------------------------------------------------- input files
def test_problem_files_are_regular_small_utf8_files(tmp_path):
    diver = (ROOT / "examples" / "diver.toml").read_text()
    (tmp_path / "bom.toml").write_bytes(b"\xef\xbb\xbf" + diver.encode())
    ok = run("solve", tmp_path / "bom.toml")
    assert ok.returncode == 0 and "T = 1.1878 s" in ok.stdout, ok.stderr  # a byte-order mark is accepted
    os.mkfifo(tmp_path / "fifo.toml")
    (tmp_path / "big.toml").write_text(diver + "#" * (2 << 20))
    (tmp_path / "deep.toml").write_text("x = " + "[" * 5000 + "]" * 5000 + "\n")
    (tmp_path / "latin1.toml").write_bytes(diver.encode() + b"# caf\xe9\n")
    cases = [("/dev/zero", "is not a regular file"), (tmp_path / "fifo.toml", "is not a regular file"),
             (tmp_path / "big.toml", "a TOML problem file is at most 1048576 bytes"),
             (tmp_path / "deep.toml", "nested too deeply"), (tmp_path / "latin1.toml", "is not UTF-8 text"),
             (tmp_path, "is a directory")]
    for path, text in cases:
        res = run("solve", path, timeout=20)  # a FIFO or /dev/zero must not block or grow
        assert res.returncode == 2, (path, res.stderr)
        lines = res.stderr.splitlines()
        assert len(lines) == 1 and lines[0].startswith("acrobat solve: error: ") and text in lines[0], (path, lines)


def test_cosim_of_a_folder_is_not_a_regular_file(tmp_path):
    res = run("cosim", tmp_path, "--out", tmp_path / "out")
    assert res.returncode == 2 and "not a regular file" in res.stderr and not (tmp_path / "out").exists()


# ---------------------------------------------------------------------------------- pictures
def test_a_picture_that_fails_half_way_leaves_the_old_file_and_no_part(tmp_path, monkeypatch):
    from acrobat import plots
    from acrobat.problem import diver_problem, solve_problem

    solution = solve_problem(diver_problem())
    series = plots.series_from_solution(solution)
    gif = tmp_path / "flight.gif"
    gif.write_bytes(b"old")
    calls = []

    def broken(*a, **k):
        calls.append(1)
        if len(calls) > 3:
            raise OSError(28, "No space left on device")

    monkeypatch.setattr(plots.flight, "_posture", broken)  # the flight module draws each posture
    with pytest.raises(OSError):
        plots.animate_diver(series, gif, frames=16, solution=solution)
    assert gif.read_bytes() == b"old" and sorted(p.name for p in tmp_path.iterdir()) == ["flight.gif"]


def test_sigterm_during_a_hung_dostep_kills_the_child_after_grace_and_keeps_the_rows(test_fmus, tmp_path):
    """A doStep that never returns cannot stop at a step boundary: the command asks, waits its
    2 s grace, kills the simulation process and publishes the rows it had flushed."""
    from cosim import write_ssp

    hung = System([Component("f", test_fmus["faults"], {"t_fail": 0.5, "mode": 6.0}),
                   Component("plant", test_fmus["integrator"])], [Connection("f", "y", "plant", "u")])
    ssp = write_ssp(hung, tmp_path / "hung.ssp", stop_time=1.0)
    out = tmp_path / "out"
    log = tmp_path / "calls.log"  # the faults FMU logs each doStep as it begins: "f do_step <t> <h>"
    proc = acrobat("cosim", ssp, "--out", out, "--step", "0.01", env={"COSIM_TEST_CALL_LOG": str(log)})

    def inside_the_hung_step():
        calls = [line.split() for line in log.read_text().splitlines()] if log.exists() else []
        return any(c[1] == "do_step" and float(c[2]) + float(c[3]) > 0.5 for c in calls if len(c) == 4)

    try:
        wait_for(lambda: staged_rows(out) >= 51, what="the rows before the hang")  # header + 0 ... 0.49
        wait_for(inside_the_hung_step, what="the doStep past t_fail = 0.5 (it never returns)")
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
        waited = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, err
    assert 2.0 <= waited < 2.0 + 8.0  # the grace, then the kill (plus a loaded machine)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and "did not stop within 2.0 s and was killed" in summary["message"]
    from fmpy.util import read_csv

    table = read_csv(out / "results.csv")
    np.testing.assert_allclose(table["time"], np.arange(len(table)) * 0.01, rtol=0, atol=1e-15)
    assert len(table) >= 50  # everything up to the hang was flushed (every 1 % of simulated time)


def test_ctrl_c_while_the_pictures_are_drawn_leaves_complete_files_only(fmu_dir, tmp_path):
    """SIGINT after the run, while --plot --animate draws: the pictures not yet begun are skipped,
    the one being drawn is finished, nothing half-written appears, exit 130."""
    out = tmp_path / "out"
    proc = acrobat("simulate", "--fmu-dir", fmu_dir, "--out", out, "--plot", "--animate")
    try:
        wait_for(lambda: any((s / "summary.json").exists() for s in out.glob(".acrobat-run-*")),
                 what="the run written, the pictures begun")
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1].startswith("acrobat simulate: stopped by SIGINT after the run completed")
    assert "Traceback" not in err
    assert json.loads((out / "summary.json").read_text())["status"] == "success"
    names = {p.name for p in out.iterdir()}
    assert {"results.csv", "events.csv", "summary.json"} <= names and not any(".part" in n for n in names)
    assert "flight.gif" not in names  # the last picture, not begun
    from PIL import Image

    for name in names & {"time_responses.png", "phase_plane.png", "strobe.png"}:
        with Image.open(out / name) as im:
            im.verify()  # complete files


@pytest.mark.parametrize("start", ["1e14", "1e6", "-2e5"])
def test_a_start_time_beyond_the_accuracy_promise_is_refused(tmp_path, start):
    """Beyond |start_time| = 1e5 s the spacing of doubles costs the arrival more than 1e-9 rad
    (acrobat.problem.START_TIME_LIMIT); 1e14 ended in ZeroDivisionError before."""
    diver = (ROOT / "examples" / "diver.toml").read_text()
    (tmp_path / "late.toml").write_text(diver.replace("[motion]", f"[simulation]\nstart_time = {start}\n\n[motion]", 1))
    res = run("solve", tmp_path / "late.toml")
    assert res.returncode == 2 and "`simulation.start_time`" in res.stderr and "[-100000, 100000]" in res.stderr


def test_publish_replaces_files_and_folders_and_removes_what_the_run_did_not_write(tmp_path):
    from acrobat.output import OutputFolder

    out = tmp_path / "out"
    for run_no, extra in ((1, "old.png"), (2, None)):
        with OutputFolder(out) as folder:
            (folder.file("refs")).mkdir()
            (folder.file("refs") / "a.csv").write_text(f"run {run_no}")
            folder.file("summary.json").write_text(f"run {run_no}")
            names = ["refs", "summary.json"] + ([extra] if extra else [])
            if extra:
                folder.file(extra).write_text("picture")
            folder.publish(names, known=["refs", "summary.json", "old.png"])
    assert (out / "summary.json").read_text() == "run 2" and (out / "refs" / "a.csv").read_text() == "run 2"
    assert sorted(p.name for p in out.iterdir()) == [".acrobat.lock", "refs", "summary.json"]


def test_rows_reach_the_sink_by_wall_clock_and_a_stop_request_ends_the_run(test_fmus):
    """Slow steps (50 ms each; 1 % of simulated time is 100 of them, 5 s): the master still hands
    its rows over every flush_interval = 0.25 s of wall clock (so the progress bar and the file
    move by wall time), and a StopRequest ends the run at the next step boundary, rows kept."""
    from cosim import StopRequest

    stop = StopRequest()
    calls = []

    class Sink:
        def write(self, rows):
            calls.append((time.perf_counter(), len(rows), rows[-1][0]))
            if calls[-1][0] - calls[0][0] > 1.2:
                stop.request("test")

    slow = System([Component("f", test_fmus["faults"], {"t_fail": 0.0, "mode": 5.0, "delay": 0.05}),
                   Component("plant", test_fmus["integrator"])], [Connection("f", "y", "plant", "u")])
    with pytest.raises(MasterError) as info:
        simulate(slow, stop_time=10.0, step_size=0.001, sink=Sink(), keep_samples=False, stop=stop)
    err = info.value
    assert err.status == "interrupted" and "interrupted (test)" in str(err)
    gaps = np.diff([c[0] for c in calls[1:]])  # after the first (t0 row at set-up)
    assert len(gaps) >= 3 and gaps.max() < 0.25 + 0.05 + 0.25  # interval + one step + a loaded machine
    assert err.result.n_rows == sum(c[1] for c in calls) and len(err.result.samples) == 0  # nothing kept in memory
    assert err.result.last_time == calls[-1][2] < 1.0  # far from a progress point of 0.1 s ... stopped early


def test_rows_of_a_run_killed_with_sigkill_are_kept_by_the_next_run(fmu_dir, tmp_path):
    """SIGKILL cannot be handled: the staging folder stays; the next run into the folder keeps it
    as killed-run-<time> (readable by fmpy) and says so, instead of losing those rows."""
    from fmpy.util import read_csv

    out = tmp_path / "out"
    proc = acrobat("simulate", "--fmu-dir", fmu_dir, "--out", out, *LONG)
    try:
        wait_for(lambda: staged_rows(out) > 2000, what="rows streamed")
        proc.kill()
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    res = run("simulate", "--fmu-dir", fmu_dir, "--out", out, "--step", "0.02")
    assert res.returncode == 0, res.stderr
    kept = list(out.glob("killed-run-*"))
    assert len(kept) == 1 and f"its rows are kept in {kept[0]}" in res.stderr
    table = read_csv(kept[0] / "results.csv")
    assert len(table) > 1000 and np.all(np.diff(table["time"]) >= 0.0)
    assert not list(out.glob(".acrobat-run-*"))
