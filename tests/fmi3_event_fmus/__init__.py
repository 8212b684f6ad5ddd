"""Small FMI 3.0 Co-Simulation test FMUs with events inside a communication step, and their builder.

Three models in the Reference-FMUs' layout (``<Model>/config.h`` + ``<Model>/model.c`` over one FMI 3.0
layer, ``src/fmi3Functions.c``; the interface is ``include/model.h``), each with ``hasEventMode`` and
``mightReturnEarlyFromDoStep`` (the standard's name for "can return early"), compiled by the project's
Zig toolchain (``build_scripts.toolchain``, ``-Wall -Wextra -Werror``):

* ``Stair``: time events. ``y = height * (1 + k)`` for ``k * period <= t < (k + 1) * period``; the events
  ``t_k = k * period`` are announced as ``nextEventTime`` (:func:`stair_event_times`).
* ``BouncingBall``: a state event. Dropped from ``h0``, ``h'' = -g``; at ``h = 0`` falling, ``v := -e v``;
  at rest once the rebound is slower than ``v_min`` (:func:`bounce_times`).
* ``Sawtooth``: a state event on an input's integral. ``x' = u``; at ``x = threshold`` rising, ``x := 0``
  and ``count += 1`` (:func:`sawtooth_event_times`). Fed by Stair's ``y`` it needs a master that
  couples them at Stair's time events.

The models integrate in closed form and place each event exactly (to rounding), so a master's event
times can be checked against the closed forms below to ~1e-12 s. In ``fmi3DoStep`` an event inside the
step ends it early when the importer allowed early return (``earlyReturn = true``,
``lastSuccessfulTime`` = the event time); with event mode the discrete change waits for
``fmi3UpdateDiscreteStates`` (``eventHandlingNeeded = true``), without it the FMU makes the change itself
at the event time, so the results are the same either way. The FMU state (get/set/serialize) is the
whole instance state.

Not part of ``acrobat build``: tests build them into a temporary folder with :func:`build_event_fmu`.
"""
from __future__ import annotations

import hashlib
import math
import shutil
import tempfile
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement, indent, tostring

from build_scripts import toolchain
from build_scripts.plant_fmu import _archive, fmi_headers

__all__ = ["EVENT_FMUS", "build_event_fmu", "model_description", "variables_header", "stair_event_times",
           "stair_levels", "bounce_times", "sawtooth_event_times"]

HERE = Path(__file__).resolve().parent


@dataclass(frozen=True)
class Variable:
    """One row of a model's table; the value reference is its index (0 is ``time``)."""

    name: str
    type: str  #: "Float64" or "Int32"
    causality: str  #: "independent", "parameter", "input" or "output"
    variability: str  #: "continuous", "discrete", "fixed"
    description: str
    unit: str = ""
    start: float = 0.0
    min: float = -math.inf
    max: float = math.inf


def _time() -> Variable:
    return Variable("time", "Float64", "independent", "continuous", "Simulation time", "s")


@dataclass(frozen=True)
class EventModel:
    """A test FMU: its table, what it says of itself and its default experiment."""

    description: str
    variables: tuple[Variable, ...]
    stop_time: float
    step_size: float
    #: output name -> the names it depends on directly (inputs)
    feedthrough: dict


