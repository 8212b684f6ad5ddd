"""One FMU instance for the master: loading with fmpy, logging into Python ``logging``, prebuilt
ctypes calls for the step loop, FMU state save/restore. FMI 2.0 and FMI 3.0 co-simulation FMUs.

FMI 3.0 (fmpy's ``FMU3Slave``)
    The variables of the types Float64, Int32 and Boolean (the kinds Real, Integer and Boolean of
    FMI 2.0, so the two connect); every other type (Float32, Int8 ... UInt64, String, Binary,
    Clock, and Enumeration, an Int64 in FMI 3.0) and array variables are refused by name when a
    system uses them, and an FMU declaring clocks is refused (clocks need scheduled execution or
    clock handling in event mode, which the master does not do). ``fmi3Get/Set<type>`` take
    ``nValues`` (= the number of scalars here), ``fmi3DoStep`` returns its four flags through
    prebuilt pointers (:attr:`Unit.step_flags`). With ``hasEventMode`` the instance is created
    with ``eventModeUsed`` and with ``mightReturnEarlyFromDoStep`` with ``earlyReturnAllowed``
    when the master asks for it (:meth:`Unit.instantiate`); :meth:`Unit.update_discrete_states`
    is one ``fmi3UpdateDiscreteStates``. The log callback is FMI 3.0's (no variadic arguments),
    one for the process, routed by ``instanceEnvironment`` as FMI 2.0's.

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
    acrobat pair (8 of 18 ms). With reuse on, closing a healthy FMI 2.0 instance (every call
    returned OK or Warning) resets it (fmi2Reset: back to the state after fmi2Instantiate, FMI 2.0
    section 4.2.1) and keeps it; the next instance of the same FMU file under the same instance
    name takes it and runs fmi2SetupExperiment and the parameters again. An instance whose run saw
    Discard, Error or Fatal, or whose fmi2Reset fails, is closed as without reuse, so the next run
    instantiates anew. FMI 3.0 instances are not kept. Results are the same bit for bit
    (tests/test_sweep.py).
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
from ctypes import byref, c_bool, c_double, c_int, c_int32, c_uint, c_void_p
from pathlib import Path
from typing import Iterable

from fmpy import calloc, free, platform, platform_tuple, read_model_description, sharedLibraryExtension
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2FMUstate, fmi2Terminated)
from fmpy.fmi3 import FMU3Slave, fmi3IntermediateUpdateCallback, fmi3LogMessageCallback, fmi3ValueReference

from .archive import check_xml_sizes, open_archive, safe_extract
from .errors import ConfigurationError

STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
_LEVEL = (logging.INFO, logging.WARNING, logging.WARNING, logging.ERROR, logging.CRITICAL, logging.INFO)
_KIND = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean"}
#: FMI 3.0 types the master exchanges, as the FMI 2.0 kinds they connect to
_KIND3 = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean"}
#: the ctypes element of a value buffer per FMI version and kind
_CTYPE = {("2.0", "Real"): c_double, ("2.0", "Integer"): c_int, ("2.0", "Boolean"): c_int,
          ("3.0", "Real"): c_double, ("3.0", "Integer"): c_int32, ("3.0", "Boolean"): c_bool}
#: the FMI function of a kind's get/set per version
_TYPE_NAME = {("2.0", "Real"): "Real", ("2.0", "Integer"): "Integer", ("2.0", "Boolean"): "Boolean",
              ("3.0", "Real"): "Float64", ("3.0", "Integer"): "Int32", ("3.0", "Boolean"): "Boolean"}
#: the doStep of each version (a failure of either is retried on Discard)
DO_STEP = ("fmi2DoStep", "fmi3DoStep")


def _check_platform(name: str, path: Path, model_identifier: str, entries, fmi_version: str = "2.0") -> None:
    """The FMU carries ``binaries/<this platform>/<modelIdentifier><ext>`` (FMI 2.0's platform names,
    ``linux64``; FMI 3.0's tuples, ``x86_64-linux``), or a ConfigurationError naming the platforms
    it has (checked before anything is extracted or loaded)."""
    here = platform_tuple if fmi_version == "3.0" else platform
    needed = f"binaries/{here}/{model_identifier}{sharedLibraryExtension}"
    if needed in entries:
        return
    have = sorted({e.split("/")[1] for e in entries if e.startswith("binaries/") and e.count("/") >= 2 and
                   e.split("/")[2]})
    sources = any(e.startswith("sources/") for e in entries)
    raise ConfigurationError(f"{name}.fmu_path", str(path),
                             f"no binary for this platform: needs {needed}; the FMU has binaries for "
                             f"{', '.join(have) if have else 'no platform'}"
                             + (" (and sources/, which the master does not compile)" if sources else "")
                             + f"; rebuild or export it for {here}")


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
    """Turn reuse of FMI 2.0 instances across runs on or off for this process (see the module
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


def _route_log3(env, status, category, message):
    _route_log(env, None, status, category, message)


#: FMI 3.0's callback (no instance name, no variadic arguments), one for the process as well.
_LOGGER3 = fmi3LogMessageCallback(_route_log3)


class FmuCallFailed(Exception):
    """Internal: an FMI call returned Discard/Error/Fatal (the master turns it into MasterError)."""

    def __init__(self, unit: "Unit", function: str, status: int):
        self.unit, self.function, self.status = unit, function, status
        super().__init__(f"{function} of `{unit.name}` returned {unit.prefix}{STATUS[status]}")


class EarlyReturn(Exception):
    """Internal: an FMI 3.0 ``fmi3DoStep`` returned early at ``time`` (its ``lastSuccessfulTime``);
    ``position`` is the unit's place in the step order (the units before it stepped the whole step)."""

    def __init__(self, unit: "Unit", position: int, time: float):
        self.unit, self.position, self.time = unit, position, time
        super().__init__(f"`{unit.name}` returned early from fmi3DoStep at t = {time!r} s")


class TerminateRequested(Exception):
    """Internal: an FMI 3.0 FMU set ``terminateSimulation`` (in ``function``) at ``time``."""

    def __init__(self, unit: "Unit", function: str, time: float):
        self.unit, self.function, self.time = unit, function, time
        super().__init__(f"`{unit.name}` asked to terminate the simulation ({function}) at t = {time!r} s")


class Unit:
    """An instantiated co-simulation FMU (FMI 2.0 or 3.0) with everything the step loop needs prebuilt.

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
            if md.fmiVersion not in ("2.0", "3.0") or md.coSimulation is None:
                raise ConfigurationError(f"{name}.fmu_path", str(path),
                                         f"needs an FMI 2.0 or 3.0 co-simulation FMU (found fmiVersion {md.fmiVersion}, "
                                         f"coSimulation={'yes' if md.coSimulation else 'no'})")
            clocks = [v.name for v in md.modelVariables if v.type == "Clock"]
            if clocks:
                raise ConfigurationError(f"{name}.fmu_path", str(path),
                                         f"declares FMI 3.0 clocks ({', '.join(clocks[:5])}): clocks are not supported "
                                         "(neither scheduled execution nor clocked partitions in event mode)")
            _check_platform(name, path, md.coSimulation.modelIdentifier, entries, md.fmiVersion)
            return entries, md

        self._prepared = prepare(self.path, validate, check)
        md = self.md = self._prepared.md
        cs = md.coSimulation
        self.fmi_version = md.fmiVersion
        self.fmi3 = md.fmiVersion == "3.0"
        self.prefix = "fmi3" if self.fmi3 else "fmi2"  # of the FMI function and status names
        self.variable_step = bool(cs.canHandleVariableCommunicationStepSize)
        self.can_save_state = bool(cs.canGetAndSetFMUstate)  # fmpy spells FMI 3.0's canGetAndSetFMUState so too
        #: FMI 3.0 capabilities offered, and (set by the master before instantiate) used
        self.has_event_mode = self.fmi3 and bool(cs.hasEventMode)
        self.can_return_early = self.fmi3 and bool(cs.mightReturnEarlyFromDoStep)
        self.event_mode = False
        self.early_return = False
        self._kinds = _KIND3 if self.fmi3 else _KIND
        self.variables = {v.name: v for v in md.modelVariables}
        self.inputs = [v.name for v in md.modelVariables if v.causality == "input"]
        self.outputs = [v.name for v in md.modelVariables if v.causality == "output"]
        #: outputs the master can record: scalar and of a kind it exchanges
        self.scalar_outputs = [o for o in self.outputs if self.kind(o) is not None and not self._is_array(o)]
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
        if v.type not in self._kinds:
            allowed = "Float64, Int32, Boolean" if self.fmi3 else "Real, Integer, Enumeration, Boolean"
            raise ConfigurationError(field, f"{self.name}.{var}",
                                     f"type {v.type} is not supported (FMI {self.fmi_version}: {allowed})")
        if self._is_array(var):
            raise ConfigurationError(field, f"{self.name}.{var}",
                                     "array variables (FMI 3.0 Dimension) are not supported: scalars only")
        return v

    def kind(self, var: str) -> str | None:
        """'Real', 'Integer' or 'Boolean' (the FMI 2.0 kinds; FMI 3.0's Float64, Int32, Boolean), or
        None for a type the master does not exchange."""
        return self._kinds.get(self.variables[var].type)

    def _is_array(self, var: str) -> bool:
        return bool(getattr(self.variables[var], "dimensions", None))

    # -- life cycle --------------------------------------------------------------------------
    def instantiate(self, start_time: float, stop_time: float | None, parameters: dict) -> None:
        """Load and instantiate (FMI 3.0: with ``self.event_mode`` and ``self.early_return`` as set
        by the master), set the experiment and the ``parameters``."""
        self.unzipdir = _extract(self._prepared, self.name)
        self._holding = True
        if self.fmi3:
            self._instantiate3(start_time, stop_time, parameters)
            return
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

    def _instantiate3(self, start_time: float, stop_time: float | None, parameters: dict) -> None:
        with _LOAD_LOCK:
            self.slave = FMU3Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                                   modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=self.name)
        self._env = next(_ENV_IDS)
        _UNITS[self._env] = self
        dll = self.slave.dll
        self._fn = {n: getattr(dll, n) for n in (
            "fmi3GetFloat64", "fmi3SetFloat64", "fmi3GetInt32", "fmi3SetInt32", "fmi3GetBoolean",
            "fmi3SetBoolean", "fmi3DoStep", "fmi3GetFMUState", "fmi3SetFMUState", "fmi3FreeFMUState")}
        self._no_update = fmi3IntermediateUpdateCallback()  # providesIntermediateUpdate is not used
        self._no_variables = (fmi3ValueReference * 0)()
        resources = os.path.join(self.unzipdir, "resources") + os.path.sep
        component = self.slave.fmi3InstantiateCoSimulation(
            self.name.encode("utf-8"), self.md.guid.encode("utf-8"), resources.encode("utf-8"), False, True,
            self.event_mode, self.early_return, self._no_variables, 0, c_void_p(self._env), _LOGGER3,
            self._no_update)
        if not component:
            self.status = 3
            self.log.append("[fmi3InstantiateCoSimulation] returned NULL")
            raise FmuCallFailed(self, "fmi3InstantiateCoSimulation", 3)
        self.slave.component = component
        self.instantiated = True
        self.component = component
        self._experiment = (start_time, stop_time)
        # fmi3DoStep's flags, read by the generated step code after each step
        self.flags = (c_bool(), c_bool(), c_bool(), c_double())  # eventHandlingNeeded, terminate, earlyReturn, last
        self.step_flags = tuple(byref(f) for f in self.flags)
        #: the next time event the FMU announced in event mode (+inf: none), read as a time-event output
        self.next_event = (c_double * 1)(math.inf)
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
        kind = self.kind(var)
        vr = [v.valueReference]
        setter = f"{self.prefix}Set{_TYPE_NAME[(self.fmi_version, kind)]}"
        method = getattr(self.slave, "set" + _TYPE_NAME[(self.fmi_version, kind)])
        if kind == "Real":
            if isinstance(value, str) or not math.isfinite(float(value)):
                raise ConfigurationError(field, f"{self.name}.{var} = {value!r}", "Real needs a finite number")
            self.call(setter, lambda: method(vr, [float(value)]))
        elif kind == "Integer":
            if isinstance(value, str) or float(value) != int(value):
                raise ConfigurationError(field, f"{self.name}.{var} = {value!r}", "Integer needs a whole number")
            self.call(setter, lambda: method(vr, [int(value)]))
        else:
            if isinstance(value, str):
                if value.lower() not in ("true", "false", "1", "0"):
                    raise ConfigurationError(field, f"{self.name}.{var} = {value!r}", "Boolean needs true or false")
                value = value.lower() in ("true", "1")
            self.call(setter, lambda: method(vr, [bool(value)]))

    def enter_initialization(self):
        if self.fmi3:
            start, stop = self._experiment
            self.call("fmi3EnterInitializationMode",
                      lambda: self.slave.enterInitializationMode(startTime=start, stopTime=stop))
            return
        self.call("fmi2EnterInitializationMode", self.slave.enterInitializationMode)

    def exit_initialization(self):
        self.call(f"{self.prefix}ExitInitializationMode", self.slave.exitInitializationMode)

    # -- FMI 3.0 event mode ----------------------------------------------------------------------
    def enter_event_mode(self):
        self.call("fmi3EnterEventMode", self.slave.enterEventMode)

    def enter_step_mode(self):
        self.call("fmi3EnterStepMode", self.slave.enterStepMode)

    def update_discrete_states(self, t: float) -> bool:
        """One fmi3UpdateDiscreteStates: True if the FMU needs another (``discreteStatesNeedUpdate``);
        its ``nextEventTime`` (or +inf) into :attr:`next_event`; ``terminateSimulation`` raises
        :class:`TerminateRequested`."""
        need, terminate, _nominals, _values, defined, next_time = self.call(
            "fmi3UpdateDiscreteStates", self.slave.updateDiscreteStates)
        if terminate:
            raise TerminateRequested(self, "fmi3UpdateDiscreteStates", t)
        self.next_event[0] = next_time if defined else math.inf
        return bool(need)

    def terminated_flag(self) -> bool | None:
        """fmi2GetBooleanStatus(fmi2Terminated) (FMI 3.0: the last fmi3DoStep's terminateSimulation),
        or None when the FMU does not answer."""
        if self.fmi3:
            return bool(self.flags[1].value)
        try:
            return bool(self.slave.getBooleanStatus(fmi2Terminated))
        except Exception:
            return None

    def _pool_key(self) -> tuple:
        # the prepared file (one per content version of the file: a rebuilt FMU gets a new one) and
        # the instance name the instance was made with; the object itself, never its id, so that
        # a retired file's instances are never handed to another file's user
        return (self._prepared, self.name)

    def _take_kept(self):
        if not _REUSE:
            return None
        with _POOL_LOCK:
            kept = _POOL.get(self._pool_key())
            return kept.pop() if kept else None

    def close(self) -> None:
        """Terminate and free as the FMI 2.0 state machine allows after the worst status seen
        (with :func:`reuse_instances` on, a healthy FMI 2.0 instance is reset and kept instead)."""
        if not self.instantiated:
            self._release()
            return
        self.instantiated = False
        if _REUSE and not self.fmi3 and self.status <= 1:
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
                self.log.append(f"[{self.prefix}Terminate] {e}")
        try:
            self.slave.freeInstance()
        except Exception as e:  # pragma: no cover
            self.log.append(f"[{self.prefix}FreeInstance] {e}")
        _UNITS.pop(self._env, None)
        self._release()  # the folder stays while cached (shared; removed by clear_cache / at exit)

    def _release(self) -> None:
        if getattr(self, "_holding", False):
            self._holding = False
            _release(self._prepared)

    # -- prebuilt fast calls -------------------------------------------------------------------
    def getter(self, kind: str, vrs: Iterable[int]):
        """(function, component, vr_array, n, buffer) for one fmi2Get<kind> / fmi3Get<type> of ``vrs``
        (FMI 3.0's also takes ``nValues``: n, the variables being scalars)."""
        return self._accessor("Get", kind, vrs)

    def setter(self, kind: str, vrs: Iterable[int]):
        return self._accessor("Set", kind, vrs)

    def _accessor(self, op: str, kind: str, vrs: Iterable[int]):
        vrs = list(vrs)
        ct = _CTYPE[(self.fmi_version, kind)]
        fn = self._fn[f"{self.prefix}{op}{_TYPE_NAME[(self.fmi_version, kind)]}"]
        return (fn, self.component, (c_uint * len(vrs))(*vrs), len(vrs), (ct * len(vrs))())

    @property
    def do_step_fn(self):
        return self._fn[f"{self.prefix}DoStep"]

    def do_step(self, t: float, h: float, no_set_prior: int, position: int = 0) -> bool:
        """One doStep outside the generated code (with its checks): FmuCallFailed on Discard and
        worse; FMI 3.0: :class:`TerminateRequested`, :class:`EarlyReturn`; True if the FMU asks for
        event handling (``eventHandlingNeeded``)."""
        if not self.fmi3:
            st = self._fn["fmi2DoStep"](self.component, t, h, no_set_prior)
        else:
            st = self._fn["fmi3DoStep"](self.component, t, h, no_set_prior, *self.step_flags)
        if st > 1:
            self.status = max(self.status, st)
            raise FmuCallFailed(self, f"{self.prefix}DoStep", st)
        return self.fmi3 and self.check_step_flags(t, h, position)

    def check_step_flags(self, t: float, h: float, position: int) -> bool:
        """After an fmi3DoStep from t over h: :class:`TerminateRequested` or :class:`EarlyReturn`
        (``lastSuccessfulTime`` before t + h) raised; True if it asks for event handling."""
        handling, terminate, early, last = (f.value for f in self.flags)
        if terminate:
            raise TerminateRequested(self, "fmi3DoStep", t + h)
        if early and last < t + h:
            if not self.early_return:
                raise FmuCallFailed(self, "fmi3DoStep (earlyReturn = true, not allowed)", 3)
            raise EarlyReturn(self, position, last)
        return bool(handling)

    def save_state(self, old):
        """fmi2GetFMUstate into a fresh state (after freeing ``old``): pythonfmu ignores a passed-in
        state and allocates a new one (measured), so reuse would leak."""
        get, free_ = self._state_fn("Get"), self._state_fn("Free")
        if old is not None:
            self._fn[free_](self.component, byref(old))
        state = fmi2FMUstate()  # a void pointer, as fmi3FMUState
        status = self._fn[get](self.component, byref(state))
        if status > 1:
            self.status = max(self.status, status)
            raise FmuCallFailed(self, get, status)
        return state

    def restore_state(self, state) -> None:
        name = self._state_fn("Set")
        status = self._fn[name](self.component, state)
        if status > 1:
            self.status = max(self.status, status)
            raise FmuCallFailed(self, name, status)

    def free_state(self, state) -> None:
        if state is not None and self.status < 3:
            self._fn[self._state_fn("Free")](self.component, byref(state))

    def _state_fn(self, op: str) -> str:
        return f"fmi3{op}FMUState" if self.fmi3 else f"fmi2{op}FMUstate"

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
