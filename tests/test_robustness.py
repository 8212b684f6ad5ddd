"""Robustness of the feedback law (docs/robustness, bench/robustness.py): the plant is not the model.

The issue's claims, on a representative subset of bench/robustness.py's cases (the paper's diver,
III-B; controller with the paper's body and P0, plant off; both FMUs under the event master):

* under mismatch the feedback law (with the study's margin, ``bench.robustness.MARGIN = 0.12``)
  arrives at least 10 times closer than the schedule, at 10 ms and at 1 ms;
* its error falls from 10 ms to 1 ms, and stays under the sampled sliding mode's bound
  ``drift rate x h`` (:func:`drift_bound`). The bound falls with h; a single case's error depends
  also on where the arrival falls in the grid, so it is asserted on the measured subset only
  (results.md has a counterexample: test_controller's "case A" with l x0.9, 1.5e-4 rad at 10 ms,
  1.8e-4 rad at 1 ms, both far under their bounds);
* a singular problem (test_controller's "A-singular") behaves the same;
* with ``settle`` (hold u = 0 at x1 = 0 until x2 = 0) the arrival is exact to the law's ``tol``;
* the limits, measured: without the margin a plant that turns faster than the model is not
  corrected (the state leaves the switching line on the side no control can bring back), and
  sensor noise is not averaged away (the error is a few noise stds, at any step).

Numbers in the comments are from ``python bench/robustness.py`` (docs/robustness/results.md).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_fixtures import built_fmus  # noqa: F401  (fixture)

from bench.robustness import (
    MARGIN,
    NOMINAL,
    arrival_error,
    body_case,
    mismatch_cases,
    noise_case,
    p0_case,
    required_margin,
    simulate_case,
)
from controller import DIVER, FeedbackLaw, ParameterError, Phase, solve

P0, U_MAX, Q0, Q_R = 170.0, 5.0, (0.0, math.pi / 2), (0.0, 3.5 * math.pi)
STEPS = (0.01, 0.001)

# The subset: the worst body parameter both ways (l, the leg's CM distance: largest schedule
# errors, 0.45 / 0.49 rad, and the largest margin needed, 0.110) and P0 both ways.
SUBSET = {c.label: c for c in (body_case("l", 0.9), body_case("l", 1.1), p0_case(0.95), p0_case(1.05))}

_RUNS: dict = {}


def run(fmus, case, mode, step, margin=0.0, **kw):
    """Arrival error (rad) of one co-simulation, cached per test process."""
    key = (case, mode, step, margin, tuple(sorted(kw.items())))
    if key not in _RUNS:
        summary, result = simulate_case(case, fmus, mode=mode, step=step, margin=margin, **kw)
        assert summary["status"] == "success", summary["message"]
        _RUNS[key] = (arrival_error(summary), summary, result)
    return _RUNS[key]


def drift_bound(case, margin: float, step: float) -> float:
    """The sampled sliding mode's arrival error bound (rad): after the last correction (which ends
    on the line), the state drifts under the line at ``(1 + margin) p_model - p_plant +
    u_max |w_model' - w_plant'|`` (see bench.robustness.required_margin) for less than one step,
    within ``u_max * step`` of the target's psi = 0."""
    psi = np.linspace(-U_MAX * step, U_MAX * step, 201)
    plant = case.plant_body or DIVER
    P0_plant = case.plant_P0 or P0
    im, ip = DIVER.inertia, plant.inertia
    dw = im.coupling(psi) / im.total(psi) - ip.coupling(psi) / ip.total(psi)
    rate = (1 + margin) * P0 / im.total(psi) - P0_plant / ip.total(psi) + U_MAX * np.abs(dw)
    return float(np.max(rate)) * step


# --- the law alone -----------------------------------------------------------------------------