EVENT_FMUS: dict[str, EventModel] = {
    "Stair": EventModel(
        "A staircase: y = height * (1 + k) on [k * period, (k + 1) * period), time events at t_k = k * period "
        "announced as nextEventTime",
        (_time(),
         Variable("period", "Float64", "parameter", "fixed", "Time between the jumps", "s", 0.3, 1e-9),
         Variable("height", "Float64", "parameter", "fixed", "Height of each step of the stair", "", 1.0),
         Variable("y", "Float64", "output", "discrete", "The staircase: height * (1 + number of jumps)")),
        stop_time=2.0, step_size=0.2, feedthrough={}),
    "BouncingBall": EventModel(
        "A ball dropped from h0 onto the floor at h = 0 (a state event: v := -e * v), at rest once the rebound "
        "speed is below v_min; the flight is integrated in closed form",
        (_time(),
         Variable("h0", "Float64", "parameter", "fixed", "Initial height (at rest)", "m", 1.0, 0.0),
         Variable("g", "Float64", "parameter", "fixed", "Gravity acceleration", "m/s2", 9.81, 1e-9),
         Variable("e", "Float64", "parameter", "fixed", "Coefficient of restitution", "", 0.7, 0.0, 1.0),
         Variable("v_min", "Float64", "parameter", "fixed", "Slowest rebound: slower, the ball rests", "m/s", 0.1,
                  1e-9),
         Variable("h", "Float64", "output", "continuous", "Height of the ball", "m"),
         Variable("v", "Float64", "output", "continuous", "Velocity of the ball (up is positive)", "m/s"),
         Variable("bounces", "Int32", "output", "discrete", "Number of impacts so far")),
        stop_time=3.0, step_size=0.1, feedthrough={}),
    "Sawtooth": EventModel(
        "x' = u; when x reaches threshold rising (a state event) x restarts from 0 and count goes up by one",
        (_time(),
         Variable("threshold", "Float64", "parameter", "fixed", "Value of x that triggers the event", "", 1.0, 1e-9),
         Variable("u", "Float64", "input", "continuous", "Rate of x (held over each communication step)", "1/s",
                  1.0),
         Variable("x", "Float64", "output", "continuous", "Integral of u since the last event"),
         Variable("count", "Int32", "output", "discrete", "Number of events so far")),
        stop_time=2.0, step_size=0.2, feedthrough={}),
}

#: each unit the tables use, as SI base-unit exponents (FMI 3.0 BaseUnit attributes)
UNITS = {"s": {"s": 1}, "m": {"m": 1}, "m/s": {"m": 1, "s": -1}, "m/s2": {"m": 1, "s": -2}, "1/s": {"s": -1}}
LOG_CATEGORIES = {"logEvents": "Each event: its time and what changed", "logStatusError": "Errors: the call, "
                  "the variable, its value and what is allowed"}
CO_SIMULATION = {
    "canHandleVariableCommunicationStepSize": True,
    "hasEventMode": True,
    "mightReturnEarlyFromDoStep": True,
    "canReturnEarlyAfterIntermediateUpdate": False,
    "providesIntermediateUpdate": False,
    "providesEvaluateDiscreteStates": False,
    "canGetAndSetFMUState": True,
    "canSerializeFMUState": True,
    "canBeInstantiatedOnlyOncePerProcess": False,
    "maxOutputDerivativeOrder": 0,
}
PLATFORM = "x86_64-linux"  #: the platform the tests run on


def _sources(name: str) -> dict[str, Path]:
    return {"model.h": HERE / "include" / "model.h", "fmi3Functions.c": HERE / "src" / "fmi3Functions.c",
            "config.h": HERE / name / "config.h", "model.c": HERE / name / "model.c"}


def _token(name: str) -> str:
    """A GUID-shaped token that changes with the table or any source."""
    digest = hashlib.sha256(repr(EVENT_FMUS[name]).encode())
    for path in _sources(name).values():
        digest.update(path.read_bytes())
    h = digest.hexdigest()
    return "{" + f"{h[:8]}-{h[8:12]}-{h[12:16]}-{h[16:20]}-{h[20:32]}" + "}"


def _c_double(value: float) -> str:
    return ("HUGE_VAL" if value > 0 else "-HUGE_VAL") if math.isinf(value) else repr(float(value))


