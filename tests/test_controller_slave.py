"""The controller FMU's slave class driven directly (no binary): refusals, state, announced changes, doors.

The pythonfmu class of ``fmu_src/acrobat_controller_fmu.py``, imported the way the builder does
(``fmu_fixtures.slave_classes``) and driven by name (``fmu_fixtures.Slave``); the plant beside it is
the compiled C binary (``fmu_fixtures.PlantFMU``). References: the closed forms of ``plant.flow`` (3)
and ``controller.solve`` (section III), the problem file's bounds (``acrobat.problem.SCHEMA``) and
FMI 2.0's state machine (section 4.2.4).
"""
from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from fmu_fixtures import PlantFMU, Slave, same, slave_classes

import controller
import plant

PI = math.pi
(AcrobatController,) = slave_classes()
DIVER_T = controller.solve(controller.DIVER, 170.0, 5.0, (0.0, PI / 2), (0.0, 3.5 * PI)).T

#: the announced schedule: controller output -> plant input (up to three changes of u per step)
ANNOUNCED = (("u", "u"), ("t_next_switch", "t_switch"), ("u_next", "u_after"), ("t_switch_2", "t_switch_2"),
             ("u_after_2", "u_after_2"), ("t_switch_3", "t_switch_3"), ("u_after_3", "u_after_3"))


BAD_PARAMETERS = [
    (AcrobatController, "noise_seed", -5, "[0, 2^31)"),  # the problem file's bound (acrobat.problem.natural)
    (AcrobatController, "noise_period", 0.0, ">= 1e-9"),
    (AcrobatController, "robust_margin", 1.0, "[0, 1)"),
    (AcrobatController, "M", 0.0, "> 0"),
    (AcrobatController, "J_l", -1.0, "> 0"),
    (AcrobatController, "l", math.nan, "finite"),
    (AcrobatController, "P0", 0.0, "nonzero"),
    (AcrobatController, "P0", math.inf, "finite"),
    (AcrobatController, "u_max", 0.0, "> 0"),
    (AcrobatController, "u_max", -5.0, "> 0"),
    (AcrobatController, "psi_r", 3.5, "[-pi, pi]"),
    (AcrobatController, "theta_r", math.nan, "finite"),
    (AcrobatController, "fold_margin", -0.1, "[0, pi)"),
]


@pytest.mark.parametrize("cls, name, value, allowed", BAD_PARAMETERS,
                         ids=[f"{c.__name__}-{n}={v}" for c, n, v, _ in BAD_PARAMETERS])
def test_bad_parameter_is_logged_and_refused_without_exception(cls, name, value, allowed, capsys):
    s = Slave(cls, **{name: value})
    s.init()  # returns normally: pythonfmu ignores the return value of exit_initialization_mode
    errors = s.messages(status=3)
    assert len(errors) == 1, [m.msg for m in s.fmu.log_queue]
    msg = errors[0].msg
    assert errors[0].category == "logStatusError"
    assert f"`{name}`" in msg and repr(value) in msg and allowed in msg, msg
    assert "\n" not in msg
    assert msg in capsys.readouterr().err  # also on stderr: the C++ layer drops logs when loggingOn is off
    assert s.step(0.0, 0.01) is False  # -> fmi2Discard, instance terminated
    assert s.step(0.01, 0.01) is False
    first_output = next(v.name for v in s.fmu.vars.values() if v.causality.name == "output")
    value_out = s.get(first_output)
    assert isinstance(value_out, float) and math.isnan(value_out)


def test_bad_input_and_bad_step_are_refused_without_exception():
    c = Slave(AcrobatController, psi=4.0).init()  # measured joint angle out of range: no plan exists
    assert c.step(0.0, 0.01) is False
    assert "`psi` = 4.0" in c.messages(status=3)[0].msg  # the FMU's name, not solve()'s `q0[0]`
    c = Slave(AcrobatController, feedback=True).init()
    assert c.step(0.0, 0.01)
    c.set(theta=math.nan)
    assert c.step(0.01, 0.01) is False
    assert "`theta` = nan" in c.messages(status=3)[0].msg


