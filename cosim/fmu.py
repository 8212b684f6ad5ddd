"""One FMU instance for the master: loading with fmpy, logging into Python ``logging``, prebuilt
ctypes calls for the step loop, FMU state save/restore.

Loading uses fmpy's own API (``read_model_description``, ``extract``, ``FMU2Slave``); the step
loop calls the ctypes functions fmpy loaded (``slave.dll.fmi2DoStep`` etc., the same objects
fmpy's ``_call`` uses) directly, so no Python wrapper allocates per step, and checks the returned
status itself.
"""
from __future__ import annotations

import collections
import logging
import math
import shutil
import tempfile
from ctypes import byref, c_double, c_int, c_uint
from pathlib import Path
from typing import Iterable

from fmpy import calloc, free, platform, read_model_description, sharedLibraryExtension
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2FMUstate, fmi2Terminated)

from .archive import open_archive, safe_extract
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


class FmuCallFailed(Exception):
    """Internal: an FMI call returned Discard/Error/Fatal (the master turns it into MasterError)."""

    def __init__(self, unit: "Unit", function: str, status: int):
        self.unit, self.function, self.status = unit, function, status
        super().__init__(f"{function} of `{unit.name}` returned fmi2{STATUS[status]}")


class Unit:
    """An instantiated co-simulation FMU (FMI 2.0) with everything the step loop needs prebuilt.

    After ``fmi2Error`` the instance is only freed; after ``fmi2Fatal`` it is never called again,
    not even freed (pythonfmu can crash the host on a free after Fatal, FMI-FIELD-NOTES).
    """

    def __init__(self, name: str, fmu_path: Path, log_lines: int = 50, router: dict | None = None,
                 validate: bool = True):
        self.name = name
        # pythonfmu 0.7.0 sends every instance's messages through the logger callback of the
        # instance created last (measured), so messages are routed by their instanceName argument.
        self.router = router if router is not None else {}
        self.router[name] = self
        self.path = Path(fmu_path)
        if not self.path.is_file():
            raise ConfigurationError(f"{name}.fmu_path", str(self.path), "no such file")
        from fmpy.model_description import ValidationError
        with open_archive(self.path, f"{name}.fmu_path", "an FMU") as zf:
            entries = zf.namelist()
            try:
                bad = zf.testzip()  # every member's CRC: a damaged archive fails here, not mid-run
            except Exception as e:
                bad = f"? ({e})"
        if bad is not None:
            raise ConfigurationError(f"{name}.fmu_path", str(self.path),
                                     f"damaged archive: entry {bad} fails its CRC check (copy or rebuild the FMU)")
        if "modelDescription.xml" not in entries:
            raise ConfigurationError(f"{name}.fmu_path", str(self.path),
                                     "has no modelDescription.xml at the top of the archive (not an FMU)")
        try:
            md = read_model_description(str(self.path), validate=validate)
        except ValidationError as e:
            raise ConfigurationError(f"{name}.fmu_path", str(self.path),
                                     "modelDescription.xml fails fmpy's validation (pass validate=False to run it "
                                     "anyway): " + "; ".join(str(p) for p in e.problems)) from None
        except Exception as e:
            raise ConfigurationError(f"{name}.fmu_path", str(self.path), f"not a readable FMU: {e}") from None
        if md.fmiVersion != "2.0" or md.coSimulation is None:
            raise ConfigurationError(f"{name}.fmu_path", str(self.path),
                                     f"needs an FMI 2.0 co-simulation FMU (found fmiVersion {md.fmiVersion}, "
                                     f"coSimulation={'yes' if md.coSimulation else 'no'})")
        self.md = md
        cs = md.coSimulation
        _check_platform(name, self.path, cs.modelIdentifier, entries)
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
        self.unzipdir = tempfile.mkdtemp(prefix=f"cosim_{self.name}_")
        with open_archive(self.path, f"{self.name}.fmu_path", "an FMU") as zf:
            safe_extract(zf, Path(self.unzipdir))
        self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                               modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=self.name)
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(self._on_log)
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

    def close(self) -> None:
        """Terminate and free as the FMI 2.0 state machine allows after the worst status seen."""
        if not self.instantiated:
            return
        self.instantiated = False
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
        shutil.rmtree(self.unzipdir, ignore_errors=True)  # as fmpy.simulate_fmu does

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
