"""The co-simulation master: FMI 2.0 and FMI 3.0 co-simulation FMUs on fmpy, event-exact.

The run's loop lives here; its parts are their own modules: the options (:mod:`cosim.options`),
the plan compiler and generated step code (:mod:`cosim.plan`), event location
(:mod:`cosim.events`), the state-saving policies (:mod:`cosim.saving`). docs/master.md maps them.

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

FMI 3.0
    An FMU offering event mode (``hasEventMode``) runs with it: at every event instant every such
    FMU iterates fmi3UpdateDiscreteStates with the exchange to a fixed point (between the two
    rows), and its ``nextEventTime`` is a time event. An FMU offering early return
    (``mightReturnEarlyFromDoStep``) steps first; where it returns early the other FMUs are
    stepped to that instant (kind 'internal' events). ``terminateSimulation`` ends the run
    (status 'terminated'). What is used and refused: docs/master.md.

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
    'predict' (default), 'always' or 'checkpoint': when a snapshot is taken before a step, one
    class each in :mod:`cosim.saving`. Every policy gives the same result; a crossing met without a
    snapshot at the step start is found by restoring the last checkpoint and replaying the logged
    steps (deterministic, so bit-identical). Measured with two pythonfmu FMUs at 1 ms steps
    (bench/bench_master.py): 'predict' about 99k steps/s, 'always' about 67k (a get+free of a
    pythonfmu state is about 2.5 us per FMU, a JSON dump of its variables, plus the extra call
    overhead), fixed step about 110k.

Speed
    The per-step work (exchange, step, record row, switching-function read) is compiled
    (:mod:`cosim.plan`) and generated as
    straight-line Python over prebuilt ctypes arrays and fmpy's loaded C functions (no per-step
    allocation in fmpy's wrappers). Inputs whose value did not change are not set again
    (``skip_unchanged_inputs``; after every rollback all are set). One fmi2Get<kind> per FMU and
    kind reads every value needed after the step (connected, recorded, event outputs) into one
    buffer that the rows and the event checks read; a feedthrough output is read a second time,
    after the inputs it follows are set, only when an input of its FMU was set in this exchange
    (otherwise the FMU saw no call since the first read: same value). The acrobat pair at 1 ms:
    6 FMI calls per step, about 48 us per step (bench/bench_cosim.py).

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

import logging
import math
import time as _time
from typing import Mapping

from .errors import ConfigurationError, MasterError
from .events import crossed as _crossed
from .events import exact_step, locate
from .fmu import DO_STEP, STATUS, EarlyReturn, FmuCallFailed, TerminateRequested, Unit
from .graph import exchange_waves
from .options import GRID_RESOLUTION, Options, ProgressCallback  # noqa: F401  (GRID_RESOLUTION: public here too)
from .plan import BadOutput, NonFiniteInput, compile_plan, generate, step_order
from .result import Event, OutputError, Result, make_samples
from .saving import policy
from .system import System

__all__ = ["simulate", "Master", "StopRequest", "exact_step", "Options"]

_log = logging.getLogger("cosim")

#: rounds of fmi3UpdateDiscreteStates + exchange at one event instant before the master gives up
MAX_EVENT_ITERATIONS = 100


def simulate(system: System, **options) -> Result:
    """Run ``system`` from ``start_time`` to ``stop_time`` and return a :class:`Result`.

    The options (keywords, checked as one :class:`cosim.options.Options`; an unknown one is a
    TypeError naming it): ``stop_time`` and ``step_size`` (required), ``start_time`` (0.0),
    ``output_interval``, ``record``, ``events`` (True), ``time_event_outputs``,
    ``state_event_outputs``, ``event_tolerance``, ``min_step``, ``state_saving`` ('predict'),
    ``checkpoint_interval`` (100), ``respect_terminated`` (False), ``max_wall_time``,
    ``progress``, ``log_lines`` (50), ``skip_unchanged_inputs`` (True), ``validate`` (True),
    ``sink``, ``keep_samples`` (True), ``flush_interval`` (0.25 s), ``stop``.

    ``step_size``: the communication grid step h, also the longest step taken. ``output_interval``:
    a multiple of h (default h). ``record``: 'comp.var' names to record (default: every output).
    ``events=False``: fixed-step baseline, no time or state events (sign changes are only logged as
    'step-end'). ``time_event_outputs``: {component: output or [outputs]} holding absolute next
    event times. ``state_event_outputs``: {component: output, [outputs] or {output: direction}}
    with direction -1 (falling only), +1 (rising only) or 0 (either). ``event_tolerance``: width
    of the final bracket in seconds (default 1e-12 s, or 4 spacings of doubles at the largest time
    if that is wider; a smaller value is refused). ``min_step``: shortest retry after fmi2Discard (default
    h / 2**20). ``state_saving``: 'predict', 'always' or 'checkpoint' (:mod:`cosim.saving`), with a
    checkpoint every ``checkpoint_interval`` steps. ``respect_terminated``: stop on a Discard whose fmi2Terminated status is true (the
    FMI 2.0 reading; pythonfmu sets it on every Discard, so the default retries). ``max_wall_time``:
    seconds of wall clock after which the run stops with :class:`MasterError` (checked before
    every step). ``progress(t, stop_time)``: called about every 1 % of simulated time.
    ``log_lines``: the FMU log lines kept per FMU (for error messages).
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
    _check_system(system)
    return Master(system, Options.from_keywords("simulate", options)).run()


