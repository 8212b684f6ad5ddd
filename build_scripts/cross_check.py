"""FMI Cross-Check files for the acrobat FMUs: reference results a user's tool chain can be checked against.

    python -m build_scripts.cross_check [--out DIR]     (default build/fmus; ``acrobat build`` calls it too)

For every case of :data:`CASES` and every model of it, the files of the FMI Cross-Check rules go to
``DIR/cross-check/<case>/<Model>/``:

* ``<Model>_ref.csv``: the reference result (header of quoted names, ``time`` first, ``repr``
  floats). At every change of ``u`` (a switch, the arrival) it has two rows with the same time,
  the values just before and just after, as the rules ask for discontinuities.
* ``<Model>_in.csv``: the inputs, for the FMUs that have some (the plant: the optimal ``u(t)`` and
  the announced switches ``t_switch, u_after, ...``; the controller: the posture ``psi, theta``).
* ``<Model>_ref.opt``: ``StartTime``, ``StopTime``, ``StepSize`` (communication step),
  ``RelTol``, ``OutputInterval``.
* ``ReadMe.txt``: what the case is, what mistake it catches, the start values to set and the
  tolerances.

The models are ``AcrobatPlant`` (the plant FMU alone, driven by ``_in.csv``),
``AcrobatController`` (the controller FMU alone, fed the reference posture) and ``acrobat`` (the
coupled pair, as in ``acrobat.ssp``: no inputs; column names ``plant.psi``, ``controller.u``). The
case folder also holds ``case.json``, what :mod:`acrobat.compare` needs beyond the rules' files:
start values per instance, the connections, the closed-form switch times and arrival, the motion
as constant-``u`` pieces (so the posture can be evaluated exactly at any time) and the tolerances.

Where the paper gives a closed form (every schedule case) the reference *is* the closed form
(:meth:`controller.Solution.state`, (22)/(24) and (38)), not a simulation. The feedback case under
model mismatch has none: its reference is the sampled-data feedback law (:class:`controller.FeedbackLaw`
decided at each communication point, predicted switch and arrival times and rising zeros of the
switching function located to 1e-13 s) flown exactly by :func:`plant.flow` with the plant's body.
It uses only :mod:`controller` and :mod:`plant` (no FMU, no master), so it checks them too.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from controller import DIVER, Body, FeedbackLaw, Phase, solve
from plant import check_parameters, flow, outputs

from .system import CONNECTIONS

__all__ = ["Case", "CASES", "Motion", "CaseReference", "reference", "write_case", "write_cross_check",
           "CROSS_CHECK_DIR", "PAIR_MODEL", "MODELS", "BAND", "ARRIVAL_TOL", "SWITCH_SLACK", "main"]

CROSS_CHECK_DIR = "cross-check"
PAIR_MODEL = "acrobat"  # the coupled pair, named like acrobat.ssp
MODELS = (PAIR_MODEL, "AcrobatPlant", "AcrobatController")
#: fmpy.util.validate_signal's defaults, the cross-check band: 1000 samples, 20 samples wide, 10 % of the range high
BAND = {"num": 1000, "dx": 20, "dy": 0.1}
#: rad: arrival error allowed (an exact coupling gives ~1e-12; a switch one step late on a 10 ms grid 0.05)
ARRIVAL_TOL = 1e-6
#: s: rounding slack on "the switch lies in the sample interval that holds the closed form's switch time"
SWITCH_SLACK = 1e-9
REL_TOL = 1e-6  # written to _ref.opt; the FMUs fly exact flows and do not use it
OUTPUT_INTERVAL = 0.01
PLANT_SIGNALS = ("psi", "theta", "psi_dot", "theta_dot", "angular_momentum", "inertia", "x1", "x2")
PLANT_INPUTS = ("u", "t_switch", "u_after", "t_switch_2", "u_after_2", "t_switch_3", "u_after_3")
BODY_NAMES = ("M", "L", "J_L", "m", "l", "J_l")
#: the announced-switch wiring of the pair (acrobat.ssp's; build_scripts.system.acrobat_system with announce_switch)
PAIR_CONNECTIONS = CONNECTIONS


@dataclass(frozen=True)
class Case:
    """One reference case: the problem of section II, the controller's options, and what it is for."""

    name: str
    title: str
    catches: str  #: the integration mistake this case makes visible
    P0: float
    u_max: float
    q0: tuple[float, float]
    q_r: tuple[float, float]
    body: Body = DIVER
    plant_body: Body | None = None  #: the plant FMU's body when it differs (model mismatch)
    target: str = "nearest"
    fold_margin: float = 0.0
    mode: str = "schedule"  #: "schedule" or "feedback" (the controller's ``feedback`` parameter)
    robust_margin: float = 0.0
    robust_settle: bool = False
    v0: tuple[float, float] = (1.5, 1.8)
    step: float = 0.01

    @property
    def feedback(self) -> bool:
        return self.mode == "feedback"

    def solution(self):
        """The closed form (section III) of the controller's model."""
        return solve(self.body, self.P0, self.u_max, self.q0, self.q_r, target=self.target, fold_margin=self.fold_margin)

    def start_values(self) -> dict[str, dict[str, float | bool]]:
        """Start values by instance (``controller``, ``plant``) and variable name, as the pair needs them."""
        body = {n: float(getattr(self.body, n)) for n in BODY_NAMES}
        plant_body = {n: float(getattr(self.plant_body or self.body, n)) for n in BODY_NAMES}
        controller = {**body, "P0": self.P0, "u_max": self.u_max, "psi_r": self.q_r[0], "theta_r": self.q_r[1],
                      "fold_margin": self.fold_margin, "feedback": self.feedback,
                      "target_modulo": self.target == "modulo", "robust_margin": self.robust_margin,
                      "robust_settle": self.robust_settle,
                      # the measured posture before any exchange: a master that starts inputs at their
                      # start values (fmpy.ssp, docs/fmi-findings.md) plans from q0 too; libcosim and ecos
                      # pass the plant's outputs first (measured: psi_r_nonzero passes without these)
                      "psi": self.q0[0], "theta": self.q0[1]}
        plant = {**plant_body, "P0": self.P0, "psi0": self.q0[0], "theta0": self.q0[1], "psi_r": self.q_r[0],
                 "theta_r": self.q_r[1], "vx0": self.v0[0], "vy0": self.v0[1], "apply_switch": True}
        return {"controller": controller, "plant": plant}


