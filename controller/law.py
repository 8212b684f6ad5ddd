"""The closed-form time-optimal law of Mita, Hyon and Nam (2001), section III, for one initial state.

Notation: ``s = sign(P0)``; with ``x2n = s*x2`` and ``gn = s*g`` (increasing) every formula reads as
the paper's ``P0 > 0`` case, so one code path serves both signs of ``P0``.

Reachability (11) is necessary only; the reachable set is the region under switching lines I and
II (section III-A, Fig. 3), which in normalised form is ``x2n <= -|gn(x1)|/u_max``.

Both candidate structures are always feasible for a reachable state:

* Case A (first ``+u_max``): the switch point ``sA`` solves (30),
  ``gn(sA) = (gn(x1(0)) - u_max x2n(0))/2``; ``T_A = (2 sA - x1(0))/u_max`` (27).
  If ``sA`` lies beyond the singular line ``x1_max = pi - a - psi_r`` (``psi = pi - a``; a = 0 but
  for Remark 1), the state rides ``u = 0`` there (Theorem 1-2, rate K of (38)) until it meets line I.
* Case B (first ``-u_max``): ``gn(sB) = (gn(x1(0)) + u_max x2n(0))/2`` (35),
  ``T_B = (x1(0) - 2 sB)/u_max`` (34); singular line ``x1_min = -(pi - a) - psi_r``.

The optimal case is the one with the smaller T. Where ``T_A = T_B`` (to 1e-12 relative) the tie is
broken by Theorem 1-3's boundary ``x1(0) = -2 psi_r``: A to its right, B on it and to its left,
which reproduces the paper's example (it lies exactly on the boundary and the paper reports B).
Note that the singular arc lies at ``psi = +-pi``, i.e. ``x1 = +-pi - psi_r``, not at ``x1 = +-pi``
as printed for ``psi_r = 0``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

from ._arrays import numpy
from .body import Body, ParameterError
from .canonical import Canonical, check_problem

__all__ = ["Phase", "Arc", "Solution", "solve", "plan", "Plan", "REACH_TOL", "ARC_MIN"]

TWO_PI = 2.0 * math.pi
#: States this far (rad, in x2) above a switching line count as on it: rounding, not physics.
REACH_TOL = 1e-10
#: Arcs shorter than this (s) are dropped: the state started on, or ended at, a switching point.
ARC_MIN = 1e-12
#: Relative tolerance under which T_A and T_B are a tie (Theorem 1-3's boundary decides).
TIE_RTOL = 1e-12


class Phase(IntEnum):
    """Where along the optimal trajectory the state is (the controller FMU's ``phase`` output)."""

    FIRST_ARC = 1  #: the first bang arc, u = +-u_max
    SINGULAR = 2  #: u = 0 at the folded posture psi = +-(pi - a) (Theorem 1-2)
    SECOND_ARC = 3  #: the last bang arc, riding switching line I or II into the target
    ARRIVED = 4  #: q reached q_r; u = 0 from then on (only psi can be settled)


@dataclass(frozen=True)
class Arc:
    """The control ``u`` (rad/s) held on ``[t_start, t_end)``."""

    t_start: float
    t_end: float
    u: float
    phase: Phase


@dataclass(frozen=True)
class Plan:
    """The time-optimal structure from one canonical state (times relative to that state).

    ``direction`` is +1 for case A (first arc ``+u_max``), -1 for case B. ``t_first`` is the end of
    the first arc, ``t_singular`` the length of the singular arc (0 if none), ``T`` the total time.
    ``x_first``/``x_singular`` are the canonical states at the end of the first / singular arc.
    """

    direction: int
    singular: bool
    t_first: float
    t_singular: float
    T: float
    x_first: tuple[float, float]
    x_singular: tuple[float, float]

    @property
    def case(self) -> str:
        return ("A" if self.direction > 0 else "B") + ("-singular" if self.singular else "")


def _candidate(c: Canonical, x1: float, x2n: float, gn0: float, direction: int):
    """One structure (A: direction +1, B: -1) from ``(x1, x2n)``; returns (T, Plan)."""
    um, s = c.u_max, c.sign
    d = float(direction)
    # (30) / (35) in normalised form: gn(x1s) = (gn(x1(0)) - d*u_max*x2n(0))/2
    target = 0.5 * (gn0 - d * um * x2n)
    x1s = c.g_inv(s * target)
    edge = c.x1_max if direction > 0 else c.x1_min
    if d * (x1s - edge) <= 0.0:  # switch point inside the basic region: one switch
        t1 = d * (x1s - x1) / um  # (32) / (37)
        T = t1 + abs(x1s) / um  # = (27) / (34)
        x_sw = (x1s, -d * s * target / um)  # on line I (d = +1) or II (d = -1), (31) / (36)
        return T, Plan(direction, False, t1, 0.0, T, x_sw, x_sw)
    # Theorem 1-2: ride u = 0 on the singular line x1 = edge until the switching line
    t1 = d * (edge - x1) / um
    gn_edge = s * c.g(edge)
    x2n_reach = x2n + d * (gn_edge - gn0) / um  # on the +-u_max manifold through x(0), (22) / (24)
    x2n_line = -d * gn_edge / um  # line I at x1_max (d = +1), line II at x1_min (d = -1)
    t_sing = (x2n_line - x2n_reach) / abs(c.K)  # (38)
    T = t1 + t_sing + abs(edge) / um
    return T, Plan(direction, True, t1, t_sing, T, (edge, s * x2n_reach), (edge, s * x2n_line))


def reach_margin(c: Canonical, x1: float, x2: float) -> float:
    """``x2n + |gn(x1)|/u_max``: <= 0 under both switching lines (reachable), > 0 above them."""
    return c.sign * x2 + abs(c.g(x1)) / c.u_max


def plan(c: Canonical, x1: float, x2: float) -> Plan:
    """The time-optimal structure from canonical ``(x1, x2)``, which must be reachable (to REACH_TOL)."""
    s = c.sign
    gn0 = s * c.g(x1)
    x2n = min(s * x2, -abs(gn0) / c.u_max)  # clamp rounding-level excursions above the lines
    TA, pa = _candidate(c, x1, x2n, gn0, +1)
    TB, pb = _candidate(c, x1, x2n, gn0, -1)
    if abs(TA - TB) <= TIE_RTOL * max(1.0, TA, TB):
        return pa if x1 > -2.0 * c.psi_r else pb  # Theorem 1-3
    return pa if TA < TB else pb


def shift_for(c: Canonical, x1: float, x2: float, target: str) -> int:
    """The k of ``theta_r + 2 k pi`` that makes ``(x1, x2 - 2 k pi)`` reachable.

    ``nearest``: k = 0 if reachable as given, else the smallest |k| in the direction of rotation
    (sign of P0). ``modulo``: theta_r counts modulo 2 pi, and the k of least T is the one that puts
    x2 closest under the switching lines (T grows as x2n falls, (30)/(35) and (38)).
    """
    margin = reach_margin(c, x1, x2)
    m = math.ceil((margin - REACH_TOL) / TWO_PI)
    if target == "nearest":
        m = max(m, 0)
    return int(m) * int(c.sign)


def coast(body: Body, P0: float, q, h: float) -> tuple[float, float]:
    """The posture after ``h`` seconds of ``u = 0`` from ``q = (psi, theta)``: psi held, theta
    advanced by ``P0 h/(M1 + A1 cos psi)`` (the exact flow of (3) for u = 0, with (8))."""
    psi, theta = q
    return psi, theta + P0 * (h / body.inertia.total(psi))


#: The most changes of u a time-optimal motion has left (switch, switch, arrival): how many an
#: announcement lists (:meth:`Solution.upcoming_changes`, :meth:`FeedbackLaw.upcoming_changes`).
N_CHANGES = 3


def padded_changes(changes, n: int = N_CHANGES) -> list[tuple[float, float]]:
    """``changes`` (a list of ``(t, u)``, at least one) cut or padded to ``n`` by repeating the last
    one: a repeated change is a no-op for a plant that applies them (same time, same u)."""
    changes = list(changes[:n])
    while len(changes) < n:
        changes.append(changes[-1])
    return changes


@dataclass(frozen=True)
class Solution:
    """The time-optimal motion from ``q0`` to ``q_target = (psi_r, theta_r + 2 pi k_shift)``.

    ``switch_times`` are the interior switching instants (one, or two around a singular arc),
    ``switch_states`` the postures ``(psi, theta)`` there and ``switch_x`` the canonical states.
    ``arcs`` cover ``[0, T)``. After ``T`` the control is ``u = 0`` (phase ARRIVED).
    """

    case: str
    k_shift: int
    T: float
    switch_times: tuple[float, ...]
    switch_states: tuple[tuple[float, float], ...]
    switch_x: tuple[tuple[float, float], ...]
    arcs: tuple[Arc, ...]
    x0: tuple[float, float]
    q0: tuple[float, float]
    q_r: tuple[float, float]
    q_target: tuple[float, float]
    canonical: Canonical

    def arc_index(self, t: float, t0: float = 0.0) -> int:
        """Index of the arc holding ``t`` (``len(arcs)`` at or after T) for a motion started at ``t0``.

        Comparing ``t < t0 + t_end`` (not ``t - t0 < t_end``) makes the switch happen exactly at
        the absolute instants :meth:`next_switch` announces: ``(t0 + t_end) - t0`` may round below
        ``t_end``, and a master stepping to the announced time would then see the old arc.
        """
        for i, arc in enumerate(self.arcs):
            if t < t0 + arc.t_end:
                return i
        return len(self.arcs)

    def control(self, t: float, t0: float = 0.0) -> float:
        """u(t): the arc's value on ``[t0 + t_start, t0 + t_end)``, 0 for ``t >= t0 + T``."""
        i = self.arc_index(t, t0)
        return self.arcs[i].u if i < len(self.arcs) else 0.0

    def phase(self, t: float, t0: float = 0.0) -> Phase:
        i = self.arc_index(t, t0)
        return self.arcs[i].phase if i < len(self.arcs) else Phase.ARRIVED

    def next_switch(self, t: float, t0: float = 0.0) -> tuple[float, float]:
        """``(t_next, u_next)``: the next arc boundary strictly after ``t`` (absolute, ``t0 + t_end``)
        and u from there on (the arrival counts, with u = 0); ``(inf, 0.0)`` at or after the arrival."""
        i = self.arc_index(t, t0)
        if i >= len(self.arcs):
            return math.inf, 0.0
        nxt = self.arcs[i + 1].u if i + 1 < len(self.arcs) else 0.0
        return t0 + self.arcs[i].t_end, nxt

    def upcoming_changes(self, t: float, t0: float = 0.0, n: int = N_CHANGES) -> list[tuple[float, float]]:
        """The next ``n`` changes of u at time ``t`` of the motion started at ``t0``, as absolute
        ``(time, u from then on)``: the end of each remaining arc with the next arc's u (0 after the
        last: the arrival), padded by :func:`padded_changes`; after the arrival only ``(t0 + T, 0)``.
        The first equals :meth:`next_switch` before the arrival."""
        i = self.arc_index(t, t0)
        arcs = self.arcs
        changes = [(t0 + arcs[j].t_end, arcs[j + 1].u if j + 1 < len(arcs) else 0.0) for j in range(i, len(arcs))]
        return padded_changes(changes or [(t0 + self.T, 0.0)], n)

    @property
    def direction(self) -> int:
        """Direction d of the first arc (u = d u_max there, -d u_max on the second arc); 0 if no arcs."""
        for arc in self.arcs:
            if arc.phase == Phase.FIRST_ARC and arc.u != 0.0:
                return 1 if arc.u > 0 else -1
            if arc.phase == Phase.SECOND_ARC and arc.u != 0.0:
                return -1 if arc.u > 0 else 1
        return 0

    def canonical_state(self, t):
        """The canonical state ``(x1, x2)`` along the optimal motion at time(s) ``t`` (exact)."""
        np = numpy()
        c = self.canonical
        t = np.asarray(t, dtype=float)
        x1 = np.full(t.shape, 0.0)
        x2 = np.full(t.shape, 0.0)
        x1s, x2s = self.x0
        done = np.zeros(t.shape, dtype=bool)
        for arc in self.arcs:
            sel = (~done) & (t < arc.t_end)
            tau = t[sel] - arc.t_start
            if arc.u == 0.0:
                x1[sel] = x1s
                x2[sel] = x2s + c.p(x1s) * tau
                x1e, x2e = x1s, x2s + c.p(x1s) * (arc.t_end - arc.t_start)
            else:
                x1[sel] = x1s + arc.u * tau
                x2[sel] = x2s + (c.g(x1[sel]) - c.g(x1s)) / arc.u  # (22) / (24)
                x1e = x1s + arc.u * (arc.t_end - arc.t_start)
                x2e = x2s + (c.g(x1e) - c.g(x1s)) / arc.u
            done |= sel
            x1s, x2s = x1e, x2e
        rest = ~done  # after T: u = 0 at x1 = x1(T), x2 drifting at p (8)
        t_end = self.arcs[-1].t_end if self.arcs else 0.0
        x1[rest] = x1s
        x2[rest] = x2s + c.p(x1s) * (t[rest] - t_end)
        return x1, x2

    def state(self, t):
        """The posture ``(psi, theta)`` along the optimal motion at time(s) ``t`` (exact)."""
        x1, x2 = self.canonical_state(t)
        return self.canonical.q_from_x(x1, x2)


def _arcs_from_plan(p: Plan, um: float) -> list[Arc]:
    d = float(p.direction)
    raw = [(p.t_first, d * um, Phase.FIRST_ARC)]
    if p.singular:
        raw.append((p.t_singular, 0.0, Phase.SINGULAR))
    raw.append((p.T - p.t_first - p.t_singular, -d * um, Phase.SECOND_ARC))
    arcs: list[Arc] = []
    t = 0.0
    for duration, u, phase in raw:
        if duration <= ARC_MIN:
            continue  # started on a switching line / ended on the singular line
        arcs.append(Arc(t, t + duration, u, phase))
        t += duration
    return arcs


def solve(body: Body, P0: float, u_max: float, q0, q_r, *, target: str = "nearest", fold_margin: float = 0.0) -> Solution:
    """The time-optimal control from ``q0 = (psi0, theta0)`` to ``q_r = (psi_r, theta_r)`` (section III).

    ``target="nearest"`` keeps ``theta_r`` if it is reachable and otherwise shifts it by ``2 k pi``
    with the smallest ``|k|`` in the direction of rotation; ``target="modulo"`` treats ``theta_r``
    modulo ``2 pi`` and picks the ``k`` of least ``T``. ``fold_margin = a > 0`` applies Remark 1
    (singular line at ``psi = +-(pi - a)``): slower than the unlimited optimum, as the paper says,
    but the CasADi check (tests/test_optimality_casadi.py) finds it time-optimal for a joint limited
    to ``|psi| <= pi - a``. Raises :class:`ParameterError` on bad input.
    """
    if not isinstance(body, Body):
        raise ParameterError("body", body, "must be a controller.Body")
    if target not in ("nearest", "modulo"):
        raise ParameterError("target", target, "must be 'nearest' or 'modulo'")
    P0, u_max, q0, q_r, fold_margin = check_problem(P0, u_max, q0, q_r, fold_margin)
    c = Canonical(body, P0, u_max, q_r[0], q_r[1], fold_margin)
    x1, x2 = c.x_from_q(*q0)
    k = shift_for(c, x1, x2, target)
    if k:
        c = Canonical(body, P0, u_max, q_r[0], q_r[1] + TWO_PI * k, fold_margin)
        x1, x2 = c.x_from_q(*q0)
    p = plan(c, x1, x2)
    arcs = _arcs_from_plan(p, u_max)
    T = arcs[-1].t_end if arcs else 0.0
    switch_times = tuple(a.t_start for a in arcs[1:])
    ends = {Phase.FIRST_ARC: p.x_first, Phase.SINGULAR: p.x_singular}
    switch_x = tuple(ends[a.phase] for a in arcs[:-1])
    switch_states = tuple(tuple(float(v) for v in c.q_from_x(*x)) for x in switch_x)
    case = p.case if any(a.phase is Phase.SINGULAR for a in arcs) else p.case.replace("-singular", "")
    return Solution(
        case=case,
        k_shift=k,
        T=T,
        switch_times=switch_times,
        switch_states=switch_states,
        switch_x=switch_x,
        arcs=tuple(arcs),
        x0=(float(x1), float(x2)),
        q0=q0,
        q_r=q_r,
        q_target=(q_r[0], c.theta_t),
        canonical=c,
    )
