"""Output folders as transactions, signals as a clean stop: what a command that runs a
simulation into ``--out DIR`` needs (``python -m cosim``, and applications built on cosim).

``--out DIR``:

* checked before anything runs: a path that is a file, lies under a file, cannot be created or
  is not writable is bad input (a :class:`UsageError`, exit status 2, ``--out`` named);
* locked: ``DIR/.<tool>.lock`` (``fcntl.flock``) is held for the whole run; a second run into
  a folder in use is refused at once (exit status 2), it never interleaves its files;
* staged: every file is written into a new folder ``DIR/.<tool>-run-*`` and published by
  ``os.replace`` (atomic on one file system), ``summary.json`` last, when the run is complete,
  failed or interrupted; outputs of an earlier run that this run did not write are removed, so
  the folder never mixes two runs. A failing write (disk full) leaves the earlier results as
  they were and names the file and the errno. The staging folder is removed on every way out;
  one left by a process killed with SIGKILL is kept by the next run into the folder as
  ``killed-run-<time>`` (its rows are readable) and said on stderr.

``tool`` is the command's name (``cosim``; ``acrobat`` for the acrobat application, whose runs
share its folders' lock).

Signals: :func:`stop_on_signals` turns SIGINT, SIGTERM and SIGHUP into a :class:`cosim.StopRequest`
(the run ends at its next step boundary, its rows kept); a second signal of the same kind ends the
process at once. Exit status 130 (SIGINT), 143 (SIGTERM) or 129 (SIGHUP), as a shell reports them
(:data:`EXIT_SIGNAL`).

This module needs no fmpy (importing it does not load the master).
"""
from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
import signal
import sys
import tempfile
import time
from pathlib import Path
from typing import Iterable

from .errors import UsageError

EXIT_SIGNAL = {"SIGHUP": 129, "SIGINT": 130, "SIGTERM": 143}


def lock_name(tool: str) -> str:
    """The lock file of an output folder written by ``tool``."""
    return f".{tool}.lock"


def staging_prefix(tool: str) -> str:
    """The name prefix of ``tool``'s staging folders inside an output folder."""
    return f".{tool}-run-"


def check_out_dir(path: Path, option: str = "--out", create: bool = False, *, error=UsageError) -> Path:
    """``path`` as a folder this process can write into, or ``error`` (field, value, allowed)
    naming ``option``: not a file, not under a file, the folder (or the nearest existing folder
    above it) writable. Nothing is created unless ``create``."""
    path = Path(path)
    shown = str(path)
    for parent in [path, *path.parents]:
        if parent.exists() and not parent.is_dir():
            where = "is a file" if parent == path else f"is under {parent}, which is a file"
            raise error(option, shown, f"{where}; give a folder")
    existing = next((p for p in [path, *path.parents] if p.exists()), Path("."))
    if not os.access(existing, os.W_OK | os.X_OK):
        where = "is not writable" if existing == path else f"cannot be created in {existing} (not writable)"
        raise error(option, shown, f"{where} by this user; give another folder")
    if create:
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise error(option, shown, f"cannot be created: {e.strerror or e}") from None
    return path