_PI = math.pi
#: The cases, each chosen to catch one way of coupling the FMUs wrong.
CASES: dict[str, Case] = {c.name: c for c in (
    Case("diver", "the paper's diver (section III-B): case B, one switch at 0.5939 s, T = 1.1878 s",
         "the plain wiring psi, theta -> controller, u -> plant on a fixed-step master: the switch and the stop "
         "take effect at the next communication point: 0.05 rad in psi and 0.19 rad in theta at the arrival "
         "on the 10 ms grid (libcosim, ecos); the "
         "announced switches (t_next_switch, u_next -> t_switch, u_after, ...) with apply_switch = true make "
         "it exact",
         170.0, 5.0, (0.0, _PI / 2), (0.0, 3.5 * _PI)),
    Case("singular", "the diver with P0 = 140 kg m^2/s: case B-singular, u = 0 on the folded posture psi = -pi "
         "for 45 ms between two switches",
         "a tool that connects only the first announced switch (t_switch, u_after) and not t_switch_2/u_after_2, "
         "t_switch_3/u_after_3, or drops the singular arc's u = 0",
         140.0, 5.0, (0.0, _PI / 2), (0.0, 3.5 * _PI)),
    Case("psi_r_nonzero", "q0 = (0.8, 0), q_r = (-0.5, 3 pi): case A, a target joint angle psi_r != 0",
         "psi_r or theta_r set in one FMU only, or canonical coordinates taken as x1 = psi (6)",
         170.0, 5.0, (0.8, 0.0), (-0.5, 3.0 * _PI)),
    Case("shifted_target", "q_r = (0, -pi/2) from q0 = (0, pi/2): unreachable as given, reached as theta_r + 2 pi "
         "= 3 pi/2 (k_shift = 1)",
         "a tool or script that wraps theta to (-pi, pi] or checks the arrival against theta_r instead of "
         "theta_r + 2 pi k_shift",
         170.0, 5.0, (0.0, _PI / 2), (0.0, -_PI / 2)),
    Case("feedback_mismatch", "state feedback under model mismatch (examples/mismatch.toml): the plant's leg "
         "l = 0.72 m against the controller's 0.8 m, robust margin 0.12, settle",
         "a master that ignores the controller's events (t_next_switch, t_arrival and the rising zeros of "
         "switching_function): without them the switches and the arrival come up to a step late and the arrival "
         "misses the target",
         170.0, 5.0, (0.0, _PI / 2), (0.0, 3.5 * _PI),
         plant_body=Body(30.0, 0.75, 5.0, 25.0, 0.72, 4.5), mode="feedback", robust_margin=0.12,
         robust_settle=True),
)}


