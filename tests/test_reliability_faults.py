"""Faults during a run: an FMU that discards, fails (fmi2Fatal), outputs NaN or inf, is slow,
hangs in doStep or segfaults, injected from a chosen time by tests/fmus/cosim_test_faults.py.

For each: the master retries what can be retried (a Discard, with shorter steps), stops cleanly
on what cannot, keeps the rows up to the last good step with the reason (status, message naming
the FMU, variable and time), never calls the failed instance again (the FMU appends every call it
gets to the file named by COSIM_TEST_CALL_LOG), and the same process then runs a good system to
its closed-form result. Runs that load an FMU which may corrupt the interpreter run in a child
process (subprocess), so a crash fails the test instead of killing pytest.

The system: faults.y -> plant.u with the exact integrator, so plant.y(t_n) = h * sum of y at the
step starts; the faulty clock gives y = t on the grid until t_fail = 0.5 s (h = 0.01 s).
The good system afterwards: y' = -2 y through a gain, y(1) = (1 - 2h)^100 (explicit Euler is
exact for this loop at the communication points, see tests/test_master.py).
"""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from waiting import wait_for

from cosim import Component, ConfigurationError, Connection, MasterError, System, simulate, simulate_isolated
from master_test_fmus import build_test_fmu

ROOT = Path(__file__).resolve().parents[1]
FMU_SRC = Path(__file__).resolve().parent / "fmus"
SCRIPTS = {"faults": "cosim_test_faults.py", "integrator": "cosim_test_integrator.py", "gain": "cosim_test_gain.py"}
T_FAIL, H = 0.5, 0.01
GOOD_Y1 = (1 - 2 * 0.01) ** 100  # y(1) of the good loop, closed form


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> dict[str, Path]:
    dest = tmp_path_factory.mktemp("fault_fmus")
    return {key: build_test_fmu(FMU_SRC / script, dest=dest,
                                canGetAndSetFMUstate="true", canHandleVariableCommunicationStepSize="true")
            for key, script in SCRIPTS.items()}


def fault_system(fmus, mode, **params) -> System:
    return System([Component("f", fmus["faults"], {"t_fail": T_FAIL, "mode": float(mode), **params}),
                   Component("plant", fmus["integrator"])], [Connection("f", "y", "plant", "u")], name="faulty")


def good_system(fmus) -> System:
    return System([Component("plant", fmus["integrator"], {"y0": 1.0}), Component("g", fmus["gain"], {"k": -2.0})],
                  [Connection("plant", "y", "g", "u"), Connection("g", "y", "plant", "u")], name="good")


