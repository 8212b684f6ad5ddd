"""The acrobat system: the controller FMU and the plant FMU coupled, as :mod:`cosim` runs it and
``acrobat.ssp`` stores it.

One source of the pair's wiring (:data:`CONNECTIONS`, which the controller's documentation page,
the cross-check files and :func:`acrobat_system` all use), of the parameter values each FMU gets
from a problem (:func:`acrobat_system`), and of the automatic stop time
(:func:`default_stop_time`). The build writes the system file from these
(:func:`build_scripts.build.write_system_ssp`); the application (``acrobat simulate``) runs the
same system. A problem here is any record with the fields of :class:`PairSetup` (an
``acrobat.problem.Problem`` has them all): this layer reads it and imports no application.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from controller import Body, Solution, example

__all__ = ["MEASUREMENT", "VALID", "COMMAND", "ANNOUNCED", "CONNECTIONS", "pair_connections", "PairSetup",
           "DIVER_SETUP", "acrobat_system", "default_stop_time"]

#: plant output -> controller input: the measured posture
MEASUREMENT = (
    ("plant", "psi", "controller", "psi"),
    ("plant", "theta", "controller", "theta"),
)
#: the plant's always-true ``valid``: an importer that starts every input at false and exchanges
#: nothing before its first step (fmpy.ssp) shows the controller that psi, theta are no measurement yet
VALID = (("plant", "valid", "controller", "measurement_valid"),)
#: controller output -> plant input: the joint-rate command
COMMAND = (("controller", "u", "plant", "u"),)
#: the next three changes of u (at most: switch, switch, arrival), applied by the plant inside its step
ANNOUNCED = (
    ("controller", "t_next_switch", "plant", "t_switch"),
    ("controller", "u_next", "plant", "u_after"),
    ("controller", "t_switch_2", "plant", "t_switch_2"),
    ("controller", "u_after_2", "plant", "u_after_2"),
    ("controller", "t_switch_3", "plant", "t_switch_3"),
    ("controller", "u_after_3", "plant", "u_after_3"),
)
#: the wiring of acrobat.ssp (``from instance, output, to instance, input``), in the order documented
CONNECTIONS = MEASUREMENT + VALID + COMMAND + ANNOUNCED

BODY_NAMES = ("M", "L", "J_L", "m", "l", "J_l")


def pair_connections(announce_switch: bool) -> tuple[tuple[str, str, str, str], ...]:
    """The pair's connections in the order a system lists them: the measured posture and the
    command; with ``announce_switch`` also the announced changes and ``valid`` (all of
    :data:`CONNECTIONS`)."""
    return MEASUREMENT + COMMAND + (ANNOUNCED + VALID if announce_switch else ())


@dataclass(frozen=True)
class PairSetup:
    """What the system of the pair is made from: the controller's model (the body, ``P0`` and
    ``u_max`` of (1), (13), the postures ``q0``, ``q_r`` of (6), the ``target`` rule, Remark 1's
    ``fold_margin``), the plant's (``plant_body`` when it differs, the CM's take-off velocity
    ``v0``), the start time, the controller's mode and its robustness options.
    ``acrobat.problem.Problem`` extends it with how to simulate (step, stop time, master)."""

    body: Body
    P0: float
    u_max: float
    q0: tuple[float, float]
    q_r: tuple[float, float]
    v0: tuple[float, float] = (0.0, 0.0)
    target: str = "nearest"
    fold_margin: float = 0.0
    #: the plant FMU's body when it differs from the controller's, else None
    plant_body: Body | None = None
    start_time: float = 0.0
    #: "schedule" or "feedback" (the controller's ``feedback`` parameter)
    mode: str = "schedule"
    #: the controller FMU's robust_margin, robust_settle and sensor noise
    robust_margin: float = 0.0
    robust_settle: bool = False
    noise_std: float = 0.0
    noise_seed: int = 0
    noise_period: float = 1e-3


#: the paper's diver (:mod:`controller.example`), what ``acrobat.ssp`` binds when the build is given no problem
DIVER_SETUP = PairSetup(body=example.BODY, P0=example.P0, u_max=example.U_MAX, q0=example.Q0, q_r=example.Q_R,
                        v0=example.V0)


def default_stop_time(solution: Solution, start_time: float = 0.0) -> float:
    """The closed-form T plus 25 %, at least T + 0.1 s, rounded up to 0.1 s."""
    T = solution.T
    return start_time + math.ceil(max(1.25 * T, T + 0.1) * 10.0) / 10.0


def _body_values(body) -> dict[str, float]:
    return {name: float(getattr(body, name)) for name in BODY_NAMES}


def acrobat_system(problem, fmus: dict[str, Path], *, mode: str | None = None,
                   plant_P0: float | None = None, announce_switch: bool = False,
                   controller_parameters: dict | None = None):
    """The :class:`cosim.System` of the two FMUs for ``problem`` (a :class:`PairSetup`, such as an
    ``acrobat.problem.Problem``).

    Connections (:func:`pair_connections`): plant ``psi, theta`` -> controller ``psi, theta`` (the
    measured posture) and controller ``u`` -> plant ``u``. With ``announce_switch`` the plant also
    takes the announced switches (``t_next_switch, u_next`` -> ``t_switch, u_after`` and the two
    after them) and applies them inside its own step, which makes even a fixed-step run
    grid-independent, and the plant's ``valid`` reaches the controller's ``measurement_valid``
    (see the controller FMU's docstring: a master without a start-up exchange). ``plant_P0`` gives
    the plant another angular momentum than the controller's (a mismatch study);
    ``problem.plant_body`` another body. ``controller_parameters`` override the controller FMU's
    parameter values by name.
    """
    from cosim import Component, Connection, System  # noqa: PLC0415  (fmpy's import only when a system is made)

    mode = mode or problem.mode
    plant_body = problem.plant_body or problem.body
    controller = Component("controller", fmus["AcrobatController"], {
        **_body_values(problem.body),
        "P0": problem.P0, "u_max": problem.u_max, "psi_r": problem.q_r[0], "theta_r": problem.q_r[1],
        "fold_margin": problem.fold_margin, "feedback": mode == "feedback",
        "target_modulo": problem.target == "modulo",
        "robust_margin": problem.robust_margin, "robust_settle": problem.robust_settle,
        "noise_std": problem.noise_std, "noise_seed": problem.noise_seed, "noise_period": problem.noise_period,
        **(controller_parameters or {}),
    })
    plant = Component("plant", fmus["AcrobatPlant"], {
        **_body_values(plant_body),
        "P0": problem.P0 if plant_P0 is None else float(plant_P0),
        "psi0": problem.q0[0], "theta0": problem.q0[1],
        "psi_r": problem.q_r[0], "theta_r": problem.q_r[1],
        "vx0": problem.v0[0], "vy0": problem.v0[1],
        "apply_switch": bool(announce_switch),
    })
    connections = tuple(Connection(*c) for c in pair_connections(announce_switch))
    return System(tuple([controller, plant]), connections, name="acrobat")