# --------------------------------------------------------------------------- the motion


@dataclass(frozen=True)
class Motion:
    """A motion under a piecewise-constant joint rate: ``u[i]`` on ``[breaks[i-1], breaks[i])``
    (``breaks[-1]`` = start, ``u[-1]`` after the last break); ``q[i]`` the posture at the start of piece i.

    :meth:`state` is exact: :func:`plant.flow` of (3) from the start of the piece.
    """

    start: float
    breaks: tuple[float, ...]
    u: tuple[float, ...]
    phases: tuple[int, ...]
    q: tuple[tuple[float, float], ...]
    body: Body
    P0: float

    def piece(self, t: float, left: bool = False) -> int:
        """Index of the piece holding ``t`` (``left``: the one ending at ``t`` if ``t`` is a break)."""
        b = np.asarray(self.breaks)
        return int(np.searchsorted(b, t, side="left" if left else "right"))

    def state(self, t: float) -> tuple[float, float]:
        i = self.piece(t, left=True)
        t0 = self.start if i == 0 else self.breaks[i - 1]
        psi, theta = flow(self.q[i], self.u[i], t - t0, self.body, self.P0)
        return float(psi), float(theta)

    def next_changes(self, t: float, left: bool = False, count: int = 3) -> list[tuple[float, float]]:
        """The next ``count`` changes ``(time, u after it)`` after ``t`` (at ``t`` too with ``left``),
        padded like the controller's outputs (the last one repeated; the last break once all are past)."""
        i = self.piece(t, left=left)
        changes = [(self.breaks[j], self.u[j + 1]) for j in range(i, len(self.breaks))][:count]
        if not changes:
            changes = [(self.breaks[-1], self.u[-1])] if self.breaks else [(self.start, self.u[0])]
        return changes + [changes[-1]] * (count - len(changes))


def _schedule_motion(case: Case, solution) -> Motion:
    arcs = solution.arcs
    breaks = tuple(a.t_end for a in arcs)
    u = tuple(a.u for a in arcs) + (0.0,)
    phases = tuple(int(a.phase) for a in arcs) + (int(Phase.ARRIVED),)
    q = (tuple(case.q0),) + tuple(tuple(float(v) for v in solution.state(b)) for b in breaks)
    return Motion(0.0, breaks, u, phases, q, case.body, case.P0)


