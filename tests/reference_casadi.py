"""An independent numerical minimum-time solver for the acrobat (3), used to check the closed form.

Nothing here uses the paper's closed form (the canonical coordinates (6), ``w`` (7), ``g`` (23) or the
switching lines (22)/(24)), nor anything from ``controller/``: the inertia constants (2) are recomputed
from the body parameters, the dynamics are eq. (3) written out, and every trajectory is obtained by
numerical integration (RK4 inside the direct method, CVODES at 1e-12 tolerances in the refinement).

Problem (13) on the original system (3), ``q = (psi, theta)``::

    minimise T   s.t.  psi' = u,
                       theta' = (P0 - (M2 + A2 cos psi) u) / (M1 + A1 cos psi),            (3)
                       |u| <= u_max,  -pi <= psi(t) <= pi  (the joint cannot pass the fold),
                       q(0) = q0,  q(T) = q_target.

Two stages:

1. **Free-control direct multiple shooting** (time scaled ``t = T tau``, ``N`` intervals, ``u``
   piecewise constant, RK4 substeps, ``T`` free), started from both a "leg up first" and a "leg
   down first" guess, the smaller ``T`` kept. The arc *structure* is read from the sign pattern of
   its ``u`` (``+``: ``u ~ +u_max``, ``-``: ``u ~ -u_max``, ``0``: ``u ~ 0`` at the fold
   ``|psi| = pi``), independently of the theory (Theorem 1 predicts ``+-``, ``-+``, ``+0-``, ``-0+``).
2. **Phase-wise refinement**: for each candidate structure (the free one and the superset
   structures ``+0-``, ``-0+``, ``+-``, ``-+``) the phase durations (each >= 0) are optimised with
   ``u`` fixed per phase (``+u_max``, ``-u_max`` or ``0``) and each phase integrated exactly by
   CVODES (abstol = reltol = 1e-12); the fold bound is imposed at the phase ends (``psi`` is
   monotone or constant in each phase, so that is the whole path). The least ``T`` over the
   structures that converge is returned; zero-length phases are dropped from its label.

Deterministic: fixed initial guesses (a crude ``T`` estimate from the inertia bounds, never from the
closed form), IPOPT with fixed options. Each problem is built once per process with the body,
``P0``, the ends, ``u_max`` and the fold as CasADi parameters and solved again for every case:
the 25 solves of tests/test_optimality_casadi.py gave bit-identical results to building each
problem anew (every ``T``, duration, candidate and free ``u`` compared) in 20.6 s of CPU instead of
32.6 s.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

__all__ = ["RefResult", "min_time", "inertia_constants", "simulate_profile"]

PI = math.pi

#: IPOPT options shared by both stages (quiet, deterministic).
_IPOPT_QUIET = {"print_level": 0, "sb": "yes"}


def inertia_constants(body) -> tuple[float, float, float, float]:
    """``(M1, A1, M2, A2)`` from the body parameters by eq. (2), recomputed here (not from ``controller``).

    ``body`` is a mapping with keys ``M, L, J_L, m, l, J_l`` or any object with those attributes.
    """
    get = (lambda k: float(body[k])) if isinstance(body, dict) else (lambda k: float(getattr(body, k)))
    M, L, J_L, m, l, J_l = (get(k) for k in ("M", "L", "J_L", "m", "l", "J_l"))
    mu = m * M / (m + M)
    A2 = mu * l * L
    return J_L + J_l + mu * (L**2 + l**2), 2.0 * A2, J_l + mu * l**2, A2


def _rhs():
    """Eq. (3) as a CasADi function ``f(x=(psi, theta), u, c=(M1, A1, M2, A2, P0)) -> x'``."""
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u")
    c = ca.SX.sym("c", 5)
    M1, A1, M2, A2, P0 = (c[i] for i in range(5))
    psi = x[0]
    dtheta = (P0 - (M2 + A2 * ca.cos(psi)) * u) / (M1 + A1 * ca.cos(psi))
    return ca.Function("f", [x, u, c], [ca.vertcat(u, dtheta)])


