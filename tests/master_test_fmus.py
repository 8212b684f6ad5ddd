"""Building the master's pythonfmu test FMUs (``tests/fmus/``).

Each carries the shared kit (``cosim_testkit.py``) and the controller FMU's pythonfmu work-arounds
(``fmu_src/acrobat_fmu_workarounds.py``), whose exit guard every test FMU installs when it is
instantiated: without it the first pythonfmu runtime loaded in a process can corrupt the heap at
that process's exit (docs/fmi-findings.md), and a child process that ran only test FMUs died
after its last line with "corrupted double-linked list" (SIGABRT) once in a suite run.
"""
from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
KIT_FILES = (ROOT / "tests" / "fmus" / "cosim_testkit.py", ROOT / "fmu_src" / "acrobat_fmu_workarounds.py")


def build_test_fmu(script: Path, dest: Path, **flags: str) -> Path:
    """``FmuBuilder.build_FMU`` of one test script with the kit files; ``flags`` are its capability flags."""
    from pythonfmu.builder import FmuBuilder

    return FmuBuilder.build_FMU(script, dest=dest, project_files=list(KIT_FILES), **flags)
