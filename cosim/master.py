"""The co-simulation master: FMI 2.0 co-simulation FMUs on fmpy, event-exact.

Time grid
    Communication points t_n = t0 + n*h from an integer counter (never a running sum), the last one
    clipped to ``stop_time``. Event instants are extra points between grid points; after an event
    the master steps on to the next grid point.

Exchange
    At every communication point the outputs are propagated in the order of
    :func:`cosim.graph.exchange_waves`: outputs without direct feedthrough first (a plant's state at
    t), then the inputs they drive, then the feedthrough outputs computed from them (a controller's
    command for [t, t+h)), ..., and only then every FMU steps. An algebraic loop is an error.

Time events
    Outputs named in ``time_event_outputs`` announce the next event instant (absolute time). The
    master ends a step exactly there (``t + h == t_event`` in floating point) when every FMU can
    handle variable communication steps.

Event rows
    At an event instant the result gets two rows with the same time: the left row holds the values
    right after the step that reaches the instant, before the exchange there (continuous outputs
    exact, a feedthrough command still the old one), the right row the values after the exchange.
    FMI 2.0 co-simulation has no event mode, so an output that an FMU switches inside its own
    doStep shows its new value in both rows.

State events
    Outputs named in ``state_event_outputs`` are switching functions. Contract: read after the
    exchange at each communication point, continuous in time between events, and changing sign at
    the event; a component may redefine its function at its event as long as the new one has the
    sign the old one reached (or select one direction with ``{output: -1 or +1}``). A sign change
    between two communication points makes the master roll every FMU back with
    fmi2SetFMUstate and bracket the crossing with the Illinois variant of regula falsi (bisection
    safeguard) until the bracket is narrower than ``event_tolerance``; it then steps to the right
    end of the bracket, so after the event the function has changed sign. Every trial is one step
    from the saved state at the left end, so the accepted step is bit-identical to a replay.

State saving policy (``state_saving``)
    'always': fmi2GetFMUstate of every FMU before every step (simple, costs one get+free per FMU
    per step). 'predict' (default): a snapshot is taken before a step only when the linear
    extrapolation of a switching function over twice the step predicts a sign change, or after an
    event, plus a checkpoint every ``checkpoint_interval`` steps. If a crossing comes without a
    snapshot at the step start, the master restores the last checkpoint and replays the logged
    steps (deterministic, so bit-identical) up to the step start. Both policies give the same
    result; 'predict' saves the state-saving cost on most steps. 'checkpoint': checkpoints only
    (every crossing is found by restore + replay; for switching functions that extrapolate badly).
    Measured with two pythonfmu FMUs at 1 ms steps (bench/bench_master.py): 'predict' about 99k
    steps/s, 'always' about 67k (a get+free of a pythonfmu state is about 2.5 us per FMU, a JSON
    dump of its variables, plus the extra call overhead), fixed step about 110k.

Speed
    The per-step work (exchange, step, record row, switching-function read) is generated as
    straight-line Python over prebuilt ctypes arrays and fmpy's loaded C functions (no per-step
    allocation in fmpy's wrappers). Inputs whose value did not change are not set again
    (``skip_unchanged_inputs``; after every rollback all are set). One fmi2Get<kind> per FMU and
    kind reads every value needed after the step (connected, recorded, event outputs) into one
    buffer that the rows and the event checks read; a feedthrough output is read a second time,
    after the inputs it follows are set, only when an input of its FMU was set in this exchange
    (otherwise the FMU saw no call since the first read: same value). The acrobat pair at 1 ms:
    6 FMI calls per step (was 7), about 48 us per step against 52 (bench/bench_cosim.py).

Failures
    fmi2Discard: roll back and retry with half the step, down to ``min_step``, then
    :class:`MasterError`. fmi2Error / fmi2Fatal: stop at once with :class:`MasterError` naming the
    FMU, function, time and log lines and carrying the partial :class:`Result`; the failed
    instance is then only freed (Error) or left alone (Fatal). A NaN or infinite Real output is an
    error of the FMU that returned it, whether it drives an input or is only recorded: the run
    stops with status 'non-finite', naming the FMU, the output, the time and the FMU's last log
    lines (every value read is checked, at every read; a value that a connection's linear
    transformation makes infinite is refused naming the input it would drive). A time-event
    output may be +inf: "no event announced". ``max_wall_time`` is checked before every step: a slow step ends the
    run at the next step boundary; a doStep that never returns cannot be interrupted in-process,
    :func:`cosim.simulate_isolated` runs the master in a child process and kills it.
"""
from __future__ import annotations

import ctypes
import logging
import math
import time as _time
from typing import Callable, Mapping, Sequence

from .errors import ConfigurationError, MasterError
from .fmu import STATUS, FmuCallFailed, Unit
from .graph import exchange_waves
from .result import Event, OutputError, Result, make_samples
from .system import System

ProgressCallback = Callable[[float, float], object]

#: The shortest step accepted, in spacings of doubles at the run's largest |time|: every grid point
#: t0 + n*h distinct and every step exact to 2**-20 (1e-6) of itself. Larger times with shorter
#: steps are refused (start_time = 1e16 with h = 0.01 would give one time for every row).
GRID_RESOLUTION = 2 ** 20
_log = logging.getLogger("cosim")
#: generated step code by source text (names only, no values: a repeated run reuses the code object)
_COMPILED: dict[str, object] = {}


