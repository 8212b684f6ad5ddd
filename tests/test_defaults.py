"""Every default that is the paper's diver (III-B) comes from one place, :mod:`controller.example`:
the controller FMU's parameter table, the plant's variable table (the C plant's is generated from
it), the problem file's diver and the build's system file."""
from __future__ import annotations

import dataclasses

from fmu_fixtures import slave_modules

import plant
from acrobat.problem import diver_problem
from build_scripts.system import DIVER_SETUP, PairSetup
from controller import example

BODY = ("M", "L", "J_L", "m", "l", "J_l")


def _diver_values() -> dict[str, float]:
    b = example.BODY
    return {**{n: getattr(b, n) for n in BODY}, "P0": example.P0, "psi_r": example.Q_R[0], "theta_r": example.Q_R[1]}


def test_the_paper_numbers():
    """Section III-B: M = 30, L = 0.75, J_L = 5, m = 25, l = 0.8, J_l = 4.5, P0 = 170, u_m = 5,
    q0 = (0, pi/2), q_r = (0, 7 pi/2), (V_X, V_Y) = (1.5, 1.8)."""
    import math

    b = example.BODY
    assert (b.M, b.L, b.J_L, b.m, b.l, b.J_l) == (30.0, 0.75, 5.0, 25.0, 0.8, 4.5)
    assert (example.P0, example.U_MAX, example.V0) == (170.0, 5.0, (1.5, 1.8))
    assert example.Q0 == (0.0, math.pi / 2) and example.Q_R == (0.0, 7 * math.pi / 2)


def test_plant_table_defaults():
    starts = {v.name: v.start for v in plant.FMU_VARIABLES}
    assert {n: starts[n] for n in _diver_values()} == _diver_values()
    assert (starts["psi0"], starts["theta0"]) == example.Q0 and (starts["vx0"], starts["vy0"]) == example.V0


def test_controller_fmu_table_defaults():
    table = slave_modules()["acrobat_controller_fmu"]._VARIABLES
    starts = {v.name: v.start for v in table}
    assert {n: starts[n] for n in _diver_values()} == _diver_values()
    assert starts["u_max"] == example.U_MAX
    assert (starts["psi"], starts["theta"]) == example.Q0  # the measured posture before any exchange: the take-off


def test_problem_diver_and_the_system_files_diver_agree():
    """The build writes acrobat.ssp from DIVER_SETUP (it imports no application); ``acrobat`` runs
    diver_problem(): the same values in every field the system is made from."""
    problem = diver_problem()
    for field in dataclasses.fields(PairSetup):
        assert getattr(problem, field.name) == getattr(DIVER_SETUP, field.name), field.name
