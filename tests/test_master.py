"""The generic co-simulation master (``cosim``) on small pythonfmu test FMUs built into tmp_path.

Test FMUs (tests/fmus/, one unique script and class name each, docs/fmi-findings.md: shared
``sys.modules``): an exact integrator y' = gain*u, a relay with hysteresis and a switching
function, a schedule announcing two time events, a static gain (feedthrough by default) and a
clock that discards or raises at t_fail. Reference values are closed-form solutions of these
systems (piecewise linear in t), so each tolerance is rounding only unless stated.
"""
from __future__ import annotations

import json
import logging
import re
import subprocess
import sys
import textwrap
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from cosim import (AlgebraicLoopError, Component, ConfigurationError, Connection, MasterError, System, read_ssp,
                   simulate, write_ssp)
from cosim.graph import exchange_waves
from cosim.master import exact_step
from cosim.ssp import fmpy_parameter_set
from master_test_fmus import build_test_fmu

ROOT = Path(__file__).resolve().parents[1]
FMU_SRC = Path(__file__).resolve().parent / "fmus"
SCRIPTS = {"integrator": "cosim_test_integrator.py", "relay": "cosim_test_relay.py",
           "schedule": "cosim_test_schedule.py", "gain": "cosim_test_gain.py", "faulty": "cosim_test_faulty.py"}

# relay loop: y(0) = 0, u = +1 until y = HI, then -1 until y = LO, ...: a triangle wave
HI, LO = 0.7531, -0.2
T1 = HI
T2 = T1 + (HI - LO)
T3 = T2 + (HI - LO)


@pytest.fixture(scope="session")
def fmus(tmp_path_factory) -> dict[str, Path]:
    """Build the test FMUs once per session (pythonfmu's builder; state handling declared)."""
    dest = tmp_path_factory.mktemp("cosim_fmus")
    built = {}
    for key, script in SCRIPTS.items():
        built[key] = build_test_fmu(FMU_SRC / script, dest=dest,
                                    needsExecutionTool="true", canGetAndSetFMUstate="true",
                                    canSerializeFMUstate="true", canHandleVariableCommunicationStepSize="true")
    return built


@pytest.fixture(scope="session")
def fmus_stateless(tmp_path_factory) -> dict[str, Path]:
    """The integrator and the faulty clock built with pythonfmu's default canGetAndSetFMUstate=false."""
    dest = tmp_path_factory.mktemp("cosim_fmus_stateless")
    return {key: build_test_fmu(FMU_SRC / SCRIPTS[key], dest=dest)
            for key in ("integrator", "faulty")}


def relay_system(fmus, continuous=1.0, y0=0.0):
    return System([Component("plant", fmus["integrator"], {"y0": y0}),
                   Component("ctrl", fmus["relay"], {"hi": HI, "lo": LO, "continuous": continuous})],
                  [Connection("plant", "y", "ctrl", "y"), Connection("ctrl", "u", "plant", "u")], name="relay_loop")


def triangle(t):
    """Exact y(t) of the relay loop (three switches before t = 3)."""
    t = np.asarray(t, dtype=float)
    return np.select([t <= T1, t <= T2, t <= T3], [t, HI - (t - T1), LO + (t - T2)], HI - (t - T3))


STATE = {"ctrl": ["switching_function"]}


# ------------------------------------------------------------------------------------ state events
@pytest.mark.parametrize("continuous", [1.0, 0.0])
def test_state_events_located_to_tolerance(fmus, continuous):
    r = simulate(relay_system(fmus, continuous), stop_time=3.0, step_size=0.01, state_event_outputs=STATE)
    ev = [e for e in r.events if e.kind == "state"]
    assert [e.component + "." + e.variable for e in ev] == ["ctrl.switching_function"] * 3
    for e, exact in zip(ev, (T1, T2, T3)):
        # right end of a bracket of width <= 1e-12 s around the root: at or after it (1e-13 s for the
        # rounding of y = t in the integrator), within 1e-10 s (the brief's bound)
        assert -1e-13 <= e.time - exact <= 1e-10
        assert np.sign(e.left) != np.sign(e.right)
    assert r.n_events == 3 and r.success
    # y follows the exact triangle wave on the whole grid (the integrator is exact for piecewise
    # constant u); each switch late by <= 1e-12 s (the bracket) shifts y by <= 2e-12: 3 switches
    s = r.samples
    np.testing.assert_allclose(s["plant.y"], triangle(s["time"]), rtol=0, atol=3 * 2e-12 + 1e-13)


