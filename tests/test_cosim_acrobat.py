"""Accuracy of the acrobat co-simulation (controller FMU + plant FMU under :mod:`cosim`) against the closed form.

References and tolerances:

- the closed form: ``controller.solve`` (section III of the paper; its terminal posture is checked
  against an independent solve_ivp integration of (3) in tests/test_controller.py). ``Solution.state``
  gives the exact posture at any time (``u = 0`` held after the arrival);
- ``ARRIVAL_TOL = 1e-8`` rad and ``SWITCH_TOL = 1e-8`` s: the issue's bounds ("arrival error <= 1e-8 rad
  and observed switch times within 1e-8 s of the closed form"); measured here: <= 2e-13 rad, <= 2e-14 s;
- the fixed-step baseline (``master = "fixed"``) holds each command for a whole step, so every change
  of ``u`` takes effect at the next grid point: late by ``[0, h)``, an O(h) error bounded by
  ``importer_helpers.late_switch_bound`` (the optimum replayed with late changes, worst case over the
  grid alignment);
- ``ROUNDING = 1e-11`` rad: two runs of the same exact flows (plant.flow of (3)) in other tools or
  in a Python model of their scheme, 150 steps, each exact to ~1e-15 relative on |theta| < 15 rad.

The FMUs are built once per test process (``fmu_fixtures.built_fmus``). libcosim runs in a child
process (``importer_helpers.run_isolated``); fmpy.ssp runs in this process, like our master.
"""
from __future__ import annotations

import dataclasses
import json
import math
import shutil

import numpy as np
import pytest

from fmu_fixtures import built_fmus  # noqa: F401  (fixture)
from importer_helpers import (
    DIVER_PROBLEM,
    jacobi_schedule,
    late_switch_bound,
    pair_models,
    run_isolated,
)
from test_controller import FAMILIES

from acrobat.problem import Problem, diver_problem
from acrobat.simulation import (
    CONTROLLER_OUTPUTS,
    PLANT_OUTPUTS,
    SimulationRun,
    acrobat_system,
    simulate_problem,
)

ARRIVAL_TOL = 1e-8  # rad, the issue's bound
SWITCH_TOL = 1e-8  # s, the issue's bound
TRAJECTORY_TOL = 1e-8  # rad: every recorded row against Solution.state (same bound as the arrival)
ROUNDING = 1e-11  # rad, see the module docstring
EXACT = 1e-9  # rad: libcosim with the announced switches "matches the closed form" (measured 2e-14)
STEPS = (0.05, 0.01, 0.001)  # s: the issue's communication steps
MODES = ("schedule", "feedback")
FAMILY_IDS = [f[0] for f in FAMILIES]

#: The keys the issue names for summary.json.
ISSUE_SUMMARY_KEYS = ("arrival_time", "q_arrival", "q_r", "arrival_error", "switch_times", "events", "steps",
                      "rollbacks", "wall_time_s")


def family_problem(P0: float, u_max: float, q0, q_r) -> Problem:
    """The diver's body with the family's motion (tests/test_controller.py FAMILIES)."""
    return dataclasses.replace(diver_problem(), P0=P0, u_max=u_max, q0=tuple(q0), q_r=tuple(q_r))


def posture(samples) -> np.ndarray:
    return np.array([samples["plant.psi"], samples["plant.theta"]])


def exact_posture(solution, t) -> np.ndarray:
    return np.asarray(solution.state(np.asarray(t, dtype=float)), dtype=float)


# ------------------------------------------------------------------- the event master is exact


