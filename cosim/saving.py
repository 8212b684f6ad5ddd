"""State-saving policies: when the master takes an FMU-state snapshot before a step.

One small class per policy behind one question, :meth:`StateSaving.snapshot_before`, in the
manner of scipy's ``OdeSolver`` subclasses: the base does the bookkeeping every policy shares (a
checkpoint every ``checkpoint_interval`` logged steps, so a replay is never longer), the subclass
answers the rest in ``_wants_snapshot``. A crossing found without a snapshot at the step start is
handled by the master (restore the last snapshot, replay the logged steps: deterministic, so
bit-identical). Every policy gives the same result; they differ in cost.

'always' (:class:`Always`)
    fmi2GetFMUstate of every FMU before every step (simple, one get+free per FMU per step).
'predict' (:class:`Predict`, the default)
    A snapshot before a step only when the linear extrapolation of a switching function over twice
    the step predicts a sign change, or after an event; plus the checkpoints.
'checkpoint' (:class:`Checkpoint`)
    Checkpoints only: every crossing is found by restore + replay (for switching functions that
    extrapolate badly).

Without state events to locate (Discard retry only) 'predict' has nothing to predict from and
acts as 'checkpoint'.
"""
from __future__ import annotations

from typing import Sequence


class StateSaving:
    """A policy: ``snapshot_before(...)`` is asked before every step of a run that saves states."""

    name = ""

    def __init__(self, checkpoint_interval: int):
        self.checkpoint_interval = checkpoint_interval

    def snapshot_before(self, logged: int, t: float, t_end: float, s_now: Sequence[float],
                        s_before: Sequence[float] | None, h_before: float) -> bool:
        """Take a snapshot at ``t`` before the step to ``t_end``? ``logged``: steps since the last
        snapshot; ``s_now``/``s_before``: the switching functions at ``t`` and one step before it
        (None after an event or at the start), that step being ``h_before`` long."""
        if logged >= self.checkpoint_interval:
            return True
        return self._wants_snapshot(t, t_end, s_now, s_before, h_before)

    def _wants_snapshot(self, t, t_end, s_now, s_before, h_before) -> bool:
        raise NotImplementedError


class Always(StateSaving):
    name = "always"

    def _wants_snapshot(self, t, t_end, s_now, s_before, h_before) -> bool:
        return True


class Checkpoint(StateSaving):
    name = "checkpoint"

    def _wants_snapshot(self, t, t_end, s_now, s_before, h_before) -> bool:
        return False


class Predict(StateSaving):
    name = "predict"

    def _wants_snapshot(self, t, t_end, s_now, s_before, h_before) -> bool:
        if s_before is None:  # at the start or right after an event: nothing to extrapolate from
            return True
        r2 = 2.0 * (t_end - t) / h_before
        for a, b in zip(s_now, s_before):
            p = a + r2 * (a - b)
            if a == 0.0 or (a > 0.0) != (p > 0.0):
                return True
        return False


POLICIES = {cls.name: cls for cls in (Predict, Always, Checkpoint)}


def policy(name: str, checkpoint_interval: int, locating: bool) -> StateSaving:
    """The policy ``name`` ('predict', 'always', 'checkpoint'); 'predict' without state events to
    locate (``locating`` false) is :class:`Checkpoint`."""
    if name == "predict" and not locating:
        return Checkpoint(checkpoint_interval)
    return POLICIES[name](checkpoint_interval)
