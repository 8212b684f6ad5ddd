"""The FMI 3.0 event test FMUs (tests/fmi3_event_fmus) through fmpy: validation, fmpy.simulate_fmu with
and without event mode and early return against the closed-form event times, the doStep flags, and the
FMU state (get/set/serialize) that a master rolls back with, driven from Python through fmpy's FMU3Slave.

Reference values: the closed forms of tests/fmi3_event_fmus (stair_event_times: t_k = k * period;
bounce_times: t_1 = sqrt(2 h0 / g), t_{n+1} = t_n + 2 e^n v_1 / g; sawtooth_event_times: exact rational
integration of a piecewise constant input).
"""
from __future__ import annotations

import math
import shutil

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu

from fmi3_event_fmus import (EVENT_FMUS, bounce_times, build_event_fmu, sawtooth_event_times, stair_event_times,
                             stair_levels)

#: (use_event_mode, early_return_allowed) of fmpy.simulate_fmu
MODES = [(False, False), (False, True), (True, False), (True, True)]
#: the ball's events are roots of quadratics, summed over 11 flights; the closed form sums the same flight
#: times in another order: rounding only (~1e-16 s each), far below any location error of a master
EVENT_TOL = 1e-12


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("event_fmus")
    return {name: build_event_fmu(name, out) for name in EVENT_FMUS}


def seen_times(result, name: str, first: float = 1.0) -> list[float]:
    """The k-th event as the importer saw it: the first row at which the counting output `name` reaches
    first + k - 1 (several events may fall into one communication step)."""
    values, times = result[name], result["time"]
    return [float(times[np.argmax(values >= level)]) for level in np.arange(first, values[-1] + 0.5)]


def assert_located(found: list[float], exact: list[float], times, early_return: bool) -> None:
    """With early return the importer sees each event at its time; without it, at the first communication
    point at or after it (the FMU made the change inside the step)."""
    assert len(found) == len(exact), (found, exact)
    for seen, event in zip(found, exact):
        if early_return:
            assert abs(seen - event) <= EVENT_TOL, (seen, event)
        else:
            assert seen == min(t for t in times if t >= event - EVENT_TOL), (seen, event)


@pytest.mark.parametrize("name", list(EVENT_FMUS))
def test_validate_clean_and_capabilities(fmus, name):
    assert validate_fmu(str(fmus[name])) == []
    cs = read_model_description(str(fmus[name])).coSimulation
    assert cs.hasEventMode and cs.mightReturnEarlyFromDoStep
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate


@pytest.mark.parametrize("event_mode,early_return", MODES)
def test_stair_time_events(fmus, event_mode, early_return):
    result = simulate_fmu(fmus["Stair"], output_interval=0.2, stop_time=2.0, use_event_mode=event_mode,
                          early_return_allowed=early_return)
    exact = stair_event_times(0.3, 2.0)  # 0.3, 0.6, 0.8999999999999999, ...: k * 0.3 in floating point
    found = seen_times(result, "y", first=2.0)
    assert_located(found, exact, result["time"], early_return)
    if early_return:  # the FMU returns at lastSuccessfulTime = k * period, the very same double
        assert found == exact
    # y = height * (1 + k) between the events
    assert list(result["y"][-1:]) == [1.0 + len(exact)]
    # fmpy ignores nextEventTime: with no early return the steps are not cut at the announced events
    assert early_return or not any(t in result["time"] for t in exact[:1])


@pytest.mark.parametrize("event_mode", [False, True])
def test_stair_events_at_the_step_end(fmus, event_mode):
    """Communication points on the events: in event mode the FMU asks for event handling at the step's end
    (fmpy records the value before and after), without it the FMU jumps inside doStep."""
    result = simulate_fmu(fmus["Stair"], output_interval=0.3, stop_time=1.2, use_event_mode=event_mode)
    exact = stair_event_times(0.3, 1.2)
    assert seen_times(result, "y", first=2.0) == exact
    times = list(result["time"])
    assert all(times.count(t) == (2 if event_mode else 1) for t in exact)


