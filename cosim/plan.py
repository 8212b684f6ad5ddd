"""The plan compiler: the per-step work of a master as prebuilt ctypes calls and generated,
straight-line Python.

:func:`compile_plan` turns the exchange waves (:func:`cosim.graph.exchange_waves`) into a
:class:`Plan`: the exchange (one fmi2Get/fmi2Set<kind> call per FMU, kind and wave, each with its
buffers), the re-reads for the left row, the extra reads of recorded outputs, and the slots
(buffer, index) where the record columns, the time-event outputs and the switching functions are
read. :func:`generate` writes that plan out as Python functions over the prebuilt objects (no
loops, no tuple unpacking, no per-step allocation in fmpy's wrappers) and returns their namespace:

    xplan()          the exchange at the current time (sets only changed inputs unless FORCE)
    xgets()          the reads of the exchange without its sets (the left values at an event)
    row(t) -> list   the record row at t
    read_s() -> list the switching functions
    step_all(t, h)   one doStep of every FMU (in :func:`step_order`); an FMI 3.0 FMU's flags
                     checked (``EarlyReturn``, ``TerminateRequested`` raised; an FMU asking for
                     event handling appended to ``pending``)
    advance(t, h)    step_all then xplan, in one call

A failed call raises :class:`cosim.fmu.FmuCallFailed`; a NaN or infinite Real output raises
:class:`BadOutput`, one about to drive an input :class:`NonFiniteInput` (both internal: the master
turns them into :class:`cosim.MasterError`). ``env["FORCE"] = True`` makes the next exchange set
every input (after a rollback the FMUs hold the inputs of the snapshot).
"""
from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass

from .fmu import FmuCallFailed

#: the Real (FMI 3.0: Float64) get and set functions, whose values are checked for NaN and infinity
REAL_GETTERS = ("fmi2GetReal", "fmi3GetFloat64")
REAL_SETTERS = ("fmi2SetReal", "fmi3SetFloat64")
#: generated step code by source text (names only, no values: a repeated run reuses the code object)
_COMPILED: dict[str, object] = {}


def step_order(units: list) -> list:
    """The order the FMUs step in: FMI 3.0 FMUs that may return early first (so that one returning
    early leaves the others at the step start, to be stepped to its time), the rest as given."""
    return sorted(units, key=lambda u: not u.early_return)


@dataclass
class Plan:
    """What :func:`compile_plan` builds. Each call is ``(is_set, fn, component, vr, n, buffer,
    copies, unit, reset flag(s), test flag)``; slots are ``(buffer, index)`` plus the names."""

    exchange: list
    gets_only: list
    extra_gets: list
    record_slots: list
    te_slots: list
    se_slots: list


class BadOutput(Exception):
    """Internal: an FMU returned a NaN or infinite Real output (an error of that FMU)."""

    def __init__(self, comp, var, value, time):
        self.comp, self.var, self.value, self.time = comp, var, float(value), float(time)
        super().__init__(f"{comp}.{var} = {value!r}")


class NonFiniteInput(Exception):
    """Internal: a NaN or infinite output about to be set on a connected input."""

    def __init__(self, src_comp, src_var, dst_comp, dst_var, value, time):
        self.src_comp, self.src_var, self.dst_comp, self.dst_var = src_comp, src_var, dst_comp, dst_var
        self.value, self.time = value, time
        super().__init__(f"{src_comp}.{src_var} = {value!r}")


def compile_plan(by_name, waves, connections, transforms, record_names, time_event_vars,
                 state_event_vars) -> Plan:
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
    for wave in waves:
        groups: dict = {}
        for kind_op, comp, var in wave:
            u = by_name[comp]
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
        u = by_name[comp]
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
                sc, sv = next((a, b) for a, b, dc, dv in connections if dc == comp and dv == name)
                sbuf, si = slot[(sc, sv)]
                copies.append((i, sbuf, si) + transforms[(comp, name)])
            marks = tuple(f for (fc, _k), f in flags.items() if fc == comp)
            plan.append((True, fn, c, vr, n, buf, tuple(copies), u, marks, None))
        extra: dict = {}
    for name in record_names:
        comp, var = name.split(".", 1)
        if (comp, var) not in slot:
            u = by_name[comp]
            extra.setdefault((comp, u.kind(var)), []).append(var)
    extra_gets = []
    for (comp, kind), names in extra.items():
        u = by_name[comp]
        fn, c, vr, n, buf = u.getter(kind, [u.variables[n_].valueReference for n_ in names])
        for i, name in enumerate(names):
            slot[(comp, name)] = (buf, i)
        extra_gets.append((False, fn, c, vr, n, buf, (), u, None, None))
    record_slots = [slot[tuple(n.split(".", 1))] for n in record_names]
    te_slots = [slot[(c, v)] + (c, v) for c, v in time_event_vars]
    se_slots = [slot[(c, v)] + (c, v, d) for c, v, d in state_event_vars]
    return Plan(plan, gets_only, extra_gets, record_slots, te_slots, se_slots)


