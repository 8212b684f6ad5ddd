"""The options of one co-simulation run: one validated, frozen record for :func:`cosim.simulate`
and :class:`cosim.Master` alike.

``Options(stop_time=..., step_size=..., ...)`` checks every value as it is made (a bad one is a
:class:`ConfigurationError` naming the option, its value and what is allowed) and derives what the
time grid needs (``n_steps``, ``record_every``, ``tolerance``, ``shortest_step``). An unknown
keyword is refused by name (``TypeError``, as Python refuses one, with the known names listed).
The checks need no FMU; the ones that need the system (component and variable names in ``record``,
``time_event_outputs``, ``state_event_outputs``) are the master's.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

from .errors import ConfigurationError

ProgressCallback = Callable[[float, float], object]

#: The shortest step accepted, in spacings of doubles at the run's largest |time|: every grid point
#: t0 + n*h distinct and every step exact to 2**-20 (1e-6) of itself. Larger times with shorter
#: steps are refused (start_time = 1e16 with h = 0.01 would give one time for every row).
GRID_RESOLUTION = 2 ** 20

#: the state-saving policies (cosim.saving)
STATE_SAVING = ("predict", "always", "checkpoint")


def _number(field_name: str, value, *, positive=False, allow_none=False):
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
        raise ConfigurationError(field_name, value, "must be a finite number")
    if positive and value <= 0:
        raise ConfigurationError(field_name, value, "must be > 0")
    return float(value)


@dataclass(frozen=True)
class Options:
    """What :func:`cosim.simulate` documents, checked in the order listed; numbers become floats.

    Derived (not arguments): ``n_steps`` (grid steps from start to stop, the last one clipped),
    ``record_every`` (grid steps per output row), ``tolerance`` (the event bracket width in force),
    ``shortest_step`` (the shortest retry after fmi2Discard in force).
    """

    stop_time: float
    step_size: float
    start_time: float = 0.0
    output_interval: float | None = None
    record: Sequence[str] | None = None
    events: bool = True
    time_event_outputs: Mapping[str, str | Sequence[str]] | None = None
    state_event_outputs: Mapping[str, str | Sequence[str] | Mapping[str, int]] | None = None
    event_tolerance: float | None = None
    min_step: float | None = None
    state_saving: str = "predict"
    checkpoint_interval: int = 100
    respect_terminated: bool = False
    max_wall_time: float | None = None
    progress: ProgressCallback | None = None
    log_lines: int = 50
    skip_unchanged_inputs: bool = True
    validate: bool = True
    sink: Any = None
    keep_samples: bool = True
    flush_interval: float = 0.25
    stop: Any = None
    n_steps: int = field(init=False, repr=False)
    record_every: int = field(init=False, repr=False)
    tolerance: float = field(init=False, repr=False)
    shortest_step: float = field(init=False, repr=False)

    @classmethod
    def from_keywords(cls, caller: str, keywords: Mapping[str, Any]) -> "Options":
        """``Options(**keywords)``, with an unknown or missing keyword named as ``caller``'s."""
        known = [f.name for f in dataclasses.fields(cls) if f.init]
        unknown = [k for k in keywords if k not in known]
        if unknown:
            raise TypeError(f"{caller}() got an unexpected keyword argument {unknown[0]!r} "
                            f"(its options: {', '.join(known)})")
        missing = [k for k in ("stop_time", "step_size") if k not in keywords]
        if missing:
            raise TypeError(f"{caller}() missing required keyword argument {missing[0]!r}")
        return cls(**keywords)

    def _set(self, name: str, value) -> None:
        object.__setattr__(self, name, value)

    def __post_init__(self):
        start_time, stop_time, step_size = self.start_time, self.stop_time, self.step_size
        t0 = _number("start_time", start_time)
        t_stop = _number("stop_time", stop_time)
        if t_stop <= t0:
            raise ConfigurationError("stop_time", stop_time, f"must be > start_time = {start_time}")
        h = _number("step_size", step_size, positive=True)
        t_big = max(abs(t0), abs(t_stop))
        spacing = math.ulp(t_big)
        if h < GRID_RESOLUTION * spacing:
            raise ConfigurationError("step_size", step_size,
                                     f"too short for times up to {t_big!r} s, where doubles are {spacing!r} s apart: "
                                     f"the grid t0 + n*h needs h >= {GRID_RESOLUTION * spacing!r} s there ({GRID_RESOLUTION} "
                                     "spacings, every step exact to 1e-6); use a longer step or a start time nearer 0")
        self._set("start_time", t0)
        self._set("stop_time", t_stop)
        self._set("step_size", h)
        n = (t_stop - t0) / h
        self._set("n_steps", max(1, round(n)) if abs(n - round(n)) <= 1e-9 * max(1.0, n) else math.ceil(n))
        output_interval = self.output_interval
        oi = h if output_interval is None else _number("output_interval", output_interval, positive=True)
        k = oi / h
        if abs(k - round(k)) > 1e-9 * max(1.0, k) or round(k) < 1:
            raise ConfigurationError("output_interval", output_interval, f"must be a whole multiple of step_size = {step_size}")
        self._set("record_every", int(round(k)))
        self._set("events", bool(self.events))
        tol_floor = 4.0 * spacing
        event_tolerance = self.event_tolerance
        if event_tolerance is None:
            event_tolerance = max(1e-12, tol_floor)
        tol = _number("event_tolerance", event_tolerance, positive=True)
        if tol < tol_floor:
            raise ConfigurationError("event_tolerance", event_tolerance,
                                     f"smaller than 4 spacings of doubles at t = {t_big!r} s: needs >= {tol_floor!r} s "
                                     "(an event cannot be bracketed closer than the time can be written)")
        self._set("tolerance", tol)
        min_step = self.min_step
        self._set("shortest_step", h / 2.0 ** 20 if min_step is None else _number("min_step", min_step, positive=True))
        if self.state_saving not in STATE_SAVING:
            raise ConfigurationError("state_saving", self.state_saving, "must be 'predict', 'always' or 'checkpoint'")
        checkpoint_interval = self.checkpoint_interval
        if isinstance(checkpoint_interval, bool) or not isinstance(checkpoint_interval, int) or checkpoint_interval < 1:
            raise ConfigurationError("checkpoint_interval", checkpoint_interval, "must be an int >= 1")
        self._set("respect_terminated", bool(self.respect_terminated))
        self._set("max_wall_time", _number("max_wall_time", self.max_wall_time, positive=True, allow_none=True))
        if self.progress is not None and not callable(self.progress):
            raise ConfigurationError("progress", self.progress, "must be callable(t, stop_time)")
        self._set("skip_unchanged_inputs", bool(self.skip_unchanged_inputs))
        sink = self.sink
        if sink is not None and not callable(getattr(sink, "write", None)):
            raise ConfigurationError("sink", sink, "must have a write(rows) method")
        self._set("keep_samples", bool(self.keep_samples) or sink is None)
        self._set("flush_interval", _number("flush_interval", self.flush_interval, positive=True))
        if self.stop is not None and not hasattr(self.stop, "requested"):
            raise ConfigurationError("stop", self.stop, "must have a `requested` attribute (e.g. cosim.StopRequest())")