def _second_arc_state(t=0.9):
    sol = solve(DIVER, P0, U_MAX, Q0, Q_R)
    assert sol.case == "B" and sol.arcs[-1].phase is Phase.SECOND_ARC and sol.arcs[-1].t_start < t < sol.T
    return sol, tuple(float(v) for v in sol.state(t))


def test_below_the_line_the_last_arc_reenters_the_first_arc_with_hysteresis():
    sol, (psi, theta) = _second_arc_state()
    law = FeedbackLaw.for_solution(sol)
    d = -1  # case B: first arc -u_max, last arc +u_max along line II
    on = law.decide((psi, theta), Phase.SECOND_ARC, d)
    assert (on.u, on.phase) == (-d * U_MAX, Phase.SECOND_ARC)
    # theta lowered: x2 lowered by the same amount (6), under line II -> the first arc's control
    below = law.decide((psi, theta - 1e-3), Phase.SECOND_ARC, d)
    assert (below.u, below.phase, below.direction) == (d * U_MAX, Phase.FIRST_ARC, d)
    # the first arc (kept direction) then rides back up to the line: its switching function rises to 0
    again = law.decide((psi, theta - 1e-3), Phase.FIRST_ARC, d)
    assert again.u == d * U_MAX and again.switching_function == pytest.approx(-1e-3, rel=1e-9)
    # inside the hysteresis band (slide_band = 1e-7 rad) and above the line: no correction
    for dtheta in (-0.5 * law.slide_band, +1e-3):
        dec = law.decide((psi, theta + dtheta), Phase.SECOND_ARC, d)
        assert (dec.u, dec.phase) == (-d * U_MAX, Phase.SECOND_ARC)


def test_margin_scales_the_switching_lines_and_zero_is_the_optimal_law():
    sol = solve(DIVER, P0, U_MAX, Q0, Q_R)
    law0, law = FeedbackLaw.for_solution(sol), FeedbackLaw.for_solution(sol, margin=MARGIN)
    x1 = np.linspace(-3.0, 3.0, 13)
    np.testing.assert_allclose(law.canonical.line_II(x1), (1 + MARGIN) * law0.canonical.line_II(x1), rtol=1e-14, atol=1e-15)
    assert FeedbackLaw.for_solution(sol, margin=0.0).canonical == law0.canonical  # same P0, bit for bit
    # the margin's law switches earlier on the first arc (its line II is lower): measured 17 ms
    # before the optimal t2 = 0.5939 s; at the optimal switch both laws are past their lines
    t_early = sol.switch_times[0] - 0.05
    early = law.decide(tuple(float(v) for v in sol.state(t_early)), Phase.FIRST_ARC, -1)
    assert early.phase is Phase.FIRST_ARC
    assert sol.switch_times[0] - 0.02 < t_early + early.time_to_switch < sol.switch_times[0] - 0.01
    q_switch = sol.switch_states[0]
    assert law0.decide(q_switch, Phase.FIRST_ARC, -1).phase is Phase.SECOND_ARC
    assert law.decide(q_switch, Phase.FIRST_ARC, -1).phase is Phase.SECOND_ARC


def test_settle_holds_u_zero_at_x1_zero_until_x2_reaches_the_target():
    sol = solve(DIVER, P0, U_MAX, Q0, Q_R)
    law = FeedbackLaw.for_solution(sol, settle=True)
    psi_r, theta_t = sol.q_target
    # at x1 = 0 with theta 1e-3 short of the target: u = 0, phase SINGULAR with direction 0, and a
    # switching function x2 (6) that rises through 0 at the target; the time to it at p(0) (8)
    dec = law.decide((psi_r, theta_t - 1e-3), Phase.SECOND_ARC, -1)
    assert (dec.u, dec.phase, dec.direction) == (0.0, Phase.SINGULAR, 0)
    assert dec.time_to_switch == pytest.approx(1e-3 * DIVER.inertia.total(0.0) / P0, rel=1e-9)
    held = law.decide((psi_r, theta_t - 1e-3), Phase.SINGULAR, 0)
    assert held.u == 0.0 and held.switching_function == pytest.approx(-1e-3, rel=1e-6)
    assert law.decide((psi_r, theta_t), Phase.SINGULAR, 0).phase is Phase.ARRIVED
    # without settle (the default), or past the target (cannot wait back): arrived at once
    assert FeedbackLaw.for_solution(sol).decide((psi_r, theta_t - 1e-3), Phase.SECOND_ARC, -1).phase is Phase.ARRIVED
    assert law.decide((psi_r, theta_t + 1e-3), Phase.SECOND_ARC, -1).phase is Phase.ARRIVED


