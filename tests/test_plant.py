"""Tests of plant/: the exact flow of (3) against independent integrators, (1), geometry, the variable table.

References used below and where their accuracy comes from:
* Gauss-Legendre quadrature of ``theta'(t)`` along ``psi(t) = psi + u t`` (an analytic integrand,
  split into pieces of at most 0.5 rad of joint travel, 30 nodes each, summed with ``math.fsum``):
  exact to rounding (~1e-15 relative), i.e. the tight reference for the closed form.
* ``scipy.integrate.solve_ivp`` with DOP853, rtol = atol = 1e-13: its global error grows with the
  number of steps (measured up to ~1e-11 for 50 rad of joint travel), so it gets a looser bound.
* Closed forms: ``u = 0`` gives ``theta + P0 h/(M1 + A1 cos psi)`` exactly; for tiny ``u`` the
  first-order Taylor expansion in ``u`` is exact to ``O(u^2)``.
* The paper's example (III-B): switching point and time to the 4 digits printed.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from controller.body import DIVER, Body, ParameterError
from plant import (
    BODY_DRAW_FACTOR,
    LEG_DRAW_FACTOR,
    PLANT_VARIABLES,
    UNIT_DEFINITIONS,
    Variable,
    angular_momentum,
    ballistic_cm,
    body_from,
    canonical,
    check_parameters,
    default_parameters,
    flow,
    initial_state,
    link_points,
    names,
    outputs,
    pose,
    rhs,
    theta_dot,
    total_inertia,
    variable,
    variables_markdown,
)

P0 = 170.0  # the paper's diver, III-B
BODY = DIVER
I = BODY.inertia


# --------------------------------------------------------------------------------------------
# references
# --------------------------------------------------------------------------------------------
_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(30)


def quad_theta(psi, theta, u, h, body=BODY, P0=P0):
    """theta(h) by Gauss-Legendre quadrature (30 nodes) of (3) along psi + u t, on pieces of <= 0.5 rad.

    The integrand is analytic with poles about 1 rad off the real axis, so 30 nodes on 0.5 rad are
    exact to rounding; pieces are summed with ``math.fsum``.
    """
    pieces = max(1, math.ceil(abs(u * h) / 0.5))
    edges = np.linspace(0.0, h, pieces + 1)
    parts = [theta]
    for a, b in zip(edges[:-1], edges[1:]):
        t = 0.5 * (a + b) + 0.5 * (b - a) * _NODES
        parts.extend(0.5 * (b - a) * _WEIGHTS * theta_dot(psi + u * t, u, body, P0))
    return math.fsum(parts)


def ivp_theta(psi, theta, u, h, body=BODY, P0=P0):
    sol = solve_ivp(rhs, (0.0, h), [psi, theta], args=(u, body, P0), method="DOP853", rtol=1e-13, atol=1e-13)
    assert sol.success, sol.message
    return sol.y[:, -1]


def flow_both(q, u, h):
    """flow by its scalar path (plain math) and its array path; they must agree to rounding."""
    scalar = flow((float(q[0]), float(q[1])), float(u), float(h), BODY, P0)
    array = flow((np.array([q[0]]), np.array([q[1]])), np.array([u]), np.array([h]), BODY, P0)[:, 0]
    # same formulas, different libm calls (math vs numpy) and operation order: a few ulps
    assert np.all(np.abs(scalar - array) <= 8e-16 * (1.0 + np.abs(scalar) + abs(u * h))), (scalar, array)
    return scalar


PSIS = (-math.pi, -2.5, -1.0, 0.0, 0.3, 1.7, math.pi)
RATES = (0.0, 1e-14, -1e-14, 1e-8, -3e-5, 0.5, -2.0, 5.0, -5.0, 20.0)
STEPS = (1e-9, 1e-3, 0.05, 0.3, 1.2, 2.5)


# --------------------------------------------------------------------------------------------
# the flow
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("psi", PSIS)
@pytest.mark.parametrize("u", RATES)
def test_flow_matches_quadrature(psi, u):
    theta = 0.4
    worst = 0.0
    for h in STEPS:
        psi_h, theta_h = flow_both((psi, theta), u, h)
        assert psi_h == psi + u * h
        err = abs(theta_h - quad_theta(psi, theta, u, h))
        worst = max(worst, err)
    # the closed form is exact; 1e-12 rad per step is the contract (|theta| stays below ~60 here)
    assert worst < 1e-12, worst


@pytest.mark.parametrize(
    "psi,u,h",
    [(0.0, 5.0, 0.5939), (-3.0, 5.0, 1.1878), (3.1, -5.0, 1.0), (1.0, 0.5, 3.0), (-0.5, -10.0, 0.7),
     (2.0, 1e-14, 2.0), (0.2, 0.0, 1.5), (-math.pi, 3.0, 2.0)],
)
def test_flow_matches_solve_ivp(psi, u, h):
    theta = -1.3
    ref = ivp_theta(psi, theta, u, h)
    got = flow_both((psi, theta), u, h)
    # DOP853 at rtol = atol = 1e-13 over <= 10 rad of joint travel: measured global error < 3e-12
    assert abs(got[0] - ref[0]) < 1e-12
    assert abs(got[1] - ref[1]) < 1e-11


@pytest.mark.parametrize("psi", PSIS)
@pytest.mark.parametrize("h", (1e-6, 0.1, 1.0, 7.0, 1e3))
def test_flow_with_zero_rate_is_closed_form(psi, h):
    got = flow_both((psi, 2.0), 0.0, h)
    expected = 2.0 + P0 * h / (I.M1 + I.A1 * math.cos(psi))
    assert got[0] == psi
    assert abs(got[1] - expected) <= 4e-16 * abs(expected)  # a few roundings


@pytest.mark.parametrize("psi", PSIS)
@pytest.mark.parametrize("u", (1e-14, -1e-14, 1e-10, 5e-324, -1e-300))
@pytest.mark.parametrize("h", (1e-3, 0.7, 10.0))
def test_flow_with_tiny_rate_matches_taylor_series(psi, u, h):
    # theta(h) = theta + P0 h/I + u [P0 A1 sin(psi) h^2/(2 I^2) - (M2 + A2 cos psi) h/I] + O(u^2 h^3)
    inertia = I.M1 + I.A1 * math.cos(psi)
    first = P0 * I.A1 * math.sin(psi) * h * h / (2 * inertia**2) - (I.M2 + I.A2 * math.cos(psi)) * h / inertia
    expected = 0.5 + P0 * h / inertia + u * first
    got = flow_both((psi, 0.5), u, h)
    assert np.all(np.isfinite(got))
    assert abs(got[1] - expected) <= 1e-15 * abs(expected)  # O(u^2) ~ 1e-26 here: rounding only


@pytest.mark.parametrize(
    "u,h",
    [(5.0, 10.0), (-5.0, 10.0), (300.0, 1.0), (-1000.0, 1.0), (2 * math.pi, 1.0), (math.pi, 1.0),
     (3 * math.pi, 1.0), (-math.pi, 1.0), (math.pi, 3.0), (1e-3, 2e4)],
)
@pytest.mark.parametrize("psi", (-math.pi, -0.7, 0.0, 2.9))
def test_flow_over_whole_turns(psi, u, h):
    # |u h| >= pi: split into whole turns plus a remainder; compared with quadrature and with
    # the same motion composed of small flows (|u h| < 0.5 each)
    theta = 0.1
    got = flow_both((psi, theta), u, h)
    ref = quad_theta(psi, theta, u, h)
    # error relative to the size of the largest term (the joint-travel part), rounding only
    scale = 1.0 + abs(ref) + abs(u * h)
    assert abs(got[1] - ref) < 1e-14 * scale, (got[1] - ref, scale)
    n = max(1, math.ceil(abs(u * h) / 0.4))
    q = np.array([psi, theta])
    for _ in range(n):
        q = flow(q, u, h / n, BODY, P0)
    assert abs(q[1] - got[1]) < 1e-14 * scale * math.sqrt(n)


@settings(max_examples=300, deadline=None)
@given(
    psi=st.floats(-4.0, 4.0),
    theta=st.floats(-10.0, 10.0),
    u=st.one_of(st.floats(-100.0, 100.0), st.floats(-1e-12, 1e-12)),
    h=st.floats(0.0, 3.0),
)
def test_scalar_and_array_paths_agree(psi, theta, u, h):
    flow_both((psi, theta), u, h)


def test_flow_broadcasts_like_scalar_calls():
    psi = np.linspace(-math.pi, math.pi, 7)
    u = np.array([0.0, 1e-14, -5.0, 5.0, 40.0, -0.3, 2.0])
    h = 0.37
    got = flow(np.stack([psi, np.full(7, 1.0)]), u, h, BODY, P0)
    assert got.shape == (2, 7)
    for k in range(7):
        # the scalar path uses math instead of numpy: equal to a few ulps
        np.testing.assert_allclose(got[:, k], flow((psi[k], 1.0), u[k], h, BODY, P0), rtol=1e-15, atol=1e-15)
    grid = flow((0.3, 0.0), 5.0, np.linspace(0, 1, 5)[:, None] * np.ones(3), BODY, P0)
    assert grid.shape == (2, 5, 3)


def test_flow_at_zero_time_is_identity_and_backward_flow_inverts():
    q = np.array([0.8, -2.0])
    np.testing.assert_array_equal(flow(q, 5.0, 0.0, BODY, P0), q)
    back = flow(flow(q, -4.0, 0.9, BODY, P0), -4.0, -0.9, BODY, P0)
    assert np.max(np.abs(back - q)) < 1e-14


@settings(max_examples=300, deadline=None)
@given(
    psi=st.floats(-math.pi, math.pi),
    theta=st.floats(-10.0, 10.0),
    u=st.one_of(st.floats(-20.0, 20.0), st.sampled_from([0.0, 1e-14, -1e-14, 1e-300])),
    h1=st.floats(0.0, 2.0),
    h2=st.floats(0.0, 2.0),
)
def test_flow_composes(psi, theta, u, h1, h2):
    # flow(flow(q, u, h1), u, h2) == flow(q, u, h1 + h2): the semigroup property of an exact flow
    two = flow(flow((psi, theta), u, h1, BODY, P0), u, h2, BODY, P0)
    one = flow((psi, theta), u, h1 + h2, BODY, P0)
    assert abs(two[0] - one[0]) < 1e-12
    assert abs(two[1] - one[1]) < 1e-12
    q_array = (np.array([psi]), np.array([theta]))
    two_array = flow(flow(q_array, np.array([u]), h1, BODY, P0), u, np.array([h2]), BODY, P0)
    assert np.max(np.abs(two_array[:, 0] - one)) < 1e-12


@pytest.mark.parametrize("psi", PSIS)
@pytest.mark.parametrize("u", (0.0, 1e-14, -3.0, 5.0, 25.0))
def test_time_derivative_of_flow_is_rhs(psi, u):
    # fourth-order central difference in h around h0, step d of at most ~5e-3 rad joint travel:
    # truncation ~ d^4 |theta^(5)| / 30 ~ 1e-11 (1 + |u|), rounding ~ 1e-16 |theta| / d ~ 1e-10
    q = np.array([psi, 0.7])
    h0, d = 0.4, 1e-3 / max(1.0, abs(u) / 5.0)
    f = lambda h: flow(q, u, h, BODY, P0)  # noqa: E731
    derivative = (8 * (f(h0 + d) - f(h0 - d)) - (f(h0 + 2 * d) - f(h0 - 2 * d))) / (12 * d)
    expected = rhs(0.0, f(h0), u, BODY, P0)
    assert np.max(np.abs(derivative - expected)) < 1e-9 * (1 + abs(u))


@pytest.mark.parametrize("psi", np.linspace(-math.pi, math.pi, 13))
@pytest.mark.parametrize("u", (0.0, 1e-14, -5.0, 5.0, 100.0))
def test_angular_momentum_with_rates_of_rhs_is_P0(psi, u):
    q = (psi, 1.0)
    qdot = rhs(0.0, q, u, BODY, P0)
    assert qdot[0] == u
    assert abs(angular_momentum(q, qdot, BODY) - P0) < 1e-12 * (P0 + abs(u) * I.M1)  # rounding of (1)
    assert total_inertia(psi, BODY) == pytest.approx(I.M1 + I.A1 * math.cos(psi), rel=1e-15)


def test_rhs_accepts_callable_rate_and_vectorized_state():
    q = np.array([[0.0, 1.0, -2.0], [0.0, 0.0, 0.0]])
    out = rhs(0.5, q, lambda t: 2.0 * t, BODY, P0)
    assert out.shape == (2, 3)
    np.testing.assert_array_equal(out[0], [1.0, 1.0, 1.0])
    np.testing.assert_allclose(out[1], theta_dot(q[0], 1.0, BODY, P0), rtol=0, atol=0)


def test_canonical_x2_grows_as_eq_8():
    # (8): (M1 + A1 cos psi) x2' = P0, so x2(h) - x2(0) = P0 int dt/(M1 + A1 cos(psi + u t))
    q_r = (0.4, 3.0)
    for psi, u, h in [(0.0, 5.0, 0.5), (-2.0, -3.0, 0.3), (1.0, 0.0, 1.0), (3.0, -5.0, 1.2)]:
        x_start = canonical((psi, 0.2), q_r, BODY)
        x_end = canonical(flow((psi, 0.2), u, h, BODY, P0), q_r, BODY)
        ref = quad_theta(psi, 0.0, u, h, P0=P0) - quad_theta(psi, 0.0, u, h, P0=0.0)  # P0 part only
        assert x_end[0] - x_start[0] == pytest.approx(u * h, abs=1e-14)
        assert abs((x_end[1] - x_start[1]) - ref) < 1e-12


def test_paper_example_reaches_the_reference():
    # III-B: q0 = (0, pi/2), q_r = (0, 7 pi/2), u_m = 5; x(0) = (0, -3 pi); case B:
    # (35) with x1(0) = 0, psi_r = 0, g = P0 F: P0 F(x1(t2)) = u_m x2(0)/2
    u_m = 5.0
    q0, q_r = (0.0, math.pi / 2), (0.0, 7 * math.pi / 2)
    x0 = canonical(q0, q_r, BODY)
    assert x0[0] == 0.0 and x0[1] == pytest.approx(-3 * math.pi, abs=1e-14)
    x1_s = float(I.F_inv(u_m * x0[1] / (2 * P0)))
    t2 = -x1_s / u_m  # (37)
    assert x1_s == pytest.approx(-2.9694, abs=5e-5)  # paper's 4 digits
    assert t2 == pytest.approx(0.5939, abs=5e-5)
    q_switch = flow(q0, -u_m, t2, BODY, P0)
    assert canonical(q_switch, q_r, BODY)[1] == pytest.approx(-4.7124, abs=5e-5)  # (36)
    q_end = flow(q_switch, u_m, t2, BODY, P0)  # T = 2 t2 = 1.1878 s (34)
    assert abs(q_end[0] - q_r[0]) < 1e-14
    assert abs(q_end[1] - q_r[1]) < 1e-12  # exact arrival: flow and (35) are both closed forms


# --------------------------------------------------------------------------------------------
# geometry
# --------------------------------------------------------------------------------------------
FLIGHT = dict(x0=0.5, y0=10.0, vx0=1.5, vy0=1.8, gravity=9.81)


def test_ballistic_cm():
    t = np.linspace(0.0, 2.0, 9)
    cm = ballistic_cm(t, **FLIGHT)
    np.testing.assert_allclose(cm[0], 0.5 + 1.5 * t, rtol=0, atol=1e-15)
    np.testing.assert_allclose(cm[1], 10.0 + 1.8 * t - 0.5 * 9.81 * t**2, rtol=0, atol=1e-14)
    apex = ballistic_cm(1.8 / 9.81, **FLIGHT)
    assert apex[1] == pytest.approx(10.0 + 1.8**2 / (2 * 9.81), abs=1e-14)


@pytest.mark.parametrize("psi", np.linspace(-math.pi, math.pi, 9))
@pytest.mark.parametrize("theta", (-4.0, 0.0, math.pi / 2, 2.5, 11.0))
def test_link_points_cm_and_lengths(psi, theta):
    body = Body(30.0, 0.75, 5.0, 25.0, 0.8, 4.5)
    pts = pose(0.7, (psi, theta), body, **FLIGHT)
    cm = ballistic_cm(0.7, **FLIGHT)
    np.testing.assert_allclose((body.M * pts.body_cm + body.m * pts.leg_cm) / (body.M + body.m), cm, rtol=0, atol=1e-12)
    dist = lambda a, b: float(np.hypot(*(a - b)))  # noqa: E731
    assert dist(pts.body_cm, pts.joint) == pytest.approx(body.L, abs=1e-12)
    assert dist(pts.leg_cm, pts.joint) == pytest.approx(body.l, abs=1e-12)
    assert dist(pts.body_end, pts.joint) == pytest.approx(BODY_DRAW_FACTOR * body.L, abs=1e-12)
    assert dist(pts.leg_end, pts.joint) == pytest.approx(LEG_DRAW_FACTOR * body.l, abs=1e-12)
    # the body's absolute angle is theta (joint -> body CM), the leg axis (leg end -> joint) theta + psi
    np.testing.assert_allclose(pts.body_cm - pts.joint, body.L * np.array([np.cos(theta), np.sin(theta)]), atol=1e-12)
    leg_axis = np.array([np.cos(theta + psi), np.sin(theta + psi)])
    np.testing.assert_allclose(pts.joint - pts.leg_end, 2 * body.l * leg_axis, atol=1e-12)
    # the inertia about the common CM from the drawn points is (8): M1 + A1 cos psi
    J = body.J_L + body.J_l + body.M * np.sum((pts.body_cm - cm) ** 2) + body.m * np.sum((pts.leg_cm - cm) ** 2)
    assert J == pytest.approx(float(total_inertia(psi, body)), rel=1e-13)


def test_straight_and_folded_postures():
    theta = math.pi / 2  # body upright, as at the paper's take-off
    straight = link_points((0.0, 0.0), 0.0, theta, BODY)
    # psi = 0: leg continues the body below the joint, all on the vertical through the CM
    assert abs(straight.body_end[0]) < 1e-15 and abs(straight.leg_end[0]) < 1e-15
    assert straight.body_end[1] > straight.joint[1] > straight.leg_end[1]
    for psi in (math.pi, -math.pi):
        folded = link_points((0.0, 0.0), psi, theta, BODY)
        body_dir = (folded.body_end - folded.joint) / (2 * BODY.L)
        leg_dir = (folded.leg_end - folded.joint) / (2 * BODY.l)
        assert float(body_dir @ leg_dir) == pytest.approx(1.0, abs=1e-15)  # leg lies on the body
        assert folded.leg_end[1] > folded.joint[1]
    # folded has the smallest inertia, straight the largest (8)
    assert float(total_inertia(math.pi, BODY)) == pytest.approx(I.M1 - I.A1, rel=1e-15)
    assert float(total_inertia(0.0, BODY)) == pytest.approx(I.M1 + I.A1, rel=1e-15)


@pytest.mark.parametrize("psi,u", [(0.0, 5.0), (2.0, -3.0), (-2.8, 0.0), (1.0, 40.0)])
def test_angular_momentum_of_the_drawn_links_is_P0(psi, u):
    # the picture is consistent with (1): sum of spins plus orbital momenta about the CM, with
    # velocities from central differences of the points along the exact flow (error ~ d^2 ~ 1e-8)
    d = 1e-5
    q_of = lambda h: flow((psi, 0.3), u, h, BODY, P0)  # noqa: E731
    pts = [link_points((0.0, 0.0), *q_of(h), BODY) for h in (-d, 0.0, d)]
    v_body = (pts[2].body_cm - pts[0].body_cm) / (2 * d)
    v_leg = (pts[2].leg_cm - pts[0].leg_cm) / (2 * d)
    cross = lambda r, v: float(r[0] * v[1] - r[1] * v[0])  # noqa: E731
    qdot = rhs(0.0, q_of(0.0), u, BODY, P0)
    momentum = (
        BODY.J_L * qdot[1]
        + BODY.J_l * (qdot[1] + qdot[0])
        + BODY.M * cross(pts[1].body_cm, v_body)
        + BODY.m * cross(pts[1].leg_cm, v_leg)
    )
    assert momentum == pytest.approx(P0, rel=1e-7)


def test_link_points_broadcast_over_time():
    t = np.linspace(0, 1, 4)
    q = flow((0.0, math.pi / 2), 5.0, t, BODY, P0)
    pts = pose(t, q, BODY, **FLIGHT)
    assert pts.leg_end.shape == (2, 4)
    single = pose(t[2], q[:, 2], BODY, **FLIGHT)
    np.testing.assert_allclose(pts.leg_end[:, 2], single.leg_end, rtol=0, atol=1e-15)
    fixed_cm = link_points((1.0, 2.0), q[0], q[1], BODY)  # one CM, many postures
    assert fixed_cm.joint.shape == (2, 4)


# --------------------------------------------------------------------------------------------
# the variable table and the model
# --------------------------------------------------------------------------------------------
REQUIRED = {
    "parameter": {"M", "L", "J_L", "m", "l", "J_l", "P0", "psi0", "theta0", "x0", "y0", "vx0", "vy0", "gravity",
                  "psi_r", "theta_r"},
    "input": {"u"},
    "output": {"psi", "theta", "psi_dot", "theta_dot", "angular_momentum", "inertia", "x1", "x2", "cm_x", "cm_y",
               "joint_x", "joint_y", "body_end_x", "body_end_y", "leg_end_x", "leg_end_y"},
}


def test_table_names_are_the_interface():
    all_names = [v.name for v in PLANT_VARIABLES]
    assert len(all_names) == len(set(all_names))
    for causality, required in REQUIRED.items():
        assert set(names(causality)) == required, causality
    assert set(all_names) == set().union(*REQUIRED.values())


def test_table_entries_are_complete():
    for v in PLANT_VARIABLES:
        assert v.unit in UNIT_DEFINITIONS, v.name
        assert len(v.description) > 10, v.name
        assert v.type == "Real"
        assert isinstance(v.start, float) and math.isfinite(v.start), v.name
        if v.min is not None:
            assert v.start >= v.min, v.name
        if v.max is not None:
            assert v.start <= v.max, v.name
        expected_variability = "fixed" if v.causality == "parameter" else "continuous"
        assert v.variability == expected_variability, v.name
    units = {v.name: v.unit for v in PLANT_VARIABLES}
    assert units["P0"] == units["angular_momentum"] == "kg.m2/s"
    assert units["J_L"] == units["inertia"] == "kg.m2"
    assert units["u"] == units["psi_dot"] == "rad/s"
    assert units["gravity"] == "m/s2"
    assert variable("psi0").min == -math.pi and variable("psi0").max == math.pi
    for name in ("M", "L", "J_L", "m", "l", "J_l"):
        assert variable(name).min == 0.0
    with pytest.raises(KeyError, match="`name` = 'nope'"):
        variable("nope")


def test_defaults_are_the_paper_diver():
    p = default_parameters()
    assert body_from(p) == DIVER
    assert (p["P0"], p["psi0"], p["theta0"], p["vx0"], p["vy0"], p["gravity"]) == (170.0, 0.0, math.pi / 2, 1.5, 1.8, 9.81)
    assert (p["psi_r"], p["theta_r"]) == (0.0, 7 * math.pi / 2)


def test_output_starts_are_the_outputs_at_take_off():
    p = check_parameters()
    out = outputs(0.0, initial_state(p), 0.0, body_from(p), p)
    assert tuple(out) == names("output")
    for name, value in out.items():
        assert variable(name).start == value, name
    assert out["x2"] == pytest.approx(-3 * math.pi, abs=1e-14)  # paper: x(0) = (0, -3 pi)
    assert out["angular_momentum"] == pytest.approx(170.0, rel=1e-15)


def test_outputs_along_a_step():
    p = check_parameters(psi_r=0.5, x0=1.0, y0=10.0)
    body = body_from(p)
    q = flow(initial_state(p), -5.0, 0.3, body, p["P0"])
    out = outputs(0.3, q, -5.0, body, p)
    assert out["psi"] == pytest.approx(-1.5, abs=1e-15) and out["psi_dot"] == -5.0
    assert out["x1"] == pytest.approx(-2.0, abs=1e-15)
    assert out["angular_momentum"] == pytest.approx(p["P0"], rel=1e-13)
    assert out["inertia"] == pytest.approx(I.M1 + I.A1 * math.cos(-1.5), rel=1e-15)
    assert out["cm_x"] == pytest.approx(1.0 + 1.5 * 0.3, abs=1e-15)
    assert out["cm_y"] == pytest.approx(10.0 + 1.8 * 0.3 - 0.5 * 9.81 * 0.09, abs=1e-14)
    pts = link_points((out["cm_x"], out["cm_y"]), q[0], q[1], body)
    assert (out["leg_end_x"], out["leg_end_y"]) == (pts.leg_end[0], pts.leg_end[1])
    assert all(isinstance(v, float) for v in out.values())


@settings(max_examples=200, deadline=None)
@given(
    t=st.floats(0.0, 3.0),
    psi=st.floats(-math.pi, math.pi),
    theta=st.floats(-20.0, 20.0),
    u=st.floats(-10.0, 10.0),
    psi_r=st.floats(-math.pi, math.pi),
)
def test_outputs_scalar_and_array_paths_agree(t, psi, theta, u, psi_r):
    p = check_parameters(psi_r=psi_r, y0=5.0)
    body = body_from(p)
    scalar = outputs(t, (psi, theta), u, body, p)
    array = outputs(np.array([t]), (np.array([psi]), np.array([theta])), np.array([u]), body, p)
    assert tuple(scalar) == tuple(array) == names("output")
    for name in scalar:
        assert isinstance(scalar[name], float)
        # math vs numpy libm and operation order: a few ulps of the largest term (|x2| <~ 40)
        assert abs(scalar[name] - array[name][0]) <= 1e-14, name


@pytest.mark.parametrize(
    "bad,field",
    [({"M": 0.0}, "M"), ({"l": -0.1}, "l"), ({"P0": 0.0}, "P0"), ({"psi0": 3.2}, "psi0"),
     ({"psi_r": -4.0}, "psi_r"), ({"gravity": -9.81}, "gravity"), ({"theta0": float("nan")}, "theta0"),
     ({"vx0": float("inf")}, "vx0"), ({"mass": 3.0}, "mass"), ({"L": "0.75"}, "L"), ({"J_l": True}, "J_l")],
)
def test_check_parameters_rejects_with_one_line(bad, field):
    with pytest.raises(ParameterError) as info:
        check_parameters(bad)
    assert info.value.field == field
    message = str(info.value)
    assert message.startswith(f"`{field}` = ") and "\n" not in message


def test_check_parameters_accepts_overrides_and_folded_start():
    p = check_parameters({"M": 40.0}, psi0=math.pi, P0=-20.0)
    assert p["M"] == 40.0 and p["psi0"] == math.pi and p["P0"] == -20.0
    assert check_parameters(psi0=-3 * (math.pi / 3))["psi0"] == pytest.approx(-math.pi)


def test_variable_rejects_bad_declarations():
    with pytest.raises(ValueError, match="causality"):
        Variable("a", "state", "fixed", "Real", "m", "a length", 1.0)
    with pytest.raises(ValueError, match="unit"):
        Variable("a", "parameter", "fixed", "Real", "meter", "a length", 1.0)
    with pytest.raises(ValueError, match="min"):
        Variable("a", "parameter", "fixed", "Real", "m", "a length", 1.0, min=2.0, max=1.0)


def test_variables_markdown_has_one_row_per_variable():
    text = variables_markdown()
    lines = text.strip().splitlines()
    assert lines[0].startswith("| name | causality |")
    assert len(lines) == 2 + len(PLANT_VARIABLES)
    for v, line in zip(PLANT_VARIABLES, lines[2:]):
        assert line.startswith(f"| `{v.name}` | {v.causality} | {v.variability} | Real | {v.unit} |")


def test_fmus_page_shows_the_generated_variable_table():
    """docs/fmus.md's plant table is plant.variables_markdown(), the table the plant FMU is built from."""
    from pathlib import Path

    from plant import variables_markdown

    page = (Path(__file__).resolve().parents[1] / "docs" / "fmus.md").read_text()
    assert variables_markdown() in page, "regenerate: python -c 'from plant import variables_markdown; print(variables_markdown())'"
