"""The plant model assembled from the table: parameter checking, initial state, and all outputs at once.

This is what an FMU wrapper calls: ``params = check_parameters(values)``, ``body = body_from(params)``,
``q = initial_state(params)``; then per step ``q = flow(q, u, h, body, params["P0"])`` and
``outputs(t, q, u, body, params)``.
"""
from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from controller.body import Body, ParameterError

from ._outputs import output_values, output_values_scalar
from .variables import PLANT_VARIABLES, names

__all__ = ["default_parameters", "check_parameters", "body_from", "initial_state", "outputs"]

_PARAMETERS = {v.name: v for v in PLANT_VARIABLES if v.causality == "parameter"}
_POSITIVE = ("M", "L", "J_L", "m", "l", "J_l")  # strictly > 0 (the table's min = 0 is inclusive)
_SCALARS = (float, int, np.float64)
_ANGLE_SLACK = 1e-12  # psi0 = +-pi computed as e.g. 3*pi/3 may be one rounding off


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
        slack = _ANGLE_SLACK if var.unit == "rad" else 0.0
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
