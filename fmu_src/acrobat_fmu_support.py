"""The controller FMU's slave core: a pythonfmu slave driven by a variable table, that never lets an
exception escape. (The plant FMU is compiled C: fmu_src/c/.)

The slave (``acrobat_controller_fmu.AcrobatController``) subclasses :class:`AcrobatSlave` and only
says what its variables are, how its outputs follow from parameters, inputs and internal state, and
what one step does. Beside this module, by job: :mod:`acrobat_fmu_workarounds` (pythonfmu's shared
interpreter, script re-runs and exit), :mod:`acrobat_fmu_state` (the whole state, serialized as plain
data) and :mod:`acrobat_fmu_description` (capability flags, units, log categories, the variable
record, the modelDescription writer).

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

Getters and setters have one fast path (:meth:`AcrobatSlave._read`, :meth:`AcrobatSlave._write`:
table lookups, outputs computed once per parameters, inputs and state) and one checked path
(:meth:`AcrobatSlave._checked_read`, :meth:`AcrobatSlave._checked_write`) that anything unusual
falls back to and that names what is wrong.

This module and its three siblings are imported by their top-level names, as the script finds
them in the FMU's ``resources/`` (the builder lists them as project files).
"""
from __future__ import annotations

import math
import operator
import sys
from pathlib import Path
from typing import Any, Callable, Mapping, NamedTuple
from xml.etree.ElementTree import Element

import acrobat_fmu_state as fmu_state
from acrobat_fmu_description import CAPABILITY_FLAGS, LOG_CATEGORIES, complete_model_description
from acrobat_fmu_workarounds import guard_runtime_exit, own_pythonfmu

_PYTHONFMU = own_pythonfmu(__file__)  # the FMU's own copy, kept out of the host's sys.modules
Fmi2Slave = _PYTHONFMU["pythonfmu"].Fmi2Slave
Fmi2Causality, Fmi2Status, Fmi2Variability = (getattr(_PYTHONFMU["pythonfmu.enums"], n)
                                              for n in ("Fmi2Causality", "Fmi2Status", "Fmi2Variability"))
Boolean, Integer, Real = (getattr(_PYTHONFMU["pythonfmu.variables"], n) for n in ("Boolean", "Integer", "Real"))

__all__ = ["AcrobatSlave"]

_NAN = math.nan


def _vr_text(vr) -> str:
    """A value reference as the importer passed it: pythonfmu hands it over as a C int, so
    4294967295 arrives as -1 (fmi2ValueReference is unsigned)."""
    return str(vr % 2**32) if isinstance(vr, int) else repr(vr)


_INT32 = (-(2**31), 2**31 - 1)  # fmi2Integer is a C int
_PY_TYPES: dict[str, type] = {"Real": float, "Integer": int, "Boolean": bool}
_PYTHONFMU_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean}
_DEFAULT_OUT: dict[str, Any] = {"Real": _NAN, "Integer": 0, "Boolean": False}


