"""The C toolchain of the FMU builds: Zig's C compiler from PyPI (the ``ziglang`` package, pinned).

A fresh clone needs no system compiler: ``python -m ziglang cc`` cross-compiles for every FMI 2.0
platform from this machine. :data:`PLATFORMS` maps an FMI platform folder to its Zig targets:

* ``linux64``: ``x86_64-linux-gnu.2.17``, linked against glibc 2.17's symbol versions, so the binary
  loads on every living Linux distribution; C only, no libstdc++.
* ``win64``: ``x86_64-windows-gnu``, importing only KERNEL32 and the Universal C runtime
  (``api-ms-win-crt-*``, part of Windows 10 and later).
* ``darwin64``: ``x86_64-macos`` and ``aarch64-macos`` merged into one universal ("fat") Mach-O file
  that loads on Intel and Apple-silicon Macs (:func:`write_universal_macho`; Zig has no ``lipo``).

Compilation is warning-free by rule (``-Wall -Wextra -Werror``), C99, with floating-point contraction
off (``-ffp-contract=off``: no fused multiply-add on any target, so every platform rounds like the
Python reference), and only the ``FMI2_Export`` functions visible. The first build on a machine fills
Zig's cache with each target's C runtime (about a minute for all targets); later builds take well
under a second per binary. Every compile runs in one fixed folder, :data:`COMPILE_DIR`, whatever
folder the build was started from (see there).
"""
from __future__ import annotations

import os
import shutil
import struct
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

__all__ = ["Target", "PLATFORMS", "PLATFORMS_FMI3", "ZIG_VERSION", "COMPILE_DIR", "ToolchainError", "zig_version",
           "zig_cc", "compile_shared", "finish", "write_universal_macho"]

#: the ziglang release the builds are made and tested with (pyproject.toml pins the same)
ZIG_VERSION = "0.17.1"

#: The working folder of every compile: the file system's root. Zig's cache files the C runtime it
#: builds for a target under the path of its own library folder as seen from the compiler's working
#: folder (measured: the same compile run from /tmp/p2/ub and from /tmp/p2/xx shares one cache
#: entry; run from /tmp, or from the repository, it builds the runtime again: a minute for Windows).
#: One fixed folder lets every build, started from wherever, and dev.py's warm-up share the cache.
COMPILE_DIR = Path(os.path.abspath(os.sep))

CFLAGS = ("-std=c99", "-O2", "-g0", "-s", "-Wall", "-Wextra", "-Werror", "-fvisibility=hidden", "-ffp-contract=off")


@dataclass(frozen=True)
class Target:
    """One Zig target: its triple, the shared library's suffix and extra linker arguments."""

    triple: str
    suffix: str
    libraries: tuple[str, ...] = ()


#: FMI 2.0 platform folder -> the targets whose binaries make its file (several: a universal binary)
PLATFORMS: dict[str, tuple[Target, ...]] = {
    "linux64": (Target("x86_64-linux-gnu.2.17", ".so", ("-lm",)),),
    "win64": (Target("x86_64-windows-gnu", ".dll"),),
    "darwin64": (Target("x86_64-macos", ".dylib"), Target("aarch64-macos", ".dylib")),  # + its install name
}


#: FMI 3.0 platform tuple -> its target (FMI 3.0 has a folder per architecture: no universal file)
PLATFORMS_FMI3: dict[str, tuple[Target, ...]] = {
    "x86_64-linux": (Target("x86_64-linux-gnu.2.17", ".so", ("-lm",)),),
    "aarch64-linux": (Target("aarch64-linux-gnu.2.17", ".so", ("-lm",)),),
    "x86_64-windows": (Target("x86_64-windows-gnu", ".dll"),),
    "x86_64-darwin": (Target("x86_64-macos", ".dylib"),),
    "aarch64-darwin": (Target("aarch64-macos", ".dylib"),),
}


class ToolchainError(RuntimeError):
    """The compiler is missing or refused the sources; the message is its first lines."""


def _zig() -> list[str]:
    return [sys.executable, "-m", "ziglang"]


def zig_version() -> str:
    """The version of the Zig compiler this Python runs (``ToolchainError`` if ``ziglang`` is missing)."""
    try:
        done = subprocess.run([*_zig(), "version"], capture_output=True, text=True, check=False)
    except OSError as exc:  # pragma: no cover - sys.executable always exists
        raise ToolchainError(f"cannot run Zig: {exc}") from None
    if done.returncode != 0:
        raise ToolchainError("Zig's C compiler is missing: `pip install ziglang==" + ZIG_VERSION + "` "
                             f"(python -m ziglang said: {done.stderr.strip().splitlines()[-1:] or ['nothing']})")
    return done.stdout.strip()