@pytest.mark.parametrize("step", STEPS, ids=[f"h={h * 1e3:g}ms" for h in STEPS])
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("name,P0,u_max,q0,q_r,case,k_shift", FAMILIES, ids=FAMILY_IDS)
def test_event_master_hits_the_closed_form(built_fmus, name, P0, u_max, q0, q_r, case, k_shift, mode, step):
    """The issue's accuracy claim, on every case family, in both controller modes, at 50, 10 and 1 ms:
    arrival error <= 1e-8 rad, every switch within 1e-8 s of the closed form, the arrival time too,
    and every recorded row on the exact trajectory (so the summary is not the only witness)."""
    run = simulate_problem(family_problem(P0, u_max, q0, q_r), built_fmus, step=step, mode=mode, master="event")
    s, sol = run.summary, run.solution
    assert s["status"] == "success", s["message"]
    assert (s["closed_form"]["case"], s["closed_form"]["k_shift"]) == (case, k_shift)
    t_last = run.result.samples["time"][-1]
    assert s["arrival_error"] is not None, f"{name}: no arrival (phase 4) recorded before {t_last} s"
    assert s["arrival_error"] <= ARRIVAL_TOL, f"{name}, {mode}, h = {step}: arrival error {s['arrival_error']:.3g} rad"
    assert abs(s["errors_vs_closed_form"]["arrival_time"]) <= SWITCH_TOL
    observed, expected = s["switch_times"], s["closed_form"]["switch_times"]
    assert len(observed) == len(expected) == len(sol.switch_times), (
        f"{name}, {mode}, h = {step}: switches observed at {observed}, closed form {expected}")
    assert max((abs(a - b) for a, b in zip(observed, expected)), default=0.0) <= SWITCH_TOL
    # independent of the summary: the whole recorded trajectory, event rows included
    samples = run.result.samples
    deviation = np.abs(posture(samples) - exact_posture(sol, samples["time"])).max()
    assert deviation <= TRAJECTORY_TOL, f"{name}, {mode}, h = {step}: off the exact trajectory by {deviation:.3g} rad"
    # each switch and the arrival is an event instant of the master (two rows at one time)
    t = samples["time"]
    doubled = set(t[1:][t[1:] == t[:-1]].tolist())
    for ts in list(observed) + [s["arrival_time"]]:
        assert ts in doubled, f"{name}, {mode}, h = {step}: no event rows at {ts!r} s; event rows at {sorted(doubled)}"


@pytest.mark.parametrize("start_time", (0.3, 1000.0), ids=["start=0.3s", "start=1000s"])
@pytest.mark.parametrize("mode", MODES)
def test_event_master_is_exact_with_a_later_start_time(built_fmus, mode, start_time):
    """``[simulation] start_time`` (take-off later than t = 0): the same bounds on every family, at 10 ms
    (the controller announces absolute times ``t_start + t_switch``; it must switch at exactly those)."""
    failures = []
    for name, P0, u_max, q0, q_r, _case, _k in FAMILIES:
        problem = dataclasses.replace(family_problem(P0, u_max, q0, q_r), start_time=start_time)
        s = simulate_problem(problem, built_fmus, step=0.01, mode=mode).summary
        observed, expected = s["switch_times"], s["closed_form"]["switch_times"]
        errors = [s["arrival_error"], s["errors_vs_closed_form"]["arrival_time"]]
        errors += [a - b for a, b in zip(observed, expected)] if len(observed) == len(expected) else [math.inf]
        if not all(e is not None and abs(e) <= ARRIVAL_TOL for e in errors):
            failures.append(f"{name}: arrival error {s['arrival_error']!r} rad, arrival {s['arrival_time']!r} s "
                            f"(closed form {s['closed_form']['T']!r}), switches {observed} (closed form {expected})")
    assert not failures, f"{mode}, start_time = {start_time} s, h = 10 ms:\n" + "\n".join(failures)


# ------------------------------------------------------------------- the fixed-step baseline


def _errors(problem, built_fmus, mode, step):
    """``(event run, fixed run)`` of one problem at one step."""
    return tuple(simulate_problem(problem, built_fmus, step=step, mode=mode, master=m) for m in ("event", "fixed"))


def _check_late(late, h, mode, where):
    """The fixed-step baseline's changes of u against the closed form's (``late`` = observed - exact, s).

    The first change is seen at the grid point after it: late by [0, h). In schedule mode every change
    is (the schedule is played back on the grid). In feedback mode a later change follows from the
    state the late first one left: it may come more than a step late or even early (measured: -0.26 h
    to 1.99 h), so only the first one is bounded."""
    bounded = late if mode == "schedule" else late[:1]
    assert np.all(bounded >= -1e-12) and np.all(bounded < h + 1e-12), f"{where}, {mode}: changes late by {late / h} h"