@pytest.mark.parametrize("event_mode,early_return", MODES)
def test_bouncing_ball_state_events(fmus, event_mode, early_return):
    result = simulate_fmu(fmus["BouncingBall"], output_interval=0.1, stop_time=3.0, use_event_mode=event_mode,
                          early_return_allowed=early_return)
    exact = bounce_times(1.0, 9.81, 0.7, 0.1)
    assert len(exact) == 11  # the 11th rebound, 0.7**11 * 4.43 m/s = 0.088 m/s < v_min: at rest
    found = seen_times(result, "bounces")
    assert_located(found, exact, result["time"], early_return)
    # at rest on the floor after the last impact
    assert result["h"][-1] == 0.0 and result["v"][-1] == 0.0
    if early_return and event_mode:  # fmpy records the state before the event and after it
        first = np.nonzero(result["time"] == found[0])[0]
        assert len(first) == 2 and result["v"][first[0]] < 0 < result["v"][first[1]]
    if not early_return:  # fmpy sees the impacts up to one output interval late
        delays = [f - e for f, e in zip(found, exact)]
        assert 0.0 < max(delays) < 0.1


def test_bouncing_ball_flight_is_exact(fmus):
    """Between the impacts h(t) = -g t^2 / 2 + h0 up to t_1 (the flow is closed form, not a solver's)."""
    result = simulate_fmu(fmus["BouncingBall"], output_interval=0.05, stop_time=0.4)
    assert np.allclose(result["h"], 1.0 - 0.5 * 9.81 * result["time"] ** 2, rtol=0, atol=1e-14)  # rounding


@pytest.mark.parametrize("event_mode,early_return", MODES)
def test_sawtooth_constant_input(fmus, event_mode, early_return):
    result = simulate_fmu(fmus["Sawtooth"], output_interval=0.25, stop_time=2.0, start_values={"u": 2.5},
                          use_event_mode=event_mode, early_return_allowed=early_return)
    exact = sawtooth_event_times(1.0, [(0.0, 2.5)], 2.0)  # k * 0.4
    assert np.allclose(exact, [0.4 * k for k in range(1, 6)], rtol=0, atol=1e-15)
    assert_located(seen_times(result, "count"), exact, result["time"], early_return)


@pytest.mark.parametrize("event_mode,early_return", MODES)
def test_sawtooth_fed_with_the_stair(fmus, event_mode, early_return):
    """u = Stair's y (1 + k from k * 0.3 s) as fmpy's input signal: fmpy steps to the signal's jumps, so the
    input changes exactly there, and the events follow the exact integral of the staircase."""
    steps = stair_levels(0.3, 1.0, 2.0)
    assert steps[:3] == [(0.0, 1.0), (0.3, 2.0), (0.6, 3.0)] and len(steps) == 7
    rows = [(0.0, 1.0)]
    for t, u in steps[1:]:
        rows += [(t, rows[-1][1]), (t, u)]
    rows.append((2.0, rows[-1][1]))
    signal = np.array(rows, dtype=[("time", np.float64), ("u", np.float64)])
    result = simulate_fmu(fmus["Sawtooth"], output_interval=0.2, stop_time=2.0, input=signal,
                          use_event_mode=event_mode, early_return_allowed=early_return)
    exact = sawtooth_event_times(1.0, steps, 2.0)
    assert exact[:2] == pytest.approx([0.6 + 0.1 / 3, 0.95], abs=1e-15)  # by hand: 0.3 + 0.6 + 0.1, 0.8 + 0.2
    assert_located(seen_times(result, "count"), exact, result["time"], early_return)


