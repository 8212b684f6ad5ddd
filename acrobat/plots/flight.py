"""Fig. 7 of the paper, the flight: an animated GIF (:func:`animate_diver`) and a two-panel strobe
picture (:func:`strobe_diver`). What is drawn is chosen in :mod:`acrobat.plots.flight_data`.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from controller import Phase, Solution
from controller.body import ParameterError

from .canvas import COLOURS, Picture, complete_or_nothing, figure, image_size, save_png, style, title
from .flight_data import animation_data, check_count, strobe_data

__all__ = ["animate_diver", "strobe_diver"]


def animate_diver(series: Mapping[str, Any], path, fps: float = 15.0, *, frames: int = 50,
                  solution: Solution | None = None, dpi: int = 90, size: tuple[float, float] | None = None) -> Picture:
    """Fig. 7 as an animated GIF: the body and the leg as thick segments, the joint as a dot, the
    CM on its ballistic parabola (whole path thin, flown part solid), time, u and phase written.

    ``frames`` postures are taken from the samples nearest to evenly spaced times over the series;
    ``fps`` frames per second. Written with ``matplotlib.animation.PillowWriter``.
    """
    from matplotlib.animation import PillowWriter

    frames = check_count("frames", frames, 2)
    fps = float(fps)
    if not (math.isfinite(fps) and fps > 0.0):
        raise ParameterError("fps", fps, "must be a finite number > 0 (frames per second)")
    flight, idx = animation_data(series, frames)
    g, t, u, ph = flight.geometry, flight.time, flight.u, flight.phase
    xlo, xhi, ylo, yhi = flight.limits
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if size is None:  # the axes fit the flight at equal aspect
        aspect = (xhi - xlo) / (yhi - ylo)
        size = (min(max(3.8, 5.6 * aspect), 10.0) + 1.0, 6.8)
    with style():
        fig = figure(*size)
        ax = fig.subplots()
        ax.set_aspect("equal")
        ax.set_xlim(xlo, xhi)
        ax.set_ylim(ylo, yhi)
        ax.set_xlabel("horizontal position (m)")
        ax.set_ylabel("height (m)")
        ax.set_title(title(solution, "Flight (Fig. 7)", wrap=True), fontsize=9)
        ax.plot(g["cm_x"], g["cm_y"], color=COLOURS["cm"], lw=0.8, ls=(0, (3, 3)), alpha=0.7, label="CM path (ballistic)")
        trail, = ax.plot([], [], color=COLOURS["cm"], lw=1.4)
        body, = ax.plot([], [], color=COLOURS["body"], lw=7, solid_capstyle="round", label="body")
        leg, = ax.plot([], [], color=COLOURS["leg"], lw=7, solid_capstyle="round", label="leg")
        joint, = ax.plot([], [], "o", color=COLOURS["joint"], ms=7, zorder=5, label="joint")
        cm, = ax.plot([], [], "P", color=COLOURS["cm"], mec="white", ms=8, zorder=6, label="CM")
        text = ax.text(0.03, 0.03, "", transform=ax.transAxes, fontsize=8.5, family="monospace",
                       bbox=dict(boxstyle="round,pad=0.3", fc="white", ec="#bbbbbb", alpha=0.9))
        ax.legend(loc="upper right", fontsize=7.5)
        ghost_every = max(1, frames // 8)  # a faint posture left behind every few frames (strobe)
        writer = PillowWriter(fps=fps)
        with complete_or_nothing(path) as tmp, writer.saving(fig, str(tmp), dpi):
            for n, i in enumerate(idx):
                if n and n % ghost_every == 0:
                    j = idx[n - 1]
                    _posture(ax, g, j, alpha=0.12, lw=4.0, zorder=2)
                body.set_data([g["joint_x"][i], g["body_end_x"][i]], [g["joint_y"][i], g["body_end_y"][i]])
                leg.set_data([g["joint_x"][i], g["leg_end_x"][i]], [g["joint_y"][i], g["leg_end_y"][i]])
                joint.set_data([g["joint_x"][i]], [g["joint_y"][i]])
                cm.set_data([g["cm_x"][i]], [g["cm_y"][i]])
                trail.set_data(g["cm_x"][: i + 1], g["cm_y"][: i + 1])
                lines = [f"t = {t[i]:6.3f} s"]
                if u is not None:
                    lines.append(f"u = {u[i]:+6.2f} rad/s")
                if ph is not None:
                    lines.append(f"phase: {_phase_name(ph[i])}")
                text.set_text("\n".join(lines))
                writer.grab_frame()
                if n == 0:  # nothing that sizes the layout changes between frames: keep the first
                    fig.set_layout_engine("none")  # frame's, instead of solving it again each frame
    w, h = image_size(path)
    return Picture(path, w, h, len(idx), {})


def _phase_name(value) -> str:
    try:
        return Phase(int(value)).name.replace("_", " ").lower()
    except ValueError:
        return str(value)


def _posture(ax, g, i, dx=0.0, dy=0.0, *, alpha=1.0, lw=4.5, highlight=False, zorder=3) -> None:
    """Body and leg of sample ``i`` as thick segments (shifted by ``dx, dy``), the joint as a dot."""
    jx, jy = g["joint_x"][i] + dx, g["joint_y"][i] + dy
    bx, by = g["body_end_x"][i] + dx, g["body_end_y"][i] + dy
    lx, ly = g["leg_end_x"][i] + dx, g["leg_end_y"][i] + dy
    if highlight:
        for ex, ey in ((bx, by), (lx, ly)):
            ax.plot([jx, ex], [jy, ey], color=COLOURS["cm"], lw=lw + 3.0, solid_capstyle="round", zorder=zorder - 0.5)
    ax.plot([jx, bx], [jy, by], color=COLOURS["body"], lw=lw, alpha=alpha, solid_capstyle="round", zorder=zorder)
    ax.plot([jx, lx], [jy, ly], color=COLOURS["leg"], lw=lw, alpha=alpha, solid_capstyle="round", zorder=zorder)
    ax.plot([jx], [jy], "o", color=COLOURS["joint"], ms=lw * 0.95, alpha=alpha, zorder=zorder + 0.5)


def strobe_diver(series: Mapping[str, Any], path, *, count: int = 12, solution: Solution | None = None,
                 dpi: int = 150) -> Picture:
    """Fig. 7 as one picture, two panels for the same ``count`` evenly spaced instants (numbered):

    (a) the postures overlaid along the real flight (earlier ones fainter) on the CM's ballistic
    parabola; (b) the same postures about their CM, in reading order, with time and control, so
    that the folding (``psi -> +-pi``) and the somersault can be read where (a) overlaps. The
    samples nearest the switching instants of ``solution`` are added and outlined in red.
    """
    from matplotlib.lines import Line2D

    strobe = strobe_data(series, count, solution)
    g, t, u = strobe.flight.geometry, strobe.flight.time, strobe.flight.u
    chosen, special, cell, ncols, nrows = strobe.chosen, strobe.special, strobe.cell, strobe.ncols, strobe.nrows
    xlo, xhi, ylo, yhi = strobe.flight.limits
    with style():
        # size the figure to the two equal-aspect panels, so no band of white is left over
        aspect_a = (xhi - xlo + 0.8) / (yhi - ylo)
        aspect_b = ncols / nrows
        h = min(6.2, (11.6 - 1.4) / (aspect_a + aspect_b))
        fig = figure(h * (aspect_a + aspect_b) + 1.4, h + 1.5)
        ax, bx = fig.subplots(1, 2, width_ratios=[aspect_a, aspect_b])
        # (a) flight
        ax.set_aspect("equal")
        ax.plot(g["cm_x"], g["cm_y"], color=COLOURS["cm"], lw=0.9, ls=(0, (3, 3)), zorder=1)
        for n, i in enumerate(chosen):
            frac = (t[i] - t[0]) / max(t[-1] - t[0], 1e-12)
            _posture(ax, g, i, alpha=0.3 + 0.7 * frac, lw=4.0, highlight=i in special)
            ax.plot([g["cm_x"][i]], [g["cm_y"][i]], "P", color=COLOURS["cm"], ms=5, mec="white", mew=0.5, zorder=5)
            side = 1 if n % 2 == 0 else -1
            ax.annotate(f"{n + 1}", (g["cm_x"][i], g["cm_y"][i]), xytext=(side * 30, 0),
                        textcoords="offset points", fontsize=7.5, ha="center", va="center",
                        color=COLOURS["cm"] if i in special else "#333333",
                        bbox=dict(boxstyle="circle,pad=0.15", fc="white", ec="#bbbbbb", lw=0.5),
                        arrowprops=dict(arrowstyle="-", color="#bbbbbb", lw=0.5), zorder=6)
        ax.set_xlim(xlo - 0.4, xhi + 0.4)
        ax.set_ylim(ylo, yhi)
        ax.set_xlabel("horizontal position (m)")
        ax.set_ylabel("height (m)")
        ax.set_title("(a) in flight", loc="left")
        # (b) posture sequence about the CM
        bx.set_aspect("equal")
        for n, i in enumerate(chosen):
            r, col = divmod(n, ncols)
            cx, cy = (col + 0.5) * cell, -(r + 0.5) * cell
            _posture(bx, g, i, cx - g["cm_x"][i], cy - g["cm_y"][i], lw=5.0, highlight=i in special)
            bx.plot([cx], [cy], "P", color=COLOURS["cm"], ms=6, mec="white", mew=0.6, zorder=5)
            label = f"{n + 1}:  t = {t[i]:.3f} s"
            if u is not None:
                label += f"\nu = {u[i]:+.2f} rad/s"
            bx.text(cx - 0.47 * cell, cy + 0.47 * cell, label, fontsize=7.5, va="top", ha="left",
                    color=COLOURS["cm"] if i in special else "#333333")
        for r in range(1, nrows):
            bx.axhline(-r * cell, color="#dddddd", lw=0.6)
        for col in range(1, ncols):
            bx.axvline(col * cell, color="#dddddd", lw=0.6)
        bx.set_xlim(0.0, ncols * cell)
        bx.set_ylim(-nrows * cell, 0.0)
        bx.set_xticks([])
        bx.set_yticks([])
        bx.grid(False)
        bx.set_title(f"(b) the same postures about the CM (each cell {cell:.2f} m wide)", loc="left")
        handles = [Line2D([], [], color=COLOURS["body"], lw=4.5, label="body"),
                   Line2D([], [], color=COLOURS["leg"], lw=4.5, label="leg"),
                   Line2D([], [], marker="o", ls="", color=COLOURS["joint"], label="joint"),
                   Line2D([], [], marker="P", ls="", color=COLOURS["cm"], mec="white", label="CM"),
                   Line2D([], [], color=COLOURS["cm"], lw=0.9, ls=(0, (3, 3)), label="CM path (ballistic)")]
        if special:
            handles.append(Line2D([], [], color=COLOURS["cm"], lw=7.0, label="at a switching instant"))
        fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=8)
        fig.suptitle(title(solution, "Postures in flight (Fig. 7)", wrap=h * (aspect_a + aspect_b) < 8.0))
        return save_png(fig, path, dpi, {"cm_path": (g["cm_x"], g["cm_y"]),
                                          "instants": (t[chosen], np.arange(1, len(chosen) + 1, dtype=float))})