@pytest.mark.parametrize("mode", MODES)
def test_fixed_step_baseline_is_order_h_and_the_event_master_gains(built_fmus, mode):
    """The issue: "the fixed-step baseline's error at the same steps, recorded next to it, to show the gain".

    Paper's example. The baseline's switch and arrival come late by [0, h) (the grid point after the
    closed-form instant); its error shrinks with h (50 ms > 1 ms) but stays far above rounding
    (> 1e-5 rad at 1 ms) and within the late-switch bound; at 10 ms the event master is >= 1e4 times
    better (measured ~1e13)."""
    problem = diver_problem()
    table = {}
    for h in STEPS:
        event, fixed = _errors(problem, built_fmus, mode, h)
        table[h] = (event, fixed)
        sol = fixed.solution
        late = np.array(fixed.summary["switch_times"] + [fixed.summary["arrival_time"]]) - np.array(
            list(sol.switch_times) + [sol.T])
        _check_late(late, h, mode, f"h = {h}")
        if mode == "schedule":  # the baseline is exactly "the optimum with late changes": within the bound
            samples = fixed.result.samples
            t_end = float(samples["time"][-1])
            error = np.abs(posture(samples)[:, -1] - exact_posture(sol, t_end))
            bound = late_switch_bound(h, t_end)
            assert error[0] <= bound[0] + 1e-12 and error[1] <= bound[1] + 1e-12, (h, error, bound)
    print(f"\narrival error against the closed form, paper's example, {mode} mode (rad)")
    print(f"{'h':>8} {'event master':>14} {'fixed step':>12} {'gain':>10}")
    for h, (event, fixed) in table.items():
        e, f = event.summary["arrival_error"], fixed.summary["arrival_error"]
        print(f"{h * 1e3:6g}ms {e:14.3e} {f:12.3e} {f / max(e, 1e-300):10.2e}")
    err = {h: (ev.summary["arrival_error"], fx.summary["arrival_error"]) for h, (ev, fx) in table.items()}
    assert err[0.05][1] > err[0.001][1] > 1e-5
    assert all(e <= ARRIVAL_TOL for e, _ in err.values())
    assert err[0.01][1] >= 1e4 * max(err[0.01][0], ARRIVAL_TOL * 1e-4), err[0.01]


def test_fixed_step_baseline_on_every_family(built_fmus):
    """The same comparison on every case family (both modes, the three steps), as one printed table.

    Per family and mode: the baseline's changes are late as :func:`_check_late` says, its worst error over
    the three steps is above 1e-5 rad while the event master's is below the issue's bound, and at 10 ms
    the event master is at least 1e4 times better than the baseline on the family's worst mode."""
    lines = [f"{'family':32s} {'mode':9s}" + "".join(f" {'event ' + format(h * 1e3, 'g') + 'ms':>12} "
                                                    f"{'fixed ' + format(h * 1e3, 'g') + 'ms':>12}" for h in STEPS)]
    for name, P0, u_max, q0, q_r, _case, _k in FAMILIES:
        problem = family_problem(P0, u_max, q0, q_r)
        gain_10ms = []
        for mode in MODES:
            cells, fixed_errors = [], []
            for h in STEPS:
                event, fixed = _errors(problem, built_fmus, mode, h)
                e, f = event.summary["arrival_error"], fixed.summary["arrival_error"]
                assert e is not None and f is not None, f"{name}, {mode}, h = {h}: no arrival recorded"
                assert e <= ARRIVAL_TOL
                sol = fixed.solution
                observed = fixed.summary["switch_times"] + [fixed.summary["arrival_time"]]
                expected = list(sol.switch_times) + [sol.T]
                if len(observed) == len(expected):  # feedback at the fold may add a change (measured)
                    _check_late(np.array(observed) - np.array(expected), h, mode, f"{name}, h = {h}")
                fixed_errors.append(f)
                if h == 0.01:
                    gain_10ms.append(f / max(e, 1e-300))
                cells.append(f" {e:12.2e} {f:12.2e}")
            assert max(fixed_errors) > 1e-5, f"{name}, {mode}: the fixed-step baseline is too exact {fixed_errors}"
            lines.append(f"{name[:32]:32s} {mode:9s}" + "".join(cells))
        assert max(gain_10ms) >= 1e4, f"{name}: gain of the event master at 10 ms only {gain_10ms}"
    print("\narrival error (rad): event master vs fixed-step baseline\n" + "\n".join(lines))


# ------------------------------------------------------------------- rollback replay


class DirectFmu:
    """One FMU driven through fmpy's FMU2Slave by variable names (no master in between)."""

    def __init__(self, component, unzip_dir, instance_name=None):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        self.md = read_model_description(str(component.fmu_path), validate=False)
        self.unzip = extract(str(component.fmu_path), unzipdir=str(unzip_dir))
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzip,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=instance_name or component.name)
        self.parameters = dict(component.parameters)
        self.outputs = [v for v in self.md.modelVariables if v.causality == "output"]

    def start(self, t0=0.0):
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=t0)
        self.set(**self.parameters)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        return self

    def set(self, **values):
        for name, value in values.items():
            v = self.vars[name]
            if v.type == "Real":
                self.fmu.setReal([v.valueReference], [float(value)])
            elif v.type == "Boolean":
                self.fmu.setBoolean([v.valueReference], [bool(value)])
            else:
                self.fmu.setInteger([v.valueReference], [int(value)])

    def get(self, name):
        v = self.vars[name]
        getter = {"Real": self.fmu.getReal, "Integer": self.fmu.getInteger, "Boolean": self.fmu.getBoolean}[v.type]
        return float(getter([v.valueReference])[0])

    def all_outputs(self):
        return [self.get(v.name) for v in self.outputs]

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def _exchange(controller, plant):
    """Gauss-Seidel exchange at a communication point: the posture to the controller, then its command
    to the plant (the controller's outputs are direct feedthrough of psi, theta)."""
    controller.set(psi=plant.get("psi"), theta=plant.get("theta"))
    plant.set(u=controller.get("u"))