def test_a_nan_measurement_reads_as_nan_outputs_with_the_reason():
    """Reading the outputs after a NaN arrives (before any doStep refuses it) says which input is
    bad, not a conversion error from deep inside the law (found by tests/test_fmi_fuzz.py)."""
    c = Slave(AcrobatController, feedback=True).init()
    assert c.step(0.0, 0.01)
    c.set(psi=math.nan)
    assert math.isnan(c.get("u")) and math.isnan(c.get("t_next_switch"))
    # an output that is not finite is an error of the FMU (issue 10), never an OK value
    errors = [m.msg for m in c.messages(status=3)]
    assert any("`psi` = nan: the measured posture must be finite (rad)" in e for e in errors), errors
    assert c.step(0.01, 0.01) is False  # and the run stops there


def _coupled_run(c: Slave, p: Slave, t0: float, h: float, n: int):
    """n steps of a controller/plant loop (the controller reads the plant at the step start)."""
    rows = []
    for k in range(n):
        t = t0 + k * h
        psi, theta = p.get("psi", "theta")
        c.set(psi=psi, theta=theta)
        p.set(**dict(zip((i for _, i in ANNOUNCED), c.get(*(o for o, _ in ANNOUNCED)))))
        assert c.step(t, h) and p.step(t, h)
        rows.append((c.all_values(), p.all_values()))
    return rows


@pytest.mark.parametrize("feedback", [False, True])
def test_state_save_restore_and_serialization_replay_bit_identically(feedback):
    c = Slave(AcrobatController, feedback=feedback).init()
    p = PlantFMU(apply_switch=True).init()
    h = 0.013
    _coupled_run(c, p, 0.0, h, 30)  # on the first arc
    assert c.get("phase") == 1
    saved = c.fmu._get_fmu_state(), p.get_state()
    blobs = [AcrobatController._fmu_state_to_bytes(saved[0]), p.serialize(saved[1])]
    reference = _coupled_run(c, p, 30 * h, h, 80)  # through the switch and the arrival
    assert c.get("phase") == 4 and reference[0][0]["phase"] == 1

    # in-memory restore
    c.fmu._set_fmu_state(saved[0])
    assert p.set_state(saved[1])
    assert c.get("phase") == 1
    replay = _coupled_run(c, p, 30 * h, h, 80)
    assert all(same(a[k], b[k]) for ra, rb in zip(reference, replay) for a, b in zip(ra, rb) for k in a)

    # serialized, into fresh instances (what a master does after a crash or on another machine)
    c2, p2 = Slave(AcrobatController, name="c2"), PlantFMU(name="p2")
    c2.fmu._set_fmu_state(AcrobatController._fmu_state_from_bytes(blobs[0]))
    assert p2.set_state(p2.deserialize(blobs[1]))
    assert not c2.messages(status=3) and not p2.messages(status=3)
    replay2 = _coupled_run(c2, p2, 30 * h, h, 80)
    assert all(same(a[k], b[k]) for ra, rb in zip(reference, replay2) for a, b in zip(ra, rb) for k in a)
    # the non-variable state survived too: phase memory, plan, time
    assert c2.fmu._internal == c.fmu._internal and p2.all_values() == p.all_values()


def test_serialized_state_is_plain_data_only():
    s = Slave(AcrobatController).init()
    blob = AcrobatController._fmu_state_to_bytes(s.fmu._get_fmu_state())
    state = pickle.loads(blob)
    assert set(state) == {"format", "model", "values", "internal", "error"}
    assert state["values"]["theta"] == PI / 2  # floats are kept bit-exactly

    class Evil:
        def __reduce__(self):
            return (print, ("executed",))

    restored = AcrobatController._fmu_state_from_bytes(pickle.dumps({"format": 1, "x": Evil()}))
    assert "broken" in restored  # the restricted unpickler refused the callable
    s.fmu._set_fmu_state(restored)
    assert s.step(0.0, 0.1) is False and any("setFMUstate refused" in m.msg for m in s.messages(status=3))


