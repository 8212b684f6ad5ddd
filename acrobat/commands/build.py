"""``acrobat build [--out DIR]``: the controller and plant FMUs and acrobat.ssp, published whole."""
from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from ._common import EXIT_OK, add_debug

NAME = "build"


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        NAME,
        help="build the controller and plant FMUs",
        description="Build the FMI 2.0 co-simulation FMUs from the sources in fmu_src/.",
    )
    p.add_argument("--out", metavar="DIR", type=Path, default=Path("build", "fmus"), help="output folder (default: build/fmus)")
    add_debug(p)
    return p


def run(args: argparse.Namespace) -> int:
    from build_scripts.build import build_all  # lazy: pythonfmu is only needed here

    from ..output import OutputFolder

    with OutputFolder(args.out) as out:  # checked and locked before the build; published when complete
        built = build_all(out.staging)  # {name: path}: the two FMUs and the SSP system file
        names = {name: Path(path).relative_to(out.staging).as_posix() for name, path in built.items()}
        for staged in out.staging.iterdir():  # the builder's own scratch files stay behind
            if staged.name not in names.values():
                shutil.rmtree(staged, ignore_errors=True) if staged.is_dir() else staged.unlink()
        published = out.publish(names.values())
    for name, rel in names.items():
        print(f"{name}: {published[rel]}")
    return EXIT_OK
