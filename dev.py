#!/usr/bin/env python3
"""Set up the project on a fresh clone and run it: ``python3 dev.py run`` or ``python3 dev.py test``.

Needs only python3. Creates ``.venv/`` beside this file, installs the project with its test and plot
extras into it (editable, so the tests, the FMU builds and the command line all use these sources),
installs Debian's ``libtbb12`` when it is missing (ecospy, one of the outside FMI importers the tests
use, links it), then runs the main job or the whole test suite. Extra arguments go to the command:
``python3 dev.py test -k paper`` or ``python3 dev.py run --help``.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
BIN = VENV / "bin"
STAMP = VENV / ".installed-pyproject"


def _run(cmd: list[str], **kw) -> None:
    print("+", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, **kw)


def _ensure_libtbb() -> None:
    """ecospy's native engine links libtbb.so.12 (Debian package libtbb12)."""
    probe = subprocess.run(["/sbin/ldconfig", "-p"], capture_output=True, text=True)
    if "libtbb.so.12" in probe.stdout:
        return
    if shutil.which("apt-get") is None or os.geteuid() != 0:
        sys.exit("dev.py: libtbb12 is missing; install Debian's libtbb12 (needed by ecospy)")
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    _run(["apt-get", "update", "-qq"], env=env)
    _run(["apt-get", "install", "-y", "-qq", "libtbb12"], env=env)


def _ensure_venv() -> None:
    if not (BIN / "python").exists():
        _run([sys.executable, "-m", "venv", str(VENV)])
    spec = (ROOT / "pyproject.toml").read_text()
    if not STAMP.exists() or STAMP.read_text() != spec:
        _run([str(BIN / "python"), "-m", "pip", "install", "-q", "--upgrade", "pip"])
        _run([str(BIN / "python"), "-m", "pip", "install", "-q", "-e", f"{ROOT}[test,plot]"])
        STAMP.write_text(spec)
    _ensure_libtbb()


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in {"run", "test"}:
        print(__doc__)
        return 2
    _ensure_venv()
    env = dict(os.environ, PATH=f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}", MPLBACKEND="Agg")
    if argv[0] == "run":
        cmd = [str(BIN / "acrobat"), "solve", *argv[1:]]
    else:
        cmd = [str(BIN / "python"), "-m", "pytest", *argv[1:]]
    return subprocess.run(cmd, cwd=ROOT, env=env).returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
