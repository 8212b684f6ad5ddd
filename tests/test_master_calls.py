"""The master's FMI calls per communication step for the acrobat pair (its speed is mostly these:
pythonfmu's C++ layer costs ~1.3 us a call, bench/bench_cosim.py).

Reference count: 2 fmi2DoStep, one plant fmi2GetReal (its feedthrough outputs psi_dot, theta_dot,
angular_momentum in the same call, re-read only when its input u was set), one controller
fmi2SetReal (psi, theta), one controller fmi2GetReal and one fmi2GetInteger (phase): 6, plus one
plant fmi2SetReal and re-read on the few steps where u changes.
"""
from __future__ import annotations

import collections

import pytest

import cosim.fmu as cosim_fmu
from acrobat.problem import diver_problem
from acrobat.simulation import simulate_problem
from fmu_fixtures import built_fmus  # noqa: F401  (fixture)


@pytest.fixture(scope="module")
def fmus(built_fmus):  # noqa: F811
    return built_fmus


@pytest.mark.parametrize("mode", ["schedule", "feedback"])
def test_six_fmi_calls_per_step_for_the_pair(fmus, monkeypatch, mode):
    calls = collections.Counter()

    def counted(fn, name):
        def call(*args):
            calls[name] += 1
            return fn(*args)
        return call

    getter, setter = cosim_fmu.Unit.getter, cosim_fmu.Unit.setter
    monkeypatch.setattr(cosim_fmu.Unit, "getter", lambda self, kind, vrs: (
        (lambda g: (counted(g[0], f"get{kind}"),) + tuple(g[1:]))(getter(self, kind, vrs))))
    monkeypatch.setattr(cosim_fmu.Unit, "setter", lambda self, kind, vrs: (
        (lambda s: (counted(s[0], f"set{kind}"),) + tuple(s[1:]))(setter(self, kind, vrs))))
    monkeypatch.setattr(cosim_fmu.Unit, "do_step_fn", property(lambda self: counted(self._fn["fmi2DoStep"], "doStep")))
    run = simulate_problem(diver_problem(), fmus, step=1e-3, master="fixed", mode=mode, stop_time=5.0)
    steps = run.result.steps
    per_step = sum(calls.values()) / steps
    assert calls["doStep"] == 2 * steps
    assert 6.0 <= per_step < 6.05, {k: v / steps for k, v in calls.items()}