class _TypeTable(NamedTuple):
    """The fast paths' data for one FMI type: value reference -> current value of every variable of
    that type (outputs valid while the slave's ``_outputs`` is not None), the output value
    references, every known value reference, the inputs a setter may write directly (value
    reference -> name), the conversion, the outputs' value references in table order and a picker
    of their values from an outputs dict."""

    table: dict
    output_vrs: frozenset
    known: frozenset
    inputs: dict
    convert: type
    vrs: tuple
    pick: Any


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
        # a setter may write directly, the output value references; see _read/_write.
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
        self._fast: dict[str, _TypeTable] = {}
        for t in _PY_TYPES:
            out_vrs = frozenset(self._output_vrs[t])
            names = self._output_names[t]
            pick = operator.itemgetter(*names) if len(names) > 1 else ((lambda d, n=names[0]: (d[n],)) if names else None)
            self._fast[t] = _TypeTable(self._table[t], out_vrs, frozenset(self._table[t]), self._input_names[t],
                                       _PY_TYPES[t], tuple(self._output_vrs[t]), pick)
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
                if math.isfinite(sum(self._fast["Real"].pick(outputs))):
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
            fmu_state.plain(internal, "internal")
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
            fmu_state.check_plain(internal)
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

    # ---- getters/setters: pythonfmu's contract, never raising -----------------------------
    def _read(self, vrs, type_: str) -> list:
        """The fast path of every getter: outputs computed once per (parameters, inputs, state), then
        each value a dict lookup. Anything unusual (an unknown value reference, another type) takes
        :meth:`_checked_read`, which reports it."""
        try:
            fast = self._fast[type_]
            if self._outputs is None and not fast.output_vrs.isdisjoint(vrs):
                if not fast.known.issuperset(vrs):
                    raise LookupError(vrs)
                self._current_outputs()
            table = fast.table
            return [table[vr] for vr in vrs]
        except Exception:
            return self._checked_read(vrs, type_)

    def _write(self, vrs, values, type_: str) -> None:
        """The fast path of every setter: inputs written directly into the values and the table;
        parameters, a terminated instance and anything unusual take :meth:`_checked_write`."""
        done = 0
        try:
            if self._terminated:
                raise RuntimeError  # _checked_write refuses it with its log line
            fast = self._fast[type_]
            inputs, table, convert, stored = fast.inputs, fast.table, fast.convert, self._values
            for vr, value in zip(vrs, values):
                name = inputs[vr]
                value = convert(value)
                stored[name] = value
                table[vr] = value
                self._outputs = None
                done += 1
        except Exception:
            self._checked_write(list(vrs)[done:], list(values)[done:], type_)

    def _checked_read(self, vrs, type_: str) -> list:
        """Each value through its variable's getter, an Error line naming what is wrong with a value
        reference (and the type's default value read for it)."""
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

    def _checked_write(self, vrs, values, type_: str) -> None:
        """Each value through its variable's setter (a parameter's checks), an Error line naming what
        is wrong with a value reference or a value (that one not applied)."""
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

    def _variable(self, vr, type_: str):
        """The variable with value reference ``vr``, or a LookupError/TypeError saying what is wrong."""
        var = self.vars.get(vr)
        if var is None:
            raise LookupError(f"no variable has this value reference (this FMU has 0 to {len(self.vars) - 1})")
        if type(var) is not _PYTHONFMU_TYPES[type_]:
            raise TypeError(f"`{var.name}` is a{'n' if type(var).__name__[0] in 'AEIOU' else ''} "
                            f"{type(var).__name__}, not a {type_}")
        return var

    def get_real(self, vrs):
        return self._read(vrs, "Real")

    def get_integer(self, vrs):
        return self._read(vrs, "Integer")

    def get_boolean(self, vrs):
        return self._read(vrs, "Boolean")

    def get_string(self, vrs):
        self._report(Fmi2Status.error, f"getString(valueReference = {list(vrs)!r}): this FMU has no String variables")
        return ["" for _ in vrs]

    def set_real(self, vrs, values):
        self._write(vrs, values, "Real")

    def set_integer(self, vrs, values):
        self._write(vrs, values, "Integer")

    def set_boolean(self, vrs, values):
        self._write(vrs, values, "Boolean")

    def set_string(self, vrs, values):
        self._report(Fmi2Status.error, f"setString(valueReference = {list(vrs)!r}): this FMU has no String variables")

    # ---- whole-state save / restore -------------------------------------------------------
    def _get_fmu_state(self) -> dict:
        """Everything: parameters, inputs, internal state, the error; plus the derived cache (in memory only)."""
        try:
            return {
                "format": fmu_state.STATE_FORMAT,
                "model": self.modelName,
                "values": dict(self._values),
                "internal": dict(self._internal),
                "error": self._error,
                "derived": self._derived,
            }
        except Exception as exc:
            self._report(Fmi2Status.error, f"getFMUstate failed: {exc}")
            return {"format": fmu_state.STATE_FORMAT, "model": self.modelName, "broken": str(exc)}

    def _set_fmu_state(self, state) -> None:
        try:
            if not isinstance(state, dict) or state.get("format") != fmu_state.STATE_FORMAT:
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
        return fmu_state.to_bytes(state)

    @staticmethod
    def _fmu_state_from_bytes(data: bytes) -> dict:
        return fmu_state.from_bytes(data)

    # ---- modelDescription.xml -------------------------------------------------------------
    def to_xml(self, model_options: Mapping[str, Any] = {}) -> Element:  # noqa: B006  (pythonfmu's signature)
        """pythonfmu's root and ``<CoSimulation>`` with :data:`CAPABILITY_FLAGS`, completed from the
        variable table (:func:`acrobat_fmu_description.complete_model_description`)."""
        options = dict(CAPABILITY_FLAGS)
        options.update(model_options)
        return complete_model_description(super().to_xml(options), self)
