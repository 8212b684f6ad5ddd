"""The command line ``acrobat``: parse, call the library, write the output. Nothing else.

    acrobat solve [FILE] [--json] [--debug]     the time-optimal solution (section III) of a problem file
                                                (no FILE: the paper's diver, section III-B)
    acrobat simulate [FILE] [--out DIR] [--step H] [--mode schedule|feedback] [--master event|fixed]
                     [--stop-time T] [--plot] [--animate] [--fmu-dir DIR] [--debug]
                                                co-simulate the two FMUs; results.csv, events.csv,
                                                summary.json (and pictures) in DIR (default results)
    acrobat cosim SSPFILE [--out DIR] [--step H] [--stop-time T] [--max-wall-time S] [--debug]
                                                run any SSP system through the cosim master (child process);
                                                results.csv, events.csv, summary.json in DIR, also on failure
    acrobat build [--out DIR] [--debug]         build the FMUs and acrobat.ssp into DIR (default build/fmus)
    acrobat compare RESULT.csv [--case NAME | --reference FILE] [--plot] [--debug]
                                                check another tool's result against a cross-check
                                                reference; exit 0 pass, 1 fail, 2 bad input

Bad input (a problem file field, a missing file, bad TOML, an ``--out`` that cannot be written) is
one line on stderr naming the field, its value and what is allowed, and exit status 2, before
anything runs; any other failure is one line and exit status 1; SIGINT / SIGTERM stop a run at its
next step boundary with its rows kept and exit status 130 / 143. ``--debug`` adds the traceback.
Output folders are transactions (:mod:`acrobat.output`).

This module parses and reports; each subcommand is a module of :mod:`acrobat.commands` with
``add_parser(subparsers)`` and ``run(args)``. A new subcommand is one module there and its name in
:data:`acrobat.commands.MODULES`.
"""
from __future__ import annotations

import argparse
import os
import sys
import traceback
from typing import Sequence

from controller.errors import FieldError

from . import commands
from .commands._common import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK
from .problem import ProblemError

__all__ = ["main", "build_parser", "EXIT_OK", "EXIT_FAILED", "EXIT_BAD_INPUT"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="acrobat",
        description="Time-optimal posture control of a two-link free-flying acrobat (Mita, Hyon, Nam, IEEE T-RA 2001).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for command in commands.load():
        command.add_parser(sub).set_defaults(run=command.run)
    return parser


def _is_input_error(err: BaseException) -> bool:
    """A refusal of the input that names it (``field``, ``value``, ``allowed``): every
    :class:`controller.errors.FieldError` and cosim.ConfigurationError (cosim is not imported here:
    it loads fmpy, which ``acrobat solve`` does not need)."""
    return isinstance(err, ValueError) and all(hasattr(err, a) for a in ("field", "value", "allowed"))


def _fail(args: argparse.Namespace, err: BaseException, status: int) -> int:
    if getattr(args, "debug", False):
        traceback.print_exception(err)
    prog = f"acrobat {args.command}"
    if isinstance(err, ProblemError):
        source = err.source or getattr(args, "file", None)
        where = f"{source}: " if source and err.field != "FILE" else ""
        line = f"{where}{err}"
    elif isinstance(err, FieldError) or _is_input_error(err):
        line = str(err)
    else:
        line = f"{type(err).__name__}: {err}"
        if not getattr(args, "debug", False):
            line += " (run with --debug for the traceback)"
    print(f"{prog}: error: {' '.join(line.split())}", file=sys.stderr)
    return status


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except BrokenPipeError:  # `acrobat solve | head`: the reader left; say nothing more
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_FAILED
    except FieldError as err:  # ProblemError, ParameterError, CompareError
        return _fail(args, err, EXIT_BAD_INPUT)
    except ValueError as err:
        if _is_input_error(err):  # cosim.ConfigurationError: a bad FMU or system file
            return _fail(args, err, EXIT_BAD_INPUT)
        return _fail(args, err, EXIT_FAILED)
    except Exception as err:  # one line, not a traceback, unless --debug
        return _fail(args, err, EXIT_FAILED)


if __name__ == "__main__":
    sys.exit(main())