@dataclass(frozen=True)
class RefResult:
    """What :func:`min_time` found.

    ``T``: the minimum time (refined); ``structure``: the arc sequence of the refined optimum
    (``'+-'``, ``'-+'``, ``'+0-'``, ``'-0+'``, or ``'+'``/``'-'`` for a single arc);
    ``u_profile``/``t_grid``: the free direct solution (``N`` values, ``N+1`` nodes);
    ``structure_free``/``T_free``: read from / reached by the free direct solution;
    ``durations``: the refined phase durations (s), one per letter of ``structure``;
    ``candidates``: ``{structure tried: T or None if it did not converge}``;
    ``converged``: the refinement converged and its terminal error is below 1e-8.
    """

    T: float
    u_profile: np.ndarray
    t_grid: np.ndarray
    structure: str
    converged: bool
    structure_free: str = ""
    T_free: float = float("nan")
    durations: tuple = ()
    candidates: dict = field(default_factory=dict)
    terminal_error: float = float("nan")


# ----------------------------------------------------------------------------------------------
# stage 1: free-control direct multiple shooting
# ----------------------------------------------------------------------------------------------
def _interval(f, n_sub):
    """One shooting interval as a CasADi function ``(x, u, h, c) -> x after n_sub RK4 substeps of size h``."""
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u")
    h = ca.SX.sym("h")
    c = ca.SX.sym("c", 5)
    xk = x
    for _ in range(n_sub):  # RK4 substeps on the scaled interval
        k1 = f(xk, u, c)
        k2 = f(xk + 0.5 * h * k1, u, c)
        k3 = f(xk + 0.5 * h * k2, u, c)
        k4 = f(xk + h * k3, u, c)
        xk = xk + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("interval", [x, u, h, c], [xk])


@dataclass(frozen=True)
class _Parameters:
    """What changes from case to case in a problem built once: CasADi parameters of its ``Opti``."""

    opti: ca.Opti
    c: ca.MX  # (M1, A1, M2, A2, P0)
    q0: ca.MX
    qT: ca.MX
    u_max: ca.MX
    psi_max: ca.MX

    @classmethod
    def of(cls, opti: ca.Opti) -> "_Parameters":
        return cls(opti, opti.parameter(5), opti.parameter(2), opti.parameter(2), opti.parameter(), opti.parameter())

    def set(self, c, q0, qT, u_max, psi_max) -> None:
        for parameter, value in ((self.c, c), (self.q0, q0), (self.qT, qT), (self.u_max, u_max),
                                 (self.psi_max, psi_max)):
            self.opti.set_value(parameter, value)


@dataclass(frozen=True)
class _FreeProblem:
    """The direct multiple-shooting problem: its decision variables and its parameters."""

    X: ca.MX
    U: ca.MX
    T: ca.MX
    p: _Parameters


@functools.lru_cache(maxsize=None)
def _free_problem(N: int, n_sub: int) -> _FreeProblem:
    """Built once per ``(N, n_sub)`` in a process, with the body, ``P0``, the ends, ``u_max`` and the
    fold as parameters: IPOPT's problem set-up (the expanded graph, its Jacobian and Hessian) is
    90 % of a solve (0.41 s for the first solve, 0.035 s for the same problem solved again)."""
    opti = ca.Opti()
    X = opti.variable(2, N + 1)
    U = opti.variable(1, N)
    T = opti.variable()
    p = _Parameters.of(opti)
    c, q0, qT, u_max, psi_max = p.c, p.q0, p.qT, p.u_max, p.psi_max
    h = T / N / n_sub
    # the N intervals in one call (column k: X[:, k], U[k] -> the state that must equal X[:, k + 1])
    opti.subject_to(X[:, 1:] == _interval(_rhs(), n_sub).map(N)(X[:, :N], U, h, c))
    opti.subject_to(X[:, 0] == q0)
    opti.subject_to(X[:, N] == qT)
    opti.subject_to(opti.bounded(-u_max, U, u_max))
    opti.subject_to(opti.bounded(-psi_max, X[0, :], psi_max))
    opti.subject_to(T >= 1e-3)
    opti.minimize(T)
    # expand: IPOPT evaluates the problem as one SX graph (the same operations; MX's virtual machine
    # took twice the time)
    opti.solver("ipopt", {"print_time": False, "expand": True}, {**_IPOPT_QUIET, "max_iter": 3000, "tol": 1e-10})
    return _FreeProblem(X, U, T, p)