def test_event_rows_left_then_right(fmus):
    r = simulate(relay_system(fmus), stop_time=3.0, step_size=0.01, state_event_outputs=STATE)
    s = r.samples
    t_first = [e.time for e in r.events if e.kind == "state"][0]
    rows = np.flatnonzero(s["time"] == t_first)
    assert len(rows) == 2 and rows[1] == rows[0] + 1
    left, right = s[rows[0]], s[rows[1]]
    assert (left["ctrl.u"], right["ctrl.u"]) == (1.0, -1.0)    # the command switches at the event
    assert left["plant.y"] == right["plant.y"]                  # the state is continuous
    assert (left["ctrl.switches"], right["ctrl.switches"]) == (0.0, 1.0)
    assert np.all(np.diff(s["time"]) >= 0)                      # time never goes back
    grid = s["time"][np.isin(s["time"], [e.time for e in r.events], invert=True)]
    np.testing.assert_array_equal(grid, np.arange(301) * 0.01)  # t0 + n*h, not a running sum


@pytest.mark.parametrize("hi, lo, h", [
    (0.5, 0.495, 0.01),            # the second crossing comes half a step after the first
    (0.76, 0.0, 0.01),             # the first crossing is on a grid point (up to the rounding of y)
    (0.123456789, -0.987654321, 0.05),
    (2.0 ** -20, -(2.0 ** -21), 1e-3),  # crossings much shorter than a step apart
])
def test_state_events_close_together_or_on_the_grid(fmus, hi, lo, h):
    system = relay_system(fmus).with_parameters("ctrl", hi=hi, lo=lo)
    exact = [hi, hi + (hi - lo), hi + 2 * (hi - lo)]
    r = simulate(system, stop_time=exact[-1] + 0.5 * (hi - lo), step_size=h, state_event_outputs=STATE)
    times = [e.time for e in r.events if e.kind == "state"]
    assert len(times) == 3
    for got, want in zip(times, exact):
        assert -1e-13 <= got - want <= 1e-10
    assert np.all(np.diff(r.samples["time"]) >= 0)


def test_direction_selects_falling_crossings(fmus):
    """direction -1: only + -> - crossings are located (the relay's up -> down switches); the
    down -> up switch then happens unseen at the next grid point, 0.0069 s late."""
    r = simulate(relay_system(fmus), stop_time=3.0, step_size=0.01,
                 state_event_outputs={"ctrl": {"switching_function": -1}})
    ev = [e for e in r.events if e.kind == "state"]
    assert len(ev) == 2 and all(e.left > 0 >= e.right for e in ev)
    assert abs(ev[0].time - T1) <= 1e-10
    late = 1.71 - T2                       # the unseen switch at the grid point after T2
    assert abs(ev[1].time - (T3 + 2 * late)) <= 1e-10


def test_rollback_and_replay_are_bit_identical(fmus):
    """'always' saves before every step, 'predict' only when a crossing is predicted, 'checkpoint'
    restores a checkpoint and replays the steps up to the crossing: the same bits in every case."""
    system = relay_system(fmus)
    runs = {p: simulate(system, stop_time=3.0, step_size=0.01, state_event_outputs=STATE, state_saving=p,
                        checkpoint_interval=37) for p in ("always", "predict", "checkpoint")}
    ref = runs["always"]
    for policy, r in runs.items():
        assert r.samples.dtype == ref.samples.dtype
        for name in ref.samples.dtype.names:
            np.testing.assert_array_equal(r.samples[name], ref.samples[name], err_msg=f"{policy}: {name}")
        assert [(e.time, e.kind) for e in r.events] == [(e.time, e.kind) for e in ref.events]
    assert runs["checkpoint"].replayed_steps > 0          # the replay path really ran
    assert runs["predict"].state_saves < runs["always"].state_saves / 5


