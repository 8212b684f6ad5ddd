"""What a long run says while it runs (stderr): its size before it starts, a progress bar over
simulated time, the time still to go once measured. The results themselves go to disk as made.
The pieces are cosim's command line's (:mod:`cosim.cli`), here under acrobat's name."""
from __future__ import annotations

from pathlib import Path

from cosim import cli as runs

__all__ = ["ROW_BYTES", "STEPS_PER_S", "progress_bar", "estimate", "Watch", "Notify"]

progress_bar = runs.progress_bar


#: bytes per result row in results.csv (23 columns of repr floats, measured on the diver: 430 B)
ROW_BYTES = 440
#: steps per second of the acrobat pair on the event master (bench/bench_cosim.py: 48 us per step)
STEPS_PER_S = 20_000


def estimate(command: str, steps: float, columns: int, out: Path, rate: float | None) -> None:
    """Say the size of a large run before it starts (:func:`cosim.cli.estimate`, as ``acrobat <command>``)."""
    runs.estimate(f"acrobat {command}", steps, columns, out, rate)


class Watch(runs.Watch):
    """:class:`cosim.cli.Watch` of ``acrobat <command>``: the progress bar and, once, the time to go."""

    def __init__(self, command: str, start: float, stop: float, step: float, bar=None, budget=None):
        super().__init__(f"acrobat {command}", start, stop, step, bar, budget)


class Notify:
    """A master sink: rows to ``sink``, then the time reached to ``notify`` (a progress bar)."""

    def __init__(self, sink, notify):
        self.sink, self.notify = sink, notify

    def write(self, rows) -> None:
        self.sink.write(rows)
        if self.notify is not None and rows:
            self.notify(rows[-1][0])