def _free_solve(c, q0, qT, u_max, T_guess, first_sign, N, n_sub, psi_max):
    """One direct multiple-shooting solve from a guess that first moves the leg by ``first_sign``."""
    problem = _free_problem(N, n_sub)
    opti = problem.p.opti
    problem.p.set(c, q0, qT, u_max, psi_max)

    # Guess: psi goes towards the fold on the side ``first_sign`` (0.9 pi) and back to psi_r, theta
    # linearly; T from the crude estimate. Fixed, hence deterministic (every variable's initial value
    # is set here, and IPOPT starts from the primal guess alone: nothing carries over between solves).
    tau = np.linspace(0.0, 1.0, N + 1)
    peak = first_sign * 0.9 * psi_max
    psi_g = np.where(tau < 0.5, q0[0] + (peak - q0[0]) * tau / 0.5, peak + (qT[0] - peak) * (tau - 0.5) / 0.5)
    theta_g = q0[1] + (qT[1] - q0[1]) * tau
    u_g = np.clip(np.diff(psi_g) * N / T_guess, -u_max, u_max)
    opti.set_initial(problem.X, np.vstack([psi_g, theta_g]))
    opti.set_initial(problem.U, u_g.reshape(1, -1))
    opti.set_initial(problem.T, T_guess)
    try:
        sol = opti.solve()
    except RuntimeError:
        return None
    return float(sol.value(problem.T)), np.atleast_1d(sol.value(problem.U)).ravel(), np.asarray(sol.value(problem.X))


def _read_structure(u, psi_nodes, u_max, psi_max):
    """The arc sequence from a piecewise-constant ``u``: runs of ``+``/``-``/``0`` (``0`` only at the fold).

    An interval is ``+`` if ``u > u_max/2``, ``-`` if ``u < -u_max/2``, ``0`` if ``|u| < u_max/10``
    with both end nodes within 1e-3 of ``|psi| = pi``; anything else (the interval containing a
    switch) is not classified. Runs shorter than two intervals are dropped as switch artefacts.
    """
    labels = []
    for k, uk in enumerate(u):
        at_fold = min(psi_max - abs(psi_nodes[k]), psi_max - abs(psi_nodes[k + 1])) < 1e-3
        if uk > 0.5 * u_max:
            labels.append("+")
        elif uk < -0.5 * u_max:
            labels.append("-")
        elif abs(uk) < 0.1 * u_max and at_fold:
            labels.append("0")
        else:
            labels.append("?")
    runs = []  # [label, length]
    for lab in labels:
        if runs and runs[-1][0] == lab:
            runs[-1][1] += 1
        else:
            runs.append([lab, 1])
    out = ""
    for lab, n in runs:
        if lab != "?" and n >= 2 and not out.endswith(lab):
            out += lab
    return out


# ----------------------------------------------------------------------------------------------
# stage 2: phase-wise refinement with CVODES
# ----------------------------------------------------------------------------------------------
_PHASE_U = {"+": 1.0, "-": -1.0, "0": 0.0}


@functools.lru_cache(maxsize=None)
def _phase_integrator(tol: float):
    """CVODES flow of (3) over one phase: ``x0``, ``p = (duration, u, M1, A1, M2, A2, P0)`` -> ``x(duration)``."""
    x = ca.MX.sym("x", 2)
    p = ca.MX.sym("p", 7)
    d, u, M1, A1, M2, A2, P0 = (p[i] for i in range(7))
    psi = x[0]
    dtheta = (P0 - (M2 + A2 * ca.cos(psi)) * u) / (M1 + A1 * ca.cos(psi))
    dae = {"x": x, "p": p, "ode": d * ca.vertcat(u, dtheta)}
    return ca.integrator("phase", "cvodes", dae, 0.0, 1.0, {"abstol": tol, "reltol": tol})