def simulate(system: System, *, stop_time: float, step_size: float, start_time: float = 0.0,
             output_interval: float | None = None, record: Sequence[str] | None = None,
             events: bool = True,
             time_event_outputs: Mapping[str, str | Sequence[str]] | None = None,
             state_event_outputs: Mapping[str, str | Sequence[str] | Mapping[str, int]] | None = None,
             event_tolerance: float | None = None, min_step: float | None = None,
             state_saving: str = "predict", checkpoint_interval: int = 100,
             respect_terminated: bool = False, max_wall_time: float | None = None,
             progress: ProgressCallback | None = None, log_lines: int = 50,
             skip_unchanged_inputs: bool = True, validate: bool = True,
             sink=None, keep_samples: bool = True, flush_interval: float = 0.25, stop=None) -> Result:
    """Run ``system`` from ``start_time`` to ``stop_time`` and return a :class:`Result`.

    ``step_size``: the communication grid step h, also the longest step taken. ``output_interval``:
    a multiple of h (default h). ``record``: 'comp.var' names to record (default: every output).
    ``events=False``: fixed-step baseline, no time or state events (sign changes are only logged as
    'step-end'). ``time_event_outputs``: {component: output or [outputs]} holding absolute next
    event times. ``state_event_outputs``: {component: output, [outputs] or {output: direction}}
    with direction -1 (falling only), +1 (rising only) or 0 (either). ``event_tolerance``: width
    of the final bracket in seconds (default 1e-12 s, or 4 spacings of doubles at the largest time
    if that is wider; a smaller value is refused). ``min_step``: shortest retry after fmi2Discard (default
    h / 2**20). ``respect_terminated``: stop on a Discard whose fmi2Terminated status is true (the
    FMI 2.0 reading; pythonfmu sets it on every Discard, so the default retries). ``max_wall_time``:
    seconds of wall clock after which the run stops with :class:`MasterError` (checked before
    every step). ``progress(t, stop_time)``: called about every 1 % of simulated time.
    ``skip_unchanged_inputs``: no fmi2Set call for inputs whose values equal the ones set last (an
    input keeps its value, FMI 2.0 section 4.2.1); set False for FMUs whose setters do more than
    store the value. After every rollback all inputs are set again. ``validate``: check each
    modelDescription.xml with fmpy's validator first (a failure is a ConfigurationError).

    Streaming: ``sink`` (e.g. :class:`cosim.result.CsvSink`) gets ``sink.write(rows)`` with the
    rows made since the last call, at least every ``flush_interval`` seconds of wall clock, at
    every progress point and at the end, whatever the way out (so a long run loses at most
    ``flush_interval`` of work when killed); with ``keep_samples=False`` the rows are not also
    kept in memory (``Result.samples`` is empty, ``Result.n_rows`` and ``Result.last_time`` count
    them): memory stays bounded whatever the run's length. A failing ``sink.write`` ends the run
    (status 'exception', its message). ``stop``: an object whose ``requested`` attribute, once
    true, ends the run at the next step boundary with status 'interrupted' (set it from a signal
    handler: nothing is raised inside an FMU call).
    """
    return Master(system, stop_time=stop_time, step_size=step_size, start_time=start_time,
                  output_interval=output_interval, record=record, events=events,
                  time_event_outputs=time_event_outputs, state_event_outputs=state_event_outputs,
                  event_tolerance=event_tolerance, min_step=min_step, state_saving=state_saving,
                  checkpoint_interval=checkpoint_interval, respect_terminated=respect_terminated,
                  max_wall_time=max_wall_time, progress=progress, log_lines=log_lines,
                  skip_unchanged_inputs=skip_unchanged_inputs, validate=validate, sink=sink,
                  keep_samples=keep_samples, flush_interval=flush_interval, stop=stop).run()


def _number(field: str, value, *, positive=False, allow_none=False):
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
        raise ConfigurationError(field, value, "must be a finite number")
    if positive and value <= 0:
        raise ConfigurationError(field, value, "must be > 0")
    return float(value)


def _check_parameter(unit: Unit, var: str, value, field: str) -> None:
    """The refusals of ``Unit.set_value`` before any FMU is instantiated (no FMI call here)."""
    v = unit.variable(var, field)
    if v.causality not in ("parameter", "input") or v.variability == "constant":
        raise ConfigurationError(field, f"{unit.name}.{var}", f"causality {v.causality}, variability {v.variability}: "
                                                             "only parameters and inputs can be set")
    kind = unit.kind(var)
    shown = f"{unit.name}.{var} = {value!r}"
    if kind == "Real" and (isinstance(value, str) or not math.isfinite(float(value))):
        raise ConfigurationError(field, shown, "Real needs a finite number")
    if kind == "Integer" and (isinstance(value, str) or not math.isfinite(float(value)) or float(value) != int(value)):
        raise ConfigurationError(field, shown, "Integer needs a whole number")
    if kind == "Boolean" and not (isinstance(value, bool) or (isinstance(value, str) and value.lower() in
                                                              ("true", "false", "1", "0"))):
        raise ConfigurationError(field, shown, "Boolean needs true or false (a number is not taken for a Boolean)")
    if kind in ("Real", "Integer") and isinstance(value, bool):
        raise ConfigurationError(field, shown, f"{kind} needs a number, not true/false")
    if kind in ("Real", "Integer"):  # FMI 2.0 (2.2.7): a value must lie in the declared [min, max]
        low, high = _declared_bounds(v)
        if not low <= float(value) <= high:
            raise ConfigurationError(field, shown, f"outside [{low!r}, {high!r}], the range {unit.path.name} declares "
                                                   "for it (min/max in its modelDescription.xml)")


def _declared_bounds(v) -> tuple[float, float]:
    """``(min, max)`` of a variable, from the variable or its declared type (infinite where absent)."""
    def bound(name, default):
        for source in (v, v.declaredType):
            text = getattr(source, name, None) if source is not None else None
            if text not in (None, ""):
                try:
                    return float(text)
                except (TypeError, ValueError):
                    return default
        return default
    return bound("min", -math.inf), bound("max", math.inf)


def exact_step(t: float, t_end: float) -> float:
    """A step h > 0 with ``t + h == t_end`` in floating point whenever such an h exists."""
    h = t_end - t
    for _ in range(4):
        s = t + h
        if s == t_end:
            break
        h = math.nextafter(h, math.inf if s < t_end else -math.inf)
    return h