def _rising_zero(f, a: float, b: float, xtol: float = 1e-13) -> float:
    """The smallest ``t`` in ``(a, b]`` found with ``f(t) >= 0``, to ``xtol``, given ``f(a) < 0 <= f(b)``
    (bisection; scipy.optimize's import alone would cost every build 0.4 s)."""
    while b - a > xtol:
        mid = 0.5 * (a + b)
        if mid <= a or mid >= b:
            break
        if f(mid) >= 0.0:
            b = mid
        else:
            a = mid
    return b


def _feedback_motion(case: Case, solution, stop_time: float, h: float) -> Motion:
    """The sampled-data feedback law with located events, flown exactly with the plant's body.

    At each evaluation time the law decides from the posture (its memory committed), then ``u`` is
    held until the next communication point ``k h``, the predicted switch or arrival (time events)
    or the rising zero of the switching function (a state event, located to 1e-13 s), where it
    decides again; this is what an event-exact master makes of the pair.
    """
    law = FeedbackLaw.for_solution(solution, margin=case.robust_margin, settle=case.robust_settle)
    plant_body = case.plant_body or case.body
    P0 = case.P0
    t, q = 0.0, tuple(case.q0)
    memory = (Phase.FIRST_ARC, 0)
    pieces: list[tuple[float, float, int, tuple[float, float]]] = []  # (t_start, u, phase, q at t_start)
    k = 0
    for _ in range(1_000_000):
        if t >= stop_time - 1e-12:
            break
        d = law.decide(q, *memory)
        memory = (d.phase, d.direction)
        u = d.u
        if not pieces or (u, int(d.phase)) != pieces[-1][1:3]:
            pieces.append((t, u, int(d.phase), q))
        while (k + 1) * h <= t + 1e-12:
            k += 1
        t_end = min((k + 1) * h, stop_time)
        for dt in (d.time_to_switch, d.time_to_arrival):
            if math.isfinite(dt) and 0.0 < dt and t + dt < t_end:
                t_end = t + dt

        def sf(tt, q=q, u=u, t=t):
            return law.decide(flow(q, u, tt - t, plant_body, P0), *memory).switching_function

        if memory[0] is not Phase.ARRIVED and sf(t_end) >= 0.0 > sf(t):
            t_end = _rising_zero(sf, t, t_end)
        q = tuple(float(v) for v in flow(q, u, t_end - t, plant_body, P0))
        t = t_end
    else:
        raise RuntimeError("the feedback reference did not reach its stop time in 10^6 evaluations")
    breaks = tuple(p[0] for p in pieces[1:])
    us, phases, qs = (tuple(p[j] for p in pieces) for j in (1, 2, 3))
    return Motion(0.0, breaks, us, phases, qs, plant_body, P0)


# --------------------------------------------------------------------------- the reference


@dataclass
class CaseReference:
    """Everything written for one case: ``tables[model][kind]`` (kind ``ref`` or ``in``) as
    ``(names, rows)``, ``opt`` (the _ref.opt values), ``meta`` (case.json), ``readme`` per model."""

    case: Case
    tables: dict[str, dict[str, tuple[tuple[str, ...], list[tuple[float, ...]]]]] = field(default_factory=dict)
    opt: dict[str, float] = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    readme: dict[str, str] = field(default_factory=dict)


def _arrival_time(motion: Motion) -> float:
    """The start of the first piece in phase ARRIVED (the feedback motion's arrival)."""
    for i, phase in enumerate(motion.phases):
        if phase == int(Phase.ARRIVED) and i > 0:
            return motion.breaks[i - 1]
    raise RuntimeError("the feedback reference never arrived: raise its stop time")


def default_stop_time(T: float) -> float:
    """The closed-form T plus 25 %, at least T + 0.1 s, rounded up to 0.1 s (as ``acrobat simulate``)."""
    return math.ceil(max(1.25 * T, T + 0.1) * 10.0) / 10.0


