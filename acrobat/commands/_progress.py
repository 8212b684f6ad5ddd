"""What a long run says while it runs (stderr): its size before it starts, a progress bar over
simulated time, the time still to go once measured. The results themselves go to disk as made."""
from __future__ import annotations

import shutil
import sys
import time
from pathlib import Path

__all__ = ["ROW_BYTES", "STEPS_PER_S", "progress_bar", "estimate", "Watch", "Notify"]


def progress_bar(enabled: bool, start: float, stop: float):
    """A tqdm bar on stderr over simulated time, redrawn by wall clock (tqdm's own ``mininterval``;
    the master hands rows over at least every 0.25 s). None when disabled."""
    if not enabled:
        return None
    from tqdm import tqdm

    bar = tqdm(total=stop - start, file=sys.stderr, mininterval=0.5, leave=True,
               bar_format="  {desc} {percentage:3.0f}%|{bar}| [{elapsed}<{remaining}]")
    bar.set_description_str(f"t = {start:.6g} s", refresh=False)

    def update(t: float) -> None:
        bar.n = min(max(t - start, 0.0), stop - start)
        bar.set_description_str(f"t = {t:.6g} s", refresh=False)
        bar.update(0)
    update.bar = bar
    return update


#: bytes per result row in results.csv (23 columns of repr floats, measured on the diver: 430 B)
ROW_BYTES = 440
#: steps per second of the acrobat pair on the event master (bench/bench_cosim.py: 48 us per step)
STEPS_PER_S = 20_000


def estimate(command: str, steps: float, columns: int, out: Path, rate: float | None) -> None:
    """Say the size of a large run before it starts: steps, results.csv size, time at the
    measured rate, free space where it goes (stderr, one line)."""
    if steps < 1e6:
        return
    size = steps * (columns + 1) * 19
    free = shutil.disk_usage(out).free
    parts = [f"{steps:.3g} steps", f"results.csv about {format_bytes(size)} ({format_bytes(free)} free in {out})"]
    if rate:
        parts.append(f"about {format_duration(steps / rate)} at ~{rate:,.0f} steps/s")
    warn = "; more than the free space: the run will stop when the disk is full" if size > free else ""
    print(f"acrobat {command}: a large run: {', '.join(parts)}{warn} (memory stays bounded: rows go to disk as "
          "they are made)", file=sys.stderr, flush=True)


def format_bytes(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if n < 1000 or unit == "PB":
            return f"{n:.3g} {unit}"
        n /= 1000.0
    return f"{n:.3g} PB"  # pragma: no cover


def format_duration(seconds: float) -> str:
    for unit, size in (("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if seconds >= size:
            return f"{seconds / size:.3g} {unit}"
    return f"{seconds:.3g} s"


class Watch:
    """Called with the simulated time at every hand-over of rows (by wall clock): moves the
    progress bar, and once, after the first second, says the time still to go at the measured
    rate when it is more than a minute."""

    def __init__(self, command: str, start: float, stop: float, step: float, bar=None, budget=None):
        self.command, self.start, self.stop, self.step, self.bar = command, start, stop, step, bar
        self.budget = budget  # --max-wall-time: a run it will stop anyway is not announced
        self.wall0 = time.perf_counter()
        self.said = False

    def __call__(self, t: float) -> None:
        if self.bar is not None:
            self.bar(t)
        if self.said:
            return
        elapsed = time.perf_counter() - self.wall0
        if elapsed < 1.0 or t <= self.start:
            return
        self.said = True
        rate = (t - self.start) / elapsed  # simulated seconds per second
        left = (self.stop - t) / rate
        if left > 60.0 and (self.budget is None or elapsed + left <= self.budget):
            print(f"acrobat {self.command}: {rate / self.step:,.0f} steps/s measured over the first "
                  f"{elapsed:.1f} s: about {format_duration(left)} to go (t = {t:.6g} of {self.stop:.6g} s)",
                  file=sys.stderr, flush=True)


class Notify:
    """A master sink: rows to ``sink``, then the time reached to ``notify`` (a progress bar)."""

    def __init__(self, sink, notify):
        self.sink, self.notify = sink, notify

    def write(self, rows) -> None:
        self.sink.write(rows)
        if self.notify is not None and rows:
            self.notify(rows[-1][0])
