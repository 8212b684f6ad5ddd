"""What several subcommands share: the common options, the exit statuses, command-line overrides
checked like a problem file's keys, and the one-line messages about a run that stopped."""
from __future__ import annotations

import argparse
from pathlib import Path

from cosim import cli as runs

__all__ = ["EXIT_OK", "EXIT_FAILED", "EXIT_BAD_INPUT", "add_debug", "add_problem_file", "option", "plain",
           "interrupted", "writing", "output_error", "MASTER_OPTION"]

#: Exit statuses: 0 done, 1 failed while running, 2 bad input (same as argparse's usage errors).
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = runs.EXIT_OK, runs.EXIT_FAILED, runs.EXIT_BAD_INPUT

#: the master's option names as the command line spells them (in its one-line refusals)
MASTER_OPTION = runs.MASTER_OPTION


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


def interrupted(command: str, reason: str, t, t_stop, out: Path) -> int:
    """Say where an interrupted run's results are (stderr); the exit status of the signal."""
    return runs.interrupted(f"acrobat {command}", reason, t, t_stop, out)


# a run's one-line messages are cosim's command line's (cosim.cli)
plain, writing, output_error = runs.plain, runs.writing, runs.output_error