def _coupled(controller, plant, t, steps):
    """Step the pair by hand through ``steps`` (a list of h); returns ``(t, rows)``, one row of every output
    of both FMUs per communication point (after the exchange), as a float64 array."""
    rows = []
    for h in steps:
        _exchange(controller, plant)
        rows.append([t] + controller.all_outputs() + plant.all_outputs())
        controller.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        plant.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        t += h
    _exchange(controller, plant)
    rows.append([t] + controller.all_outputs() + plant.all_outputs())
    return t, np.array(rows, dtype=np.float64)


def _bits(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a, dtype=np.float64).tobytes()


@pytest.mark.parametrize("mode", MODES)
def test_rollback_replay_is_bit_identical_through_fmpy(built_fmus, mode, tmp_path):
    """The issue: "stepping, saving state, stepping on, restoring and stepping again gives bit-identical
    outputs", on both FMUs of the acrobat pair, driven directly through fmpy's FMU2Slave.

    The state is saved at t = 0.5 s, before the switch (0.5939 s) and the arrival (1.1878 s), so the
    replayed segment crosses both: the controller's memory (frozen plan, feedback phase and direction,
    arrival time) must come back with the state. Checked for fmi2GetFMUstate/fmi2SetFMUstate, for the
    same state serialized to bytes, freed and de-serialized (after stepping elsewhere, and in new instances
    of the two FMUs), and for a run with no save at all (saving has no side effect)."""
    system = acrobat_system(diver_problem(), built_fmus, mode=mode)
    head = [0.01] * 50  # to t = 0.5 s
    tail = [0.01] * 9 + [0.0038820374802877] + [0.0071179625197123] + [0.01] * 60 + [0.013]  # past the arrival

    def pair(tag):
        c = DirectFmu(system.component("controller"), tmp_path / f"c_{tag}").start()
        p = DirectFmu(system.component("plant"), tmp_path / f"p_{tag}").start()
        return c, p

    c, p = pair("straight")
    t, _ = _coupled(c, p, 0.0, head)
    _, straight = _coupled(c, p, t, tail)
    c.close(), p.close()

    c, p = pair("saved")
    t_save, _ = _coupled(c, p, 0.0, head)
    saved = (c.fmu.getFMUstate(), p.fmu.getFMUstate())
    _, first = _coupled(c, p, t_save, tail)
    phase_column = 1 + [v.name for v in c.outputs].index("phase")
    assert first[-1, phase_column] == 4.0, "the replayed segment must reach the arrival"
    c.fmu.setFMUstate(saved[0]), p.fmu.setFMUstate(saved[1])
    _, again = _coupled(c, p, t_save, tail)
    blobs = (c.fmu.serializeFMUstate(saved[0]), p.fmu.serializeFMUstate(saved[1]))
    c.fmu.freeFMUstate(saved[0]), p.fmu.freeFMUstate(saved[1])
    assert all(isinstance(b, (bytes, bytearray)) and len(b) > 0 for b in blobs)
    _coupled(c, p, t_save + sum(tail), [0.02] * 5)  # elsewhere, past the arrival
    restored = (c.fmu.deSerializeFMUstate(blobs[0]), p.fmu.deSerializeFMUstate(blobs[1]))
    c.fmu.setFMUstate(restored[0]), p.fmu.setFMUstate(restored[1])
    _, deserialized = _coupled(c, p, t_save, tail)
    c.fmu.freeFMUstate(restored[0]), p.fmu.freeFMUstate(restored[1])
    c.close(), p.close()
    c, p = pair("fresh")  # new instances of the same FMUs take the serialized state too
    restored = (c.fmu.deSerializeFMUstate(blobs[0]), p.fmu.deSerializeFMUstate(blobs[1]))
    c.fmu.setFMUstate(restored[0]), p.fmu.setFMUstate(restored[1])
    _, fresh = _coupled(c, p, t_save, tail)
    c.close(), p.close()

    assert first.shape == straight.shape
    assert _bits(first) == _bits(straight), "saving the state changed the run"
    for label, replay in (("setFMUstate", again), ("serialize/deserialize", deserialized),
                          ("deserialize in new instances", fresh)):
        differ = np.argwhere(replay != first)
        assert _bits(replay) == _bits(first), (
            f"{mode}: replay after {label} differs from the first pass at (row, column) {differ[:5].tolist()}")


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("step", (0.05, 0.01), ids=["h=50ms", "h=10ms"])
def test_state_saving_policies_give_bit_identical_samples(built_fmus, mode, step):
    """Through the master: state_saving 'always' (a snapshot before every step), 'predict' (the default:
    snapshots only where a crossing is predicted, plus checkpoints) and 'checkpoint' (every crossing found
    by restore + replay of logged steps) give bit-identical samples and events, on every family."""
    for name, P0, u_max, q0, q_r, _case, _k in FAMILIES:
        problem = family_problem(P0, u_max, q0, q_r)
        runs = {policy: simulate_problem(problem, built_fmus, step=step, mode=mode, state_saving=policy)
                for policy in ("always", "predict", "checkpoint")}
        ref = runs["always"].result
        for policy in ("predict", "checkpoint"):
            r = runs[policy].result
            assert r.samples.dtype == ref.samples.dtype and len(r.samples) == len(ref.samples), (name, policy)
            for col in ref.samples.dtype.names:
                assert _bits(r.samples[col]) == _bits(ref.samples[col]), f"{name}, {mode}: `{col}` differs ({policy})"
            events = [(e.time, e.kind, e.variable, e.left, e.right) for e in r.events]
            assert events == [(e.time, e.kind, e.variable, e.left, e.right) for e in ref.events], (name, policy)
        if mode == "feedback":  # the feedback law's switches are located by rollback: the policies were exercised
            assert ref.rollbacks > 0 and ref.state_saves >= ref.steps, (name, ref.rollbacks, ref.state_saves)
            assert runs["checkpoint"].result.replayed_steps > 0, name