class OutputFolder:
    """``--out`` as a transaction: see the module docstring. Use as a context manager. ``tool``
    names the lock and staging files (``.<tool>.lock``, ``.<tool>-run-*``) and the messages;
    ``error`` is the exception class of a refusal (field, value, allowed)."""

    def __init__(self, path: Path, option: str = "--out", *, tool: str = "cosim", error=UsageError):
        self.tool, self.error = tool, error
        self.path = check_out_dir(path, option, error=error)  # created on entering
        self.option = option
        self._lock = None
        self.staging: Path | None = None

    def __enter__(self) -> "OutputFolder":
        check_out_dir(self.path, self.option, create=True, error=self.error)
        try:
            self._lock = open(self.path / lock_name(self.tool), "a+")
        except OSError as e:
            raise self.error(self.option, str(self.path), f"cannot be written: {e.strerror or e}") from None
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._lock.seek(0)
            holder = self._lock.read().strip() or "?"
            self._lock.close()
            self._lock = None
            raise self.error(self.option, str(self.path), f"another {self.tool} run (pid {holder}) is writing into "
                                                            "this folder; wait for it or give another folder") from None
        self._lock.seek(0)
        self._lock.truncate()
        self._lock.write(f"{os.getpid()}\n")
        self._lock.flush()
        for stale in self.path.glob(staging_prefix(self.tool) + "*"):  # left by a killed run (SIGKILL): we hold the lock
            self._keep_or_remove(stale)
        try:
            self.staging = Path(tempfile.mkdtemp(prefix=staging_prefix(self.tool), dir=self.path))
        except OSError as e:
            self.__exit__(None, None, None)
            raise self.error(self.option, str(self.path), f"cannot be written: {e.strerror or e}") from None
        return self

    def _keep_or_remove(self, stale: Path) -> None:
        """A staging folder of a run killed with SIGKILL: its rows are kept under a visible name
        (``killed-run-<time>``, said on stderr) rather than lost; an empty one is removed."""
        rows = stale / "results.csv"
        if rows.is_file() and rows.stat().st_size > 0:
            stamp = time.strftime("%Y%m%dT%H%M%S", time.localtime(rows.stat().st_mtime))
            target = self.path / f"killed-run-{stamp}"
            with contextlib.suppress(OSError):
                os.rename(stale, target)
                print(f"{self.tool}: note: a run into {self.path} was killed before it finished; its rows are kept "
                      f"in {target}", file=sys.stderr, flush=True)
                return
        shutil.rmtree(stale, ignore_errors=True)

    def file(self, name: str) -> Path:
        """Where to write ``name`` now (inside the staging folder)."""
        return self.staging / name

    def publish(self, names: Iterable[str], known: Iterable[str] = ()) -> dict[str, Path]:
        """Move the staged files ``names`` into the folder (``summary.json`` last), each synced to
        disk first; remove the ``known`` outputs of an earlier run that are not among them."""
        names = sorted(names, key=lambda n: n == "summary.json")
        for name in names:
            staged = self.file(name)
            for f in ([staged] if staged.is_file() else [p for p in staged.rglob("*") if p.is_file()]):
                with open(f, "rb") as fh:
                    os.fsync(fh.fileno())
        for name in names:
            staged, target = self.file(name), self.path / name
            if staged.is_dir() and target.is_dir():  # a folder replaces a folder: the old one aside first
                aside = self.staging / f".old-{name}"
                os.replace(target, aside)
            os.replace(staged, target)
        for name in set(known) - set(names):
            target = self.path / name
            if target.is_dir():
                shutil.rmtree(target, ignore_errors=True)
            else:
                with contextlib.suppress(FileNotFoundError):
                    os.remove(target)
        fd = os.open(self.path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        return {name: self.path / name for name in names}

    def __exit__(self, *exc) -> None:
        if self.staging is not None:
            shutil.rmtree(self.staging, ignore_errors=True)
            self.staging = None
        if self._lock is not None:
            with contextlib.suppress(OSError):
                self._lock.seek(0)
                self._lock.truncate()
            self._lock.close()  # closing releases the flock
            self._lock = None


@contextlib.contextmanager
def folder_lock(path: Path, option: str, *, tool: str = "cosim", error=UsageError):
    """The folder's lock (the one :class:`OutputFolder` takes), waiting for its holder."""
    path = check_out_dir(path, option, create=True, error=error)
    with open(path / lock_name(tool), "a+") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.seek(0)
            if lock.read().strip() == str(os.getpid()):  # this process holds it (--out is --fmu-dir)
                yield path
                return
            fcntl.flock(lock, fcntl.LOCK_EX)  # another process builds there: wait for it
        try:
            yield path
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


@contextlib.contextmanager
def stop_on_signals(stop):
    """SIGINT and SIGTERM request ``stop`` (a :class:`cosim.StopRequest`) instead of raising
    inside whatever runs (an FMU call); a second signal of the same kind acts as the default."""
    previous = {}

    def handler(signum, frame):
        name = signal.Signals(signum).name
        if stop.requested and stop.reason == name:
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
            return
        stop.request(name)

    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):  # SIGHUP: the terminal went away
        previous[sig] = signal.signal(sig, handler)
    try:
        yield stop
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
