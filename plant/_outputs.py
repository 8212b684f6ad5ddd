"""The output formulas, shared by the table (start values) and :func:`plant.model.outputs`."""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from controller.body import Body

from . import dynamics, geometry


def output_values(t, q, u, body: Body, params: Mapping[str, float]) -> dict[str, np.ndarray]:
    """Every plant output by name: rates (3), angular momentum (1), inertia (8), canonical (6), geometry."""
    psi = np.asarray(q[0], dtype=float)
    theta = np.asarray(q[1], dtype=float)
    u = np.asarray(u, dtype=float)
    rate = dynamics.theta_dot(psi, u, body, params["P0"])
    x1, x2 = dynamics.canonical((psi, theta), (params["psi_r"], params["theta_r"]), body)
    points = geometry.pose(
        t, (psi, theta), body,
        x0=params["x0"], y0=params["y0"], vx0=params["vx0"], vy0=params["vy0"], gravity=params["gravity"],
    )
    return {
        "psi": psi,
        "theta": theta,
        "psi_dot": u,
        "theta_dot": rate,
        "angular_momentum": dynamics.angular_momentum((psi, theta), (u, rate), body),
        "inertia": dynamics.total_inertia(psi, body),
        "x1": x1,
        "x2": x2,
        "cm_x": points.cm[0],
        "cm_y": points.cm[1],
        "joint_x": points.joint[0],
        "joint_y": points.joint[1],
        "body_end_x": points.body_end[0],
        "body_end_y": points.body_end[1],
        "leg_end_x": points.leg_end[0],
        "leg_end_y": points.leg_end[1],
    }
