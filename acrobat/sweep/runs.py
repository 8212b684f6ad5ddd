"""The runs of a sweep: run id -> varied values -> problem, the same wherever and whenever it is made.

Run ``r`` of a sweep with ``S`` samples is sample ``r % S`` of point ``r // S`` of the product of
the ``[[case]]`` tables (the slowest factor, when there are any) and the lists and grids (the last
one written varies fastest, as :func:`itertools.product`). Its draws
are a function of ``(seed, sample, draw index)`` alone: a counter-based generator (SplitMix64 of
the three, 53 bits to a uniform in (0, 1); a normal by the inverse of its distribution function,
``scipy.special.ndtri``). So a row is the same whichever worker makes it, in whichever chunk, in
whichever order, after any resume; and every point of the grids sees the same draws of sample
``s`` (common random numbers: a difference between two steps or two modes is not noise of the
draws).
"""
from __future__ import annotations

import copy
from typing import Any

import numpy as np

from ..problem import Problem, ProblemError, problem_from_document
from .spec import SCENARIO, SweepSpec, apply_value, case_value, column_kind, _vary_key

_NUMPY = {"float": np.float64, "int": np.int64, "bool": np.bool_, "pair": np.float64}

__all__ = ["varied_columns", "run_problem", "run_values", "uniforms"]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)


def _mix(z: np.ndarray) -> np.ndarray:
    """SplitMix64's finalizer (Steele, Lea, Flood 2014), elementwise on uint64 (wrapping)."""
    with np.errstate(over="ignore"):
        z = (z ^ (z >> np.uint64(30))) * _M1
        z = (z ^ (z >> np.uint64(27))) * _M2
        return z ^ (z >> np.uint64(31))


def uniforms(seed: int, samples: np.ndarray, index: int) -> np.ndarray:
    """Uniforms in (0, 1), one per sample index, for draw ``index`` of a sweep seeded ``seed``."""
    s = np.asarray(samples, dtype=np.uint64)
    with np.errstate(over="ignore"):
        key = _mix(np.uint64(seed) * _GOLDEN + np.uint64(index + 1))
        bits = _mix(key ^ _mix(s * _GOLDEN + np.uint64(0x632BE59BD9B4E019)))
    return ((bits >> np.uint64(11)).astype(np.float64) + 0.5) * 2.0**-53


def varied_columns(spec: SweepSpec, start: int, stop: int) -> dict[str, Any]:
    """The varied values of runs ``start .. stop - 1``, by name: numpy arrays for numbers, lists
    otherwise (strings, booleans, pairs given whole)."""
    from scipy.special import ndtri

    runs = np.arange(start, stop, dtype=np.int64)
    combo, sample = np.divmod(runs, spec.samples)
    columns: dict[str, Any] = {}
    factors = ([len(spec.cases)] if spec.cases else []) + [len(a.values) for a in spec.axes]
    picks = list(np.unravel_index(combo, tuple(factors))) if factors else []
    if spec.cases:
        pick = picks.pop(0)
        columns[SCENARIO] = [spec.cases[i].name for i in pick]
        for name in spec.names:
            if any(name in c.values for c in spec.cases):
                per_case = [case_value(spec, c, name) for c in spec.cases]
                kind = column_kind(name)
                if kind in _NUMPY:
                    columns[name] = np.asarray(per_case, dtype=_NUMPY[kind])[pick]
                else:
                    columns[name] = [per_case[i] for i in pick]
    if spec.axes:
        for axis, pick in zip(spec.axes, picks):
            kind = column_kind(axis.name)
            if kind in _NUMPY:
                columns[axis.name] = np.asarray(axis.values, dtype=_NUMPY[kind])[pick]
            else:
                columns[axis.name] = [axis.values[i] for i in pick]
    for draw in spec.draws:
        u = uniforms(spec.seed, sample, draw.index)
        if draw.kind == "normal":
            columns[draw.name] = draw.a + draw.b * ndtri(u)
        else:
            columns[draw.name] = draw.a + (draw.b - draw.a) * u
    return {name: columns[name] for name in spec.columns}


def run_values(spec: SweepSpec, run: int) -> dict[str, Any]:
    """The varied values of one run, as plain Python values."""
    cols = varied_columns(spec, run, run + 1)
    return {k: _plain(v[0]) for k, v in cols.items()}


def _plain(value):
    if isinstance(value, np.ndarray):
        return [float(x) for x in value]
    return value.item() if isinstance(value, np.generic) else value


def run_document(spec: SweepSpec, values: dict[str, Any]) -> dict:
    """The problem document of a run: the base with the run's values in place (of its case's
    columns, the ones the case sets: the others hold the base value, left as the base has it)."""
    doc = copy.deepcopy(spec.base)
    case = spec.case_named(values[SCENARIO]) if spec.cases and SCENARIO in values else None
    for name, value in values.items():
        if name == SCENARIO:
            continue
        if case is not None and name not in case.values and any(name in c.values for c in spec.cases):
            continue
        section, key, index = _vary_key(name, value)
        apply_value(doc, section, key, index, _plain(value))
    return doc


def run_problem(spec: SweepSpec, values: dict[str, Any]) -> Problem:
    """The checked :class:`Problem` of a run (ProblemError: the run's values are out of range)."""
    return problem_from_document(run_document(spec, values))


def problem_toml(doc: dict) -> str:
    """A problem document as problem-file TOML (the sections in the schema's order)."""
    from ..problem import SCHEMA, _show

    lines = []
    for section in SCHEMA:
        table = doc.get(section)
        if table is None:
            continue
        lines.append(f"[{section}]")
        for key, value in table.items():
            lines.append(f"{key} = {_show(list(value) if isinstance(value, tuple) else value)}")
        lines.append("")
    return "\n".join(lines)


__all__ += ["run_document", "problem_toml", "ProblemError"]
