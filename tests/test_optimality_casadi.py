"""The closed-form law (section III) against an independent numerical optimum (CasADi + IPOPT).

The reference (:mod:`tests.reference_casadi`) solves the minimum-time problem (13) directly on the
original system (3) in ``(psi, theta)`` with ``|u| <= u_max`` and ``|psi| <= pi``; it uses neither the
canonical form (5)-(7) nor the switching lines (22)-(24) nor anything from ``controller``. Its arc
structure is read from a free-control direct solution, its T refined phase-wise with CVODES at
1e-12 tolerances (T good to ~1e-10, checked below by a second integrator, scipy's DOP853).

Tolerances: T to 1e-5 relative (the brief; the two agree to <1e-10 in practice, worst 8e-11);
switching times to 1e-8 s (1e-6 s around singular arcs); the refined arc durations reproduce the
target through DOP853 to 1e-8 rad.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from controller import DIVER, Body, solve

from run_shared import value_once_per_run
from tests.reference_casadi import inertia_constants, min_time, simulate_profile

pytestmark = pytest.mark.slow


def reference(body, P0, u_max, q0, q_target, **options):
    """:func:`min_time` once per problem in the run (tests/run_shared.py): the paper's example and the
    first shift are each asked by two tests, which may run on two xdist workers."""
    return value_once_per_run(("min_time", body, P0, u_max, q0, q_target, sorted(options.items())),
                              lambda: min_time(body, P0, u_max, q0, q_target, **options))


PI = math.pi
#: T agreement closed form vs CasADi (relative), from the brief; observed ~1e-10.
T_RTOL = 1e-5
#: switching-time agreement (s). Regular arcs: CasADi's durations are good to ~1e-11 s (observed
#: 3e-11). Around a singular arc IPOPT's barrier leaves ~1e-6 rad of slack at the weakly active fold
#: bound (see below), which moves the switches by ~3e-7 s (observed) while T moves at second order.
T_SWITCH_ATOL = 1e-8
T_SWITCH_ATOL_SINGULAR = 1e-6
#: arcs shorter than this fraction of T are not counted in a structure (CasADi keeps a bounded
#: duration a hair above 0; the closed form drops arcs <= 1e-12 s).
ARC_RTOL = 1e-7

STRUCTURE_OF_CASE = {"A": "+-", "B": "-+", "A-singular": "+0-", "B-singular": "-0+"}

OTHER = Body(M=10.0, L=0.3, J_L=0.2, m=5.0, l=0.4, J_l=0.1)


@dataclass(frozen=True)
class Case:
    id: str
    body: Body
    P0: float
    u_max: float
    q0: tuple
    q_r: tuple  # as given to the controller (unshifted)
    structure: str  # what the case was designed to exercise ("tie": both +- and -+ are optimal)
    k_shift: int = 0


def _back(body, P0, q, legs):
    """Integrate (3) backwards in time with DOP853 along ``legs = [(u, duration), ...]``."""
    M1, A1, M2, A2 = inertia_constants(body)
    y = np.asarray(q, dtype=float)
    for u, d in legs:
        def rhs(_t, z, u=u):
            c = math.cos(z[0])
            return [-u, -(P0 - (M2 + A2 * c) * u) / (M1 + A1 * c)]

        y = solve_ivp(rhs, (0.0, d), y, method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
    return float(y[0]), float(y[1])


#: A state reached from q_r by going back 0.3 s with u = -5 then 1 ms with u = +5: from it the
#: extremal "+5 for 1 ms, -5 for 0.3 s" is optimal (case A, its switch point lies on line I),
#: so T = 0.301 s exactly, known independently of both solvers.
Q_EXACT = _back(DIVER, 170.0, (0.0, 2.0), [(-5.0, 0.3), (5.0, 0.001)])

CASES = [
    # the paper's example, on Theorem 1-3's boundary x1(0) = 0 = -2 psi_r: T_A = T_B
    Case("diver-paper", DIVER, 170.0, 5.0, (0.0, PI / 2), (0.0, 7 * PI / 2), "tie"),
    Case("A", DIVER, 170.0, 5.0, (1.0, 0.0), (0.0, 2.0), "+-"),
    Case("B", DIVER, 170.0, 5.0, (-1.0, 0.0), (0.0, 2.0), "-+"),
    # one more somersault than the paper's example: the switch would lie beyond the fold
    Case("A-singular", DIVER, 170.0, 5.0, (0.5, PI / 2), (0.0, 11 * PI / 2), "+0-"),
    Case("B-singular", DIVER, 170.0, 5.0, (-0.5, PI / 2), (0.0, 11 * PI / 2), "-0+"),
    # psi_r = 0.8: Theorem 1-3's boundary at x1(0) = -1.6, i.e. psi0 = -0.8; 0.1 rad either side
    Case("psi_r>0 right of boundary", DIVER, 170.0, 5.0, (-0.7, 0.0), (0.8, 3.0), "+-"),
    Case("psi_r>0 left of boundary", DIVER, 170.0, 5.0, (-0.9, 0.0), (0.8, 3.0), "-+"),
    # psi_r = -0.7: boundary at x1(0) = 1.4, i.e. psi0 = 0.7
    Case("psi_r<0 right of boundary", DIVER, 170.0, 5.0, (0.8, 0.0), (-0.7, 3.0), "+-"),
    Case("psi_r<0 left of boundary", DIVER, 170.0, 5.0, (0.6, 0.0), (-0.7, 3.0), "-+"),
    # singular arcs at psi = +-pi (x1 = +-pi - psi_r) with psi_r != 0
    Case("psi_r>0 A-singular", DIVER, 170.0, 5.0, (-0.5, 0.0), (0.8, 3.0 + 4 * PI), "+0-"),
    Case("psi_r>0 B-singular", DIVER, 170.0, 5.0, (-2.0, 0.0), (0.8, 3.0 + 4 * PI), "-0+"),
    # P0 < 0: theta must decrease
    Case("P0<0 +-", DIVER, -170.0, 5.0, (1.0, 0.0), (0.0, -2.0), "+-"),
    Case("P0<0 -+", DIVER, -170.0, 5.0, (-1.0, 0.0), (0.0, -2.0), "-+"),
    Case("P0<0 singular", DIVER, -170.0, 5.0, (0.5, -PI / 2), (0.0, -11 * PI / 2), "+0-"),
    # targets above the switching lines: theta_r needs a 2 k pi shift (k = 1, 2, and -1 for P0 < 0)
    Case("shift k=1", DIVER, 170.0, 5.0, (0.3, 0.0), (0.0, -0.5), "+-", k_shift=1),
    Case("shift k=2", DIVER, 170.0, 5.0, (0.3, 0.0), (0.0, -0.5 - 2 * PI), "+-", k_shift=2),
    Case("shift k=-1, P0<0", DIVER, -170.0, 5.0, (-0.3, 0.0), (0.0, 0.5), "-+", k_shift=-1),
    # another body, smaller momentum and joint speed
    Case("other body", OTHER, 3.0, 4.0, (0.4, 0.0), (-0.2, 3.0), "+-"),
    # a first arc of only 1 ms (finer than the free grid: its structure is read as '-')
    Case("1 ms first arc", DIVER, 170.0, 5.0, Q_EXACT, (0.0, 2.0), "+-"),
]


def _structure(durations_and_u, T):
    """Arc sequence from ``[(duration, u), ...]``, dropping arcs shorter than ARC_RTOL * T."""
    return "".join("+" if u > 0 else "-" if u < 0 else "0" for d, u in durations_and_u if d > ARC_RTOL * T)


def _closed_form_structure(sol):
    return _structure([(a.t_end - a.t_start, a.u) for a in sol.arcs], sol.T)


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_closed_form_is_the_numerical_optimum(case):
    sol = solve(case.body, case.P0, case.u_max, case.q0, case.q_r)
    assert sol.k_shift == case.k_shift
    assert sol.q_target[1] == pytest.approx(case.q_r[1] + 2 * PI * case.k_shift, abs=1e-12)

    ref = reference(case.body, case.P0, case.u_max, case.q0, sol.q_target)
    assert ref.converged, ref.candidates
    # the reference hits the target; checked with a second integrator (DOP853, not CVODES)
    end = simulate_profile(case.body, case.P0, case.q0, ref.structure, ref.durations, case.u_max)
    np.testing.assert_allclose(end, sol.q_target, rtol=0, atol=1e-8)

    # the optimal time
    assert sol.T == pytest.approx(ref.T, rel=T_RTOL)
    # the free direct solution (N = 200, piecewise-constant u) is O(h) close to it
    assert ref.T_free == pytest.approx(ref.T, rel=1e-4)

    # the structure: closed form == CasADi, and the case label says the same
    cf = _closed_form_structure(sol)
    assert cf == STRUCTURE_OF_CASE[sol.case]
    if case.structure == "tie":
        # both first directions are optimal (Theorem 1-3): CasADi finds them equally fast
        assert ref.candidates["+-"] == pytest.approx(ref.candidates["-+"], rel=1e-9)
        assert cf in ("+-", "-+") and ref.structure in ("+-", "-+")
    else:
        assert ref.structure == case.structure  # the case covers what it claims
        assert cf == ref.structure
        if case.id != "1 ms first arc":  # that arc is shorter than the free grid's 1.5 ms
            assert ref.structure_free == ref.structure

    # the switching instants
    ref_switches = np.cumsum(ref.durations)[:-1]
    if case.structure != "tie":
        atol = T_SWITCH_ATOL_SINGULAR if "0" in ref.structure else T_SWITCH_ATOL
        np.testing.assert_allclose(sol.switch_times, ref_switches, rtol=0, atol=atol)

    # Theorem 1-2: the singular arc sits at the fold psi = +-pi, found by CasADi as an active bound.
    # The bound is only weakly active (the turn rate is stationary at the fold, (46), so T depends
    # on the distance to it at second order) and IPOPT's barrier leaves ~1e-6 rad of slack.
    if "0" in ref.structure:
        d1 = ref.durations[0]
        psi_fold = case.q0[0] + (case.u_max if ref.structure[0] == "+" else -case.u_max) * d1
        assert abs(psi_fold) == pytest.approx(PI, abs=1e-5)
        assert sol.switch_states[0][0] == pytest.approx(math.copysign(PI, psi_fold), abs=1e-12)


def test_paper_example_values():
    """Section III-B: t2 = 0.5939 s, T = 1.1878 s (printed to 4 decimals)."""
    sol = solve(DIVER, 170.0, 5.0, (0.0, PI / 2), (0.0, 7 * PI / 2))
    ref = reference(DIVER, 170.0, 5.0, (0.0, PI / 2), (0.0, 7 * PI / 2))
    assert sol.case == "B"  # the paper's choice on the tie
    for T in (sol.T, ref.T):
        assert T == pytest.approx(1.1878, abs=5e-5)
    assert sol.switch_times[0] == pytest.approx(0.5939, abs=5e-5)
    assert ref.durations[0] == pytest.approx(0.5939, abs=5e-5)


def test_exact_time_by_construction():
    """From Q_EXACT the optimum is +5 for 1 ms then -5 for 0.3 s: T = 0.301 s by construction."""
    sol = solve(DIVER, 170.0, 5.0, Q_EXACT, (0.0, 2.0))
    assert sol.T == pytest.approx(0.301, rel=1e-9)  # DOP853 at 1e-13 built Q_EXACT
    np.testing.assert_allclose(sol.switch_times, [0.001], rtol=0, atol=1e-9)
    ref = min_time(DIVER, 170.0, 5.0, Q_EXACT, (0.0, 2.0), structure_hint="+-")
    assert ref.T == pytest.approx(0.301, rel=1e-8)


def test_shift_is_the_cheapest_feasible():
    """``target='nearest'`` shifts theta_r by 2 pi k_shift: CasADi cannot reach the unshifted
    target, and the next shift costs more time (x2 rises monotonically, (8), so it is infeasible
    to go backwards; k + 1 asks one more somersault)."""
    q0, q_r = (0.3, 0.0), (0.0, -0.5)
    sol = solve(DIVER, 170.0, 5.0, q0, q_r)
    assert sol.k_shift == 1
    unshifted = min_time(DIVER, 170.0, 5.0, q0, q_r)
    assert not unshifted.converged
    T_k = reference(DIVER, 170.0, 5.0, q0, sol.q_target)
    T_k1 = min_time(DIVER, 170.0, 5.0, q0, (q_r[0], q_r[1] + 2 * PI * (sol.k_shift + 1)))
    assert T_k.converged and T_k1.converged
    assert T_k.T < T_k1.T - 0.1  # one more turn costs ~0.5 s
    assert sol.T == pytest.approx(T_k.T, rel=T_RTOL)


#: Remark 1: a joint limit |psi| <= pi - a. The law with ``fold_margin = a`` rides u = 0 on
#: psi = +-(pi - a); CasADi solves the joint-limited problem (bound pi - a instead of the fold).
FOLD_CASES = [
    # singular already without the limit; the limit moves the singular line
    ("a=0.3 A-singular", 0.3, (0.5, PI / 2), (0.0, 11 * PI / 2), "+0-"),
    ("a=0.3 B-singular", 0.3, (-0.5, PI / 2), (0.0, 11 * PI / 2), "-0+"),
    # regular without the limit (switch at psi = 2.42 > pi - 1), singular with it
    ("a=1 limit makes it singular", 1.0, (0.3, 0.0), (0.0, 6.0), "+0-"),
    # the switch (psi = 0.95) stays inside the limit: the limit changes nothing
    ("a=1 limit inactive", 1.0, (1.0, 0.0), (0.0, 2.0), "+-"),
]


@pytest.mark.parametrize("a, q0, q_r, structure", [c[1:] for c in FOLD_CASES], ids=[c[0] for c in FOLD_CASES])
def test_remark1_law_is_optimal_under_the_joint_limit(a, q0, q_r, structure):
    """Remark 1's law is time-optimal for the joint-limited problem (not only a heuristic)."""
    sol = solve(DIVER, 170.0, 5.0, q0, q_r, fold_margin=a)
    ref = min_time(DIVER, 170.0, 5.0, q0, sol.q_target, psi_max=PI - a)
    assert ref.converged, ref.candidates
    assert sol.T == pytest.approx(ref.T, rel=T_RTOL)
    assert _closed_form_structure(sol) == ref.structure == ref.structure_free == structure
    if "0" in structure:
        assert abs(sol.switch_states[0][0]) == pytest.approx(PI - a, abs=1e-12)
        # the limit costs time against the fold-limited optimum (Theorem 1 with a = 0)
        assert sol.T > solve(DIVER, 170.0, 5.0, q0, q_r).T
