"""Pictures of a solved or simulated motion (Mita, Hyon, Nam 2001, Figs. 3-7), as files.

matplotlib is imported inside the functions (``Agg`` canvas, no pyplot, no display), so the rest of
:mod:`acrobat` imports without it; it is the ``plot`` extra of the package.

The input of every picture is a *series*: a mapping from the names below to equally long 1-D
arrays over the samples of one motion (a dict, or any object with ``__getitem__``/``__contains__``
such as the result of :func:`series_from_table`).

==============  ======  ================================================================
key             unit    meaning
==============  ======  ================================================================
``time``        s       time since take-off, increasing
``psi``         rad     joint angle (3), leg relative to body
``theta``       rad     absolute angle of the body (3), continuous
``u``           rad/s   joint rate = the control, held from one sample to the next
``x1, x2``      rad     canonical coordinates (6) (optional: recomputed from psi, theta)
``phase``       --      :class:`controller.Phase` as an integer (optional)
``cm_x, cm_y``  m       CM of the whole robot (ballistic)
``joint_x/_y``  m       the joint between body and leg
``body_end_*``  m       far end of the drawn body (``2 L`` from the joint)
``leg_end_*``   m       far end of the drawn leg (``2 l`` from the joint)
==============  ======  ================================================================

The time pictures need ``time, psi, theta, u``; the flight pictures ``time`` and the ten
positions. ``solution`` is the closed-form :class:`controller.Solution` (section III) whose curves
are drawn dashed over the series as the reference.

Every function returns a :class:`Picture`: the path written, the image size in pixels, the number
of frames (1 for a PNG) and the plotted data of the reference curves by name (for checks).
"""
from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from controller import Phase, Solution, solve_batch
from controller.body import Body, ParameterError

__all__ = [
    "Picture",
    "SERIES_KEYS",
    "GEOMETRY_KEYS",
    "series_from_solution",
    "series_from_table",
    "plot_time_responses",
    "plot_phase_plane",
    "animate_diver",
    "strobe_diver",
]

PI = math.pi
#: Every key a series may carry (see the module docstring for units).
SERIES_KEYS = (
    "time", "psi", "theta", "u", "x1", "x2", "phase",
    "cm_x", "cm_y", "joint_x", "joint_y", "body_end_x", "body_end_y", "leg_end_x", "leg_end_y",
)
#: The positions the flight pictures need.
GEOMETRY_KEYS = ("cm_x", "cm_y", "joint_x", "joint_y", "body_end_x", "body_end_y", "leg_end_x", "leg_end_y")
_TIME_KEYS = ("time", "psi", "theta", "u")
#: Prefixes tried by :func:`series_from_table` when a column is not found under its bare name.
TABLE_PREFIXES = ("", "plant.", "controller.")

