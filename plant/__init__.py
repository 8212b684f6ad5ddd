"""The plant: the two-link body's constraint dynamics (3) as a Modelica-style model (Mita, Hyon, Nam 2001).

Pure numerics (numpy/scipy). One table of variables (:data:`PLANT_VARIABLES`) from which the plant
FMU and the docs are generated; the exact flow for a constant joint rate; the right-hand side of
(3) for a numerical integrator; the angular momentum (1) and total inertia (8) as checks; the
planar geometry (ballistic CM, joint and link ends) for pictures.
"""
from .dynamics import angular_momentum, canonical, coupling, flow, flow_scalar, rhs, theta_dot, total_inertia
from .geometry import BODY_DRAW_FACTOR, LEG_DRAW_FACTOR, LinkPoints, ballistic_cm, link_points, pose
from .model import announced_changes, body_from, check_parameters, default_parameters, initial_state, outputs, step
from .variables import (
    ANNOUNCED_CHANGES,
    FEEDTHROUGH,
    FMU_VARIABLES,
    STATE_DEPENDENCIES,
    STATES,
    PLANT_VARIABLES,
    UNIT_DEFINITIONS,
    Variable,
    names,
    variable,
    variables_markdown,
)

__all__ = [
    "PLANT_VARIABLES",
    "FMU_VARIABLES",
    "ANNOUNCED_CHANGES",
    "FEEDTHROUGH",
    "STATES",
    "STATE_DEPENDENCIES",
    "UNIT_DEFINITIONS",
    "Variable",
    "variable",
    "names",
    "variables_markdown",
    "rhs",
    "flow",
    "flow_scalar",
    "theta_dot",
    "total_inertia",
    "coupling",
    "angular_momentum",
    "canonical",
    "BODY_DRAW_FACTOR",
    "LEG_DRAW_FACTOR",
    "LinkPoints",
    "ballistic_cm",
    "link_points",
    "pose",
    "default_parameters",
    "check_parameters",
    "body_from",
    "initial_state",
    "outputs",
    "announced_changes",
    "step",
]
