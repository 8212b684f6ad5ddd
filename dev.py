#!/usr/bin/env python3
"""Set up the project on a fresh clone and run it: ``python3 dev.py run`` or ``python3 dev.py test``.

Needs only python3. Creates ``.venv/`` beside this file, installs the project with its test and plot
extras into it (editable, so the tests, the FMU builds and the command line all use these sources),
installs the Debian packages the tests need when they are missing (``libtbb12``: ecospy, one of the
outside FMI importers, links it; ``wine64``: the win64 plant binary is run under it), then runs the
main job or the whole test suite.

The main job (``run`` alone) is the paper's diver example co-simulated through both FMUs:
``acrobat simulate --out results --plot --animate``. ``run`` with arguments runs ``acrobat`` with
them instead (``python3 dev.py run solve --json``); ``test`` passes its arguments to pytest
(``python3 dev.py test -k paper``), which runs on every core (``-n auto``) unless they say ``-n``.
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
#: ``python3 dev.py run`` with no arguments: the diver through both FMUs and the master, with pictures
MAIN_JOB = ["simulate", "--out", "results", "--plot", "--animate"]
STAMP = VENV / ".installed-pyproject"


class SetupError(Exception):
    """A set-up step failed; the message is the one line dev.py prints."""


def _run(cmd: list[str], hint: str = "", **kw) -> None:
    print("+", " ".join(cmd), flush=True)
    status = subprocess.run(cmd, **kw).returncode
    if status != 0:
        raise SetupError(f"`{' '.join(cmd)}` failed with exit status {status}" + (f"; {hint}" if hint else ""))


#: Debian package -> how to tell it is there (a shared library ldconfig knows, or a program: on PATH or
#: at that path; Debian's wine64 puts its loader in /usr/lib/wine, not on PATH)
DEBIAN_PACKAGES = {"libtbb12": ("library", "libtbb.so.12"), "wine64": ("program", "/usr/lib/wine/wine64")}


def _missing_debian_packages() -> list[str]:
    ldconfig = shutil.which("ldconfig") or "/sbin/ldconfig"
    libraries = subprocess.run([ldconfig, "-p"], capture_output=True, text=True).stdout if os.path.exists(ldconfig) else ""
    missing = []
    for package, (kind, name) in DEBIAN_PACKAGES.items():
        if kind == "library":
            found = name in libraries
        else:
            found = shutil.which(Path(name).name) is not None or Path(name).is_file()
        if not found:
            missing.append(package)
    return missing


def _ensure_debian_packages() -> None:
    """ecospy links libtbb.so.12 (libtbb12); the win64 plant binary is tested under wine64."""
    missing = _missing_debian_packages()
    if not missing:
        return
    if shutil.which("apt-get") is None or os.geteuid() != 0:
        raise SetupError(f"Debian packages missing: {' '.join(missing)} (needed by the tests); install them, "
                         f"e.g. `sudo apt-get install --no-install-recommends {' '.join(missing)}`")
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    _run(["apt-get", "update", "-qq"], env=env)
    _run(["apt-get", "install", "-y", "-qq", "--no-install-recommends", *missing], env=env)


def _ensure_venv() -> None:
    if not (BIN / "python").exists():
        _run([sys.executable, "-m", "venv", str(VENV)], hint="on Debian/Ubuntu install python3-venv; then delete .venv/ and retry")
    spec = (ROOT / "pyproject.toml").read_text()
    if not STAMP.exists() or STAMP.read_text() != spec:
        _run([str(BIN / "python"), "-m", "pip", "install", "-q", "--upgrade", "pip"])
        _run([str(BIN / "python"), "-m", "pip", "install", "-q", "-e", f"{ROOT}[test,plot]"], hint="see pip's message above")
        STAMP.write_text(spec)
    _ensure_debian_packages()
    # Zig's first compile for each target builds that target's C runtime (one to two minutes of CPU):
    # done here, not inside a test (every compile runs in one folder, build_scripts.toolchain.COMPILE_DIR,
    # so the tests' builds find what this put in the cache). Every time, not only after an install
    # (0.3 s when the cache holds them): a machine can keep .venv/ and still find Zig's cache cold
    # (seen here in a new session: the suite's first build took 64 s of CPU instead of 3 s)
    _run([str(BIN / "python"), "-m", "build_scripts.toolchain"], cwd=ROOT, stdout=subprocess.DEVNULL)


#: the wine prefix the tests run Windows programs in (tests/test_plant_fmu.py), one per machine like Zig's cache
WINE_PREFIX = Path.home() / ".cache" / "acrobat" / "wine-prefix"


def _ensure_wine_prefix() -> None:
    """Wine's first start in a new prefix writes the prefix (seconds to a minute): done here, once, not
    inside a test."""
    if (WINE_PREFIX / "system.reg").exists():
        return
    wine = shutil.which("wine64") or "/usr/lib/wine/wine64"
    wineserver = shutil.which("wineserver") or "/usr/lib/wine/wineserver"
    WINE_PREFIX.parent.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, WINEPREFIX=str(WINE_PREFIX), WINEDEBUG="-all")
    _run([wine, "wineboot", "--init"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _run([wineserver, "-w"], env=env)  # wineboot returns before the prefix is written


def _ensure_stock_venv() -> None:
    """The tests' second venv (a stock CPython with only libcosimpy and ecospy, ``.venv-stock/``) made
    here, once, not inside a test (a venv and a pip install: seconds to a minute on a bare machine);
    ``tests/importer_helpers.py`` says what it holds and makes it again when its pins change."""
    _run([str(BIN / "python"), "tests/importer_helpers.py"], cwd=ROOT, stdout=subprocess.DEVNULL,
         hint="the tests' second venv needs pip to reach the package index")


#: the project's packages (pyproject.toml's packages.find), byte-compiled by :func:`_byte_compile`
PACKAGES = ("controller", "plant", "cosim", "acrobat", "fmu_src", "build_scripts")


def _byte_compile() -> None:
    """The project's modules compiled to ``__pycache__`` (only those changed since: compileall looks at
    the mtimes). The project is installed editable, so pip compiles none of them, and where
    PYTHONDONTWRITEBYTECODE is set (as on these machines) no process writes them either: each of the
    few hundred interpreters the tests start (the command line, sweep workers, isolated runs)
    compiled them from source again, about 60 ms each."""
    _run([str(BIN / "python"), "-m", "compileall", "-q", *PACKAGES], cwd=ROOT, stdout=subprocess.DEVNULL)


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in {"run", "test"}:
        print(__doc__)
        return 2
    if sys.version_info < (3, 11):
        print(f"dev.py: error: needs Python >= 3.11 (this is {sys.version.split()[0]}); run it with a newer python3", file=sys.stderr)
        return 2
    try:
        _ensure_venv()
    except SetupError as err:
        print(f"dev.py: error: {err}", file=sys.stderr)
        return 1
    env = dict(os.environ, PATH=f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}", MPLBACKEND="Agg")
    if argv[0] == "test":
        try:
            _ensure_wine_prefix()
            _ensure_stock_venv()
            _byte_compile()
        except SetupError as err:
            print(f"dev.py: error: {err}", file=sys.stderr)
            return 1
    if argv[0] == "run":
        cmd = [str(BIN / "acrobat"), *(argv[1:] or MAIN_JOB)]
    else:
        # the suite runs on every core (pytest-xdist) unless the arguments choose otherwise
        parallel = [] if any(a.startswith("-n") or a == "--numprocesses" for a in argv[1:]) else ["-n", "auto"]
        cmd = [str(BIN / "python"), "-m", "pytest", *parallel, *argv[1:]]
    return subprocess.run(cmd, cwd=ROOT, env=env).returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