def test_outputs_are_readable_in_initialization_mode():
    """Importers (libcosim) read the InitialUnknowns between enter- and exitInitializationMode."""
    c = Slave(AcrobatController)
    c.fmu.setup_experiment(0.0)
    c.fmu.enter_initialization_mode()
    c.set(psi=0.5, theta=1.0)
    sol = controller.solve(controller.DIVER, 170.0, 5.0, (0.5, 1.0), (0.0, 3.5 * PI))
    assert c.get("u") == sol.control(0.0) and c.get("t_arrival") == sol.T
    c.set(u_max=0.0)  # bad: NaN while in initialization mode, the error comes at exit
    assert math.isnan(c.get("u")) and not c.messages(status=3)
    c.fmu.exit_initialization_mode()
    assert "`u_max` = 0.0" in c.messages(status=3)[0].msg


def test_controller_outputs_are_direct_feedthrough():
    for feedback in (False, True):
        c = Slave(AcrobatController, feedback=feedback).init()
        sol = controller.solve(controller.DIVER, 170.0, 5.0, (0.0, PI / 2), (0.0, 3.5 * PI))
        assert c.get("u") == -5.0 and c.get("t_arrival") == pytest.approx(sol.T, abs=1e-12)
        # a new measurement is reflected at once, before any doStep: no one-step delay
        q = (0.3, PI / 2 + 0.2)
        c.set(psi=q[0], theta=q[1])
        other = controller.solve(controller.DIVER, 170.0, 5.0, q, (0.0, 3.5 * PI))
        assert c.get("t_arrival") == pytest.approx(other.T, abs=1e-12)
        assert c.get("x1") == pytest.approx(0.3, abs=1e-15)
    # in feedback mode also after the first step
    c = Slave(AcrobatController, feedback=True).init()
    assert c.step(0.0, 0.1)
    law = controller.FeedbackLaw.for_solution(controller.solve(controller.DIVER, 170.0, 5.0, (0.0, PI / 2), (0.0, 3.5 * PI)))
    q = (-0.5, 3.0)
    c.set(psi=q[0], theta=q[1])
    d = law.decide(q, controller.Phase.FIRST_ARC, -1)
    assert (c.get("u"), c.get("phase")) == (d.u, int(d.phase))
    assert c.get("t_next_switch") == pytest.approx(0.1 + d.time_to_switch, abs=1e-12)
    assert c.get("switching_function") == d.switching_function


def test_controller_schedule_follows_solve_and_holds_zero_after_arrival():
    sol = controller.solve(controller.DIVER, 170.0, 5.0, (0.0, PI / 2), (0.0, 3.5 * PI))
    c = Slave(AcrobatController).init()
    h = 0.01
    for k in range(150):
        t = k * h
        t_next, u_next = sol.next_switch(t)
        assert c.get("u") == sol.control(t), t
        assert c.get("phase") == int(sol.phase(t))
        assert c.get("t_arrival") == sol.T
        assert c.get("t_next_switch") == (sol.T if math.isinf(t_next) else t_next)
        assert c.get("u_next") == u_next
        assert c.step(t, h)
    assert c.get("u") == 0.0 and c.get("phase") == 4
    events = [m.msg for m in c.fmu.log_queue if m.category == "logEvents"]
    assert any("FIRST_ARC -> SECOND_ARC" in e for e in events) and any("SECOND_ARC -> ARRIVED" in e for e in events)
    assert any(repr(sol.switch_times[0]) in e for e in events)  # the exact switch time is logged


