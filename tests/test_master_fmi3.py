"""The master with FMI 3.0 co-simulation FMUs, alone and mixed with FMI 2.0 ones.

FMUs: the acrobat pair with the FMI 3.0 plant (``AcrobatPlant3.fmu``, C, no event mode) and the
FMI 2.0 controller; the FMI 3.0 event test FMUs of tests/fmi3_event_fmus (Stair: time events
announced as nextEventTime; BouncingBall: a state event inside the FMU; Sawtooth: a state event on
the integral of its input; all with hasEventMode and mightReturnEarlyFromDoStep); the FMI 2.0
pythonfmu integrator and gain of tests/fmus.

References: the closed forms of tests/fmi3_event_fmus (stair_event_times: t_k = k * period as a
double, the FMU's own; bounce_times; sawtooth_event_times in exact rational arithmetic), the ball's
apex t_n + e^n v_1 / g, the integral of the staircase, and the acrobat pair's closed-form arrival
(test_cosim_acrobat's bound). Tolerances:

- ``FMU_EVENT_TOL = 1e-12`` s for an event the FMU places itself (early return): the FMU computes its
  event time in floating point (the ball's from square roots summed over 11 flights), the closed
  form in another order or exactly: rounding only, measured <= 4.5e-16 s; the master adds nothing
  (it steps the other FMUs to the very double the FMU returned at).
- a state event the master brackets (a sign change of an output): its right end within
  ``event_tolerance`` (1e-12 s, the master's bracket) after the root, plus rounding of the closed form.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import simulate_fmu

from cosim import Component, ConfigurationError, Connection, MasterError, System, read_ssp, simulate, write_ssp
from cosim import Master
from fmi3_event_fmus import bounce_times, build_event_fmu, sawtooth_event_times, stair_event_times, stair_levels
from fmu_fixtures import built_fmus  # noqa: F401  (fixture)

from acrobat.problem import diver_problem
from acrobat.simulation import acrobat_system, simulate_problem
from master_test_fmus import build_test_fmu

ROOT = Path(__file__).resolve().parents[1]
FMU_SRC = Path(__file__).resolve().parent / "fmus"
ARRIVAL_TOL = 1e-8  # rad: the acrobat pair's bound (test_cosim_acrobat)
FMU_EVENT_TOL = 1e-12  # s: see the module docstring
BRACKET_TOL = 1e-12  # s: the master's default event_tolerance
G, E, H0 = 9.81, 0.7, 1.0  # BouncingBall's defaults


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("fmi3_master")
    built = {name: build_event_fmu(name, out) for name in ("Stair", "Sawtooth", "BouncingBall")}
    for key, script in (("integrator", "cosim_test_integrator.py"), ("gain", "cosim_test_gain.py")):
        built[key] = build_test_fmu(FMU_SRC / script, dest=out,
                                    canGetAndSetFMUstate="true", canHandleVariableCommunicationStepSize="true")
    return built


def stair_system(fmus) -> System:
    """Stair (FMI 3.0) drives Sawtooth (FMI 3.0) and the integrator (FMI 2.0)."""
    return System([Component("stair", fmus["Stair"]), Component("saw", fmus["Sawtooth"]),
                   Component("integ", fmus["integrator"])],
                  [Connection("stair", "y", "saw", "u"), Connection("stair", "y", "integ", "u")], name="stairs")


def ball_system(fmus) -> System:
    """BouncingBall (FMI 3.0) into a gain k = 2 (FMI 2.0, direct feedthrough)."""
    return System([Component("ball", fmus["BouncingBall"]), Component("gain", fmus["gain"], {"k": 2.0})],
                  [Connection("ball", "h", "gain", "u")], name="ball")


def times(result, kind, variable=None, component=None):
    return [e.time for e in result.events if e.kind == kind and (variable is None or e.variable == variable)
            and (component is None or e.component == component)]


def same_bits(a, b) -> bool:
    return a.dtype == b.dtype and all(np.array_equal(a[c].view(np.uint64), b[c].view(np.uint64))
                                      for c in a.dtype.names)


# ------------------------------------------------------------------------------ the acrobat pair
@pytest.mark.parametrize("mode", ["schedule", "feedback"])
def test_the_acrobat_pair_with_the_fmi3_plant(built_fmus, mode):
    """Controller (FMI 2.0, pythonfmu) + AcrobatPlant3 (FMI 3.0, C): the arrival error within 1e-8 rad
    at 50/10/1 ms, and every sample and event bit for bit those of the pair with the FMI 2.0 plant
    (the same C model on the same steps)."""
    fmi3 = dict(built_fmus, AcrobatPlant=built_fmus["AcrobatPlant3"])
    problem = diver_problem()
    for step in (0.05, 0.01, 0.001):
        run3 = simulate_problem(problem, fmi3, step=step, mode=mode)
        run2 = simulate_problem(problem, built_fmus, step=step, mode=mode)
        assert run3.summary["status"] == "success"
        assert run3.summary["arrival_error"] <= ARRIVAL_TOL, (step, run3.summary["arrival_error"])
        assert same_bits(run3.result.samples, run2.result.samples), step
        assert [(e.time, e.kind, e.variable) for e in run3.result.events] == \
               [(e.time, e.kind, e.variable) for e in run2.result.events]


def test_an_ssp_file_with_an_fmi3_component(built_fmus, tmp_path):
    """The pair with the FMI 3.0 plant written to an SSP file (its ParameterBindings, connectors typed
    from Float64 as ssc:Real) and read back runs bit for bit as the system it was written from."""
    problem = diver_problem()
    system = acrobat_system(problem, dict(built_fmus, AcrobatPlant=built_fmus["AcrobatPlant3"]))
    ssp = write_ssp(system, tmp_path / "pair3.ssp", stop_time=1.5)
    read = read_ssp(ssp, extract_to=tmp_path / "x")
    assert [c.name for c in read.components] == [c.name for c in system.components]
    options = dict(stop_time=1.5, step_size=0.01, time_event_outputs={"controller": ["t_next_switch", "t_arrival"]},
                   state_event_outputs={"controller": {"switching_function": +1}})
    direct, via_file = simulate(system, **options), simulate(read, **options)
    assert same_bits(direct.samples, via_file.samples) and len(direct.events) == len(via_file.events) > 0
    # through the command, against the same pair with the FMI 2.0 plant: results.csv and events.csv byte
    # for byte (the plant's Boolean `valid` written as the FMI 2.0 one, 1, not True)
    ssp2 = write_ssp(acrobat_system(problem, built_fmus), tmp_path / "pair2.ssp", stop_time=1.5)
    for path in (ssp, ssp2):
        res = subprocess.run([sys.executable, "-m", "cosim", str(path), "--out", str(tmp_path / path.stem)], cwd=ROOT,
                             capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stderr
    for name in ("results.csv", "events.csv"):
        assert (tmp_path / "pair3" / name).read_bytes() == (tmp_path / "pair2" / name).read_bytes(), name


# --------------------------------------------------------------- time and state events inside a step
def test_stair_drives_sawtooth_and_an_fmi2_integrator_with_every_event_exact(fmus):
    """Grid 0.2 s; Stair's jumps at k * 0.3 s (announced by nextEventTime) are hit exactly (the same
    doubles), Sawtooth's state events (its early returns) are at the closed-form times of the exact
    integral of the staircase, and the FMI 2.0 integrator of the staircase ends at the exact 7.7."""
    result = simulate(stair_system(fmus), stop_time=2.0, step_size=0.2)
    assert result.status == "success", result.message
    assert times(result, "time", "nextEventTime", "stair") == stair_event_times(0.3, 2.0)
    saw = times(result, "internal", "earlyReturn", "saw")
    exact = sawtooth_event_times(1.0, stair_levels(0.3, 1.0, 2.0), 2.0)
    # Sawtooth's event at 1.2 s coincides with Stair's jump: the step ends there for Stair's announcement
    # and Sawtooth asks for event handling at the step's end (no early return)
    assert 1.2 in exact and 1.2 not in saw and 1.2 in times(result, "internal", "eventHandlingNeeded", "saw")
    located = sorted(saw + [1.2])
    assert len(located) == len(exact) == 7
    assert max(abs(a - b) for a, b in zip(located, exact)) <= FMU_EVENT_TOL
    samples = result.samples
    assert samples["saw.count"][-1] == 7 and samples["stair.y"][-1] == 7.0
    # the integral of the staircase: 0.3 * (1 + 2 + ... + 6) + 0.2 * 7 = 7.7 (exact inputs at every jump)
    assert samples["integ.y"][-1] == pytest.approx(7.7, abs=1e-12)  # rounding of 17 additions
    # every event instant has two rows: before (the old level) and after (the new one)
    for t_k, (_t, level) in zip(stair_event_times(0.3, 2.0), stair_levels(0.3, 1.0, 2.0)[1:]):
        rows = samples[samples["time"] == t_k]
        assert len(rows) == 2 and list(rows["stair.y"]) == [level - 1.0, level], t_k
    # the grid is kept: every t0 + n*h is a row
    grid = [n * 0.2 for n in range(11)]
    assert all(np.any(samples["time"] == t) for t in grid[:-1]) and samples["time"][-1] == 2.0


def test_fmpy_simulate_fmu_sees_the_same_sawtooth_events(fmus):
    """The same Sawtooth fed with the same staircase, through fmpy.simulate_fmu with event mode and early
    return (its input signal jumps where Stair jumps): it sees the same events (fmpy honours early
    return), so our event times agree with an independent importer to rounding."""
    steps = stair_levels(0.3, 1.0, 2.0)
    rows = [(0.0, 1.0)]
    for t, u in steps[1:]:
        rows += [(t, rows[-1][1]), (t, u)]
    rows.append((2.0, rows[-1][1]))
    signal = np.array(rows, dtype=[("time", np.float64), ("u", np.float64)])
    theirs = simulate_fmu(fmus["Sawtooth"], output_interval=0.2, stop_time=2.0, input=signal, use_event_mode=True,
                          early_return_allowed=True)
    seen = [float(theirs["time"][np.argmax(theirs["count"] >= k)]) for k in range(1, 8)]
    ours = simulate(stair_system(fmus), stop_time=2.0, step_size=0.2)
    counts = ours.samples["saw.count"]
    located = [float(ours.samples["time"][np.argmax(counts >= k)]) for k in range(1, 8)]
    assert max(abs(a - b) for a, b in zip(located, seen)) <= FMU_EVENT_TOL


def test_ball_bounces_and_apexes_located_with_fmi3_rollback(fmus):
    """BouncingBall (FMI 3.0) into an FMI 2.0 gain, grid 0.1 s: the 11 impacts are the FMU's early
    returns (to rounding of the closed form); the 10 apexes (v falls through 0) are state events the
    master brackets by rolling the FMI 3.0 ball back with fmi3Get/SetFMUState, each within the
    bracket tolerance after the closed-form apex t_n + e^n v_1 / g; the three state-saving policies
    give the same samples bit for bit."""
    impacts = bounce_times(H0, G, E, 0.1)
    v1 = math.sqrt(2.0 * G * H0)
    apexes = [t + E ** n * v1 / G for n, t in enumerate(impacts[:-1], 1)]
    runs = {policy: simulate(ball_system(fmus), stop_time=3.0, step_size=0.1, state_saving=policy,
                             state_event_outputs={"ball": {"v": -1}}) for policy in ("always", "predict", "checkpoint")}
    for policy, result in runs.items():
        assert result.status == "success", result.message
        found = times(result, "internal", "earlyReturn", "ball")
        assert len(found) == len(impacts) == 11
        assert max(abs(a - b) for a, b in zip(found, impacts)) <= FMU_EVENT_TOL, policy
        located = times(result, "state", "v")
        assert len(located) == 10
        for t_found, apex in zip(located, apexes):
            assert -1e-15 <= t_found - apex <= BRACKET_TOL + 1e-15, (policy, t_found, apex)  # + rounding of apex
        assert result.rollbacks > 0
        # the gain (FMI 2.0) follows the ball's height: y = 2 h at every row but the left rows of the events
        # (there the exchange has not happened yet: the gain still holds its input of the step start)
        s = result.samples
        left = np.append(s["time"][:-1] == s["time"][1:], False)
        assert np.array_equal(s["gain.y"][~left], 2.0 * s["ball.h"][~left]) and left.sum() >= 21
        assert all(s["gain.y"][s["time"] == t][-1] == 0.0 for t in found)  # on the floor at each impact
        assert same_bits(result.samples, runs["always"].samples), policy
    assert runs["checkpoint"].replayed_steps > 0


def test_without_events_the_fmi3_fmus_handle_their_events_themselves(fmus):
    """``events=False`` (the fixed-step baseline): no event mode, no early return; the FMUs make their
    changes inside their steps (the same counts at the end), the rows are the grid only."""
    result = simulate(stair_system(fmus), stop_time=2.0, step_size=0.2, events=False)
    assert result.status == "success" and not [e for e in result.events if e.kind == "internal"]
    assert len(result.samples) == 11 and result.samples["saw.count"][-1] == 7 and result.samples["stair.y"][-1] == 7.0


# ------------------------------------------------------------------------------ Discard, terminate
def _spy_master(system, unit_name, on_step, **options):
    """A Master whose generated step code calls ``on_step(unit, real_do_step, args)`` for one FMU's
    fmi3DoStep (as test_reliability_faults wraps the C functions the generated code calls)."""

    class Spy(Master):
        def _codegen(self):
            super()._codegen()
            unit = self.by_name[unit_name]
            k = self.units.index(unit)
            real = self._env[f"d_{k}"]
            self._env[f"d_{k}"] = lambda *args: on_step(unit, real, args)

    return Spy(system, **options)


def test_fmi3_discard_is_retried_from_the_restored_fmi3_state(fmus):
    """Stair's fmi3DoStep returns fmi3Discard (without stepping) for any step longer than 0.1 s that
    starts in [0.4, 1.0) s: the master restores every FMU (FMI 3.0 and 2.0) and retries with half the
    step. The events and the integral are those of an undisturbed run (to rounding of other steps)."""
    def on_step(unit, real, args):
        t, h = args[1], args[2]
        if 0.4 <= t < 1.0 and h > 0.1 + 1e-12:
            return 2  # fmi3Discard
        return real(*args)

    result = _spy_master(stair_system(fmus), "stair", on_step, stop_time=2.0, step_size=0.2).run()
    plain = simulate(stair_system(fmus), stop_time=2.0, step_size=0.2)
    assert result.status == "success", result.message
    discards = [e for e in result.events if e.kind == "discard"]
    assert discards and all(e.component == "stair" and 0.4 <= e.time < 1.0 for e in discards)
    assert times(result, "time", "nextEventTime") == times(plain, "time", "nextEventTime")
    saw = sorted(times(result, "internal", "earlyReturn", "saw") + times(result, "internal", "eventHandlingNeeded",
                                                                          "saw"))
    assert max(abs(a - b) for a, b in zip(sorted(set(saw)), sawtooth_event_times(1.0, stair_levels(), 2.0))) \
        <= FMU_EVENT_TOL
    assert result.samples["integ.y"][-1] == pytest.approx(7.7, abs=1e-12)


def test_terminate_simulation_ends_the_run_with_its_rows(fmus):
    """An fmi3DoStep that sets terminateSimulation (the flag written after Stair's real step from
    t = 1.0 s on) ends the run: status 'terminated', naming the FMU and fmi3DoStep, rows up to there."""
    def on_step(unit, real, args):
        status = real(*args)
        if args[1] >= 1.0 - 1e-12:
            unit.flags[1].value = True  # terminateSimulation
        return status

    with pytest.raises(MasterError) as info:
        _spy_master(stair_system(fmus), "stair", on_step, stop_time=2.0, step_size=0.2).run()
    err = info.value
    assert (err.status, err.component, err.function) == ("terminated", "stair", "fmi3DoStep")
    assert "terminateSimulation" in str(err) and err.result.samples["time"][-1] == pytest.approx(1.0)
    # the FMU's own log lines (FMI 3.0's callback, routed to the instance) come with the error
    assert any("[logEvents] event handled at t = " in line for line in err.log), err.log


def _with_capabilities(src: Path, dst: Path, event_mode: bool, early_return: bool) -> Path:
    """``src`` declaring ``hasEventMode`` and ``mightReturnEarlyFromDoStep`` as given (the binary does
    what the instantiation asks: it honours either only when the importer requests it)."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for name in zin.namelist():
            data = zin.read(name)
            if name == "modelDescription.xml":
                data = data.replace(b'hasEventMode="true"', f'hasEventMode="{str(event_mode).lower()}"'.encode())
                data = data.replace(b'mightReturnEarlyFromDoStep="true"',
                                    f'mightReturnEarlyFromDoStep="{str(early_return).lower()}"'.encode())
            zout.writestr(name, data)
    return dst