def variables_header(name: str, token: str) -> str:
    """``variables.h`` of a model: the token, ``N_VARIABLES``, the ``vr_<name>`` enum and the table."""
    variables = EVENT_FMUS[name].variables
    lines = [f"/* Generated by tests/fmi3_event_fmus from EVENT_FMUS[{name!r}]: do not edit. */",
             "#ifndef VARIABLES_H", "#define VARIABLES_H", "", "#include <math.h>", "",
             f'#define INSTANTIATION_TOKEN "{token}"', f"#define N_VARIABLES {len(variables)}", "", "enum {"]
    lines += [f"    vr_{v.name} = {i}," for i, v in enumerate(variables)]
    lines += ["};", "", "static const VariableInfo VARIABLES[N_VARIABLES] = {"]
    lines += [f'    {{"{v.name}", Type{v.type}, Causality{v.causality.capitalize()}, {_c_double(v.start)}, '
              f"{_c_double(v.min)}, {_c_double(v.max)}}}," for v in variables]
    lines += ["};", "", "#endif /* VARIABLES_H */", ""]
    return "\n".join(lines)


def _number(value: float) -> str:
    return repr(float(value)) if not math.isinf(value) else ("INF" if value > 0 else "-INF")


def model_description(name: str, token: str) -> bytes:
    """modelDescription.xml (FMI 3.0, Co-Simulation) of a model, from its table."""
    model = EVENT_FMUS[name]
    root = Element("fmiModelDescription", {
        "fmiVersion": "3.0", "modelName": name, "instantiationToken": token, "description": model.description,
        "generationTool": "acrobat tests/fmi3_event_fmus", "variableNamingConvention": "flat"})
    SubElement(root, "CoSimulation", {"modelIdentifier": name, **{
        k: (("true" if v else "false") if isinstance(v, bool) else str(v)) for k, v in CO_SIMULATION.items()}})
    units = SubElement(root, "UnitDefinitions")
    for unit in sorted({v.unit for v in model.variables if v.unit}):
        SubElement(SubElement(units, "Unit", name=unit), "BaseUnit", {k: str(e) for k, e in UNITS[unit].items()})
    categories = SubElement(root, "LogCategories")
    for category, text in LOG_CATEGORIES.items():
        SubElement(categories, "Category", name=category, description=text)
    SubElement(root, "DefaultExperiment", startTime="0.0", stopTime=repr(model.stop_time),
               stepSize=repr(model.step_size))
    variables = SubElement(root, "ModelVariables")
    for vr, v in enumerate(model.variables):
        attrib = {"name": v.name, "valueReference": str(vr), "description": v.description, "causality": v.causality,
                  "variability": v.variability}
        if v.causality in ("parameter", "input"):
            attrib["start"] = _number(v.start) if v.type == "Float64" else str(int(v.start))
        if v.causality == "parameter":
            attrib["initial"] = "exact"
        if v.causality == "output":
            attrib["initial"] = "calculated"
        if v.unit and v.type == "Float64":
            attrib["unit"] = v.unit
        for bound in ("min", "max"):
            if v.type == "Float64" and not math.isinf(getattr(v, bound)):
                attrib[bound] = _number(getattr(v, bound))
        SubElement(variables, v.type, attrib)
    structure = SubElement(root, "ModelStructure")
    vrs = {v.name: i for i, v in enumerate(model.variables)}
    outputs = [v for v in model.variables if v.causality == "output"]
    parameters = [vrs[v.name] for v in model.variables if v.causality == "parameter"]
    for v in outputs:
        SubElement(structure, "Output", valueReference=str(vrs[v.name]),
                   dependencies=" ".join(str(vrs[n]) for n in model.feedthrough.get(v.name, ())))
    for v in outputs:
        SubElement(structure, "InitialUnknown", valueReference=str(vrs[v.name]),
                   dependencies=" ".join(map(str, parameters)))
    indent(root)
    return tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def build_event_fmu(name: str, out_dir: str | Path, platforms=(PLATFORM,)) -> Path:
    """Compile the test model ``name`` (a key of :data:`EVENT_FMUS`) into ``out_dir/<name>.fmu``; its path.

    ``platforms``: FMI 3.0 platform tuples of ``build_scripts.toolchain.PLATFORMS_FMI3`` (default the
    machine the tests run on). ``ToolchainError`` names the target and the compiler's first lines when a
    compile fails; nothing is left under the final name then.
    """
    if name not in EVENT_FMUS:
        raise ValueError(f"`name` = {name!r}: the test FMUs are {', '.join(EVENT_FMUS)}")
    unknown = [p for p in platforms if p not in toolchain.PLATFORMS_FMI3]
    if unknown:
        raise ValueError(f"`platforms` has {unknown}: allowed are {', '.join(toolchain.PLATFORMS_FMI3)}")
    token = _token(name)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"event_fmu_{name}_") as tmp:
        stage = Path(tmp) / "fmu"
        sources = stage / "sources"
        sources.mkdir(parents=True)
        for file_name, path in _sources(name).items():
            shutil.copy2(path, sources / file_name)
        (sources / "variables.h").write_text(variables_header(name, token))
        jobs = [(platform, toolchain.compile_shared(
            target, [sources / "fmi3Functions.c", sources / "model.c"], [sources, fmi_headers()],
            stage / "binaries" / platform / f"{name}{target.suffix}"))
            for platform in platforms for target in toolchain.PLATFORMS_FMI3[platform]]
        for _, job in jobs:
            toolchain.finish(job)
        (stage / "modelDescription.xml").write_bytes(model_description(name, token))
        target = _archive(stage, out / f"{name}.fmu")  # written under a temporary name, then renamed
    return target


