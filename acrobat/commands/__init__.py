"""The subcommands of ``acrobat``, one module each, in the order of ``acrobat --help``.

Every module has ``NAME``, ``add_parser(subparsers)`` (adds and returns its
``argparse.ArgumentParser``) and ``run(args) -> int`` (the exit status). It parses nothing itself
beyond its options, calls the library, and writes; the library modules (:mod:`acrobat.problem`,
:mod:`acrobat.simulation`, :mod:`acrobat.compare`, :mod:`cosim`) do the work. Heavy imports (fmpy,
the build) are made inside ``run``, so ``acrobat solve`` loads neither.

A new subcommand is one module here and its name in :data:`MODULES`.
"""
from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["MODULES", "load"]

#: the subcommand modules, in the order of ``acrobat --help``
MODULES = ("solve", "simulate", "cosim", "build", "compare", "sweep")


def load() -> list[ModuleType]:
    """The subcommand modules of :data:`MODULES`, imported."""
    return [importlib.import_module(f"{__name__}.{name}") for name in MODULES]