@pytest.mark.parametrize("kwargs, field", [
    ({"margin": -0.1}, "margin"), ({"margin": 1.0}, "margin"), ({"margin": math.nan}, "margin"), ({"margin": "0.1"}, "margin"),
    ({"slide_band": 1e-10}, "slide_band"), ({"slide_band": math.inf}, "slide_band"), ({"settle": 1}, "settle"),
])
def test_bad_robustness_parameters_name_the_field(kwargs, field):
    with pytest.raises(ParameterError) as err:
        FeedbackLaw(DIVER, P0, U_MAX, Q_R, **kwargs)
    assert err.value.field == field


def test_the_study_margin_covers_every_mismatch_case():
    need = {c.label: required_margin(DIVER, c.plant_body or DIVER, P0, c.plant_P0 or P0, U_MAX) for c in mismatch_cases()}
    worst = max(need, key=need.get)
    # measured: l x0.9 needs 0.110 (its p ratio reaches 1.0845 and the w' term adds 0.026), P0 x1.05 0.050
    assert worst == "l x0.9" and 0.10 < need[worst] <= MARGIN
    assert need["P0 x1.05"] == pytest.approx(0.05, abs=1e-12)


def test_the_mismatch_sweep_file_holds_the_study_plants():
    """examples/sweeps/robustness-mismatch.toml (the study's runs, bench/robustness.py) has the
    nominal plant and exactly the plants of ``mismatch_cases()`` (the subset these tests run), by
    name and value, bit for bit (each value the product the bench's ``body_case`` computes)."""
    from acrobat.sweep.spec import load_sweep
    from bench.robustness import SWEEPS

    spec = load_sweep(SWEEPS["mismatch"])
    cases = {c.name: c.values for c in spec.cases}
    expected = {"nominal": {}}
    for c in mismatch_cases():
        if c.plant_body is not None:
            name = next(n for n in ("M", "L", "J_L", "m", "l", "J_l") if getattr(c.plant_body, n) != getattr(DIVER, n))
            expected[c.label] = {f"plant_body.{name}": getattr(c.plant_body, name)}
        else:
            expected[c.label] = {"plant_motion.P0": c.plant_P0}
    assert cases == expected


# --- through the FMUs and the event master -------------------------------------------------------


@pytest.mark.parametrize("label", list(SUBSET))
def test_feedback_with_margin_arrives_10x_closer_than_the_schedule(built_fmus, label):
    case = SUBSET[label]
    errors = {}
    for h in STEPS:
        schedule = run(built_fmus, case, "schedule", h)[0]
        feedback = run(built_fmus, case, "feedback", h, MARGIN)[0]
        errors[h] = feedback
        # measured (results.md): schedule 0.45-0.49 rad at both steps; feedback 3e-4..2.5e-3 rad at
        # 10 ms, 1e-5..5.6e-4 rad at 1 ms: gains of 180x to 40000x
        assert schedule >= 0.4, (label, h, schedule)
        assert schedule >= 10 * feedback, (label, h, schedule, feedback)
        # the sliding mode's bound: the drift under the line for less than one step
        assert feedback <= drift_bound(case, MARGIN, h), (label, h, feedback, drift_bound(case, MARGIN, h))
    assert errors[0.001] < errors[0.01], (label, errors)