# colours (colour-blind safe, Okabe-Ito) and one look for every picture
_C = {
    "x1": "#0072B2", "x2": "#D55E00", "psi": "#009E73", "theta": "#CC79A7", "u": "#000000",
    "body": "#0072B2", "leg": "#E69F00", "joint": "#000000", "cm": "#D55E00",
    "line_I": "#D55E00", "line_II": "#0072B2", "singular": "#555555", "boundary": "#009E73",
    "switch": "#777777", "traj": "#000000",
}
_RC = {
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


# --- series ----------------------------------------------------------------------------------------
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


def _columns(series: Mapping[str, Any], keys: Iterable[str], what: str) -> dict[str, np.ndarray]:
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


def _canonical_of(series: Mapping[str, Any], solution: Solution | None) -> tuple[np.ndarray, np.ndarray]:
    """x of (6): against the solution's target (``q_target``, 2 k pi shift included) when given,
    else the series' own ``x1, x2``. (The plant's ``x2`` refers to the unshifted ``theta_r``.)"""
    if solution is not None:
        cols = _columns(series, ("psi", "theta"), "the canonical state (6)")
        x1, x2 = solution.canonical.x_from_q(cols["psi"], cols["theta"])
        return np.asarray(x1, dtype=float), np.asarray(x2, dtype=float)
    cols = _columns(series, ("x1", "x2"), "the canonical state without a solution")
    return cols["x1"], cols["x2"]


# --- matplotlib helpers ----------------------------------------------------------------------------
def _figure(width_in: float, height_in: float):
    """A pyplot-free figure on an Agg canvas (no display, no global state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _rc():
    import matplotlib

    return matplotlib.rc_context(_RC)


@contextlib.contextmanager
def _complete_or_nothing(path: Path):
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


def _save_png(fig, path, dpi: int, data=None) -> Picture:
    path = Path(path)
    with _complete_or_nothing(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    w, h = _image_size(path)
    return Picture(path, w, h, 1, dict(data or {}))


def _image_size(path: Path) -> tuple[int, int]:
    from PIL import Image  # a dependency of matplotlib

    with Image.open(path) as im:
        return int(im.size[0]), int(im.size[1])


def _pi_ticks(axis, lo: float, hi: float, max_ticks: int = 9) -> None:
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


def _title(solution: Solution | None, what: str, wrap: bool = False) -> str:
    """``what: case X, T = ..., switch(es) at t = ...`` (``wrap``: case and times on a second line)."""
    sep = "\n" if wrap else " "
    if solution is None:
        return what
    sw = ", ".join(f"{t:.4f}" for t in solution.switch_times)
    sw_txt = {0: "no switch", 1: f"switch at t = {sw} s"}.get(len(solution.switch_times), f"switches at t = {sw} s")
    shift = f", target \u03b8 shifted by {solution.k_shift}\u00b72\u03c0" if solution.k_shift else ""
    return f"{what}:{sep}case {solution.case}, T = {solution.T:.4f} s, {sw_txt}{shift}"


def _arc_steps(solution: Solution, t_last: float) -> tuple[np.ndarray, np.ndarray]:
    """The exact control of the arcs as a step curve (``steps-post``) to ``t_last``."""
    ts = [a.t_start for a in solution.arcs] or [0.0]
    us = [a.u for a in solution.arcs] or [0.0]
    ts.append(solution.T)
    us.append(0.0)
    if t_last > solution.T:
        ts.append(t_last)
        us.append(0.0)
    return np.asarray(ts, dtype=float), np.asarray(us, dtype=float)


def _mark_events(ax, solution: Solution | None, label: bool) -> None:
    if solution is None:
        return
    for i, ts in enumerate(solution.switch_times):
        ax.axvline(ts, color=_C["switch"], lw=0.9, ls=":", zorder=1,
                   label="switch instants" if (label and i == 0) else None)
    ax.axvline(solution.T, color=_C["switch"], lw=0.9, ls="-.", zorder=1, label="arrival T" if label else None)


# --- Fig. 6: time responses -------------------------------------------------------------------------
def plot_time_responses(series: Mapping[str, Any], solution: Solution | None, path, *, dpi: int = 150,
                        size: tuple[float, float] = (7.0, 7.2)) -> Picture:
    """Fig. 6: (a) the canonical state x (6), (b) the posture q = (psi, theta), (c) the control u.

    The series is drawn solid, the closed form of ``solution`` dashed over it; switching instants
    are dotted vertical lines, the arrival ``T`` dash-dotted. Returns the reference curves in
    ``Picture.data`` (``x1, x2, psi, theta, u``) as drawn.
    """
    cols = _columns(series, _TIME_KEYS, "plot_time_responses")
    t = cols["time"]
    x1, x2 = _canonical_of(series, solution)
    data: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    with _rc():
        fig = _figure(*size)
        axes = fig.subplots(3, 1, sharex=True, height_ratios=[3, 3, 1.6])
        ax_x, ax_q, ax_u = axes
        tt = np.linspace(t[0], t[-1], 800)
        if solution is not None:
            tt = np.union1d(tt, [s for s in (*solution.switch_times, solution.T) if t[0] < s < t[-1]])
            rx1, rx2 = solution.canonical_state(tt)
            rpsi, rtheta = solution.state(tt)
            data.update(x1=(tt, rx1), x2=(tt, rx2), psi=(tt, np.asarray(rpsi)), theta=(tt, np.asarray(rtheta)))

        # (a) x coordinate
        ax_x.axhline(0.0, color="#999999", lw=0.7, zorder=1)
        ax_x.plot(t, x1, color=_C["x1"], label=r"$x_1 = \psi - \psi_r$")
        ax_x.plot(t, x2, color=_C["x2"], label=r"$x_2 = \theta + w(\psi) - \theta_r - w(\psi_r)$")
        if solution is not None:
            ax_x.plot(tt, data["x1"][1], color=_C["x1"], ls=(0, (4, 3)), lw=1.1, alpha=0.9)
            ax_x.plot(tt, data["x2"][1], color=_C["x2"], ls=(0, (4, 3)), lw=1.1, alpha=0.9)
            for i, (ts, xs) in enumerate(zip(solution.switch_times, solution.switch_x)):
                ax_x.plot([ts, ts], [xs[0], xs[1]], "o", ms=4.5, mfc="white", mec="#333333", zorder=5,
                          label="switch states (closed form)" if i == 0 else None)
        _mark_events(ax_x, solution, label=True)
        lo, hi = float(min(np.min(x1), np.min(x2), 0.0)), float(max(np.max(x1), np.max(x2), 0.0))
        _pi_ticks(ax_x.yaxis, lo, hi)
        ax_x.set_ylabel("canonical state $x$ (rad)")
        ax_x.set_title("(a) $x$ coordinates (6)", loc="left")
        handles, _ = ax_x.get_legend_handles_labels()
        if solution is not None:
            from matplotlib.lines import Line2D

            handles.append(Line2D([], [], color="#555555", ls=(0, (4, 3)), lw=1.1, label="dashed: closed form"))
        ax_x.legend(handles=handles, loc="best", ncols=2)

        # (b) q coordinate
        ax_q.plot(t, cols["psi"], color=_C["psi"], label=r"$\psi$ (joint)")
        ax_q.plot(t, cols["theta"], color=_C["theta"], label=r"$\theta$ (body)")
        if solution is not None:
            ax_q.plot(tt, data["psi"][1], color=_C["psi"], ls=(0, (4, 3)), lw=1.1)
            ax_q.plot(tt, data["theta"][1], color=_C["theta"], ls=(0, (4, 3)), lw=1.1)
            ax_q.plot([solution.T, solution.T], solution.q_target, "*", ms=9, color="#333333", zorder=5,
                      label=r"target $q_r$ at $T$")
        _mark_events(ax_q, solution, label=False)
        lo = float(min(np.min(cols["psi"]), np.min(cols["theta"])))
        hi = float(max(np.max(cols["psi"]), np.max(cols["theta"])))
        _pi_ticks(ax_q.yaxis, lo, hi)
        ax_q.set_ylabel("posture $q$ (rad)")
        ax_q.set_title("(b) $q$ coordinates", loc="left")
        ax_q.legend(loc="best")

        # (c) control
        ax_u.plot(t, cols["u"], drawstyle="steps-post", color=_C["u"], label=r"$u = \dot\psi$")
        if solution is not None:
            su, uu = _arc_steps(solution, float(t[-1]))
            data["u"] = (su, uu)
            ax_u.plot(su, uu, drawstyle="steps-post", color="#D55E00", ls=(0, (4, 3)), lw=1.1,
                      label="closed form")
            um = solution.canonical.u_max
            ax_u.set_ylim(-1.35 * um, 1.35 * um)
            ax_u.set_yticks([-um, 0.0, um])
        _mark_events(ax_u, solution, label=False)
        ax_u.set_ylabel("$u$ (rad/s)")
        ax_u.set_xlabel("time $t$ (s)")
        ax_u.set_title("(c) control", loc="left")
        ax_u.legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), ncols=2, frameon=False, borderaxespad=0.1)
        ax_u.set_xlim(t[0], t[-1] + 0.02 * (t[-1] - t[0]))
        fig.suptitle(_title(solution, "Time responses (Fig. 6)", wrap=True))
        return _save_png(fig, path, dpi, data)


# --- Figs. 3-5: the phase plane ---------------------------------------------------------------------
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
    if not isinstance(solution, Solution):
        raise ParameterError("solution", type(solution).__name__, "must be a controller.Solution (the phase plane is drawn for its target)")
    c = solution.canonical
    um = c.u_max
    T = solution.T
    tt = np.linspace(0.0, T, 600)
    tt = np.union1d(tt, list(solution.switch_times))
    rx1, rx2 = solution.canonical_state(tt)
    if series is not None:
        sx1, sx2 = _canonical_of(series, solution)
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

    with _rc():
        ncols = 2 if t_map else 1
        fig = _figure(6.2 * ncols + 0.4, 6.6)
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
        ax.set_xlim(xlo, xhi)
        ax.set_ylim(ylo, yhi)
        _pi_ticks(ax.xaxis, xlo, xhi)
        _pi_ticks(ax.yaxis, ylo, yhi)
        ax.set_xlabel(r"$x_1 = \psi - \psi_r$ (rad)")
        ax.set_ylabel(r"$x_2$ (rad)")
        ax.set_title("Switching lines, singular lines and the basic region (Figs. 3-5)", loc="left")
        ax.legend(handles=ax.get_legend_handles_labels()[0] + handles, loc="upper center",
                  bbox_to_anchor=(0.5, -0.11), ncols=3, fontsize=7.5)

        if t_map:
            ax2 = axes[1]
            Tm = np.where(reach, batch.T, np.nan)
            levels = np.linspace(0.0, float(np.nanmax(Tm)), 15)
            cf = ax2.contourf(X1, X2, Tm, levels=levels, cmap="viridis", zorder=0)
            ax2.contour(X1, X2, Tm, levels=levels, colors="white", linewidths=0.35, alpha=0.6, zorder=0)
            cb = fig.colorbar(cf, ax=ax2, shrink=0.9)
            cb.set_label("optimal time $T$ (s)")
            ax2.contour(X1, X2, basic.astype(float), levels=[0.5], colors="white", linewidths=1.2, linestyles="--")
            _draw_plane(ax2, c, lineI, lineII, xlo, xhi, light=True)
            _draw_trajectories(ax2, solution, rx1, rx2, sx1, sx2, light=True)
            ax2.set_xlim(xlo, xhi)
            ax2.set_ylim(ylo, yhi)
            _pi_ticks(ax2.xaxis, xlo, xhi)
            _pi_ticks(ax2.yaxis, ylo, yhi)
            ax2.set_xlabel(r"$x_1 = \psi - \psi_r$ (rad)")
            ax2.set_ylabel(r"$x_2$ (rad)")
            ax2.set_title("Optimal time from each state (white dashes: basic region)", loc="left")
        extra = f"; $\\psi_r$ = {c.psi_r:.4g} rad" + (f", Remark 1: a = {c.fold_margin:.4g} rad" if c.fold_margin else "")
        fig.suptitle(_title(solution, "Phase plane") + extra if t_map
                     else _title(solution, "Phase plane", wrap=True) + "\n" + extra[2:])
        return _save_png(fig, path, dpi, data)


def _draw_plane(ax, c, lineI, lineII, xlo, xhi, light: bool = False) -> None:
    um = c.u_max
    col_I = "white" if light else _C["line_I"]
    col_II = "white" if light else _C["line_II"]
    ext_I = np.linspace(c.x1_min, 0.0, 200)
    ext_II = np.linspace(0.0, c.x1_max, 200)
    ax.plot(ext_I, c.line_I(ext_I), color=col_I, lw=0.7, ls="--", alpha=0.8)
    ax.plot(ext_II, c.line_II(ext_II), color=col_II, lw=0.7, ls="--", alpha=0.8)
    ax.plot(*lineI, color=col_I, lw=2.4, label=None if light else r"line I: $x_2 = -g(x_1)/u_m$, $u = -u_m$")
    ax.plot(*lineII, color=col_II, lw=2.4, label=None if light else r"line II: $x_2 = g(x_1)/u_m$, $u = +u_m$")
    sing = "white" if light else _C["singular"]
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
        ax.axvline(bnd, color="white" if light else _C["boundary"], lw=1.1, ls=(0, (6, 2, 1, 2)),
                   label=None if light else r"case A/B boundary $x_1 = -2\psi_r$")
    ax.axhline(0.0, color="#999999" if not light else "white", lw=0.6, alpha=0.7)
    ax.plot([0.0], [0.0], marker="*", ms=12, color="gold" if light else "#333333", zorder=6,
            label=None if light else "target (origin)")


def _draw_trajectories(ax, solution, rx1, rx2, sx1, sx2, light: bool = False) -> list:
    from matplotlib.lines import Line2D

    c_lo, c_hi = solution.canonical.x1_min, solution.canonical.x1_max
    handles = []
    col = "white" if light else _C["traj"]
    if sx1 is not None:
        ax.plot(sx1, sx2, color=col, lw=2.0, zorder=4)
        handles.append(Line2D([], [], color=_C["traj"], lw=2.0, label="trajectory (series)"))
    ax.plot(rx1, rx2, color="#CC79A7", lw=1.3, ls=(0, (4, 2)), zorder=5)
    handles.append(Line2D([], [], color="#CC79A7", lw=1.3, ls=(0, (4, 2)), label="closed form"))
    ax.plot([solution.x0[0]], [solution.x0[1]], "o", ms=6, color=col, mec="black", zorder=6)
    handles.append(Line2D([], [], marker="o", ls="", ms=6, color=_C["traj"], label="$x(0)$"))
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


# --- Fig. 7: the flight -----------------------------------------------------------------------------
def _flight(series: Mapping[str, Any], what: str) -> dict[str, np.ndarray]:
    return _columns(series, ("time",) + GEOMETRY_KEYS, what)


def _flight_limits(g: dict[str, np.ndarray], pad: float = 0.25) -> tuple[float, float, float, float]:
    xs = np.concatenate([g[k] for k in GEOMETRY_KEYS if k.endswith("_x")])
    ys = np.concatenate([g[k] for k in GEOMETRY_KEYS if k.endswith("_y")])
    return float(xs.min() - pad), float(xs.max() + pad), float(ys.min() - pad), float(ys.max() + pad)


def _sample_indices(t: np.ndarray, count: int) -> np.ndarray:
    """Indices of the samples nearest to ``count`` evenly spaced times on ``[t0, t_end]`` (postures
    are drawn from recorded samples, never interpolated, so link lengths stay exact)."""
    want = np.linspace(t[0], t[-1], count)
    idx = np.searchsorted(t, want)
    idx = np.clip(idx, 1, len(t) - 1)
    left = t[idx - 1]
    right = t[idx]
    return np.where(np.abs(want - left) <= np.abs(right - want), idx - 1, idx)


def _check_count(name: str, value, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ParameterError(name, value, f"must be an integer >= {low}")
    return int(value)


def animate_diver(series: Mapping[str, Any], path, fps: float = 15.0, *, frames: int = 50,
                  solution: Solution | None = None, dpi: int = 90, size: tuple[float, float] | None = None) -> Picture:
    """Fig. 7 as an animated GIF: the body and the leg as thick segments, the joint as a dot, the
    CM on its ballistic parabola (whole path thin, flown part solid), time, u and phase written.

    ``frames`` postures are taken from the samples nearest to evenly spaced times over the series;
    ``fps`` frames per second. Written with ``matplotlib.animation.PillowWriter``.
    """
    from matplotlib.animation import PillowWriter

    frames = _check_count("frames", frames, 2)
    fps = float(fps)
    if not (math.isfinite(fps) and fps > 0.0):
        raise ParameterError("fps", fps, "must be a finite number > 0 (frames per second)")
    g = _flight(series, "animate_diver")
    t = g["time"]
    u = np.asarray(series["u"], dtype=float).reshape(-1) if "u" in series else None
    ph = np.asarray(series["phase"]).reshape(-1) if "phase" in series else None
    idx = _sample_indices(t, frames)
    xlo, xhi, ylo, yhi = _flight_limits(g)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if size is None:  # the axes fit the flight at equal aspect
        aspect = (xhi - xlo) / (yhi - ylo)
        size = (min(max(3.8, 5.6 * aspect), 10.0) + 1.0, 6.8)
    with _rc():
        fig = _figure(*size)
        ax = fig.subplots()
        ax.set_aspect("equal")
        ax.set_xlim(xlo, xhi)
        ax.set_ylim(ylo, yhi)
        ax.set_xlabel("horizontal position (m)")
        ax.set_ylabel("height (m)")
        ax.set_title(_title(solution, "Flight (Fig. 7)", wrap=True), fontsize=9)
        ax.plot(g["cm_x"], g["cm_y"], color=_C["cm"], lw=0.8, ls=(0, (3, 3)), alpha=0.7, label="CM path (ballistic)")
        trail, = ax.plot([], [], color=_C["cm"], lw=1.4)
        body, = ax.plot([], [], color=_C["body"], lw=7, solid_capstyle="round", label="body")
        leg, = ax.plot([], [], color=_C["leg"], lw=7, solid_capstyle="round", label="leg")
        joint, = ax.plot([], [], "o", color=_C["joint"], ms=7, zorder=5, label="joint")
        cm, = ax.plot([], [], "P", color=_C["cm"], mec="white", ms=8, zorder=6, label="CM")
        text = ax.text(0.03, 0.03, "", transform=ax.transAxes, fontsize=8.5, family="monospace",
                       bbox=dict(boxstyle="round,pad=0.3", fc="white", ec="#bbbbbb", alpha=0.9))
        ax.legend(loc="upper right", fontsize=7.5)
        ghost_every = max(1, frames // 8)  # a faint posture left behind every few frames (strobe)
        writer = PillowWriter(fps=fps)
        with _complete_or_nothing(path) as tmp, writer.saving(fig, str(tmp), dpi):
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
    w, h = _image_size(path)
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
            ax.plot([jx, ex], [jy, ey], color=_C["cm"], lw=lw + 3.0, solid_capstyle="round", zorder=zorder - 0.5)
    ax.plot([jx, bx], [jy, by], color=_C["body"], lw=lw, alpha=alpha, solid_capstyle="round", zorder=zorder)
    ax.plot([jx, lx], [jy, ly], color=_C["leg"], lw=lw, alpha=alpha, solid_capstyle="round", zorder=zorder)
    ax.plot([jx], [jy], "o", color=_C["joint"], ms=lw * 0.95, alpha=alpha, zorder=zorder + 0.5)


def strobe_diver(series: Mapping[str, Any], path, *, count: int = 12, solution: Solution | None = None,
                 dpi: int = 150) -> Picture:
    """Fig. 7 as one picture, two panels for the same ``count`` evenly spaced instants (numbered):

    (a) the postures overlaid along the real flight (earlier ones fainter) on the CM's ballistic
    parabola; (b) the same postures about their CM, in reading order, with time and control, so
    that the folding (``psi -> +-pi``) and the somersault can be read where (a) overlaps. The
    samples nearest the switching instants of ``solution`` are added and outlined in red.
    """
    from matplotlib.lines import Line2D

    count = _check_count("count", count, 1)
    g = _flight(series, "strobe_diver")
    t = g["time"]
    u = np.asarray(series["u"], dtype=float).reshape(-1) if "u" in series else None
    base = _sample_indices(t, count) if count > 1 else np.array([0])
    special: set[int] = set()
    if solution is not None:
        for ts in solution.switch_times:
            special.add(int(np.argmin(np.abs(t - ts))))
    chosen = sorted(set(int(j) for j in base) | special)
    xlo, xhi, ylo, yhi = _flight_limits(g)
    # reach of a posture about its CM: the largest link end distance, for the grid of panel (b)
    reach = 0.0
    for k in ("joint", "body_end", "leg_end"):
        reach = max(reach, float(np.max(np.hypot(g[k + "_x"] - g["cm_x"], g[k + "_y"] - g["cm_y"]))))
    cell = 2.0 * reach * 1.08
    n_cells = len(chosen)  # a grid near 4:3 with the fewest empty cells
    choices = range(1, min(n_cells, 6) + 1) if n_cells <= 6 else range(3, 7)
    ncols = min(choices, key=lambda k: ((-n_cells) % k, abs(k / math.ceil(n_cells / k) - 1.3)))
    nrows = math.ceil(n_cells / ncols)
    with _rc():
        # size the figure to the two equal-aspect panels, so no band of white is left over
        aspect_a = (xhi - xlo + 0.8) / (yhi - ylo)
        aspect_b = ncols / nrows
        h = min(6.2, (11.6 - 1.4) / (aspect_a + aspect_b))
        fig = _figure(h * (aspect_a + aspect_b) + 1.4, h + 1.5)
        ax, bx = fig.subplots(1, 2, width_ratios=[aspect_a, aspect_b])
        # (a) flight
        ax.set_aspect("equal")
        ax.plot(g["cm_x"], g["cm_y"], color=_C["cm"], lw=0.9, ls=(0, (3, 3)), zorder=1)
        for n, i in enumerate(chosen):
            frac = (t[i] - t[0]) / max(t[-1] - t[0], 1e-12)
            _posture(ax, g, i, alpha=0.3 + 0.7 * frac, lw=4.0, highlight=i in special)
            ax.plot([g["cm_x"][i]], [g["cm_y"][i]], "P", color=_C["cm"], ms=5, mec="white", mew=0.5, zorder=5)
            side = 1 if n % 2 == 0 else -1
            ax.annotate(f"{n + 1}", (g["cm_x"][i], g["cm_y"][i]), xytext=(side * 30, 0),
                        textcoords="offset points", fontsize=7.5, ha="center", va="center",
                        color=_C["cm"] if i in special else "#333333",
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
            bx.plot([cx], [cy], "P", color=_C["cm"], ms=6, mec="white", mew=0.6, zorder=5)
            label = f"{n + 1}:  t = {t[i]:.3f} s"
            if u is not None:
                label += f"\nu = {u[i]:+.2f} rad/s"
            bx.text(cx - 0.47 * cell, cy + 0.47 * cell, label, fontsize=7.5, va="top", ha="left",
                    color=_C["cm"] if i in special else "#333333")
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
        handles = [Line2D([], [], color=_C["body"], lw=4.5, label="body"),
                   Line2D([], [], color=_C["leg"], lw=4.5, label="leg"),
                   Line2D([], [], marker="o", ls="", color=_C["joint"], label="joint"),
                   Line2D([], [], marker="P", ls="", color=_C["cm"], mec="white", label="CM"),
                   Line2D([], [], color=_C["cm"], lw=0.9, ls=(0, (3, 3)), label="CM path (ballistic)")]
        if special:
            handles.append(Line2D([], [], color=_C["cm"], lw=7.0, label="at a switching instant"))
        fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=8)
        fig.suptitle(_title(solution, "Postures in flight (Fig. 7)", wrap=h * (aspect_a + aspect_b) < 8.0))
        return _save_png(fig, path, dpi, {"cm_path": (g["cm_x"], g["cm_y"]),
                                          "instants": (t[chosen], np.arange(1, len(chosen) + 1, dtype=float))})
