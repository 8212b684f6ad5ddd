"""The master's parts without FMUs: the options record, the state-saving policies, event location.

References are closed forms: the root of a linear or quadratic switching function, the linear
extrapolation a policy is documented to use, the grid arithmetic of ``t0 + n*h``.
"""
from __future__ import annotations

import dataclasses
import math

import pytest

from cosim import ConfigurationError
from cosim.events import crossed, exact_step, locate
from cosim.options import Options
from cosim.saving import Always, Checkpoint, Predict, policy


# ------------------------------------------------------------------------------------ options
def test_options_derive_the_grid_and_refuse_by_name():
    o = Options(stop_time=1.0, step_size=0.3, output_interval=0.6)
    assert (o.n_steps, o.record_every) == (4, 2)  # 1/0.3 = 3.33: three whole steps and one clipped
    assert o.tolerance == 1e-12 and o.shortest_step == 0.3 / 2 ** 20
    big = Options(start_time=1e6, stop_time=1e6 + 1.0, step_size=0.01)
    assert big.tolerance == 4 * math.ulp(1e6 + 1.0)  # wider than 1e-12 there: 4 spacings of doubles
    with pytest.raises(dataclasses.FrozenInstanceError):
        o.step_size = 0.1
    with pytest.raises(TypeError, match="unexpected keyword argument 'step'.*step_size"):
        Options.from_keywords("simulate", {"stop_time": 1.0, "step": 0.1})
    with pytest.raises(TypeError, match="missing required keyword argument 'step_size'"):
        Options.from_keywords("simulate", {"stop_time": 1.0})
    with pytest.raises(ConfigurationError, match=r"`output_interval` = 0.25: must be a whole multiple of step_size = 0.1"):
        Options(stop_time=1.0, step_size=0.1, output_interval=0.25)
    with pytest.raises(ConfigurationError, match="`state_saving` = 'sometimes'"):
        Options(stop_time=1.0, step_size=0.1, state_saving="sometimes")


# ------------------------------------------------------------------------- state-saving policies
def test_each_policy_answers_as_documented():
    k = 5
    for cls in (Always, Checkpoint, Predict):  # a checkpoint every k logged steps, whatever the policy
        assert cls(k).snapshot_before(k, 0.0, 0.1, [1.0], [1.1], 0.1)
    assert Always(k).snapshot_before(0, 0.0, 0.1, [1.0], [1.1], 0.1)
    assert not Checkpoint(k).snapshot_before(0, 0.0, 0.1, [1.0], None, 0.1)
    p = Predict(k)
    assert p.snapshot_before(0, 0.0, 0.1, [1.0], None, 0.1)  # after an event: nothing to extrapolate
    # s = 1.0 now, 1.1 one step (0.1) ago: over twice the next step (0.2) the line reaches 0.8 > 0
    assert not p.snapshot_before(0, 0.0, 0.1, [1.0], [1.1], 0.1)
    # s = 1.0 now, 1.6 before: the line reaches 1.0 - 1.2 = -0.2 < 0: a crossing is predicted
    assert p.snapshot_before(0, 0.0, 0.1, [1.0], [1.6], 0.1)
    assert p.snapshot_before(0, 0.0, 0.1, [0.0], [0.5], 0.1)  # exactly 0 now: save
    assert isinstance(policy("predict", k, locating=False), Checkpoint)  # Discard retry only
    assert isinstance(policy("predict", k, locating=True), Predict)


# ---------------------------------------------------------------------------------- event location
class LineStepper:
    """A 'system' whose state is its time: s(t) = f(t); the five operations of the contract."""

    def __init__(self, f, t0):
        self.f, self.t0, self.t = f, t0, t0
        self.trials = 0

    def rollback(self):
        self.t = self.t0

    def step_all(self, t, h):
        assert t == self.t  # every trial starts at the snapshot
        self.t = t + h
        self.trials += 1

    def exchange(self):
        pass

    def read_s(self):
        return [self.f(self.t)]

    def left_row(self, t):
        return [t]


@pytest.mark.parametrize("f, root", [(lambda t: t - 1 / 3, 1 / 3),
                                     (lambda t: (t - 0.1) * (t + 0.1) - 0.05, math.sqrt(0.06))])
def test_locate_brackets_the_root_to_the_tolerance(f, root):
    """The right end b of the final bracket: 0 <= b - root <= tol (the root of the closed form)."""
    tol = 1e-12
    st = LineStepper(f, 0.0)
    b, h, left, s_b, hits = locate(st, 0.0, 1.0, [f(0.0)], [f(1.0)], [0], tol)
    assert 0.0 <= b - root <= tol and s_b[0] >= 0.0 and hits == [0] and left == [b] and 0.0 + h == b
    assert st.trials < 60  # superlinear, far below a bisection to 1e-12 from 1 s (40 halvings + the final step)


def test_crossed_respects_the_direction_and_a_start_at_zero():
    assert crossed(1.0, -1.0, 0) and crossed(1.0, 0.0, -1) and not crossed(1.0, -1.0, +1)
    assert crossed(-1.0, 1.0, +1) and not crossed(-1.0, 1.0, -1)
    assert not crossed(0.0, 1.0, 0)  # a start at exactly 0 is no crossing


def test_exact_step_lands_on_the_target():
    for t, t_end in ((0.1, 0.3), (1e6 + 0.1, 1e6 + 0.7), (0.0, 1e-300)):
        assert t + exact_step(t, t_end) == t_end
