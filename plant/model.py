"""The plant model assembled from the table: parameter checking, initial state, and all outputs at once.

This is the reference of what the plant FMU computes: ``params = check_parameters(values)``,
``body = body_from(params)``, ``q = initial_state(params)``; then per communication step
``q = step(q, u, t, h, body, params["P0"], announced_changes(inputs, t, h))`` and
``outputs(t, q, u, body, params)``.
"""
from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from controller.body import Body, ParameterError

from ._outputs import output_values, output_values_scalar
from .dynamics import flow_scalar
from .variables import ANNOUNCED_CHANGES, PLANT_VARIABLES, names

__all__ = ["default_parameters", "check_parameters", "body_from", "initial_state", "outputs", "announced_changes", "step"]

_PARAMETERS = {v.name: v for v in PLANT_VARIABLES if v.causality == "parameter"}
_POSITIVE = ("M", "L", "J_L", "m", "l", "J_l")  # strictly > 0 (the table's min = 0 is inclusive)
_SCALARS = (float, int, np.float64)
ANGLE_SLACK = 1e-12  #: rad; a psi0 of +-pi computed as e.g. 3*pi/3 may be one rounding off
FOLD_SLACK = 1e-12  #: rad; a psi of +-pi reached by rounding is still the folded posture (no warning)


def default_parameters() -> dict[str, float]:
    """Every parameter's start value (the paper's diver, III-B), by name."""
    return {name: v.start for name, v in _PARAMETERS.items()}


def check_parameters(values: Mapping[str, float] | None = None, **overrides: float) -> dict[str, float]:
    """All parameters: the defaults updated by ``values`` and ``overrides``, checked.

    Raises :class:`controller.body.ParameterError` (a ``ValueError``; one line naming the field, the
    value and what is allowed) for unknown names, non-numbers, non-finite values, values outside the
    table's min/max, non-positive masses/lengths/inertias and ``P0 = 0``.
    """
    given = dict(values or {})
    given.update(overrides)
    params = default_parameters()
    for name, value in given.items():
        if name not in _PARAMETERS:
            raise ParameterError(name, value, f"not a plant parameter; allowed {', '.join(_PARAMETERS)}")
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ParameterError(name, value, "must be a number")
        value = float(value)
        if not math.isfinite(value):
            raise ParameterError(name, value, "must be finite")
        params[name] = value
    for name, value in params.items():
        var = _PARAMETERS[name]
        slack = ANGLE_SLACK if var.unit == "rad" else 0.0
        if name in _POSITIVE and value <= 0.0:
            raise ParameterError(name, value, f"must be > 0 ({var.unit})")
        if var.min is not None and value < var.min - slack:
            raise ParameterError(name, value, f"must be >= {var.min:.17g} ({var.unit})")
        if var.max is not None and value > var.max + slack:
            raise ParameterError(name, value, f"must be <= {var.max:.17g} ({var.unit})")
    if params["P0"] == 0.0:
        raise ParameterError("P0", params["P0"], "must be != 0 (with zero angular momentum (1) is integrable)")
    return params


def body_from(params: Mapping[str, float]) -> Body:
    """The :class:`controller.body.Body` of the parameters ``M, L, J_L, m, l, J_l``."""
    return Body(params["M"], params["L"], params["J_L"], params["m"], params["l"], params["J_l"])


def initial_state(params: Mapping[str, float]) -> np.ndarray:
    """``q(0) = [psi0, theta0]`` (rad)."""
    return np.array([float(params["psi0"]), float(params["theta0"])])


def _value(x):
    x = np.asarray(x, dtype=float)
    return float(x) if x.ndim == 0 else x


def outputs(t, q, u, body: Body, params: Mapping[str, float]) -> dict[str, float]:
    """Every output of the table at time ``t`` (s since take-off), state ``q = (psi, theta)``, joint rate ``u``.

    Keys are exactly the table's output names, in table order. Values are floats for scalar
    arguments and arrays when ``t``, ``q`` or ``u`` are arrays. The rates are those of (3) with the
    given ``u``; ``angular_momentum`` is (1) evaluated with them, ``inertia`` is (8), ``x1, x2`` are (6).
    All-scalar arguments take a plain-``math`` path (same formulas, a few microseconds).
    """
    psi, theta = q[0], q[1]
    if type(t) in _SCALARS and type(psi) in _SCALARS and type(theta) in _SCALARS and type(u) in _SCALARS:
        values = output_values_scalar(float(t), float(psi), float(theta), float(u), body, params)
        return {name: values[name] for name in _OUTPUT_NAMES}
    values = output_values(t, q, u, body, params)
    return {name: _value(values[name]) for name in _OUTPUT_NAMES}


_OUTPUT_NAMES = names("output")


def announced_changes(inputs: Mapping[str, float], t: float, h: float) -> list[tuple[float, float]]:
    """The announced changes ``(t_k, u_k)`` inside the open step ``(t, t + h)``, in order.

    ``inputs`` holds ``t_switch, u_after, t_switch_2, u_after_2, t_switch_3, u_after_3``. Times at or
    before ``t`` (already passed, the arrival held after it, an input left at its start value 0, NaN)
    and at or after ``t + h`` (a later step's) are not in this step. The times after ``t`` must not
    decrease along ``t_switch, t_switch_2, t_switch_3`` and the rates inside the step must be finite,
    else :class:`ParameterError` names the input.
    """
    pieces = []
    latest, latest_name = t, ""
    for name_t, name_u in ANNOUNCED_CHANGES:
        t_k, u_k = inputs[name_t], inputs[name_u]
        if not t_k > t:
            continue  # NaN too
        if t_k < latest:
            raise ParameterError(name_t, t_k, f"must be >= `{latest_name}` = {latest!r} s (the announced changes come in time order)")
        latest, latest_name = t_k, name_t
        if t_k < t + h:
            if not math.isfinite(u_k):
                raise ParameterError(name_u, u_k, "must be a finite joint rate (rad/s)")
            pieces.append((t_k, u_k))
    return pieces


def step(q, u: float, t: float, h: float, body: Body, P0: float, changes=()) -> tuple[float, float]:
    """The state after the communication step ``[t, t + h]``: the exact flow (3) piece by piece.

    ``u`` holds from ``t`` to the first change; each change ``(t_k, u_k)`` of ``changes`` (from
    :func:`announced_changes`, in order, inside ``(t, t + h)``) starts a piece flown with ``u_k``.
    With no changes this is one :func:`plant.dynamics.flow_scalar` over ``h``. Returns floats.
    """
    psi, theta = float(q[0]), float(q[1])
    if not changes:
        return flow_scalar(psi, theta, u, h, body, P0) if h > 0.0 else (psi, theta)
    t_piece, u_piece = t, u
    for t_k, u_k in changes:
        if t_k > t_piece:
            psi, theta = flow_scalar(psi, theta, u_piece, t_k - t_piece, body, P0)
        t_piece, u_piece = t_k, u_k
    return flow_scalar(psi, theta, u_piece, (t + h) - t_piece, body, P0)