def zig_cc(args: list[str]) -> subprocess.Popen:
    """Start ``zig cc`` with ``args`` in :data:`COMPILE_DIR` (so every path in ``args`` must be
    absolute); stdout and stderr are pipes of text."""
    return subprocess.Popen([*_zig(), "cc", *args], cwd=COMPILE_DIR, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def compile_shared(target: Target, sources: list[Path], include_dirs: list[Path], output: Path,
                   defines: dict[str, str] | None = None) -> subprocess.Popen:
    """Start compiling ``sources`` into the shared library ``output`` for ``target``; returns the process.

    Each compile runs in its own scratch folder (Zig writes ``.pdb``/``.lib`` beside a Windows DLL);
    :func:`finish` waits for it and moves only the library to ``output``.
    """
    scratch = Path(tempfile.mkdtemp(prefix="acrobat_cc_")).resolve()
    built = scratch / output.name
    args = ["-target", target.triple, "-shared", *CFLAGS]
    if not target.triple.startswith("x86_64-windows"):
        args.append("-fPIC")
    args += [f"-I{Path(d).resolve()}" for d in include_dirs]
    args += [f"-D{k}={v}" for k, v in (defines or {}).items()]
    args += ["-o", str(built), *(str(Path(s).resolve()) for s in sources), *target.libraries]
    if target.suffix == ".dylib":  # the library's own name, not the scratch path (reproducible, relocatable)
        args.append(f"-Wl,-install_name,@rpath/{output.name}")
    process = zig_cc(args)
    process.acrobat_job = (scratch, built, output, target)  # type: ignore[attr-defined]
    return process


def finish(process: subprocess.Popen) -> Path:
    """Wait for a :func:`compile_shared` job; the library at its output path, or ``ToolchainError``."""
    scratch, built, output, target = process.acrobat_job  # type: ignore[attr-defined]
    try:
        _, err = process.communicate()
        if process.returncode != 0 or not built.is_file():
            lines = [line for line in err.splitlines() if line.strip()][:6]
            raise ToolchainError(f"zig cc -target {target.triple} failed (exit {process.returncode}): " + " | ".join(lines))
        output.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(built), str(output))
        return output
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


# Mach-O CPU types (mach/machine.h)
_CPU_TYPES = {0x01000007: "x86_64", 0x0100000C: "arm64"}
_MH_MAGIC_64 = 0xFEEDFACF
_FAT_MAGIC = 0xCAFEBABE
_ALIGN = 14  # 2**14 = 16 KiB: the page size of arm64 macOS, what lipo uses for it


def write_universal_macho(slices: list[Path], output: Path) -> Path:
    """Merge thin 64-bit Mach-O files (one per architecture) into one universal binary at ``output``.

    The format (mach-o/fat.h): a big-endian ``fat_header`` (magic, count), one ``fat_arch`` per slice
    (cputype, cpusubtype, offset, size, log2 alignment), then each slice at its aligned offset.
    """
    entries, blobs = [], []
    offset = 8 + 20 * len(slices)
    for path in slices:
        data = path.read_bytes()
        magic, cputype, cpusubtype = struct.unpack_from("<III", data, 0)
        if magic != _MH_MAGIC_64 or cputype not in _CPU_TYPES:
            raise ToolchainError(f"{path.name}: not a thin 64-bit Mach-O file for x86_64 or arm64")
        offset = -(-offset // (1 << _ALIGN)) * (1 << _ALIGN)
        entries.append(struct.pack(">iiIII", cputype, cpusubtype, offset, len(data), _ALIGN))
        blobs.append((offset, data))
        offset += len(data)
    out = bytearray(struct.pack(">II", _FAT_MAGIC, len(slices)) + b"".join(entries))
    for start, data in blobs:
        out += b"\0" * (start - len(out)) + data
    output.parent.mkdir(parents=True, exist_ok=True)
    output.write_bytes(bytes(out))
    return output


def warm_cache() -> list[str]:
    """Compile a one-line library for every target the builds use, in parallel, so that Zig's cache holds
    each target's C runtime (about a minute on a new machine, nothing after). Returns the triples."""
    targets = {t.triple: t for group in (*PLATFORMS.values(), *PLATFORMS_FMI3.values()) for t in group}
    with tempfile.TemporaryDirectory(prefix="acrobat_zig_warm_") as tmp:
        source = Path(tmp) / "warm.c"
        # one exported function: Zig 0.17.1's Mach-O linker crashes (SIGSEGV) on a dylib that exports nothing
        source.write_text("#include <math.h>\n#include <stdio.h>\n__attribute__((visibility(\"default\"))) "
                          "int warm(double x) { return snprintf(0, 0, \"%g\", sin(x)); }\n")
        jobs = [compile_shared(t, [source], [], Path(tmp) / t.triple / f"warm{t.suffix}") for t in targets.values()]
        # and a Windows program (its start-up objects are their own first compile: the tests build a
        # win64 FMI host to run under wine)
        main = Path(tmp) / "main.c"
        main.write_text("int main(void) { return 0; }\n")
        program = zig_cc(["-target", "x86_64-windows-gnu", "-O2", "-o", str(Path(tmp).resolve() / "main.exe"),
                          str(main.resolve())])
        for job in jobs:
            finish(job)
        _, err = program.communicate()
        if program.returncode != 0:
            raise ToolchainError(f"zig cc -target x86_64-windows-gnu (a program) failed: {err.strip()[:300]}")
    return sorted(targets)


if __name__ == "__main__":  # python -m build_scripts.toolchain: warm Zig's cache (dev.py's set-up)
    zig_version()
    print("Zig's cache holds the C runtimes of " + ", ".join(warm_cache()))
