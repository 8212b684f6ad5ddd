"""Planar geometry of the two-link robot for pictures: ballistic CM and the points of both links.

Conventions (Fig. 1 of the paper; all angles counterclockwise, in rad; ``e(a) = (cos a, sin a)``):

* ``theta`` is the absolute angle of the body: the unit vector from the joint towards the body's CM
  (and on to the body's far end, the "head") is ``e(theta)``.
* ``psi`` is the joint angle of the leg relative to the body. The leg's axis, directed from the
  leg's far end (the "foot") towards the joint, is at absolute angle ``theta + psi``; the unit
  vector from the joint towards the leg's CM is therefore ``-e(theta + psi)``.
  So ``psi = 0`` is the straight (extended) posture, leg continuing the body beyond the joint, and
  ``psi = +-pi`` folds the leg onto the body (the paper's "holding the leg upon the body").
  With this choice the distance between the two link CMs is ``|L e(theta) + l e(theta + psi)|``,
  whose square ``L^2 + l^2 + 2 L l cos psi`` reproduces the total inertia ``M1 + A1 cos psi`` of (2)
  and the angular momentum (1) exactly (checked in the tests).
* Link CMs sit at ``L`` (body) and ``l`` (leg) from the joint, (Fig. 1). For drawing, each link is a
  segment from the joint through its CM to twice that distance: the body end is at ``2 L`` from
  the joint along ``e(theta)``, the leg end at ``2 l`` along ``-e(theta + psi)`` (a uniform rod with
  the joint at one end would have its CM at its middle).
* The joint follows from the CM condition ``(M r_body_cm + m r_leg_cm)/(M + m) = r_cm``:
  ``r_joint = r_cm - (M L e(theta) - m l e(theta + psi))/(M + m)``.
* The CM of the whole robot flies ballistically (no external torque, so (1) holds about it):
  ``x = x0 + vx0 t``, ``y = y0 + vy0 t - gravity t^2/2`` with ``t`` the time since take-off and ``y`` up.

Points are arrays of shape ``(2, ...)`` (x, y first); everything broadcasts.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from controller.body import Body

__all__ = ["BODY_DRAW_FACTOR", "LEG_DRAW_FACTOR", "LinkPoints", "ballistic_cm", "link_points", "pose"]

#: Drawn body segment length in units of ``L`` (joint -> body CM at ``L`` -> body end at ``2 L``).
BODY_DRAW_FACTOR = 2.0
#: Drawn leg segment length in units of ``l`` (joint -> leg CM at ``l`` -> leg end at ``2 l``).
LEG_DRAW_FACTOR = 2.0


class LinkPoints(NamedTuple):
    """Points of the robot in the plane (m), each an array ``[x, y]`` of shape ``(2, ...)``."""

    cm: np.ndarray  #: CM of the whole robot
    joint: np.ndarray  #: the joint between body and leg
    body_cm: np.ndarray  #: the body's CM, ``L`` from the joint
    leg_cm: np.ndarray  #: the leg's CM, ``l`` from the joint
    body_end: np.ndarray  #: far end of the drawn body, ``2 L`` from the joint
    leg_end: np.ndarray  #: far end of the drawn leg, ``2 l`` from the joint


def ballistic_cm(t, x0, y0, vx0, vy0, gravity):
    """CM of the whole robot in free flight: ``[x0 + vx0 t, y0 + vy0 t - gravity t^2 / 2]`` (m).

    ``t`` in s since take-off, ``(x0, y0)`` in m, ``(vx0, vy0)`` in m/s (the paper's ``V_X, V_Y``,
    III-B), ``gravity`` in m/s^2 pointing in ``-y``.
    """
    t = np.asarray(t, dtype=float)
    x = x0 + vx0 * t
    y = y0 + vy0 * t - 0.5 * gravity * t * t
    x, y = np.broadcast_arrays(x, y)
    return np.stack([x, y])


def link_points(cm, psi, theta, body: Body) -> LinkPoints:
    """Joint, link CMs and drawn link ends from the whole-robot CM ``cm = [x, y]`` and ``(psi, theta)``.

    See the module docstring for the conventions (``psi = 0`` straight, ``psi = +-pi`` folded).
    """
    psi = np.asarray(psi, dtype=float)
    theta = np.asarray(theta, dtype=float)
    cm = np.asarray(cm, dtype=float)
    shape = np.broadcast_shapes(cm.shape[1:], psi.shape, theta.shape)
    cm = cm[(slice(None),) + (None,) * (len(shape) - (cm.ndim - 1))]  # (2, ...) against ``shape``
    body_dir = np.stack([np.cos(theta), np.sin(theta)])  # joint -> body CM
    leg_axis = np.stack([np.cos(theta + psi), np.sin(theta + psi)])  # leg end -> joint
    leg_dir = -leg_axis  # joint -> leg CM
    total = body.M + body.m
    joint = cm - (body.M * body.L * body_dir + body.m * body.l * leg_dir) / total
    body_cm = joint + body.L * body_dir
    leg_cm = joint + body.l * leg_dir
    body_end = joint + (BODY_DRAW_FACTOR * body.L) * body_dir
    leg_end = joint + (LEG_DRAW_FACTOR * body.l) * leg_dir
    cm, joint, body_cm, leg_cm, body_end, leg_end = np.broadcast_arrays(
        cm, joint, body_cm, leg_cm, body_end, leg_end
    )
    return LinkPoints(cm=cm, joint=joint, body_cm=body_cm, leg_cm=leg_cm, body_end=body_end, leg_end=leg_end)


def pose(t, q, body: Body, *, x0, y0, vx0, vy0, gravity) -> LinkPoints:
    """All points at time ``t`` (s since take-off) for the posture ``q = (psi, theta)`` in ballistic flight."""
    cm = ballistic_cm(t, x0, y0, vx0, vy0, gravity)
    return link_points(cm, q[0], q[1], body)
