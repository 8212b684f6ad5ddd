"""``acrobat solve [FILE] [--json]``: the time-optimal solution (section III) of a problem file."""
from __future__ import annotations

import argparse

from ..problem import load_problem, solve_problem
from ..report import solution_json, solution_table
from ._common import EXIT_OK, add_debug, add_problem_file

NAME = "solve"


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        NAME,
        help="print the time-optimal solution of a problem file",
        description="Solve the time-optimal posture-control problem (section III of Mita, Hyon, Nam 2001): "
        "case, switch times and states, terminal time T, arcs.",
    )
    add_problem_file(p)
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    add_debug(p)
    return p


def run(args: argparse.Namespace) -> int:
    problem = load_problem(args.file)
    solution = solve_problem(problem)
    if args.json:
        print(solution_json(solution))
    else:
        title = str(args.file) if args.file is not None else "the paper's diver example (section III-B)"
        print(solution_table(problem, solution, title))
    return EXIT_OK
