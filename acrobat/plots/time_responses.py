"""Fig. 6 of the paper: the time responses of a motion, the series solid, the closed form dashed.

:func:`time_responses_data` computes what is drawn (numpy only); :func:`plot_time_responses`
draws it.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from controller import Solution

from .canvas import COLOURS, Picture, figure, mark_events, pi_ticks, save_png, style, title
from .series import TIME_KEYS, canonical_state_of, checked_columns

__all__ = ["TimeResponses", "time_responses_data", "plot_time_responses"]


@dataclass(frozen=True)
class TimeResponses:
    """What Fig. 6 draws: the series' ``columns`` (``time, psi, theta, u``) and its canonical state
    ``x1, x2`` (6); the closed form's curves ``reference`` (``name -> (t, y)``: ``x1, x2, psi,
    theta`` on ``reference_time``, ``u`` as the arcs' step curve; empty without a solution)."""

    columns: dict[str, np.ndarray]
    x1: np.ndarray
    x2: np.ndarray
    reference_time: np.ndarray
    reference: dict[str, tuple[np.ndarray, np.ndarray]]


def time_responses_data(series: Mapping[str, Any], solution: Solution | None) -> TimeResponses:
    """The data of Fig. 6: the series checked, x (6) against ``solution``'s target, and the closed
    form sampled on 800 times over the series plus its switching instants and ``T``."""
    cols = checked_columns(series, TIME_KEYS, "plot_time_responses")
    t = cols["time"]
    x1, x2 = canonical_state_of(series, solution)
    reference: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    tt = np.linspace(t[0], t[-1], 800)
    if solution is not None:
        tt = np.union1d(tt, [s for s in (*solution.switch_times, solution.T) if t[0] < s < t[-1]])
        rx1, rx2 = solution.canonical_state(tt)
        rpsi, rtheta = solution.state(tt)
        reference.update(x1=(tt, rx1), x2=(tt, rx2), psi=(tt, np.asarray(rpsi)), theta=(tt, np.asarray(rtheta)))
        reference["u"] = arc_steps(solution, float(t[-1]))
    return TimeResponses(cols, x1, x2, tt, reference)


def arc_steps(solution: Solution, t_last: float) -> tuple[np.ndarray, np.ndarray]:
    """The exact control of the arcs as a step curve (``steps-post``) to ``t_last``."""
    ts = [a.t_start for a in solution.arcs] or [0.0]
    us = [a.u for a in solution.arcs] or [0.0]
    ts.append(solution.T)
    us.append(0.0)
    if t_last > solution.T:
        ts.append(t_last)
        us.append(0.0)
    return np.asarray(ts, dtype=float), np.asarray(us, dtype=float)



def plot_time_responses(series: Mapping[str, Any], solution: Solution | None, path, *, dpi: int = 150,
                        size: tuple[float, float] = (7.0, 7.2)) -> Picture:
    """Fig. 6: (a) the canonical state x (6), (b) the posture q = (psi, theta), (c) the control u.

    The series is drawn solid, the closed form of ``solution`` dashed over it; switching instants
    are dotted vertical lines, the arrival ``T`` dash-dotted. Returns the reference curves in
    ``Picture.data`` (``x1, x2, psi, theta, u``) as drawn.
    """
    d = time_responses_data(series, solution)
    cols, t, x1, x2, tt, data = d.columns, d.columns["time"], d.x1, d.x2, d.reference_time, dict(d.reference)
    with style():
        fig = figure(*size)
        axes = fig.subplots(3, 1, sharex=True, height_ratios=[3, 3, 1.6])
        ax_x, ax_q, ax_u = axes

        # (a) x coordinate
        ax_x.axhline(0.0, color="#999999", lw=0.7, zorder=1)
        ax_x.plot(t, x1, color=COLOURS["x1"], label=r"$x_1 = \psi - \psi_r$")
        ax_x.plot(t, x2, color=COLOURS["x2"], label=r"$x_2 = \theta + w(\psi) - \theta_r - w(\psi_r)$")
        if solution is not None:
            ax_x.plot(tt, data["x1"][1], color=COLOURS["x1"], ls=(0, (4, 3)), lw=1.1, alpha=0.9)
            ax_x.plot(tt, data["x2"][1], color=COLOURS["x2"], ls=(0, (4, 3)), lw=1.1, alpha=0.9)
            for i, (ts, xs) in enumerate(zip(solution.switch_times, solution.switch_x)):
                ax_x.plot([ts, ts], [xs[0], xs[1]], "o", ms=4.5, mfc="white", mec="#333333", zorder=5,
                          label="switch states (closed form)" if i == 0 else None)
        mark_events(ax_x, solution, label=True)
        lo, hi = float(min(np.min(x1), np.min(x2), 0.0)), float(max(np.max(x1), np.max(x2), 0.0))
        pi_ticks(ax_x.yaxis, lo, hi)
        ax_x.set_ylabel("canonical state $x$ (rad)")
        ax_x.set_title("(a) $x$ coordinates (6)", loc="left")
        handles, _ = ax_x.get_legend_handles_labels()
        if solution is not None:
            from matplotlib.lines import Line2D

            handles.append(Line2D([], [], color="#555555", ls=(0, (4, 3)), lw=1.1, label="dashed: closed form"))
        ax_x.legend(handles=handles, loc="best", ncols=2)

        # (b) q coordinate
        ax_q.plot(t, cols["psi"], color=COLOURS["psi"], label=r"$\psi$ (joint)")
        ax_q.plot(t, cols["theta"], color=COLOURS["theta"], label=r"$\theta$ (body)")
        if solution is not None:
            ax_q.plot(tt, data["psi"][1], color=COLOURS["psi"], ls=(0, (4, 3)), lw=1.1)
            ax_q.plot(tt, data["theta"][1], color=COLOURS["theta"], ls=(0, (4, 3)), lw=1.1)
            ax_q.plot([solution.T, solution.T], solution.q_target, "*", ms=9, color="#333333", zorder=5,
                      label=r"target $q_r$ at $T$")
        mark_events(ax_q, solution, label=False)
        lo = float(min(np.min(cols["psi"]), np.min(cols["theta"])))
        hi = float(max(np.max(cols["psi"]), np.max(cols["theta"])))
        pi_ticks(ax_q.yaxis, lo, hi)
        ax_q.set_ylabel("posture $q$ (rad)")
        ax_q.set_title("(b) $q$ coordinates", loc="left")
        ax_q.legend(loc="best")

        # (c) control
        ax_u.plot(t, cols["u"], drawstyle="steps-post", color=COLOURS["u"], label=r"$u = \dot\psi$")
        if solution is not None:
            su, uu = data["u"]
            ax_u.plot(su, uu, drawstyle="steps-post", color="#D55E00", ls=(0, (4, 3)), lw=1.1,
                      label="closed form")
            um = solution.canonical.u_max
            ax_u.set_ylim(-1.35 * um, 1.35 * um)
            ax_u.set_yticks([-um, 0.0, um])
        mark_events(ax_u, solution, label=False)
        ax_u.set_ylabel("$u$ (rad/s)")
        ax_u.set_xlabel("time $t$ (s)")
        ax_u.set_title("(c) control", loc="left")
        ax_u.legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), ncols=2, frameon=False, borderaxespad=0.1)
        ax_u.set_xlim(t[0], t[-1] + 0.02 * (t[-1] - t[0]))
        fig.suptitle(title(solution, "Time responses (Fig. 6)", wrap=True))
        return save_png(fig, path, dpi, data)

