"""What several subcommands share: the common options, the exit statuses, command-line overrides
checked like a problem file's keys, and the one-line messages about a run that stopped."""
from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from ..output import EXIT_SIGNAL

__all__ = ["EXIT_OK", "EXIT_FAILED", "EXIT_BAD_INPUT", "add_debug", "add_problem_file", "option", "plain",
           "interrupted", "writing", "output_error", "MASTER_OPTION"]

#: Exit statuses: 0 done, 1 failed while running, 2 bad input (same as argparse's usage errors).
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2

#: the master's option names as the command line spells them (in its one-line refusals)
MASTER_OPTION = {"step_size": "--step", "stop_time": "--stop-time", "max_wall_time": "--max-wall-time",
                 "start_time": "start time"}


def add_debug(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--debug", action="store_true", help="on error, also print the Python traceback")


def add_problem_file(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "file",
        metavar="FILE",
        nargs="?",
        type=Path,
        help="TOML problem file ([body], [motion], optional [flight], [options]); "
        "default: the paper's diver example (section III-B), as in examples/diver.toml",
    )


def option(name: str, raw: str | None, check):
    """A command-line override checked like the file's key (one line naming ``--name`` on error)."""
    if raw is None:
        return None
    value: object = raw
    try:
        value = float(raw)
    except ValueError:
        pass
    return check(f"--{name}", value)


def plain(x) -> str:
    """A number as a plain float (``0.53``, not ``np.float64(0.53)``), or '-'."""
    return "-" if x is None else repr(float(x))


def interrupted(command: str, reason: str, t, t_stop, out: Path) -> int:
    """Say where an interrupted run's results are (stderr); the exit status of the signal."""
    print(f"acrobat {command}: interrupted by {reason} at t = {plain(t)} s of {plain(t_stop)} s; the results so far "
          f"are in {out} (summary.json status interrupted)", file=sys.stderr, flush=True)
    return EXIT_SIGNAL.get(reason, EXIT_FAILED)


@contextlib.contextmanager
def writing(out):
    """A failing write into the staging folder as one line naming the file and the errno; nothing
    is published then, the folder's earlier results stay as they were."""
    try:
        yield
    except OSError as err:
        where = err.filename or out.staging
        raise RuntimeError(f"cannot write {where}: [Errno {err.errno}] {err.strerror or err}; nothing was published, "
                           "the folder's earlier results are unchanged") from err


def output_error(err: BaseException):
    """A one-line error for a run that ended because a result file could not be written (the
    earlier results in the folder stay as they were: nothing is published), or None."""
    if getattr(err, "status", None) != "output-error":
        return None
    return RuntimeError(f"{str(err).split(' at t = ')[0]}; nothing was published, the folder's earlier results "
                        "are unchanged")
