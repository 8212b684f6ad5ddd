"""The controller FMU's linux64 binary becomes a small C loader (fmu_src/c/pythonfmu_loader/) in front of pythonfmu's.

pythonfmu's library does not link libpython, so outside a Python process it fails to load unless the
host sets LD_PRELOAD, PYTHONHOME and PYTHONPATH. :func:`install_loader` rewrites a built
AcrobatController.fmu: pythonfmu's library moves to ``binaries/linux64/pythonfmu/libpythonfmu-export.so``
and the loader, compiled by the plant's toolchain (Zig, glibc 2.17), takes its place as
``binaries/linux64/AcrobatController.so``. The loader finds and loads a CPython 3.10+ by itself and
forwards every FMI call (see loader.c). The archive is rewritten to a temporary name and renamed.

win64 keeps pythonfmu's own DLL (it imports ``python3.dll``): a loader for it could not be run here
(no Windows CPython is reachable from the package registries this project builds from).
"""
from __future__ import annotations

import tempfile
import zipfile
from pathlib import Path

from . import toolchain
from .plant_fmu import fmi_headers

__all__ = ["LOADER_SOURCE", "RUNTIME_ENTRY", "install_loader"]

REPO = Path(__file__).resolve().parent.parent
LOADER_DIR = REPO / "fmu_src" / "c" / "pythonfmu_loader"
LOADER_SOURCE = LOADER_DIR / "loader.c"
#: where pythonfmu's own linux64 library goes inside the archive
RUNTIME_ENTRY = "binaries/linux64/pythonfmu/libpythonfmu-export.so"


def install_loader(fmu: Path, model_identifier: str = "AcrobatController") -> Path:
    """Put the loader in front of pythonfmu's linux64 library inside ``fmu`` (in place); returns ``fmu``."""
    entry = f"binaries/linux64/{model_identifier}.so"
    with tempfile.TemporaryDirectory(prefix="acrobat_loader_") as tmp:
        loader = Path(tmp) / f"{model_identifier}.so"
        target = toolchain.Target("x86_64-linux-gnu.2.17", ".so", ("-ldl",))
        toolchain.finish(toolchain.compile_shared(target, [LOADER_SOURCE], [LOADER_DIR, fmi_headers()], loader))
        partial = fmu.with_name(f".{fmu.name}.partial")
        with zipfile.ZipFile(fmu) as old, zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as new:
            names = old.namelist()
            if entry not in names:
                raise FileNotFoundError(f"`{entry}` is not in {fmu}: not a pythonfmu FMU with a linux64 binary")
            for info in old.infolist():
                data = old.read(info)
                if info.filename == entry:
                    new.writestr(zipfile.ZipInfo(RUNTIME_ENTRY, info.date_time), data, zipfile.ZIP_DEFLATED)
                    new.write(loader, entry)
                else:
                    new.writestr(info, data)
        partial.replace(fmu)
    return fmu