@pytest.mark.parametrize("event_mode,early_return", [(True, False), (False, True), (False, False)])
def test_each_capability_alone(fmus, tmp_path, event_mode, early_return):
    """Stair and Sawtooth declaring one capability or none. Event mode alone: Stair's jumps come as
    nextEventTime and are hit exactly, so Sawtooth's input changes exactly there and its events
    (inside its steps, made by the FMU itself) follow the exact integral: the same count. Early return
    alone: both FMUs stop at their events, which the master records at the closed-form times. Neither:
    the FMUs make their changes inside their steps; the master sees them on the grid only."""
    made = {n: _with_capabilities(fmus[n], tmp_path / f"{n}.fmu", event_mode, early_return)
            for n in ("Stair", "Sawtooth")}
    result = simulate(stair_system(dict(fmus, **made)), stop_time=2.0, step_size=0.2)
    assert result.status == "success", result.message
    exact_saw = sawtooth_event_times(1.0, stair_levels(), 2.0)
    stair = sorted(times(result, "time", "nextEventTime", "stair") + times(result, "internal", "earlyReturn", "stair"))
    if event_mode or early_return:
        assert stair == stair_event_times(0.3, 2.0)  # the FMU's own doubles
        assert result.samples["saw.count"][-1] == len(exact_saw)
        assert result.samples["integ.y"][-1] == pytest.approx(7.7, abs=1e-12)
    if early_return:  # (without event mode Sawtooth's event at 1.2 s, where Stair's step ends too, is the
        # end of its step: it makes the change itself and says nothing; with event mode it asks for handling)
        saw = sorted(set(times(result, "internal", component="saw")))
        expected = exact_saw if event_mode else [t for t in exact_saw if t not in stair_event_times(0.3, 2.0)]
        assert len(saw) == len(expected) and max(abs(a - b) for a, b in zip(saw, expected)) <= FMU_EVENT_TOL
    if not event_mode:
        assert not times(result, "internal", "eventHandlingNeeded")
    if not (event_mode or early_return):
        assert not [e for e in result.events if e.kind in ("time", "internal")]
        assert len(result.samples) == 11  # the grid only