class Master:
    """A compiled co-simulation: see :func:`simulate` for the options. ``run()`` may be called once."""

    def __init__(self, system: System, *, stop_time: float, step_size: float, start_time: float = 0.0,
                 output_interval: float | None = None, record: Sequence[str] | None = None,
                 events: bool = True, time_event_outputs=None, state_event_outputs=None,
                 event_tolerance: float | None = None, min_step: float | None = None,
                 state_saving: str = "predict", checkpoint_interval: int = 100,
                 respect_terminated: bool = False, max_wall_time: float | None = None,
                 progress: ProgressCallback | None = None, log_lines: int = 50,
                 skip_unchanged_inputs: bool = True, validate: bool = True,
                 sink=None, keep_samples: bool = True, flush_interval: float = 0.25, stop=None):
        if not isinstance(system, System):
            raise ConfigurationError("system", type(system).__name__, "must be a cosim.System")
        self.system = system
        self.t0 = _number("start_time", start_time)
        self.t_stop = _number("stop_time", stop_time)
        if self.t_stop <= self.t0:
            raise ConfigurationError("stop_time", stop_time, f"must be > start_time = {start_time}")
        self.h = _number("step_size", step_size, positive=True)
        t_big = max(abs(self.t0), abs(self.t_stop))
        spacing = math.ulp(t_big)
        if self.h < GRID_RESOLUTION * spacing:
            raise ConfigurationError("step_size", step_size,
                                     f"too short for times up to {t_big!r} s, where doubles are {spacing!r} s apart: "
                                     f"the grid t0 + n*h needs h >= {GRID_RESOLUTION * spacing!r} s there ({GRID_RESOLUTION} "
                                     "spacings, every step exact to 1e-6); use a longer step or a start time nearer 0")
        span = self.t_stop - self.t0
        n = span / self.h
        self.n_steps = max(1, round(n)) if abs(n - round(n)) <= 1e-9 * max(1.0, n) else math.ceil(n)
        oi = self.h if output_interval is None else _number("output_interval", output_interval, positive=True)
        k = oi / self.h
        if abs(k - round(k)) > 1e-9 * max(1.0, k) or round(k) < 1:
            raise ConfigurationError("output_interval", output_interval, f"must be a whole multiple of step_size = {step_size}")
        self.record_every = int(round(k))
        self.events_on = bool(events)
        tol_floor = 4.0 * spacing
        if event_tolerance is None:
            event_tolerance = max(1e-12, tol_floor)
        self.tol = _number("event_tolerance", event_tolerance, positive=True)
        if self.tol < tol_floor:
            raise ConfigurationError("event_tolerance", event_tolerance,
                                     f"smaller than 4 spacings of doubles at t = {t_big!r} s: needs >= {tol_floor!r} s "
                                     "(an event cannot be bracketed closer than the time can be written)")
        self.min_step = self.h / 2.0 ** 20 if min_step is None else _number("min_step", min_step, positive=True)
        if state_saving not in ("predict", "always", "checkpoint"):
            raise ConfigurationError("state_saving", state_saving, "must be 'predict', 'always' or 'checkpoint'")
        self.state_saving = state_saving
        if isinstance(checkpoint_interval, bool) or not isinstance(checkpoint_interval, int) or checkpoint_interval < 1:
            raise ConfigurationError("checkpoint_interval", checkpoint_interval, "must be an int >= 1")
        self.checkpoint_interval = checkpoint_interval
        self.respect_terminated = bool(respect_terminated)
        self.max_wall_time = _number("max_wall_time", max_wall_time, positive=True, allow_none=True)
        if progress is not None and not callable(progress):
            raise ConfigurationError("progress", progress, "must be callable(t, stop_time)")
        self.progress = progress
        self.skip_unchanged_inputs = bool(skip_unchanged_inputs)
        if sink is not None and not callable(getattr(sink, "write", None)):
            raise ConfigurationError("sink", sink, "must have a write(rows) method")
        self.sink = sink
        self.keep_samples = bool(keep_samples) or sink is None
        self.flush_interval = _number("flush_interval", flush_interval, positive=True)
        if stop is not None and not hasattr(stop, "requested"):
            raise ConfigurationError("stop", stop, "must have a `requested` attribute (e.g. cosim.StopRequest())")
        self.stop = stop
        self._ran = False
        self._exchange_time = [self.t0]

        router: dict = {}
        self.units = [Unit(c.name, c.fmu_path, log_lines, router, validate) for c in system.components]
        self.by_name = {u.name: u for u in self.units}
        for c in system.components:
            for p, value in c.parameters.items():
                _check_parameter(self.by_name[c.name], p, value, f"{c.name}.parameters")
        conns = []
        transforms = {}
        for c in system.connections:
            su, du = self.by_name[c.src_comp], self.by_name[c.dst_comp]
            sv = su.variable(c.src_var, "Connection")
            dv = du.variable(c.dst_var, "Connection")
            if sv.causality != "output":
                raise ConfigurationError("Connection", c.source, f"source must be an output (causality {sv.causality})")
            if dv.causality != "input":
                raise ConfigurationError("Connection", c.destination, f"destination must be an input (causality {dv.causality})")
            if su.kind(c.src_var) != du.kind(c.dst_var):
                raise ConfigurationError("Connection", f"{c.source} -> {c.destination}",
                                         f"types differ ({sv.type} -> {dv.type})")
            if not c.is_identity and su.kind(c.src_var) != "Real":
                raise ConfigurationError("Connection", f"{c.source} -> {c.destination}",
                                         f"a linear transformation (factor {c.factor!r}, offset {c.offset!r}) needs "
                                         f"Real variables (these are {sv.type})")
            conns.append((c.src_comp, c.src_var, c.dst_comp, c.dst_var))
            transforms[(c.dst_comp, c.dst_var)] = (c.factor, c.offset)
        self.connections = conns
        self.transforms = transforms

        self.time_event_vars = self._event_names("time_event_outputs", time_event_outputs, directions=False)
        self.state_event_vars = self._event_names("state_event_outputs", state_event_outputs, directions=True)

        if record is None:
            record = [f"{u.name}.{o}" for u in self.units for o in u.outputs if u.kind(o) in ("Real", "Integer", "Boolean")]
        self.record_names = []
        for name in record:
            comp, _, var = str(name).partition(".")
            if comp not in self.by_name or not var:
                raise ConfigurationError("record", name, f"must be 'component.variable' with a component in {list(self.by_name)}")
            self.by_name[comp].variable(var, "record")
            self.record_names.append(f"{comp}.{var}")

        observed = {u.name: [] for u in self.units}
        for sc, sv, _, _ in conns:
            observed[sc].append(sv)
        for comp, var, *_ in self.time_event_vars + self.state_event_vars:
            observed[comp].append(var)
        for name in self.record_names:
            comp, var = name.split(".", 1)
            if self.by_name[comp].variables[var].causality == "output":
                observed[comp].append(var)
        self.observed = {k: list(dict.fromkeys(v)) for k, v in observed.items()}
        self.waves = exchange_waves({u.name: u.feedthrough for u in self.units}, conns, self.observed)

        can_vary = all(u.variable_step for u in self.units)
        can_save = all(u.can_save_state for u in self.units)
        self.notes: list[str] = []
        self.time_events_on = self.events_on and bool(self.time_event_vars) and can_vary
        self.locate_on = self.events_on and bool(self.state_event_vars) and can_vary and can_save
        self.discard_retry = can_save
        if self.events_on and self.time_event_vars and not can_vary:
            self.notes.append("time events ignored: an FMU cannot handle variable communication steps ("
                              + ", ".join(u.name for u in self.units if not u.variable_step) + ")")
        if self.events_on and self.state_event_vars and not self.locate_on:
            self.notes.append("state events only seen at step ends: an FMU cannot vary its step or save its state ("
                              + ", ".join(u.name for u in self.units if not (u.variable_step and u.can_save_state))
                              + "; build pythonfmu FMUs with --handle-state)")
        for note in self.notes:
            _log.warning("%s", note)

    def _event_names(self, field, spec, directions):
        out = []
        if spec is None:
            return out
        if not isinstance(spec, Mapping):
            raise ConfigurationError(field, spec, "must map component name -> output name(s)")
        for comp, names in spec.items():
            if comp not in self.by_name:
                raise ConfigurationError(field, comp, f"unknown component; known: {', '.join(self.by_name)}")
            if isinstance(names, str):
                items = {names: 0}
            elif isinstance(names, Mapping):
                if not directions:
                    raise ConfigurationError(field, names, "give output names (a name or a list)")
                items = dict(names)
            else:
                items = {n: 0 for n in names}
            for var, d in items.items():
                v = self.by_name[comp].variable(var, field)
                if v.causality != "output" or v.type != "Real":
                    raise ConfigurationError(field, f"{comp}.{var}", f"must be a Real output (is {v.type} {v.causality})")
                if d not in (-1, 0, 1):
                    raise ConfigurationError(f"{field}[{comp!r}][{var!r}]", d, "direction must be -1, 0 or +1")
                out.append((comp, var, d) if directions else (comp, var))
        return out

    # ------------------------------------------------------------------------------------------
    def _compile(self):
        """Prebuilt ctypes calls: exchange plan, left-value capture, record columns, event slots.

        One fmi2Get<kind> per FMU and kind reads, in the first wave that reads that FMU's values of
        that kind, also every output of that kind read in a later wave (the feedthrough outputs, into
        the tail of the same buffer). A later wave reads them again (into that tail) only when an
        input of the FMU was set since: an FMU left untouched between two reads returns the same
        values (nothing but gets happens to it in between), so a step on which no input of the FMU
        changed (``skip_unchanged_inputs``) saves the second call."""
        slot = {}            # (comp, var) -> (buffer, index) of the latest value read
        plan = []            # (is_set, fn, component, vr, n, buffer, copies, unit, reset flag, test flag)
        gets_only = []
        groups_in_order = []  # (is_get, comp, kind, names) per wave and group, in exchange order
        for wave in self.waves:
            groups: dict = {}
            for kind_op, comp, var in wave:
                u = self.by_name[comp]
                groups.setdefault((comp, u.kind(var)), []).append(var)
            for (comp, kind), names in groups.items():
                groups_in_order.append((wave[0][0] == "get", comp, kind, names))
        later: dict = {}     # (comp, kind) -> names read in later waves (appended to the first read)
        first: dict = {}
        for g, (is_get, comp, kind, names) in enumerate(groups_in_order):
            if is_get:
                if (comp, kind) in first:
                    later[(comp, kind)] += names
                else:
                    first[(comp, kind)] = g
                    later[(comp, kind)] = []
        flags = {key: f"D{k}" for k, key in enumerate(first) if later[key]}  # "an input was set since the read"
        offset: dict = {}    # (comp, kind) -> (buffer, next free index in its tail)
        for g, (is_get, comp, kind, names) in enumerate(groups_in_order):
            u = self.by_name[comp]
            vrs = [u.variables[n].valueReference for n in names]
            if is_get and first[(comp, kind)] == g:
                tail = later[(comp, kind)]
                fn, c, vr, n, buf = u.getter(kind, vrs + [u.variables[n_].valueReference for n_ in tail])
                for i, name in enumerate(names + tail):
                    slot[(comp, name)] = (buf, i)
                offset[(comp, kind)] = (buf, len(names))
                op = (False, fn, c, vr, n, buf, (), u, flags.get((comp, kind)), None)
                plan.append(op)
                gets_only.append(op)
            elif is_get:
                buf0, start = offset[(comp, kind)]
                fn, c, vr, n, _own = u.getter(kind, vrs)
                view = (buf0._type_ * n).from_buffer(buf0, start * ctypes.sizeof(buf0._type_))
                offset[(comp, kind)] = (buf0, start + n)
                plan.append((False, fn, c, vr, n, view, (), u, None, flags[(comp, kind)]))
            else:
                fn, c, vr, n, buf = u.setter(kind, vrs)
                copies = []
                for i, name in enumerate(names):
                    sc, sv = next((a, b) for a, b, dc, dv in self.connections if dc == comp and dv == name)
                    sbuf, si = slot[(sc, sv)]
                    copies.append((i, sbuf, si) + self.transforms[(comp, name)])
                marks = tuple(f for (fc, _k), f in flags.items() if fc == comp)
                plan.append((True, fn, c, vr, n, buf, tuple(copies), u, marks, None))
        self.plan = plan
        self.gets_only = gets_only
        extra: dict = {}
        for name in self.record_names:
            comp, var = name.split(".", 1)
            if (comp, var) not in slot:
                u = self.by_name[comp]
                extra.setdefault((comp, u.kind(var)), []).append(var)
        self.extra_gets = []
        for (comp, kind), names in extra.items():
            u = self.by_name[comp]
            fn, c, vr, n, buf = u.getter(kind, [u.variables[n_].valueReference for n_ in names])
            for i, name in enumerate(names):
                slot[(comp, name)] = (buf, i)
            self.extra_gets.append((False, fn, c, vr, n, buf, (), u, None, None))
        self.record_slots = [slot[tuple(n.split(".", 1))] for n in self.record_names]
        self.te_slots = [slot[(c, v)] + (c, v) for c, v in self.time_event_vars]
        self.se_slots = [slot[(c, v)] + (c, v, d) for c, v, d in self.state_event_vars]

    def _codegen(self):
        """Straight-line Python for the per-step work (no loops, no tuple unpacking): the exchange
        plan, the left-value capture, the record row, the switching-function read and the step of
        every FMU, each a generated function over prebuilt ctypes objects."""
        env = {"FmuCallFailed": FmuCallFailed}

        def fail_fn(u):
            def fail(name, st):
                u.status = max(u.status, st)
                raise FmuCallFailed(u, name, st)
            return fail

        skip = self.skip_unchanged_inputs
        clock = self._exchange_time  # [t] of the values being exchanged (set by step_all/advance)
        env["T"] = clock

        def nonfinite_fn(dst_unit, vr):
            names = {v.valueReference: v.name for v in dst_unit.md.modelVariables}

            def nonfinite(i, value):
                dst_var = names[vr[i]]
                sc, sv = next((a, b) for a, b, dc, dv in self.connections if dc == dst_unit.name and dv == dst_var)
                raise _NonFinite(sc, sv, dst_unit.name, dst_var, value, clock[0])
            return nonfinite

        vr_names = {u.name: {v.valueReference: v.name for v in u.md.modelVariables} for u in self.units}
        time_event_vars = set(self.time_event_vars)
        env["NEGINF"] = -math.inf

        def bad_output_fn(unit, vr, n, buf, announcing):
            names = vr_names[unit.name]

            def bad_output():
                i = next(i for i in range(n) if not (math.isfinite(buf[i]) or (i in announcing and buf[i] == math.inf)))
                raise _BadOutput(unit.name, names[vr[i]], buf[i], clock[0])
            return bad_output

        def exchange_src(fname, ops):
            lines = [f"def {fname}():", "    global FORCE"]
            for k, (is_set, fn, c, vr, n, buf, copies, u, reset, test) in enumerate(ops):
                key = f"{fname}_{k}"
                env.update({f"f_{key}": fn, f"c_{key}": c, f"v_{key}": vr, f"b_{key}": buf, f"x_{key}": fail_fn(u)})
                ind = "    "
                if test is not None:  # a later read: only if an input of this FMU was set since the first
                    if fname == "xgets":
                        continue  # the first read of xgets got these too, with no set in between
                    lines.append(f"    if {test}:")
                    ind = "        "
                if is_set:
                    values = []
                    for i, sbuf, si, factor, offset in copies:
                        env[f"s_{key}_{i}"] = sbuf
                        v = f"s_{key}_{i}[{si}]"
                        if factor != 1.0:
                            v = f"{factor!r} * {v}"
                        if offset != 0.0:
                            v = f"({v} + {offset!r})"
                        values.append((i, v))
                    if skip:  # the set buffer still holds the values set last time
                        cond = " or ".join(f"b_{key}[{i}] != {v}" for i, v in values)
                        lines.append(f"    if FORCE or {cond}:")
                        ind = "        "
                    for i, v in values:
                        lines.append(f"{ind}b_{key}[{i}] = {v}")
                    if fn.__name__ == "fmi2SetReal":  # x - x is 0.0 for every finite x, NaN for NaN and inf
                        env[f"n_{key}"] = nonfinite_fn(u, vr)
                        for i, _v in values:
                            lines.append(f"{ind}if b_{key}[{i}] - b_{key}[{i}] != 0.0: n_{key}({i}, b_{key}[{i}])")
                lines.append(f"{ind}st = f_{key}(c_{key}, v_{key}, {n}, b_{key})")
                lines.append(f"{ind}if st > 1: x_{key}({fn.__name__!r}, st)")
                if not is_set and fn.__name__ == "fmi2GetReal":  # x * 0.0 is 0.0 for finite x, NaN otherwise
                    announcing = [i for i in range(n) if (u.name, vr_names[u.name][vr[i]]) in time_event_vars]
                    env[f"o_{key}"] = bad_output_fn(u, vr, n, buf, announcing)
                    probe = " + ".join(f"b_{key}[{i}] * 0.0" for i in range(n) if i not in announcing)
                    tests = [f"{probe} != 0.0"] if probe else []
                    tests += [f"not b_{key}[{i}] > NEGINF" for i in announcing]  # +inf: no event announced
                    lines.append(f"{ind}if {' or '.join(tests)}: o_{key}()")
                if is_set:
                    lines.extend(f"{ind}{f} = True" for f in reset)
                elif reset is not None and fname != "xgets":
                    lines.append(f"{ind}{reset} = False")
            if fname == "xplan":
                lines.append("    FORCE = False")
            lines.append("    return None")
            return "\n".join(lines)

        env["FORCE"] = True

        src = [exchange_src("xplan", self.plan), exchange_src("xgets", self.gets_only),
               exchange_src("xextra", self.extra_gets)]
        cols = []
        for j, (b, i) in enumerate(self.record_slots):
            env[f"r_{j}"] = b
            cols.append(f"r_{j}[{i}]")
        src.append("def row(t):\n" + ("    xextra()\n" if self.extra_gets else "") +
                   f"    return [t, {', '.join(cols)}]")
        svals = []
        for j, (b, i, *_rest) in enumerate(self.se_slots):
            env[f"z_{j}"] = b
            svals.append(f"z_{j}[{i}]")
        src.append(f"def read_s():\n    return [{', '.join(svals)}]")
        lines = ["def step_all(t, h):", "    T[0] = t + h"]
        for k, u in enumerate(self.units):
            env.update({f"d_{k}": u.do_step_fn, f"dc_{k}": u.component, f"dx_{k}": fail_fn(u)})
            lines.append(f"    st = d_{k}(dc_{k}, t, h, {self._no_set_prior})")
            lines.append(f"    if st > 1: dx_{k}('fmi2DoStep', st)")
        src.append("\n".join(lines))
        # advance(t, h): step_all then xplan, inlined into one function (one Python call per step)
        xplan_body = src[0].split("\n")[2:]  # without the def line and the global statement
        src.append("def advance(t, h):\n    global FORCE\n" + "\n".join(lines[1:]) + "\n" + "\n".join(xplan_body))
        text = "\n\n".join(src) + "\n"
        code = _COMPILED.get(text)
        if code is None:  # the same system compiles to the same text: compiled once per process
            code = _COMPILED[text] = compile(text, "<cosim-generated>", "exec")
            if len(_COMPILED) > 64:
                _COMPILED.pop(next(iter(_COMPILED)))
        exec(code, env)
        self._env = env  # env["FORCE"] = True makes the next exchange set every input (after a rollback)
        self._xplan, self._xgets, self._row_fn = env["xplan"], env["xgets"], env["row"]
        self._read_s, self._step_all, self._advance = env["read_s"], env["step_all"], env["advance"]

    def _row(self, t):
        return self._row_fn(t)

    def _left_row(self, t):
        self._xgets()
        return self._row_fn(t)

    def _s_values(self):
        return self._read_s()

    # -- state snapshots ------------------------------------------------------------------------
    def _snapshot(self, t):
        old = self._snap
        self._snap = [u.save_state(old[k] if old else None) for k, u in enumerate(self.units)]
        self._snap_t = t
        self._replay = []
        self.result.state_saves += 1

    def _rollback_to_snapshot(self):
        self._env["FORCE"] = True  # the restored FMUs hold the inputs of the snapshot, not the last ones set
        for k, u in enumerate(self.units):
            u.restore_state(self._snap[k])
        self.result.rollbacks += 1

    def _ensure_snapshot_at(self, t):
        """Make the FMUs be at ``t`` with a snapshot taken at ``t`` (restore + replay if needed)."""
        if self._snap is None:
            raise MasterError(f"cannot roll back to t = {t!r}: no FMU state saved", status="event", time=t)
        if self._snap_t == t:
            self._rollback_to_snapshot()
            return
        self._rollback_to_snapshot()
        for tt, hh in self._replay:
            self._step_all(tt, hh)
            self._xplan()
            self.result.replayed_steps += 1
        self._snapshot(t)

    # -- stepping ---------------------------------------------------------------------------------
    def _locate(self, t_a, t_b, sa, sb, first_guess=None):
        """Bracket the first sign change in (t_a, t_b] (Illinois regula falsi, bisection safeguard).

        The FMUs are at t_b after the exchange on entry; on return they are at the right end b of a
        bracket narrower than the tolerance, exchanged, and the left row at b is returned too.
        ``first_guess``: the first trial time (used when the step ended at a time event: a
        switching function that changes sign exactly there is settled by one trial at
        ``t_b - tol`` instead of a bisection towards a root that is the step end itself)."""
        self._ensure_snapshot_at(t_a)
        dirs = [d for *_, d in self.se_slots]
        a, b, fa, fb = t_a, t_b, list(sa), list(sb)
        wa = wb = 1.0
        last_side = 0
        widths = [b - a]
        for _ in range(200):
            if b - a <= self.tol:
                break
            c = None
            for i, d in enumerate(dirs):
                if _crossed(fa[i], fb[i], d):
                    ya, yb = fa[i] * wa, fb[i] * wb
                    ci = a + (b - a) * (ya / (ya - yb)) if ya != yb else 0.5 * (a + b)
                    c = ci if c is None else min(c, ci)
            if len(widths) >= 3 and widths[-1] > 0.5 * widths[-2]:
                c = 0.5 * (a + b)  # the last step did not halve the bracket (a jump in s?): bisect
            if c is None or not (c == c):
                c = 0.5 * (a + b)
            if first_guess is not None and len(widths) == 1:
                c = first_guess
            q = 0.25 * self.tol
            c = min(max(c, a + q), b - q)
            self._rollback_to_snapshot()
            h = exact_step(t_a, c)
            self._step_all(t_a, h)
            c = t_a + h
            self._xplan()
            fc = self._s_values()
            if any(_crossed(fa[i], fc[i], d) for i, d in enumerate(dirs)):
                b, fb = c, fc
                wb = 1.0
                wa = wa * 0.5 if last_side == -1 else 1.0
                last_side = -1
            else:
                a, fa = c, fc
                wa = 1.0
                wb = wb * 0.5 if last_side == 1 else 1.0
                last_side = 1
            widths.append(b - a)
        # final: step from t_a to b once more, capture the left values, exchange
        self._rollback_to_snapshot()
        h = exact_step(t_a, b)
        self._step_all(t_a, h)
        b = t_a + h
        left = self._left_row(b)
        self._xplan()
        fb = self._s_values()
        crossed = [i for i, d in enumerate(dirs) if _crossed(sa[i], fb[i], d)]
        return b, h, left, fb, crossed

    # ------------------------------------------------------------------------------------------
    def run(self) -> Result:
        if self._ran:
            raise ConfigurationError("Master.run", "second call", "a Master runs once; build a new one")
        self._ran = True
        wall0 = _time.perf_counter()
        self.result = Result(samples=make_samples(self.record_names, []))
        self.rows: list = []        # rows not yet given to the sink (all rows without a sink)
        self._kept: list = []       # rows kept in memory when they also went to the sink
        self._n_rows = 0
        self._last_time = None
        self._sink_failed = False
        self._snap = None
        self._snap_t = None
        self._replay = []
        saving = self.locate_on or (self.events_on and self.discard_retry)
        self._no_set_prior = 0 if saving else 1
        t = self._t = self.t0
        self._exchange_time[0] = t
        try:
            try:
                for u, c in zip(self.units, self.system.components):
                    u.instantiate(self.t0, self.t_stop, dict(c.parameters))
                self._compile()
                self._codegen()
                for u in self.units:
                    u.enter_initialization()
                self._xplan()
                for u in self.units:
                    u.exit_initialization()
                self._xplan()
                self.rows.append(self._row(t))
                self._loop(wall0)
            except FmuCallFailed as e:
                u = e.unit
                u.status = max(u.status, e.status)
                raise MasterError(f"{e.function} of `{u.name}` returned fmi2{STATUS[e.status]} at t = {self._t!r} s",
                                  status=STATUS[e.status].lower(), component=u.name, function=e.function,
                                  time=self._t, log=list(u.log)) from None
            except _BadOutput as e:
                u = self.by_name[e.comp]
                raise MasterError(f"output `{e.comp}.{e.var}` = {e.value!r} at t = {e.time!r} s: an error of `{e.comp}` "
                                  "(FMU outputs must be finite); the run stopped, rows before are kept",
                                  status="non-finite",
                                  component=e.comp, function="fmi2GetReal", time=e.time,
                                  log=list(u.log) or ["(the FMU logged nothing)"]) from None
            except _NonFinite as e:
                src = self.by_name[e.src_comp]
                raise MasterError(f"output `{e.src_comp}.{e.src_var}` = {e.value!r} at t = {e.time!r} s cannot drive "
                                  f"`{e.dst_comp}.{e.dst_var}`: connections carry finite values only (the run "
                                  f"stopped; rows before t = {e.time!r} s are kept)", status="non-finite",
                                  component=e.src_comp, function="fmi2GetReal", time=e.time,
                                  log=list(src.log)) from None
        except MasterError as err:
            self._finish(wall0, status=err.status, message=str(err))
            err.result = self.result
            raise
        except ConfigurationError as err:  # a refusal found while setting up (a parameter value)
            self._finish(wall0, status="refused", message=str(err))
            raise
        except _Stopped as e:  # stop.requested: a signal handler asked for it
            err = MasterError(f"interrupted ({e.reason}) at t = {self._t!r} s of {self.t_stop!r} s", status="interrupted",
                              time=self._t)
            self._finish(wall0, status=err.status, message=str(err))
            err.result = self.result
            raise err from None
        except KeyboardInterrupt:  # Ctrl-C: stop like any other early end, with the rows computed so far
            err = MasterError(f"interrupted (KeyboardInterrupt) at t = {self._t!r} s of {self.t_stop!r} s",
                              status="interrupted", time=self._t)
            self._finish(wall0, status=err.status, message=str(err))
            err.result = self.result
            raise err from None
        except OutputError as exc:  # the sink cannot write (disk full): say which file and why
            err = MasterError(f"{exc} at t = {self._t!r} s", status="output-error", time=self._t)
            self._finish(wall0, status=err.status, message=str(err))
            err.result = self.result
            raise err from exc
        except Exception as exc:  # e.g. the progress callback raised: the rows are kept all the same
            err = MasterError(f"stopped by {type(exc).__name__}: {exc} at t = {self._t!r} s", status="exception",
                              time=self._t)
            self._finish(wall0, status=err.status, message=str(err))
            err.result = self.result
            raise err from exc
        except BaseException:
            self._finish(wall0, status="exception", message="interrupted by an exception")
            raise
        self._finish(wall0)
        late = getattr(self, "_late_failure", None)
        if late is not None:  # the last rows could not be written: not a success
            late.result = self.result
            raise late
        return self.result

    _t = 0.0

    def _finish(self, wall0, status="success", message=""):
        for u in self.units:
            if self._snap is not None and u.instantiated:
                try:
                    u.free_state(self._snap[self.units.index(u)])
                except Exception:
                    pass
        self._snap = None
        for u in self.units:
            u.close()
        res = self.result
        try:
            self._flush()
        except Exception as e:  # the sink failed: the run's status says so (it was a success otherwise)
            if status == "success":
                status = "output-error" if isinstance(e, OutputError) else "exception"
                message = str(e) if isinstance(e, OutputError) else f"stopped by {type(e).__name__}: {e}"
                self._late_failure = MasterError(message, status=status, time=self._t)
        res.samples = make_samples(self.record_names, self._kept if self.sink is not None else self.rows)
        res.n_rows, res.last_time = self._n_rows, self._last_time
        res.status = status
        res.message = message or "; ".join(self.notes)
        res.wall_time_s = _time.perf_counter() - wall0

    def _flush(self):
        """The rows made since the last call to the sink (kept too if ``keep_samples``)."""
        rows = self.rows
        if not rows:
            return
        self._n_rows += len(rows)
        self._last_time = rows[-1][0]
        if self.sink is None:
            return
        if self.keep_samples:
            self._kept.extend(rows)
        if self._sink_failed:
            rows.clear()
            return
        try:
            self.sink.write(list(rows))
        except BaseException:
            self._sink_failed = True
            raise
        finally:
            rows.clear()

    def _loop(self, wall0):
        res = self.result
        rows = self.rows
        t0, h_grid, N, t_stop, tol = self.t0, self.h, self.n_steps, self.t_stop, self.tol
        xplan, row_fn, read_s, step_all = self._xplan, self._row_fn, self._read_s, self._step_all
        advance = self._advance
        se = self.se_slots
        te = self.te_slots
        dirs = [d for *_, d in se]
        ns = range(len(se))
        time_events = self.time_events_on
        locate = self.locate_on
        watch_s = bool(se)
        always = self.state_saving == "always"
        predict = locate and self.state_saving == "predict"
        snap_needed = locate or (self.events_on and self.discard_retry)
        record_every = self.record_every
        deadline = None if self.max_wall_time is None else wall0 + self.max_wall_time
        progress = self.progress
        next_progress = t0
        dprog = (t_stop - t0) / 100.0
        sink = self.sink
        flush = self._flush
        clock = _time.perf_counter
        flush_dt = self.flush_interval
        next_flush = clock() + flush_dt
        stop = self.stop
        K = self.checkpoint_interval
        replay = None
        best = math.inf

        t = t0
        n = 0
        s_cur = read_s()
        s_prev = None
        h_prev = h_grid
        crossed = ()
        if snap_needed:
            self._snapshot(t)
            replay = self._replay
        steps = res.steps
        try:
            while n < N:
                if stop is not None and stop.requested:
                    raise _Stopped(getattr(stop, "reason", None) or "stop requested")
                # every step (a step can be slow), after the first one (a slow set-up still gives one row past t0)
                if deadline is not None and t > t0 and _time.perf_counter() > deadline:
                    raise MasterError(f"wall-clock budget max_wall_time = {self.max_wall_time} s used up at t = {t!r} s "
                                      f"of {t_stop!r} s", status="timeout", time=t)
                t_grid = t0 + (n + 1) * h_grid if n + 1 < N else t_stop
                t_end = t_grid
                ev = None
                if time_events:
                    best = math.inf
                    for b, i, c, v in te:
                        x = b[i]
                        if t + tol < x < best:
                            best, ev = x, (c, v)
                    if ev is not None:
                        if best < t_grid - tol:
                            t_end = best
                        elif best > t_grid + tol:
                            ev = None
                # state saving before the step (see the module docstring)
                if snap_needed:
                    if always or len(replay) >= K:
                        self._snapshot(t)
                        replay = self._replay
                    elif predict:
                        if s_prev is None:
                            hit = True
                        else:
                            hit = False
                            r2 = 2.0 * (t_end - t) / h_prev
                            for k in ns:
                                a = s_cur[k]
                                p = a + r2 * (a - s_prev[k])
                                if a == 0.0 or (a > 0.0) != (p > 0.0):
                                    hit = True
                                    break
                        if hit:
                            self._snapshot(t)
                            replay = self._replay
                h = t_end - t
                if t + h != t_end:
                    h = exact_step(t, t_end)
                try:
                    if ev is None:
                        advance(t, h)  # step every FMU, then exchange
                        left = None
                    else:
                        step_all(t, h)
                        left = self._left_row(t + h)
                        xplan()
                    reached = t + h
                except FmuCallFailed as e:
                    if e.status != 2 or e.function != "fmi2DoStep" or not snap_needed:
                        raise
                    self._ensure_snapshot_at(t)
                    reached, h = self._advance_after_discard(t, h, e)
                    if reached != t_end:
                        ev = None
                    replay = self._replay
                    left = self._left_row(reached) if ev is not None else None
                    xplan()
                steps += 1
                event_rows = False
                if watch_s:
                    s_new = read_s()
                    crossed = ()
                    for k in ns:
                        a, b_ = s_cur[k], s_new[k]
                        if (a > 0.0 and b_ <= 0.0) or (a < 0.0 and b_ >= 0.0):  # then check the direction
                            crossed = [k for k in ns if _crossed(s_cur[k], s_new[k], dirs[k])]
                            break
                    if crossed:
                        kind = "state" if locate else "step-end"
                        if locate:
                            t_ev = reached if ev is not None else None
                            guess = None if t_ev is None else max(t + 0.5 * (reached - t), reached - 0.5 * tol)
                            reached, h, left, s_new, crossed = self._locate(t, reached, s_cur, s_new, guess)
                            replay = self._replay
                            if reached != t_ev:
                                ev = None  # the state event came first; the time event is still ahead
                            event_rows = True
                            for k in crossed:  # exactly 0 at the right end: it has the new sign there
                                if s_new[k] == 0.0:
                                    s_new[k] = -math.copysign(5e-324, s_cur[k])
                        for k in crossed:
                            _b, _i, c, v, _d = se[k]
                            res.events.append(Event(reached, kind, c, v, s_cur[k], s_new[k]))
                        s_prev = None
                    else:
                        s_prev = s_cur
                    s_cur = s_new
                if ev is not None:
                    c, v = ev
                    b, i = next((b, i) for b, i, cc, vv in te if cc == c and vv == v)
                    res.events.append(Event(reached, "time", c, v, best, b[i]))
                    event_rows = True
                    s_prev = None
                if replay is not None:
                    replay.append((t, h))
                h_prev = h
                t = reached
                if t == t_grid:
                    n += 1
                if event_rows:
                    rows.append(left)
                    rows.append(row_fn(t))
                elif t == t_grid and (n % record_every == 0 or n == N):
                    rows.append(row_fn(t))
                at_progress = t >= next_progress or n == N
                if sink is not None:  # by wall clock, and at every progress point
                    now = clock()
                    if at_progress or now >= next_flush:
                        res.steps = steps
                        flush()
                        next_flush = now + flush_dt
                if at_progress:
                    if progress is not None:
                        res.steps = steps  # live for a reporter that reads the result (simulate_isolated)
                        progress(t, t_stop)
                    next_progress = t + dprog
        finally:
            self._t = t
            res.steps = steps

    def _advance_after_discard(self, t, h, err):
        u = err.unit
        term = u.terminated_flag()
        if self.respect_terminated and term:
            u.status = max(u.status, 2)
            raise MasterError(f"fmi2DoStep of `{u.name}` returned fmi2Discard with fmi2Terminated = true at "
                              f"t = {t!r} s", status="terminated", component=u.name, function="fmi2DoStep",
                              time=t, log=list(u.log))
        h_new = h / 2.0
        first = True
        while True:
            if h_new < self.min_step:
                raise MasterError(f"fmi2DoStep of `{u.name}` kept returning fmi2Discard at t = {t!r} s down to "
                                  f"step {2 * h_new!r} s (min_step = {self.min_step!r} s)", status="discard",
                                  component=u.name, function="fmi2DoStep", time=t, log=list(u.log))
            self.result.events.append(Event(t, "discard", u.name, "", h_new * 2, h_new))
            # one warning per refused step, the further halvings at debug level (20 lines for one refusal before)
            u.logger.log(logging.WARNING if first else logging.DEBUG,
                         "fmi2Discard for a step of %r s at t = %r s; retrying with %r s", 2 * h_new, t, h_new)
            first = False
            hh = exact_step(t, t + h_new)
            try:
                self._step_all(t, hh)
                return t + hh, hh
            except FmuCallFailed as e:
                if e.status != 2:
                    raise
                u = e.unit
                self._rollback_to_snapshot()
                h_new = hh / 2.0


