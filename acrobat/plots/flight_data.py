"""The data of the flight pictures (Fig. 7): which recorded postures are drawn, and where.

Postures are taken from recorded samples, never interpolated, so the link lengths stay exact.
numpy only; :mod:`acrobat.plots.flight` draws what these functions choose.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from controller import Solution
from controller.body import ParameterError

from .series import GEOMETRY_KEYS, checked_columns

__all__ = ["Flight", "Strobe", "flight_of", "sample_indices", "check_count", "animation_data", "strobe_data"]


@dataclass(frozen=True)
class Flight:
    """A series' flight: ``geometry`` (``time`` and the positions of :data:`GEOMETRY_KEYS`, m),
    its control ``u`` (rad/s) and ``phase`` if the series has them, and ``limits`` (x_lo, x_hi,
    y_lo, y_hi) of everything drawn, padded (m)."""

    geometry: dict[str, np.ndarray]
    u: np.ndarray | None
    phase: np.ndarray | None
    limits: tuple[float, float, float, float]

    @property
    def time(self) -> np.ndarray:
        return self.geometry["time"]


def flight_of(series: Mapping[str, Any], what: str) -> Flight:
    """The flight of ``series`` (``what`` names the picture in a refusal)."""
    g = checked_columns(series, ("time",) + GEOMETRY_KEYS, what)
    u = np.asarray(series["u"], dtype=float).reshape(-1) if "u" in series else None
    ph = np.asarray(series["phase"]).reshape(-1) if "phase" in series else None
    return Flight(g, u, ph, _limits(g))


def _limits(g: dict[str, np.ndarray], pad: float = 0.25) -> tuple[float, float, float, float]:
    xs = np.concatenate([g[k] for k in GEOMETRY_KEYS if k.endswith("_x")])
    ys = np.concatenate([g[k] for k in GEOMETRY_KEYS if k.endswith("_y")])
    return float(xs.min() - pad), float(xs.max() + pad), float(ys.min() - pad), float(ys.max() + pad)


def sample_indices(t: np.ndarray, count: int) -> np.ndarray:
    """Indices of the samples nearest to ``count`` evenly spaced times on ``[t0, t_end]``."""
    want = np.linspace(t[0], t[-1], count)
    idx = np.searchsorted(t, want)
    idx = np.clip(idx, 1, len(t) - 1)
    left = t[idx - 1]
    right = t[idx]
    return np.where(np.abs(want - left) <= np.abs(right - want), idx - 1, idx)


def check_count(name: str, value, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ParameterError(name, value, f"must be an integer >= {low}")
    return int(value)


def animation_data(series: Mapping[str, Any], frames: int) -> tuple[Flight, np.ndarray]:
    """The flight and the sample index of each of ``frames`` (>= 2) frames, evenly spaced in time."""
    frames = check_count("frames", frames, 2)
    flight = flight_of(series, "animate_diver")
    return flight, sample_indices(flight.time, frames)


@dataclass(frozen=True)
class Strobe:
    """The postures of the strobe picture: ``chosen`` sample indices in time order, ``special`` the
    ones nearest a switching instant; panel (b)'s grid of ``nrows`` x ``ncols`` square cells
    ``cell`` m wide (a posture about its CM fits in one)."""

    flight: Flight
    chosen: list[int]
    special: set[int]
    cell: float
    ncols: int
    nrows: int


def strobe_data(series: Mapping[str, Any], count: int, solution: Solution | None) -> Strobe:
    """``count`` (>= 1) evenly spaced postures plus those nearest ``solution``'s switching instants,
    and the grid of panel (b): near 4:3 with the fewest empty cells."""
    count = check_count("count", count, 1)
    flight = flight_of(series, "strobe_diver")
    g, t = flight.geometry, flight.time
    base = sample_indices(t, count) if count > 1 else np.array([0])
    special: set[int] = set()
    if solution is not None:
        for ts in solution.switch_times:
            special.add(int(np.argmin(np.abs(t - ts))))
    chosen = sorted(set(int(j) for j in base) | special)
    # reach of a posture about its CM: the largest link end distance, for the grid of panel (b)
    reach = 0.0
    for k in ("joint", "body_end", "leg_end"):
        reach = max(reach, float(np.max(np.hypot(g[k + "_x"] - g["cm_x"], g[k + "_y"] - g["cm_y"]))))
    cell = 2.0 * reach * 1.08
    n_cells = len(chosen)
    choices = range(1, min(n_cells, 6) + 1) if n_cells <= 6 else range(3, 7)
    ncols = min(choices, key=lambda k: ((-n_cells) % k, abs(k / math.ceil(n_cells / k) - 1.3)))
    nrows = math.ceil(n_cells / ncols)
    return Strobe(flight, chosen, special, cell, ncols, nrows)
