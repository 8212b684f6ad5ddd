"""One FMU instance for the master: loading with fmpy, logging into Python ``logging``, prebuilt
ctypes calls for the step loop, FMU state save/restore.

Loading uses fmpy's own API (``read_model_description``, ``extract``, ``FMU2Slave``); the step
loop calls the ctypes functions fmpy loaded (``slave.dll.fmi2DoStep`` etc., the same objects
fmpy's ``_call`` uses) directly, so no Python wrapper allocates per step, and checks the returned
status itself.

Repeated runs in one process (measured with the acrobat FMUs, tests/test_endurance.py)
    Checking and extracting an archive, reading its modelDescription.xml and removing the folder
    again cost about 60 % of a short run (rmdir is slow on overlay file systems). So each FMU file
    (path, size, mtime, inode) is checked, read and extracted once per process (:func:`prepare`)
    and its folder is shared by every instance and removed at interpreter exit
    (:func:`clear_cache` removes it earlier); a rewritten file's older folder, and beyond
    ``MAX_PREPARED`` files the oldest, go as soon as no instance uses them. Every instance's messages go through one
    process-wide logger callback and are routed by ``componentEnvironment``: fmpy's native logger
    proxy (``addLoggerProxy``) keeps a single global target, the callback of the instance created
    last (measured), so per-instance callbacks would mix the logs of concurrent masters and call
    a freed callback once the other master is gone. fmpy's ``FMU2Slave`` changes the process's
    working directory around ``dlopen``; loading is serialized by a lock so that masters in
    several threads cannot leave the process in another (or a removed) directory.

Instances reused across runs (:func:`reuse_instances`, for sweeps of many short runs)
    Loading the binary's functions and fmi2Instantiate are about half of a 150-step run of the
    acrobat pair (8 of 18 ms). With reuse on, closing a healthy instance (every call returned OK
    or Warning) resets it (fmi2Reset: back to the state after fmi2Instantiate, FMI 2.0 section
    4.2.1) and keeps it; the next instance of the same FMU file under the same instance name
    takes it and runs fmi2SetupExperiment and the parameters again. An instance whose run saw
    Discard, Error or Fatal, or whose fmi2Reset fails, is closed as without reuse, so the next run
    instantiates anew. Results are the same bit for bit (tests/test_sweep.py).
"""
from __future__ import annotations

import atexit
import collections
import itertools
import logging
import math
import os
import shutil
import tempfile
import threading
import weakref
from ctypes import byref, c_double, c_int, c_uint
from pathlib import Path
from typing import Iterable

from fmpy import calloc, free, platform, read_model_description, sharedLibraryExtension
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2FMUstate, fmi2Terminated)

from .archive import check_xml_sizes, open_archive, safe_extract
from .errors import ConfigurationError

STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
_LEVEL = (logging.INFO, logging.WARNING, logging.WARNING, logging.ERROR, logging.CRITICAL, logging.INFO)
_CTYPE = {"Real": c_double, "Integer": c_int, "Enumeration": c_int, "Boolean": c_int}
_KIND = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean"}


def _check_platform(name: str, path: Path, model_identifier: str, entries) -> None:
    """The FMU carries ``binaries/<this platform>/<modelIdentifier><ext>``, or a ConfigurationError
    naming the platforms it has (checked before anything is extracted or loaded)."""
    needed = f"binaries/{platform}/{model_identifier}{sharedLibraryExtension}"
    if needed in entries:
        return
    have = sorted({e.split("/")[1] for e in entries if e.startswith("binaries/") and e.count("/") >= 2 and
                   e.split("/")[2]})
    sources = any(e.startswith("sources/") for e in entries)
    raise ConfigurationError(f"{name}.fmu_path", str(path),
                             f"no binary for this platform: needs {needed}; the FMU has binaries for "
                             f"{', '.join(have) if have else 'no platform'}"
                             + (" (and sources/, which the master does not compile)" if sources else "")
                             + f"; rebuild or export it for {platform}")


class Prepared:
    """What one FMU file gives every instance: its checked entries, model description and the
    folder it is extracted to (extracted on first use, shared, read-only by convention)."""

    def __init__(self, path: Path, entries: list[str], md):
        self.path, self.entries, self.md = path, entries, md
        self.unzipdir: str | None = None
        self.owner = 0  # pid of the process that extracted it (a forked child must not remove it at exit)
        self.users = 0  # live instances working in the folder
        self.retired = False  # out of the cache: the folder goes when its last instance is freed


#: FMU files kept prepared at once; beyond, the oldest without a live instance is removed.
MAX_PREPARED = 16

