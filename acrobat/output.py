"""Output folders as transactions, signals as a clean stop, input files read with limits.

``--out DIR`` of ``acrobat simulate``, ``cosim`` and ``build`` is a :class:`cosim.output.OutputFolder`
with acrobat's names (the lock ``DIR/.acrobat.lock``, staging folders ``DIR/.acrobat-run-*``) and
refusals as ProblemError: checked before anything runs, locked for the whole run, written into a
staging folder and published when complete, failed or interrupted (see :mod:`cosim.output`).
Signals: :func:`stop_on_signals` (cosim.output's) turns SIGINT, SIGTERM and SIGHUP into a clean
stop at the next step boundary; exit status 130, 143 or 129 (:data:`EXIT_SIGNAL`).
"""
from __future__ import annotations

import errno as _errno
import os
import stat
from pathlib import Path

from cosim import output as _folders
from cosim.output import EXIT_SIGNAL, stop_on_signals  # noqa: F401  (acrobat's too)

from .problem import ProblemError

#: input files (problem files) larger than this are refused: a problem file is a few hundred bytes
MAX_INPUT_BYTES = 1 << 20
#: the name of acrobat's output folders' lock and staging files (cosim.output)
TOOL = "acrobat"
LOCK_NAME = _folders.lock_name(TOOL)


def check_out_dir(path: Path, option: str = "--out", create: bool = False) -> Path:
    """:func:`cosim.output.check_out_dir`, refusing with a ProblemError."""
    return _folders.check_out_dir(path, option, create, error=ProblemError)


class OutputFolder(_folders.OutputFolder):
    """:class:`cosim.output.OutputFolder` as acrobat's: ``.acrobat.lock``, ``.acrobat-run-*``,
    refusals as ProblemError."""

    def __init__(self, path: Path, option: str = "--out"):
        super().__init__(path, option, tool=TOOL, error=ProblemError)


def folder_lock(path: Path, option: str):
    """The folder's lock (the one :class:`OutputFolder` takes), waiting for its holder."""
    return _folders.folder_lock(path, option, tool=TOOL, error=ProblemError)


def read_input_file(path: Path, field: str = "FILE", limit: int = MAX_INPUT_BYTES,
                    kind: str = "a TOML problem file") -> str:
    """The UTF-8 text of a small regular file (a byte-order mark accepted), or ProblemError:
    not a regular file (a FIFO, a device, a folder), larger than ``limit``, not UTF-8. ``kind`` names
    what the file should be, in the messages."""
    shown = str(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)  # a FIFO must not block the open
    except FileNotFoundError:
        raise ProblemError(field, shown, f"no such file; give {kind}" + (" such as examples/diver.toml" if kind == "a TOML problem file" else "")) from None
    except IsADirectoryError:
        raise ProblemError(field, shown, f"is a directory; give {kind}") from None
    except OSError as e:
        raise ProblemError(field, shown, f"cannot be read: {e.strerror or e}") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise ProblemError(field, shown, f"is a directory; give {kind}")
        if not stat.S_ISREG(st.st_mode):
            raise ProblemError(field, shown, "is not a regular file (a pipe, a device or a socket); give a file")
        if st.st_size > limit:
            raise ProblemError(field, shown, f"is {st.st_size} bytes; {kind} is at most {limit} bytes here")
        with os.fdopen(fd, "rb", closefd=False) as f:
            data = f.read(limit + 1)
    except OSError as e:
        raise ProblemError(field, shown, f"cannot be read: {e.strerror or e}") from None
    finally:
        os.close(fd)
    if len(data) > limit:
        raise ProblemError(field, shown, f"is larger than {limit} bytes; {kind} is at most {limit} bytes here")
    try:
        return data.decode("utf-8-sig")  # a byte-order mark (Windows editors) is not part of the text
    except UnicodeDecodeError as e:
        raise ProblemError(field, shown, f"is not UTF-8 text ({e.reason} at byte {e.start})") from None


def is_disk_error(err: BaseException) -> bool:
    return isinstance(err, OSError) and err.errno in (_errno.ENOSPC, _errno.EFBIG, _errno.EDQUOT, _errno.EIO,
                                                      _errno.EROFS)