@pytest.mark.parametrize("label", list(SUBSET))
def test_settle_makes_the_arrival_exact_under_mismatch(built_fmus, label):
    # measured 1.7e-10..7.1e-10 rad at 10 and 1 ms: the law declares the arrival within tol = 1e-9 rad
    # of x2 = 0 (the master's event tolerance, 1e-12 s, adds ~4e-12 rad); the wait costs < 1 ms
    case = SUBSET[label]
    for h in STEPS:
        err, summary, _ = run(built_fmus, case, "feedback", h, MARGIN, settle=True)
        assert err <= 2e-9, (label, h, err)
        plain = run(built_fmus, case, "feedback", h, MARGIN)[1]
        assert 0.0 <= summary["arrival_time"] - plain["arrival_time"] < 0.3 * h


def test_without_margin_only_a_slower_plant_is_corrected(built_fmus):
    # P0 x0.95: the plant falls under line II, the sliding correction lifts it back: measured
    # 6.4e-4 rad (10 ms) and 4.4e-5 rad (1 ms), against 0.47 rad for the schedule
    slow = p0_case(0.95)
    for h in STEPS:
        assert run(built_fmus, slow, "feedback", h)[0] <= run(built_fmus, slow, "schedule", h)[0] / 100
    # P0 x1.05: the plant rises above the line, where x2 outruns the line under either control
    # ((5), (22)/(24)): measured 0.23 rad at both steps, only 2x better than the schedule's 0.47
    fast = p0_case(1.05)
    for h in STEPS:
        err = run(built_fmus, fast, "feedback", h)[0]
        assert 0.1 < err < run(built_fmus, fast, "schedule", h)[0]


def test_nominal_plant_margin_zero_is_exact_and_the_margin_costs_order_h(built_fmus):
    # margin 0 on the model's own plant: the optimal law, exact (measured 1.1e-14 / 3.6e-14 rad;
    # the bound for the event master is 1e-8 rad)
    for h in STEPS:
        assert run(built_fmus, NOMINAL, "feedback", h)[0] <= 1e-8
    # margin 0.12 rides a line below the optimal one: measured 2.8e-3 rad (10 ms), 5.4e-5 rad (1 ms),
    # arrival 1.2262 s instead of T = 1.1878 s
    for h in STEPS:
        err, summary, _ = run(built_fmus, NOMINAL, "feedback", h, MARGIN)
        assert 1e-6 < err <= drift_bound(NOMINAL, MARGIN, h)
        assert summary["arrival_time"] == pytest.approx(1.2262, abs=2e-3)


def test_sensor_noise_is_a_function_of_time_so_rollbacks_replay_it(built_fmus):
    case = noise_case(1e-3, 0)
    samples = {}
    for policy in ("always", "checkpoint"):
        summary, result = simulate_case(case, built_fmus, mode="feedback", step=0.01, margin=MARGIN, state_saving=policy)
        samples[policy] = result.samples
        assert summary["rollbacks"] > 0  # state events were bracketed by rollbacks
    a, b = samples["always"], samples["checkpoint"]
    for name in ("time", "plant.theta", "controller.x2", "controller.u"):
        assert np.array_equal(a[name], b[name]), name
    # the controller saw noisy angles: its x2 is not the plant's (6) at the first row
    nominal = run(built_fmus, NOMINAL, "feedback", 0.01)[2].samples
    assert a["controller.x2"][0] != nominal["controller.x2"][0]


def test_sensor_noise_limits_both_modes_to_a_few_noise_stds(built_fmus):
    # std 1e-3 rad, seed 0; measured: schedule 9.5e-3 rad (the plan solved from one noisy
    # measurement), feedback with margin 1.5e-3 (10 ms) / 2.0e-3 rad (1 ms): the feedback law
    # follows the noisy state, so its error is set by the noise, not by the step (no 10x claim)
    case = noise_case(1e-3, 0)
    for h in STEPS:
        schedule = run(built_fmus, case, "schedule", h)[0]
        feedback = run(built_fmus, case, "feedback", h, MARGIN)[0]
        assert 1e-3 < schedule < 2e-2
        assert 2e-4 < feedback < 5e-3


