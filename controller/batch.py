""":func:`solve_batch`: the law of :mod:`controller.law` over numpy arrays of initial states.

The same formulas as the scalar :func:`~controller.law.solve`, written with ``np.where`` instead of
branches so that a map of the basic region or of T over a million states costs one pass of
vectorized arithmetic, not a Python loop. The scalar solver stays separate (pure ``math``) because
numpy's per-call overhead on scalars would cost it ~5x (tests check that both agree).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ._arrays import numpy
from .body import Body, ParameterError
from .canonical import Canonical, check_problem
from .law import ARC_MIN, REACH_TOL, TIE_RTOL

__all__ = ["BatchSolution", "solve_batch", "CASES"]

TWO_PI = 2.0 * math.pi
#: ``BatchSolution.case`` codes.
CASES = ("A", "B", "A-singular", "B-singular")


@dataclass(frozen=True)
class BatchSolution:
    """Arrays shaped like the inputs. ``case`` indexes :data:`CASES`; ``t_switch`` has the interior
    switching instants in its last axis (NaN where there is only one, or none); ``basic_region``
    marks states solved with one switch and no shift (the area bounded in Figs. 4-5)."""

    case: np.ndarray
    k_shift: np.ndarray
    T: np.ndarray
    t_switch: np.ndarray
    x0: np.ndarray
    basic_region: np.ndarray

    @property
    def case_names(self) -> np.ndarray:
        np = numpy()
        return np.asarray(CASES)[self.case]


def _candidates(c: Canonical, x1, x2n, gn0, d: float, F_of, F_inv_of):
    """Case A (d = +1) or B (d = -1) over arrays; the scalar twin is ``law._candidate``."""
    np = numpy()
    um, P = c.u_max, abs(c.P0)
    target = 0.5 * (gn0 - d * um * x2n)  # (30) / (35), normalised
    F_edge = F_of(math.pi - c.fold_margin)
    F_s = c._F_r + target / P  # F(x1s + psi_r)
    regular = d * F_s <= F_edge  # switch point inside the singular line (F is increasing)
    x1s = F_inv_of(np.clip(F_s, -F_edge, F_edge)) - c.psi_r
    t1_reg = d * (x1s - x1) / um
    T_reg = t1_reg + np.abs(x1s) / um
    edge = c.x1_max if d > 0 else c.x1_min
    t1_sing = d * (edge - x1) / um
    gn_edge = c.sign * c.g(edge)
    x2n_reach = x2n + d * (gn_edge - gn0) / um
    t_sing = (-d * gn_edge / um - x2n_reach) / abs(c.K)  # (38)
    T_sing = t1_sing + t_sing + abs(edge) / um
    T = np.where(regular, T_reg, T_sing)
    t1 = np.where(regular, t1_reg, t1_sing)
    t2 = np.where(regular, np.nan, t1_sing + t_sing)
    return T, t1, t2, ~regular


def solve_batch(body: Body, P0: float, u_max: float, psi0, theta0, q_r, *, target: str = "nearest", fold_margin: float = 0.0) -> BatchSolution:
    """:func:`~controller.law.solve` for arrays ``psi0``, ``theta0`` (broadcast together) and one target."""
    np = numpy()
    if target not in ("nearest", "modulo"):
        raise ParameterError("target", target, "must be 'nearest' or 'modulo'")
    psi0, theta0 = np.broadcast_arrays(np.asarray(psi0, dtype=float), np.asarray(theta0, dtype=float))
    P0, u_max, _, q_r, fold_margin = check_problem(P0, u_max, (0.0, 0.0), q_r, fold_margin)
    if not (np.all(np.isfinite(psi0)) and np.all(np.isfinite(theta0))):
        raise ParameterError("q0", "non-finite entries", "must be finite")
    limit = math.pi - fold_margin
    bad = np.abs(psi0) > limit
    if np.any(bad):
        raise ParameterError("q0[0]", float(psi0[bad].flat[0]), f"must lie in [{-limit:.6g}, {limit:.6g}] (the joint cannot pass the folded posture)")

    c = Canonical(body, P0, u_max, q_r[0], q_r[1], fold_margin)
    inertia = c.inertia
    scale, r = 2.0 / inertia.root, inertia.ratio

    # On [-pi, pi], F(phi) = scale * atan(r tan(phi/2)) with no branch to continue, and tan/atan
    # vectorize far better than the sin/cos/atan2 of Inertia.F (the batch's cost is these calls).
    def F_of(phi):
        return scale * np.arctan(r * np.tan(0.5 * phi))

    def F_inv_of(y):
        return 2.0 * np.arctan(np.tan(y / scale) / r)

    s, um = c.sign, u_max
    F0 = F_of(psi0)
    x1 = psi0 - c.psi_r
    if inertia.A1 == 0.0:
        w0 = (inertia.M2 / inertia.M1) * psi0
    else:
        kw = inertia.A2 / inertia.A1
        w0 = kw * psi0 + (inertia.M2 - inertia.M1 * kw) * F0  # (7)
    x2 = theta0 + w0 - c._x2_offset  # (6)
    gn0 = abs(P0) * (F0 - c._F_r)  # s * g(x1), (23)
    margin = s * x2 + np.abs(gn0) / um  # shift_for(), vectorized
    m = np.ceil((margin - REACH_TOL) / TWO_PI)
    if target == "nearest":
        m = np.maximum(m, 0.0)
    k = (m * s).astype(np.int64)
    x2 = x2 - TWO_PI * k
    x2n = np.minimum(s * x2, -np.abs(gn0) / um)

    TA, t1A, t2A, singA = _candidates(c, x1, x2n, gn0, +1.0, F_of, F_inv_of)
    TB, t1B, t2B, singB = _candidates(c, x1, x2n, gn0, -1.0, F_of, F_inv_of)
    tie = np.abs(TA - TB) <= TIE_RTOL * np.maximum(1.0, np.maximum(TA, TB))
    pick_A = np.where(tie, x1 > -2.0 * c.psi_r, TA < TB)
    T = np.where(pick_A, TA, TB)
    t1 = np.where(pick_A, t1A, t1B)
    t2 = np.where(pick_A, t2A, t2B)
    singular = np.where(pick_A, singA, singB)
    # arc durations; drop degenerate ones (<= ARC_MIN) exactly as the scalar solver does
    d1 = t1
    d2 = np.where(singular, t2 - t1, 0.0)
    d3 = T - np.where(singular, t2, t1)
    keep1, keep2, keep3 = d1 > ARC_MIN, d2 > ARC_MIN, d3 > ARC_MIN
    start2 = np.where(keep1, d1, 0.0)
    start3 = start2 + np.where(keep2, d2, 0.0)
    T = start3 + np.where(keep3, d3, 0.0)
    singular = singular & keep2
    sw_a = np.where(keep1 & keep2, start2, np.nan)
    sw_b = np.where(keep3 & (keep1 | keep2), start3, np.nan)
    t_switch = np.stack([np.where(np.isnan(sw_a), sw_b, sw_a), np.where(np.isnan(sw_a), np.nan, sw_b)], axis=-1)
    case = np.where(pick_A, 0, 1) + 2 * singular
    basic = (k == 0) & ~singular
    return BatchSolution(case.astype(np.int8), k, T, t_switch, np.stack([x1, x2], axis=-1), basic)
