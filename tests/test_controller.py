"""The closed-form law against the paper's printed numbers, exact integrals and simulations of (3).

Reference values and where they come from:
- the paper's example (III-B): x1(t2) = -2.9694, x2(t2) = -4.7124, t2 = 0.5939 s, T = 1.1878 s,
  printed to 4 decimals, so compared to 5e-5;
- F, w, g: scipy.integrate.quad of their defining integrals (7), (23), to 1e-12;
- terminal posture: scipy's solve_ivp (DOP853, rtol = atol = 1e-12) of the original system (3) in
  (psi, theta) under the computed arcs, |q(T) - q_target| <= 1e-8 (the issue's bound).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad, solve_ivp

from controller import CASES, DIVER, Body, FeedbackLaw, ParameterError, Phase, solve, solve_batch
from controller.canonical import Canonical

PI = math.pi
P0, UM = 170.0, 5.0
DIVER_Q0, DIVER_QR = (0.0, PI / 2), (0.0, 7 * PI / 2)

# One case per family: (name, P0, u_max, q0, q_r, expected case, expected k_shift)
FAMILIES = [
    ("paper example (A/B boundary)", P0, UM, DIVER_Q0, DIVER_QR, "B", 0),
    ("case A", P0, UM, (1.0, 0.3), (0.0, 2.5), "A", 0),
    ("case B", P0, UM, (-1.2, 0.0), (0.0, 2.0), "B", 0),
    ("A-singular", P0, UM, (1.0, PI / 2), (0.0, 7 * PI / 2 + 2 * PI), "A-singular", 0),
    ("B-singular", P0, UM, (-1.0, 0.0), (0.0, 4 * PI), "B-singular", 0),
    ("psi_r != 0, right of boundary", P0, UM, (0.2, 0.0), (0.6, 3.0), "A", 0),
    ("psi_r != 0, left of boundary", P0, UM, (-1.5, 0.0), (0.6, 3.0), "B", 0),
    ("P0 < 0, case A", -P0, UM, (1.0, 0.0), (0.0, -2.5), "A", 0),
    ("P0 < 0, B-singular", -P0, UM, (-0.5, 0.0), (0.3, -12.0), "B-singular", 0),
    ("shifted target", P0, UM, (0.0, 0.0), (0.5, 0.0), "A", 1),
    ("shifted target, P0 < 0", -P0, UM, (0.0, 0.0), (-0.5, 0.0), "B", -1),
    ("target at the fold", P0, UM, (0.0, 0.0), (PI, 6.0), "A-singular", 0),
]


def simulate_arcs(sol, body=DIVER, P0_=None):
    """Integrate (3) arc by arc with solve_ivp (independent of the closed form)."""
    P = sol.canonical.P0 if P0_ is None else P0_
    inertia = body.inertia
    q = np.array(sol.q0, dtype=float)
    for arc in sol.arcs:
        def rhs(t, y, u=arc.u):
            return [u, (P - inertia.coupling(y[0]) * u) / inertia.total(y[0])]
        r = solve_ivp(rhs, (arc.t_start, arc.t_end), q, method="DOP853", rtol=1e-12, atol=1e-12)
        q = r.y[:, -1]
    return q


def test_paper_example_to_printed_digits():
    sol = solve(DIVER, P0, UM, DIVER_Q0, DIVER_QR)
    assert sol.case == "B" and sol.k_shift == 0
    assert sol.x0 == pytest.approx((0.0, -3 * PI), abs=1e-12)  # paper: x(0) = (0, -3 pi)
    (t2,) = sol.switch_times
    (x_sw,) = sol.switch_x
    assert t2 == pytest.approx(0.5939, abs=5e-5)
    assert x_sw[0] == pytest.approx(-2.9694, abs=5e-5)
    assert x_sw[1] == pytest.approx(-4.7124, abs=5e-5)
    assert sol.T == pytest.approx(1.1878, abs=5e-5)
    # (36) with x1(0) = 0: x2(t2) = x2(0)/2 exactly
    assert x_sw[1] == pytest.approx(-1.5 * PI, abs=1e-12)
    assert [a.u for a in sol.arcs] == [-UM, UM]


@pytest.mark.parametrize("phi", [-9.0, -2 * PI, -PI, -2.0, -0.3, 0.0, 0.7, PI, 4.0, 12.5])
def test_F_and_w_are_their_integrals(phi):
    I = DIVER.inertia
    F_ref = quad(lambda p: 1.0 / (I.M1 + I.A1 * math.cos(p)), 0.0, phi, limit=400, epsabs=1e-14)[0]
    w_ref = quad(lambda p: (I.M2 + I.A2 * math.cos(p)) / (I.M1 + I.A1 * math.cos(p)), 0.0, phi, limit=400, epsabs=1e-14)[0]
    assert I.F(phi) == pytest.approx(F_ref, abs=1e-12)
    assert float(I.F(np.array([phi]))[0]) == pytest.approx(F_ref, abs=1e-12)
    assert I.w(phi) == pytest.approx(w_ref, abs=1e-12)
    assert I.F_inv(I.F(phi)) == pytest.approx(phi, abs=1e-12)


def test_F_matches_the_papers_branch_continuation():
    """(9)-(10): k pi + atan(r tan((psi - 2 k pi)/2)) for (2k-1)pi <= psi < (2k+1)pi."""
    I = DIVER.inertia
    psi = np.linspace(-11.0, 11.0, 2001)
    k = np.floor((psi + PI) / (2 * PI))
    paper = (2 / I.root) * (k * PI + np.arctan(I.ratio * np.tan((psi - 2 * k * PI) / 2)))
    assert np.max(np.abs(I.F(psi) - paper)) < 1e-12
    assert np.all(np.diff(I.F(psi)) > 0)  # continuous and increasing through psi = +-pi, +-3pi


def test_g_is_the_definite_integral_of_p_for_nonzero_psi_r():
    c = Canonical(DIVER, P0, UM, 0.8, 0.0)
    for x1 in (-3.5, -1.0, 0.0, 0.4, 2.0):
        ref = quad(c.p, 0.0, x1, epsabs=1e-13)[0]
        assert c.g(x1) == pytest.approx(ref, abs=1e-11)
        assert c.g_inv(c.g(x1)) == pytest.approx(x1, abs=1e-12)
    assert c.g(0.0) == 0.0


@pytest.mark.parametrize("name,P0_,um,q0,qr,case,k", FAMILIES, ids=[f[0] for f in FAMILIES])
def test_each_family_reaches_the_target_on_the_original_system(name, P0_, um, q0, qr, case, k):
    sol = solve(DIVER, P0_, um, q0, qr)
    assert sol.case == case and sol.k_shift == k
    assert sol.q_target == pytest.approx((qr[0], qr[1] + 2 * PI * k), abs=0)
    q_end = simulate_arcs(sol)
    assert np.max(np.abs(q_end - np.array(sol.q_target))) <= 1e-8
    # the exact trajectory of Solution.state agrees with the numerical one at T
    assert np.max(np.abs(np.array(sol.state(sol.T), dtype=float) - np.array(sol.q_target))) <= 1e-12
    # switching structure: one switch, or two around a u = 0 arc at psi = +-pi (Theorem 1-2)
    n_sw = 2 if case.endswith("singular") else 1
    if case == "A-singular" and qr[0] == PI:
        n_sw = 1  # the singular arc ends at the target itself
    assert len(sol.switch_times) == n_sw
    for arc in sol.arcs:
        if arc.u == 0.0:
            psi_sing = sol.state(0.5 * (arc.t_start + arc.t_end))[0]
            assert abs(float(psi_sing)) == pytest.approx(PI, abs=1e-12)


def test_singular_arc_lies_at_the_fold_not_at_x1_pi_when_psi_r_nonzero():
    psi_r = 0.7
    sol = solve(DIVER, P0, UM, (0.5, 0.0), (psi_r, 25.0))
    assert sol.case == "A-singular"
    x1_sing, _ = sol.switch_x[0]
    assert x1_sing == pytest.approx(PI - psi_r, abs=1e-12)
    assert sol.switch_states[0][0] == pytest.approx(PI, abs=1e-12)


def test_theorem_1_3_boundary_is_x1_equal_minus_two_psi_r():
    """T_A = T_B at x1(0) = -2 psi_r; A wins to the right (proof of item 3 and [12])."""
    psi_r = 0.4
    c = Canonical(DIVER, P0, UM, psi_r, 10.0)
    from controller.law import _candidate

    for x2 in (-2.5, -4.0):
        for x1, winner in ((-2 * psi_r + 0.05, "A"), (-2 * psi_r - 0.05, "B")):
            gn0 = c.g(x1)
            TA, _ = _candidate(c, x1, x2, gn0, +1)
            TB, _ = _candidate(c, x1, x2, gn0, -1)
            assert (TA < TB) == (winner == "A")
        gn0 = c.g(-2 * psi_r)
        TA, _ = _candidate(c, -2 * psi_r, x2, gn0, +1)
        TB, _ = _candidate(c, -2 * psi_r, x2, gn0, -1)
        assert TA == pytest.approx(TB, rel=1e-13)


def test_condition_11_is_necessary_not_sufficient():
    """x2(0) < 0 yet above switching line I: unreachable as given, so the target is shifted."""
    c = Canonical(DIVER, P0, UM, 0.0, 0.0)
    x1 = 2.0
    x2 = 0.5 * c.line_I(x1)  # negative, but above line I
    assert x2 < 0
    q0 = c.q_from_x(x1, x2)
    sol = solve(DIVER, P0, UM, q0, (0.0, 0.0))
    assert sol.k_shift == 1
    # just under line I it is reachable without shift
    q0b = c.q_from_x(x1, c.line_I(x1) - 1e-6)
    assert solve(DIVER, P0, UM, q0b, (0.0, 0.0)).k_shift == 0


def test_modulo_target_picks_the_least_time():
    q0, qr = (0.3, 0.0), (0.0, 40.0)  # far ahead: 'nearest' keeps it, 'modulo' brings it closer
    near = solve(DIVER, P0, UM, q0, qr)
    mod = solve(DIVER, P0, UM, q0, qr, target="modulo")
    assert near.k_shift == 0 and mod.k_shift < 0
    assert mod.T < near.T
    for dk in (-1, 1):  # neighbours of the chosen k are worse (or unreachable)
        other = (qr[0], qr[1] + 2 * PI * (mod.k_shift + dk))
        alt = solve(DIVER, P0, UM, q0, other)
        assert alt.k_shift != 0 or alt.T > mod.T


def test_remark_1_moves_the_singular_line():
    a = 0.3
    sol = solve(DIVER, P0, UM, (0.5, 0.0), (0.0, 25.0), fold_margin=a)
    assert sol.case == "A-singular"
    assert sol.switch_states[0][0] == pytest.approx(PI - a, abs=1e-12)
    assert np.max(np.abs(simulate_arcs(sol) - np.array(sol.q_target))) <= 1e-8
    optimal = solve(DIVER, P0, UM, (0.5, 0.0), (0.0, 25.0))
    assert sol.T > optimal.T  # suboptimal, as Remark 1 says
    with pytest.raises(ParameterError, match="q0"):
        solve(DIVER, P0, UM, (3.0, 0.0), (0.0, 25.0), fold_margin=a)


@pytest.mark.parametrize(
    "kwargs,field",
    [
        (dict(P0=0.0), "P0"),
        (dict(P0=math.nan), "P0"),
        (dict(u_max=0.0), "u_max"),
        (dict(u_max=-1.0), "u_max"),
        (dict(u_max=math.inf), "u_max"),
        (dict(q0=(3.2, 0.0)), "q0[0]"),
        (dict(q_r=(-3.2, 0.0)), "q_r[0]"),
        (dict(q0=(0.0, math.nan)), "q0[1]"),
        (dict(q0=(0.0,)), "q0"),
    ],
)
def test_bad_input_names_the_field(kwargs, field):
    args = dict(P0=P0, u_max=UM, q0=DIVER_Q0, q_r=DIVER_QR) | kwargs
    with pytest.raises(ParameterError) as err:
        solve(DIVER, **args)
    assert err.value.field == field
    assert f"`{field}`" in str(err.value)


@pytest.mark.parametrize("name,value", [("M", -1.0), ("L", 0.0), ("J_l", math.inf)])
def test_bad_body_names_the_field(name, value):
    params = dict(M=30.0, L=0.75, J_L=5.0, m=25.0, l=0.8, J_l=4.5) | {name: value}
    with pytest.raises(ParameterError) as err:
        Body(**params)
    assert err.value.field == name


def test_batch_matches_scalar_on_every_family():
    for _, P0_, um, q0, qr, case, k in FAMILIES:
        b = solve_batch(DIVER, P0_, um, np.array([q0[0]]), np.array([q0[1]]), qr)
        s = solve(DIVER, P0_, um, q0, qr)
        assert CASES[b.case[0]] == s.case and b.k_shift[0] == s.k_shift
        assert b.T[0] == pytest.approx(s.T, rel=1e-12)
        sw = np.array(s.switch_times + (np.nan,) * (2 - len(s.switch_times)))
        np.testing.assert_allclose(b.t_switch[0], sw, rtol=1e-10, atol=1e-12)


bodies = st.builds(
    Body,
    M=st.floats(1, 100), L=st.floats(0.1, 2), J_L=st.floats(0.05, 20),
    m=st.floats(1, 100), l=st.floats(0.1, 2), J_l=st.floats(0.05, 20),
)
angles = st.floats(-PI, PI)
P0s = st.floats(20, 400) | st.floats(-400, -20)


@settings(max_examples=60, deadline=None)
@given(body=bodies, P0_=P0s, um=st.floats(1.0, 20.0), psi0=angles, theta0=st.floats(-10, 10), psi_r=angles, theta_r=st.floats(-10, 10))
def test_property_batch_equals_scalar(body, P0_, um, psi0, theta0, psi_r, theta_r):
    s = solve(body, P0_, um, (psi0, theta0), (psi_r, theta_r))
    b = solve_batch(body, P0_, um, np.array([psi0, psi0]), np.array([theta0, theta0]), (psi_r, theta_r))
    assert b.k_shift[0] == s.k_shift
    assert b.T[0] == pytest.approx(s.T, rel=1e-9, abs=1e-12)
    if not math.isclose(b.T[0], s.T, rel_tol=1e-12):  # a near-tie may pick the other, equal-T case
        return
    assert CASES[b.case[0]].split("-")[0] == s.case.split("-")[0] or abs(s.T - b.T[0]) < 1e-9


@settings(max_examples=40, deadline=None)
@given(body=bodies, P0_=P0s, um=st.floats(1.0, 20.0), psi0=angles, theta0=st.floats(-10, 10), psi_r=angles, theta_r=st.floats(-10, 10))
def test_property_feedback_reproduces_the_schedule(body, P0_, um, psi0, theta0, psi_r, theta_r):
    sol = solve(body, P0_, um, (psi0, theta0), (psi_r, theta_r))
    law = FeedbackLaw.for_solution(sol)
    phase, direction = Phase.FIRST_ARC, 0
    # sample strictly inside each arc, in time order, carrying the law's memory
    for arc in sol.arcs:
        for frac in (0.25, 0.5, 0.75):
            t = arc.t_start + frac * (arc.t_end - arc.t_start)
            q = tuple(float(v) for v in sol.state(t))
            dec = law.decide(q, phase, direction)
            if arc.t_end - arc.t_start < 1e-6:
                continue  # within the switching tolerance of its ends
            assert dec.u == arc.u
            assert dec.time_to_arrival == pytest.approx(sol.T - t, rel=1e-7, abs=1e-8)
            phase, direction = dec.phase, dec.direction
    q = tuple(float(v) for v in sol.state(sol.T))
    assert law.decide(q, Phase.SECOND_ARC, direction).phase is Phase.ARRIVED or not sol.arcs


@settings(max_examples=60, deadline=None)
@given(body=bodies, P0_=P0s, um=st.floats(1.0, 10.0), psi0=angles, theta0=st.floats(-10, 10), psi_r=angles, theta_r=st.floats(-10, 10))
def test_property_T_decreases_as_u_max_grows(body, P0_, um, psi0, theta0, psi_r, theta_r):
    slow = solve(body, P0_, um, (psi0, theta0), (psi_r, theta_r), target="modulo")
    fast = solve(body, P0_, 2 * um, (psi0, theta0), (psi_r, theta_r), target="modulo")
    # the faster joint can fly the slower joint's motion, so its optimum is no longer
    assert fast.T <= slow.T * (1 + 1e-12) + 1e-12


def test_switching_function_rises_through_zero_at_each_switch():
    for _, P0_, um, q0, qr, _, _ in FAMILIES:
        sol = solve(DIVER, P0_, um, q0, qr)
        law = FeedbackLaw.for_solution(sol)
        phase, direction = Phase.FIRST_ARC, 0
        for arc in sol.arcs:
            before = law.decide(tuple(float(v) for v in sol.state(arc.t_end - 1e-4)), arc.phase, direction or (1 if arc.u > 0 else -1))
            direction = before.direction
            at = law.decide(tuple(float(v) for v in sol.state(arc.t_end)), arc.phase, direction)
            assert before.switching_function < 0 <= at.switching_function + law.tol
            assert before.time_to_switch == pytest.approx(1e-4, rel=1e-6)


# ---------------------------------------------------------------------------------------------
# the announced changes of u (what the controller FMU outputs as t_next_switch/u_next, t_switch_2 ...)
# ---------------------------------------------------------------------------------------------
def test_schedule_announces_each_remaining_arc_end_then_pads():
    """The paper's diver (III-B, case B): -u_m until t2 = 0.5939 s, +u_m until T = 1.1878 s (printed
    to 4 decimals: 5e-5); the changes are the arc ends exactly as Solution.arcs hold them, in absolute time."""
    sol = solve(DIVER, P0, UM, DIVER_Q0, DIVER_QR)
    t0 = 2.0  # a motion started at 2 s
    (t1, u1), (t2, u2), (t3, u3) = sol.upcoming_changes(t0, t0)
    assert abs((t1 - t0) - 0.5939) < 5e-5 and u1 == UM
    assert abs((t2 - t0) - 1.1878) < 5e-5 and u2 == 0.0
    assert (t3, u3) == (t2, u2)  # no third change: the last one repeated, a no-op for the plant
    assert (t1, u1) == sol.next_switch(t0, t0) and t1 == t0 + sol.arcs[0].t_end and t2 == t0 + sol.T
    # on the second arc: the arrival, padded; at and after the arrival: the arrival only
    assert sol.upcoming_changes(t1, t0) == [(t2, 0.0)] * 3
    assert sol.upcoming_changes(t2, t0) == sol.upcoming_changes(t2 + 5.0, t0) == [(t0 + sol.T, 0.0)] * 3
    assert len(sol.upcoming_changes(t0, t0, n=1)) == 1


def test_first_arc_direction():
    """Case B starts with -u_m (d = -1), case A with +u_m (the paper's cases, section III)."""
    assert solve(DIVER, P0, UM, DIVER_Q0, DIVER_QR).direction == -1
    assert solve(DIVER, P0, UM, (1.0, 0.3), (0.0, 2.5)).direction == 1
    assert solve(DIVER, P0, UM, (0.3, 1.0), (0.3, 1.0)).direction == 0  # at the target: no arcs


@pytest.mark.parametrize("name, P0_, um, q0, qr, case, k", FAMILIES, ids=[f[0] for f in FAMILIES])
def test_feedback_announces_what_the_schedule_does(name, P0_, um, q0, qr, case, k):
    """From the initial state the feedback law's predicted changes (its next switch, then the plan's
    singular arc (38), second arc and arrival) are the closed-form schedule's, to 1e-9 s (two routes:
    Solution's arcs and the law's decision from the measured state). A u superseded at the same
    instant (the law announces a second arc of zero length when the target is at the fold) is not
    compared: the plant applies the later one."""
    sol = solve(DIVER, P0_, um, q0, qr)
    law = FeedbackLaw.for_solution(sol)
    t = 0.25
    decision = law.decide(q0, Phase.FIRST_ARC, 0)
    predicted = law.upcoming_changes(decision, t)
    scheduled = sol.upcoming_changes(t, t)
    assert len(predicted) == len(scheduled) == 3
    for i, ((tp, up), (ts, us)) in enumerate(zip(predicted, scheduled)):
        superseded = i + 1 < len(predicted) and predicted[i + 1][0] == tp
        assert abs(tp - ts) < 1e-9 and (superseded or abs(up - us) < 1e-12), (predicted, scheduled)


def test_padded_changes_cut_and_pad():
    from controller.law import N_CHANGES, padded_changes

    assert N_CHANGES == 3  # switch, switch, arrival: the most a time-optimal motion has left
    assert padded_changes([(1.0, 5.0)]) == [(1.0, 5.0)] * 3
    assert padded_changes([(1.0, 5.0), (2.0, 0.0), (3.0, 1.0), (4.0, 2.0)]) == [(1.0, 5.0), (2.0, 0.0), (3.0, 1.0)]


def test_coast_is_the_exact_flow_for_u_zero():
    """The posture after h of u = 0 equals plant.flow's exact flow of (3) (an independent closed
    form: F_increment_rate at delta = 0) to 1e-12 rad."""
    from controller.law import coast
    from plant import flow

    for q, h in (((0.0, PI / 2), 0.01), ((-2.5, 1.0), 0.3), ((PI, -4.0), 1e-6)):
        psi, theta = coast(DIVER, P0, q, h)
        expected = flow(q, 0.0, h, DIVER, P0)
        assert psi == q[0] and abs(theta - float(expected[1])) < 1e-12, (q, h)