# --- the controller FMU's new parameters (slave class, no binary) ----------------------------------

BAD_ROBUSTNESS_PARAMETERS = [
    ("robust_margin", -0.1, "[0, 1)"), ("robust_margin", 1.0, "[0, 1)"), ("robust_margin", math.nan, "[0, 1)"),
    ("noise_std", -1e-3, ">= 0"), ("noise_std", math.inf, ">= 0"),
    ("noise_period", 0.0, ">= 1e-9"), ("noise_period", math.nan, ">= 1e-9"),
]


@pytest.mark.parametrize("name, value, allowed", BAD_ROBUSTNESS_PARAMETERS, ids=[f"{n}={v}" for n, v, _ in BAD_ROBUSTNESS_PARAMETERS])
def test_bad_robustness_parameter_is_logged_and_refused(name, value, allowed):
    from fmu_fixtures import Slave, slave_classes

    s = Slave(slave_classes()[0], **{name: value}).init()
    errors = s.messages(status=3)
    assert len(errors) == 1 and f"`{name}`" in errors[0].msg and allowed in errors[0].msg, [m.msg for m in s.fmu.log_queue]
    assert s.step(0.0, 0.01) is False


def test_controller_fmu_noise_is_added_to_the_measurement_and_replayable():
    from fmu_fixtures import Slave, slave_classes

    cls = slave_classes()[0]
    clean = Slave(cls, feedback=True, psi=0.1, theta=1.0).init()
    noisy = Slave(cls, feedback=True, psi=0.1, theta=1.0, noise_std=1e-3, noise_seed=7).init()
    again = Slave(cls, feedback=True, psi=0.1, theta=1.0, noise_std=1e-3, noise_seed=7).init()
    other = Slave(cls, feedback=True, psi=0.1, theta=1.0, noise_std=1e-3, noise_seed=8).init()
    x1_clean = clean.get("x1")
    assert x1_clean == 0.1  # no noise: x1 = psi - psi_r (6), bit for bit
    dx = noisy.get("x1") - x1_clean
    assert 0 < abs(dx) < 5e-3  # one N(0, 1e-3^2) value at the first knot
    assert again.get("x1") == noisy.get("x1") and other.get("x1") != noisy.get("x1")


@pytest.mark.parametrize("factor", (0.9, 1.1))
def test_a_singular_problem_is_corrected_too(built_fmus, factor):
    # test_controller's "A-singular" family (first arc, u = 0 at the fold psi = pi, last arc along
    # line I), leg's CM distance l off by 10 %; measured (results.md, FAMILIES table):
    # schedule 0.37 / 0.54 rad, margin 0.12: 5.2e-4, 2.1e-4 / 6.3e-3, 2.6e-4 rad, settle <= 9e-10 rad
    import dataclasses

    from acrobat.problem import diver_problem

    problem = dataclasses.replace(diver_problem(), q0=(1.0, math.pi / 2), q_r=(0.0, 7 * math.pi / 2 + 2 * math.pi))
    assert solve(DIVER, P0, U_MAX, problem.q0, problem.q_r).case == "A-singular"
    case = body_case("l", factor)
    errors = {}
    for h in STEPS:
        schedule = arrival_error(simulate_case(case, built_fmus, mode="schedule", step=h, problem=problem)[0])
        errors[h] = arrival_error(simulate_case(case, built_fmus, mode="feedback", step=h, margin=MARGIN, problem=problem)[0])
        settled = arrival_error(simulate_case(case, built_fmus, mode="feedback", step=h, margin=MARGIN, settle=True,
                                              problem=problem)[0])
        assert schedule >= 10 * errors[h] and settled <= 2e-9, (factor, h, schedule, errors[h], settled)
    assert errors[0.001] < errors[0.01]