# ---- the doStep flags and the FMU state, from Python (fmpy's FMU3Slave: no C host) ------------------
def start(path, event_mode: bool, early_return: bool, messages=None, **parameters) -> FMU3Slave:
    description = read_model_description(str(path))
    unzipped = extract(str(path))
    slave = FMU3Slave(guid=description.guid, unzipDirectory=unzipped,
                      modelIdentifier=description.coSimulation.modelIdentifier, instanceName="under_test")
    slave.unzipped = unzipped
    slave.vr = {v.name: v.valueReference for v in description.modelVariables}
    log = None if messages is None else (lambda env, status, category, text: messages.append(text.decode()))
    slave.instantiate(eventModeUsed=event_mode, earlyReturnAllowed=early_return, logMessage=log)
    try:
        slave.enterInitializationMode(startTime=0.0)
        for name, value in parameters.items():
            slave.setFloat64([slave.vr[name]], [value])
        slave.exitInitializationMode()
    except FMICallException:
        slave.freeInstance()
        shutil.rmtree(unzipped, ignore_errors=True)
        raise
    if event_mode:
        slave.updateDiscreteStates()
        slave.enterStepMode()
    return slave


def stop(slave: FMU3Slave) -> None:
    slave.terminate()
    slave.freeInstance()
    shutil.rmtree(slave.unzipped, ignore_errors=True)


def ball(slave: FMU3Slave) -> tuple:
    time_h_v = slave.getFloat64([slave.vr["time"], slave.vr["h"], slave.vr["v"]])
    return (*time_h_v, slave.getInt32([slave.vr["bounces"]])[0])


# what fmi3DoStep(0.4, 0.1) says over the first impact (t_1 = 0.4515 s) for each way of instantiating:
# (eventHandlingNeeded, earlyReturn, lastSuccessfulTime is t_1, bounces after the step)
DO_STEP = {(True, True): (True, True, True, 0), (False, True): (False, True, True, 1),
           (True, False): (False, False, False, 1), (False, False): (False, False, False, 1)}


@pytest.mark.parametrize("event_mode,early_return", MODES)
def test_do_step_flags_at_a_state_event(fmus, event_mode, early_return):
    t1 = bounce_times()[0]
    slave = start(fmus["BouncingBall"], event_mode, early_return)
    try:
        assert slave.doStep(0.0, 0.4) == (False, False, False, 0.4)
        handling, terminate, early, last = slave.doStep(0.4, 0.1)
        need, stops, at_event, bounces = DO_STEP[(event_mode, early_return)]
        assert (handling, terminate, early) == (need, False, stops)
        assert abs(last - t1) <= EVENT_TOL if at_event else last == 0.5
        assert ball(slave)[3] == bounces
        if handling:  # before the event: on the floor, falling; event mode makes the rebound
            assert ball(slave)[1:3] == (0.0, pytest.approx(-math.sqrt(2 * 9.81), abs=1e-14))
            slave.enterEventMode()
            assert slave.updateDiscreteStates()[:4] == (False, False, False, True)
            slave.enterStepMode()
            assert ball(slave)[2:] == (pytest.approx(0.7 * math.sqrt(2 * 9.81), abs=1e-14), 1)
    finally:
        stop(slave)


def test_stair_announces_next_event_time(fmus):
    slave = start(fmus["Stair"], True, True)
    try:
        # the update after initialization announced t_1; a step onto it asks for event handling at its end
        assert slave.doStep(0.0, 0.3) == (True, False, False, 0.3)
        assert slave.getFloat64([slave.vr["y"]]) == [1.0]  # the jump waits for event mode
        slave.enterEventMode()
        assert slave.updateDiscreteStates() == (False, False, False, True, True, 0.6)
        slave.enterStepMode()
        assert slave.getFloat64([slave.vr["y"]]) == [2.0]
        assert slave.doStep(0.3, 0.5) == (True, False, True, 0.6)  # early return at t_2
    finally:
        stop(slave)


@pytest.mark.parametrize("name,counter,inputs,step", [("BouncingBall", "bounces", {}, 0.1), ("Stair", "y", {}, 0.2),
                                                       ("Sawtooth", "count", {"u": 2.5}, 0.25)])