def test_fixed_step_baseline_differs_by_order_h(fmus):
    h = 0.01
    exact = simulate(relay_system(fmus), stop_time=3.0, step_size=h, state_event_outputs=STATE)
    fixed = simulate(relay_system(fmus), stop_time=3.0, step_size=h, events=False, state_event_outputs=STATE)
    assert fixed.rollbacks == 0 and len(fixed.samples) == 301
    assert [e.kind for e in fixed.events] == ["step-end"] * 3
    # fixed step sees y >= HI first at t = 0.76: u switches 0.0069 s late, so y is low by 2*0.0069 afterwards
    grid = np.isin(exact.samples["time"], [e.time for e in exact.events], invert=True)
    diff = (fixed.samples["plant.y"] - exact.samples["plant.y"][grid])[fixed.samples["time"] <= 1.7]
    late = 0.76 - T1  # up to t = 1.7, before the next switch of either run
    assert abs(np.max(np.abs(diff)) - 2 * late) < 1e-12 and 2 * late < 2 * h


def test_without_fmu_state_events_are_seen_at_step_ends(fmus, fmus_stateless, caplog):
    """An FMU that does not declare canGetAndSetFMUstate cannot be rolled back: the master says so
    and falls back to detecting the sign change at the step end (the fixed-step result)."""
    system = System([Component("plant", fmus_stateless["integrator"]),
                     Component("ctrl", fmus["relay"], {"hi": HI, "lo": LO})],
                    [Connection("plant", "y", "ctrl", "y"), Connection("ctrl", "u", "plant", "u")])
    with caplog.at_level(logging.WARNING, logger="cosim"):
        r = simulate(system, stop_time=1.0, step_size=0.01, state_event_outputs=STATE)
    assert [(e.kind, e.time) for e in r.events] == [("step-end", 0.76)]
    assert "plant" in r.message and "--handle-state" in r.message
    assert any("cannot vary its step or save its state" in rec.getMessage() for rec in caplog.records)
    with pytest.raises(MasterError) as info:  # and an fmi2Discard cannot be retried
        simulate(System([Component("f", fmus_stateless["faulty"], {"t_fail": 0.5, "h_ok": 0.003})]),
                 stop_time=0.6, step_size=0.01)
    assert (info.value.status, info.value.time, len(info.value.result.samples)) == ("discard", 0.5, 51)


# ------------------------------------------------------------------------------------ time events
def schedule_system(fmus, t_on=0.3217, t_off=0.6789):
    return System([Component("src", fmus["schedule"], {"t_on": t_on, "t_off": t_off}),
                   Component("plant", fmus["integrator"])], [Connection("src", "v", "plant", "u")])


def test_time_events_hit_exactly(fmus):
    t_on, t_off = 0.3217, 0.6789
    r = simulate(schedule_system(fmus, t_on, t_off), stop_time=1.0, step_size=0.01,
                 time_event_outputs={"src": ["t_next_on", "t_next_off"]})
    ev = [e for e in r.events if e.kind == "time"]
    # the schedule compares t == t_on exactly: it switches there only if the step ends there bit for bit
    assert [(e.time, e.variable) for e in ev] == [(t_on, "t_next_on"), (t_off, "t_next_off")]
    s = r.samples
    assert np.count_nonzero(s["time"] == t_on) == 2 and np.count_nonzero(s["time"] == t_off) == 2
    assert abs(s["plant.y"][-1] - (t_off - t_on)) < 1e-14      # the exact integral of v
    # Integer and Boolean outputs are recorded too (as floats)
    np.testing.assert_array_equal(s["src.level"], s["src.v"])
    np.testing.assert_array_equal(s["src.on"], s["src.v"])
    assert s["src.v"][np.flatnonzero(s["time"] == t_on)[1] + 1] == 1.0
    fixed = simulate(schedule_system(fmus, t_on, t_off), stop_time=1.0, step_size=0.01, events=False)
    # fixed step: v = 1 on the steps ending in [0.33, 0.68): 35 steps of 0.01
    assert abs(fixed.samples["plant.y"][-1] - 0.35) < 1e-14
    assert 0 < abs(fixed.samples["plant.y"][-1] - s["plant.y"][-1]) <= 0.01


