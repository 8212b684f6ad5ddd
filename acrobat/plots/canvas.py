"""The canvas every picture is drawn on: one look, a pyplot-free Agg figure, a file written whole.

matplotlib is imported inside the functions (the ``plot`` extra), so importing this module loads
no matplotlib.
"""
from __future__ import annotations

import contextlib
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from controller import Solution

__all__ = ["COLOURS", "STYLE", "Picture", "figure", "style", "complete_or_nothing", "save_png", "image_size",
           "pi_ticks", "title", "mark_events"]

PI = math.pi
#: colours (colour-blind safe, Okabe-Ito) by what they draw
COLOURS = {
    "x1": "#0072B2", "x2": "#D55E00", "psi": "#009E73", "theta": "#CC79A7", "u": "#000000",
    "body": "#0072B2", "leg": "#E69F00", "joint": "#000000", "cm": "#D55E00",
    "line_I": "#D55E00", "line_II": "#0072B2", "singular": "#555555", "boundary": "#009E73",
    "switch": "#777777", "traj": "#000000",
}
#: one look for every picture (matplotlib rc parameters)
STYLE = {
    "font.family": "serif",
    "font.size": 9.5,
    "axes.titlesize": 10,
    "axes.labelsize": 9.5,
    "legend.fontsize": 8,
    "legend.framealpha": 0.9,
    "xtick.direction": "in",
    "ytick.direction": "in",
    "xtick.top": True,
    "ytick.right": True,
    "axes.grid": True,
    "grid.color": "#e4e4e4",
    "grid.linewidth": 0.6,
    "lines.linewidth": 1.6,
    "savefig.facecolor": "white",
    "figure.facecolor": "white",
    "hatch.color": "#8fb0d3",
    "hatch.linewidth": 0.5,
}


@dataclass(frozen=True)
class Picture:
    """What a plotting function wrote: ``path``, ``width`` x ``height`` in pixels, ``frames``
    (1 for a PNG) and ``data``: the drawn reference curves as ``name -> (x, y)`` arrays."""

    path: Path
    width: int
    height: int
    frames: int = 1
    data: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)



def figure(width_in: float, height_in: float):
    """A pyplot-free figure on an Agg canvas (no display, no global state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def style():
    import matplotlib

    return matplotlib.rc_context(STYLE)


@contextlib.contextmanager
def complete_or_nothing(path: Path):
    """Yield a temporary name next to ``path``; renamed to ``path`` only when the block completes
    (a half-written picture never appears under the final name; the old file stays until then)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.part{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.remove(tmp)


def save_png(fig, path, dpi: int, data=None) -> Picture:
    path = Path(path)
    with complete_or_nothing(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    w, h = image_size(path)
    return Picture(path, w, h, 1, dict(data or {}))


def image_size(path: Path) -> tuple[int, int]:
    from PIL import Image  # a dependency of matplotlib

    with Image.open(path) as im:
        return int(im.size[0]), int(im.size[1])


def pi_ticks(axis, lo: float, hi: float, max_ticks: int = 9) -> None:
    """Ticks at multiples of pi/2, pi, 2 pi, ... labelled with pi, at most ``max_ticks``."""
    from matplotlib.ticker import FuncFormatter, MultipleLocator

    span = max(hi - lo, 1e-9)
    step = PI / 2
    while span / step > max_ticks:
        step *= 2
    axis.set_major_locator(MultipleLocator(step))

    def fmt(v, _pos):
        k = round(2 * v / PI)
        if abs(2 * v / PI - k) > 1e-6:
            return f"{v:.3g}"
        if k == 0:
            return "0"
        if k % 2:
            return ("\u2212" if k < 0 else "") + (f"{abs(k)}\u03c0/2" if abs(k) != 1 else "\u03c0/2")
        m = k // 2
        return {1: "\u03c0", -1: "\u2212\u03c0"}.get(m, f"{m}\u03c0".replace("-", "\u2212"))

    axis.set_major_formatter(FuncFormatter(fmt))


def title(solution: Solution | None, what: str, wrap: bool = False) -> str:
    """``what: case X, T = ..., switch(es) at t = ...`` (``wrap``: case and times on a second line)."""
    sep = "\n" if wrap else " "
    if solution is None:
        return what
    sw = ", ".join(f"{t:.4f}" for t in solution.switch_times)
    sw_txt = {0: "no switch", 1: f"switch at t = {sw} s"}.get(len(solution.switch_times), f"switches at t = {sw} s")
    shift = f", target \u03b8 shifted by {solution.k_shift}\u00b72\u03c0" if solution.k_shift else ""
    return f"{what}:{sep}case {solution.case}, T = {solution.T:.4f} s, {sw_txt}{shift}"


def mark_events(ax, solution: Solution | None, label: bool) -> None:
    if solution is None:
        return
    for i, ts in enumerate(solution.switch_times):
        ax.axvline(ts, color=COLOURS["switch"], lw=0.9, ls=":", zorder=1,
                   label="switch instants" if (label and i == 0) else None)
    ax.axvline(solution.T, color=COLOURS["switch"], lw=0.9, ls="-.", zorder=1, label="arrival T" if label else None)