# ------------------------------------------------------------------- the SSP system file


@pytest.fixture(scope="module")
def system_files(built_fmus, tmp_path_factory):
    """The build's system file: ``build_scripts.build.write_system_ssp`` into a folder holding the built
    FMUs, with the announced switches (its default) and without: ``{"announced": path, "plain": path}``."""
    from build_scripts.build import SYSTEM_FILE, write_system_ssp

    folder = tmp_path_factory.mktemp("system")
    for path in built_fmus.values():
        shutil.copy2(path, folder / path.name)
    files = {}
    for label, announce in (("plain", False), ("announced", True)):
        written = write_system_ssp(folder, announce_switch=announce)
        assert written == folder / SYSTEM_FILE and written.is_file()
        files[label] = written.rename(folder / f"acrobat_{label}.ssp")
    files["default"] = write_system_ssp(folder)  # what `python -m build_scripts.build` writes
    return files


def _same_system(a, b):
    """Same components (names, FMU contents, parameter values and types) and connections."""
    assert [c.name for c in a.components] == [c.name for c in b.components]
    for ca, cb in zip(a.components, b.components):
        assert ca.fmu_path.read_bytes() == cb.fmu_path.read_bytes(), ca.name
        assert dict(ca.parameters) == dict(cb.parameters), ca.name
        assert {k: type(v) for k, v in ca.parameters.items()} == {k: type(v) for k, v in cb.parameters.items()}
    assert a.connections == b.connections


def test_the_default_system_file_has_the_announced_switches(system_files, built_fmus):
    from cosim import read_ssp

    _same_system(read_ssp(system_files["default"]), acrobat_system(diver_problem(), built_fmus, announce_switch=True))


@pytest.mark.parametrize("announced", (False, True), ids=["plain", "announced"])
@pytest.mark.parametrize("mode", MODES)
def test_our_master_runs_the_system_file_like_simulate_problem(system_files, built_fmus, announced, mode):
    """cosim.read_ssp of the build's file gives the system acrobat_system builds, and cosim.simulate on it
    (with simulate_problem's event settings) gives bit-identical samples."""
    from cosim import read_ssp, simulate

    system = read_ssp(system_files["announced" if announced else "plain"])
    _same_system(system, acrobat_system(diver_problem(), built_fmus, announce_switch=announced))
    if mode == "feedback":
        system = system.with_parameters("controller", feedback=True)
    run = simulate_problem(diver_problem(), built_fmus, step=0.01, mode=mode, announce_switch=announced)
    stop = float(run.result.samples["time"][-1])
    result = simulate(system, start_time=0.0, stop_time=stop, step_size=0.01,
                      record=[f"plant.{v}" for v in PLANT_OUTPUTS] + [f"controller.{v}" for v in CONTROLLER_OUTPUTS],
                      time_event_outputs={"controller": ["t_next_switch", "t_arrival"]},
                      state_event_outputs={"controller": {"switching_function": +1}})
    assert result.samples.dtype == run.result.samples.dtype and len(result.samples) == len(run.result.samples)
    for col in result.samples.dtype.names:
        assert _bits(result.samples[col]) == _bits(run.result.samples[col]), col
    assert run.summary["arrival_error"] <= ARRIVAL_TOL