def _check_system(system) -> None:
    if not isinstance(system, System):
        raise ConfigurationError("system", type(system).__name__, "must be a cosim.System")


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


class Master:
    """A compiled co-simulation: see :func:`simulate` for the options. ``run()`` may be called once."""

    def __init__(self, system: System, options: Options | None = None, **keywords):
        _check_system(system)
        if options is None:
            options = Options.from_keywords("Master", keywords)
        elif keywords or not isinstance(options, Options):
            raise TypeError("Master(system, options) takes a cosim.options.Options and no further keywords")
        self.system = system
        self.options = o = options
        self.t0, self.t_stop, self.h = o.start_time, o.stop_time, o.step_size
        self.n_steps, self.record_every = o.n_steps, o.record_every
        self.events_on, self.tol, self.min_step = o.events, o.tolerance, o.shortest_step
        self.state_saving, self.checkpoint_interval = o.state_saving, o.checkpoint_interval
        self.respect_terminated, self.max_wall_time = o.respect_terminated, o.max_wall_time
        self.progress, self.skip_unchanged_inputs = o.progress, o.skip_unchanged_inputs
        self.sink, self.keep_samples, self.flush_interval, self.stop = o.sink, o.keep_samples, o.flush_interval, o.stop
        self._ran = False
        self._exchange_time = [self.t0]
        log_lines, validate = o.log_lines, o.validate
        time_event_outputs, state_event_outputs, record = o.time_event_outputs, o.state_event_outputs, o.record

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
            record = [f"{u.name}.{o}" for u in self.units for o in u.scalar_outputs]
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
        # FMI 3.0: event mode and early return where offered, for a run with events on a grid that can vary
        for u in self.units:
            u.event_mode = self.events_on and can_vary and u.has_event_mode
            u.early_return = self.events_on and can_vary and u.can_return_early
        self.event_mode_units = [u for u in self.units if u.event_mode]
        self.step_order = step_order(self.units)
        self.time_events_on = self.events_on and bool(self.time_event_vars or self.event_mode_units) and can_vary
        self.locate_on = self.events_on and bool(self.state_event_vars) and can_vary and can_save
        self.discard_retry = can_save
        if self.events_on and self.time_event_vars and not can_vary:
            self.notes.append("time events ignored: an FMU cannot handle variable communication steps ("
                              + ", ".join(u.name for u in self.units if not u.variable_step) + ")")
        if self.events_on and self.state_event_vars and not self.locate_on:
            self.notes.append("state events only seen at step ends: an FMU cannot vary its step or save its state ("
                              + ", ".join(u.name for u in self.units if not (u.variable_step and u.can_save_state))
                              + "; build pythonfmu FMUs with --handle-state)")
        offered = [u.name for u in self.units if u.has_event_mode or u.can_return_early]
        if self.events_on and offered and not can_vary:
            self.notes.append("FMI 3.0 event mode and early return not used: an FMU cannot handle variable "
                              "communication steps (" + ", ".join(u.name for u in self.units if not u.variable_step)
                              + ")")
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
                if v.causality != "output" or self.by_name[comp].kind(var) != "Real":
                    raise ConfigurationError(field, f"{comp}.{var}", f"must be a Real output (is {v.type} {v.causality})")
                if d not in (-1, 0, 1):
                    raise ConfigurationError(f"{field}[{comp!r}][{var!r}]", d, "direction must be -1, 0 or +1")
                out.append((comp, var, d) if directions else (comp, var))
        return out

    # ------------------------------------------------------------------------------------------
    def _compile(self):
        """The exchange plan and the read slots (:func:`cosim.plan.compile_plan`)."""
        p = self._plan = compile_plan(self.by_name, self.waves, self.connections, self.transforms, self.record_names,
                                      self.time_event_vars, self.state_event_vars)
        self.plan, self.gets_only, self.extra_gets = p.exchange, p.gets_only, p.extra_gets
        self.record_slots, self.te_slots, self.se_slots = p.record_slots, p.te_slots, p.se_slots
        # FMI 3.0 event mode: the nextEventTime of fmi3UpdateDiscreteStates announces a time event
        self.own_te_slots = [(u.next_event, 0, u.name, "nextEventTime") for u in self.event_mode_units]

    def _codegen(self):
        """The generated per-step functions (:func:`cosim.plan.generate`)."""
        env = generate(self._plan, self.units, self.connections, self.time_event_vars, self.skip_unchanged_inputs,
                       self._exchange_time, self._no_set_prior, self._pending)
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
        self._pending.clear()  # an FMU's request for event handling went with the step rolled back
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
        self._pending.clear()
        self._snapshot(t)

    # -- stepping ---------------------------------------------------------------------------------
    def _locate(self, t_a, t_b, sa, sb, first_guess=None):
        """Bracket the first sign change in (t_a, t_b] (:func:`cosim.events.locate`), from a
        snapshot at t_a (restored and replayed to if the last one is older)."""
        self._ensure_snapshot_at(t_a)
        return locate(_Stepper(self), t_a, t_b, sa, sb, [d for *_, d in self.se_slots], self.tol, first_guess)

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
        self._pending = []          # FMI 3.0 FMUs that asked for event handling in the last step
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
                if self.event_mode_units:  # FMI 3.0 with event mode: out of initialization into event mode
                    self._event_iteration(t, enter=False)
                self.rows.append(self._row(t))
                self._loop(wall0)
            except FmuCallFailed as e:
                u = e.unit
                u.status = max(u.status, e.status)
                raise MasterError(f"{e.function} of `{u.name}` returned {u.prefix}{STATUS[e.status]} at t = {self._t!r} s",
                                  status=STATUS[e.status].lower(), component=u.name, function=e.function,
                                  time=self._t, log=list(u.log)) from None
            except TerminateRequested as e:
                u = e.unit
                raise MasterError(f"`{u.name}` set terminateSimulation in {e.function} at t = {e.time!r} s: the run "
                                  "ends there (rows before are kept)", status="terminated", component=u.name,
                                  function=e.function, time=e.time, log=list(u.log)) from None
            except EarlyReturn as e:  # outside a step of the loop: while replaying, locating or retrying
                u = e.unit
                raise MasterError(f"`{u.name}` returned early from fmi3DoStep at t = {e.time!r} s in a step the master "
                                  "was replaying, bracketing a state event or retrying after a Discard: not supported "
                                  "(an early return is synchronised only in a step of the grid)", status="event",
                                  component=u.name, function="fmi3DoStep", time=e.time, log=list(u.log)) from None
            except BadOutput as e:
                u = self.by_name[e.comp]
                raise MasterError(f"output `{e.comp}.{e.var}` = {e.value!r} at t = {e.time!r} s: an error of `{e.comp}` "
                                  "(FMU outputs must be finite); the run stopped, rows before are kept",
                                  status="non-finite",
                                  component=e.comp, function="fmi2GetReal", time=e.time,
                                  log=list(u.log) or ["(the FMU logged nothing)"]) from None
            except NonFiniteInput as e:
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
        snap_needed = locate or (self.events_on and self.discard_retry)
        saving = policy(self.state_saving, self.checkpoint_interval, locate) if snap_needed else None
        snapshot_before = None if saving is None else saving.snapshot_before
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
        replay = None
        best = math.inf

        pending = self._pending
        event_mode = bool(self.event_mode_units)
        # FMI 3.0 FMUs with events of their own: the states are saved after each event instant (a replay
        # never re-runs a step cut at an FMU's event, nor crosses an event iteration)
        own_events = event_mode or any(u.early_return for u in self.units)
        # an FMU's own announced event (FMI 3.0 nextEventTime) is hit exactly, also within tol of a grid point
        own_te = self.own_te_slots
        te_all = te + own_te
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
                    exact = False
                    for b, i, c, v in own_te:  # an FMU's own announced event is hit exactly, however near
                        x = b[i]
                        if t < x < best:
                            best, ev, exact = x, (c, v), True
                    if ev is not None:
                        if best < t_grid - tol or (exact and best < t_grid):
                            t_end = best
                        elif best > t_grid + tol or (exact and best > t_grid):
                            ev = None
                # state saving before the step (the policy's answer, cosim.saving)
                if snapshot_before is not None and snapshot_before(len(replay), t, t_end, s_cur, s_prev, h_prev):
                    self._snapshot(t)
                    replay = self._replay
                h = t_end - t
                if t + h != t_end:
                    h = exact_step(t, t_end)
                early = None
                try:
                    if ev is None:
                        advance(t, h)  # step every FMU, then exchange
                        left = None
                    else:
                        step_all(t, h)
                        left = self._left_row(t + h)
                        xplan()
                    reached = t + h
                except EarlyReturn as e:  # an FMI 3.0 FMU stopped at its own event: every FMU goes to it
                    h_asked = h
                    reached, h, early = self._synchronise(t, h, e)
                    if reached != t_end:
                        ev = None  # the FMU's event came first; the time event is still ahead
                    replay = self._replay
                    left = self._left_row(reached)
                    xplan()
                except FmuCallFailed as e:
                    if e.status != 2 or e.function not in DO_STEP or not snap_needed:
                        raise
                    self._ensure_snapshot_at(t)
                    h_asked = h
                    reached, h, early = self._advance_after_discard(t, h, e)
                    if reached != t_end:
                        ev = None
                    replay = self._replay
                    left = self._left_row(reached) if ev is not None or early is not None else None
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
                            t_ev = reached if ev is not None or early is not None else None
                            guess = None if t_ev is None else max(t + 0.5 * (reached - t), reached - 0.5 * tol)
                            reached, h, left, s_new, crossed = self._locate(t, reached, s_cur, s_new, guess)
                            replay = self._replay
                            if reached != t_ev:
                                ev = None  # the state event came first; the time event is still ahead
                                early = None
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
                    b, i = next((b, i) for b, i, cc, vv in te_all if cc == c and vv == v)
                    res.events.append(Event(reached, "time", c, v, best, b[i]))
                    event_rows = True
                    s_prev = None
                if early is not None or pending:  # FMI 3.0: an FMU's own event (early return, event handling)
                    if early is not None:
                        res.events.append(Event(reached, "internal", early.name, "earlyReturn", t + h_asked, reached))
                    for u in dict.fromkeys(pending):
                        res.events.append(Event(reached, "internal", u.name, "eventHandlingNeeded"))
                    if left is None:  # stepped and exchanged already: the row after the exchange
                        left = row_fn(reached)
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
                    if own_events:
                        if event_mode:  # every FMU in event mode iterates to a fixed point at the event
                            self._event_iteration(t)
                            if watch_s:
                                s_cur = read_s()
                            pending.clear()
                        if snap_needed:
                            self._snapshot(t)
                            replay = self._replay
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

    def _synchronise(self, t, h, err):
        """An FMI 3.0 FMU returned early at ``err.time`` in the step from t over h: every FMU to that
        instant; ``(reached, step, unit)``. The FMU stepped first (:func:`cosim.plan.step_order`):
        the others are stepped from t to its time. Otherwise (another FMU had stepped the whole step,
        or a second one returns earlier still) every FMU is rolled back to t and stepped to the
        earliest time an FMU returned at."""
        first = True
        while True:
            u, t_r = err.unit, err.time
            if not t < t_r < t + h:
                raise MasterError(f"fmi3DoStep of `{u.name}` returned early with lastSuccessfulTime = {t_r!r} s, "
                                  f"outside the step ({t!r} s, {t + h!r} s)", status="error", component=u.name,
                                  function="fmi3DoStep", time=t, log=list(u.log))
            h_r = exact_step(t, t_r)
            self._exchange_time[0] = t + h_r
            if u.flags[0].value:  # it stopped at its event and asks for event handling there
                self._pending.append(u)
            if first and err.position == 0:
                first = False
                try:
                    for position, other in enumerate(self.step_order[1:], 1):
                        if other.do_step(t, h_r, self._no_set_prior, position):
                            self._pending.append(other)
                    return t + h_r, h_r, u
                except EarlyReturn as e:  # one of them stopped earlier still: all back to t
                    err, h = e, h_r
                    continue
            first = False
            if self._snap is None:
                raise MasterError(f"`{u.name}` returned early from fmi3DoStep at t = {t_r!r} s after other FMUs had "
                                  "stepped further, and no FMU state is saved to step them back (every FMU needs "
                                  "canGetAndSetFMUState)", status="event", component=u.name, function="fmi3DoStep",
                                  time=t, log=list(u.log))
            self._ensure_snapshot_at(t)
            try:
                self._step_all(t, h_r)
                return t + h_r, h_r, u
            except EarlyReturn as e:
                err, h = e, h_r

    def _event_iteration(self, t, enter=True):
        """FMI 3.0 event mode at the event instant t: every FMU using it enters event mode (``enter``;
        after initialization they are in it already), then fmi3UpdateDiscreteStates of each and the
        exchange alternate until no FMU needs another update and the exchange changed no input (a
        fixed point), then every one enters step mode. The nextEventTime each announces is a time
        event for the master."""
        units = self.event_mode_units
        if enter:
            for u in units:
                u.enter_event_mode()
        self._xplan()  # the inputs at the event instant
        inputs = [op[5] for op in self.plan if op[0]]
        for _ in range(MAX_EVENT_ITERATIONS):
            need = [u.update_discrete_states(t) for u in units]
            before = [list(b) for b in inputs]
            self._xplan()
            if not any(need) and before == [list(b) for b in inputs]:
                break
        else:
            raise MasterError(f"the event iteration at t = {t!r} s did not reach a fixed point in "
                              f"{MAX_EVENT_ITERATIONS} rounds of fmi3UpdateDiscreteStates (FMUs: "
                              f"{', '.join(u.name for u in units)})", status="event", time=t)
        for u in units:
            u.enter_step_mode()

    def _advance_after_discard(self, t, h, err):
        u = err.unit
        term = u.terminated_flag()
        # FMI 2.0: fmi2Terminated only with respect_terminated (pythonfmu sets it on every Discard);
        # FMI 3.0: terminateSimulation = true ends the run (the standard's reading)
        if (self.respect_terminated or u.fmi3) and term:
            u.status = max(u.status, 2)
            flag = "terminateSimulation" if u.fmi3 else "fmi2Terminated"
            raise MasterError(f"{u.prefix}DoStep of `{u.name}` returned {u.prefix}Discard with {flag} = true at "
                              f"t = {t!r} s", status="terminated", component=u.name, function=f"{u.prefix}DoStep",
                              time=t, log=list(u.log))
        h_new = h / 2.0
        first = True
        while True:
            if h_new < self.min_step:
                raise MasterError(f"{u.prefix}DoStep of `{u.name}` kept returning {u.prefix}Discard at t = {t!r} s down "
                                  f"to step {2 * h_new!r} s (min_step = {self.min_step!r} s)", status="discard",
                                  component=u.name, function=f"{u.prefix}DoStep", time=t, log=list(u.log))
            self.result.events.append(Event(t, "discard", u.name, "", h_new * 2, h_new))
            # one warning per refused step, the further halvings at debug level
            u.logger.log(logging.WARNING if first else logging.DEBUG,
                         "%sDiscard for a step of %r s at t = %r s; retrying with %r s", u.prefix, 2 * h_new, t, h_new)
            first = False
            hh = exact_step(t, t + h_new)
            try:
                self._step_all(t, hh)
                return t + hh, hh, None
            except EarlyReturn as e:  # the shorter step reaches an FMI 3.0 FMU's own event: all go there
                return self._synchronise(t, hh, e)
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


class _Stepper:
    """The master as :func:`cosim.events.locate` steps it (its ``Stepper`` contract)."""

    __slots__ = ("_m",)

    def __init__(self, master: Master):
        self._m = master

    def rollback(self):
        self._m._rollback_to_snapshot()

    def step_all(self, t, h):
        self._m._pending.clear()  # only the last trial's requests for event handling count
        self._m._step_all(t, h)

    def exchange(self):
        self._m._xplan()

    def read_s(self):
        return self._m._s_values()

    def left_row(self, t):
        return self._m._left_row(t)
