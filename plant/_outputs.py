"""The output formulas, shared by the table (start values) and :func:`plant.model.outputs`."""
from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from controller.body import Body

from . import dynamics, geometry

TWO_PI = 2.0 * math.pi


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


def _F_scalar(inertia, phi: float) -> float:
    """``Inertia.F`` for one float (same formula: continuous primitive of 1/(M1 + A1 cos), (7), (9)-(10))."""
    half = 0.5 * phi
    angle = math.atan2(inertia.ratio * math.sin(half), math.cos(half)) + TWO_PI * round(half / TWO_PI)
    return (2.0 / inertia.root) * angle


def _w_scalar(inertia, psi: float) -> float:
    """``Inertia.w`` for one float, (7)."""
    if inertia.A1 == 0.0:
        return (inertia.M2 / inertia.M1) * psi
    k = inertia.A2 / inertia.A1
    return k * psi + (inertia.M2 - inertia.M1 * k) * _F_scalar(inertia, psi)


def output_values_scalar(t: float, psi: float, theta: float, u: float, body: Body, params) -> dict[str, float]:
    """:func:`output_values` for floats, in plain ``math`` (the FMU's per-step path); same formulas."""
    inertia = body.inertia
    cos_psi = math.cos(psi)
    total = inertia.M1 + inertia.A1 * cos_psi
    coupling = inertia.M2 + inertia.A2 * cos_psi
    rate = (params["P0"] - coupling * u) / total  # (3)
    psi_r = params["psi_r"]
    x2 = theta + _w_scalar(inertia, psi) - (params["theta_r"] + _w_scalar(inertia, psi_r))  # (6)
    cm_x = params["x0"] + params["vx0"] * t
    cm_y = params["y0"] + params["vy0"] * t - 0.5 * params["gravity"] * t * t
    bx, by = math.cos(theta), math.sin(theta)  # joint -> body CM
    lx, ly = -math.cos(theta + psi), -math.sin(theta + psi)  # joint -> leg CM
    mass = body.M + body.m
    joint_x = cm_x - (body.M * body.L * bx + body.m * body.l * lx) / mass
    joint_y = cm_y - (body.M * body.L * by + body.m * body.l * ly) / mass
    body_reach = geometry.BODY_DRAW_FACTOR * body.L
    leg_reach = geometry.LEG_DRAW_FACTOR * body.l
    return {
        "psi": psi,
        "theta": theta,
        "psi_dot": u,
        "theta_dot": rate,
        "angular_momentum": total * rate + coupling * u,  # (1)
        "inertia": total,  # (8)
        "x1": psi - psi_r,
        "x2": x2,
        "cm_x": cm_x,
        "cm_y": cm_y,
        "joint_x": joint_x,
        "joint_y": joint_y,
        "body_end_x": joint_x + body_reach * bx,
        "body_end_y": joint_y + body_reach * by,
        "leg_end_x": joint_x + leg_reach * lx,
        "leg_end_y": joint_y + leg_reach * ly,
    }