def test_coupled_slaves_with_announced_switch_are_grid_independent():
    """Schedule controller + plant applying the announced switch: the posture at 1.5 s is the
    exact optimum (arrival at psi_r = 0, then theta turning at P0/(M1 + A1)) on any grid."""
    inertia = controller.DIVER.inertia
    theta_end = 3.5 * PI + 170.0 / (inertia.M1 + inertia.A1) * (1.5 - DIVER_T)  # (3) with psi = 0, u = 0
    for h, n in ((0.01, 150), (0.037, 41), (0.3, 5)):
        c = Slave(AcrobatController).init()
        p = PlantFMU(apply_switch=True).init()
        _coupled_run(c, p, 0.0, h, n)
        t_end = n * h
        expect = theta_end + 170.0 / (inertia.M1 + inertia.A1) * (t_end - 1.5)
        psi, theta = p.get("psi", "theta")
        assert abs(psi) < 1e-12 and abs(theta - expect) < 1e-9, (h, psi, theta - expect)
        assert c.get("phase") == 4
        assert c.get("t_arrival") == pytest.approx(DIVER_T, abs=1e-12)  # the instant, not the next grid point


@pytest.mark.parametrize("feedback", [False, True], ids=["schedule", "feedback"])
@pytest.mark.parametrize("h", [0.025, 0.3, 1.5], ids=["two-in-a-step", "0.3s", "one-step"])
def test_coupled_slaves_are_grid_independent_with_two_switches_in_one_step(feedback, h):
    """B-singular (diver, P0 = 150): switches at 0.6283 and 0.6305 s (a 2.2 ms singular arc), arrival
    at 1.2588 s. With h = 25 ms both switches fall into [0.625, 0.65]; with h = 1.5 s one step holds
    all three changes. Reference: the closed form Solution.state (section III) at every point."""
    P0 = 150.0
    sol = controller.solve(controller.DIVER, P0, 5.0, (0.0, PI / 2), (0.0, 3.5 * PI))
    assert sol.case == "B-singular" and sol.switch_times[1] - sol.switch_times[0] < 0.003
    c = Slave(AcrobatController, P0=P0, feedback=feedback).init()
    p = PlantFMU(P0=P0, apply_switch=True).init()
    n = round(1.5 / h)
    rows = _coupled_run(c, p, 0.0, h, n)  # row k: after the step to (k + 1) h
    psi = np.array([r[1]["psi"] for r in rows])
    theta = np.array([r[1]["theta"] for r in rows])
    exact = np.asarray(sol.state(np.arange(1, n + 1) * h))
    # 1e-12 / 1e-9 rad: rounding of a few exact flow pieces (measured 7e-15); a missed change costs
    # u_max * 2.2 ms = 0.011 rad
    assert np.abs(psi - exact[0]).max() < 1e-12 and np.abs(theta - exact[1]).max() < 1e-9
    applied = [m.msg for m in p.messages() if "announced switch applied" in m.msg]
    assert len(applied) == 3  # switch, switch, arrival: each inside a step (none on this grid)