def test_an_early_return_after_another_fmu_stepped_on_needs_saved_states(fmus, tmp_path):
    """Stair and Sawtooth both may return early; Stair steps first. Where Sawtooth returns early,
    Stair has already stepped the whole step: without FMU states (declared canGetAndSetFMUState =
    false) the master cannot step it back and says so, naming the FMU and the time; the rows so far
    are kept."""
    stateless = {}
    for name in ("Stair", "Sawtooth"):
        stateless[name] = tmp_path / f"{name}.fmu"
        with zipfile.ZipFile(fmus[name]) as zin, zipfile.ZipFile(stateless[name], "w", zipfile.ZIP_DEFLATED) as zout:
            for entry in zin.namelist():
                data = zin.read(entry)
                if entry == "modelDescription.xml":
                    data = data.replace(b'canGetAndSetFMUState="true"', b'canGetAndSetFMUState="false"')
                zout.writestr(entry, data)
    with pytest.raises(MasterError) as info:
        simulate(stair_system(dict(fmus, **stateless)), stop_time=2.0, step_size=0.2)
    err = info.value
    first_saw_event = sawtooth_event_times(1.0, stair_levels(), 2.0)[0]
    assert (err.status, err.component, err.function) == ("event", "saw", "fmi3DoStep")
    assert f"at t = {first_saw_event!r} s after other FMUs had stepped further" in str(err)
    assert "canGetAndSetFMUState" in str(err) and err.result.samples["time"][-1] < first_saw_event