def generate(plan: Plan, units, connections, time_event_vars, skip_unchanged_inputs: bool, clock: list,
             no_set_prior: int, pending: list | None = None) -> dict:
    """Straight-line Python for the per-step work of ``plan`` (no loops, no tuple unpacking): the exchange
    plan, the left-value capture, the record row, the switching-function read and the step of
    every FMU, each a generated function over prebuilt ctypes objects."""
    env = {"FmuCallFailed": FmuCallFailed}
    pending = [] if pending is None else pending

    def flags_fn(u, position):
        def flags(t, h):
            if u.check_step_flags(t, h, position):  # eventHandlingNeeded: the master handles it after the step
                pending.append(u)
        return flags

    def fail_fn(u):
        def fail(name, st):
            u.status = max(u.status, st)
            raise FmuCallFailed(u, name, st)
        return fail

    skip = skip_unchanged_inputs
    env["T"] = clock  # [t] of the values being exchanged (set by step_all/advance)

    def nonfinite_fn(dst_unit, vr):
        names = {v.valueReference: v.name for v in dst_unit.md.modelVariables}

        def nonfinite(i, value):
            dst_var = names[vr[i]]
            sc, sv = next((a, b) for a, b, dc, dv in connections if dc == dst_unit.name and dv == dst_var)
            raise NonFiniteInput(sc, sv, dst_unit.name, dst_var, value, clock[0])
        return nonfinite

    vr_names = {u.name: {v.valueReference: v.name for v in u.md.modelVariables} for u in units}
    time_event_vars = set(time_event_vars)
    env["NEGINF"] = -math.inf

    def bad_output_fn(unit, vr, n, buf, announcing):
        names = vr_names[unit.name]

        def bad_output():
            i = next(i for i in range(n) if not (math.isfinite(buf[i]) or (i in announcing and buf[i] == math.inf)))
            raise BadOutput(unit.name, names[vr[i]], buf[i], clock[0])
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
                if fn.__name__ in REAL_SETTERS:  # x - x is 0.0 for every finite x, NaN for NaN and inf
                    env[f"n_{key}"] = nonfinite_fn(u, vr)
                    for i, _v in values:
                        lines.append(f"{ind}if b_{key}[{i}] - b_{key}[{i}] != 0.0: n_{key}({i}, b_{key}[{i}])")
            n_values = f", {n}" if u.fmi3 else ""  # FMI 3.0: nValues (scalars: the same n)
            lines.append(f"{ind}st = f_{key}(c_{key}, v_{key}, {n}, b_{key}{n_values})")
            lines.append(f"{ind}if st > 1: x_{key}({fn.__name__!r}, st)")
            if not is_set and fn.__name__ in REAL_GETTERS:  # x * 0.0 is 0.0 for finite x, NaN otherwise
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

    src = [exchange_src("xplan", plan.exchange), exchange_src("xgets", plan.gets_only),
           exchange_src("xextra", plan.extra_gets)]
    cols = []
    for j, (b, i) in enumerate(plan.record_slots):
        env[f"r_{j}"] = b
        # an FMI 3.0 Boolean (c_bool) as FMI 2.0's, a number (+True is 1): rows and CSV alike
        cols.append(f"+r_{j}[{i}]" if b._type_ is ctypes.c_bool else f"r_{j}[{i}]")
    src.append("def row(t):\n" + ("    xextra()\n" if plan.extra_gets else "") +
               f"    return [t, {', '.join(cols)}]")
    svals = []
    for j, (b, i, *_rest) in enumerate(plan.se_slots):
        env[f"z_{j}"] = b
        svals.append(f"z_{j}[{i}]")
    src.append(f"def read_s():\n    return [{', '.join(svals)}]")
    lines = ["def step_all(t, h):", "    T[0] = t + h"]
    for position, u in enumerate(step_order(units)):
        k = units.index(u)
        env.update({f"d_{k}": u.do_step_fn, f"dc_{k}": u.component, f"dx_{k}": fail_fn(u)})
        if not u.fmi3:
            lines.append(f"    st = d_{k}(dc_{k}, t, h, {no_set_prior})")
            lines.append(f"    if st > 1: dx_{k}('fmi2DoStep', st)")
            continue
        # fmi3DoStep: its flags through prebuilt pointers; any flag set: the unit's checks (rare)
        env.update({f"dp_{k}": u.step_flags, f"de_{k}": u.flags[0], f"dt_{k}": u.flags[1], f"dr_{k}": u.flags[2],
                    f"dg_{k}": flags_fn(u, position)})
        lines.append(f"    st = d_{k}(dc_{k}, t, h, {no_set_prior}, *dp_{k})")
        lines.append(f"    if st > 1: dx_{k}('fmi3DoStep', st)")
        lines.append(f"    if de_{k}.value or dt_{k}.value or dr_{k}.value: dg_{k}(t, h)")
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
    return env