def test_fmu_state_rollback_and_serialize(fmus, name, counter, inputs, step):
    """A master's rollback: save, step over an event, restore (the saved object and its serialized copy),
    step again: the same values bit for bit; a shorter step from the restored state stops before the
    event. A state saved at the early return (the event not yet handled) comes back with it pending."""
    slave = start(fmus[name], True, True, **inputs)
    float_vrs = [slave.vr[n] for n in slave.vr if n not in ("bounces", "count")]
    int_vrs = [slave.vr[n] for n in ("bounces", "count") if n in slave.vr]

    def values():
        return slave.getFloat64(float_vrs), slave.getInt32(int_vrs) if int_vrs else []

    def count():
        vr = [slave.vr[counter]]
        return slave.getInt32(vr)[0] if counter in ("bounces", "count") else slave.getFloat64(vr)[0]

    try:
        time = 0.0
        while True:  # save before each step, up to the first step that returns early at an event
            saved_values = values()
            state = slave.getFMUState()
            blob = slave.serializeFMUState(state)
            handling, _, early, last = slave.doStep(time, step)
            if early:
                break
            assert not handling
            time = last
        after_event = values()
        before = count()
        assert handling and early and time < last < time + step
        for restore in (lambda: slave.setFMUState(state),
                        lambda: slave.setFMUState(slave.deserializeFMUState(blob))):
            restore()
            assert values() == saved_values
            assert slave.doStep(time, step) == (True, False, True, last)
            assert values() == after_event
            restore()
            short = 0.5 * (last - time)
            assert slave.doStep(time, short) == (False, False, False, time + short)
            assert count() == before  # no event before it
        # the state at the early return: the event still pending, handled in event mode after the restore
        handling, _, early, split_last = slave.doStep(time + short, step - short)
        assert handling and early and abs(split_last - last) <= EVENT_TOL  # rounding of the split flight only
        at_event, after_event = slave.serializeFMUState(slave.getFMUState()), values()
        for _ in range(2):
            slave.enterEventMode()
            slave.updateDiscreteStates()
            slave.enterStepMode()
            handled = values()
            assert count() > before
            slave.setFMUState(slave.deserializeFMUState(at_event))
            assert values() == after_event
        slave.enterEventMode()
        slave.updateDiscreteStates()
        assert values() == handled
        assert len(blob) == len(at_event)
    finally:
        stop(slave)


def test_foreign_state_and_bad_parameter_refused(fmus):
    messages: list[str] = []
    ball_slave = start(fmus["BouncingBall"], False, False)
    stair = start(fmus["Stair"], False, False, messages)
    try:
        blob = ball_slave.serializeFMUState(ball_slave.getFMUState())
        with pytest.raises(FMICallException):
            stair.deserializeFMUState(blob)
        assert messages[-1] == "fmi3DeserializeFMUState: not an FMU state of this model (Stair)"
    finally:
        stop(ball_slave)
        stop(stair)
    messages.clear()
    stair = start(fmus["Stair"], False, True, messages)
    try:
        with pytest.raises(FMICallException):
            stair.enterEventMode()
        assert messages[-1].startswith("fmi3EnterEventMode: event mode was not requested")
        with pytest.raises(FMICallException):
            stair.doStep(0.1, 0.1)
        assert messages[-1] == "fmi3DoStep: `currentCommunicationPoint` = 0.10000000000000001: the instance is at t = 0"
        assert stair.doStep(0.0, 0.5) == (False, False, True, 0.3)  # not harmed by the refused calls
    finally:
        stop(stair)
    messages.clear()
    with pytest.raises(FMICallException):
        start(fmus["BouncingBall"], False, False, messages, e=1.5)
    assert messages[-1] == "fmi3ExitInitializationMode: `e` = 1.5: allowed is [0, 1]"