@dataclass(frozen=True)
class _PhaseProblem:
    """The phase-duration problem of one arc sequence: its durations and its parameters."""

    D: ca.MX
    p: _Parameters


@functools.lru_cache(maxsize=None)
def _phase_problem(structure: str, tol: float) -> _PhaseProblem:
    """Built once per arc sequence and tolerance in a process, like :func:`_free_problem`."""
    flow = _phase_integrator(tol)
    n = len(structure)
    opti = ca.Opti()
    D = opti.variable(n)
    p = _Parameters.of(opti)
    c, qT, u_max, psi_max = p.c, p.qT, p.u_max, p.psi_max
    x = p.q0
    for i, s in enumerate(structure):
        x = flow(x0=x, p=ca.vertcat(D[i], _PHASE_U[s] * u_max, c))["xf"]
        opti.subject_to(opti.bounded(-psi_max, x[0], psi_max))  # fold bound at each phase end
    opti.subject_to(x == qT)
    opti.subject_to(D >= 0)
    opti.minimize(ca.sum1(D))
    opti.solver(
        "ipopt",
        {"print_time": False},
        {**_IPOPT_QUIET, "max_iter": 500, "tol": 1e-12, "constr_viol_tol": 1e-11,
         "hessian_approximation": "limited-memory", "bound_relax_factor": 0.0},
    )
    return _PhaseProblem(D, p)


def _refine(c, q0, qT, u_max, structure, d_guess, psi_max, tol):
    """Minimise the sum of phase durations for the fixed arc sequence ``structure``."""
    problem = _phase_problem(structure, tol)
    opti = problem.p.opti
    problem.p.set(c, q0, qT, u_max, psi_max)
    opti.set_initial(problem.D, np.asarray(d_guess, dtype=float))
    try:
        sol = opti.solve()
    except RuntimeError:
        return None
    return np.atleast_1d(sol.value(problem.D)).ravel()


def _flow_end(c, q0, u_max, structure, durations, tol):
    flow = _phase_integrator(tol)
    x = ca.DM(q0)
    for s, d in zip(structure, durations):
        x = flow(x0=x, p=ca.vertcat(float(d), _PHASE_U[s] * u_max, *c))["xf"]
    return np.asarray(x).ravel()


def _durations_guess(structure, u, T, u_max):
    """Phase durations from the free ``u`` profile: time spent in ``+``, ``0`` and ``-``, split by phase."""
    h = T / len(u)
    t_plus = h * np.sum(np.clip(u, 0.0, None)) / u_max
    t_minus = h * np.sum(np.clip(-u, 0.0, None)) / u_max
    t_zero = max(T - t_plus - t_minus, 0.0)
    out = []
    for s in structure:
        if s == "+":
            out.append(max(t_plus / structure.count("+"), 1e-3))
        elif s == "-":
            out.append(max(t_minus / structure.count("-"), 1e-3))
        else:
            out.append(max(t_zero, 1e-3))
    return out


def _label(structure, durations, T):
    """Drop phases shorter than 1e-7 T (IPOPT keeps a bounded duration a hair above 0)."""
    keep = [(s, d) for s, d in zip(structure, durations) if d > 1e-7 * max(T, 1e-12)]
    label = "".join(s for s, _ in keep)
    return label, tuple(d for _, d in keep)


