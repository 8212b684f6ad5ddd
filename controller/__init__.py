"""The closed-form time-optimal posture control of a two-link acrobat (Mita, Hyon, Nam 2001).

Pure numerics: no FMI, no files, no plots. The scalar law runs on :mod:`math` alone (the controller
FMU needs no numpy); array paths import numpy on first use. The FMUs, the master, the tests and a
user's notebook all call this package.
"""
from .body import DIVER, Body, Inertia, ParameterError
from .canonical import Canonical
from .law import Arc, Phase, Plan, Solution, plan, solve

__all__ = ["Body", "DIVER", "Inertia", "ParameterError", "Canonical", "Arc", "Phase", "Plan", "Solution", "plan", "solve"]
from .batch import CASES, BatchSolution, solve_batch  # noqa: E402
from .feedback import Decision, FeedbackLaw  # noqa: E402
from . import example, noise  # noqa: E402  (the paper's example: every default; the sensor-noise model)

__all__ += ["CASES", "BatchSolution", "solve_batch", "Decision", "FeedbackLaw", "example", "noise"]
