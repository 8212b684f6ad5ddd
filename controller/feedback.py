"""The state-feedback form of the time-optimal law: u*(x) from switching lines I/II and the singular line.

A controller that reads the measured posture decides the control at any moment without a
precomputed schedule. It keeps two pieces of memory, the :class:`~controller.law.Phase` and the
direction of the first arc (+1 case A, -1 case B), because the target is passed, not held: after
arrival ``x2`` keeps growing, and on the last arc the side of line I/II must not flip with noise.

The switching conditions are the paper's robust ones (end of III-B): the state reaching the
switching line, i.e. ``x2`` reaching ``x2(t1)``/``x2(t2)`` of (31)/(36), not a clock. Each phase
has a *switching function* that is negative inside the phase and rises through zero at its end:

====================  ============================================  ==================
phase                 switching function (normalised, s = sgn P0)    rate at the switch
====================  ============================================  ==================
first arc, case A     ``max(x2n + gn(x1)/u_max, x1 - x1_max)``       ``2|p|`` or ``u_max``
first arc, case B     ``max(x2n - gn(x1)/u_max, x1_min - x1)``       ``2|p|`` or ``u_max``
singular (A / B)      ``x2n +- gn(x1)/u_max``                        ``|K|`` (38)
second arc            ``-d * x1`` (arrival at ``x1 = 0``)            ``u_max``
arrived               ``-1`` (no switch ahead)                       --
====================  ============================================  ==================

so a master watching for a rising zero crossing sees every switch and the arrival. (Arrived is
negative too: after a switch the next phase's function starts negative, so a value left at a
rounding-level ``-1e-16`` at the switch instant never makes a second, spurious rising crossing.)
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .body import Body, ParameterError
from .canonical import Canonical, check_problem
from .law import N_CHANGES, Phase, Plan, Solution, _candidate, padded_changes, plan, reach_margin

__all__ = ["Decision", "FeedbackLaw"]

TWO_PI = 2.0 * math.pi


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


@dataclass(frozen=True)
class Decision:
    """What the law commands from one measured state, and what it predicts from there.

    ``phase``/``direction`` are the law's memory *after* this decision (commit them when the step
    that applies ``u`` is taken). ``switching_function`` belongs to the phase held *before* the
    decision, so that its rising zero crossing marks the switch. Times are relative to now.
    """

    u: float
    phase: Phase
    direction: int
    switching_function: float
    time_to_switch: float
    u_next: float
    time_to_arrival: float
    x: tuple[float, float]


class FeedbackLaw:
    """u*(x) for the target ``q_r`` shifted by ``2 pi k_shift`` (take ``k_shift`` from :func:`solve`).

    ``tol`` (rad) is how close to a switching line, the singular line or the target the state
    must come for the switch to happen; it absorbs rounding and the event location tolerance of
    a master, and costs at most ``tol/(2|p|)`` seconds of switching time.

    Robustness (the plant's body or ``P0`` off from the model's, see docs/robustness): ``x1`` and
    ``x = 0 <=> q = q_r`` (6) do not depend on the model, so only the *ride along the line* needs
    help. On the last arc the law watches the distance to the switching line:

    * ``slide_band`` (rad, in ``x2``): a state that fell more than this below line I/II (the plant
      turns slower than the model) re-enters the first arc with the same direction, ``u = d u_max``,
      which lifts ``x2 - line`` at about ``2|p|`` (22)/(24), until it is back on the line (the
      first arc's switching function, a state event); then the last arc goes on. A sampled-data
      sliding mode: each excursion starts at a communication point and ends on the line, so the
      arrival error is the drift over one step, O(h). Re-entries start only where the law is
      evaluated with the state more than ``slide_band`` under the line, never at the point that
      ended the last one (there the state is within ``tol`` of the line), so a master sees at most
      one per step: no Zeno cascade, whatever ``h``. (The excursion's predicted end is a time
      event; for a plant slower than the model it comes early, and each re-evaluation shrinks the
      gap by about ``|p_line - p_plant|/(p_line + p_plant)`` until it is under ``tol``: a few
      steps, finite. Measured on the diver: 3-4 times the schedule's steps at 10 ms and 1 ms.)
      Must exceed ``tol`` (the hysteresis) and the rounding of a motion that rides the line
      exactly, so the nominal motion never re-enters.
    * ``margin`` (>= 0): switching lines of a model turning ``1 + margin`` times faster (``P0``
      scaled, i.e. ``g``, lines I/II and ``K`` scaled by ``1 + margin``). A state *above* the line
      cannot be brought back (``x2`` only grows faster than the line under either control), so the
      margin makes the correctable side the one that happens for plants up to ``margin`` faster
      than the model. ``margin = 0`` is the time-optimal law exactly; ``margin > 0`` rides a line
      below the optimal one, arrives O(h) off even without mismatch (unless ``settle``) and
      later, and shrinks the reachable region to the one under the margin's lines.
    * ``settle`` (off by default): where the last arc reaches ``x1 = 0`` with ``x2`` still short
      of 0 by more than ``slide_band`` (the drift since the last correction), hold ``u = 0`` until
      ``x2`` reaches 0: the trivial singular arc ``x1 = 0, u = 0`` of section IV-A (Fig. 8(c)),
      reported as phase SINGULAR with direction 0. Both conditions are model-free (6), so the
      arrival is exact (to the event location) at any step, for the price of
      ``|x2|/|p(0)|`` seconds, O(h). A state that arrives *past* the target cannot settle.
    """

    def __init__(self, body: Body, P0: float, u_max: float, q_r, *, k_shift: int = 0, fold_margin: float = 0.0,
                 tol: float = 1e-9, margin: float = 0.0, slide_band: float = 1e-7, settle: bool = False):
        P0, u_max, _, q_r, fold_margin = check_problem(P0, u_max, q_r, q_r, fold_margin)
        tol = float(tol)
        if not _number(margin) or not 0.0 <= margin < 1.0:
            raise ParameterError("margin", margin, "must lie in [0, 1) (switching lines of a model 1 + margin times faster)")
        if not _number(slide_band) or not tol < slide_band < math.inf:
            raise ParameterError("slide_band", slide_band,
                                 f"must be finite and > tol = {tol!r} rad (the hysteresis of the sliding correction)")
        if not isinstance(settle, bool):
            raise ParameterError("settle", settle, "must be True or False")
        margin, slide_band = float(margin), float(slide_band)
        P0_line = P0 if margin == 0.0 else P0 * (1.0 + margin)
        self.canonical = Canonical(body, P0_line, u_max, q_r[0], q_r[1] + TWO_PI * int(k_shift), fold_margin)
        self.k_shift = int(k_shift)
        self.tol = tol
        self.margin = margin
        self.slide_band = slide_band
        self.settle = settle

    @classmethod
    def for_solution(cls, solution: Solution, tol: float = 1e-9, *, margin: float = 0.0, slide_band: float = 1e-7,
                     settle: bool = False) -> "FeedbackLaw":
        c = solution.canonical
        return cls(c.body, c.P0, c.u_max, solution.q_r, k_shift=solution.k_shift, fold_margin=c.fold_margin, tol=tol,
                   margin=margin, slide_band=slide_band, settle=settle)

    def plan(self, x1: float, x2: float, direction: int = 0) -> Plan:
        """The time-optimal structure from ``(x1, x2)`` (:func:`controller.law.plan`), with the first
        arc's direction kept once chosen (``direction`` != 0): a feedback law does not reverse the
        joint because the state wandered across the A/B boundary (Theorem 1-3)."""
        c = self.canonical
        if direction == 0:
            return plan(c, x1, x2)
        # the structure of that direction, from the same (clamped) state :func:`plan` compares both
        # from: what plan() returns when it picks this direction, so the other one is not computed
        gn0 = c.sign * c.g(x1)
        return _candidate(c, x1, min(c.sign * x2, -abs(gn0) / c.u_max), gn0, direction)[1]

    def decide(self, q, phase: Phase = Phase.FIRST_ARC, direction: int = 0) -> Decision:
        """The control for the measured posture ``q = (psi, theta)`` given the law's memory."""
        c, tol, um = self.canonical, self.tol, self.canonical.u_max
        x1, x2 = c.x_from_q(float(q[0]), float(q[1]))
        x = (x1, x2)
        s = c.sign
        gn_over_um = s * c.g(x1) / um
        x2n = s * x2
        phase = Phase(phase)
        if phase is Phase.ARRIVED:
            return Decision(0.0, Phase.ARRIVED, direction, -1.0, math.inf, 0.0, 0.0, x)
        if phase is Phase.FIRST_ARC:
            if reach_margin(c, x1, x2) > tol:
                # Above the switching lines (model mismatch, noise): no optimal continuation
                # exists; head for x1 = 0 as the last arc would.
                d = 1 if x1 > 0 else -1
                sf = max(x2n + d * gn_over_um, d * (x1 - (c.x1_max if d > 0 else c.x1_min)))
                return self._second_arc(x1, x, d, sf)
            p = self.plan(x1, x2, direction)
            d = p.direction
            edge = c.x1_max if d > 0 else c.x1_min
            to_line = x2n + d * gn_over_um
            to_edge = d * (x1 - edge)
            sf = max(to_line, to_edge)
            if sf < -tol:
                u_next = 0.0 if p.singular else -d * um
                return Decision(d * um, Phase.FIRST_ARC, d, sf, p.t_first, u_next, p.T, x)
            if to_line < -tol:  # at the singular line, still under the switching line
                return self._singular(x1, x, d, x2n, gn_over_um, sf)
            return self._second_arc(x1, x, d, sf)
        if phase is Phase.SINGULAR:
            return self._singular(x1, x, direction, x2n, gn_over_um, x2n + direction * gn_over_um)
        return self._second_arc(x1, x, direction, -direction * x1)

    def upcoming_changes(self, decision: Decision, t: float, n: int = N_CHANGES) -> list[tuple[float, float]]:
        """The next ``n`` changes of u predicted from ``decision`` (this law's, for the state measured
        at time ``t``), as absolute ``(time, u from then on)``: its next switch (``time_to_switch``,
        ``u_next``), then the rest of the time-optimal structure from the same state (section III:
        singular arc (38), second arc, arrival), padded by :func:`controller.law.padded_changes`.
        For an ARRIVED decision the caller knows the arrival's time (this law does not)."""
        phase = decision.phase
        first = (t + decision.time_to_switch, decision.u_next)
        if phase == Phase.FIRST_ARC:
            arrival = (t + decision.time_to_arrival, 0.0)
            if decision.u_next == 0.0:  # the first arc ends at the singular line: u = 0, then the second arc
                p = self.plan(*decision.x, decision.direction)  # the plan decide() used (deterministic)
                um = self.canonical.u_max
                return padded_changes([first, (t + p.t_first + p.t_singular, -decision.direction * um), arrival], n)
            return padded_changes([first, arrival], n)
        if phase == Phase.SINGULAR:
            return padded_changes([first, (t + decision.time_to_arrival, 0.0)], n)
        return padded_changes([first], n)  # second arc: the arrival

    def _singular(self, x1, x, d, x2n, gn_over_um, sf):
        to_line = x2n + d * gn_over_um
        if to_line >= -self.tol:
            return self._second_arc(x1, x, d, sf)
        if d == 0:  # settling at x1 = 0 (see ``settle``): x2 rises at p(x1) (8)
            t_sw = -to_line / abs(self.canonical.p(x1))
            return Decision(0.0, Phase.SINGULAR, 0, sf, t_sw, 0.0, t_sw, x)
        t_sw = -to_line / abs(self.canonical.K)  # (38)
        um = self.canonical.u_max
        return Decision(0.0, Phase.SINGULAR, d, sf, t_sw, -d * um, t_sw + abs(x1) / um, x)

    def _second_arc(self, x1, x, d, sf):
        c = self.canonical
        um = c.u_max
        if -d * x1 >= -self.tol:
            short = -c.sign * x[1]  # x2 still to go at x1 = 0 (the target is x2 = 0)
            if self.settle and d != 0 and short > self.slide_band:
                return self._singular(x1, x, 0, -short, 0.0, sf)
            return Decision(0.0, Phase.ARRIVED, d, sf, math.inf, 0.0, 0.0, x)
        t_arr = d * x1 / um
        below = -(c.sign * x[1] + d * c.sign * c.g(x1) / um)  # depth under line I (d = +1) / II (d = -1)
        if below > self.slide_band:
            # the sliding correction: back to the first arc's control until on the line again
            p = self.plan(x1, x[1], d)
            u_next = 0.0 if p.singular else -d * um
            return Decision(d * um, Phase.FIRST_ARC, d, sf, p.t_first, u_next, p.T, x)
        return Decision(-d * um, Phase.SECOND_ARC, d, sf, t_arr, 0.0, t_arr, x)
