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

One module per family of figures, each with the data apart from the drawing:

==================================  ==========================================================
module                              what
==================================  ==========================================================
:mod:`acrobat.plots.series`         series from a solution or a results table (numpy only)
:mod:`acrobat.plots.time_responses` Fig. 6: :func:`time_responses_data`, :func:`plot_time_responses`
:mod:`acrobat.plots.phase_plane`    Figs. 3-5: :func:`phase_plane_data` (the 241 x 241 net of
                                    :func:`controller.solve_batch`), :func:`plot_phase_plane`
:mod:`acrobat.plots.flight_data`    Fig. 7's postures: :func:`animation_data`, :func:`strobe_data`
:mod:`acrobat.plots.flight`         Fig. 7 drawn: :func:`animate_diver`, :func:`strobe_diver`
:mod:`acrobat.plots.canvas`         the one look, the Agg figure, files written whole
==================================  ==========================================================
"""
from __future__ import annotations

from .canvas import Picture
from .flight import animate_diver, strobe_diver
from .flight_data import animation_data, strobe_data
from .phase_plane import phase_plane_data, plot_phase_plane
from .series import GEOMETRY_KEYS, SERIES_KEYS, TABLE_PREFIXES, series_from_solution, series_from_table
from .time_responses import plot_time_responses, time_responses_data

__all__ = [
    "Picture",
    "SERIES_KEYS",
    "GEOMETRY_KEYS",
    "TABLE_PREFIXES",
    "series_from_solution",
    "series_from_table",
    "time_responses_data",
    "plot_time_responses",
    "phase_plane_data",
    "plot_phase_plane",
    "animation_data",
    "strobe_data",
    "animate_diver",
    "strobe_diver",
]
