"""What pythonfmu 0.7.0 needs worked around in the controller FMU (measured, docs/fmi-findings.md).

* All pythonfmu FMUs of a process share one interpreter and one ``sys.modules``: the bundled
  ``controller`` package (``resources/acrobat_bundle``, :data:`BUNDLE_DIR`) and the FMU's own copy
  of pythonfmu (``resources/pythonfmu``, :func:`own_pythonfmu`) are imported by
  :func:`isolated_import` and never left in ``sys.modules``; these modules and the script carry
  names no other FMU is likely to use.
* pythonfmu re-runs the script's text at every instantiation and leaks each run's classes:
  :func:`keep_first_definitions`, the script's last line.
* Its runtime writes to freed memory at process exit: :func:`guard_runtime_exit`, at each
  instantiation.

Standard library only (the builder imports :data:`BUNDLE_DIR` from here).
"""
from __future__ import annotations

import atexit
import ctypes
import importlib
import os
import sys
import threading
from pathlib import Path
from types import ModuleType
from typing import Iterable

__all__ = ["BUNDLE_DIR", "bundle_root", "isolated_import", "own_pythonfmu", "keep_first_definitions",
           "guard_runtime_exit"]

#: Name of the folder under ``resources/`` holding copies of the repository's pure packages.
BUNDLE_DIR = "acrobat_bundle"


def bundle_root(script_file: str | Path) -> Path:
    """Where ``controller/`` and ``plant/`` are: ``resources/acrobat_bundle`` inside an FMU, the
    repository root when the script runs from ``fmu_src/`` (unit tests, the builder's first import)."""
    here = Path(script_file).resolve().parent
    bundled = here / BUNDLE_DIR
    return bundled if bundled.is_dir() else here.parent


def _owned(name: str, packages: Iterable[str]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in packages)


#: One isolated import at a time in the process: the two FMUs' first instantiations in two threads
#: (two masters at once) stashed each other's half-imported packages (ImportError, fmi2Fatal; reproduced).
_IMPORT_LOCK = threading.RLock()


def isolated_import(root: str | Path, packages: Iterable[str]) -> dict[str, ModuleType]:
    """Import ``packages`` (and their submodules) from ``root`` without touching anyone else's modules.

    Any ``sys.modules`` entries with those names (another FMU's ``controller``, the host's own
    ``plant``...) are stashed, ``root`` goes to ``sys.path[0]``, the packages are imported, and then
    ``sys.modules`` and ``sys.path`` are put back exactly as they were (only the entry added here is
    removed, so another thread's change to ``sys.path`` meanwhile stays). The returned module objects
    keep working because every import inside the packages is at module top (checked by a test).
    Returns ``{dotted name: module}`` for the packages and all submodules they loaded. Serialized by
    a process-wide lock; a host thread importing its own ``controller`` or ``plant`` lazily while an
    FMU's first instantiation runs may get the bundled copy (the same code).
    """
    with _IMPORT_LOCK:
        return _isolated_import(root, packages)


def _isolated_import(root: str | Path, packages: Iterable[str]) -> dict[str, ModuleType]:
    packages = tuple(packages)
    root = str(root)
    stashed = {name: sys.modules.pop(name) for name in list(sys.modules) if _owned(name, packages)}
    sys.path.insert(0, root)
    importlib.invalidate_caches()
    try:
        for name in packages:
            importlib.import_module(name)
        loaded = {name: mod for name, mod in sys.modules.items() if _owned(name, packages)}
    finally:
        for name in [n for n in sys.modules if _owned(n, packages)]:
            del sys.modules[name]
        sys.modules.update(stashed)
        try:
            sys.path.remove(root)
        except ValueError:  # pragma: no cover - someone removed it already
            pass
        sys.path_importer_cache.pop(root, None)
    for name in packages:
        module_file = getattr(loaded[name], "__file__", None) or ""
        if not Path(module_file).resolve().is_relative_to(Path(root).resolve()):
            raise ImportError(f"`{name}` was imported from {module_file!r}, not from {root!r}")
    return loaded


#: the pythonfmu modules the slave core uses
PYTHONFMU_MODULES = ("pythonfmu", "pythonfmu.enums", "pythonfmu.variables")


