"""The constraint dynamics (3) of the two-link body and its exact flow for a constant joint rate.

The state is ``q = (psi, theta)``: ``psi`` the joint angle (leg relative to body, counterclockwise),
``theta`` the absolute angle of the body (Fig. 1). The input is the joint rate ``u = d psi/dt``.
Conservation of the angular momentum ``P0`` about the common CM, (1),

    P0 = (M1 + A1 cos psi) theta' + (M2 + A2 cos psi) psi'                                     (1)

solved for the rates gives the affine system (3)-(4):

    psi'   = u
    theta' = (P0 - (M2 + A2 cos psi) u) / (M1 + A1 cos psi)                                     (3)

With ``F(phi) = int_0^phi dp/(M1 + A1 cos p)`` and ``w`` of (7), ``theta' = P0 F'(psi) - u w'(psi)``,
so for ``u`` constant over ``[0, h]`` the flow is exact in closed form:

    psi(h)   = psi + u h
    theta(h) = theta + P0 int_0^h dt / (M1 + A1 cos(psi + u t)) - (w(psi + u h) - w(psi))

The time integral is ``Inertia.F_increment_rate(psi, u h, h)``, which is free of cancellation (and
tends to ``h/(M1 + A1 cos psi)`` as ``u h -> 0``), and the ``w`` difference is
``Inertia.w_increment``. Both are exact only for ``|u h| < 2 pi``, so the move is split as
``u h = 2 pi n + rest`` with ``|rest| <= pi``, using that one full turn of the joint adds exactly
``2 pi / sqrt(M1^2 - A1^2)`` to ``F`` and ``2 pi (A2/A1 + (M2 - M1 A2/A1)/sqrt(M1^2 - A1^2))`` to ``w``.

All functions broadcast over numpy arrays. They do not validate (see :mod:`plant.model` for that).
"""
from __future__ import annotations

import math

import numpy as np

from controller.body import Body

__all__ = [
    "total_inertia",
    "coupling",
    "theta_dot",
    "rhs",
    "angular_momentum",
    "flow",
    "flow_scalar",
    "canonical",
]

TWO_PI = 2.0 * math.pi
NEGLIGIBLE_MOVE = 1e-100  # rad; joint moves below this are exact as zero moves (see flow)


def total_inertia(psi, body: Body):
    """Moment of inertia of the whole robot about its CM, ``M1 + A1 cos psi`` (kg m^2), (1), (8).

    Largest at ``psi = 0`` (straight), smallest, ``M1 - A1 > 0``, at ``psi = +-pi`` (folded).
    """
    return body.inertia.total(psi)


def coupling(psi, body: Body):
    """``M2 + A2 cos psi`` (kg m^2): the coefficient of ``psi'`` in the angular momentum (1)."""
    return body.inertia.coupling(psi)


def theta_dot(psi, u, body: Body, P0: float):
    """The body's absolute angular rate ``theta' = (P0 - (M2 + A2 cos psi) u)/(M1 + A1 cos psi)`` (3), rad/s."""
    inertia = body.inertia
    return (P0 - inertia.coupling(psi) * u) / inertia.total(psi)


def rhs(t, q, u, body: Body, P0: float):
    """Right-hand side of (3) for ``scipy.integrate.solve_ivp``: ``rhs(t, q, u, body, P0) -> [psi', theta']``.

    ``q = (psi, theta)`` (shape ``(2,)`` or ``(2, k)`` for ``vectorized=True``); ``u`` is the joint
    rate in rad/s, a number or a callable ``u(t)``. Use as
    ``solve_ivp(rhs, (t0, t1), q0, args=(u, body, P0))``.
    """
    psi = np.asarray(q[0], dtype=float)
    rate = u(t) if callable(u) else u
    rate = np.broadcast_to(np.asarray(rate, dtype=float), psi.shape)
    return np.stack([rate, theta_dot(psi, rate, body, P0)])


def angular_momentum(q, qdot, body: Body):
    """Angular momentum about the common CM, (1): ``(M1 + A1 cos psi) theta' + (M2 + A2 cos psi) psi'`` (kg m^2/s).

    ``q = (psi, theta)`` and ``qdot = (psi', theta')``. Along solutions of (3) it equals ``P0``.
    """
    psi = np.asarray(q[0], dtype=float)
    psi_rate = np.asarray(qdot[0], dtype=float)
    theta_rate = np.asarray(qdot[1], dtype=float)
    inertia = body.inertia
    return inertia.total(psi) * theta_rate + inertia.coupling(psi) * psi_rate


def _w_period(body: Body) -> float:
    """``w(psi + 2 pi) - w(psi)`` for every ``psi`` (one full turn of the joint), from (7)."""
    inertia = body.inertia
    if inertia.A1 == 0.0:
        return TWO_PI * inertia.M2 / inertia.M1
    k = inertia.A2 / inertia.A1
    return TWO_PI * (k + (inertia.M2 - inertia.M1 * k) / inertia.root)


_SCALARS = (float, int, np.float64)


