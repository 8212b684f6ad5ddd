"""What the controller FMU's modelDescription.xml says beyond its variables: the capability flags,
the log categories and the variable-table record; and the writer that puts them into pythonfmu's
document (:func:`complete_model_description`, the slave's ``to_xml``).

The document itself (units, log categories, default experiment, variables with unit/min/max/exact
start, ModelStructure) is written by the project's one model-description writer
(:mod:`fmu_src.model_description`, which the C plant's build uses too) with the units of
``plant.UNIT_DEFINITIONS``, both imported at build time only: inside the FMU nothing of it runs
(and the FMU bundles no ``plant``). Standard library only.
"""
from __future__ import annotations

from dataclasses import dataclass
from xml.etree.ElementTree import Element

__all__ = ["CAPABILITY_FLAGS", "LOG_CATEGORIES", "Variable", "complete_model_description"]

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


@dataclass(frozen=True)
class Variable:
    """One row of a slave's variable table (an FMI 2.0 ScalarVariable): the same fields as
    ``plant.Variable`` (checked by a test), so either kind of table drives :class:`AcrobatSlave`."""

    name: str
    causality: str  # parameter | input | output
    variability: str  # fixed | tunable | continuous | discrete
    type: str  # Real | Integer | Boolean
    unit: str  # a key of plant.UNIT_DEFINITIONS
    description: str
    start: float | int | bool
    min: float | None = None
    max: float | None = None


def complete_model_description(root: Element, slave) -> Element:
    """pythonfmu's document ``root`` (of ``slave``, an ``AcrobatSlave``) cut to its root and
    ``<CoSimulation>``, then everything else from the slave's variable table: units, log
    categories, the default experiment, the variables (starts: the slave's current values) and
    a ModelStructure with the output dependencies and the InitialUnknowns."""
    from fmu_src.model_description import append_model_parts  # noqa: PLC0415  (build time only)
    from plant.variables import UNIT_DEFINITIONS  # noqa: PLC0415  (build time only)

    for child in list(root):
        if child.tag != "CoSimulation":
            root.remove(child)
    return append_model_parts(
        root, slave.VARIABLES, UNIT_DEFINITIONS, log_categories=slave.log_categories,
        default_experiment=slave.DEFAULT_EXPERIMENT, feedthrough=slave.FEEDTHROUGH, starts=slave._values,
    )