_CACHE: dict[tuple, Prepared] = {}
_CACHE_LOCK = threading.Lock()   # the cache and the extraction
_LOAD_LOCK = threading.Lock()    # FMU2Slave's chdir + dlopen + chdir back
_UNITS: "weakref.WeakValueDictionary[int, Unit]" = weakref.WeakValueDictionary()
_ENV_IDS = itertools.count(1)


def _file_key(path: Path, validate: bool) -> tuple | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (str(path.resolve()), st.st_size, st.st_mtime_ns, st.st_ino, bool(validate))


def prepare(path: Path, validate: bool, check) -> Prepared:
    """The cached :class:`Prepared` of ``path``; ``check(path) -> (entries, md)`` runs (and raises
    its ConfigurationError) only for a file not seen before in this version."""
    key = _file_key(path, validate)
    with _CACHE_LOCK:
        hit = _CACHE.get(key) if key is not None else None
    if hit is not None:
        return hit
    entries, md = check(path)
    if key is None:
        return Prepared(path, entries, md)
    doomed = []
    with _CACHE_LOCK:
        prep = _CACHE.get(key)
        if prep is None:
            prep = _CACHE[key] = Prepared(path, entries, md)
            # an older version of the same file (rewritten, rebuilt) is not needed any more
            for k in [k for k in _CACHE if k[0] == key[0] and k[4] == key[4] and k != key]:
                doomed.append(_retire(_CACHE.pop(k)))
            while len(_CACHE) > MAX_PREPARED:
                old = next((k for k, p in _CACHE.items() if p.users == 0 and k != key), None)
                if old is None:
                    break
                doomed.append(_retire(_CACHE.pop(old)))
    for d in doomed:
        if d:
            shutil.rmtree(d, ignore_errors=True)
    return prep


def _retire(prep: Prepared) -> str | None:
    """(Under the lock.) Mark ``prep`` out of the cache; its folder if it can be removed now."""
    prep.retired = True
    if prep.users == 0 and prep.unzipdir and prep.owner == os.getpid():
        folder, prep.unzipdir = prep.unzipdir, None
        return folder
    return None


def _release(prep: Prepared) -> None:
    """One instance less in ``prep``'s folder; a retired folder goes with its last instance."""
    with _CACHE_LOCK:
        prep.users -= 1
        folder = _retire(prep) if prep.retired else None
    if folder:
        shutil.rmtree(folder, ignore_errors=True)


def _extract(prep: Prepared, name: str) -> str:
    with _CACHE_LOCK:
        if prep.unzipdir is None or not os.path.isdir(prep.unzipdir):
            unzipdir = tempfile.mkdtemp(prefix=f"cosim_{name}_")
            try:
                with open_archive(prep.path, f"{name}.fmu_path", "an FMU") as zf:
                    safe_extract(zf, Path(unzipdir))
            except BaseException:
                shutil.rmtree(unzipdir, ignore_errors=True)
                raise
            prep.unzipdir, prep.owner = unzipdir, os.getpid()
        prep.users += 1
        return prep.unzipdir


def clear_cache(*, only_own: bool = False) -> None:
    """Forget every prepared FMU and remove its folder (instances still alive keep working on
    Linux only as far as their files are already open: call it between runs). ``only_own``: remove
    only folders this process extracted (at exit: a forked child leaves its parent's alone)."""
    pid = os.getpid()
    with _CACHE_LOCK:
        dirs = [p.unzipdir for p in _CACHE.values() if p.unzipdir and (not only_own or p.owner == pid)]
        _CACHE.clear()
    for d in dirs:
        shutil.rmtree(d, ignore_errors=True)


atexit.register(clear_cache, only_own=True)


#: (FMU file key, instance name) -> [(slave, componentEnvironment, callbacks, functions)] reset, free
_POOL: dict[tuple, list] = {}
_POOL_LOCK = threading.Lock()
_REUSE = False


def reuse_instances(enabled: bool = True) -> bool:
    """Turn reuse of FMU instances across runs on or off for this process (see the module
    docstring); off frees the kept instances. Returns the previous setting."""
    global _REUSE
    with _POOL_LOCK:
        previous, _REUSE = _REUSE, bool(enabled)
        kept = [] if enabled else [entry for entries in _POOL.values() for entry in entries]
        if not enabled:
            _POOL.clear()
    for slave, *_ in kept:
        try:
            slave.freeInstance()
        except Exception:  # pragma: no cover - a reset instance frees cleanly
            pass
    return previous