def flow(q, u, h, body: Body, P0: float):
    """Exact state of (3) after time ``h`` with the joint rate ``u`` held constant: ``[psi(h), theta(h)]``.

    ``q = (psi, theta)`` in rad (shape ``(2,)`` or ``(2, ...)``), ``u`` in rad/s, ``h`` in s (any real
    ``h``; negative flows backward); ``q``'s components, ``u`` and ``h`` broadcast together. Returns
    an array of shape ``(2, *broadcast_shape)``.

    Closed form (see the module docstring): ``psi + u h`` and
    ``theta + P0 * F_increment_rate(psi, u h, h) - w_increment(psi, u h)``, with joint moves of a
    full turn or more (``|u h| > pi``) split into whole turns, whose increments are known exactly,
    and a remainder ``|rest| <= pi``. Accurate to rounding for every ``u`` including ``u = 0`` and
    ``u = 1e-14`` (no division by ``u`` unless ``|u h| > pi``). Scalar arguments take the same
    formulas in plain ``math`` (:func:`flow_scalar`, about 10x faster).
    """
    if type(q[0]) in _SCALARS and type(q[1]) in _SCALARS and type(u) in _SCALARS and type(h) in _SCALARS:
        return np.array(flow_scalar(q[0], q[1], u, h, body, P0))
    inertia = body.inertia
    psi = np.asarray(q[0], dtype=float)
    theta = np.asarray(q[1], dtype=float)
    u = np.asarray(u, dtype=float)
    h = np.asarray(h, dtype=float)
    psi, theta, u, h = np.broadcast_arrays(psi, theta, u, h)

    delta = u * h
    turns = np.round(delta / TWO_PI)
    whole = turns != 0.0
    rest = np.where(whole, delta - turns * TWO_PI, delta)
    u_safe = np.where(whole, u, 1.0)  # |u h| > pi there, so u != 0
    h_rest = np.where(whole, rest / u_safe, h)  # time spent on the remainder (sign of rest/u)

    # int_0^h dt/(M1 + A1 cos(psi + u t)) = (F(psi + u h) - F(psi))/u
    # Inertia.F_increment_rate divides subnormal numbers for |delta| < ~1e-300 and loses relative
    # accuracy there; below NEGLIGIBLE_MOVE the joint move changes the integral by a relative
    # O(delta) < 1e-100, so it is taken as delta = 0 (giving h/(M1 + A1 cos psi) exactly).
    time_integral = inertia.F_increment_rate(psi, np.where(np.abs(rest) < NEGLIGIBLE_MOVE, 0.0, rest), h_rest)
    time_integral = time_integral + np.where(whole, turns * (TWO_PI / inertia.root) / u_safe, 0.0)
    w_change = inertia.w_increment(psi, rest) + turns * _w_period(body)

    theta_new = theta + P0 * time_integral - w_change
    psi_new = psi + delta
    return np.stack([psi_new, theta_new])


def flow_scalar(psi: float, theta: float, u: float, h: float, body: Body, P0: float) -> tuple[float, float]:
    """:func:`flow` for one state, in plain ``math``: ``(psi(h), theta(h))`` as floats (for FMU steps).

    The same formulas as ``Inertia.F_increment_rate`` and ``Inertia.w_increment`` written out: with
    ``a = psi/2``, ``b = a + rest/2``, ``r = sqrt((M1 - A1)/(M1 + A1))``, the increment of ``F`` is
    ``(2/sqrt(M1^2 - A1^2)) atan2(r sin(rest/2), cos a cos b + r^2 sin a sin b)`` (7), (9)-(10).
    """
    inertia = body.inertia
    psi, theta, u, h = float(psi), float(theta), float(u), float(h)
    delta = u * h
    turns = round(delta / TWO_PI)
    if turns:
        rest = delta - turns * TWO_PI
        h_rest = rest / u  # |u h| > pi, so u != 0
    else:
        rest, h_rest = delta, h
    r = inertia.ratio
    scale = 2.0 / inertia.root
    half_a = 0.5 * psi
    half_b = half_a + 0.5 * rest
    dot = math.cos(half_a) * math.cos(half_b) + r * r * math.sin(half_a) * math.sin(half_b)
    angle = math.atan2(r * math.sin(0.5 * rest), dot)  # (F(psi + rest) - F(psi)) / scale
    # time integral (F(psi + rest) - F(psi)) * h_rest/rest, cancellation-free for tiny rest
    if abs(rest) < NEGLIGIBLE_MOVE:
        time_integral = h_rest / (inertia.M1 + inertia.A1 * math.cos(psi))
    else:
        x = 0.5 * rest
        cross = r * math.sin(x)
        time_integral = scale * (angle / cross) * (r * 0.5 * h_rest * (math.sin(x) / x))
    if turns:
        time_integral += turns * (TWO_PI / inertia.root) / u
    if inertia.A1 == 0.0:
        w_change = (inertia.M2 / inertia.M1) * rest
    else:
        k = inertia.A2 / inertia.A1
        w_change = k * rest + (inertia.M2 - inertia.M1 * k) * scale * angle
    w_change += turns * _w_period(body)
    return psi + delta, theta + P0 * time_integral - w_change


def canonical(q, q_r, body: Body):
    """Canonical coordinates (6): ``x1 = psi - psi_r``, ``x2 = theta + w(psi) - (theta_r + w(psi_r))``, rad.

    In them (3) becomes (5): ``x1' = u``, ``x2' = P0/(M1 + A1 cos(x1 + psi_r))``; ``x2`` is the
    rotation angle of the whole robot about its CM (8). Returns an array ``[x1, x2]``.
    """
    inertia = body.inertia
    psi = np.asarray(q[0], dtype=float)
    theta = np.asarray(q[1], dtype=float)
    psi_r = np.asarray(q_r[0], dtype=float)
    theta_r = np.asarray(q_r[1], dtype=float)
    x1 = psi - psi_r
    x2 = theta + inertia.w(psi) - (theta_r + inertia.w(psi_r))
    x1, x2 = np.broadcast_arrays(x1, x2)
    return np.stack([x1, x2])
