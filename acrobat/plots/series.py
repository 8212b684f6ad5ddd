"""A motion as a *series*: the data every picture draws, from a closed-form solution or a results table.

No matplotlib here: these functions make and check plain numpy arrays (see :mod:`acrobat.plots` for
the keys and their units).
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from controller import Solution
from controller.body import Body, ParameterError

__all__ = ["SERIES_KEYS", "GEOMETRY_KEYS", "TIME_KEYS", "TABLE_PREFIXES", "series_from_solution", "series_from_table",
           "checked_columns", "canonical_state_of"]

#: Every key a series may carry (see :mod:`acrobat.plots` for units).
SERIES_KEYS = (
    "time", "psi", "theta", "u", "x1", "x2", "phase",
    "cm_x", "cm_y", "joint_x", "joint_y", "body_end_x", "body_end_y", "leg_end_x", "leg_end_y",
)
#: The positions the flight pictures need.
GEOMETRY_KEYS = ("cm_x", "cm_y", "joint_x", "joint_y", "body_end_x", "body_end_y", "leg_end_x", "leg_end_y")
#: The columns the time pictures need.
TIME_KEYS = ("time", "psi", "theta", "u")
#: Prefixes tried by :func:`series_from_table` when a column is not found under its bare name.
TABLE_PREFIXES = ("", "plant.", "controller.")


def series_from_solution(
    solution: Solution,
    body: Body | None = None,
    v0: tuple[float, float] = (1.5, 1.8),
    n: int = 400,
    *,
    t_end: float | None = None,
    cm0: tuple[float, float] = (0.0, 0.0),
    gravity: float = 9.81,
) -> dict[str, np.ndarray]:
    """The series of the closed-form motion: ``n`` times evenly on ``[0, t_end]`` (default ``T``)
    plus the switching instants, so the corners of ``u`` and ``x`` are sampled exactly.

    ``q = solution.state(t)`` and ``x = solution.canonical_state(t)`` (6) are exact; ``u`` and
    ``phase`` come from the arcs. The flight is ballistic from ``cm0`` (m) with the CM's take-off
    velocity ``v0 = (V_X, V_Y)`` (m/s; the paper's 1.5, 1.8 of III-B) under ``gravity`` (m/s^2).
    ``body`` defaults to the solution's own.
    """
    from plant.geometry import pose

    body = solution.canonical.body if body is None else body
    if not isinstance(body, Body):
        raise ParameterError("body", body, "must be a controller.Body")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
        raise ParameterError("n", n, "must be an integer >= 2 (samples)")
    t_end = solution.T if t_end is None else float(t_end)
    if not (math.isfinite(t_end) and t_end > 0.0):
        raise ParameterError("t_end", t_end, "must be a finite time > 0 (s)")
    t = np.linspace(0.0, t_end, int(n))
    inside = [ts for ts in (*solution.switch_times, solution.T) if 0.0 < ts < t_end]
    t = np.union1d(t, np.asarray(inside, dtype=float))
    psi, theta = solution.state(t)
    x1, x2 = solution.canonical_state(t)
    u = np.array([solution.control(float(ti)) for ti in t])
    phase = np.array([int(solution.phase(float(ti))) for ti in t])
    pts = pose(t, (psi, theta), body, x0=cm0[0], y0=cm0[1], vx0=v0[0], vy0=v0[1], gravity=gravity)
    return {
        "time": t, "psi": np.asarray(psi, dtype=float), "theta": np.asarray(theta, dtype=float),
        "u": u, "x1": x1, "x2": x2, "phase": phase,
        "cm_x": pts.cm[0], "cm_y": pts.cm[1], "joint_x": pts.joint[0], "joint_y": pts.joint[1],
        "body_end_x": pts.body_end[0], "body_end_y": pts.body_end[1],
        "leg_end_x": pts.leg_end[0], "leg_end_y": pts.leg_end[1],
    }


def series_from_table(table: Any, columns: Mapping[str, str] | None = None,
                      prefixes: Iterable[str] = TABLE_PREFIXES) -> dict[str, np.ndarray]:
    """A series from a results table (numpy structured array, dict of arrays, ...).

    ``columns`` maps series keys to the table's column names (e.g. ``{"u": "controller.u"}``);
    other keys are looked up as ``prefix + key`` for each of ``prefixes`` (``key``, ``plant.key``,
    ``controller.key``), and left out if absent. ``time`` must be found.
    """
    names = _table_names(table)
    columns = dict(columns or {})
    unknown = sorted(set(columns) - set(SERIES_KEYS))
    if unknown:
        raise ParameterError("columns", unknown[0], f"not a series key; allowed {', '.join(SERIES_KEYS)}")
    out: dict[str, np.ndarray] = {}
    for key in SERIES_KEYS:
        if key in columns:
            if columns[key] not in names:
                raise ParameterError(f"columns[{key!r}]", columns[key], f"no such column; the table has {', '.join(names)}")
            out[key] = np.asarray(table[columns[key]], dtype=float)
            continue
        for prefix in prefixes:
            if prefix + key in names:
                out[key] = np.asarray(table[prefix + key], dtype=float)
                break
    if "time" not in out:
        raise ParameterError("table", "no time column", f"needs `time` (or columns={{'time': ...}}); has {', '.join(names)}")
    return out


def _table_names(table: Any) -> list[str]:
    dtype_names = getattr(getattr(table, "dtype", None), "names", None)
    if dtype_names:
        return list(dtype_names)
    if isinstance(table, Mapping):
        return [str(k) for k in table.keys()]
    raise ParameterError("table", type(table).__name__, "must be a numpy structured array or a mapping of columns")


def checked_columns(series: Mapping[str, Any], keys: Iterable[str], what: str) -> dict[str, np.ndarray]:
    """The named columns as float arrays of one length; one-line error naming what is missing."""
    keys = tuple(keys)
    missing = [k for k in keys if k not in series]
    if missing:
        raise ParameterError("series", f"missing {', '.join(missing)}", f"{what} needs keys {', '.join(keys)}")
    cols = {k: np.asarray(series[k], dtype=float).reshape(-1) for k in keys}
    n = len(cols[keys[0]])
    for k, v in cols.items():
        if len(v) != n:
            raise ParameterError(f"series[{k!r}]", f"{len(v)} samples", f"must have as many samples as `{keys[0]}` ({n})")
    if n < 2:
        raise ParameterError("series", f"{n} samples", "needs at least 2 samples")
    t = cols.get("time")
    if t is not None and not np.all(np.diff(t) >= 0.0):
        raise ParameterError("series['time']", "not increasing", "must be non-decreasing (s)")
    return cols


def canonical_state_of(series: Mapping[str, Any], solution: Solution | None) -> tuple[np.ndarray, np.ndarray]:
    """x of (6): against the solution's target (``q_target``, 2 k pi shift included) when given,
    else the series' own ``x1, x2``. (The plant's ``x2`` refers to the unshifted ``theta_r``.)"""
    if solution is not None:
        cols = checked_columns(series, ("psi", "theta"), "the canonical state (6)")
        x1, x2 = solution.canonical.x_from_q(cols["psi"], cols["theta"])
        return np.asarray(x1, dtype=float), np.asarray(x2, dtype=float)
    cols = checked_columns(series, ("x1", "x2"), "the canonical state without a solution")
    return cols["x1"], cols["x2"]