def test_libcosim_runs_the_system_file_plain_loop_order_h(system_files, built_fmus):
    """libcosim (fixed step, Jacobi: one step of delay per link) on the build's file without the announced
    switches: our Python model of that scheme (importer_helpers.jacobi_schedule) to rounding, and an O(h)
    terminal error within the late-switch bound (nonzero: the grid matters)."""
    h, n = 0.01, 150
    trajectory = run_isolated("libcosim_ssp", ssp=system_files["plain"], step=h, n_steps=n,
                              observe={"plant": ["psi", "theta"], "controller": ["u"]}, fmus=pair_models(built_fmus))
    q = np.array([trajectory["plant.psi"], trajectory["plant.theta"]])
    assert np.abs(q - jacobi_schedule(h, n, announced=False)).max() < ROUNDING
    sol = simulate_problem(diver_problem(), built_fmus, step=h).solution
    error = np.abs(q[:, -1] - exact_posture(sol, n * h))
    bound = late_switch_bound(h, n * h)
    print(f"libcosim, plain loop, h = {h}: terminal error psi {error[0]:.3g}, theta {error[1]:.3g} rad (bound {bound})")
    assert error[0] <= bound[0] and error[1] <= bound[1]
    assert error.max() > 1e-3  # O(h), not exact: this file has no announced switches


@pytest.mark.parametrize("step", (0.01, 0.025), ids=["h=10ms", "h=25ms"])
def test_libcosim_runs_the_system_file_exactly_with_the_announced_switches(system_files, built_fmus, step):
    """libcosim on the build's default file (announced switches connected, apply_switch bound true): the
    closed form to 1e-9 rad at every communication point, on a 10 ms and a 25 ms grid."""
    n = round(1.5 / step)
    trajectory = run_isolated("libcosim_ssp", ssp=system_files["announced"], step=step, n_steps=n,
                              observe={"plant": ["psi", "theta"]}, fmus=pair_models(built_fmus))
    sol = simulate_problem(diver_problem(), built_fmus, step=step).solution
    q = np.array([trajectory["plant.psi"], trajectory["plant.theta"]])
    error = np.abs(q - exact_posture(sol, trajectory.time)).max()
    print(f"libcosim, announced switches, h = {step}: max error {error:.3g} rad")
    assert error < EXACT


def fmpy_ssp_plan(times: np.ndarray, h: float):
    """``(Solution, t_start)``: the schedule the controller FMU solves under fmpy.ssp (see fmpy_ssp_model)."""
    from controller import DIVER, solve
    from plant import flow

    p = DIVER_PROBLEM
    q1 = flow(np.array(p["q0"], dtype=float), 0.0, h, DIVER, p["P0"])  # the plant's first step: u = 0
    inertia = DIVER.inertia.M1 + DIVER.inertia.A1 * np.cos(float(q1[0]))
    q2 = (float(q1[0]), float(q1[1]) + p["P0"] * (h / inertia))  # and its second: the controller's u = 0
    return solve(DIVER, p["P0"], p["u_max"], q2, p["q_r"]), times[1] + h


