"""The two-link body: its parameters, the inertia constants (2) and the primitives of (7) and (23).

Everything here is vectorized over numpy arrays and continuous over the whole real line; Python
floats take :mod:`math` (the scalar law never imports numpy, see :mod:`controller._arrays`).

The one transcendental building block is the primitive of the inverse total inertia,

    F(phi) = int_0^phi dp / (M1 + A1 cos p)
           = 2 / sqrt(M1^2 - A1^2) * atan( sqrt((M1 - A1)/(M1 + A1)) * tan(phi/2) )      (7), (23)

made single-valued by the branch continuation (9)-(10). Instead of shifting ``tan`` by ``k*pi`` we
write ``atan(r*tan(h))`` as the angle of the point ``(cos h, r sin h)``: that angle winds
continuously with ``h`` and equals (9)-(10) exactly; its only branch cut (at ``h = pi``, i.e.
``phi = 2*pi``) is removed by adding ``2*pi*round(h/(2*pi))``. Both forms agree to rounding on
[-pi, pi] (tested), and this one has no ``tan`` overflow at the folded posture ``phi = +-pi``.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field

from ._arrays import numpy
from .errors import FieldError

__all__ = ["Body", "Inertia", "ParameterError", "DIVER"]

TWO_PI = 2.0 * math.pi
#: Masses, lengths and inertias outside this range make (2) over- or underflow (SI units).
BODY_RANGE = (1e-9, 1e9)


class ParameterError(FieldError):
    """A parameter outside what the model allows: ``field`` names it, ``value`` and ``allowed`` say why."""


def _check_positive(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):  # numpy's scalars are registered
        raise ParameterError(name, value, "must be a number")
    v = float(value)
    if not math.isfinite(v) or v <= 0.0:
        raise ParameterError(name, value, "must be a finite number > 0")
    if not BODY_RANGE[0] <= v <= BODY_RANGE[1]:
        # outside this range (2) under- or overflows in double precision
        raise ParameterError(name, value, f"must lie in [{BODY_RANGE[0]:g}, {BODY_RANGE[1]:g}] (SI units)")
    return v


@dataclass(frozen=True)
class Inertia:
    """The constants of (2): ``M1 + A1 cos(psi)`` is the total inertia about the common CM."""

    M1: float
    A1: float
    M2: float
    A2: float

    #: ``sqrt(M1^2 - A1^2)``, the scale of (7) and (23).
    root: float = field(init=False, repr=False, compare=False)
    #: ``r = sqrt((M1 - A1)/(M1 + A1))`` inside the arctangent of (7) and (23).
    ratio: float = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "root", math.sqrt((self.M1 - self.A1) * (self.M1 + self.A1)))
        object.__setattr__(self, "ratio", math.sqrt((self.M1 - self.A1) / (self.M1 + self.A1)))

    def total(self, psi):
        """Total moment of inertia ``M1 + A1 cos(psi)`` about the CM of the whole robot (8)."""
        if type(psi) is float:
            return self.M1 + self.A1 * math.cos(psi)
        return self.M1 + self.A1 * numpy().cos(psi)

    def coupling(self, psi):
        """``M2 + A2 cos(psi)``: the leg's share of (1), multiplying ``d psi/dt``."""
        if type(psi) is float:
            return self.M2 + self.A2 * math.cos(psi)
        return self.M2 + self.A2 * numpy().cos(psi)

    # --- the primitive F and its inverse -----------------------------------------------------
    def F(self, phi):
        """``int_0^phi dp/(M1 + A1 cos p)``, continuous and increasing on the real line ((7), (9)-(10)).

        A Python float gives a float through :mod:`math` (the scalar solver's speed depends on it);
        anything else is treated as an array.
        """
        if type(phi) is float:
            h = 0.5 * phi
            angle = math.atan2(self.ratio * math.sin(h), math.cos(h)) + TWO_PI * round(h / TWO_PI)
            return (2.0 / self.root) * angle
        np = numpy()
        h = 0.5 * np.asarray(phi, dtype=float)
        angle = np.arctan2(self.ratio * np.sin(h), np.cos(h)) + TWO_PI * np.round(h / TWO_PI)
        return (2.0 / self.root) * angle

    def F_inv(self, y):
        """The inverse of :meth:`F` on the whole real line (``F`` is strictly increasing)."""
        if type(y) is float:
            angle = 0.5 * self.root * y
            h = math.atan2(math.sin(angle), self.ratio * math.cos(angle)) + TWO_PI * round(angle / TWO_PI)
            return 2.0 * h
        np = numpy()
        angle = 0.5 * self.root * np.asarray(y, dtype=float)
        h = np.arctan2(np.sin(angle), self.ratio * np.cos(angle)) + TWO_PI * np.round(angle / TWO_PI)
        return 2.0 * h

    def F_increment_rate(self, a, delta, h):
        """``(F(a + delta) - F(a)) / (delta/h)``, i.e. ``int_0^h dt/(M1 + A1 cos(a + delta*t/h))``.

        Exact for any ``delta`` with ``|delta| < 2*pi`` and relatively accurate as ``delta -> 0``
        (where it tends to ``h/(M1 + A1 cos a)``): the difference of the two angles is taken as the
        angle between the two points, ``atan2(r sin(delta/2), cos(a/2)cos(b/2) + r^2 sin(a/2)sin(b/2))``,
        so no cancellation occurs. This is what makes the plant's flow exact for tiny ``u*h``.
        """
        np = numpy()
        a = np.asarray(a, dtype=float)
        delta = np.asarray(delta, dtype=float)
        r = self.ratio
        half_a = 0.5 * a
        half_b = half_a + 0.5 * delta
        dot = np.cos(half_a) * np.cos(half_b) + r * r * np.sin(half_a) * np.sin(half_b)
        cross = r * np.sin(0.5 * delta)
        # atan2(cross, dot) / cross  ->  1/dot as cross -> 0; below 1e-150 the ratio is 1/dot to
        # rounding (relative error O(cross^2)), and subnormal cross would lose digits in the division
        with np.errstate(invalid="ignore", divide="ignore", under="ignore"):
            atan_over_cross = np.where(np.abs(cross) < 1e-150, 1.0 / dot, np.arctan2(cross, dot) / cross)
        # cross / (delta/h) = r * (h/2) * sinc(delta/2)  (np.sinc is sin(pi x)/(pi x))
        cross_over_rate = r * 0.5 * h * np.sinc(0.5 * delta / math.pi)
        return (2.0 / self.root) * atan_over_cross * cross_over_rate

    def w(self, psi):
        """``w(psi) = int_0^psi (M2 + A2 cos p)/(M1 + A1 cos p) dp`` (7), single-valued by (9)-(10).

        Written as ``(A2/A1) psi + (M2 - M1 A2/A1) F(psi)``, which is (7) and also holds for
        ``A1 = 0`` (a leg or body of zero length), where (7) divides by zero.
        """
        if type(psi) is not float:
            psi = numpy().asarray(psi, dtype=float)
        if self.A1 == 0.0:
            return (self.M2 / self.M1) * psi
        k = self.A2 / self.A1
        return k * psi + (self.M2 - self.M1 * k) * self.F(psi)

    def w_increment(self, psi0, delta):
        """``w(psi0 + delta) - w(psi0)`` without cancellation for small ``delta`` (used by the flow)."""
        np = numpy()
        if self.A1 == 0.0:
            return (self.M2 / self.M1) * np.asarray(delta, dtype=float)
        k = self.A2 / self.A1
        dF = self.F_increment_rate(psi0, delta, 1.0) * np.asarray(delta, dtype=float)
        return k * np.asarray(delta, dtype=float) + (self.M2 - self.M1 * k) * dF