def test_exact_step_reaches_the_target_bit_for_bit():
    for t, t_end in [(0.001, 0.5), (0.1, 0.3217), (0.7, 0.7000000000001), (12345.678, 12345.6781), (0.0, 1e-300)]:
        h = exact_step(t, t_end)
        assert h > 0 and t + h == t_end


@given(st.floats(0.0, 1e4), st.floats(1e-9, 10.0))
def test_exact_step_property(t, dt):
    t_end = t + dt
    if t_end > t:
        h = exact_step(t, t_end)
        assert t + h == t_end and h > 0


def test_exchange_order_is_per_variable_not_per_component():
    """A.o1 depends on A.i1 only, A.o2 on nothing, B.o on B.i. A.o2 -> B.i, B.o -> A.i1 links the
    components both ways but no variable depends on itself: a valid order exists. A.o1 -> B.i
    instead closes the cycle A.o1 -> B.i -> B.o -> A.i1 -> A.o1: an algebraic loop."""
    ft = {"A": {"o1": {"i1"}, "o2": set()}, "B": {"o": {"i"}}}
    waves = exchange_waves(ft, [("A", "o2", "B", "i"), ("B", "o", "A", "i1")], {"A": ["o1", "o2"], "B": ["o"]})
    flat = [n for w in waves for n in w]
    assert flat.index(("get", "A", "o2")) < flat.index(("set", "B", "i")) < flat.index(("get", "B", "o")) \
        < flat.index(("set", "A", "i1")) < flat.index(("get", "A", "o1"))
    assert all(len({n[0] for n in w}) == 1 for w in waves)  # each wave only gets or only sets
    with pytest.raises(AlgebraicLoopError) as info:
        exchange_waves(ft, [("A", "o1", "B", "i"), ("B", "o", "A", "i1")], {"A": ["o1"], "B": ["o"]})
    assert set(info.value.loop) == {"A.o1", "B.i", "B.o", "A.i1"}


def test_stop_time_off_the_grid_ends_with_a_short_step(fmus):
    r = simulate(schedule_system(fmus), stop_time=0.1234, step_size=0.01)
    assert r.samples["time"][-1] == 0.1234 and len(r.samples) == 14
    np.testing.assert_array_equal(r.samples["time"][:-1], np.arange(13) * 0.01)


# ------------------------------------------------------------------------------------ coupling order
def test_feedthrough_order_uses_the_state_at_the_step_start(fmus):
    """y' = u, u = -k y through a feedthrough gain: with outputs propagated in feedthrough order the
    plant steps with u = -k y(t_n), so y(t_n) = y0 (1 - k h)^n exactly (a one-step delay would give
    y(t_1) = y0 with u(0) = 0)."""
    k, h, y0 = 2.0, 0.01, 1.0
    system = System([Component("plant", fmus["integrator"], {"y0": y0}), Component("gain", fmus["gain"], {"k": -k})],
                    [Connection("plant", "y", "gain", "u"), Connection("gain", "y", "plant", "u")])
    r = simulate(system, stop_time=1.0, step_size=h)
    n = np.arange(len(r.samples))
    np.testing.assert_allclose(r.samples["plant.y"], y0 * (1 - k * h) ** n, rtol=1e-12)
    np.testing.assert_allclose(r.samples["gain.y"], -k * r.samples["plant.y"], rtol=1e-15)