# ------------------------------------------------------------------------------ refusals by name
def _with_variable(src: Path, dst: Path, xml: str) -> Path:
    """``src`` with one more variable in its modelDescription.xml's ModelVariables."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for name in zin.namelist():
            data = zin.read(name)
            if name == "modelDescription.xml":
                data = data.replace(b"</ModelVariables>", xml.encode() + b"\n</ModelVariables>")
            zout.writestr(name, data)
    return dst


def test_what_fmi3_the_master_does_not_do_is_refused_by_name(fmus, tmp_path):
    stair = fmus["Stair"]
    clock = _with_variable(stair, tmp_path / "clock.fmu",
                           '<Clock name="tick" valueReference="90" causality="input" variability="discrete" '
                           'intervalVariability="triggered"/>')
    with pytest.raises(ConfigurationError, match=r"declares FMI 3.0 clocks \(tick\): clocks are not supported"):
        simulate(System([Component("s", clock)]), stop_time=1.0, step_size=0.1, validate=False)
    f32 = _with_variable(stair, tmp_path / "f32.fmu",
                         '<Float32 name="y32" valueReference="91" causality="output" variability="continuous"/>')
    with pytest.raises(ConfigurationError, match=r"s\.y32.*type Float32 is not supported \(FMI 3.0: Float64, Int32"):
        simulate(System([Component("s", f32)]), stop_time=1.0, step_size=0.1, validate=False, record=["s.y32"])
    array = _with_variable(stair, tmp_path / "array.fmu",
                           '<Float64 name="ys" valueReference="92" causality="output" variability="continuous">'
                           '<Dimension start="2"/></Float64>')
    with pytest.raises(ConfigurationError, match=r"s\.ys.*array variables \(FMI 3.0 Dimension\) are not supported"):
        simulate(System([Component("s", array)]), stop_time=1.0, step_size=0.1, validate=False, record=["s.ys"])
    # the default record leaves out what it cannot record (the Float32 and the array output)
    assert simulate(System([Component("s", f32)]), stop_time=0.2, step_size=0.1, validate=False).columns == ("s.y",)
    # FMI 3.0 platform folders: an FMU without x86_64-linux names what it needs and what it has
    other = tmp_path / "other.fmu"
    with zipfile.ZipFile(stair) as zin, zipfile.ZipFile(other, "w") as zout:
        for name in zin.namelist():
            zout.writestr(name.replace("x86_64-linux", "aarch64-darwin"), zin.read(name))
    with pytest.raises(ConfigurationError, match=r"needs binaries/x86_64-linux/Stair.so; the FMU has binaries for "
                                                 r"aarch64-darwin"):
        simulate(System([Component("s", other)]), stop_time=1.0, step_size=0.1)


def test_python_m_cosim_runs_an_ssp_file_with_fmi3_and_fmi2_fmus(fmus, tmp_path):
    """The command declares no event outputs, yet the FMI 3.0 FMUs' own events are synchronised (event
    mode and early return are the FMUs' offer): two rows at each, the closed-form times in events.csv."""
    ssp = write_ssp(stair_system(fmus), tmp_path / "stairs.ssp", stop_time=2.0)
    res = subprocess.run([sys.executable, "-m", "cosim", str(ssp), "--out", str(tmp_path / "out"), "--step", "0.2"],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["status"] == "success"
    events = (tmp_path / "out" / "events.csv").read_text().splitlines()
    stair_rows = [line for line in events if ",time,stair,nextEventTime," in line]
    assert [float(line.split(",")[0]) for line in stair_rows] == stair_event_times(0.3, 2.0)
