"""What the pythonfmu controller FMU stands on: the variable table -> pythonfmu variables, the
modelDescription fix-ups, the whole-state save/restore, the error policy and the isolated import of
the bundled package. (The plant FMU is compiled C: fmu_src/c/.)

The slave (``acrobat_controller_fmu.AcrobatController``) subclasses :class:`AcrobatSlave` and only
says what its variables are, how its outputs follow from parameters, inputs and internal state, and
what one step does.

Measured facts this module designs around (pythonfmu 0.7.0, docs/fmi-findings.md):

* Any Python exception that escapes into pythonfmu's C++ layer becomes fmi2Fatal and can leave
  dangling references in the host. So every FMI entry point here catches everything, logs one
  line naming the variable, its value and what is allowed, and returns a safe value.
* The only non-OK status Python can return without an exception is ``do_step`` returning False,
  which the C++ layer reports as fmi2Discard and marks the instance terminated
  (``fmi2GetBooleanStatus(fmi2Terminated)`` is then true). The return values of
  ``setup_experiment``, ``enter_initialization_mode`` and ``exit_initialization_mode`` are
  ignored (always fmi2OK), and getters/setters cannot fail without an exception. Hence bad
  parameters are logged at ``exit_initialization_mode`` and every later ``doStep`` is refused with
  fmi2Discard.
* Log messages reach the importer only when it instantiated with ``loggingOn=True``; errors are
  therefore also written as one line to ``sys.stderr``.
* pythonfmu's own state save/restore keeps only registered variables, as lossy JSON; here the
  whole state (parameters, inputs, internal memory) is kept as Python objects in memory and
  serialized with pickle restricted to plain data (floats round-trip bit-exactly).
* All pythonfmu FMUs share one interpreter and one ``sys.modules``: the bundled ``controller``
  and ``plant`` packages are imported by :func:`isolated_import` and never left in
  ``sys.modules``; this module and the two scripts carry names no other FMU is likely to use.
"""
from __future__ import annotations

import atexit
import ctypes
import importlib
import io
import math
import operator
import os
import pickle
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any, Callable, Iterable, Mapping
from xml.etree.ElementTree import Element

from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Causality, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Boolean, Integer, Real

__all__ = [
    "AcrobatSlave",
    "Variable",
    "UNIT_DEFINITIONS",
    "BUNDLE_DIR",
    "CAPABILITY_FLAGS",
    "LOG_CATEGORIES",
    "bundle_root",
    "isolated_import",
    "keep_first_definitions",
    "guard_runtime_exit",
]

#: Name of the folder under ``resources/`` holding copies of the repository's pure packages.
BUNDLE_DIR = "acrobat_bundle"

#: Capability flags, set on purpose (the builder is given the same values explicitly).
CAPABILITY_FLAGS: dict[str, bool] = {
    # the FMU runs Python code: the controller needs a CPython >= 3.10 (standard library only)
    "needsExecutionTool": True,
    # each doStep integrates exactly over whatever step it is given
    "canHandleVariableCommunicationStepSize": True,
    # inputs are held constant over a step (zero-order hold); no input derivatives
    "canInterpolateInputs": False,
    "canBeInstantiatedOnlyOncePerProcess": False,
    # the whole state (also what is not a variable) is saved, restored and serialized exactly
    "canGetAndSetFMUstate": True,
    "canSerializeFMUstate": True,
}

LOG_CATEGORIES: dict[str, str] = {
    "logEvents": "Switches of the control (arc changes), arrival, and other events, with their times",
    "logStatusWarning": "Messages with fmi2Warning status (e.g. the joint passing the folded posture)",
    "logStatusDiscard": "Messages with fmi2Discard status (a refused step)",
    "logStatusError": "Messages with fmi2Error status (bad parameters or inputs: variable, value, allowed range)",
    "logStatusFatal": "Messages with fmi2Fatal status (should never occur: no Python exception escapes)",
    "logAll": "All messages",
}

_NAN = math.nan