def run_child(fmus, tmp_path, mode, params=None, options=None):
    """In a fresh interpreter: the faulty run, then the good run; returns what happened as a dict."""
    log = tmp_path / "calls.log"
    script = textwrap.dedent(f"""
        import json, os, sys
        sys.path.insert(0, {str(ROOT)!r})
        os.environ["COSIM_TEST_CALL_LOG"] = {str(log)!r}
        from cosim import System, Component, Connection, simulate, MasterError
        F = {json.dumps({k: str(v) for k, v in fmus.items()})}
        bad = System([Component("f", F["faults"], dict(t_fail={T_FAIL}, mode={float(mode)}, **{params or {}!r})),
                      Component("plant", F["integrator"])], [Connection("f", "y", "plant", "u")])
        out = {{}}
        try:
            r = simulate(bad, stop_time=1.0, step_size={H}, **{options or {}!r})
            out.update(status=r.status, time=r.samples["time"].tolist(), plant_y=r.samples["plant.y"].tolist(),
                       f_y=r.samples["f.y"].tolist(), rollbacks=r.rollbacks,
                       discards=sum(e.kind == "discard" for e in r.events))
        except MasterError as e:
            out.update(status=e.status, message=str(e), component=e.component, function=e.function, at=e.time,
                       time=e.result.samples["time"].tolist(), plant_y=e.result.samples["plant.y"].tolist(),
                       result_status=e.result.status, result_message=e.result.message)
        good = System([Component("plant", F["integrator"], {{"y0": 1.0}}), Component("g", F["gain"], {{"k": -2.0}})],
                      [Connection("plant", "y", "g", "u"), Connection("g", "y", "plant", "u")])
        r = simulate(good, stop_time=1.0, step_size=0.01)
        out.update(good_status=r.status, good_y1=float(r.samples["plant.y"][-1]))
        import gc; gc.collect()
        print("RESULT " + json.dumps(out))
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")][-1]
    calls = log.read_text().splitlines() if log.exists() else []
    return json.loads(line[len("RESULT "):]), [c for c in calls if c.startswith("f ")], proc.stderr


def calls_after_last(calls, name):
    """The calls the instance got after its last call named ``name`` (the failing one)."""
    last = max(i for i, c in enumerate(calls) if c.split()[1] == name)
    return [c.split()[1] for c in calls[last + 1:]]


def clock_integral(t):
    """plant.y on the grid while the clock is good: h * sum_{k<n} t_k = h^2 n (n-1) / 2."""
    n = np.rint(np.asarray(t) / H)
    return H * H * n * (n - 1) / 2


def assert_rows_up_to_the_last_good_step(out):
    t = np.array(out["time"])
    np.testing.assert_allclose(t, np.arange(51) * H, rtol=0, atol=1e-15)  # 0 ... 0.5: the steps before t_fail
    # the integral of the clock: rounding only (50 steps of sums of products of 0.01)
    np.testing.assert_allclose(out["plant_y"], clock_integral(t), rtol=0, atol=1e-14)


def assert_the_same_process_runs_a_good_simulation(out):
    assert out["good_status"] == "success"
    assert out["good_y1"] == pytest.approx(GOOD_Y1, rel=1e-12)  # 100 products of 0.98: rounding only


# ---------------------------------------------------------------------------------- Discard
def test_a_discard_that_shorter_steps_avoid_is_retried(fmus, tmp_path):
    """h_ok = 0.003: a step past t_fail no longer than 3 ms is accepted, so halving 10 ms twice works."""
    out, calls, _ = run_child(fmus, tmp_path, 1, {"h_ok": 0.003})
    assert out["status"] == "success" and out["discards"] > 0 and out["rollbacks"] >= out["discards"]
    np.testing.assert_allclose(out["time"], np.arange(101) * H, rtol=0, atol=1e-15)  # the grid survives
    np.testing.assert_allclose(out["f_y"], np.arange(101) * H, rtol=0, atol=1e-14)   # y = t everywhere
    assert "set_fmu_state" in [c.split()[1] for c in calls]  # the retries restored the state first
    assert_the_same_process_runs_a_good_simulation(out)


def test_a_discard_that_cannot_be_retried_stops_cleanly(fmus, tmp_path):
    """h_ok = 0: every step past t_fail is refused; the master halves down to min_step, then stops.
    After the last refused doStep the instance gets only the rollback to its last good state and
    fmi2Terminate (allowed after Discard, FMI 2.0 section 4.2.3), no doStep or get/set."""
    out, calls, stderr = run_child(fmus, tmp_path, 1, {"h_ok": 0.0})
    assert (out["status"], out["component"], out["function"], out["at"]) == ("discard", "f", "fmi2DoStep", T_FAIL)
    assert stderr.count("; retrying with") == 1  # the master's warning once, not once per halving (20)
    assert "kept returning fmi2Discard" in out["message"] and "min_step" in out["message"]
    assert "cannot step past t_fail = 0.5" in out["message"]  # the FMU's own reason, from its log
    assert out["result_status"] == "discard" and out["result_message"] == out["message"]
    assert_rows_up_to_the_last_good_step(out)
    assert calls_after_last(calls, "do_step") == ["set_fmu_state", "terminate"]
    assert_the_same_process_runs_a_good_simulation(out)


# ---------------------------------------------------------------------------------- Fatal
def test_a_fatal_failure_stops_and_the_instance_is_never_called_again(fmus, tmp_path):
    out, calls, _ = run_child(fmus, tmp_path, 2)
    assert (out["status"], out["component"], out["function"], out["at"]) == ("fatal", "f", "fmi2DoStep", T_FAIL)
    assert "fmi2Fatal" in out["message"] and "about to raise" in out["message"]
    assert "\n" not in out["message"]  # pythonfmu's message has a newline; the error is one line
    assert_rows_up_to_the_last_good_step(out)
    assert calls_after_last(calls, "do_step") == []  # not even fmi2Terminate
    assert calls[-1].startswith("f do_step 0.5 ")
    assert_the_same_process_runs_a_good_simulation(out)


# ---------------------------------------------------------------------------------- NaN, inf
@pytest.mark.parametrize("mode, text", [(3, "nan"), (4, "inf")])
def test_a_non_finite_output_on_a_connection_stops_the_run_naming_it(fmus, tmp_path, mode, text):
    """A NaN or infinite output is an error of the FMU that returned it (it would poison every FMU
    downstream and the results silently); the step that produced it is not kept."""
    out, calls, _ = run_child(fmus, tmp_path, mode)
    assert (out["status"], out["component"], out["function"]) == ("non-finite", "f", "fmi2GetReal")
    assert out["at"] == pytest.approx(0.51, abs=1e-15)  # the end of the step that produced it
    assert f"output `f.y` = {text} at t = 0.51" in out["message"] and "an error of `f`" in out["message"]
    assert "the FMU says: " in out["message"] or "last FMU log: " in out["message"]  # its words, or that it said none
    assert_rows_up_to_the_last_good_step(out)
    assert calls_after_last(calls, "do_step") == ["get_real", "terminate"]  # read once, then only terminated
    assert_the_same_process_runs_a_good_simulation(out)


@pytest.mark.parametrize("skip_unchanged_inputs", [True, False])
def test_the_non_finite_check_holds_for_both_input_policies(fmus, skip_unchanged_inputs):
    with pytest.raises(MasterError) as info:
        simulate(fault_system(fmus, 3), stop_time=1.0, step_size=H, skip_unchanged_inputs=skip_unchanged_inputs)
    assert info.value.status == "non-finite" and len(info.value.result.samples) == 51


@pytest.mark.parametrize("mode", [3, 4])
def test_a_non_finite_recorded_output_that_drives_nothing_is_an_error_too(fmus, mode):
    """Never an OK value: a recorded output that drives nothing is refused like a connected one."""
    with pytest.raises(MasterError) as info:
        simulate(System([Component("f", fmus["faults"], {"t_fail": T_FAIL, "mode": float(mode)})]), stop_time=1.0,
                 step_size=0.1)
    err = info.value
    assert (err.status, err.component, err.result.status) == ("non-finite", "f", "non-finite")
    assert "output `f.y` = " in str(err) and err.time == pytest.approx(0.6, abs=1e-15)  # the first step past 0.5
    assert err.result.samples["f.y"][5] == pytest.approx(0.5, abs=1e-15) and len(err.result.samples) == 6


# ---------------------------------------------------------------------------------- slow, hung
def test_a_slow_fmu_is_stopped_by_the_wall_clock_budget_at_a_step_boundary(fmus, tmp_path):
    """0.3 s per step past t_fail, budget 1 s: stopped after about 3 slow steps. Before the fix the
    budget was read every 64 steps only, so this run took its full 50 x 0.3 = 15 s."""
    t0 = time.perf_counter()
    with pytest.raises(MasterError) as info:
        simulate(fault_system(fmus, 5, delay=0.3), stop_time=1.0, step_size=H, max_wall_time=1.0)
    wall = time.perf_counter() - t0
    e = info.value
    assert e.status == "timeout" and "max_wall_time = 1.0 s" in str(e)
    assert 1.0 <= wall < 1.0 + 0.3 + 1.0  # one slow step past the budget at most, plus set-up slack
    t = e.result.samples["time"]
    assert T_FAIL < t[-1] < T_FAIL + 0.05 and e.result.status == "timeout"
    np.testing.assert_allclose(e.result.samples["plant.y"], clock_integral(t), rtol=0, atol=1e-14)


def test_a_hung_dostep_is_killed_and_the_rows_so_far_are_kept(fmus, tmp_path, monkeypatch):
    """A doStep that never returns cannot be interrupted in-process; simulate_isolated runs the
    master in a child process and kills it ``grace`` s after the budget; the child's extraction
    folders (in a scratch TMPDIR of the parent's) are removed."""
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.setenv("TMPDIR", str(tmp_path))  # without the scratch folder the child would extract here
    t0 = time.perf_counter()
    with pytest.raises(MasterError) as info:
        simulate_isolated(fault_system(fmus, 6), stop_time=1.0, step_size=H, max_wall_time=1.0, grace=1.0)
    wall = time.perf_counter() - t0
    e = info.value
    assert e.status == "timeout" and "did not return" in str(e) and "killed" in str(e)
    assert wall < 1.0 + 1.0 + 8.0  # budget + grace + the child's start-up on a loaded machine
    t = e.result.samples["time"]
    # rows are streamed at every progress report (each 1 % of simulated time): all up to 0.5 s
    np.testing.assert_allclose(t, np.arange(51) * H, rtol=0, atol=1e-15)
    np.testing.assert_allclose(e.result.samples["plant.y"], clock_integral(t), rtol=0, atol=1e-14)
    assert list(tmp_path.iterdir()) == []  # nothing left behind by the killed child
    # and this process goes on
    r = simulate(good_system(fmus), stop_time=1.0, step_size=0.01)
    assert r.samples["plant.y"][-1] == pytest.approx(GOOD_Y1, rel=1e-12)


def test_a_segfaulting_fmu_does_not_take_the_host_down(fmus):
    with pytest.raises(MasterError) as info:
        simulate_isolated(fault_system(fmus, 7), stop_time=1.0, step_size=H)
    e = info.value
    assert e.status == "crash" and "signal SIGSEGV" in str(e)
    np.testing.assert_allclose(e.result.samples["time"], np.arange(51) * H, rtol=0, atol=1e-15)
    r = simulate(good_system(fmus), stop_time=1.0, step_size=0.01)
    assert r.samples["plant.y"][-1] == pytest.approx(GOOD_Y1, rel=1e-12)


# ---------------------------------------------------------------------------------- isolated = in-process
def test_isolated_runs_equal_in_process_runs_and_report_the_same_errors(fmus):
    seen = []
    iso = simulate_isolated(good_system(fmus), stop_time=1.0, step_size=0.01,
                            progress=lambda t, stop: seen.append((t, stop)))
    ref = simulate(good_system(fmus), stop_time=1.0, step_size=0.01)
    assert iso.samples.dtype == ref.samples.dtype
    for name in ref.samples.dtype.names:
        np.testing.assert_array_equal(iso.samples[name], ref.samples[name])  # the same master, bit for bit
    assert seen and seen[-1] == (1.0, 1.0)
    with pytest.raises(MasterError) as info:
        simulate_isolated(fault_system(fmus, 2), stop_time=1.0, step_size=H)
    e = info.value
    assert (e.status, e.component, e.function, e.time) == ("fatal", "f", "fmi2DoStep", T_FAIL)
    assert "about to raise" in str(e) and len(e.result.samples) == 51
    def broken(t, stop):
        if t >= 0.5:
            raise ValueError("the progress bar broke")

    with pytest.raises(MasterError) as info:  # the progress callback runs here; it ends the run as in-process
        simulate_isolated(good_system(fmus), stop_time=1.0, step_size=H, progress=broken)
    assert info.value.status == "exception" and isinstance(info.value.__cause__, ValueError)
    assert len(info.value.result.samples) == 51
    with pytest.raises(ConfigurationError, match="`step_size`"):  # checked here, no child started
        simulate_isolated(good_system(fmus), stop_time=1.0, step_size=-1.0)
    with pytest.raises(ConfigurationError, match="`grace`"):
        simulate_isolated(good_system(fmus), stop_time=1.0, step_size=0.1, grace=0)


# ---------------------------------------------------------------------------------- the command line
def cosim_cli(ssp, out, *args):
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-m", "acrobat.cli", "cosim", str(ssp), "--out", str(out), *map(str, args)],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    return res, time.perf_counter() - t0


@pytest.mark.parametrize("mode, params, args, status, text", [
    (1, {"h_ok": 0.0}, (), "discard", "kept returning fmi2Discard"),
    (2, {}, (), "fatal", "returned fmi2Fatal at t = 0.5 s"),
    (3, {}, (), "non-finite", "output `f.y` = nan at t = 0.51 s: an error of `f`"),
    (6, {}, ("--max-wall-time", "1"), "timeout", "did not return"),
    (7, {}, (), "crash", "signal SIGSEGV"),
])
def test_a_stopped_generic_run_writes_its_results_and_says_why(fmus, tmp_path, mode, params, args, status, text):
    from fmpy.util import read_csv

    from cosim import write_ssp

    ssp = write_ssp(fault_system(fmus, mode, **params), tmp_path / "faulty.ssp", stop_time=1.0)
    res, wall = cosim_cli(ssp, tmp_path / "out", "--step", H, *args)
    assert res.returncode == 1, res.stderr
    last = res.stderr.strip().splitlines()[-1]
    assert last.startswith("acrobat cosim: error: ") and text in last and "results up to t = 0.5 s" in last
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["status"] == status and text in summary["message"]
    assert {"steps", "rollbacks", "events", "wall_time_s"} <= set(summary) and summary["steps"] >= 50
    table = read_csv(tmp_path / "out" / "results.csv")
    np.testing.assert_allclose(table["time"], np.arange(51) * H, rtol=0, atol=1e-15)
    np.testing.assert_allclose(table["plant.y"], clock_integral(table["time"]), rtol=0, atol=1e-14)
    if mode == 6:
        assert wall < 1.0 + 2.0 + 10.0  # budget + the command's 2 s grace + two interpreters' start-up


def steps_started_after(log: Path, t: float) -> int:
    """doStep calls the faults FMU logged (``f do_step <t> <h>``) with a communication point past ``t``."""
    if not log.exists():
        return 0
    calls = [line.split() for line in log.read_text().splitlines()]
    return sum(1 for c in calls if len(c) == 4 and c[1] == "do_step" and float(c[2]) > t)


def test_ctrl_c_on_the_command_line_keeps_the_results(fmus, tmp_path):
    """SIGINT to `acrobat cosim` while a slow FMU runs (0.2 s per step past t_fail): the child is
    stopped at its next step boundary, the rows streamed so far are written with status
    'interrupted', exit status 130 (as a shell reports SIGINT)."""
    import os
    import signal

    from fmpy.util import read_csv

    from cosim import write_ssp

    ssp = write_ssp(fault_system(fmus, 5, delay=0.2), tmp_path / "slow.ssp", stop_time=1.0)
    log = tmp_path / "calls.log"
    proc = subprocess.Popen([sys.executable, "-m", "acrobat.cli", "cosim", str(ssp), "--out", str(tmp_path / "out"),
                             "--step", str(H)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "COSIM_TEST_CALL_LOG": str(log)})
    try:
        # the first slow step (from t_fail) has returned when the FMU is asked for the next one (t_fail + H)
        wait_for(lambda: steps_started_after(log, T_FAIL + H / 2) >= 1, what="the first slow step done")
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1].startswith("acrobat cosim: interrupted by SIGINT at t = ")
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["steps"] >= 50 and "SIGINT" in summary["message"]
    table = read_csv(tmp_path / "out" / "results.csv")
    assert T_FAIL <= table["time"][-1] < 1.0
    np.testing.assert_allclose(table["time"], np.arange(len(table)) * H, rtol=0, atol=1e-15)
    np.testing.assert_allclose(table["plant.y"], clock_integral(table["time"]), rtol=0, atol=1e-14)


def test_a_killed_parent_leaves_no_hung_child(fmus, tmp_path):
    """SIGKILL to a process waiting in simulate_isolated on a hung doStep: the child notices it is
    orphaned and exits within about a second (it would otherwise sleep for an hour)."""
    import os
    import signal

    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(ROOT)!r})
        from cosim import System, Component, Connection, simulate_isolated
        simulate_isolated(System([Component("f", {str(fmus["faults"])!r}, {{"t_fail": 0.5, "mode": 6.0}})]),
                          stop_time=1.0, step_size=0.01)
    """)
    log = tmp_path / "calls.log"
    parent = subprocess.Popen([sys.executable, "-c", script], env={**os.environ, "COSIM_TEST_CALL_LOG": str(log)})
    try:
        wait_for(lambda: log.exists() and "do_step 0.5 " in log.read_text(), what="the hung step")
        children = Path(f"/proc/{parent.pid}/task/{parent.pid}/children").read_text().split()
        assert len(children) == 1
        child = int(children[0])
        parent.send_signal(signal.SIGKILL)
        parent.wait(10)

        def gone():
            try:
                state = Path(f"/proc/{child}/stat").read_text().rsplit(")", 1)[1].split()[0]
            except FileNotFoundError:
                return True
            return state in ("Z", "X")  # exited (a zombie waits for its new parent to reap it)

        wait_for(gone, timeout=10.0, what="the orphaned child to exit")
    finally:
        if parent.poll() is None:
            parent.kill()


# ---------------------------------------------------------------------------------- fmi2Error
def test_after_fmi2error_the_instance_only_gets_fmi2freeinstance(fmus):
    """pythonfmu cannot return fmi2Error (docs/fmi-findings.md), so the C functions the generated step
    code calls are wrapped: from t = 0.5 s on, f's fmi2DoStep (or fmi2GetReal) returns fmi2Error
    without calling the FMU, and every call on f is recorded. FMI 2.0 (section 4.2.3): after
    fmi2Error only fmi2FreeInstance (or fmi2Reset) is allowed."""
    from cosim import Master

    for failing in ("fmi2DoStep", "fmi2GetReal"):
        calls: list[str] = []

        class Spy(Master):
            def _codegen(self):
                super()._codegen()
                unit = self.by_name["f"]
                env = self._env
                for key in list(env):
                    kind, _, suffix = key.partition("_")
                    handle = env.get(f"dc_{suffix}" if kind == "d" else f"c_{suffix}")
                    if kind not in ("d", "f") or handle is not unit.component:
                        continue
                    env[key] = self._spy(env[key], "fmi2DoStep" if kind == "d" else env[key].__name__)
                for name in ("fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate"):
                    unit._fn[name] = self._spy(unit._fn[name], name)
                for method in ("terminate", "freeInstance"):
                    real = getattr(unit.slave, method)
                    setattr(unit.slave, method, lambda real=real, method=method: (calls.append(method), real())[1])

            def _spy(self, fn, name):
                def call(component, *args):
                    calls.append(name)
                    now = args[0] + args[1] if name == "fmi2DoStep" else self._exchange_time[0]
                    if name == failing and now > T_FAIL + 1e-9:
                        return 3  # fmi2Error
                    return fn(component, *args)
                return call

        system = System([Component("f", fmus["faults"], {"t_fail": 10.0}), Component("plant", fmus["integrator"])],
                        [Connection("f", "y", "plant", "u")])
        with pytest.raises(MasterError) as info:
            Spy(system, stop_time=1.0, step_size=H).run()
        e = info.value
        assert (e.status, e.component, e.function) == ("error", "f", failing) and "fmi2Error" in str(e)
        assert len(e.result.samples) == 51 and e.result.samples["time"][-1] == pytest.approx(T_FAIL, abs=1e-15)
        last = max(i for i, c in enumerate(calls) if c == failing)
        assert calls[last + 1:] == ["freeInstance"], (failing, calls[last - 2:])
        r = simulate(good_system(fmus), stop_time=1.0, step_size=0.01)  # and the process goes on
        assert r.samples["plant.y"][-1] == pytest.approx(GOOD_Y1, rel=1e-12)


# ---------------------------------------------------------------------------------- other exceptions
@pytest.mark.parametrize("exc, status", [(ValueError("the progress bar broke"), "exception"),
                                         (KeyboardInterrupt(), "interrupted")])
def test_an_exception_while_running_keeps_the_rows(fmus, exc, status):
    """A progress callback that raises (or Ctrl-C, which Python delivers as KeyboardInterrupt
    wherever the master is) used to propagate as it was, and the rows computed so far were lost."""
    def progress(t, stop):
        if t >= 0.5:
            raise exc

    with pytest.raises(MasterError) as info:
        simulate(good_system(fmus), stop_time=1.0, step_size=H, progress=progress)
    e = info.value
    assert e.status == status and e.result.status == status and e.time == pytest.approx(0.5, abs=1e-12)
    t = e.result.samples["time"]
    np.testing.assert_allclose(t, np.arange(51) * H, rtol=0, atol=1e-15)
    np.testing.assert_allclose(e.result.samples["plant.y"], (1 - 2 * H) ** np.arange(51), rtol=1e-12)
    if status == "exception":
        assert e.__cause__ is exc and "the progress bar broke" in str(e)


def test_a_budget_shorter_than_the_set_up_still_takes_one_step(fmus):
    """The budget counts from the start of the run (instantiation included) and is read before
    every step but the first: a set-up that used it all up gives exactly one step past t0 (the
    check every 64 steps it replaced took 64; tests/test_simulate_cli.py relies on a row past t0)."""
    with pytest.raises(MasterError) as info:
        simulate(good_system(fmus), stop_time=1.0, step_size=H, max_wall_time=1e-9)
    e = info.value
    assert e.status == "timeout" and e.result.steps == 1
    np.testing.assert_allclose(e.result.samples["time"], [0.0, H], rtol=0, atol=1e-15)