class StopRequest:
    """``simulate(stop=StopRequest())``: set ``requested = True`` (and a ``reason``, e.g. 'SIGTERM')
    from anywhere, a signal handler included, to end the run at the next step boundary."""

    def __init__(self):
        self.requested = False
        self.reason: str | None = None

    def request(self, reason: str) -> None:
        self.reason = self.reason or reason
        self.requested = True


class _Stopped(Exception):
    def __init__(self, reason):
        self.reason = reason
        super().__init__(reason)


class _BadOutput(Exception):
    """Internal: an FMU returned a NaN or infinite Real output (an error of that FMU)."""

    def __init__(self, comp, var, value, time):
        self.comp, self.var, self.value, self.time = comp, var, float(value), float(time)
        super().__init__(f"{comp}.{var} = {value!r}")


class _NonFinite(Exception):
    """Internal: a NaN or infinite output about to be set on a connected input."""

    def __init__(self, src_comp, src_var, dst_comp, dst_var, value, time):
        self.src_comp, self.src_var, self.dst_comp, self.dst_var = src_comp, src_var, dst_comp, dst_var
        self.value, self.time = value, time
        super().__init__(f"{src_comp}.{src_var} = {value!r}")


def _crossed(sa: float, sb: float, direction: int) -> bool:
    """A sign change from ``sa`` to ``sb`` in the given direction (a start at exactly 0 is none)."""
    if sa > 0.0:
        return sb <= 0.0 and direction <= 0
    if sa < 0.0:
        return sb >= 0.0 and direction >= 0
    return False