def own_pythonfmu(script_file: str | Path) -> dict[str, ModuleType]:
    """pythonfmu's modules for the slave: the FMU's own copy, ``resources/pythonfmu`` beside the
    script, imported by :func:`isolated_import`; the installed pythonfmu when the script runs from
    ``fmu_src/`` (the builder, unit tests).

    A plain ``import pythonfmu`` in the script would leave the FMU's copy in the host's
    ``sys.modules`` (pythonfmu puts ``resources/`` first on ``sys.path`` before it imports the
    script): a Python host that ran this FMU and then builds an FMU of its own with
    ``pythonfmu.builder`` would build from that copy, which carries no ``resources/binaries``,
    and get an FMU with no binary for any platform (reproduced). The other way round, a host that
    imported another pythonfmu version first would hand this FMU that version. pythonfmu's C++
    layer finds the slave class by the name ``Fmi2Slave`` in its ``__mro__``, not by identity, so
    the isolated copy serves it as well."""
    here = Path(script_file).resolve().parent
    if (here / "pythonfmu" / "__init__.py").is_file():
        loaded = isolated_import(here, ["pythonfmu"])
    else:
        loaded = {name: importlib.import_module(name) for name in PYTHONFMU_MODULES}
    return {name: loaded[name] for name in PYTHONFMU_MODULES}


def keep_first_definitions() -> None:
    """The last line of each slave script: undo what pythonfmu leaks when it re-runs the script.

    pythonfmu 0.7.0 runs the script's text again at every fmi2Instantiate, in the cached module's
    globals with a fresh locals dict, and its C++ class finder keeps a never-released list of the
    MRO of every class that run defines: each run's classes, their methods and code objects stay
    alive, about 40 KB per instantiation (measured, tests/test_endurance.py). In such a re-run
    (locals are not the globals) every class the run defined again is replaced in the run's
    namespace by the module's first definition, so the new copies are freed; the class finder
    then names the first class, which is the one it uses anyway (it reads it from the module).

    The same class finder also releases a reference it does not own: the module's globals dict
    (``PyModule_GetDict`` is borrowed), one per run. The leaked methods (each holding the dict as
    ``__globals__``) used to cover that; freeing them without giving the reference back frees the
    module's globals after a few instantiations (segfault, reproduced). So each re-run gives one
    reference back (``Py_IncRef``). A normal import (the builder, tests) is left alone.
    """
    frame = sys._getframe(1)
    try:
        local, glob = frame.f_locals, frame.f_globals
        if local is glob:
            return
        ctypes.pythonapi.Py_IncRef(ctypes.py_object(glob))
        module = glob.get("__name__")
        for name, value in list(local.items()):
            first = glob.get(name)
            if (isinstance(value, type) and isinstance(first, type) and value is not first
                    and value.__module__ == module):
                local[name] = first
    finally:
        del frame


#: pythonfmu runtimes (``binaries/linux64/*.so``) of the instances created in this process, by
#: the names the dynamic loader filed them under (:func:`_loaded_name`)
_RUNTIMES: set[str] = set()
_RUNTIMES_LOCK = threading.Lock()
_RUNTIMES_GUARDED = False
#: the ``resources`` folders looked at already (one look per extracted FMU, not per instance)
_RESOURCES_SEEN: set[str] = set()