def fmpy_ssp_model(times: np.ndarray, h: float, *, announced: bool) -> np.ndarray:
    """Our Python model of ``fmpy.ssp.simulate_ssp`` (fmpy 0.3.32) on the acrobat pair in schedule mode.

    Its scheme (read from fmpy/ssp/simulation.py): every connector the SSP lists starts at 0.0 and
    nothing is exchanged before the first step; each step sets every listed input from its connector
    (an unconnected one stays 0 for good), steps every FMU, reads the outputs, then copies outputs to
    connectors; the row stamped ``t_k`` (a running sum ``t += h``) holds the values after the step to
    ``t_k + h``. So the controller's first doStep sees psi = theta = 0 and ``measurement_valid`` false:
    it commands u = 0 and announces nothing; the plant flies its first step with u = 0 (its inputs are
    still 0) and its second with the controller's u = 0. At its second doStep the controller has the
    plant's q(t_1) and solves the schedule from the posture after that second u = 0 step, starting at
    ``t_1 + h`` (fmpy_ssp_plan); steps k >= 2 get that schedule's command at t_k (and, if announced, its
    remaining arc ends after t_k with the next arc's u, applied inside the step).
    Returns the plant posture per row, shape (2, len(times)).
    """
    from controller import DIVER
    from plant import flow

    p = DIVER_PROBLEM
    sol, t0 = fmpy_ssp_plan(times, h)
    q = np.array(p["q0"], dtype=float)
    out = np.empty((2, len(times)))
    for k, t in enumerate(times):
        if k <= 1:
            u, inside = 0.0, []
        else:
            u = sol.control(t, t0)
            i = sol.arc_index(t, t0)
            ends = [(t0 + a.t_end, sol.arcs[j + 1].u if j + 1 < len(sol.arcs) else 0.0)
                    for j, a in enumerate(sol.arcs) if j >= i]
            inside = [(ts, ua) for ts, ua in ends if t < ts < t + h] if announced else []
        t_piece = t
        for ts, ua in inside:
            q, t_piece, u = flow(q, u, ts - t_piece, DIVER, p["P0"]), ts, ua
        q = flow(q, u, (t + h) - t_piece, DIVER, p["P0"])
        out[:, k] = q
    return out


@pytest.mark.parametrize("announced", (False, True), ids=["plain", "announced"])
def test_fmpy_ssp_runs_the_system_file(system_files, built_fmus, announced):
    """fmpy.ssp.simulate_ssp runs the build's file (its parameters passed as parameter_set, since it
    ignores ParameterBindings: cosim.ssp.fmpy_parameter_set): the result is our model of fmpy.ssp's
    scheme (fmpy_ssp_model) to rounding. That scheme does not initialize the connectors; the controller
    waits one step (measurement_valid false, or its first measurement) and plans from the plant's own
    posture: with the announced switches the run is that plan's closed form, so the arrival is exact."""
    from cosim import read_ssp
    from cosim.ssp import fmpy_parameter_set
    from fmpy.ssp.simulation import simulate_ssp

    path = system_files["announced" if announced else "plain"]
    h = 0.01
    rows = simulate_ssp(str(path), start_time=0.0, stop_time=1.5, step_size=h,
                        parameter_set=fmpy_parameter_set(read_ssp(path)))
    assert len(rows) == 150
    q = np.array([rows["plant.psi"], rows["plant.theta"]])
    model = fmpy_ssp_model(rows["time"], h, announced=announced)
    deviation = np.abs(q - model).max()
    print(f"fmpy.ssp, {'announced' if announced else 'plain'}: {deviation:.3g} rad from the model of its scheme")
    assert deviation < ROUNDING
    assert np.abs(rows["plant.angular_momentum"] - DIVER_PROBLEM["P0"]).max() < 1e-10  # (1) conserved
    sol, t0 = fmpy_ssp_plan(rows["time"], h)
    assert rows["controller.t_arrival"][-1] == t0 + sol.T
    closed_form = exact_posture(sol, rows["time"][2:] + h - t0)
    if announced:  # the plan's closed form at every row from its start on: the arrival is exact
        assert np.abs(q[:, 2:] - closed_form).max() < EXACT
    else:  # no announced switches: each change of u comes at the next grid point, O(h)
        assert np.abs(q[:, -1] - closed_form[:, -1]).max() > 1e-3


@pytest.mark.parametrize("step", (0.01, 0.001), ids=["h=10ms", "h=1ms"])
def test_fmpy_ssp_runs_the_system_file_in_feedback_mode(system_files, built_fmus, step):
    """The same file under fmpy.ssp with the controller's ``feedback`` set true in the parameter set: the
    law measures the posture at every step, so it recovers from fmpy.ssp's zero first inputs and one step
    of delay per link. It arrives (phase 4) within 6 h of the closed-form T (each late decision costs up
    to 2 h, as in tests/test_importers.py) and holds psi within 2 u_max h of psi_r (measured: u_max h)."""
    from cosim import read_ssp
    from cosim.ssp import fmpy_parameter_set
    from fmpy.ssp.simulation import simulate_ssp

    path = system_files["plain"]
    system = read_ssp(path).with_parameters("controller", feedback=True)
    rows = simulate_ssp(str(path), start_time=0.0, stop_time=1.5, step_size=step,
                        parameter_set=fmpy_parameter_set(system))
    sol = simulate_problem(diver_problem(), built_fmus, step=step).solution
    arrived = np.flatnonzero(rows["controller.phase"] == 4)
    assert arrived.size, "fmpy.ssp: the feedback law never reported the arrival"
    t_arrival = rows["controller.t_arrival"][-1]
    print(f"fmpy.ssp, feedback, h = {step}: arrival {t_arrival:.4f} s (closed form {sol.T:.4f} s), "
          f"final psi {rows['plant.psi'][-1]:.3g} rad")
    assert sol.T <= t_arrival <= sol.T + 6 * step
    assert abs(rows["plant.psi"][-1] - DIVER_PROBLEM["q_r"][0]) <= 2 * DIVER_PROBLEM["u_max"] * step + 1e-12
    assert np.all(rows["controller.u"][arrived[0]:] == 0.0)


