"""The plant as a Modelica-style model: one table of its variables, from which the FMU and the docs are made.

Every variable has a name (an interface: the FMU uses these names verbatim), a causality, a
variability, a type, an SI unit, a description, a start value and, where physics bounds it, min/max.
Defaults are the diver of the paper's example (III-B, :mod:`controller.example`). Start values of outputs are their values at
``t = 0`` for the default parameters and ``u = 0``, computed here with the plant's own functions; an
FMI export whose outputs are ``initial="calculated"`` may leave them out.

Units are written as in the FMI/Modelica unit syntax (``kg.m2/s``); :data:`UNIT_DEFINITIONS` gives
their SI base-unit exponents for an FMI ``<UnitDefinitions>`` block.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from controller import example
from controller.body import Body

from ._outputs import output_values_scalar

__all__ = [
    "Variable",
    "PLANT_VARIABLES",
    "FMU_VARIABLES",
    "ANNOUNCED_CHANGES",
    "FEEDTHROUGH",
    "STATES",
    "STATE_DEPENDENCIES",
    "UNIT_DEFINITIONS",
    "CAUSALITIES",
    "VARIABILITIES",
    "TYPES",
    "variable",
    "names",
    "variables_markdown",
]

CAUSALITIES = ("parameter", "input", "output", "local")
VARIABILITIES = ("fixed", "tunable", "continuous", "discrete")
TYPES = ("Real", "Integer", "Boolean")

#: SI base-unit exponents of every unit used in the table (FMI 2.0 ``<BaseUnit>`` attributes).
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
    """One model variable (an FMI 2.0 ScalarVariable).

    ``causality`` in ``parameter|input|output|local``, ``variability`` in
    ``fixed|tunable|continuous|discrete``, ``type`` in ``Real|Integer|Boolean``; ``unit`` a key of
    :data:`UNIT_DEFINITIONS`; ``min``/``max`` inclusive bounds or ``None``.
    """

    name: str
    causality: str
    variability: str
    type: str
    unit: str
    description: str
    start: float | int | bool
    min: float | None = None
    max: float | None = None

    def __post_init__(self):
        for field_name, allowed in (
            ("causality", CAUSALITIES),
            ("variability", VARIABILITIES),
            ("type", TYPES),
            ("unit", tuple(UNIT_DEFINITIONS)),
        ):
            value = getattr(self, field_name)
            if value not in allowed:
                raise ValueError(f"`{self.name}.{field_name}` = {value!r}: allowed {', '.join(allowed)}")
        if not self.name.isidentifier():
            raise ValueError(f"`name` = {self.name!r}: must be an identifier")
        if not self.description:
            raise ValueError(f"`{self.name}.description` = '': must say what the variable is")
        if self.min is not None and self.max is not None and self.min > self.max:
            raise ValueError(f"`{self.name}.min` = {self.min!r}: must be <= max = {self.max!r}")


PI = math.pi


def _parameter(name, unit, description, start, min=None, max=None):  # noqa: A002  (FMI's names)
    return Variable(name, "parameter", "fixed", "Real", unit, description, float(start), min, max)


def _output(name, unit, description, start, min=None, max=None):  # noqa: A002
    return Variable(name, "output", "continuous", "Real", unit, description, float(start), min, max)


_D = example.BODY
_PARAMETERS = (
    # body (trunk) and leg, Fig. 1, (2); defaults: the paper's diver
    _parameter("M", "kg", "Mass of the body (trunk); must be > 0", _D.M, min=0.0),
    _parameter("L", "m", "Distance from the joint to the body's CM (drawn body length 2 L); must be > 0", _D.L, min=0.0),
    _parameter("J_L", "kg.m2", "Moment of inertia of the body about its own CM; must be > 0", _D.J_L, min=0.0),
    _parameter("m", "kg", "Mass of the leg; must be > 0", _D.m, min=0.0),
    _parameter("l", "m", "Distance from the joint to the leg's CM (drawn leg length 2 l); must be > 0", _D.l, min=0.0),
    _parameter("J_l", "kg.m2", "Moment of inertia of the leg about its own CM; must be > 0", _D.J_l, min=0.0),
    _parameter(
        "P0", "kg.m2/s", "Angular momentum about the whole robot's CM, given at take-off and conserved (1); must be != 0", example.P0
    ),
    # initial posture
    _parameter(
        "psi0", "rad", "Joint angle psi at take-off, leg relative to body, counterclockwise (0 straight, +-pi folded)",
        example.Q0[0], min=-PI, max=PI,
    ),
    _parameter("theta0", "rad", "Absolute angle theta of the body at take-off, counterclockwise (pi/2: body upright)", example.Q0[1]),
    # reference for the canonical coordinates (6)
    _parameter("psi_r", "rad", "Reference joint angle psi_r of the canonical coordinates x1, x2 (6)", example.Q_R[0], min=-PI, max=PI),
    _parameter("theta_r", "rad", "Reference body angle theta_r of the canonical coordinates x1, x2 (6)", example.Q_R[1]),
    # ballistic flight of the whole robot's CM
    _parameter("x0", "m", "Horizontal position of the whole robot's CM at take-off", 0.0),
    _parameter("y0", "m", "Vertical position (up) of the whole robot's CM at take-off", 0.0),
    _parameter("vx0", "m/s", "Horizontal velocity of the whole robot's CM at take-off (paper's V_X)", example.V0[0]),
    _parameter("vy0", "m/s", "Vertical velocity (up) of the whole robot's CM at take-off (paper's V_Y)", example.V0[1]),
    _parameter("gravity", "m/s2", "Gravitational acceleration, pointing in -y; must be >= 0", 9.81, min=0.0),
)

_INPUTS = (
    Variable(
        "u", "input", "continuous", "Real", "rad/s",
        "Joint rate d psi/dt, the control of (3); held constant over each communication step", 0.0,
    ),
)


def _output_starts() -> dict[str, float]:
    """Outputs at t = 0 for the default parameters and u = 0 (the plant's own formulas)."""
    p = {v.name: v.start for v in _PARAMETERS}
    body = Body(p["M"], p["L"], p["J_L"], p["m"], p["l"], p["J_l"])
    values = output_values_scalar(0.0, p["psi0"], p["theta0"], 0.0, body, p)
    return {name: float(value) for name, value in values.items()}


_S = _output_starts()

_OUTPUTS = (
    _output("psi", "rad", "Joint angle, leg relative to body, counterclockwise (0 straight, +-pi folded)", _S["psi"], min=-PI, max=PI),
    _output("theta", "rad", "Absolute angle of the body, counterclockwise, continuous (not wrapped)", _S["theta"]),
    _output("psi_dot", "rad/s", "Joint rate d psi/dt (equals the input u applied)", _S["psi_dot"]),
    _output("theta_dot", "rad/s", "Body rate d theta/dt = (P0 - (M2 + A2 cos psi) u)/(M1 + A1 cos psi) (3)", _S["theta_dot"]),
    _output(
        "angular_momentum", "kg.m2/s",
        "Angular momentum about the whole robot's CM from (1) with the current rates (check: equals P0)",
        _S["angular_momentum"],
    ),
    _output("inertia", "kg.m2", "Total moment of inertia about the whole robot's CM, M1 + A1 cos psi (8)", _S["inertia"], min=0.0),
    _output("x1", "rad", "Canonical coordinate x1 = psi - psi_r (6)", _S["x1"]),
    _output(
        "x2", "rad", "Canonical coordinate x2 = theta + w(psi) - (theta_r + w(psi_r)) (6), (7): rotation about the CM",
        _S["x2"],
    ),
    _output("cm_x", "m", "Horizontal position of the whole robot's CM (ballistic flight)", _S["cm_x"]),
    _output("cm_y", "m", "Vertical position (up) of the whole robot's CM (ballistic flight)", _S["cm_y"]),
    _output("joint_x", "m", "Horizontal position of the joint between body and leg", _S["joint_x"]),
    _output("joint_y", "m", "Vertical position of the joint between body and leg", _S["joint_y"]),
    _output("body_end_x", "m", "Horizontal position of the body's far end, 2 L from the joint through the body's CM", _S["body_end_x"]),
    _output("body_end_y", "m", "Vertical position of the body's far end, 2 L from the joint through the body's CM", _S["body_end_y"]),
    _output("leg_end_x", "m", "Horizontal position of the leg's far end, 2 l from the joint through the leg's CM", _S["leg_end_x"]),
    _output("leg_end_y", "m", "Vertical position of the leg's far end, 2 l from the joint through the leg's CM", _S["leg_end_y"]),
)

#: The plant's variables: parameters, then the input, then the outputs (FMI value references may follow this order).
PLANT_VARIABLES: tuple[Variable, ...] = _PARAMETERS + _INPUTS + _OUTPUTS

#: Outputs that depend on the input at the same instant (direct feedthrough): the rates (3) and the
#: angular momentum (1) use the ``u`` applied now; the posture and the geometry do not.
FEEDTHROUGH: dict[str, tuple[str, ...]] = {"psi_dot": ("u",), "theta_dot": ("u",), "angular_momentum": ("u",)}

#: The continuous states of (3) (for a model-exchange FMU: an integrator of the importer's integrates
#: them) and the outputs that are their derivatives: ``psi' = psi_dot = u``, ``theta' = theta_dot`` (3).
STATES: dict[str, str] = {"psi": "psi_dot", "theta": "theta_dot"}

#: The states each output depends on (with FEEDTHROUGH, its whole dependency in model exchange):
#: (1), (3), (6), (8) and the geometry follow from psi, theta; the ballistic CM from time alone.
STATE_DEPENDENCIES: dict[str, tuple[str, ...]] = {
    "psi": ("psi",), "theta": ("theta",), "psi_dot": (), "theta_dot": ("psi",), "angular_momentum": ("psi",),
    "inertia": ("psi",), "x1": ("psi",), "x2": ("psi", "theta"), "cm_x": (), "cm_y": (),
    "joint_x": ("psi", "theta"), "joint_y": ("psi", "theta"), "body_end_x": ("psi", "theta"),
    "body_end_y": ("psi", "theta"), "leg_end_x": ("psi", "theta"), "leg_end_y": ("psi", "theta"),
}

# The announced switches: a controller that knows when its command changes next (the law's schedule)
# tells the plant, so that the plant applies the change inside its own step and the coupled result
# does not depend on the communication grid (see plant.model.step).
_APPLY_SWITCH = Variable(
    "apply_switch", "parameter", "fixed", "Boolean", "1",
    "If true, apply the announced switches (inputs t_switch, u_after, t_switch_2, u_after_2, t_switch_3, "
    "u_after_3) inside the step that contains them (default); an unconnected one announces nothing",
    True,
)
#: (time input, rate input) of each announced change, in the order they must come
ANNOUNCED_CHANGES: tuple[tuple[str, str], ...] = (
    ("t_switch", "u_after"), ("t_switch_2", "u_after_2"), ("t_switch_3", "u_after_3"),
)
_FIRST_CHANGE = (
    Variable(
        "t_switch", "input", "continuous", "Real", "s",
        "Announced switch time (controller's t_next_switch); used only if apply_switch and t < t_switch < t + h",
        -math.inf,
    ),
    Variable(
        "u_after", "input", "continuous", "Real", "rad/s",
        "Joint rate from t_switch to the end of the step (controller's u_next); used only with apply_switch",
        0.0,
    ),
)
_LATER_CHANGES = (
    Variable(
        "t_switch_2", "input", "continuous", "Real", "s",
        "Second announced change time (controller's t_switch_2), >= t_switch; used only if apply_switch and "
        "t < t_switch_2 < t + h",
        -math.inf,
    ),
    Variable(
        "u_after_2", "input", "continuous", "Real", "rad/s",
        "Joint rate from t_switch_2 on (controller's u_after_2); used only with apply_switch",
        0.0,
    ),
    Variable(
        "t_switch_3", "input", "continuous", "Real", "s",
        "Third announced change time (controller's t_switch_3), >= t_switch_2; used only if apply_switch and "
        "t < t_switch_3 < t + h",
        -math.inf,
    ),
    Variable(
        "u_after_3", "input", "continuous", "Real", "rad/s",
        "Joint rate from t_switch_3 on (controller's u_after_3); used only with apply_switch",
        0.0,
    ),
)

#: Always true: tells a controller that psi, theta are the plant's state, not the 0 an importer starts
#: every input at when it exchanges nothing before the first step (fmpy.ssp).
_VALID = Variable(
    "valid", "output", "discrete", "Boolean", "1",
    "Always true: psi, theta are the plant's state (connect to the controller's measurement_valid; an importer "
    "that starts inputs at false without a start-up exchange passes false before its first exchange)",
    True,
)

#: The plant FMU's variables in value-reference order (the value reference is the index): the model's
#: parameters, ``apply_switch``, ``u``, the first announced change, the outputs, the second and third
#: announced changes, ``valid`` (each group added after the last, so that earlier value references stayed).
FMU_VARIABLES: tuple[Variable, ...] = (
    _PARAMETERS + (_APPLY_SWITCH,) + _INPUTS + _FIRST_CHANGE + _OUTPUTS + _LATER_CHANGES + (_VALID,)
)

_BY_NAME = {v.name: v for v in FMU_VARIABLES}


def variable(name: str) -> Variable:
    """The entry of :data:`FMU_VARIABLES` called ``name``; ``KeyError`` naming the allowed names otherwise."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"`name` = {name!r}: not a plant variable; allowed {', '.join(_BY_NAME)}") from None


def names(causality: str | None = None) -> tuple[str, ...]:
    """Names of all variables, or of those with the given causality, in table order."""
    if causality is not None and causality not in CAUSALITIES:
        raise ValueError(f"`causality` = {causality!r}: allowed {', '.join(CAUSALITIES)}")
    return tuple(v.name for v in PLANT_VARIABLES if causality is None or v.causality == causality)


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def variables_markdown(variables=PLANT_VARIABLES) -> str:
    """The table as a Markdown table (one row per variable), for the docs."""
    header = ("name", "causality", "variability", "type", "unit", "start", "min", "max", "description")
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(" --- " for _ in header) + "|"]
    for v in variables:
        cells = (
            f"`{v.name}`", v.causality, v.variability, v.type, v.unit,
            _cell(v.start), _cell(v.min), _cell(v.max), v.description.replace("|", "\\|"),
        )
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
