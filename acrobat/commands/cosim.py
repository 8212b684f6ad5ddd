"""``acrobat cosim SSPFILE ...``: ``python -m cosim`` under acrobat's name.

The command is the generic master's (:mod:`cosim.cli`): the same options, files, stdout and exit
statuses; here its messages start with ``acrobat cosim:`` and its output folders take acrobat's lock
(``.acrobat.lock``), the one the other subcommands take.
"""
from __future__ import annotations

import argparse

NAME = "cosim"


def add_parser(subparsers) -> argparse.ArgumentParser:
    from cosim import cli

    p = subparsers.add_parser(NAME, help=cli.HELP, description=cli.DESCRIPTION)
    cli.add_arguments(p)
    return p


def run(args: argparse.Namespace) -> int:
    from cosim import cli

    return cli.run(args, prog=f"acrobat {NAME}")
