"""Build AcrobatController.fmu (pythonfmu) and AcrobatPlant.fmu (C, Zig) from the sources: FMI 2.0 co-simulation.

    python -m build_scripts.build [--out DIR]        (default build/fmus)

AcrobatController.fmu carries, under ``resources/``: its script (``acrobat_controller_fmu.py``, a
unique module name), the slave core ``acrobat_fmu_support.py`` and its helpers by job
(``acrobat_fmu_workarounds.py``, ``acrobat_fmu_state.py``, ``acrobat_fmu_description.py``), a copy
of the repository's ``controller/`` package in ``acrobat_bundle/`` (imported in isolation, see
``fmu_src/acrobat_fmu_workarounds.py``; its scalar law runs on ``math``, so a stock CPython >= 3.10
is enough), pythonfmu's runtime, checked-hash bytecode of all these for the building CPython
(:func:`add_bytecode`; other CPythons compile the sources) and a ``requirements.txt`` that asks for nothing; and an FMI
``documentation/index.html`` (:mod:`build_scripts.controller_doc`). Capability flags are passed to
the builder explicitly (it rewrites them after the slave's ``to_xml``). Its linux64 binary is a small
C loader in front of pythonfmu's (:mod:`build_scripts.controller_loader`). AcrobatPlant.fmu is compiled C for linux64, win64 and darwin64 with
its sources (:mod:`build_scripts.plant_fmu`).
"""
from __future__ import annotations

import argparse
import importlib.util
import os
import py_compile
import shutil
import sys
import tempfile
import zipfile
from pathlib import Path

from controller import solve
from fmu_src.acrobat_fmu_description import CAPABILITY_FLAGS
from fmu_src.acrobat_fmu_workarounds import BUNDLE_DIR

from . import controller_loader, plant_fmu
from .controller_doc import add_documentation
from .cross_check import write_cross_check
from .system import DIVER_SETUP, acrobat_system, default_stop_time

REPO = Path(__file__).resolve().parent.parent
FMU_SRC = REPO / "fmu_src"
#: the slave core and its three helpers by job, bundled beside the script (imported by these top-level names)
SUPPORT: tuple[Path, ...] = tuple(FMU_SRC / f"{name}.py" for name in (
    "acrobat_fmu_support", "acrobat_fmu_workarounds", "acrobat_fmu_state", "acrobat_fmu_description"))
#: pythonfmu FMU model name -> its slave script in fmu_src/
SCRIPTS: dict[str, Path] = {
    "AcrobatController": FMU_SRC / "acrobat_controller_fmu.py",
}
#: every FMU this builds, by its file's name (the plant in FMI 2.0 and in FMI 3.0)
MODELS = (*SCRIPTS, *plant_fmu.EDITIONS)
#: the pure package bundled into the controller FMU (its scalar law runs on math: no numpy)
BUNDLED_PACKAGES = ("controller",)
REQUIREMENTS = "# AcrobatController needs CPython >= 3.10 and its standard library only: nothing to install\n"
DEFAULT_OUT = "build/fmus"

__all__ = ["MODELS", "build_fmus", "add_bytecode", "build_all", "write_system_ssp", "fmus_are_stale", "source_files", "capability_flags", "main"]

_IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", "*.pyo")


def capability_flags() -> dict[str, bool]:
    """The flags the controller FMU declares (set in ``fmu_src/acrobat_fmu_description.py``, the one place)."""
    return dict(CAPABILITY_FLAGS)


def source_files() -> list[Path]:
    """Every file an FMU is built from: the scripts, their helpers, the bundled packages, the C sources, the builders."""
    here = Path(__file__).resolve().parent
    files = [*SUPPORT, *sorted(here.glob("*.py")), FMU_SRC / "model_description.py", *SCRIPTS.values(),
             *plant_fmu.SOURCE_FILES.values(), *sorted(controller_loader.LOADER_DIR.iterdir()), *sorted((REPO / "plant").glob("*.py"))]
    for package in BUNDLED_PACKAGES:
        files += [p for p in sorted((REPO / package).rglob("*.py")) if "__pycache__" not in p.parts]
    return files


def fmus_are_stale(out_dir: str | os.PathLike = DEFAULT_OUT) -> bool:
    """True if an FMU is missing from ``out_dir`` or older than any of its sources."""
    out = Path(out_dir)
    fmus = [out / f"{name}.fmu" for name in MODELS]
    if not all(f.is_file() for f in fmus):
        return True
    newest_source = max(p.stat().st_mtime for p in source_files())
    return min(f.stat().st_mtime for f in fmus) < newest_source


def _stage_bundle(stage: Path) -> list[Path]:
    """Copy the bundled packages and the helper into ``stage``; returns the builder's project files."""
    bundle = stage / BUNDLE_DIR
    bundle.mkdir(parents=True)
    for package in BUNDLED_PACKAGES:
        src = REPO / package
        if not (src / "__init__.py").is_file():
            raise FileNotFoundError(f"`{package}` package not found at {src}: the FMUs bundle it")
        shutil.copytree(src, bundle / package, ignore=_IGNORE)
    for module in SUPPORT:
        shutil.copy2(module, stage / module.name)
    requirements = stage / "requirements.txt"
    requirements.write_text(REQUIREMENTS)
    return [bundle, *(stage / module.name for module in SUPPORT), requirements]