@dataclass(frozen=True)
class Body:
    """Masses (kg), joint-to-CM distances (m) and inertias about each link's CM (kg m^2), Fig. 1.

    ``Body(M, L, J_L, m, l, J_l)``: ``M, L, J_L`` for the body (trunk), ``m, l, J_l`` for the leg.
    All must be finite and positive (zero lengths would make the constraint integrable, (2)).
    """

    M: float
    L: float
    J_L: float
    m: float
    l: float  # noqa: E741  (the paper's name)
    J_l: float
    inertia: Inertia = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        for name in ("M", "L", "J_L", "m", "l", "J_l"):
            object.__setattr__(self, name, _check_positive(name, getattr(self, name)))
        mu = self.m * self.M / (self.m + self.M)  # reduced mass
        A2 = mu * self.l * self.L
        M1 = self.J_L + self.J_l + mu * (self.L**2 + self.l**2)
        M2 = self.J_l + mu * self.l**2
        inertia = Inertia(M1=M1, A1=2.0 * A2, M2=M2, A2=A2)  # (2)
        # M1 > A1 always holds for positive parameters (M1 - A1 >= J_L + J_l + mu (L - l)^2 > 0),
        # which is the paper's standing assumption after (2).
        object.__setattr__(self, "inertia", inertia)

    @property
    def total_mass(self) -> float:
        return self.M + self.m


#: The diver of the paper's example (section III-B).
DIVER = Body(M=30.0, L=0.75, J_L=5.0, m=25.0, l=0.8, J_l=4.5)
