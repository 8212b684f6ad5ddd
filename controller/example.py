"""The paper's example (section III-B), the one source of every default that is the diver's.

The controller FMU's parameter table, the plant's variable table (and the C plant's, generated
from it), the problem file's :func:`acrobat.problem.diver_problem` and the build's ``acrobat.ssp``
all take these numbers from here: the diver :data:`BODY` (Fig. 1, (2)), the conserved angular
momentum ``P0`` of (1), the joint-rate bound ``u_m`` of (13), the take-off posture ``q0`` and the
target ``q_r`` of (6) (one and a half turns, ``theta_r = 7 pi/2``), and the CM's take-off velocity
``(V_X, V_Y)`` of the ballistic flight (the plant's; the law does not use it).
"""
from __future__ import annotations

import math

from .body import DIVER

__all__ = ["BODY", "P0", "U_MAX", "Q0", "Q_R", "V0"]

#: the diver: body (trunk) ``M, L, J_L`` and leg ``m, l, J_l``
BODY = DIVER
#: kg m^2/s, angular momentum about the whole robot's CM, conserved (1)
P0 = 170.0
#: rad/s, the control constraint |u| <= u_m (13)
U_MAX = 5.0
#: rad, take-off posture (psi0, theta0): legs straight, body upright
Q0 = (0.0, math.pi / 2)
#: rad, target posture (psi_r, theta_r) of (6): legs straight after one and a half turns
Q_R = (0.0, 7 * math.pi / 2)
#: m/s, the CM's take-off velocity (V_X, V_Y)
V0 = (1.5, 1.8)