# ---- the closed forms ----------------------------------------------------------------------------
def stair_event_times(period: float = 0.3, stop_time: float = 2.0) -> list[float]:
    """Stair's time events ``t_k = k * period`` (k = 1, 2, ...) up to ``stop_time``, as the FMU computes them."""
    return [k * period for k in range(1, int(stop_time / period) + 2) if k * period <= stop_time]


def bounce_times(h0: float = 1.0, g: float = 9.81, e: float = 0.7, v_min: float = 0.1) -> list[float]:
    """The impacts of the ball dropped from ``h0`` at rest: ``t_1 = sqrt(2 h0 / g)``,
    ``t_{n+1} = t_n + 2 e^n v_1 / g`` with ``v_1 = sqrt(2 g h0)``, while the rebound ``e^n v_1 >= v_min``
    (the last impact listed is the one after which the ball rests)."""
    v1 = math.sqrt(2.0 * g * h0)
    times, n = [math.sqrt(2.0 * h0 / g)], 1
    while e**n * v1 >= v_min:
        times.append(times[-1] + 2.0 * e**n * v1 / g)
        n += 1
    return times


def stair_levels(period: float = 0.3, height: float = 1.0, stop_time: float = 2.0) -> list[tuple[float, float]]:
    """Stair's output as [(t_k, y_k)]: y = height * (1 + k) from t_k = k * period (t_0 = 0); fed to
    Sawtooth's ``u``, :func:`sawtooth_event_times` ``(threshold, stair_levels(...), stop_time)`` gives the
    coupled pair's events."""
    return [(0.0, height)] + [(t, height * (1.0 + k)) for k, t in enumerate(stair_event_times(period, stop_time), 1)]


def sawtooth_event_times(threshold: float, rate_steps: list[tuple[float, float]], stop_time: float) -> list[float]:
    """Sawtooth's events for a piecewise constant input ``u``: ``rate_steps`` = [(t_0, u_0), (t_1, u_1), ...]
    (``u = u_i`` from ``t_i``, t_0 = 0), from x = 0 at t = 0: the times where the integral of ``u`` since the
    last event reaches ``threshold``, computed in exact rational arithmetic from the given floats."""
    steps = [(Fraction(t), Fraction(u)) for t, u in rate_steps] + [(Fraction(stop_time), Fraction(0))]
    level, times, x = Fraction(threshold), [], Fraction(0)
    for (t0, u), (t1, _) in zip(steps, steps[1:]):
        t = t0
        while u > 0 and t + (level - x) / u <= t1:
            t += (level - x) / u
            times.append(float(t))
            x = Fraction(0)
        x += u * (t1 - t)
    return times