def guard_runtime_exit(resources: str | os.PathLike | None) -> None:
    """Called at each instantiation: make the process exit safe from pythonfmu's runtime.

    pythonfmu 0.7.0's binary writes to freed memory at process exit (valgrind, reproduced): its
    static ``std::shared_ptr`` to the interpreter state is destroyed by the C exit handlers, then
    its ELF destructor ``finalizePythonInterpreter`` resets that same, already destroyed pointer
    and decrements a 32-bit count inside the freed 128-byte block. Depending on where malloc put
    the block, nothing happens (tcache) or a bin's back pointer is off by one and the process
    dies after its last line with "corrupted double-linked list" (SIGABRT). It concerns the
    runtime copies still loaded at exit: the first pythonfmu FMU loaded in the process (it owns
    the C++ unique symbols, so ``dlclose`` leaves it mapped) and any never freed; a copy unloaded
    by ``dlclose`` runs the two in the safe order. When the host is a Python program, each runtime
    of these FMUs still loaded at the interpreter's exit is given its ``finalizePythonInterpreter``
    call then, while the pointer is alive, so the later C destructors find it empty (in 0.7.0 it
    only resets that pointer: a Python host's interpreter was not started by pythonfmu). The
    runtimes are remembered by the loader's own names for them (:func:`_loaded_name`). A native
    host (pythonfmu started the interpreter: ``sys.orig_argv`` empty), another pythonfmu version
    (``resources/pythonfmu/_version.py``) and other FMUs' runtimes are left alone. Never raises.
    """
    global _RUNTIMES_GUARDED
    try:
        if not resources or not sys.platform.startswith("linux") or not sys.orig_argv:
            return
        if str(resources) in _RESOURCES_SEEN:  # fmi2Reset makes a new slave: this FMU is guarded already
            return
        _RESOURCES_SEEN.add(str(resources))
        # the runtime measured; another version's finalizePythonInterpreter may do more
        if '"0.7.0"' not in (Path(resources) / "pythonfmu" / "_version.py").read_text():
            return
        # pythonfmu's runtime: beside the FMU's own binary, or behind the project's loader in pythonfmu/
        linux64 = Path(resources).parent / "binaries" / "linux64"
        libraries = {_loaded_name(p) for p in (*linux64.glob("*.so"), *linux64.glob("pythonfmu/*.so"))}
        with _RUNTIMES_LOCK:
            _RUNTIMES.update(name for name in libraries if name)
            if not _RUNTIMES_GUARDED:
                atexit.register(_release_runtimes)
                _RUNTIMES_GUARDED = True
    except Exception:  # pragma: no cover - a missing guard is no reason to fail an instantiation
        pass


_RTLD_DI_LINKMAP = 2  # <dlfcn.h>


def _loaded_name(path: Path) -> str | None:
    """The name under which the dynamic loader holds the loaded library ``path`` (its link map's
    ``l_name``: the string the importer's dlopen was given), or None if it is not loaded.

    At exit only that string finds the library again: ecos passes ``resources`` as ``//tmp/...``
    for a library it loaded as ``/tmp/...`` and has deleted the files by then, so a dlopen of the
    path read here (RTLD_NOLOAD) failed, no runtime was released, and the process died after its
    last line ("corrupted double-linked list", once in a suite run). Now, while the file exists,
    dlopen finds the loaded object by its inode whatever the spelling; dlinfo tells its name."""
    dl = ctypes.CDLL(None)
    dl.dlopen.restype, dl.dlopen.argtypes = ctypes.c_void_p, [ctypes.c_char_p, ctypes.c_int]
    dl.dlinfo.restype, dl.dlinfo.argtypes = ctypes.c_int, [ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p]
    dl.dlclose.restype, dl.dlclose.argtypes = ctypes.c_int, [ctypes.c_void_p]
    handle = dl.dlopen(os.fsencode(path), os.RTLD_LAZY | os.RTLD_NOLOAD)
    if not handle:
        return None
    try:
        link_map = ctypes.c_void_p()
        if dl.dlinfo(handle, _RTLD_DI_LINKMAP, ctypes.byref(link_map)) != 0 or not link_map.value:
            return None
        # struct link_map { ElfW(Addr) l_addr; char *l_name; ... } (<link.h>)
        name = ctypes.c_char_p.from_address(link_map.value + ctypes.sizeof(ctypes.c_void_p)).value
        return os.fsdecode(name) if name else None
    finally:
        dl.dlclose(handle)  # the reference this dlopen took: the importer's unloading stays its own


def _release_runtimes() -> list[str]:
    """Give each runtime still loaded its ``finalizePythonInterpreter`` call; returns their names."""
    with _RUNTIMES_LOCK:
        names = sorted(_RUNTIMES)
        _RUNTIMES.clear()
    released = []
    for name in names:
        try:  # RTLD_NOLOAD: only a runtime still loaded (the others already ran their destructors)
            release = ctypes.CDLL(name, mode=os.RTLD_NOLOAD).finalizePythonInterpreter
        except (OSError, AttributeError):
            continue
        try:
            release.restype = None
            release.argtypes = []
            release()
            released.append(name)
        except Exception:  # pragma: no cover - exiting anyway
            pass
    return released