def _route_log(env, instance_name, status, category, message):
    unit = _UNITS.get(env or 0)
    if unit is not None:
        unit._on_log(env, instance_name, status, category, message)
    else:  # a message after the instance was freed (or from a foreign instance): keep it visible
        logging.getLogger("cosim.fmu").log(
            _LEVEL[status] if 0 <= status < len(_LEVEL) else logging.ERROR, "%s [%s] %s",
            instance_name.decode("utf-8", "replace") if instance_name else "?",
            category.decode("utf-8", "replace") if category else "-",
            message.decode("utf-8", "replace") if message else "")


#: One callback for the process, never freed (fmpy's proxy keeps a pointer to the last one set).
_LOGGER = fmi2CallbackLoggerTYPE(_route_log)


class FmuCallFailed(Exception):
    """Internal: an FMI call returned Discard/Error/Fatal (the master turns it into MasterError)."""

    def __init__(self, unit: "Unit", function: str, status: int):
        self.unit, self.function, self.status = unit, function, status
        super().__init__(f"{function} of `{unit.name}` returned fmi2{STATUS[status]}")


class Unit:
    """An instantiated co-simulation FMU (FMI 2.0) with everything the step loop needs prebuilt.

    After ``fmi2Error`` the instance is only freed; after ``fmi2Fatal`` it is never called again,
    not even freed (pythonfmu can crash the host on a free after Fatal, docs/fmi-findings.md).
    """

    def __init__(self, name: str, fmu_path: Path, log_lines: int = 50, router: dict | None = None,
                 validate: bool = True):
        self.name = name
        # messages arrive through the process-wide callback, routed by componentEnvironment to the
        # unit that created the instance (see the module docstring); ``router`` (instanceName ->
        # unit, shared by one master's units) is kept for callers that pass one.
        self.router = router if router is not None else {}
        self.router[name] = self
        self.path = Path(fmu_path)
        if not self.path.is_file():
            raise ConfigurationError(f"{name}.fmu_path", str(self.path), "no such file")

        def check(path):
            from fmpy.model_description import ValidationError
            with open_archive(path, f"{name}.fmu_path", "an FMU") as zf:
                check_xml_sizes(zf, f"{name}.fmu_path", path)
                entries = zf.namelist()
                try:
                    bad = zf.testzip()  # every member's CRC: a damaged archive fails here, not mid-run
                except Exception as e:
                    bad = f"? ({e})"
            if bad is not None:
                raise ConfigurationError(f"{name}.fmu_path", str(path),
                                         f"damaged archive: entry {bad} fails its CRC check (copy or rebuild the FMU)")
            if "modelDescription.xml" not in entries:
                raise ConfigurationError(f"{name}.fmu_path", str(path),
                                         "has no modelDescription.xml at the top of the archive (not an FMU)")
            try:
                md = read_model_description(str(path), validate=validate)
            except ValidationError as e:
                raise ConfigurationError(f"{name}.fmu_path", str(path),
                                         "modelDescription.xml fails fmpy's validation (pass validate=False to run it "
                                         "anyway): " + "; ".join(str(p) for p in e.problems)) from None
            except Exception as e:
                raise ConfigurationError(f"{name}.fmu_path", str(path), f"not a readable FMU: {e}") from None
            if md.fmiVersion != "2.0" or md.coSimulation is None:
                raise ConfigurationError(f"{name}.fmu_path", str(path),
                                         f"needs an FMI 2.0 co-simulation FMU (found fmiVersion {md.fmiVersion}, "
                                         f"coSimulation={'yes' if md.coSimulation else 'no'})")
            _check_platform(name, path, md.coSimulation.modelIdentifier, entries)
            return entries, md

        self._prepared = prepare(self.path, validate, check)
        md = self.md = self._prepared.md
        cs = md.coSimulation
        self.variable_step = bool(cs.canHandleVariableCommunicationStepSize)
        self.can_save_state = bool(cs.canGetAndSetFMUstate)
        self.variables = {v.name: v for v in md.modelVariables}
        self.inputs = [v.name for v in md.modelVariables if v.causality == "input"]
        self.outputs = [v.name for v in md.modelVariables if v.causality == "output"]
        # direct feedthrough: output -> set of inputs it depends on (absent attribute: all inputs)
        self.feedthrough: dict[str, frozenset[str]] = {o: frozenset(self.inputs) for o in self.outputs}
        for unknown in md.outputs:
            if unknown.dependencies is not None:
                self.feedthrough[unknown.variable.name] = frozenset(
                    d.name for d in unknown.dependencies if d.causality == "input")
        self.log = collections.deque(maxlen=log_lines)
        self.logger = logging.getLogger(f"cosim.fmu.{name}")
        self.status = 0          # worst status seen from a call that failed (0 while healthy)
        self.instantiated = False
        self.unzipdir = None
        self.slave = None

    # -- variables -------------------------------------------------------------------------
    def variable(self, var: str, field: str):
        v = self.variables.get(var)
        if v is None:
            raise ConfigurationError(field, f"{self.name}.{var}",
                                     f"no such variable in {self.path.name}; it has: {', '.join(self.variables)}")
        if v.type not in _KIND:
            raise ConfigurationError(field, f"{self.name}.{var}",
                                     f"type {v.type} is not supported (Real, Integer, Enumeration, Boolean)")
        return v

    def kind(self, var: str) -> str:
        return _KIND[self.variables[var].type]

    # -- life cycle --------------------------------------------------------------------------
    def instantiate(self, start_time: float, stop_time: float | None, parameters: dict) -> None:
        self.unzipdir = _extract(self._prepared, self.name)
        self._holding = True
        kept = self._take_kept()
        if kept is not None:  # reset by its last user: set up as a fresh instance is
            self.slave, self._env, self._callbacks, self._fn = kept
            _UNITS[self._env] = self
            self.instantiated = True
            self.component = self.slave.component
            self.call("fmi2SetupExperiment", lambda: self.slave.setupExperiment(startTime=start_time, stopTime=stop_time))
            for var, value in parameters.items():
                self.set_value(var, value, field=f"{self.name}.parameters")
            return
        with _LOAD_LOCK:
            self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                                   modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=self.name)
        self._env = next(_ENV_IDS)
        _UNITS[self._env] = self
        cb = fmi2CallbackFunctions()
        cb.logger = _LOGGER
        cb.componentEnvironment = self._env
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:  # fmpy's native proxy formats the variadic message (as fmpy.simulation does)
            from fmpy.logging import addLoggerProxy
            addLoggerProxy(byref(cb))
        except Exception:  # pragma: no cover - platform without the proxy library
            pass
        self._callbacks = cb  # keep alive as long as the instance
        dll = self.slave.dll
        self._fn = {n: getattr(dll, n) for n in (
            "fmi2GetReal", "fmi2SetReal", "fmi2GetInteger", "fmi2SetInteger", "fmi2GetBoolean",
            "fmi2SetBoolean", "fmi2DoStep", "fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate")}
        self.call("fmi2Instantiate", lambda: self.slave.instantiate(callbacks=cb, loggingOn=True))
        self.instantiated = True
        self.component = self.slave.component
        self.call("fmi2SetupExperiment", lambda: self.slave.setupExperiment(startTime=start_time, stopTime=stop_time))
        for var, value in parameters.items():
            self.set_value(var, value, field=f"{self.name}.parameters")

    def call(self, function: str, thunk):
        """Run one high-level fmpy call, turning fmpy's exception into :class:`FmuCallFailed`."""
        from fmpy.fmi1 import FMICallException
        try:
            return thunk()
        except FMICallException as e:
            self.status = max(self.status, e.status)
            raise FmuCallFailed(self, function, e.status) from None
        except Exception as e:  # fmpy raises a bare Exception when fmi2Instantiate returns NULL
            self.status = 3
            self.log.append(f"[{function}] {e}")
            raise FmuCallFailed(self, function, 3) from None

    def set_value(self, var: str, value, field: str) -> None:
        v = self.variable(var, field)
        if v.causality not in ("parameter", "input") or v.variability == "constant":
            raise ConfigurationError(field, f"{self.name}.{var}",
                                     f"causality {v.causality}, variability {v.variability}: only parameters "
                                     "and inputs can be set")
        kind = _KIND[v.type]
        vr = [v.valueReference]
        if kind == "Real":
            if isinstance(value, str) or not math.isfinite(float(value)):
                raise ConfigurationError(field, f"{self.name}.{var} = {value!r}", "Real needs a finite number")
            self.call("fmi2SetReal", lambda: self.slave.setReal(vr, [float(value)]))
        elif kind == "Integer":
            if isinstance(value, str) or float(value) != int(value):
                raise ConfigurationError(field, f"{self.name}.{var} = {value!r}", "Integer needs a whole number")
            self.call("fmi2SetInteger", lambda: self.slave.setInteger(vr, [int(value)]))
        else:
            if isinstance(value, str):
                if value.lower() not in ("true", "false", "1", "0"):
                    raise ConfigurationError(field, f"{self.name}.{var} = {value!r}", "Boolean needs true or false")
                value = value.lower() in ("true", "1")
            self.call("fmi2SetBoolean", lambda: self.slave.setBoolean(vr, [bool(value)]))

    def enter_initialization(self):
        self.call("fmi2EnterInitializationMode", self.slave.enterInitializationMode)

    def exit_initialization(self):
        self.call("fmi2ExitInitializationMode", self.slave.exitInitializationMode)

    def terminated_flag(self) -> bool | None:
        """fmi2GetBooleanStatus(fmi2Terminated), or None when the FMU does not answer."""
        try:
            return bool(self.slave.getBooleanStatus(fmi2Terminated))
        except Exception:
            return None

    def _pool_key(self) -> tuple:
        return (_file_key(self.path, True), self.name)

    def _take_kept(self):
        if not _REUSE:
            return None
        with _POOL_LOCK:
            kept = _POOL.get(self._pool_key())
            return kept.pop() if kept else None

    def close(self) -> None:
        """Terminate and free as the FMI 2.0 state machine allows after the worst status seen
        (with :func:`reuse_instances` on, a healthy instance is reset and kept instead)."""
        if not self.instantiated:
            self._release()
            return
        self.instantiated = False
        if _REUSE and self.status <= 1:
            try:
                self.slave.reset()
            except Exception as e:
                self.log.append(f"[fmi2Reset] {e}")
                self.status = max(self.status, 3)
            else:
                _UNITS.pop(self._env, None)
                with _POOL_LOCK:
                    _POOL.setdefault(self._pool_key(), []).append((self.slave, self._env, self._callbacks, self._fn))
                self._release()
                return
        if self.status >= 4:  # Fatal: no further call, not even fmi2FreeInstance
            self.logger.warning("instance `%s` left allocated after fmi2Fatal (not safe to free)", self.name)
            return
        if self.status < 3:
            try:
                self.slave.terminate()
            except Exception as e:
                self.log.append(f"[fmi2Terminate] {e}")
        try:
            self.slave.freeInstance()
        except Exception as e:  # pragma: no cover
            self.log.append(f"[fmi2FreeInstance] {e}")
        _UNITS.pop(self._env, None)
        self._release()  # the folder stays while cached (shared; removed by clear_cache / at exit)

    def _release(self) -> None:
        if getattr(self, "_holding", False):
            self._holding = False
            _release(self._prepared)

    # -- prebuilt fast calls -------------------------------------------------------------------
    def getter(self, kind: str, vrs: Iterable[int]):
        """(function, component, vr_array, n, buffer) for one fmi2Get<kind> of ``vrs``."""
        vrs = list(vrs)
        ct = c_double if kind == "Real" else c_int
        return (self._fn[f"fmi2Get{kind}"], self.component, (c_uint * len(vrs))(*vrs), len(vrs), (ct * len(vrs))())

    def setter(self, kind: str, vrs: Iterable[int]):
        vrs = list(vrs)
        ct = c_double if kind == "Real" else c_int
        return (self._fn[f"fmi2Set{kind}"], self.component, (c_uint * len(vrs))(*vrs), len(vrs), (ct * len(vrs))())

    @property
    def do_step_fn(self):
        return self._fn["fmi2DoStep"]

    def save_state(self, old):
        """fmi2GetFMUstate into a fresh state (after freeing ``old``): pythonfmu ignores a passed-in
        state and allocates a new one (measured), so reuse would leak."""
        if old is not None:
            self._fn["fmi2FreeFMUstate"](self.component, byref(old))
        state = fmi2FMUstate()
        status = self._fn["fmi2GetFMUstate"](self.component, byref(state))
        if status > 1:
            self.status = max(self.status, status)
            raise FmuCallFailed(self, "fmi2GetFMUstate", status)
        return state

    def restore_state(self, state) -> None:
        status = self._fn["fmi2SetFMUstate"](self.component, state)
        if status > 1:
            self.status = max(self.status, status)
            raise FmuCallFailed(self, "fmi2SetFMUstate", status)

    def free_state(self, state) -> None:
        if state is not None and self.status < 3:
            self._fn["fmi2FreeFMUstate"](self.component, byref(state))

    # -- logging -----------------------------------------------------------------------------
    def _on_log(self, env, instance_name, status, category, message):
        inst = instance_name.decode("utf-8", "replace") if instance_name else self.name
        cat = category.decode("utf-8", "replace") if category else ""
        msg = message.decode("utf-8", "replace") if message else ""
        label = STATUS[status] if 0 <= status < len(STATUS) else str(status)
        line = f"[{label}][{cat or '-'}] {msg}"
        target = self.router.get(inst, self)
        target.log.append(line)
        target.logger.log(_LEVEL[status] if 0 <= status < len(_LEVEL) else logging.ERROR,
                        "%s [%s] %s", inst, cat or "-", msg,
                        extra={"fmu_instance": inst, "fmi_category": cat, "fmi_status": label})