# ------------------------------------------------------------------- the written results


def test_summary_json_has_the_issue_keys(built_fmus, tmp_path):
    """summary.json written by SimulationRun.write: the issue's keys, with the types and values of the run."""
    run = simulate_problem(diver_problem(), built_fmus, step=0.01, mode="feedback")
    assert isinstance(run, SimulationRun)
    paths = run.write(tmp_path / "out")
    data = json.loads(paths["summary"].read_text())
    missing = [k for k in ISSUE_SUMMARY_KEYS if k not in data]
    assert not missing, f"summary.json lacks {missing}; it has {sorted(data)}"
    assert isinstance(data["arrival_time"], float) and isinstance(data["arrival_error"], float)
    assert isinstance(data["q_arrival"], list) and len(data["q_arrival"]) == 2
    assert isinstance(data["q_r"], list) and len(data["q_r"]) == 2
    assert isinstance(data["switch_times"], list) and all(isinstance(x, float) for x in data["switch_times"])
    assert isinstance(data["events"], list) and all({"time", "kind"} <= set(e) for e in data["events"])
    assert isinstance(data["steps"], int) and isinstance(data["rollbacks"], int)
    assert isinstance(data["wall_time_s"], float) and data["wall_time_s"] > 0
    for key in ISSUE_SUMMARY_KEYS:  # the file says what the run says (floats round-trip through JSON)
        assert data[key] == run.summary[key], key
    assert data["arrival_error"] == max(abs(a - b) for a, b in zip(data["q_arrival"], data["q_r"]))
    assert data["q_r"] == pytest.approx([0.0, 3.5 * math.pi], abs=1e-15)
    assert data["steps"] == run.result.steps and data["rollbacks"] == run.result.rollbacks > 0


@pytest.mark.parametrize("mode", MODES)
def test_results_csv_has_left_and_right_rows_at_each_event(built_fmus, tmp_path, mode):
    """results.csv is read by fmpy.util.read_csv, equals the master's samples bit for bit, and has two rows
    with equal time at each switch and at the arrival.

    Feedback mode: the left row has the command applied up to the instant, the right row the command from
    it on (u changes between them). Schedule mode (docs/command-line.md, results.csv): the controller's command is
    driven by time, which has no observable left limit in FMI 2.0 co-simulation, so both rows show the
    new command; the old one is the last grid row's (u changes between it and the event rows)."""
    from fmpy.util import read_csv

    run = simulate_problem(diver_problem(), built_fmus, step=0.01, mode=mode)
    path = run.write(tmp_path / mode)["results"]
    table = read_csv(str(path))
    samples = run.result.samples
    assert table.dtype.names == samples.dtype.names
    for col in samples.dtype.names:
        assert _bits(table[col]) == _bits(samples[col]), col
    t, u = table["time"], table["controller.u"]
    sol = run.solution
    arcs = sol.arcs
    for k, ts in enumerate(list(sol.switch_times) + [sol.T]):
        rows = np.flatnonzero(np.abs(t - ts) <= SWITCH_TOL)
        assert len(rows) == 2 and t[rows[0]] == t[rows[1]], f"{mode}: rows at {ts!r} s: {t[rows].tolist()}"
        before, after = arcs[k].u, arcs[k + 1].u if k + 1 < len(arcs) else 0.0
        left = before if mode == "feedback" else after
        shown = (u[rows[0] - 1], u[rows[0]], u[rows[1]])
        assert shown == (before, left, after), (
            f"{mode}: at the change of u at t = {ts!r} s results.csv shows u = {shown} (grid row before, left, "
            f"right); expected {(before, left, after)}")
        assert t[rows[0] - 1] < ts < t[rows[1] + 1]
