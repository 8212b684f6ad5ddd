"""Result of a co-simulation run: samples, event log, counters; rows streamed to a CSV file."""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

EVENT_KINDS = ("time", "state", "step-end", "discard", "internal")


@dataclass(frozen=True)
class Event:
    """One event: ``kind`` is 'time' (an announced instant hit exactly), 'state' (a sign change of a
    switching function located by bracketing), 'step-end' (a sign change seen only at the end of a
    step: fixed-step mode or no rollback possible) or 'discard' (a step rejected and retried
    shorter) or 'internal' (an FMI 3.0 FMU's own event: ``variable`` 'earlyReturn', it returned
    early there, left the step's planned end and right the time reached; or 'eventHandlingNeeded').
    ``left``/``right`` are the variable's values before/after the exchange at ``time``."""

    time: float
    kind: str
    component: str
    variable: str
    left: float = float("nan")
    right: float = float("nan")


@dataclass
class Result:
    """Samples on the output grid plus two rows (left then right) at every event instant.

    ``samples`` is a numpy structured array: field 'time' then one float64 field per recorded
    variable named 'component.variable' (Integer and Boolean values are stored as floats).
    """

    samples: np.ndarray
    events: list[Event] = field(default_factory=list)
    steps: int = 0
    rollbacks: int = 0
    state_saves: int = 0
    replayed_steps: int = 0
    wall_time_s: float = 0.0
    status: str = "success"
    message: str = ""
    #: rows made in all (``samples`` holds them all unless the run streamed them to a sink only)
    n_rows: int | None = None
    #: time of the last row made (None before the first)
    last_time: float | None = None

    @property
    def n_events(self) -> int:
        return sum(1 for e in self.events if e.kind in ("time", "state", "step-end", "internal"))

    @property
    def columns(self) -> tuple[str, ...]:
        return self.samples.dtype.names[1:]

    @property
    def success(self) -> bool:
        return self.status == "success"

    def event_times(self, kind: str | None = None) -> np.ndarray:
        return np.array([e.time for e in self.events if kind is None or e.kind == kind])

    def write_csv(self, path: str | Path) -> Path:
        """The samples as CSV in the layout ``fmpy.util.read_csv`` reads: a header of quoted names,
        then one line of comma-separated numbers per row (``repr`` floats, exact round trip)."""
        path = Path(path)
        names = self.samples.dtype.names
        with open(path, "w") as f:
            f.write(",".join(f'"{n}"' for n in names) + "\n")
            for row in self.samples.tolist():
                f.write(",".join(repr(float(v)) for v in row) + "\n")
        return path

    def write_events_csv(self, path: str | Path) -> Path:
        path = Path(path)
        with open(path, "w") as f:
            f.write('"time","kind","component","variable","left","right"\n')
            for e in self.events:
                f.write(f"{e.time!r},{e.kind},{e.component},{e.variable},{e.left!r},{e.right!r}\n")
        return path

    def summary_dict(self) -> dict:
        """The run in JSON-ready form (non-finite floats as None): status, message, rows, the last
        time reached, steps, rollbacks, events (each a dict), wall_time_s."""
        def num(x):
            return float(x) if math.isfinite(x) else None

        times = self.samples["time"]
        last = self.last_time if self.last_time is not None else (times[-1] if len(times) else None)
        return {
            "status": self.status, "message": self.message,
            "rows": int(self.n_rows if self.n_rows is not None else len(self.samples)),
            "last_time": None if last is None else num(float(last)), "steps": int(self.steps),
            "rollbacks": int(self.rollbacks), "n_events": self.n_events,
            "events": [{"time": e.time, "kind": e.kind, "component": e.component, "variable": e.variable,
                        "left": num(e.left), "right": num(e.right)} for e in self.events],
            "wall_time_s": float(self.wall_time_s),
        }

    def summary(self) -> str:
        return (f"{self.status}: {len(self.samples)} rows, {self.steps} steps, {self.n_events} events, "
                f"{self.rollbacks} rollbacks, {self.wall_time_s:.3f} s")


def make_samples(columns: Sequence[str], rows: list) -> np.ndarray:
    dtype = [("time", np.float64)] + [(c, np.float64) for c in columns]
    out = np.empty(len(rows), dtype=dtype)
    if rows:
        data = np.asarray(rows, dtype=np.float64).reshape(len(rows), len(columns) + 1)
        for j, name in enumerate(out.dtype.names):
            out[name] = data[:, j]
    return out


class OutputError(OSError):
    """A result file that cannot be written: the message names the file and the errno."""

    def __init__(self, path, err: OSError):
        super().__init__(err.errno, f"cannot write {path}: [Errno {err.errno}] {err.strerror or err}")
        self.path = str(path)

    def __str__(self) -> str:
        return self.strerror


class CsvSink:
    """Rows written to a CSV file as they are made, in the layout of :meth:`Result.write_csv`
    (``fmpy.util.read_csv`` reads it). The master calls :meth:`write` at least every
    ``flush_interval`` seconds of wall clock (``cosim.simulate(sink=...)``); each call ends in a
    flush to the operating system, so a killed process loses at most that much work. ``close``
    syncs the file to the disk. A failing write raises :class:`OutputError` naming the file."""

    def __init__(self, path, columns: Sequence[str]):
        self.path = os.fspath(path)
        self.rows = 0
        self.last_time: float | None = None
        try:
            self._f = open(self.path, "w", buffering=1 << 16)
            self._f.write(",".join(f'"{n}"' for n in ("time", *columns)) + "\n")
        except OSError as e:
            raise OutputError(self.path, e) from None

    def write(self, rows: list) -> None:
        if not rows:
            return
        try:
            self._f.write("".join(",".join(map(repr, row)) + "\n" for row in rows))
            self._f.flush()
        except OSError as e:
            raise OutputError(self.path, e) from None
        self.rows += len(rows)
        self.last_time = rows[-1][0]

    def close(self) -> None:
        if self._f.closed:
            return
        try:
            self._f.flush()
            os.fsync(self._f.fileno())
            self._f.close()
        except OSError as e:
            try:
                self._f.close()
            except OSError:
                pass
            raise OutputError(self.path, e) from None
