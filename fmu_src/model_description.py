"""modelDescription.xml from a variable table (``plant.Variable`` records), for every FMU of the project.

:func:`append_model_parts` writes what follows ``<CoSimulation>``: the unit definitions of the units
used, the log categories, the default experiment, the variables (value reference = index in the
table; unit, min/max, exact start values of parameters and inputs, ``initial="calculated"`` outputs)
and a ModelStructure with the outputs' direct dependencies and the InitialUnknowns (so that
``fmpy validate`` finds no problem). The controller's pythonfmu slave calls it from its ``to_xml``;
:func:`model_description` makes the whole document of a C FMU around it.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any
from xml.etree.ElementTree import Element, SubElement, indent, tostring

__all__ = ["LOG_CATEGORIES", "format_value", "append_model_parts", "model_description", "model_description_3", "to_bytes"]

#: The log categories of the project's FMUs (the C layer and the pythonfmu support both use them).
LOG_CATEGORIES: dict[str, str] = {
    "logEvents": "Switches of the control (arc changes), arrival, and other events, with their times",
    "logStatusWarning": "Messages with fmi2Warning status (e.g. the joint passing the folded posture)",
    "logStatusDiscard": "Messages with fmi2Discard status (a refused step)",
    "logStatusError": "Messages with fmi2Error status (bad parameters or inputs: variable, value, allowed range)",
    "logStatusFatal": "Messages with fmi2Fatal status (should never occur)",
    "logAll": "All messages",
}


def format_value(value: Any, type_: str) -> str:
    """An XML attribute value that reads back bit-exactly (``repr`` of floats, not 16 digits)."""
    if type_ == "Boolean":
        return "true" if value else "false"
    if type_ == "Integer":
        return str(int(value))
    value = float(value)
    if math.isnan(value):
        return "NaN"
    if math.isinf(value):
        return "INF" if value > 0 else "-INF"
    return repr(value)


def _initial(spec) -> dict[str, str]:
    """``initial``: exact for parameters, calculated for outputs (inputs take the default)."""
    return {"parameter": {"initial": "exact"}, "output": {"initial": "calculated"}}.get(spec.causality, {})


def _value_attributes(spec, start, derivative: int | None) -> dict[str, str]:
    """unit, derivative (index or value reference of the state), min, max and start, in that order: FMI
    2.0 puts them on the type element, FMI 3.0 on the variable."""
    out: dict[str, str] = {}
    if spec.type == "Real":
        out["unit"] = spec.unit
        if derivative is not None:
            out["derivative"] = str(derivative)
    if spec.type != "Boolean":
        if spec.min is not None:
            out["min"] = format_value(spec.min, spec.type)
        if spec.max is not None:
            out["max"] = format_value(spec.max, spec.type)
    if spec.causality != "output":
        out["start"] = format_value(start, spec.type)
    return out


def _append_common_parts(root: Element, variables: Sequence, units: Mapping[str, Mapping[str, int]],
                         log_categories: Mapping[str, str], default_experiment: Mapping[str, float] | None) -> None:
    """What FMI 2.0 and 3.0 write alike: the units used, the log categories, the default experiment."""
    used_units = [u for u in units if any(v.type == "Real" and v.unit == u for v in variables)]
    unit_node = SubElement(root, "UnitDefinitions")
    for name in used_units:
        unit = SubElement(unit_node, "Unit", name=name)
        if units[name]:
            SubElement(unit, "BaseUnit", {k: str(e) for k, e in units[name].items()})
    categories = SubElement(root, "LogCategories")
    for name, text in log_categories.items():
        SubElement(categories, "Category", name=name, description=text)
    if default_experiment:
        SubElement(root, "DefaultExperiment", {k: format_value(v, "Real") for k, v in default_experiment.items()})


def append_model_parts(
    root: Element,
    variables: Sequence,
    units: Mapping[str, Mapping[str, int]],
    *,
    log_categories: Mapping[str, str] = LOG_CATEGORIES,
    default_experiment: Mapping[str, float] | None = None,
    feedthrough: Mapping[str, Sequence[str]] | None = None,
    starts: Mapping[str, Any] | None = None,
    states: Mapping[str, str] | None = None,
    state_dependencies: Mapping[str, Sequence[str]] | None = None,
) -> Element:
    """Append units, categories, experiment, variables and structure to ``root``; returns ``root``.

    ``variables`` in value-reference order; ``units`` maps a unit name to its SI base-unit exponents;
    ``feedthrough`` maps an output to the inputs it depends on at the same instant; ``starts`` may
    override the tables' start values (by name). For model exchange, ``states`` maps each continuous
    state to the variable that is its derivative (``derivative`` attribute, ``<Derivatives>``), and
    ``state_dependencies`` each output to the states it depends on (listed with its inputs: in model
    exchange the knowns are the inputs and the states; a co-simulation importer reads the inputs).
    """
    feedthrough = dict(feedthrough or {})
    starts = dict(starts or {})
    states = dict(states or {})
    state_dependencies = dict(state_dependencies or {})
    derivative_of = {d: s for s, d in states.items()}
    _append_common_parts(root, variables, units, log_categories, default_experiment)
    model_variables = SubElement(root, "ModelVariables")
    index = {spec.name: i + 1 for i, spec in enumerate(variables)}
    for i, spec in enumerate(variables):
        attrib = {
            "name": spec.name,
            "valueReference": str(i),
            "description": spec.description,
            "causality": spec.causality,
            "variability": spec.variability,
        }
        attrib.update(_initial(spec))
        derivative = index[derivative_of[spec.name]] if spec.name in derivative_of else None
        type_attrib = _value_attributes(spec, starts.get(spec.name, spec.start), derivative)
        SubElement(SubElement(model_variables, "ScalarVariable", attrib), spec.type, type_attrib)

    structure = SubElement(root, "ModelStructure")
    outputs = [s for s in variables if s.causality == "output"]
    inputs = {s.name for s in variables if s.causality == "input"}
    parameters = [s.name for s in variables if s.causality == "parameter"]
    unknown_inputs = [n for deps in feedthrough.values() for n in deps if n not in inputs]
    if unknown_inputs:
        raise ValueError(f"`feedthrough` names {unknown_inputs!r}, which are not inputs")
    def dependencies(name: str) -> str:
        return " ".join(map(str, sorted(index[n] for n in (*state_dependencies.get(name, ()), *feedthrough.get(name, ())))))

    if outputs:
        node = SubElement(structure, "Outputs")
        for spec in outputs:
            SubElement(node, "Unknown", index=str(index[spec.name]), dependencies=dependencies(spec.name))
    if states:
        node = SubElement(structure, "Derivatives")
        for state, derivative in states.items():
            SubElement(node, "Unknown", index=str(index[derivative]), dependencies=dependencies(derivative))
    if outputs:
        node = SubElement(structure, "InitialUnknowns")
        for spec in outputs:  # (the states and their derivatives are outputs here)
            # at initialization an output may depend on every parameter and on its feedthrough inputs
            deps = sorted({index[n] for n in parameters} | {index[n] for n in feedthrough.get(spec.name, ())})
            SubElement(node, "Unknown", index=str(index[spec.name]), dependencies=" ".join(map(str, deps)))
    return root


def model_description(
    *,
    model_name: str,
    guid: str,
    description: str,
    version: str,
    generation_tool: str,
    co_simulation: Mapping[str, Any],
    source_files: Sequence[str],
    model_exchange: Mapping[str, Any] | None = None,
    variables: Sequence,
    units: Mapping[str, Mapping[str, int]],
    **parts: Any,
) -> Element:
    """The whole ``<fmiModelDescription>`` of a compiled FMU (FMI 2.0 co-simulation).

    ``co_simulation`` holds the capability flags (booleans) and ``maxOutputDerivativeOrder``;
    ``model_exchange`` (optional) the flags of a ``<ModelExchange>`` element before it; ``source_files``
    are listed under ``<SourceFiles>`` of each (the FMU's ``sources/``), so that a tool on another
    platform can compile the FMU itself. ``parts`` go to :func:`append_model_parts`.
    """
    root = Element("fmiModelDescription", {
        "fmiVersion": "2.0",
        "modelName": model_name,
        "guid": guid,
        "description": description,
        "author": "acrobat project",
        "version": version,
        "license": "MIT",
        "generationTool": generation_tool,
        "variableNamingConvention": "structured",
        "numberOfEventIndicators": "0",
    })
    for tag, flags in (("ModelExchange", model_exchange), ("CoSimulation", co_simulation)):
        if flags is None:
            continue
        attrib = {"modelIdentifier": model_name}
        attrib.update({k: (("true" if v else "false") if isinstance(v, bool) else str(v)) for k, v in flags.items()})
        interface = SubElement(root, tag, attrib)
        if source_files:
            files = SubElement(interface, "SourceFiles")
            for name in source_files:
                SubElement(files, "File", name=name)
    return append_model_parts(root, variables, units, **parts)


def to_bytes(root: Element) -> bytes:
    """The document as UTF-8 XML with a declaration, indented with tabs."""
    indent(root, space="\t")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + tostring(root, encoding="utf-8") + b"\n"


def model_description_3(
    *,
    model_name: str,
    token: str,
    description: str,
    version: str,
    generation_tool: str,
    co_simulation: Mapping[str, Any],
    model_exchange: Mapping[str, Any],
    variables: Sequence,
    units: Mapping[str, Mapping[str, int]],
    log_categories: Mapping[str, str] = LOG_CATEGORIES,
    default_experiment: Mapping[str, float] | None = None,
    feedthrough: Mapping[str, Sequence[str]] | None = None,
    states: Mapping[str, str] | None = None,
    state_dependencies: Mapping[str, Sequence[str]] | None = None,
    time_value_reference: int,
) -> Element:
    """The ``<fmiModelDescription fmiVersion="3.0">`` of a compiled FMU (co-simulation and model exchange).

    The same table as FMI 2.0's (:func:`model_description`) in FMI 3.0's own form: ``Float64`` for Real,
    the type's attributes on the variable's element, the independent variable ``time`` (at
    ``time_value_reference``), and a ModelStructure (``Output``, ``ContinuousStateDerivative``,
    ``InitialUnknown``) whose dependencies are value references.
    """
    feedthrough, states, state_dependencies = dict(feedthrough or {}), dict(states or {}), dict(state_dependencies or {})
    vr = {spec.name: i for i, spec in enumerate(variables)}
    derivative_of = {d: s for s, d in states.items()}
    root = Element("fmiModelDescription", {
        "fmiVersion": "3.0", "modelName": model_name, "instantiationToken": token, "description": description,
        "author": "acrobat project", "version": version, "license": "MIT", "generationTool": generation_tool,
        "variableNamingConvention": "structured",
    })
    for tag, flags in (("ModelExchange", model_exchange), ("CoSimulation", co_simulation)):
        attrib = {"modelIdentifier": model_name}
        attrib.update({k: (("true" if v else "false") if isinstance(v, bool) else str(v)) for k, v in flags.items()})
        SubElement(root, tag, attrib)
    _append_common_parts(root, variables, units, log_categories, default_experiment)
    model_variables = SubElement(root, "ModelVariables")
    SubElement(model_variables, "Float64", {"name": "time", "valueReference": str(time_value_reference),
                                            "causality": "independent", "variability": "continuous",
                                            "description": "Simulation time", "unit": "s"})
    for i, spec in enumerate(variables):
        tag = {"Real": "Float64", "Boolean": "Boolean", "Integer": "Int32"}[spec.type]
        attrib = {"name": spec.name, "valueReference": str(i), "description": spec.description,
                  "causality": spec.causality, "variability": spec.variability}
        attrib.update(_initial(spec))
        derivative = vr[derivative_of[spec.name]] if spec.name in derivative_of else None
        attrib.update(_value_attributes(spec, spec.start, derivative))  # FMI 3.0: on the variable itself
        SubElement(model_variables, tag, attrib)

    def dependencies(name: str) -> str:
        return " ".join(map(str, sorted(vr[n] for n in (*state_dependencies.get(name, ()), *feedthrough.get(name, ())))))

    structure = SubElement(root, "ModelStructure")
    outputs = [s for s in variables if s.causality == "output"]
    parameters = [s.name for s in variables if s.causality == "parameter"]
    for spec in outputs:
        SubElement(structure, "Output", valueReference=str(vr[spec.name]), dependencies=dependencies(spec.name))
    for derivative in states.values():
        SubElement(structure, "ContinuousStateDerivative", valueReference=str(vr[derivative]),
                   dependencies=dependencies(derivative))
    for spec in outputs:  # the states and their derivatives are outputs here
        deps = sorted({vr[n] for n in parameters} | {vr[n] for n in feedthrough.get(spec.name, ())})
        SubElement(structure, "InitialUnknown", valueReference=str(vr[spec.name]), dependencies=" ".join(map(str, deps)))
    return root
