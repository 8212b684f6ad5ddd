"""numpy for the array paths of this package, imported on their first use.

The scalar law (Python floats in, floats out: :func:`~controller.law.solve`,
:class:`~controller.feedback.FeedbackLaw`, :class:`~controller.canonical.Canonical` and
:class:`~controller.body.Inertia` on floats) runs on :mod:`math` alone, so the controller FMU,
which bundles this package, needs a stock CPython and nothing else. numpy is imported only when
arrays are passed (batch solves, trajectories sampled at many times, the plant's flow, plots).
"""
from __future__ import annotations

__all__ = ["numpy"]

_NUMPY = None


def numpy():
    """The numpy module (imported at the first call)."""
    global _NUMPY
    if _NUMPY is None:
        import numpy as np  # noqa: PLC0415  (never imported by the scalar paths)

        _NUMPY = np
    return _NUMPY