# ----------------------------------------------------------------------------------------------
def min_time(body_params, P0, u_max, q0, q_target, *, structure_hint=None, N=200, n_sub=2,
             tol=1e-12, psi_max=PI) -> RefResult:
    """Minimum time from ``q0`` to ``q_target`` for (3) with ``|u| <= u_max`` and ``|psi| <= psi_max``.

    ``psi_max`` defaults to the fold ``pi``; a smaller one models a joint limit (Remark 1's ``pi - a``).

    ``q_target`` is taken literally (it already carries any ``2 k pi`` shift of ``theta_r``).
    With ``structure_hint`` (e.g. ``'-+'``) the free direct solve is skipped and only that arc
    sequence (and its superset ``+0-``/``-0+``) is refined, from a crude duration guess; the
    returned ``u_profile``/``t_grid`` are then empty.
    """
    consts = inertia_constants(body_params)
    M1, A1, _, _ = consts
    P0, u_max = float(P0), float(u_max)
    q0 = (float(q0[0]), float(q0[1]))
    qT = (float(q_target[0]), float(q_target[1]))
    c = (*consts, P0)

    # Crude T estimate, not from the closed form: the leg moves at u_max, the body turns at the
    # rate of the mean inertia M1.
    T_guess = max(abs(qT[0] - q0[0]) / u_max, abs(qT[1] - q0[1]) * M1 / abs(P0), 0.1)

    u_free = np.zeros(0)
    t_grid = np.zeros(0)
    structure_free = ""
    T_free = float("nan")
    if structure_hint is None:
        best = None
        for first in (+1.0, -1.0):
            r = _free_solve(c, q0, qT, u_max, T_guess, first, N, n_sub, psi_max)
            if r is not None and (best is None or r[0] < best[0]):
                best = r
        if best is None:
            return RefResult(float("nan"), u_free, t_grid, "", False, candidates={})
        T_free, u_free, X = best
        t_grid = np.linspace(0.0, T_free, N + 1)
        structure_free = _read_structure(u_free, X[0], u_max, psi_max)
        # a single arc ('+', '-') has one duration for two terminal equations: it is refined as
        # the degenerate case of the two-arc structures, which all are tried anyway
        tries = [structure_free] if len(structure_free) > 1 else []
        tries += [s for s in ("+-", "-+", "+0-", "-0+") if s not in tries]
    else:
        tries = [structure_hint] if len(structure_hint) > 1 else []
        tries += [s for s in ("+0-", "-0+") if s != structure_hint]

    candidates = {}
    best = None  # (T, structure, durations, error)
    for s in tries:
        if any(c not in _PHASE_U for c in s):
            candidates[s] = None
            continue
        if structure_hint is None:
            guess = _durations_guess(s, u_free, T_free, u_max)
        else:
            guess = [T_guess / len(s)] * len(s)
        d = _refine(c, q0, qT, u_max, s, guess, psi_max, tol)
        if d is None:
            candidates[s] = None
            continue
        err = float(np.max(np.abs(_flow_end(c, q0, u_max, s, d, tol) - np.asarray(qT))))
        T = float(np.sum(d))
        if err > 1e-8:
            candidates[s] = None
            continue
        candidates[s] = T
        label, dur = _label(s, d, T)
        # strictly smaller by more than 1e-10 relative, so that ties keep the earlier (free) structure
        if best is None or T < best[0] * (1.0 - 1e-10):
            best = (T, label, dur, err)
    if best is None:
        return RefResult(float("nan"), u_free, t_grid, structure_free, False, structure_free, T_free,
                         (), candidates)
    T, label, dur, err = best
    return RefResult(T, u_free, t_grid, label, True, structure_free, T_free, dur, candidates, err)


def simulate_profile(body_params, P0, q0, structure, durations, u_max, *, rtol=1e-12):
    """Integrate (3) along an arc sequence with scipy's DOP853 (a second, independent integrator)."""
    from scipy.integrate import solve_ivp

    M1, A1, M2, A2 = inertia_constants(body_params)
    x = np.array(q0, dtype=float)
    for s, d in zip(structure, durations):
        u = _PHASE_U[s] * u_max

        def rhs(_t, y, u=u):
            c = math.cos(y[0])
            return [u, (P0 - (M2 + A2 * c) * u) / (M1 + A1 * c)]

        if d > 0:
            x = solve_ivp(rhs, (0.0, d), x, method="DOP853", rtol=rtol, atol=rtol).y[:, -1]
    return x
