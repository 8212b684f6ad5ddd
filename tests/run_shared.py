"""Work done once per test run and shared by its xdist workers (the FMU build, the CasADi reference solves).

pytest-xdist runs the suite in several processes; a session fixture runs once per process, so an
expensive result asked for by tests on two workers would be made twice. Here the first process that
asks makes it under a file lock in the run's folder and the others wait for it and read it.
``conftest.py`` sets the places at the start of each process: an xdist worker's temporary folder is
``<run>/popen-gwN``, so ``<run>`` is shared by the workers of one run and by no other run.
"""
from __future__ import annotations

import fcntl
import hashlib
import pickle
import shutil
import subprocess
from contextlib import contextmanager
from pathlib import Path
from typing import Callable

_PLACES: dict[str, Path] = {}


def set_places(own: Path, shared: Path) -> None:
    """``own``: this process's temporary folder; ``shared``: the run's (the same folder without xdist)."""
    _PLACES.update(own=own, shared=shared)


def own_folder() -> Path:
    return _PLACES["own"]


@contextmanager
def _locked(name: str):
    with open(_PLACES["shared"] / f"run-{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes (also if this process dies)
        yield


def folder_once_per_run(name: str, make: Callable[[Path], object]) -> Path:
    """The run's folder ``name``, filled by ``make(folder)`` in the first process that asks."""
    # "run-": without xdist the run's folder is this process's own, where the copies go
    folder, complete = _PLACES["shared"] / f"run-{name}", _PLACES["shared"] / f"run-{name}.complete"
    with _locked(name):
        if not complete.exists():
            shutil.rmtree(folder, ignore_errors=True)  # left by a failed attempt elsewhere: ours reports why
            make(folder)
            complete.touch()
    return folder


def value_once_per_run(key: tuple, make: Callable[[], object]):
    """``make()``, computed once per run for ``key`` (its repr names it) and read back by the other workers."""
    digest = hashlib.sha256(repr(key).encode()).hexdigest()[:20]
    path = _PLACES["shared"] / f"run-value-{digest}.pickle"
    with _locked(f"value-{digest}"):
        if not path.exists():
            value = make()
            partial = path.with_suffix(".partial")
            partial.write_bytes(pickle.dumps(value))
            partial.replace(path)
            return value
    return pickle.loads(path.read_bytes())


def command_once_per_run(name: str, args: list) -> tuple[subprocess.CompletedProcess, Path]:
    """``args`` run in the run's folder ``name`` (its working directory) by the first process that asks;
    its stdout, stderr and exit status are kept there for the others: (the finished command, the folder).
    The folder is shared by the run's workers: copy it before writing into it."""
    args = [str(a) for a in args]

    def make(folder: Path) -> None:
        folder.mkdir(parents=True)
        done = subprocess.run(args, cwd=folder, capture_output=True, text=True, timeout=300)
        for part, text in (("stdout", done.stdout), ("stderr", done.stderr), ("returncode", str(done.returncode))):
            (folder / f".{part}").write_text(text)

    folder = folder_once_per_run(name, make)
    kept = {part: (folder / f".{part}").read_text() for part in ("stdout", "stderr", "returncode")}
    return subprocess.CompletedProcess(args, int(kept["returncode"]), kept["stdout"], kept["stderr"]), folder
