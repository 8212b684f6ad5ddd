"""Build AcrobatController.fmu and AcrobatPlant.fmu (FMI 2.0 co-simulation, pythonfmu) from the sources.

    python -m build_scripts.build [--out DIR]        (default build/fmus)

Each FMU carries, under ``resources/``: its script (``acrobat_controller_fmu.py`` /
``acrobat_plant_fmu.py``, unique module names), the shared helper ``acrobat_fmu_support.py``,
copies of the repository's ``controller/`` and ``plant/`` packages in ``acrobat_bundle/`` (no
``__pycache__``; imported in isolation, see ``fmu_src/acrobat_fmu_support.py``), pythonfmu's
runtime and a ``requirements.txt`` for ``pythonfmu deploy``. Capability flags are passed to the
builder explicitly (it rewrites them after the slave's ``to_xml``).
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
from pathlib import Path

from build_scripts.controller_doc import add_documentation

REPO = Path(__file__).resolve().parent.parent
FMU_SRC = REPO / "fmu_src"
SUPPORT = FMU_SRC / "acrobat_fmu_support.py"
#: FMU model name -> its slave script in fmu_src/
SCRIPTS: dict[str, Path] = {
    "AcrobatController": FMU_SRC / "acrobat_controller_fmu.py",
    "AcrobatPlant": FMU_SRC / "acrobat_plant_fmu.py",
}
#: the pure packages bundled into both FMUs (the plant uses controller.body)
BUNDLED_PACKAGES = ("controller", "plant")
BUNDLE_DIR = "acrobat_bundle"  # must match acrobat_fmu_support.BUNDLE_DIR (checked by a test)
REQUIREMENTS = "numpy>=2.4\nscipy>=1.17\n"
#: the controller FMU bundles only ``controller`` (its scalar law runs on math) and needs no package
CONTROLLER_PACKAGES = ("controller",)
CONTROLLER_REQUIREMENTS = "# AcrobatController needs CPython >= 3.10 and its standard library only: nothing to install\n"
DEFAULT_OUT = "build/fmus"

__all__ = ["build_fmus", "build_all", "write_system_ssp", "fmus_are_stale", "source_files", "capability_flags", "main"]

_IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", "*.pyo")


def capability_flags() -> dict[str, bool]:
    """The flags both FMUs declare (read from the shared helper, the one place they are set)."""
    from fmu_src.acrobat_fmu_support import CAPABILITY_FLAGS  # noqa: PLC0415  (pythonfmu needed only here)

    return dict(CAPABILITY_FLAGS)


def source_files() -> list[Path]:
    """Every file an FMU is built from: the scripts, the helper, the bundled packages and this builder."""
    files = [SUPPORT, Path(__file__).resolve(), Path(__file__).resolve().parent / "controller_doc.py", *SCRIPTS.values()]
    for package in BUNDLED_PACKAGES:
        files += [p for p in sorted((REPO / package).rglob("*.py")) if "__pycache__" not in p.parts]
    return files


def fmus_are_stale(out_dir: str | os.PathLike = DEFAULT_OUT) -> bool:
    """True if an FMU is missing from ``out_dir`` or older than any of its sources."""
    out = Path(out_dir)
    fmus = [out / f"{name}.fmu" for name in SCRIPTS]
    if not all(f.is_file() for f in fmus):
        return True
    newest_source = max(p.stat().st_mtime for p in source_files())
    return min(f.stat().st_mtime for f in fmus) < newest_source


def _stage_bundle(stage: Path, packages=BUNDLED_PACKAGES, requirements_text=REQUIREMENTS) -> list[Path]:
    """Copy the bundled packages and the helper into ``stage``; returns the builder's project files."""
    bundle = stage / BUNDLE_DIR
    bundle.mkdir(parents=True)
    for package in packages:
        src = REPO / package
        if not (src / "__init__.py").is_file():
            raise FileNotFoundError(f"`{package}` package not found at {src}: the FMUs bundle it")
        shutil.copytree(src, bundle / package, ignore=_IGNORE)
    shutil.copy2(SUPPORT, stage / SUPPORT.name)
    requirements = stage / "requirements.txt"
    requirements.write_text(requirements_text)
    return [bundle, stage / SUPPORT.name, requirements]


def build_fmus(out_dir: str | os.PathLike = DEFAULT_OUT) -> dict[str, Path]:
    """Build both FMUs into ``out_dir`` (created if needed); returns ``{model name: path of the .fmu}``.

    Each FMU is written to a temporary file first and moved into place, so a failed build never
    leaves a truncated FMU that :func:`fmus_are_stale` would take for fresh. The builder imports
    the scripts; ``sys.path`` and the scripts' ``sys.modules`` entries are restored afterwards so
    that building leaves no trace in the calling process.
    """
    from pythonfmu.builder import FmuBuilder  # noqa: PLC0415

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    flags = capability_flags()
    path_before = list(sys.path)
    ours = {p.stem for p in SCRIPTS.values()} | {SUPPORT.stem}
    modules_before = {name: sys.modules[name] for name in ours if name in sys.modules}
    built: dict[str, Path] = {}
    try:
        with tempfile.TemporaryDirectory(prefix="acrobat_fmus_") as tmp:
            tmp_path = Path(tmp)
            project_files = _stage_bundle(tmp_path / "stage")
            controller_files = _stage_bundle(tmp_path / "controller_stage", CONTROLLER_PACKAGES, CONTROLLER_REQUIREMENTS)
            for name, script in SCRIPTS.items():
                staging = tmp_path / f"{name}.fmu"
                files = controller_files if name == "AcrobatController" else project_files
                FmuBuilder.build_FMU(script, dest=staging, project_files=files, **flags)
                if name == "AcrobatController":
                    add_documentation(staging)
                target = out / f"{name}.fmu"
                shutil.move(str(staging), str(target))
                built[name] = target
    finally:
        sys.path[:] = path_before
        for name in ours:
            sys.modules.pop(name, None)
        sys.modules.update(modules_before)
    return built


SYSTEM_FILE = "acrobat.ssp"


def write_system_ssp(out_dir: str | os.PathLike = DEFAULT_OUT, problem=None, *, announce_switch: bool = True) -> Path:
    """Write the acrobat system (both FMUs, their parameters, the connections) as ``out_dir/acrobat.ssp``.

    The FMUs in ``out_dir`` (built by :func:`build_fmus`) are copied into the archive. ``problem``
    defaults to the paper's diver; ``announce_switch`` (default on) also connects the announced
    switches to the plant, so that fixed-step importers (libcosim, fmpy.ssp) that run this file
    stay exact. The same file runs in :func:`cosim.read_ssp` + :func:`cosim.simulate`.
    """
    from acrobat.problem import diver_problem, solve_problem  # noqa: PLC0415
    from acrobat.simulation import acrobat_system, default_stop_time  # noqa: PLC0415
    from cosim import write_ssp  # noqa: PLC0415

    out = Path(out_dir)
    problem = problem or diver_problem()
    fmus = {name: out / f"{name}.fmu" for name in SCRIPTS}
    system = acrobat_system(problem, fmus, announce_switch=announce_switch)
    stop = default_stop_time(solve_problem(problem), problem.start_time)
    return write_ssp(system, out / SYSTEM_FILE, start_time=problem.start_time, stop_time=stop)


def build_all(out_dir: str | os.PathLike = DEFAULT_OUT) -> dict[str, Path]:
    """:func:`build_fmus` and then :func:`write_system_ssp`: ``{name: path}`` for all three files."""
    built = build_fmus(out_dir)
    built["acrobat (SSP system)"] = write_system_ssp(out_dir)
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
