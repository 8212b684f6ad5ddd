"""Waiting in tests for something a real process does (a row streamed, a chunk on disk), never sleeping blind."""
from __future__ import annotations

import time


def wait_for(predicate, timeout: float = 60.0, what: str = "condition") -> None:
    """Poll ``predicate()`` every 50 ms until it is true; an AssertionError naming ``what`` after ``timeout`` s."""
    t_end = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < t_end, f"timed out waiting for {what}"
        time.sleep(0.05)