#: SI base-unit exponents of the units the FMUs use (FMI 2.0 ``<BaseUnit>``); equal to
#: ``plant.UNIT_DEFINITIONS`` (checked by a test): the controller FMU bundles no ``plant``.
UNIT_DEFINITIONS: dict[str, dict[str, int]] = {
    "1": {},
    "s": {"s": 1},
    "kg": {"kg": 1},
    "m": {"m": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "kg.m2/s": {"kg": 1, "m": 2, "s": -1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
}


@dataclass(frozen=True)
class Variable:
    """One row of a slave's variable table (an FMI 2.0 ScalarVariable): the same fields as
    ``plant.Variable`` (checked by a test), so either kind of table drives :class:`AcrobatSlave`."""

    name: str
    causality: str  # parameter | input | output
    variability: str  # fixed | tunable | continuous | discrete
    type: str  # Real | Integer | Boolean
    unit: str  # a key of UNIT_DEFINITIONS
    description: str
    start: float | int | bool
    min: float | None = None
    max: float | None = None


# --------------------------------------------------------------------------------------------
# isolated import of the bundled pure packages
# --------------------------------------------------------------------------------------------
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


#: pythonfmu runtimes (``binaries/linux64/*.so``) of the instances created in this process.
_RUNTIMES: set[str] = set()
_RUNTIMES_LOCK = threading.Lock()
_RUNTIMES_GUARDED = False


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
    only resets that pointer: a Python host's interpreter was not started by pythonfmu). A native
    host (pythonfmu started the interpreter: ``sys.orig_argv`` empty), another pythonfmu version
    (``resources/pythonfmu/_version.py``) and other FMUs' runtimes are left alone. Never raises.
    """
    global _RUNTIMES_GUARDED
    try:
        if not resources or not sys.platform.startswith("linux") or not sys.orig_argv:
            return
        # the runtime measured; another version's finalizePythonInterpreter may do more
        if '"0.7.0"' not in (Path(resources) / "pythonfmu" / "_version.py").read_text():
            return
        # pythonfmu's runtime: beside the FMU's own binary, or behind the project's loader in pythonfmu/
        linux64 = Path(resources).parent / "binaries" / "linux64"
        libraries = {str(p) for p in (*linux64.glob("*.so"), *linux64.glob("pythonfmu/*.so"))}
        with _RUNTIMES_LOCK:
            _RUNTIMES.update(libraries)
            if not _RUNTIMES_GUARDED:
                atexit.register(_release_runtimes)
                _RUNTIMES_GUARDED = True
    except Exception:  # pragma: no cover - a missing guard is no reason to fail an instantiation
        pass


def _release_runtimes() -> None:
    with _RUNTIMES_LOCK:
        paths = sorted(_RUNTIMES)
        _RUNTIMES.clear()
    for path in paths:
        try:  # RTLD_NOLOAD: only a runtime still loaded (the others already ran their destructors)
            release = ctypes.CDLL(path, mode=os.RTLD_NOLOAD).finalizePythonInterpreter
        except (OSError, AttributeError):
            continue
        try:
            release.restype = None
            release.argtypes = []
            release()
        except Exception:  # pragma: no cover - exiting anyway
            pass


# --------------------------------------------------------------------------------------------
# formatting and state serialization
# --------------------------------------------------------------------------------------------
class _PlainUnpickler(pickle.Unpickler):
    """Unpickles plain data only (dict, list, tuple, str, bytes, int, float, bool, None)."""

    def find_class(self, module, name):  # noqa: D401  (pickle's API)
        raise pickle.UnpicklingError(f"FMU state holds a `{module}.{name}` object: only plain data is allowed")


_STATE_FORMAT = "acrobat-fmu-state-1"


def _plain(value: Any, where: str) -> Any:
    """Check that ``value`` is plain data (so the state pickles without any class); returns it."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, tuple):
        return tuple(_plain(v, where) for v in value)
    if isinstance(value, dict):
        return {str(k): _plain(v, where) for k, v in value.items()}
    raise TypeError(f"state entry {where!r} holds a {type(value).__name__}: only plain data is allowed")


_FLAT_TYPES = frozenset({float, int, bool, str, type(None)})


def _check_plain(internal: dict) -> None:
    """:func:`_plain` for an internal state dict, cheap when every entry is a float, int, bool, str,
    None or a tuple of those (the per-step case); anything else takes the full check (same error)."""
    flat = _FLAT_TYPES
    if flat.issuperset(map(type, internal.values())):
        return
    for value in internal.values():
        if type(value) not in flat and (type(value) is not tuple or not flat.issuperset(map(type, value))):
            _plain(internal, "internal")
            return


# --------------------------------------------------------------------------------------------
# the slave base class
# --------------------------------------------------------------------------------------------
def _vr_text(vr) -> str:
    """A value reference as the importer passed it: pythonfmu hands it over as a C int, so
    4294967295 arrives as -1 (fmi2ValueReference is unsigned)."""
    return str(vr % 2**32) if isinstance(vr, int) else repr(vr)


_INT32 = (-(2**31), 2**31 - 1)  # fmi2Integer is a C int
_PY_TYPES: dict[str, type] = {"Real": float, "Integer": int, "Boolean": bool}
_PYTHONFMU_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean}
_DEFAULT_OUT: dict[str, Any] = {"Real": _NAN, "Integer": 0, "Boolean": False}


class AcrobatSlave(Fmi2Slave):
    """A pythonfmu slave driven by a variable table, that never lets an exception escape.

    Subclasses set :attr:`VARIABLES` (parameters, inputs, outputs), :attr:`FEEDTHROUGH`
    (output name -> input names it depends on at the same instant), :attr:`DEFAULT_EXPERIMENT`
    and implement the contract below; everything FMI is handled here.

    * ``check(values) -> None``: raise ``ValueError`` (e.g. ``ParameterError``) naming the
      variable, its value and what is allowed; called at ``exit_initialization_mode``.
    * ``initial_internal(values, start_time) -> dict``: the internal state (plain data only:
      floats, ints, bools, strings, tuples, dicts) after initialization.
    * ``compute_outputs(values, internal) -> dict[name, value]``: every output from the current
      parameters, inputs and internal state; pure (called lazily from the getters, so outputs
      that depend on inputs are direct feedthrough).
    * ``step(values, internal, t, h) -> dict``: the internal state after ``[t, t + h]``; may log
      events through :meth:`event` / :meth:`warning`; raises ``ValueError`` to refuse the step.
    * ``rebuild_cache(values, internal)`` (optional): derived objects kept between calls (a
      solved schedule...); must be a deterministic function of ``values`` and ``internal``, so a
      restored state recomputes them bit-identically.
    """

    VARIABLES: tuple = ()
    #: unit name -> SI base-unit exponents (``plant.UNIT_DEFINITIONS`` of the bundle)
    UNIT_DEFINITIONS: Mapping[str, Mapping[str, int]] = {}
    FEEDTHROUGH: Mapping[str, tuple[str, ...]] = {}
    DEFAULT_EXPERIMENT: Mapping[str, float] = {}
    MODEL_DESCRIPTION: str = ""
    log_categories = dict(LOG_CATEGORIES)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.author = "acrobat project"
        self.license = "MIT"
        self.version = "0.1.0"
        self.description = self.MODEL_DESCRIPTION
        self._specs = {v.name: v for v in self.VARIABLES}
        self._values: dict[str, Any] = {
            v.name: _PY_TYPES[v.type](v.start) for v in self.VARIABLES if v.causality != "output"
        }
        self._internal: dict[str, Any] = {"start_time": 0.0, "initialized": False}
        self._derived: Any = None  # cache rebuilt from (values, internal); never serialized
        self._outputs: dict[str, Any] | None = None
        self._error: str | None = None  # first fatal-for-the-run problem (state; refuses steps)
        self._reported: set[str] = set()
        self._sys_path_cleaned = False
        self._getters: list[Callable[[], Any]] = []
        self._setters: list[Callable[[Any], None] | None] = []
        # Fast paths of the getters/setters (per FMI type): value reference -> current value of every
        # variable of that type (outputs valid while ``self._outputs`` is not None), the inputs that
        # a setter may write directly, the output value references; see _fast_get/_fast_set.
        self._table: dict[str, dict[int, Any]] = {t: {} for t in _PY_TYPES}
        self._input_names: dict[str, dict[int, str]] = {t: {} for t in _PY_TYPES}
        self._output_vrs: dict[str, list[int]] = {t: [] for t in _PY_TYPES}
        self._output_names: dict[str, list[str]] = {t: [] for t in _PY_TYPES}
        self._memo: Any = None  # what a subclass keeps from compute_outputs for step (see _current_outputs)
        for spec in self.VARIABLES:
            self._register(spec)
        self._vr_of = {v.name: v.value_reference for v in self.vars.values()}
        self._input_names_all = tuple(v.name for v in self.VARIABLES if v.causality == "input")
        self._terminated = False  # fmi2Terminate was called: no more steps or sets (FMI 2.0 state machine)
        self._fast = {}
        for t in _PY_TYPES:
            out_vrs = frozenset(self._output_vrs[t])
            names = self._output_names[t]
            pick = operator.itemgetter(*names) if len(names) > 1 else ((lambda d, n=names[0]: (d[n],)) if names else None)
            self._fast[t] = (self._table[t], out_vrs, frozenset(self._table[t]), self._input_names[t], _PY_TYPES[t],
                             tuple(self._output_vrs[t]), pick)
        # Real, the type read and written at every step, gets its own get_real/set_real
        self._real_table, self._real_outputs, self._real_known, self._real_inputs = self._fast["Real"][:4]
        guard_runtime_exit(self.resources)
        try:  # the script is imported by now: the host's sys.path is given back at once (in an
            # extracted FMU only: pythonfmu's builder removes the entry it inserted itself)
            if self.resources and (Path(self.resources) / "slavemodule.txt").is_file():
                self._forget_sys_path_entry()
        except Exception:  # pragma: no cover - never an fmi2Fatal from the bookkeeping
            pass

    # ---- variables ------------------------------------------------------------------------
    def _register(self, spec) -> None:
        name, type_ = spec.name, spec.type
        vr = len(self.vars)  # the value reference register_variable gives it
        table = self._table[type_]
        if spec.causality == "output":
            default = _DEFAULT_OUT[type_]
            convert = _PY_TYPES[type_]

            def getter(name=name, default=default, convert=convert):
                outputs = self._current_outputs()
                try:
                    return convert(outputs[name])
                except Exception:  # NaN into an Integer, a missing key...
                    return default

            setter = None
        else:
            convert = _PY_TYPES[type_]

            def getter(name=name):
                return self._values[name]

            def setter(value, name=name, convert=convert):
                new = convert(value)
                if self._specs[name].causality == "parameter":
                    old = self._values[name]
                    if self._internal.get("initialized") and not (new == old or (new != new and old != old)):
                        # FMI 2.0: a fixed parameter is set before exitInitializationMode only (fmi2Error
                        # after it, which pythonfmu cannot return): not applied, and the run is stopped
                        self._fail(f"`{name}` = {value!r}: a fixed parameter cannot change after initialization "
                                   f"(it stays {old!r}; set it before exitInitializationMode, or reset)")
                        return
                    self._derived = None  # derived objects follow the parameters
                self._values[name] = new
                table[vr] = new
                self._outputs = None

        var = _PYTHONFMU_TYPES[type_](
            name,
            causality=Fmi2Causality[spec.causality],
            variability=Fmi2Variability[spec.variability],
            description=spec.description,
            getter=getter,
            setter=setter,
        )
        if spec.causality != "output":
            var.start = self._values[name]
            table[vr] = self._values[name]
            if spec.causality == "input":
                self._input_names[type_][vr] = name
        else:
            table[vr] = _DEFAULT_OUT[type_]
            self._output_vrs[type_].append(vr)
            self._output_names[type_].append(name)
        self.register_variable(var)
        assert var.value_reference == vr
        self._getters.append(getter)
        self._setters.append(setter)

    def _sync_table(self) -> None:
        """Parameters and inputs in the getters' tables again from ``self._values`` (after a state restore)."""
        for name, value in self._values.items():
            self._table[self._specs[name].type][self._vr_of[name]] = value

    def _current_outputs(self) -> dict[str, Any]:
        if self._outputs is None:
            self._memo = None  # compute_outputs may set it again (for a step from this very state)
            try:
                if self._error is not None:
                    self._outputs = {}
                elif self._internal.get("initialized"):
                    self._ensure_derived()
                    self._outputs = dict(self.compute_outputs(self._values, self._internal))
                else:
                    self._outputs = self._initial_outputs()
            except Exception as exc:  # an output that cannot be computed is NaN: an error of this FMU
                self._outputs = {}
                self._not_finite(f"outputs not computable (NaN): {exc}")
            self._drop_unrepresentable(self._outputs)
            self._check_finite(self._outputs)
            self._fill_table(self._outputs)
        return self._outputs

    def _check_finite(self, outputs: dict) -> None:
        """A Real output that is not finite is an error of this FMU, never an OK value: an Error
        line names it, and (after initialization) the run stops at the next doStep (fmi2Discard).
        pythonfmu's getters cannot return fmi2Error, so the value read is NaN with that log line."""
        try:
            try:  # the common case in one sum: a NaN or an inf makes it non-finite (an overflow too: checked below)
                if math.isfinite(sum(self._fast["Real"][6](outputs))):
                    return
            except Exception:  # a missing output (not computable): the names below
                pass
            bad = [n for n in self._output_names["Real"] if n in outputs and not math.isfinite(float(outputs[n]))]
            if not bad:
                return
            shown = ", ".join(f"`{n}` = {float(outputs[n])!r}" for n in bad[:4]) + (" ..." if len(bad) > 4 else "")
            inputs = ", ".join(f"`{n}` = {self._values[n]!r}" for n in self._input_names_all)
            for name in bad:
                outputs[name] = _NAN
            self._not_finite(f"output {shown} is not finite (inputs {inputs}); read as NaN")
        except Exception:  # never an fmi2Fatal from the check itself
            pass

    def _not_finite(self, message: str) -> None:
        if self._error is None and self._internal.get("initialized"):
            self._fail(message)
        else:
            self._report(Fmi2Status.error, message)

    def _fill_table(self, outputs: Mapping[str, Any]) -> None:
        """Every output into the getters' tables, as its getter returns it (converted, or the default
        when missing or not convertible: NaN into an Integer...)."""
        for type_, (table, _, _, _, convert, vrs, pick) in self._fast.items():
            if not vrs:
                continue
            try:
                table.update(zip(vrs, map(convert, pick(outputs))))
            except Exception:
                default = _DEFAULT_OUT[type_]
                for vr, name in zip(vrs, self._output_names[type_]):
                    try:
                        table[vr] = convert(outputs[name])
                    except Exception:
                        table[vr] = default

    def _drop_unrepresentable(self, outputs: dict) -> None:
        """Integer outputs outside the fmi2Integer range (a C int) are dropped, so they read as 0, with
        an Error naming them. pythonfmu's C++ layer converts with PyLong_AsLong and never checks: an
        int beyond 64 bits left an OverflowError pending in the interpreter (the host's next Python
        call failed: "SystemError: ... returned a result with an exception set"), one beyond 32 bits
        was silently truncated (``k_shift`` for ``theta_r = -1e300``, found by tests/test_fmi_fuzz.py)."""
        try:
            low, high = _INT32
            for name in self._output_names["Integer"]:  # the common case first: all in range (or none)
                value = outputs.get(name, 0)
                if type(value) is not int or not low <= value <= high:
                    break
            else:
                return
            for name in [n for n in outputs if n in self._specs and self._specs[n].type == "Integer"]:
                try:
                    value = int(outputs[name])
                except Exception:  # NaN...: the getter reads the default already
                    continue
                if not _INT32[0] <= value <= _INT32[1]:
                    del outputs[name]
                    shown = str(value) if abs(value) < 10**15 else f"{float(value):.6g}"
                    self._report(Fmi2Status.error, f"`{name}` = {shown}: outside the fmi2Integer range "
                                 f"[{_INT32[0]}, {_INT32[1]}]; reads as 0")
        except Exception:  # never an fmi2Fatal from the check itself
            pass

    def _initial_outputs(self) -> dict[str, Any]:
        """Outputs before exitInitializationMode (importers read the InitialUnknowns in initialization
        mode): from the current parameters and inputs; NaN while the parameters are bad (the error is
        reported once, at exitInitializationMode)."""
        try:
            self.check(self._values)
        except ValueError:
            return {}
        start = float(self._internal.get("start_time", 0.0))
        internal = {"start_time": start, "t": start, "initialized": False}
        internal.update(self.initial_internal(self._values, start))
        self._ensure_derived()
        return dict(self.compute_outputs(self._values, internal))

    def _ensure_derived(self) -> None:
        if self._derived is None:
            self._derived = self.rebuild_cache(self._values, self._internal)

    # ---- the subclass contract (defaults) ------------------------------------------------
    def check(self, values: Mapping[str, Any]) -> None:
        """Raise ``ValueError`` for bad parameters (subclass)."""

    def initial_internal(self, values: Mapping[str, Any], start_time: float) -> dict:
        return {}

    def rebuild_cache(self, values: Mapping[str, Any], internal: Mapping[str, Any]) -> Any:
        return True

    def compute_outputs(self, values: Mapping[str, Any], internal: Mapping[str, Any]) -> dict:
        raise NotImplementedError

    def step(self, values: Mapping[str, Any], internal: Mapping[str, Any], t: float, h: float) -> dict:
        raise NotImplementedError

    # ---- logging and the error policy ------------------------------------------------------
    def event(self, message: str) -> None:
        """An event (switch, arrival) for the importer's log, category ``logEvents``."""
        self.log(message, Fmi2Status.ok, "logEvents")

    def warning(self, message: str) -> None:
        self._report(Fmi2Status.warning, message)

    def _report(self, status: Fmi2Status, message: str, *, once: bool = True) -> None:
        """Log ``message``; errors also go to stderr (the C++ layer drops all logs when loggingOn is off)."""
        if once:
            if message in self._reported:
                return
            self._reported.add(message)
        category = {Fmi2Status.warning: "logStatusWarning", Fmi2Status.discard: "logStatusDiscard",
                    Fmi2Status.error: "logStatusError", Fmi2Status.fatal: "logStatusFatal"}.get(status, "logAll")
        line = f"{self.modelName} `{self.instance_name}`: {message}"
        try:
            self.log(line, status, category)
            if status >= Fmi2Status.error:
                print(f"[{status.name.upper()}] {line}", file=sys.stderr, flush=True)
        except Exception:  # a closed stderr must not become an fmi2Fatal
            pass

    def _fail(self, message: str) -> None:
        """Record the first run-stopping problem: from now on every doStep returns fmi2Discard."""
        if self._error is None:
            self._error = message
            self._outputs = None
        self._report(Fmi2Status.error, message)

    # ---- FMI entry points (never raise) ---------------------------------------------------
    def setup_experiment(self, start_time: float, stop_time=None, tolerance=None):
        try:
            start = float(start_time)
            if not math.isfinite(start):
                self._fail(f"`startTime` = {start_time!r}: must be finite (s)")
                return False
            self._internal["start_time"] = start
            self._internal["t"] = start
            self._outputs = None
            return True
        except Exception as exc:
            self._fail(f"setupExperiment failed: {exc}")
            return False

    def enter_initialization_mode(self):
        try:
            self._forget_sys_path_entry()
            return True
        except Exception as exc:
            self._fail(f"enterInitializationMode failed: {exc}")
            return False

    def exit_initialization_mode(self):
        return self._initialize()

    def _initialize(self) -> bool:
        try:
            if self._error is not None:
                return False
            self.check(self._values)
            start = float(self._internal.get("start_time", 0.0))
            internal = {"start_time": start, "t": start, "initialized": True}
            internal.update(self.initial_internal(self._values, start))
            _plain(internal, "internal")
            self._internal = internal
            self._derived = None
            self._outputs = None
            self._ensure_derived()
            return True
        except ValueError as exc:  # ParameterError: "`field` = value: allowed"
            self._fail(str(exc))
            return False
        except Exception as exc:
            self._fail(f"initialization failed: {type(exc).__name__}: {exc}")
            return False

    def do_step(self, current_time: float, step_size: float) -> bool:
        """One communication step; a refusal (False: fmi2Discard) always carries its own log message.

        Messages are logged once each (:meth:`_report`), so a refusal whose reason was already
        logged (a second refused doStep, a failure that repeats after a state restore) would
        otherwise return fmi2Discard in silence."""
        mark = len(self.log_queue)
        done = self._do_step(current_time, step_size)
        try:
            if not done and not any(int(m.status) > int(Fmi2Status.ok) for m in self.log_queue[mark:]):
                self._report(Fmi2Status.discard, f"doStep(currentCommunicationPoint = {current_time!r}) refused "
                             f"(returns fmi2Discard) because: {self._error}", once=False)
        except Exception:  # never an fmi2Fatal from the bookkeeping
            pass
        return done

    def _do_step(self, current_time: float, step_size: float) -> bool:
        try:
            if self._refuse_when_terminated(f"doStep(currentCommunicationPoint = {current_time!r})"):
                return False
            if not self._internal.get("initialized") and self._error is None:
                if "t" not in self._internal:
                    self._internal["t"] = float(self._internal.get("start_time", 0.0))
                if not self._initialize():
                    return False
            if self._error is not None:
                self._report(Fmi2Status.discard, f"doStep refused (returns fmi2Discard) because: {self._error}")
                return False
            t, h = float(current_time), float(step_size)
            if not (math.isfinite(t) and math.isfinite(h) and h >= 0.0):
                self._fail(f"doStep(currentCommunicationPoint = {current_time!r}, communicationStepSize = {step_size!r}): "
                           "both must be finite and the step >= 0 (s)")
                return False
            self._ensure_derived()
            at_t = dict(self._internal)
            at_t["t"] = t  # the master's communication point is the time of the step
            internal = dict(self.step(self._values, at_t, t, h))
            internal["t"] = t + h
            _check_plain(internal)
            self._internal = internal
            self._outputs = None
            return True
        except ValueError as exc:
            self._fail(f"doStep at t = {current_time!r} s: {exc}")
            return False
        except Exception as exc:
            self._fail(f"doStep at t = {current_time!r} s failed: {type(exc).__name__}: {exc}")
            return False

    def terminate(self):
        try:
            self._terminated = True
            self._forget_sys_path_entry()
        except Exception:
            pass

    def _refuse_when_terminated(self, call: str) -> bool:
        """True (and an Error line) if the instance is terminated: FMI 2.0 allows only the getters,
        fmi2Reset and fmi2FreeInstance after fmi2Terminate."""
        if not self._terminated:
            return False
        self._report(Fmi2Status.error, f"{call} after fmi2Terminate: refused (FMI 2.0 allows only get*, "
                     "fmi2Reset and fmi2FreeInstance in the terminated state)", once=False)
        return True

    def _forget_sys_path_entry(self) -> None:
        """pythonfmu's C++ layer inserts ``resources/`` at ``sys.path[0]`` once per instantiation
        (before it imports the script) and never removes it; nothing needs it after the import (the
        bundle is imported by absolute path), so each instance removes its entry in ``__init__``."""
        if self._sys_path_cleaned or not self.resources:
            return
        self._sys_path_cleaned = True
        target = str(Path(self.resources))
        for i, entry in enumerate(sys.path):
            if entry == target or entry == self.resources:
                del sys.path[i]
                break

    # getters/setters: same contract as pythonfmu's, but never raising and a bit faster
    def _get(self, vrs, type_: str) -> list:
        default = _DEFAULT_OUT[type_]
        out = []
        for vr in vrs:
            try:
                self._variable(vr, type_)
                out.append(_PY_TYPES[type_](self._getters[vr]()))
            except Exception as exc:
                self._report(Fmi2Status.error, f"get{type_}(valueReference = {_vr_text(vr)}): {exc}")
                out.append(default)
        return out

    def _variable(self, vr, type_: str):
        """The variable with value reference ``vr``, or a LookupError/TypeError saying what is wrong."""
        var = self.vars.get(vr)
        if var is None:
            raise LookupError(f"no variable has this value reference (this FMU has 0 to {len(self.vars) - 1})")
        if type(var) is not _PYTHONFMU_TYPES[type_]:
            raise TypeError(f"`{var.name}` is a{'n' if type(var).__name__[0] in 'AEIOU' else ''} "
                            f"{type(var).__name__}, not a {type_}")
        return var

    def _set(self, vrs, values, type_: str) -> None:
        if self._terminated and self._refuse_when_terminated(f"set{type_}(valueReference = {list(vrs)!r})"):
            return
        for vr, value in zip(vrs, values):
            try:
                var = self._variable(vr, type_)
                setter = self._setters[vr]
                if setter is None:
                    raise TypeError(f"`{var.name}` is an output and cannot be set")
                setter(value)
            except Exception as exc:
                self._report(Fmi2Status.error, f"set{type_}(valueReference = {_vr_text(vr)}, value = {value!r}): {exc}")

    def _fast_get(self, vrs, type_: str) -> list:
        """:meth:`_get` from the table: outputs computed once per (parameters, inputs, state), then
        read as dict lookups. Anything unusual (an unknown value reference, another type) takes
        :meth:`_get`, which reports it."""
        try:
            table, output_vrs, known, _, _, _, _ = self._fast[type_]
            if self._outputs is None and not output_vrs.isdisjoint(vrs):
                if not known.issuperset(vrs):
                    raise LookupError(vrs)
                self._current_outputs()
            return [table[vr] for vr in vrs]
        except Exception:
            return self._get(vrs, type_)

    def _fast_set(self, vrs, values, type_: str) -> None:
        """:meth:`_set` for inputs written directly (parameters and anything unusual take :meth:`_set`)."""
        done = 0
        try:
            if self._terminated:
                raise RuntimeError  # _set refuses it with its log line
            table, _, _, inputs, convert, _, _ = self._fast[type_]
            stored = self._values
            for vr, value in zip(vrs, values):
                name = inputs[vr]
                value = convert(value)
                stored[name] = value
                table[vr] = value
                self._outputs = None
                done += 1
        except Exception:
            self._set(list(vrs)[done:], list(values)[done:], type_)

    def get_real(self, vrs):
        try:  # _fast_get(vrs, "Real"), written out
            if self._outputs is None and not self._real_outputs.isdisjoint(vrs):
                if not self._real_known.issuperset(vrs):
                    raise LookupError(vrs)
                self._current_outputs()
            table = self._real_table
            return [table[vr] for vr in vrs]
        except Exception:
            return self._get(vrs, "Real")

    def get_integer(self, vrs):
        return self._fast_get(vrs, "Integer")

    def get_boolean(self, vrs):
        return self._fast_get(vrs, "Boolean")

    def get_string(self, vrs):
        self._report(Fmi2Status.error, f"getString(valueReference = {list(vrs)!r}): this FMU has no String variables")
        return ["" for _ in vrs]

    def set_real(self, vrs, values):
        done = 0
        try:  # _fast_set(vrs, values, "Real"), written out
            if self._terminated:
                raise RuntimeError  # _set refuses it with its log line
            inputs, table, stored = self._real_inputs, self._real_table, self._values
            for vr, value in zip(vrs, values):
                name = inputs[vr]
                value = float(value)
                stored[name] = value
                table[vr] = value
                self._outputs = None
                done += 1
        except Exception:
            self._set(list(vrs)[done:], list(values)[done:], "Real")

    def set_integer(self, vrs, values):
        self._fast_set(vrs, values, "Integer")

    def set_boolean(self, vrs, values):
        self._fast_set(vrs, values, "Boolean")

    def set_string(self, vrs, values):
        self._report(Fmi2Status.error, f"setString(valueReference = {list(vrs)!r}): this FMU has no String variables")

    # ---- whole-state save / restore -------------------------------------------------------
    def _get_fmu_state(self) -> dict:
        """Everything: parameters, inputs, internal state, the error; plus the derived cache (in memory only)."""
        try:
            return {
                "format": _STATE_FORMAT,
                "model": self.modelName,
                "values": dict(self._values),
                "internal": dict(self._internal),
                "error": self._error,
                "derived": self._derived,
            }
        except Exception as exc:
            self._report(Fmi2Status.error, f"getFMUstate failed: {exc}")
            return {"format": _STATE_FORMAT, "model": self.modelName, "broken": str(exc)}

    def _set_fmu_state(self, state) -> None:
        try:
            if not isinstance(state, dict) or state.get("format") != _STATE_FORMAT:
                raise ValueError(f"not a state of this FMU (format {getattr(state, 'get', lambda k: None)('format')!r})")
            if state.get("model") != self.modelName:
                raise ValueError(f"a state of {state.get('model')!r}, not of {self.modelName!r}")
            if "broken" in state:
                raise ValueError(f"the state was saved broken: {state['broken']}")
            values, internal = state["values"], state["internal"]
            if set(values) != set(self._values):
                raise ValueError("the state's variables do not match this FMU's")
            self._values = {name: _PY_TYPES[self._specs[name].type](v) for name, v in values.items()}
            self._sync_table()
            self._internal = dict(internal)
            self._error = state.get("error")
            self._derived = state.get("derived")  # None after deserialization: rebuilt on demand
            self._outputs = None
        except Exception as exc:
            self._fail(f"setFMUstate refused: {exc}")

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        try:
            plain = {k: _plain(state[k], k) for k in ("format", "model", "values", "internal", "error") if k in state}
            if "broken" in state:
                plain["broken"] = str(state["broken"])
            return pickle.dumps(plain, protocol=4)
        except Exception as exc:
            return pickle.dumps({"format": _STATE_FORMAT, "model": None, "broken": f"serialization failed: {exc}"}, protocol=4)

    @staticmethod
    def _fmu_state_from_bytes(data: bytes) -> dict:
        try:
            state = _PlainUnpickler(io.BytesIO(bytes(data))).load()
            if not isinstance(state, dict):
                raise ValueError("not a dict")
            state.setdefault("derived", None)
            return state
        except Exception as exc:
            return {"format": _STATE_FORMAT, "model": None, "broken": f"deserialization failed: {exc}"}

    # ---- modelDescription.xml -------------------------------------------------------------
    def to_xml(self, model_options: Mapping[str, Any] = {}) -> Element:  # noqa: B006  (pythonfmu's signature)
        """pythonfmu's root and ``<CoSimulation>``, then everything else from the variable table by the
        project's one model-description writer (``build_scripts.model_description``; the build's,
        never imported inside the FMU): units, log categories, the default experiment, variables with
        unit/min/max/exact start, and a ModelStructure with output dependencies and InitialUnknowns."""
        from build_scripts.model_description import append_model_parts  # noqa: PLC0415  (build time only)

        options = dict(CAPABILITY_FLAGS)
        options.update(model_options)
        root = super().to_xml(options)
        for child in list(root):
            if child.tag != "CoSimulation":
                root.remove(child)
        return append_model_parts(
            root, self.VARIABLES, self.UNIT_DEFINITIONS, log_categories=self.log_categories,
            default_experiment=self.DEFAULT_EXPERIMENT, feedthrough=self.FEEDTHROUGH, starts=self._values,
        )