@pytest.mark.parametrize("P0", [150.0, 170.0], ids=["B-singular", "B"])
def test_controller_announces_the_remaining_changes(P0):
    """Schedule mode: (t_next_switch, u_next), (t_switch_2, u_after_2), (t_switch_3, u_after_3) are the
    remaining arc ends of controller.solve with the next arc's u, padded by repeating the last (no
    infinities); feedback mode predicts the same from the measured state (to 1e-9 s: the law's
    rounding along a coupled run)."""
    sol = controller.solve(controller.DIVER, P0, 5.0, (0.0, PI / 2), (0.0, 3.5 * PI))
    names = ("t_next_switch", "u_next", "t_switch_2", "u_after_2", "t_switch_3", "u_after_3")

    def expected(t):
        i = sol.arc_index(t)
        ends = [(a.t_end, sol.arcs[j + 1].u if j + 1 < len(sol.arcs) else 0.0)
                for j, a in enumerate(sol.arcs) if j >= i] or [(sol.T, 0.0)]
        ends += [ends[-1]] * (3 - len(ends))
        return [x for change in ends for x in change]

    c = Slave(AcrobatController, P0=P0).init()
    first = c.get(*names)
    if P0 == 150.0:
        assert first == [sol.switch_times[0], 0.0, sol.switch_times[1], 5.0, sol.T, 0.0]
    else:
        assert first == [sol.switch_times[0], 5.0, sol.T, 0.0, sol.T, 0.0]
    h = 0.01
    for k in range(150):
        assert c.get(*names) == expected(k * h), k * h
        assert c.step(k * h, h)
    assert all(math.isfinite(v) for v in c.get(*names))

    fb = Slave(AcrobatController, P0=P0, feedback=True).init()
    p = PlantFMU(P0=P0, apply_switch=True).init()
    for k in range(150):  # what the plant gets at each communication point, from the state there
        fb.set(**dict(zip(("psi", "theta"), p.get("psi", "theta"))))
        got, want = fb.get(*names), expected(k * h)
        if fb.get("phase") == 4:  # arrived: the arrival instant, held
            assert got == [fb.get("t_arrival"), 0.0] * 3
        else:
            assert got[1::2] == want[1::2], k * h
            assert np.abs(np.subtract(got[0::2], want[0::2])).max() < 1e-9, (k * h, got, want)
        p.set(**dict(zip((i for _, i in ANNOUNCED), fb.get(*(o for o, _ in ANNOUNCED)))))
        assert fb.step(k * h, h) and p.step(k * h, h)
    assert fb.get("phase") == 4


def test_feedback_controller_reports_the_arrival_instant():
    c = Slave(AcrobatController, feedback=True).init()
    p = PlantFMU(apply_switch=True).init()
    _coupled_run(c, p, 0.0, 0.037, 41)
    assert c.get("phase") == 4 and c.get("u") == 0.0
    # predicted on the last arc from the measured state (feedback law), so rounding-close to T
    assert c.get("t_arrival") == pytest.approx(DIVER_T, abs=1e-9)
    assert c.get("t_next_switch") == c.get("t_arrival") and c.get("u_next") == 0.0
    assert abs(p.get("psi")) < 1e-9


def test_target_modulo_and_fold_margin_reach_the_fmu():
    q0, theta_r = (0.0, PI / 2), 3.5 * PI + 6 * PI
    for kwargs in ({"target_modulo": True}, {"fold_margin": 0.4}, {"target_modulo": True, "fold_margin": 0.4}):
        c = Slave(AcrobatController, theta_r=theta_r, **kwargs).init()
        sol = controller.solve(controller.DIVER, 170.0, 5.0, q0, (0.0, theta_r),
                               target="modulo" if kwargs.get("target_modulo") else "nearest",
                               fold_margin=kwargs.get("fold_margin", 0.0))
        assert c.get("k_shift") == sol.k_shift and c.get("t_arrival") == sol.T, kwargs
    assert Slave(AcrobatController, theta_r=theta_r, target_modulo=True).init().get("k_shift") != 0


# ---------------------------------------------------------------------------------------------
# doors as strict as the command line's, the FMI state machine, finite outputs (issue 10)
# ---------------------------------------------------------------------------------------------
def test_controller_parameters_have_the_problem_files_bounds():
    """Each controller parameter refuses what the problem file refuses (acrobat.problem.SCHEMA), and
    accepts its edge values: a value the CLI accepts runs, one it refuses is refused by the FMU."""
    from acrobat.problem import ProblemError, SCHEMA

    cases = {  # FMU name -> (problem-file key, refused values, accepted values)
        "noise_seed": (("robustness", "noise_seed"), [-5, -1], [0, 2**31 - 1]),
        "noise_std": (("robustness", "noise_std"), [-1e-3, math.inf, math.nan], [0.0, 0.1]),
        "noise_period": (("robustness", "noise_period"), [0.0, 1e-10, math.inf], [1e-9, 1e-3]),
        "robust_margin": (("robustness", "margin"), [-0.1, 1.0, math.nan], [0.0, 0.5]),
        "fold_margin": (("options", "fold_margin"), [-0.1, PI, math.nan], [0.0, 1.0]),
        "u_max": (("motion", "u_max"), [0.0, -5.0, math.inf], [5.0]),
        "P0": (("motion", "P0"), [0.0, math.nan], [170.0, -170.0]),
        "M": (("body", "M"), [0.0, -1.0, math.inf], [30.0]),
    }
    for name, ((section, key), refused, accepted) in cases.items():
        check = SCHEMA[section].keys[key].check
        for value in refused:
            with pytest.raises(ProblemError):
                check(f"{section}.{key}", value)
            s = Slave(AcrobatController, **{name: value}).init()
            assert s.step(0.0, 0.01) is False, (name, value)
            assert any(f"`{name}`" in m.msg for m in s.messages(status=3)), (name, value)
        for value in accepted:
            check(f"{section}.{key}", value)
            s = Slave(AcrobatController, **{name: value}).init()
            assert s.step(0.0, 0.01) is True, (name, value, [m.msg for m in s.messages(status=3)])


