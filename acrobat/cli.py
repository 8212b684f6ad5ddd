"""The command line ``acrobat``: parse, call the library, write the output. Nothing else.

    acrobat solve [FILE] [--json] [--debug]     the time-optimal solution (section III) of a problem file
                                                (no FILE: the paper's diver, section III-B)
    acrobat build [--out DIR] [--debug]         build the FMUs into DIR (default build/fmus)

Bad input (a problem file field, a missing file, bad TOML) is one line on stderr naming the field,
its value and what is allowed, and exit status 2; any other failure is one line and exit status 1.
``--debug`` adds the traceback. A new subcommand is one ``_add_<name>`` function registered in
:data:`COMMANDS` plus its ``_run_<name>``.
"""
from __future__ import annotations

import argparse
import os
import sys
import traceback
from pathlib import Path
from typing import Callable, Sequence

from controller.body import ParameterError

from .problem import ProblemError, load_problem, solve_problem
from .report import solution_json, solution_table

__all__ = ["main", "build_parser"]

#: Exit statuses: 0 done, 1 failed while running, 2 bad input (same as argparse's usage errors).
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--debug", action="store_true", help="on error, also print the Python traceback")


def _problem_file(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "file",
        metavar="FILE",
        nargs="?",
        type=Path,
        help="TOML problem file ([body], [motion], optional [flight], [options]); "
        "default: the paper's diver example (section III-B), as in examples/diver.toml",
    )


# --- acrobat solve ----------------------------------------------------------------------------------

def _add_solve(sub) -> None:
    p = sub.add_parser(
        "solve",
        help="print the time-optimal solution of a problem file",
        description="Solve the time-optimal posture-control problem (section III of Mita, Hyon, Nam 2001): "
        "case, switch times and states, terminal time T, arcs.",
    )
    _problem_file(p)
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    _common(p)
    p.set_defaults(run=_run_solve)


def _run_solve(args: argparse.Namespace) -> int:
    problem = load_problem(args.file)
    solution = solve_problem(problem)
    if args.json:
        print(solution_json(solution))
    else:
        title = str(args.file) if args.file is not None else "the paper's diver example (section III-B)"
        print(solution_table(problem, solution, title))
    return EXIT_OK


# --- acrobat build ----------------------------------------------------------------------------------

def _add_build(sub) -> None:
    p = sub.add_parser(
        "build",
        help="build the controller and plant FMUs",
        description="Build the FMI 2.0 co-simulation FMUs from the sources in fmu_src/.",
    )
    p.add_argument("--out", metavar="DIR", type=Path, default=Path("build", "fmus"), help="output folder (default: build/fmus)")
    _common(p)
    p.set_defaults(run=_run_build)


def _run_build(args: argparse.Namespace) -> int:
    from build_scripts.build import build_fmus  # lazy: pythonfmu is only needed here

    built = build_fmus(args.out)  # {model name: path of the .fmu}
    for name, path in built.items():
        print(f"{name}: {path}")
    return EXIT_OK


#: subcommand name -> function adding its parser (in the order of ``acrobat --help``).
COMMANDS: dict[str, Callable] = {"solve": _add_solve, "build": _add_build}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="acrobat",
        description="Time-optimal posture control of a two-link free-flying acrobat (Mita, Hyon, Nam, IEEE T-RA 2001).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add in COMMANDS.values():
        add(sub)
    return parser


def _fail(args: argparse.Namespace, err: BaseException, status: int) -> int:
    if getattr(args, "debug", False):
        traceback.print_exception(err)
    prog = f"acrobat {args.command}"
    if isinstance(err, ProblemError):
        source = err.source or getattr(args, "file", None)
        where = f"{source}: " if source and err.field != "FILE" else ""
        line = f"{where}{err}"
    elif isinstance(err, ParameterError):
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
    except (ProblemError, ParameterError) as err:
        return _fail(args, err, EXIT_BAD_INPUT)
    except Exception as err:  # one line, not a traceback, unless --debug
        return _fail(args, err, EXIT_FAILED)


if __name__ == "__main__":
    sys.exit(main())