def test_algebraic_loop_is_an_error_naming_it(fmus):
    system = System([Component("g1", fmus["gain"]), Component("g2", fmus["gain"])],
                    [Connection("g1", "y", "g2", "u"), Connection("g2", "y", "g1", "u")])
    with pytest.raises(AlgebraicLoopError) as info:
        simulate(system, stop_time=1.0, step_size=0.1)
    assert set(info.value.loop) == {"g1.y", "g2.u", "g2.y", "g1.u"}
    assert "algebraic loop" in str(info.value) and "g1.y" in str(info.value)


# ------------------------------------------------------------------------------------ failures
def faulty_system(fmus, **params):
    return System([Component("f", fmus["faulty"], {"t_fail": 0.5, "mode": 1.0, **params})])


def test_discard_is_retried_with_shorter_steps(fmus, caplog):
    """pythonfmu turns a False from do_step into fmi2Discard with fmi2Terminated = true; after
    fmi2SetFMUstate the instance does step again (measured), so the master retries."""
    # a second FMU created after `f`: pythonfmu 0.7.0 sends f's messages through the logger callback
    # of the instance created last; the master routes them by instance name to 'cosim.fmu.f'
    system = System(faulty_system(fmus, h_ok=0.003).components + (Component("plant", fmus["integrator"]),))
    with caplog.at_level(logging.WARNING, logger="cosim.fmu"):
        r = simulate(system, stop_time=0.6, step_size=0.01)
    assert r.success and r.samples["f.y"][-1] == 0.6
    discards = [e for e in r.events if e.kind == "discard"]
    assert discards and discards[0].time == 0.5 and discards[0].right == discards[0].left / 2
    assert r.rollbacks >= len(discards)
    np.testing.assert_array_equal(r.samples["time"], np.arange(61) * 0.01)  # retries leave the grid intact
    fmu_records = [rec for rec in caplog.records if hasattr(rec, "fmi_category")]
    assert fmu_records and {rec.name for rec in fmu_records} == {"cosim.fmu.f"}
    assert fmu_records[0].fmi_category == "logStatusDiscard" and fmu_records[0].fmu_instance == "f"
    assert "cannot step past t_fail" in fmu_records[0].getMessage()


def test_discard_below_min_step_stops_with_partial_result(fmus):
    with pytest.raises(MasterError) as info:
        simulate(faulty_system(fmus, h_ok=0.003), stop_time=0.6, step_size=0.01, min_step=0.004)
    e = info.value
    assert (e.status, e.component, e.function, e.time) == ("discard", "f", "fmi2DoStep", 0.5)
    assert any("cannot step past t_fail = 0.5" in line for line in e.log)
    assert "min_step" in str(e) and "`f`" in str(e)
    assert e.result.samples["time"][-1] == 0.5 and len(e.result.samples) == 51
    with pytest.raises(MasterError) as info:
        simulate(faulty_system(fmus, h_ok=0.003), stop_time=0.6, step_size=0.01, respect_terminated=True)
    assert info.value.status == "terminated" and info.value.time == 0.5


