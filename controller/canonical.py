"""Canonical coordinates (6), the drift p(x1) (12), g(x1) (23) and its inverse, for one target.

``Canonical`` holds everything that is fixed once the body, ``P0``, ``u_max`` and the target
``q_r`` are known. All functions accept floats (fast path through :mod:`math`, no numpy) or numpy arrays.

On the constant of g: (23) prints ``g(x1) = 2 P0/sqrt(M1^2 - A1^2) * atan(r tan((x1 + psi_r)/2))``,
which is *not* ``int_0^x1 p`` when ``psi_r != 0``: it is that integral plus ``P0 F(psi_r)``. The
switching formulas (28)-(36) carry ``g(0)`` so that any constant cancels; here we take the
definite integral (23, first line), so ``g(0) = 0`` and switching lines I and II are simply
``x2 = -g(x1)/u_max`` and ``x2 = +g(x1)/u_max``.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field

from .body import Body, Inertia, ParameterError

__all__ = ["Canonical", "check_problem"]

PI = math.pi
#: |P0| and u_max outside this range over- or underflow the closed form in double precision.
MOTION_RANGE = (1e-9, 1e9)


def _finite(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):  # numpy's scalars are registered
        raise ParameterError(name, value, "must be a number")
    v = float(value)
    if not math.isfinite(v):
        raise ParameterError(name, value, "must be finite")
    return v


#: |theta| beyond this (rad, ~160,000 turns) is no posture but an overflow waiting to happen (k_shift, T).
THETA_LIMIT = 1e6


def _pair(name: str, value: object) -> tuple[float, float]:
    try:
        psi, theta = value  # type: ignore[misc]
    except (TypeError, ValueError):
        raise ParameterError(name, value, "must be a pair [psi, theta] in rad") from None
    psi, theta = _finite(f"{name}[0]", psi), _finite(f"{name}[1]", theta)
    if abs(theta) > THETA_LIMIT:
        raise ParameterError(f"{name}[1]", theta, f"|theta| must be <= {THETA_LIMIT:g} rad")
    return psi, theta


def _joint_angle(name: str, value: float, fold_margin: float) -> float:
    limit = PI - fold_margin
    if not -limit <= value <= limit:
        where = "[-pi, pi]" if fold_margin == 0.0 else f"[-(pi - fold_margin), pi - fold_margin] = [{-limit:.6g}, {limit:.6g}]"
        raise ParameterError(name, value, f"must lie in {where} (the joint cannot pass the folded posture)")
    return value


def check_problem(P0, u_max, q0, q_r, fold_margin=0.0):
    """Validate the motion data; returns floats ``(P0, u_max, q0, q_r, fold_margin)`` or raises ParameterError."""
    P0 = _finite("P0", P0)
    if P0 == 0.0:
        raise ParameterError("P0", P0, "must be nonzero (with P0 = 0, (1) is integrable and the posture is not controllable)")
    if not MOTION_RANGE[0] <= abs(P0) <= MOTION_RANGE[1]:
        raise ParameterError("P0", P0, f"|P0| must lie in [{MOTION_RANGE[0]:g}, {MOTION_RANGE[1]:g}] kg.m2/s (double precision range of (12)-(38))")
    u_max = _finite("u_max", u_max)
    if u_max <= 0.0:
        raise ParameterError("u_max", u_max, "must be > 0 (rad/s)")
    if not MOTION_RANGE[0] <= u_max <= MOTION_RANGE[1]:
        raise ParameterError("u_max", u_max, f"must lie in [{MOTION_RANGE[0]:g}, {MOTION_RANGE[1]:g}] rad/s")
    fold_margin = _finite("fold_margin", fold_margin)
    if not 0.0 <= fold_margin < PI:
        raise ParameterError("fold_margin", fold_margin, "must lie in [0, pi) (Remark 1: singular line at psi = +-(pi - fold_margin))")
    q0 = _pair("q0", q0)
    q_r = _pair("q_r", q_r)
    _joint_angle("q0[0]", q0[0], fold_margin)
    _joint_angle("q_r[0]", q_r[0], fold_margin)
    return P0, u_max, q0, q_r, fold_margin


@dataclass(frozen=True)
class Canonical:
    """The canonical form (5)-(6) of (3) for the target ``q_target = (psi_r, theta_t)``.

    ``theta_t`` is the target body angle *including* any ``2 k pi`` shift. ``fold_margin`` is
    Remark 1's ``a``: the singular line sits at ``psi = +-(pi - a)``, i.e. ``x1 = +-(pi - a) - psi_r``.
    """

    body: Body
    P0: float
    u_max: float
    psi_r: float
    theta_t: float
    fold_margin: float = 0.0
    inertia: Inertia = field(init=False, repr=False, compare=False)
    sign: float = field(init=False, repr=False, compare=False)
    x1_max: float = field(init=False, repr=False, compare=False)
    x1_min: float = field(init=False, repr=False, compare=False)
    K: float = field(init=False, repr=False, compare=False)
    _F_r: float = field(init=False, repr=False, compare=False)
    _x2_offset: float = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        inertia = self.body.inertia
        set_ = object.__setattr__
        set_(self, "inertia", inertia)
        set_(self, "sign", 1.0 if self.P0 > 0 else -1.0)
        fold = PI - self.fold_margin
        set_(self, "x1_max", fold - self.psi_r)
        set_(self, "x1_min", -fold - self.psi_r)
        # (38): the rate of x2 on the singular arc, P0/(M1 - A1) at psi = +-pi (Remark 1: at +-(pi - a))
        set_(self, "K", self.P0 / float(inertia.total(fold)))
        set_(self, "_F_r", inertia.F(float(self.psi_r)))
        set_(self, "_x2_offset", self.theta_t + float(inertia.w(float(self.psi_r))))

    # --- (6) and its inverse -------------------------------------------------------------------
    def x_from_q(self, psi, theta):
        """(6): ``x1 = psi - psi_r``, ``x2 = theta + w(psi) - (theta_t + w(psi_r))``."""
        return psi - self.psi_r, theta + self.inertia.w(psi) - self._x2_offset

    def q_from_x(self, x1, x2):
        """The inverse of (6)."""
        psi = x1 + self.psi_r
        return psi, x2 - self.inertia.w(psi) + self._x2_offset

    # --- (12), (23) -------------------------------------------------------------------------------
    def p(self, x1):
        """(12): ``dx2/dt = P0/(M1 + A1 cos(x1 + psi_r))``."""
        psi = x1 + self.psi_r
        if type(psi) is float:
            return self.P0 / (self.inertia.M1 + self.inertia.A1 * math.cos(psi))
        return self.P0 / self.inertia.total(psi)

    def g(self, x1):
        """(23) as the definite integral ``int_0^x1 p(y) dy`` (so ``g(0) = 0``)."""
        return self.P0 * (self.inertia.F(x1 + self.psi_r) - self._F_r)

    def g_inv(self, y):
        """The inverse of :meth:`g` on the whole real line (g is strictly monotone, sign of P0)."""
        return self.inertia.F_inv(y / self.P0 + self._F_r) - self.psi_r

    # --- switching lines (22), (24) through the origin ---------------------------------------------
    def line_I(self, x1):
        """Switching line I (24) with ``C2 = 0``: the ``u = -u_max`` manifold into the origin."""
        return -self.g(x1) / self.u_max

    def line_II(self, x1):
        """Switching line II (22) with ``C1 = 0``: the ``u = +u_max`` manifold into the origin."""
        return self.g(x1) / self.u_max