def _rows_times(motion: Motion, stop_time: float, dt: float) -> list[tuple[float, bool]]:
    """``(t, left)``: the output grid ``k dt`` and, at each change of u inside it, a left and a right row."""
    n = round(stop_time / dt)
    rows = [(k * dt, False) for k in range(n + 1)]
    for b in motion.breaks:
        if 0.0 < b < stop_time:
            rows += [(b, True), (b, False)]
    # a break on a grid point: keep one left row before the grid row
    rows = sorted(set(rows), key=lambda r: (r[0], not r[1]))
    return rows


def reference(case: Case) -> CaseReference:
    """The cross-check tables of ``case`` for the three models (see the module docstring)."""
    solution = case.solution()
    T = solution.T
    stop = default_stop_time(T)
    h = case.step
    motion = _feedback_motion(case, solution, stop, h) if case.feedback else _schedule_motion(case, solution)
    starts = case.start_values()
    plant_params = check_parameters({k: v for k, v in starts["plant"].items() if k != "apply_switch"})
    plant_body = case.plant_body or case.body
    rows = _rows_times(motion, stop, OUTPUT_INTERVAL)

    plant_ref, plant_in, ctrl_ref, ctrl_in, pair_ref = [], [], [], [], []
    for t, left in rows:
        i = motion.piece(t, left=left)
        u, phase = motion.u[i], motion.phases[i]
        if case.feedback:
            psi, theta = motion.state(t)
        else:
            psi, theta = (float(v) for v in solution.state(t))  # the closed form itself
        out = outputs(t, (psi, theta), u, plant_body, plant_params)
        out["angular_momentum"] = case.P0  # (1) holds exactly; the formula's rounding would make the band 1e-14 high
        plant_ref.append((t,) + tuple(float(out[n]) for n in PLANT_SIGNALS))
        changes = motion.next_changes(t, left=left)
        plant_in.append((t, u) + tuple(v for change in changes for v in change))
        ctrl_in.append((t, psi, theta, 1.0))  # measurement_valid: the posture is the plant's
        if case.feedback:
            ctrl_ref.append((t, u, float(phase), float(solution.k_shift)))
        else:
            t_next, u_next = changes[0]
            ctrl_ref.append((t, u, float(phase), T, t_next, u_next, float(solution.k_shift)))
        pair_ref.append((t, psi, theta, u, float(phase)))

    # (not x1, x2: fmpy records outputs before it sets the next inputs, so these feedthrough outputs come one row late)
    ctrl_names = ("u", "phase", "k_shift") if case.feedback else (
        "u", "phase", "t_arrival", "t_next_switch", "u_next", "k_shift")
    ref = CaseReference(case)
    ref.tables = {
        PAIR_MODEL: {"ref": (("time", "plant.psi", "plant.theta", "controller.u", "controller.phase"), pair_ref)},
        "AcrobatPlant": {"ref": (("time",) + PLANT_SIGNALS, plant_ref), "in": (("time",) + PLANT_INPUTS, plant_in)},
        "AcrobatController": {"ref": (("time",) + ctrl_names, ctrl_ref),
                              "in": (("time", "psi", "theta", "measurement_valid"), ctrl_in)},
    }
    if case.feedback:
        # The sliding correction's pulses of u (~0.3 ms at each communication point) are far below the
        # band's resolution (span/1000), so the band cannot follow u, phase, psi_dot, theta_dot: keep
        # the posture and the continuous outputs (the first switch and the arrival are checked
        # exactly), and leave out the controller alone (its sampled decisions depend on when a host
        # sets its inputs, not on the problem).
        del ref.tables["AcrobatController"]
        ref.tables[PAIR_MODEL]["ref"] = _select(ref.tables[PAIR_MODEL]["ref"], ("plant.psi", "plant.theta"))
        ref.tables["AcrobatPlant"]["ref"] = _select(ref.tables["AcrobatPlant"]["ref"],
                                                    tuple(n for n in PLANT_SIGNALS if not n.endswith("_dot")))
    ref.opt = {"StartTime": 0.0, "StopTime": stop, "StepSize": h, "RelTol": REL_TOL, "OutputInterval": OUTPUT_INTERVAL}
    switch_times = list(motion.breaks[:1]) if case.feedback else list(solution.switch_times)
    arrival = _arrival_time(motion) if case.feedback else T
    ref.meta = {
        "case": case.name,
        "title": case.title,
        "catches": case.catches,
        "mode": case.mode,
        "closed_form": {"case": solution.case, "k_shift": solution.k_shift, "T": T,
                        "switch_times": list(solution.switch_times), "q_target": list(solution.q_target)},
        "reference": "closed form (controller.Solution.state)" if not case.feedback else
                     "sampled-data feedback law with located events, exact flow of the plant (plant.flow)",
        "checked": {"switch_times": switch_times, "arrival_time": arrival,
                    "note": "feedback: only the first switch is a property of the problem (the later ones are "
                            "the sampled sliding correction, which depends on the step)" if case.feedback else
                            "the closed form's switch times and T"},
        "motion": {"start": motion.start, "breaks": list(motion.breaks), "u": list(motion.u),
                   "phases": list(motion.phases), "q": [list(q) for q in motion.q],
                   "body": {n: float(getattr(motion.body, n)) for n in BODY_NAMES}, "P0": motion.P0},
        "start_values": starts,
        "connections": [list(conn) for conn in PAIR_CONNECTIONS],
        "tolerances": {"band": dict(BAND), "arrival_rad": ARRIVAL_TOL, "switch_slack_s": SWITCH_SLACK},
        "models": {
            PAIR_MODEL: {"posture": ["plant.psi", "plant.theta"], "command": "controller.u",
                         "phase": "controller.phase", "arrival": "target" if case.feedback else "trajectory"},
            "AcrobatPlant": {"posture": ["psi", "theta"], "command": None, "phase": None, "arrival": "trajectory"},
            "AcrobatController": {"posture": None, "command": "u", "phase": "phase", "arrival": None},
        },
    }
    for model in MODELS:
        if model not in ref.tables:
            del ref.meta["models"][model]
    ref.readme = {model: _readme(ref, model) for model in ref.tables}
    return ref