def test_fatal_stops_at_once_and_the_host_survives(fmus, tmp_path):
    """In a child process: after a pythonfmu Fatal a later call can crash the host (docs/fmi-findings.md);
    the master must not call the failed instance again and must exit cleanly."""
    script = textwrap.dedent(f"""
        import json, sys
        sys.path.insert(0, {str(ROOT)!r})
        from cosim import System, Component, Connection, simulate, MasterError
        system = System([Component("clock", {str(fmus["faulty"])!r}, {{"t_fail": 0.5, "mode": 2.0}}),
                         Component("plant", {str(fmus["integrator"])!r}, {{"y0": 1.0}})],
                        [Connection("clock", "y", "plant", "u")])
        try:
            simulate(system, stop_time=1.0, step_size=0.1)
        except MasterError as e:
            e.result.write_csv({str(tmp_path / "partial.csv")!r})
            print(json.dumps(dict(message=str(e), status=e.status, component=e.component, function=e.function,
                                  time=e.time, log=list(e.log))))
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert (out["status"], out["component"], out["function"], out["time"]) == ("fatal", "clock", "fmi2DoStep", 0.5)
    assert any("about to raise" in line for line in out["log"])
    assert "fmi2Fatal" in out["message"] and "t = 0.5" in out["message"]
    from fmpy.util import read_csv
    partial = read_csv(tmp_path / "partial.csv")
    np.testing.assert_allclose(partial["time"], np.arange(6) * 0.1, rtol=0, atol=1e-15)
    # plant.y = 1 + int_0^t clock.y(step start) dt: the rows computed before the failure are kept
    assert partial["plant.y"][-1] == pytest.approx(1 + 0.1 * (0.1 + 0.2 + 0.3 + 0.4), abs=1e-14)


def test_wall_clock_budget_ends_the_run(fmus):
    with pytest.raises(MasterError) as info:
        simulate(relay_system(fmus), stop_time=1e4, step_size=1e-3, max_wall_time=0.05)
    e = info.value
    assert e.status == "timeout" and "max_wall_time" in str(e)
    assert 0 < e.result.samples["time"][-1] < 1e4 and e.result.wall_time_s < 5.0


# ------------------------------------------------------------------------------------ results
def test_progress_output_interval_and_csv(fmus, tmp_path):
    seen = []
    r = simulate(relay_system(fmus), stop_time=3.0, step_size=0.01, output_interval=0.1, state_event_outputs=STATE,
                 progress=lambda t, stop: seen.append((t, stop)), record=["plant.y", "ctrl.u", "plant.y0"])
    assert r.columns == ("plant.y", "ctrl.u", "plant.y0")
    assert seen and seen[-1] == (3.0, 3.0) and all(b[0] > a[0] for a, b in zip(seen, seen[1:]))
    assert 20 <= len(seen) <= 101
    grid = r.samples["time"][np.isin(r.samples["time"], [e.time for e in r.events], invert=True)]
    np.testing.assert_allclose(grid, np.arange(31) * 0.1, rtol=0, atol=1e-15)
    assert len(r.samples) == 31 + 2 * 3 and np.all(r.samples["plant.y0"] == 0.0)
    from fmpy.util import read_csv
    back = read_csv(r.write_csv(tmp_path / "out.csv"))
    assert back.dtype.names == r.samples.dtype.names
    for name in back.dtype.names:
        np.testing.assert_array_equal(back[name], r.samples[name])   # repr floats: exact round trip
    lines = r.write_events_csv(tmp_path / "events.csv").read_text().splitlines()
    assert lines[0].startswith('"time","kind"') and len(lines) == 4


def test_configuration_errors_name_the_field(fmus):
    good = relay_system(fmus)
    cases = [
        (dict(step_size=0.0), "`step_size`"),
        (dict(output_interval=0.015), "`output_interval`"),
        (dict(record=["plant.nope"]), "plant.nope"),
        (dict(time_event_outputs={"nobody": "t"}), "`time_event_outputs`"),
        (dict(state_event_outputs={"ctrl": {"switching_function": 2}}), "direction"),
        (dict(state_saving="sometimes"), "`state_saving`"),
    ]
    for kwargs, text in cases:
        opts = dict(stop_time=1.0, step_size=0.01) | kwargs
        with pytest.raises(ConfigurationError, match=re.escape(text)):
            simulate(good, **opts)
    with pytest.raises(ConfigurationError, match="plant.nope"):
        simulate(System([Component("plant", fmus["integrator"])], [Connection("plant", "nope", "plant", "u")]),
                 stop_time=1.0, step_size=0.1)
    with pytest.raises(ConfigurationError, match="no such variable"):
        simulate(System([Component("plant", fmus["integrator"], {"y00": 1.0})]), stop_time=1.0, step_size=0.1)
    with pytest.raises(ConfigurationError, match="one source per input"):
        System([Component("a", fmus["integrator"]), Component("b", fmus["integrator"])],
               [Connection("a", "y", "b", "u"), Connection("b", "y", "b", "u")])
    with pytest.raises(TypeError):
        simulate(good, stop_time=1.0, step_size=0.01, no_such_option=1)


# ------------------------------------------------------------------------------------ SSP
def test_ssp_round_trip_and_outside_importers(fmus, tmp_path):
    """write_ssp -> fmpy's schema-validating SSD reader, read_ssp, libcosim and fmpy.ssp all run it
    with its ParameterBindings. Schedule (t_on 0.3, t_off 0.7 on the 0.01 grid) into an integrator
    with y0 = 0.5, gain = 2: y(1) = 0.5 + 2*(0.7 - 0.3) = 1.3 for every master (the one-step delay of
    the Jacobi masters shifts the pulse but not its integral)."""
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import read_ssd

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from importer_helpers import run_libcosim_ssp

    system = System([Component("src", fmus["schedule"], {"t_on": 0.3, "t_off": 0.7}),
                     Component("plant", fmus["integrator"], {"y0": 0.5, "gain": 2.0})],
                    [Connection("src", "v", "plant", "u")], name="pulse")
    path = write_ssp(system, tmp_path / "pulse.ssp", start_time=0.0, stop_time=1.0)
    ssd = read_ssd(str(path), validate=True)
    assert ssd.system.connectors == [] and [c.name for c in ssd.system.elements] == ["src", "plant"]
    assert sorted(zipfile.ZipFile(path).namelist()) == sorted(
        ["SystemStructure.ssd", "resources/CosimTestSchedule.fmu", "resources/CosimTestIntegrator.fmu"])

    back = read_ssp(path, extract_to=tmp_path / "x")
    assert [c.name for c in back.components] == ["src", "plant"]
    assert [dict(c.parameters) for c in back.components] == [dict(c.parameters) for c in system.components]
    assert back.connections == system.connections and back.name == "pulse"

    ours = simulate(back, stop_time=1.0, step_size=0.01, time_event_outputs={"src": ["t_next_on", "t_next_off"]})
    assert abs(ours.samples["plant.y"][-1] - 1.3) < 1e-12
    libcosim = run_libcosim_ssp(path, 0.01, 100, {"plant": ["y"]}, {"src": fmus["schedule"], "plant": fmus["integrator"]})
    assert abs(libcosim["plant.y"][-1] - 1.3) < 1e-12
    fm = simulate_ssp(str(path), stop_time=1.0, step_size=0.01, parameter_set=fmpy_parameter_set(system))
    assert abs(fm["plant.y"][-1] - 1.3) < 1e-12


def test_read_ssp_rejects_what_it_cannot_run(fmus, tmp_path):
    good = write_ssp(schedule_system(fmus), tmp_path / "good.ssp")
    ssd = zipfile.ZipFile(good).read("SystemStructure.ssd").decode()
    bad = tmp_path / "boundary.ssp"
    with zipfile.ZipFile(bad, "w") as zf:  # a system-level output connector (libcosim rejects those too)
        zf.writestr("SystemStructure.ssd", ssd.replace(
            "    <ssd:Elements>", '    <ssd:Connectors><ssd:Connector name="out" kind="output"/></ssd:Connectors>\n'
            "    <ssd:Elements>", 1))
    with pytest.raises(ConfigurationError, match="system-level connectors"):
        read_ssp(bad, extract_to=tmp_path / "x")
    broken = tmp_path / "broken.ssp"
    with zipfile.ZipFile(broken, "w") as zf:
        zf.writestr("SystemStructure.ssd", ssd.replace("ssd:Elements>", "ssd:Elementz>"))
    with pytest.raises(ConfigurationError, match="not a valid SSP 1.0 file"):
        read_ssp(broken, extract_to=tmp_path / "y")
    with pytest.raises(ConfigurationError, match="must end in .ssp"):
        write_ssp(schedule_system(fmus), tmp_path / "x.zip")