def add_bytecode(fmu: str | os.PathLike) -> None:
    """Add to the archive ``fmu`` (in place) the bytecode of every ``resources/**.py`` for this CPython:
    ``__pycache__/<name>.<cache tag>.pyc`` beside each source, checked-hash pycs (PEP 552).

    A host whose CPython has this cache tag imports them after checking them against the source's
    hash (the extraction sets every file's mtime, so timestamp pycs would never match); any other
    CPython ignores them and compiles the sources, as without them. Measured: a fresh process's first
    instantiation of the controller 0.10 -> 0.06 s of CPU (its bundle and pythonfmu's copy are
    4000 lines compiled otherwise in every process that loads the FMU). The code objects name
    their files by the archive path (``resources/...``), not by this build's temporary folder.
    """
    fmu = Path(fmu)
    with zipfile.ZipFile(fmu) as archive:
        sources = {n: archive.read(n) for n in archive.namelist() if n.startswith("resources/") and n.endswith(".py")}
    with tempfile.TemporaryDirectory(prefix="acrobat_pyc_") as tmp, zipfile.ZipFile(fmu, "a", zipfile.ZIP_DEFLATED) as archive:
        for name, text in sorted(sources.items()):
            source = Path(tmp) / name
            source.parent.mkdir(parents=True, exist_ok=True)
            source.write_bytes(text)
            pyc = importlib.util.cache_from_source(str(source))
            py_compile.compile(str(source), cfile=pyc, dfile=name, doraise=True,
                               invalidation_mode=py_compile.PycInvalidationMode.CHECKED_HASH)
            archive.write(pyc, Path(pyc).relative_to(tmp).as_posix())


def build_fmus(out_dir: str | os.PathLike = DEFAULT_OUT) -> dict[str, Path]:
    """Build both FMUs into ``out_dir`` (created if needed); returns ``{model name: path of the .fmu}``.

    The plant is compiled first (:func:`build_scripts.plant_fmu.build_plant_fmus`: AcrobatPlant.fmu,
    FMI 2.0, and AcrobatPlant3.fmu, FMI 3.0), then the controller is built by pythonfmu.

    Each FMU is written to a temporary file first and moved into place, so a failed build never
    leaves a truncated FMU that :func:`fmus_are_stale` would take for fresh. The builder imports
    the scripts from ``fmu_src/`` (entries of the same names, left by a controller FMU this process
    ran, are set aside meanwhile); ``sys.path`` and the scripts' ``sys.modules`` entries are
    restored afterwards so that building leaves no trace in the calling process.
    """
    from pythonfmu.builder import FmuBuilder  # noqa: PLC0415

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    flags = capability_flags()
    path_before = list(sys.path)
    ours = {p.stem for p in (*SCRIPTS.values(), *SUPPORT)}
    # out of sys.modules while building: an FMU this process ran left its own copies under these
    # names (bound to that FMU's pythonfmu), and the builder must import fmu_src's
    modules_before = {name: sys.modules.pop(name) for name in ours if name in sys.modules}
    built: dict[str, Path] = plant_fmu.build_plant_fmus(out)
    try:
        with tempfile.TemporaryDirectory(prefix="acrobat_fmus_") as tmp:
            tmp_path = Path(tmp)
            project_files = _stage_bundle(tmp_path / "stage")
            for name, script in SCRIPTS.items():
                staging = tmp_path / f"{name}.fmu"
                FmuBuilder.build_FMU(script, dest=staging, project_files=project_files, **flags)
                controller_loader.install_loader(staging, name)  # linux64: finds a CPython by itself
                add_bytecode(staging)
                add_documentation(staging)
                target = out / f"{name}.fmu"
                shutil.move(str(staging), str(target))
                built[name] = target
    finally:
        sys.path[:] = path_before
        for name in ours:
            sys.modules.pop(name, None)
        sys.modules.update(modules_before)
    return {name: built[name] for name in MODELS}  # the controller first, as listed


SYSTEM_FILE = "acrobat.ssp"


def write_system_ssp(out_dir: str | os.PathLike = DEFAULT_OUT, problem=None, *, announce_switch: bool = True) -> Path:
    """Write the acrobat system (both FMUs, their parameters, the connections) as ``out_dir/acrobat.ssp``.

    The FMUs in ``out_dir`` (built by :func:`build_fmus`) are copied into the archive. ``problem``
    (a :class:`build_scripts.system.PairSetup`, such as an ``acrobat.problem.Problem``) defaults to
    the paper's diver; ``announce_switch`` (default on)
    also connects the announced switches to the plant, so that fixed-step importers (libcosim,
    fmpy.ssp) that run this file stay exact. The same file runs in :func:`cosim.read_ssp` +
    :func:`cosim.simulate`.
    """
    from cosim import write_ssp  # noqa: PLC0415  (fmpy's import only when a system file is written)

    out = Path(out_dir)
    problem = problem or DIVER_SETUP
    fmus = {name: out / f"{name}.fmu" for name in MODELS}
    system = acrobat_system(problem, fmus, announce_switch=announce_switch)
    solution = solve(problem.body, problem.P0, problem.u_max, problem.q0, problem.q_r, target=problem.target,
                     fold_margin=problem.fold_margin)
    stop = default_stop_time(solution, problem.start_time)
    return write_ssp(system, out / SYSTEM_FILE, start_time=problem.start_time, stop_time=stop)


def build_all(out_dir: str | os.PathLike = DEFAULT_OUT) -> dict[str, Path]:
    """:func:`build_fmus` and then :func:`write_system_ssp`: ``{name: path}`` for all three files."""
    built = build_fmus(out_dir)
    built["acrobat (SSP system)"] = write_system_ssp(out_dir)
    built.update(write_cross_check(out_dir))
    return built


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m build_scripts.build", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    args = parser.parse_args(argv)
    try:
        built = build_all(args.out)
    except Exception as exc:  # one line a person can act on
        print(f"error: building the FMUs failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    for name, path in built.items():
        print(f"{name}: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
