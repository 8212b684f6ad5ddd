"""Figs. 3-5 of the paper: the phase plane of the canonical form (5), its switching and singular
lines, the basic region and the optimal time over a net of states.

:func:`phase_plane_data` computes what is drawn (numpy and :func:`controller.solve_batch`, no
matplotlib); :func:`plot_phase_plane` draws it.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from controller import Canonical, Solution, solve_batch
from controller.body import ParameterError

from .canvas import COLOURS, Picture, figure, pi_ticks, save_png, style, title
from .series import canonical_state_of

__all__ = ["PhasePlane", "phase_plane_data", "plot_phase_plane"]

PI = math.pi
Curve = tuple[np.ndarray, np.ndarray]


@dataclass(frozen=True)
class PhasePlane:
    """What Figs. 3-5 draw for one solution, in canonical coordinates x (6), rad.

    ``trajectory``: the closed form's (x1, x2); ``series``: the series' (x1, x2) or (None, None);
    ``line_I, line_II``: the bold parts of the switching lines (24), (22); ``basic_edge``: the lower
    edge of the basic region; ``window``: (x1_lo, x1_hi, x2_lo, x2_hi) of the plot; ``net_x1,
    net_x2``: the ``grid`` x ``grid`` net of states, with ``reachable`` (no 2 pi shift), ``basic``
    (one switch, no singular arc) and ``net_T`` (optimal time, s) over it; ``data``: the curves
    returned in ``Picture.data``.
    """

    canonical: Canonical
    trajectory: Curve
    series: tuple[np.ndarray | None, np.ndarray | None]
    line_I: Curve
    line_II: Curve
    basic_edge: Curve
    window: tuple[float, float, float, float]
    net_x1: np.ndarray
    net_x2: np.ndarray
    reachable: np.ndarray
    basic: np.ndarray
    net_T: np.ndarray
    data: dict[str, Curve]


def phase_plane_data(series: Mapping[str, Any] | None, solution: Solution, *, grid: int = 241) -> PhasePlane:
    """The data of Figs. 3-5 for ``solution``'s target (see :func:`plot_phase_plane`): the lines,
    the plot window, and :func:`controller.solve_batch` over a ``grid`` x ``grid`` net of states."""
    if not isinstance(solution, Solution):
        raise ParameterError("solution", type(solution).__name__, "must be a controller.Solution (the phase plane is drawn for its target)")
    c = solution.canonical
    um = c.u_max
    T = solution.T
    tt = np.linspace(0.0, T, 600)
    tt = np.union1d(tt, list(solution.switch_times))
    rx1, rx2 = solution.canonical_state(tt)
    if series is not None:
        sx1, sx2 = canonical_state_of(series, solution)
    else:
        sx1 = sx2 = None

    x1a = np.linspace(0.0, c.x1_max, 300)
    x1b = np.linspace(c.x1_min, 0.0, 300)
    lineI = (x1a, np.asarray(c.line_I(x1a), dtype=float))
    lineII = (x1b, np.asarray(c.line_II(x1b), dtype=float))
    # the basic region's lower edge (bold in Figs. 4-5): the u = +u_max manifold (22) into the end
    # of line I on the singular line x1_max (case A side, x1 > -2 psi_r) and the u = -u_max manifold
    # (24) into the end of line II on x1_min (case B side); they meet on x1 = -2 psi_r (Theorem 1-3)
    split = min(max(-2.0 * c.psi_r, c.x1_min), c.x1_max)
    xb_B = np.linspace(c.x1_min, split, 200)
    xb_A = np.linspace(split, c.x1_max, 200)
    edge = (np.concatenate([xb_B, xb_A]),
            np.concatenate([(2.0 * c.g(c.x1_min) - c.g(xb_B)) / um, (c.g(xb_A) - 2.0 * c.g(c.x1_max)) / um]))
    data = {"line_I": lineI, "line_II": lineII, "basic_edge": edge, "trajectory": (rx1, rx2),
            "switch_points": (np.array([x[0] for x in solution.switch_x]), np.array([x[1] for x in solution.switch_x]))}

    # plot window: the basic strip in x1, in x2 everything drawn plus margins
    pad1 = 0.08 * (c.x1_max - c.x1_min)
    xlo, xhi = c.x1_min - pad1, c.x1_max + pad1
    ys = [rx2, lineI[1], lineII[1], [0.0], edge[1]]
    if sx2 is not None:
        ys.append(sx2)
    ylo = float(min(np.min(y) for y in ys))
    yhi = float(max(np.max(y) for y in ys))
    span = max(yhi - ylo, 1.0)
    ylo, yhi = ylo - 0.18 * span, yhi + 0.12 * span

    # the regions, from the vectorized law over a net of canonical states
    gx1 = np.linspace(c.x1_min, c.x1_max, grid)
    gx2 = np.linspace(ylo, yhi, grid)
    X1, X2 = np.meshgrid(gx1, gx2)
    psi, theta = c.q_from_x(X1, X2)
    psi = np.clip(psi, -(PI - c.fold_margin), PI - c.fold_margin)  # the net's edge sits on the fold, up to rounding
    batch = solve_batch(c.body, c.P0, um, psi, theta, (c.psi_r, c.theta_t), fold_margin=c.fold_margin)
    reach = batch.k_shift == 0
    basic = batch.basic_region
    data["basic_region"] = (X1[basic], X2[basic])
    return PhasePlane(c, (rx1, rx2), (sx1, sx2), lineI, lineII, edge, (xlo, xhi, ylo, yhi), X1, X2, reach, basic,
                      batch.T, data)


def plot_phase_plane(series: Mapping[str, Any] | None, solution: Solution, path, *, t_map: bool = True,
                     grid: int = 241, dpi: int = 150) -> Picture:
    """Figs. 3-5: the x1-x2 plane of the canonical form (5) for ``solution``'s target.

    Drawn: switching line I, ``x2 = -g(x1)/u_max`` (24) on ``[0, x1_max]``, and II,
    ``x2 = g(x1)/u_max`` (22) on ``[x1_min, 0]`` (bold; their extensions thin); the singular lines
    ``x1 = x1_max, x1_min`` (``psi = +-pi``, Theorem 1-2; ``+-(pi - a)`` with Remark 1); the
    boundary ``x1 = -2 psi_r`` of cases A and B (Theorem 1-3); the basic region (one switch, no
    singular arc) and the part reached through a singular arc, shaded, both from
    :func:`controller.solve_batch` over a ``grid`` x ``grid`` net of canonical states; the
    trajectory of the series (solid) and of the closed form (dashed) with the switch points.
    With ``t_map`` a second panel maps the optimal time T over the reachable states.
    ``series`` may be None (only the closed form is drawn). ``Picture.data`` holds
    ``line_I, line_II`` (bold parts), ``trajectory`` (closed form) and ``switch_points``.
    """
    d = phase_plane_data(series, solution, grid=grid)
    c, lineI, lineII, edge, rx1, rx2, sx1, sx2 = d.canonical, d.line_I, d.line_II, d.basic_edge, *d.trajectory, *d.series
    xlo, xhi = d.window[:2]
    X1, X2, reach, basic, data = d.net_x1, d.net_x2, d.reachable, d.basic, dict(d.data)
    with style():
        ncols = 2 if t_map else 1
        fig = figure(6.2 * ncols + 0.4, 6.6)
        axes = fig.subplots(1, ncols, squeeze=False)[0]
        ax = axes[0]
        ax.contourf(X1, X2, reach.astype(float), levels=[0.5, 1.5], colors=["#fbe3c8"], zorder=0)
        ax.contourf(X1, X2, basic.astype(float), levels=[0.5, 1.5], colors=["#c6dbef"], zorder=0)
        ax.contourf(X1, X2, basic.astype(float), levels=[0.5, 1.5], colors="none", hatches=["////"], zorder=0)
        from matplotlib.patches import Patch

        handles = [Patch(facecolor="#c6dbef", hatch="////", edgecolor="#6a8fb5", label="basic region (one switch)"),
                   Patch(facecolor="#fbe3c8", label="reached via singular arc")]
        ax.plot(*edge, color="#333333", lw=1.6, label="edge of the basic region")
        _draw_plane(ax, c, lineI, lineII, xlo, xhi)
        handles += _draw_trajectories(ax, solution, rx1, rx2, sx1, sx2)
        _plane_axes(ax, d.window)
        ax.set_title("Switching lines, singular lines and the basic region (Figs. 3-5)", loc="left")
        ax.legend(handles=ax.get_legend_handles_labels()[0] + handles, loc="upper center",
                  bbox_to_anchor=(0.5, -0.11), ncols=3, fontsize=7.5)

        if t_map:
            ax2 = axes[1]
            Tm = np.where(reach, d.net_T, np.nan)
            levels = np.linspace(0.0, float(np.nanmax(Tm)), 15)
            cf = ax2.contourf(X1, X2, Tm, levels=levels, cmap="viridis", zorder=0)
            ax2.contour(X1, X2, Tm, levels=levels, colors="white", linewidths=0.35, alpha=0.6, zorder=0)
            cb = fig.colorbar(cf, ax=ax2, shrink=0.9)
            cb.set_label("optimal time $T$ (s)")
            ax2.contour(X1, X2, basic.astype(float), levels=[0.5], colors="white", linewidths=1.2, linestyles="--")
            _draw_plane(ax2, c, lineI, lineII, xlo, xhi, light=True)
            _draw_trajectories(ax2, solution, rx1, rx2, sx1, sx2, light=True)
            _plane_axes(ax2, d.window)
            ax2.set_title("Optimal time from each state (white dashes: basic region)", loc="left")
        extra = f"; $\\psi_r$ = {c.psi_r:.4g} rad" + (f", Remark 1: a = {c.fold_margin:.4g} rad" if c.fold_margin else "")
        fig.suptitle(title(solution, "Phase plane") + extra if t_map
                     else title(solution, "Phase plane", wrap=True) + "\n" + extra[2:])
        return save_png(fig, path, dpi, data)


def _plane_axes(ax, window) -> None:
    """The x1-x2 window, its pi ticks and the axis labels."""
    xlo, xhi, ylo, yhi = window
    ax.set_xlim(xlo, xhi)
    ax.set_ylim(ylo, yhi)
    pi_ticks(ax.xaxis, xlo, xhi)
    pi_ticks(ax.yaxis, ylo, yhi)
    ax.set_xlabel(r"$x_1 = \psi - \psi_r$ (rad)")
    ax.set_ylabel(r"$x_2$ (rad)")


def _draw_plane(ax, c, lineI, lineII, xlo, xhi, light: bool = False) -> None:
    um = c.u_max
    col_I = "white" if light else COLOURS["line_I"]
    col_II = "white" if light else COLOURS["line_II"]
    ext_I = np.linspace(c.x1_min, 0.0, 200)
    ext_II = np.linspace(0.0, c.x1_max, 200)
    ax.plot(ext_I, c.line_I(ext_I), color=col_I, lw=0.7, ls="--", alpha=0.8)
    ax.plot(ext_II, c.line_II(ext_II), color=col_II, lw=0.7, ls="--", alpha=0.8)
    ax.plot(*lineI, color=col_I, lw=2.4, label=None if light else r"line I: $x_2 = -g(x_1)/u_m$, $u = -u_m$")
    ax.plot(*lineII, color=col_II, lw=2.4, label=None if light else r"line II: $x_2 = g(x_1)/u_m$, $u = +u_m$")
    sing = "white" if light else COLOURS["singular"]
    for edge, name in ((c.x1_max, r"$\psi = +\pi$"), (c.x1_min, r"$\psi = -\pi$")):
        if c.fold_margin:
            name = name.replace(r"\pi", r"(\pi - a)")
        ax.axvline(edge, color=sing, lw=1.4, ls="-", alpha=0.9)
        if not light:
            ax.annotate(name + " (singular)", (edge, 1.0), xycoords=("data", "axes fraction"),
                        xytext=(-3 if edge > 0 else 3, -4), textcoords="offset points", rotation=90,
                        ha="right" if edge > 0 else "left", va="top", fontsize=8, color=sing)
    bnd = -2.0 * c.psi_r
    if xlo < bnd < xhi:
        ax.axvline(bnd, color="white" if light else COLOURS["boundary"], lw=1.1, ls=(0, (6, 2, 1, 2)),
                   label=None if light else r"case A/B boundary $x_1 = -2\psi_r$")
    ax.axhline(0.0, color="#999999" if not light else "white", lw=0.6, alpha=0.7)
    ax.plot([0.0], [0.0], marker="*", ms=12, color="gold" if light else "#333333", zorder=6,
            label=None if light else "target (origin)")


def _draw_trajectories(ax, solution, rx1, rx2, sx1, sx2, light: bool = False) -> list:
    from matplotlib.lines import Line2D

    c_lo, c_hi = solution.canonical.x1_min, solution.canonical.x1_max
    handles = []
    col = "white" if light else COLOURS["traj"]
    if sx1 is not None:
        ax.plot(sx1, sx2, color=col, lw=2.0, zorder=4)
        handles.append(Line2D([], [], color=COLOURS["traj"], lw=2.0, label="trajectory (series)"))
    ax.plot(rx1, rx2, color="#CC79A7", lw=1.3, ls=(0, (4, 2)), zorder=5)
    handles.append(Line2D([], [], color="#CC79A7", lw=1.3, ls=(0, (4, 2)), label="closed form"))
    ax.plot([solution.x0[0]], [solution.x0[1]], "o", ms=6, color=col, mec="black", zorder=6)
    handles.append(Line2D([], [], marker="o", ls="", ms=6, color=COLOURS["traj"], label="$x(0)$"))
    for i, (ts, xs) in enumerate(zip(solution.switch_times, solution.switch_x)):
        ax.plot([xs[0]], [xs[1]], "D", ms=6, mfc="#F0E442", mec="black", zorder=7)
        if not light:
            x_lo, x_hi = c_lo, c_hi
            right = xs[0] > 0.5 * (x_lo + x_hi)  # label towards the middle of the plane
            others = [o[1] for j, o in enumerate(solution.switch_x) if j != i]
            dy = 6 if others and xs[1] > others[0] else -6  # away from the other end of a singular arc
            ax.annotate(f"$t_{i + 1}$ = {ts:.4f} s\n$x$ = ({xs[0]:.4f}, {xs[1]:.4f})", (xs[0], xs[1]),
                        xytext=(-12 if right else 12, dy), textcoords="offset points", fontsize=7.5,
                        va="top" if dy < 0 else "bottom", ha="right" if right else "left",
                        bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="#bbbbbb", alpha=0.9), zorder=8)
    if solution.switch_times:
        handles.append(Line2D([], [], marker="D", ls="", ms=6, mfc="#F0E442", mec="black", label="switch points"))
    return handles

