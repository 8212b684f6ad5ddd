"""``acrobat compare RESULT.csv [--case NAME | --reference FILE] [--plot]``: another tool's result
against a cross-check reference; exit 0 pass, 1 fail, 2 bad input."""
from __future__ import annotations

import argparse
from pathlib import Path

from ._common import EXIT_FAILED, EXIT_OK, add_debug

NAME = "compare"


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        NAME,
        help="check another tool's result against a cross-check reference (exit 0 pass, 1 fail)",
        description="Compare RESULT.csv (cross-check CSV: header of names, time first) with a reference of "
        "acrobat build's cross-check cases: every reference signal by the cross-check band (fmpy.util.validate_signal), "
        "the arrival and the switch times against the closed form. One line per check; exit 0 if all pass, 1 if "
        "one fails, 2 on bad input. See docs/verify-import.md.",
    )
    p.add_argument("result", metavar="RESULT.csv", type=Path, help="the result to check")
    p.add_argument("--case", metavar="NAME", help="diver, singular, psi_r_nonzero, shifted_target, feedback_mismatch "
                   "(the coupled pair), or NAME/AcrobatPlant, NAME/AcrobatController (one FMU); default diver")
    p.add_argument("--reference", metavar="FILE", type=Path,
                   help="a <Model>_ref.csv written by acrobat build (its _ref.opt and ../case.json beside it) "
                   "instead of --case")
    p.add_argument("--plot", action="store_true", help="write a picture of each failing signal against its band "
                   "beside RESULT.csv")
    add_debug(p)
    return p


def run(args: argparse.Namespace) -> int:
    from ..compare import CompareError, case_reference, compare, load_reference, plot_failures

    if args.case is not None and args.reference is not None:
        raise CompareError("--case", args.case, "give --case or --reference, not both")
    ref = load_reference(args.reference) if args.reference is not None else case_reference(args.case or "diver")
    report = compare(args.result, ref)
    print("\n".join(report.lines()))
    if args.plot:
        for path in plot_failures(report):
            print(f"picture: {path}")
    return EXIT_OK if report.passed else EXIT_FAILED