def _select(table, names):
    """The columns ``time`` + ``names`` of a ``(names, rows)`` table."""
    all_names, rows = table
    keep = [0] + [all_names.index(n) for n in names]
    return ("time",) + tuple(names), [tuple(row[j] for j in keep) for row in rows]


def _fmt(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(float(value))


def _readme(ref: CaseReference, model: str) -> str:
    case, meta, opt = ref.case, ref.meta, ref.opt
    cf = meta["closed_form"]
    lines = [
        f"acrobat cross-check case `{case.name}`, model `{model}`",
        "",
        f"Case: {case.title}.",
        f"Catches: {case.catches}.",
        "",
        f"Closed form (Mita, Hyon, Nam 2001, section III): case {cf['case']}, k_shift = {cf['k_shift']}, "
        f"T = {cf['T']!r} s, switch times {cf['switch_times']} s, target (psi, theta) = {cf['q_target']} rad.",
        f"Reference: {meta['reference']}.",
        f"Experiment ({model}_ref.opt): start {opt['StartTime']} s, stop {opt['StopTime']} s, communication step "
        f"{opt['StepSize']} s, output interval {opt['OutputInterval']} s. Rows at the same time mark a change of u "
        "(the values before, then after).",
        "",
    ]
    if model == PAIR_MODEL:
        lines += ["The coupled pair (AcrobatController.fmu + AcrobatPlant.fmu, instances `controller` and `plant`), "
                  "wired as in acrobat.ssp:"]
        lines += [f"  {a}.{b} -> {c}.{d}" for a, b, c, d in PAIR_CONNECTIONS]
        instances = ("controller", "plant")
    elif model == "AcrobatPlant":
        lines += ["The plant FMU alone, inputs from AcrobatPlant_in.csv: u(t) of the reference motion and the "
                  "announced switches (t_switch, u_after, ..., u_after_3), used with apply_switch = true."]
        instances = ("plant",)
    else:
        lines += ["The controller FMU alone, inputs psi, theta from AcrobatController_in.csv (the reference posture; "
                  "measurement_valid = 1)."]
        instances = ("controller",)
    lines += ["", "Start values (all other variables at their defaults):"]
    for inst in instances:
        values = ", ".join(f"{k} = {_fmt(v)}" for k, v in meta["start_values"][inst].items())
        lines.append(f"  {inst if model == PAIR_MODEL else model}: {values}")
    tol = meta["tolerances"]
    prefix = "" if model == PAIR_MODEL else f"/{model}"
    lines += [
        "",
        "Pass criteria (acrobat compare RESULT.csv --case " + f"{case.name}{prefix}):",
        f"  every signal of {model}_ref.csv inside the cross-check band (fmpy.util.validate_signal, "
        f"num = {tol['band']['num']}, dx = {tol['band']['dx']}, dy = {tol['band']['dy']});",
        f"  the result covers [{opt['StartTime']}, {opt['StopTime']}] s;",
    ]
    if meta["models"][model]["arrival"] == "trajectory":
        lines.append(f"  the posture at the first sample at or after T = {meta['checked']['arrival_time']!r} s within "
                     f"{tol['arrival_rad']} rad of the exact motion there;")
    elif meta["models"][model]["arrival"] == "target":
        lines.append(f"  the posture at the first sample with phase = 4 (arrived) within {tol['arrival_rad']} rad of "
                     "the target;")
    if meta["models"][model]["command"]:
        lines.append(f"  each switch {meta['checked']['switch_times']} s in the sample interval where the result's u "
                     f"changes (slack {tol['switch_slack_s']} s); {meta['checked']['note']}.")
    lines += ["", "Write results with at least 9 significant digits (fmpy writes repr floats)."]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- files


def _write_table(path: Path, names, rows) -> Path:
    with open(path, "w") as f:
        f.write(",".join(f'"{n}"' for n in names) + "\n")
        for row in rows:
            f.write(",".join(repr(float(v)) for v in row) + "\n")
    return path


def write_case(ref: CaseReference, case_dir: str | Path) -> dict[str, Path]:
    """Write one case's files into ``case_dir`` (``<Model>/`` folders and ``case.json``)."""
    case_dir = Path(case_dir)
    written = {}
    for model, tables in ref.tables.items():
        folder = case_dir / model
        folder.mkdir(parents=True, exist_ok=True)
        for kind, (names, rows) in tables.items():
            written[f"{ref.case.name}/{model}_{kind}.csv"] = _write_table(folder / f"{model}_{kind}.csv", names, rows)
        opt = folder / f"{model}_ref.opt"
        opt.write_text("".join(f"{k}, {v!r}\n" for k, v in ref.opt.items()))
        (folder / "ReadMe.txt").write_text(ref.readme[model])
        written[f"{ref.case.name}/{model}_ref.opt"] = opt
    meta = case_dir / "case.json"
    meta.write_text(json.dumps(ref.meta, indent=1) + "\n")
    written[f"{ref.case.name}/case.json"] = meta
    return written


def write_cross_check(out_dir: str | Path, cases=None) -> dict[str, Path]:
    """Write the cross-check files of ``cases`` (names; default all of :data:`CASES`) into
    ``out_dir/cross-check/``; returns ``{"cross-check": folder}`` (for the build's listing)."""
    root = Path(out_dir) / CROSS_CHECK_DIR
    for name in cases or CASES:
        write_case(reference(CASES[name]), root / name)
    return {"cross-check references": root}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m build_scripts.cross_check", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="build/fmus", help="output folder (default build/fmus)")
    args = parser.parse_args(argv)
    for name, path in write_cross_check(args.out).items():
        print(f"{name}: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
