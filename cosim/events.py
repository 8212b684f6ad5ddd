"""Event location: exact steps onto an instant, sign changes of switching functions, and the
bracketing of a state event between two communication points.

:func:`locate` works on any ``stepper`` with the master's five operations (the contract):

    rollback()            restore every FMU to the snapshot at the bracket's left end t_a
    step_all(t, h)        one doStep of every FMU from t over h (raises on a failed call)
    exchange()            propagate the outputs at the time reached (the exchange plan)
    read_s() -> list      the switching functions after the exchange, in ``directions``' order
    left_row(t) -> list   the record row at t before the exchange there (the left values)

Every trial is one step from the saved state at t_a, so the accepted step is bit-identical to a
replay of it.
"""
from __future__ import annotations

import math
from typing import Protocol, Sequence


def exact_step(t: float, t_end: float) -> float:
    """A step h > 0 with ``t + h == t_end`` in floating point whenever such an h exists."""
    h = t_end - t
    for _ in range(4):
        s = t + h
        if s == t_end:
            break
        h = math.nextafter(h, math.inf if s < t_end else -math.inf)
    return h


def crossed(sa: float, sb: float, direction: int) -> bool:
    """A sign change from ``sa`` to ``sb`` in the given direction (a start at exactly 0 is none)."""
    if sa > 0.0:
        return sb <= 0.0 and direction <= 0
    if sa < 0.0:
        return sb >= 0.0 and direction >= 0
    return False


class Stepper(Protocol):
    def rollback(self) -> None: ...
    def step_all(self, t: float, h: float) -> None: ...
    def exchange(self) -> None: ...
    def read_s(self) -> list: ...
    def left_row(self, t: float) -> list: ...


def locate(stepper: Stepper, t_a: float, t_b: float, sa: Sequence[float], sb: Sequence[float],
           directions: Sequence[int], tol: float, first_guess: float | None = None):
    """Bracket the first sign change in (t_a, t_b] (Illinois regula falsi, bisection safeguard).

    The FMUs hold a snapshot at t_a (``stepper.rollback()`` returns them there). On return they
    are at the right end b of a bracket narrower than ``tol``, exchanged; the result is ``(b, h,
    left row at b, switching functions at b, indices that crossed)``. ``first_guess``: the first
    trial time (used when the step ended at a time event: a switching function that changes sign
    exactly there is settled by one trial at ``t_b - tol`` instead of a bisection towards a root
    that is the step end itself)."""
    dirs = list(directions)
    a, b, fa, fb = t_a, t_b, list(sa), list(sb)
    wa = wb = 1.0
    last_side = 0
    widths = [b - a]
    for _ in range(200):
        if b - a <= tol:
            break
        c = None
        for i, d in enumerate(dirs):
            if crossed(fa[i], fb[i], d):
                ya, yb = fa[i] * wa, fb[i] * wb
                ci = a + (b - a) * (ya / (ya - yb)) if ya != yb else 0.5 * (a + b)
                c = ci if c is None else min(c, ci)
        if len(widths) >= 3 and widths[-1] > 0.5 * widths[-2]:
            c = 0.5 * (a + b)  # the last step did not halve the bracket (a jump in s?): bisect
        if c is None or not (c == c):
            c = 0.5 * (a + b)
        if first_guess is not None and len(widths) == 1:
            c = first_guess
        q = 0.25 * tol
        c = min(max(c, a + q), b - q)
        stepper.rollback()
        h = exact_step(t_a, c)
        stepper.step_all(t_a, h)
        c = t_a + h
        stepper.exchange()
        fc = stepper.read_s()
        if any(crossed(fa[i], fc[i], d) for i, d in enumerate(dirs)):
            b, fb = c, fc
            wb = 1.0
            wa = wa * 0.5 if last_side == -1 else 1.0
            last_side = -1
        else:
            a, fa = c, fc
            wa = 1.0
            wb = wb * 0.5 if last_side == 1 else 1.0
            last_side = 1
        widths.append(b - a)
    # final: step from t_a to b once more, capture the left values, exchange
    stepper.rollback()
    h = exact_step(t_a, b)
    stepper.step_all(t_a, h)
    b = t_a + h
    left = stepper.left_row(b)
    stepper.exchange()
    fb = stepper.read_s()
    hits = [i for i, d in enumerate(dirs) if crossed(sa[i], fb[i], d)]
    return b, h, left, fb, hits