def test_do_step_and_set_after_terminate_are_refused_with_a_log_line():
    """FMI 2.0 (state machine, section 4.2.4): after fmi2Terminate only the getters, fmi2Reset and
    fmi2FreeInstance; a doStep or a set then is refused with one Error line. (The compiled plant's
    state machine: tests/test_plant_fmu.py.)"""
    s = Slave(AcrobatController).init()
    assert s.step(0.0, 0.01)
    before = s.all_values()
    s.fmu.terminate()
    assert s.step(0.01, 0.01) is False
    first_input = next(v.name for v in s.fmu.vars.values() if v.causality.name == "input" and type(v).__name__ == "Real")
    s.set(**{first_input: 0.25})
    errors = [m.msg for m in s.messages(status=3)]
    assert any("doStep(currentCommunicationPoint = 0.01) after fmi2Terminate: refused" in e for e in errors), errors
    assert any("setReal" in e and "after fmi2Terminate" in e for e in errors), errors
    assert s.all_values() == before or all(same(before[k], v) for k, v in s.all_values().items())


def test_controller_waits_for_a_valid_measurement_then_plans_past_the_next_step():
    """measurement_valid = false (an importer's zero start, fmpy.ssp): u = 0, every announced time is
    now, nothing frozen. At the first valid measurement q(t) the schedule is solved from the posture
    after one more step of u = 0 (exact flow of (3) for u = 0: psi held, theta + P0 h/(M1 + A1 cos psi))
    and starts at t + h."""
    h = 0.01
    c = Slave(AcrobatController, psi=0.0, theta=0.0, measurement_valid=False).init()
    assert c.get("u") == 0.0 and c.get("t_next_switch") == 0.0 and c.get("t_switch_3") == 0.0
    assert c.step(0.0, h)
    assert c.get("u") == 0.0 and c.get("t_next_switch") == h and c.get("u_next") == 0.0
    q1 = plant.flow((0.0, PI / 2), 0.0, h, controller.DIVER, 170.0)  # the plant's state after its u = 0 step
    c.set(psi=float(q1[0]), theta=float(q1[1]), measurement_valid=True)
    assert c.step(h, h)
    q2 = (float(q1[0]), float(q1[1]) + 170.0 * (h / (controller.DIVER.inertia.M1 + controller.DIVER.inertia.A1)))
    expected = controller.solve(controller.DIVER, 170.0, 5.0, q2, (0.0, 3.5 * PI))
    assert c.get("t_arrival") == 2 * h + expected.T and c.get("u") == expected.arcs[0].u
    assert c.get("t_next_switch") == 2 * h + expected.arcs[0].t_end
    # feedback mode: waits the same way, then decides from each valid measurement
    f = Slave(AcrobatController, feedback=True, measurement_valid=False).init()
    assert f.step(0.0, h) and f.get("u") == 0.0
    f.set(measurement_valid=True)
    assert f.step(h, h) and f.get("u") == -5.0
