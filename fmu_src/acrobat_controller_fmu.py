"""AcrobatController: the paper's time-optimal posture control law as an FMI 2.0 co-simulation slave.

A thin wrapper over :mod:`controller` (bundled under ``resources/acrobat_bundle`` and imported in
isolation). Its code needs a CPython >= 3.10 and its standard library, nothing else: the scalar law
runs on :mod:`math` (``controller._arrays``), and no numpy is imported here. Two modes (Boolean
parameter ``feedback``):

* schedule (``feedback = false``, the default): at the first doStep with a valid measurement the
  time-optimal motion is solved once from the measured state (``controller.solve``, section III)
  and played back;
* state feedback (``feedback = true``): every output follows from the measured state at that
  instant (``controller.FeedbackLaw``: switching lines I/II (28)-(36) and the singular line),
  with the law's memory (phase, direction of the first arc) committed at each doStep.

Robustness (docs/robustness): ``robust_margin`` gives the feedback law switching lines of a
model ``1 + robust_margin`` times faster and ``robust_settle`` its final settling at ``x1 = 0``
(``controller.FeedbackLaw``'s ``margin`` and ``settle``; the law's sliding correction on the last
arc is always on). ``noise_std``/``noise_seed``/``noise_period`` add sensor noise to the measured
``psi, theta`` here, at the controller's input: the plant's outputs stay the truth that results
and arrival errors are taken from, and the noise is a function of (seed, time), so a rollback or a
restored FMU state replays it exactly.

All outputs are computed from the inputs when they are read (direct feedthrough of ``psi``,
``theta``): the command applied over ``[t, t + h]`` is the one for the state at ``t``, with no
hidden one-step delay. After arrival ``u = 0`` is held (only ``psi`` can be settled; ``theta``
keeps turning with the conserved angular momentum).

The first valid measurement (Boolean input ``measurement_valid``, start true: unconnected means
every measurement is the plant's). An importer that starts every input at 0/false and exchanges
nothing before the first step (``fmpy.ssp.simulate_ssp``) passes the plant's ``valid = true``
output as false at its first step: the measured ``psi = theta = 0`` are no measurement. A false is
honoured at the first doStep only, the one place where it can mean "the importer's start values":
fmpy.ssp sets every input the SSP lists, connected or not, so a listed but unconnected
``measurement_valid`` stays false for good, and the measurements after the first step are the
plant's all the same. At that first step the controller commands ``u = 0`` and announces nothing
(every announced time is the current time, which a plant ignores). Such an importer is a Jacobi master
(every link one step late), so at the first valid measurement ``q(t)`` the plant is flying this
``u = 0`` over ``[t, t + h]`` as well: the schedule is solved from the state that step reaches,
``psi(t)``, ``theta(t) + P0 h/(M1 + A1 cos psi(t))`` (the exact flow (3) for ``u = 0``), and starts at
``t + h``, where its first command reaches the plant. The arrival is then exact, less than two
steps later than with a start-up exchange (fmpy.ssp, the diver at 10 ms: 15.4 ms). Feedback mode simply decides from the first valid measurement on.

The schedule committed to at the first doStep is the one the outputs already announced when the
master read them at that time (in initialization mode, say) and changed the inputs afterwards: a
Gauss-Seidel master that steps the plant first hands the controller ``q(t + h)`` at its time ``t``,
and the plant is flying the announced schedule, not one planned from that later posture.
"""
from __future__ import annotations

import math
import operator

import acrobat_fmu_description as fmu_description
import acrobat_fmu_workarounds as workarounds
from acrobat_fmu_support import AcrobatSlave

# pythonfmu 0.7.0 re-runs this script's text in the cached module's globals at every
# instantiation, with ``__file__`` still naming the first extraction folder (which libcosim and
# ecos delete after a run): import the bundle only once per process, or a second run segfaults.
_MODULES = globals().get("_MODULES") or workarounds.isolated_import(workarounds.bundle_root(__file__), ("controller",))
_controller = _MODULES["controller"]
Phase = _controller.Phase

PI = math.pi
#: the law's own bounds (what check() refuses outside), written as the variables' min/max
BODY_MIN, BODY_MAX = _MODULES["controller.body"].BODY_RANGE
RATE_MIN, RATE_MAX = _MODULES["controller.canonical"].MOTION_RANGE
THETA_LIMIT = _MODULES["controller.canonical"].THETA_LIMIT
#: the defaults: the paper's diver (III-B), from the one place they are written
_EXAMPLE = _MODULES["controller.example"]
_DIVER = _EXAMPLE.BODY
Var = fmu_description.Variable  # the same record as plant.Variable (no plant bundled: it needs numpy)


def _param(name, unit, description, start, min=None, max=None):  # noqa: A002  (FMI's names)
    return Var(name, "parameter", "fixed", "Real", unit, description, float(start), min, max)


def _out(name, unit, description, type_="Real", variability="continuous", min=None, max=None):  # noqa: A002
    start = {"Real": 0.0, "Integer": 0, "Boolean": False}[type_]
    return Var(name, "output", variability, type_, unit, description, start, min, max)


_VARIABLES = (
    # body (trunk) and leg, Fig. 1, (2); defaults: the paper's diver (III-B)
    _param("M", "kg", "Mass of the body (trunk); must be > 0", _DIVER.M, min=BODY_MIN, max=BODY_MAX),
    _param("L", "m", "Distance from the joint to the body's CM; must be > 0", _DIVER.L, min=BODY_MIN, max=BODY_MAX),
    _param("J_L", "kg.m2", "Moment of inertia of the body about its own CM; must be > 0", _DIVER.J_L, min=BODY_MIN, max=BODY_MAX),
    _param("m", "kg", "Mass of the leg; must be > 0", _DIVER.m, min=BODY_MIN, max=BODY_MAX),
    _param("l", "m", "Distance from the joint to the leg's CM; must be > 0", _DIVER.l, min=BODY_MIN, max=BODY_MAX),
    _param("J_l", "kg.m2", "Moment of inertia of the leg about its own CM; must be > 0", _DIVER.J_l, min=BODY_MIN, max=BODY_MAX),
    _param("P0", "kg.m2/s", "Angular momentum about the whole robot's CM, conserved (1); must be != 0", _EXAMPLE.P0),
    _param("u_max", "rad/s", "Bound |u| <= u_max of the joint rate (the control constraint); must be > 0", _EXAMPLE.U_MAX,
           min=RATE_MIN, max=RATE_MAX),
    _param("psi_r", "rad", "Target joint angle psi_r, in [-pi, pi] (0 straight, +-pi folded)", _EXAMPLE.Q_R[0], min=-PI, max=PI),
    _param("theta_r", "rad", "Target body angle theta_r (shifted by 2 k pi unless reachable, see k_shift)", _EXAMPLE.Q_R[1],
           min=-THETA_LIMIT, max=THETA_LIMIT),
    _param(
        "fold_margin", "rad",
        "Remark 1's margin a: singular arcs at psi = +-(pi - a) instead of the folded posture; in [0, pi)",
        0.0, min=0.0, max=PI,
    ),
    Var("feedback", "parameter", "fixed", "Boolean", "1",
        "false: play back the schedule solved from the measured state at the first step; "
        "true: state feedback from the measured state at every step", False),
    Var("target_modulo", "parameter", "fixed", "Boolean", "1",
        "false: keep theta_r if reachable, else the nearest 2 k pi shift ahead; "
        "true: theta_r modulo 2 pi, the shift of least time", False),
    # measured posture
    Var("psi", "input", "continuous", "Real", "rad", "Measured joint angle psi (plant output psi), in [-pi, pi]",
        _EXAMPLE.Q0[0], -PI, PI),
    Var("theta", "input", "continuous", "Real", "rad", "Measured absolute body angle theta (plant output theta)",
        _EXAMPLE.Q0[1]),
    # commands and predictions
    _out("u", "rad/s", "Joint-rate command d psi/dt for the step starting now (+-u_max on bang arcs, 0 singular/arrived)"),
    _out("phase", "1", "Arc of the motion: 1 first arc, 2 singular arc, 3 second arc, 4 arrived (u = 0 held)",
         "Integer", "discrete", 1, 4),
    _out("t_arrival", "s", "Predicted time of arrival at the target (time of arrival once arrived)"),
    _out("t_next_switch", "s", "Time of the next change of u (a switch or the arrival); equals t_arrival once arrived"),
    _out("u_next", "rad/s", "Joint rate from t_next_switch on (0 after the arrival)"),
    _out("x1", "rad", "Canonical coordinate x1 = psi - psi_r of the measured state (6)"),
    _out("x2", "rad", "Canonical coordinate x2 = theta + w(psi) - (theta_r + 2 pi k_shift + w(psi_r)) of the measured state (6)"),
    _out("switching_function", "rad",
         "Switching function of the current phase: negative inside it, rising through 0 at its end (feedback law)"),
    _out("k_shift", "1", "Target shift: the target body angle is theta_r + 2 pi k_shift", "Integer", "discrete"),
    # the rest of the announced schedule (at most 3 changes: switch 1, switch 2, arrival); appended
    # after the original outputs so that their value references stay the same
    _out("t_switch_2", "s",
         "Time of the second upcoming change of u (after t_next_switch); equals t_next_switch if there is none"),
    _out("u_after_2", "rad/s", "Joint rate from t_switch_2 on (equals u_next if there is no second change)"),
    _out("t_switch_3", "s",
         "Time of the third upcoming change of u (after t_switch_2); equals t_switch_2 if there is none"),
    _out("u_after_3", "rad/s", "Joint rate from t_switch_3 on (equals u_after_2 if there is no third change)"),
    # robustness (docs/robustness): appended last, so that every earlier value reference stays
    _param("robust_margin", "1",
           "Feedback only: switching lines of a model 1 + robust_margin times faster, so that a plant up to that much "
           "faster than the model stays correctable (0: the time-optimal law exactly); in [0, 1)", 0.0, min=0.0, max=1.0),
    _param("noise_std", "rad",
           "Sensor noise added to the measured psi and theta (independent, standard deviation at the noise knots); >= 0",
           0.0, min=0.0),
    Var("noise_seed", "parameter", "fixed", "Integer", "1",
        "Seed of the sensor noise: the noise is a function of (noise_seed, time), so a rollback replays it; "
        "in [0, 2^31)", 0, min=0),
    _param("noise_period", "s",
           "Sensor noise: independent Gaussian values every noise_period, linearly interpolated in between; >= 1e-9",
           1e-3, min=1e-9),
    Var("robust_settle", "parameter", "fixed", "Boolean", "1",
        "Feedback only: where x1 reaches 0 with x2 short of the target, hold u = 0 until x2 reaches it (exact arrival "
        "under model mismatch, O(h) later); false: arrive at x1 = 0", False),
    # appended last, so that every earlier value reference stays
    Var("measurement_valid", "input", "discrete", "Boolean", "1",
        "true: psi, theta are the plant's (connect the plant's output valid); false at the first doStep: no measurement "
        "yet (an importer that starts inputs at false without a start-up exchange): u = 0 over that step, nothing "
        "announced; a false at a later step is not used", True),
)

#: the upcoming changes of u announced (t_next_switch/u_next, t_switch_2/u_after_2, t_switch_3/u_after_3):
#: controller.law.N_CHANGES of them, the most a time-optimal motion has left (switch, switch, arrival)
_padded = _MODULES["controller.law"].padded_changes
_noise = _MODULES["controller.noise"].sensor_noise
_coast = _MODULES["controller.law"].coast

_BODY = ("M", "L", "J_L", "m", "l", "J_l")
_PROBLEM = _BODY + ("P0", "u_max", "psi_r", "theta_r", "fold_margin", "target_modulo", "feedback", "robust_margin",
                      "robust_settle")
_OUTPUT_NAMES = tuple(v.name for v in _VARIABLES if v.causality == "output")
_problem_key = operator.itemgetter(*_PROBLEM)  # the parameters a plan depends on, as a tuple


def _same_time(a: float, b: float) -> bool:
    """``a`` and ``b`` are the same float, bit for bit (``0.0`` is not ``-0.0``)."""
    return a == b and (a != 0.0 or math.copysign(1.0, a) == math.copysign(1.0, b))


def _measured(values, t: float) -> tuple[float, float]:
    """The posture the controller sees: the inputs ``psi, theta`` plus the sensor noise (if any)."""
    std = values["noise_std"]
    if std == 0.0:
        return values["psi"], values["theta"]
    seed, period = values["noise_seed"], values["noise_period"]
    return values["psi"] + _noise(std, seed, period, t, 0), values["theta"] + _noise(std, seed, period, t, 1)


#: controller.solve's argument names -> this FMU's variable names (for error messages)
_FIELD_NAMES = {"q0[0]": "psi", "q0[1]": "theta", "q_r[0]": "psi_r", "q_r[1]": "theta_r", "margin": "robust_margin"}


class _fmu_names:
    """Re-raise a ``ParameterError`` of the controller package under the FMU's variable name."""

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        if isinstance(exc, _controller.ParameterError) and exc.field in _FIELD_NAMES:
            raise _controller.ParameterError(_FIELD_NAMES[exc.field], exc.value, exc.allowed) from None
        return False


def _check_measured(values) -> None:
    for name in ("psi", "theta"):
        if not math.isfinite(values[name]):
            raise _controller.ParameterError(name, values[name], "the measured posture must be finite (rad)")


class AcrobatController(AcrobatSlave):
    """Time-optimal posture control (section III): inputs the measured ``psi, theta``, output ``u`` and its plan."""

    VARIABLES = _VARIABLES
    FEEDTHROUGH = {name: ("psi", "theta", "measurement_valid") for name in _OUTPUT_NAMES}
    DEFAULT_EXPERIMENT = {"startTime": 0.0, "stopTime": 1.5, "stepSize": 0.01}
    MODEL_DESCRIPTION = (
        "Time-optimal posture control of a two-link free-flying acrobat (Mita, Hyon, Nam 2001): "
        "bang-bang/singular law from the measured posture, as a schedule or as state feedback. "
        "Needs CPython >= 3.10 with its standard library only (no numpy, no other package); "
        "see documentation/index.html for the variables and how to couple it (acrobat.ssp)"
    )

    # ---- helpers ----------------------------------------------------------------------------
    def _problem(self, values):
        body = _controller.Body(*(values[n] for n in _BODY))
        return body, (values["psi_r"], values["theta_r"])

    def _plan(self, values, q0):
        """``(Solution, FeedbackLaw, direction of the first arc)`` from ``q0``, cached per
        (parameters, q0); deterministic."""
        key = (_problem_key(values), tuple(q0))
        cache = self._derived
        hit = cache.get(key)
        if hit is None:
            body, q_r = self._problem(values)
            with _fmu_names():
                solution = _controller.solve(
                    body, values["P0"], values["u_max"], q0, q_r,
                    target="modulo" if values["target_modulo"] else "nearest", fold_margin=values["fold_margin"],
                )
                # the robustness margin is the feedback law's; the schedule's outputs keep the optimal lines
                feedback = values["feedback"]
                law = _controller.FeedbackLaw.for_solution(solution, margin=values["robust_margin"] if feedback else 0.0,
                                                           settle=bool(values["robust_settle"] and feedback))
            hit = (solution, law, solution.direction)
            if len(cache) > 8:
                cache.clear()
            cache[key] = hit
        return hit

    # ---- the AcrobatSlave contract ----------------------------------------------------------
    def check(self, values):
        with _fmu_names():
            body, q_r = self._problem(values)
            _controller.canonical.check_problem(values["P0"], values["u_max"], (0.0, 0.0), q_r, values["fold_margin"])
        margin = values["robust_margin"]
        if not 0.0 <= margin < 1.0:  # NaN too
            raise _controller.ParameterError("robust_margin", margin, "must lie in [0, 1)")
        if not 0.0 <= values["noise_std"] < math.inf:
            raise _controller.ParameterError("noise_std", values["noise_std"], "must be finite and >= 0 (rad)")
        if not 1e-9 <= values["noise_period"] < math.inf:
            raise _controller.ParameterError("noise_period", values["noise_period"], "must be finite and >= 1e-9 (s)")
        if not 0 <= values["noise_seed"] < 2**31:  # the problem file's bound (acrobat.problem: natural)
            raise _controller.ParameterError("noise_seed", values["noise_seed"], "must be an integer in [0, 2^31)")

    def rebuild_cache(self, values, internal):
        return {}

    def initial_internal(self, values, start_time):
        return {
            "frozen": False,  # schedule solved / law's k_shift fixed (at the first doStep with a valid measurement)
            "waited": False,  # a doStep came before any valid measurement (no start-up exchange)
            "q_start": (0.0, 0.0),
            "t_start": start_time,
            "phase": int(Phase.FIRST_ARC),  # the feedback law's memory, committed at each doStep
            "direction": 0,
            "arrived_time": math.nan,
            "predicted_arrival": math.inf,  # feedback: t_arrival predicted at the last doStep
            "last_phase": 0,  # for logEvents
        }

    def compute_outputs(self, values, internal):
        _check_measured(values)  # a NaN input reads as NaN outputs with this reason, not a conversion error
        result = self._evaluate(values, internal)
        self._memo = (internal, result)  # the step from this state reuses it (see step)
        if not internal["frozen"] and result[1] is not None and not values["feedback"]:
            # the schedule these outputs announce: the one the first doStep commits to (see step)
            self._announced = (internal["t"], _measured(values, internal["t"]))
        return result[0]

    def _set_fmu_state(self, state):
        self._announced = None  # announced from the state left behind
        super()._set_fmu_state(state)

    def _waiting_outputs(self, values, internal):
        """Outputs before the first valid measurement: ``u = 0``, nothing announced (every announced
        time is now, at or before the step a plant takes next), canonical coordinates of the inputs
        as they are for the unshifted target, switching function -1 (no switch ahead)."""
        t = internal["t"]
        body, q_r = self._problem(values)
        c = _controller.Canonical(body, values["P0"], values["u_max"], q_r[0], q_r[1], values["fold_margin"])
        x1, x2 = c.x_from_q(values["psi"], values["theta"])
        outputs = {"u": 0.0, "phase": int(Phase.FIRST_ARC), "t_arrival": t, "t_next_switch": t, "u_next": 0.0,
                   "t_switch_2": t, "u_after_2": 0.0, "t_switch_3": t, "u_after_3": 0.0,
                   "x1": x1, "x2": x2, "switching_function": -1.0, "k_shift": 0}
        return outputs, None, int(Phase.FIRST_ARC), 0

    @staticmethod
    def _waits_now(values, internal) -> bool:
        """The doStep from this state has no measurement: the first one, with measurement_valid false."""
        return not values["measurement_valid"] and not internal["frozen"] and not internal["waited"]

    def _evaluate(self, values, internal):
        if not internal["frozen"] and (internal["waited"] or not values["measurement_valid"]):
            # before the first doStep without a measurement, and after it until the next doStep plans:
            # the u = 0 a Jacobi master hands the plant for the step after the wait
            return self._waiting_outputs(values, internal)
        return self._evaluate_law(values, internal)

    def _evaluate_law(self, values, internal):
        t = internal["t"]
        q = _measured(values, t)
        if internal["frozen"]:
            q0, t_start = internal["q_start"], internal["t_start"]
        else:
            q0, t_start = q, t
        solution, law, first_direction = self._plan(values, q0)
        if not values["feedback"]:
            # absolute times (t < t_start + t_end), as announced: see Solution.arc_index
            phase = solution.phase(t, t_start)
            u = solution.control(t, t_start)
            t_arrival = t_start + solution.T
            changes = solution.upcoming_changes(t, t_start)
            decision = law.decide(q, phase, first_direction)
            direction = decision.direction
        else:
            phase_in = Phase(internal["phase"]) if internal["frozen"] else Phase.FIRST_ARC
            direction_in = internal["direction"] if internal["frozen"] else 0
            decision = law.decide(q, phase_in, direction_in)
            phase, u, direction = decision.phase, decision.u, decision.direction
            if phase == Phase.ARRIVED:
                arrived = internal["arrived_time"]
                if phase_in != Phase.ARRIVED or math.isnan(arrived):
                    # seen at this communication point; the arrival itself was predicted on the last arc
                    predicted = internal["predicted_arrival"]
                    arrived = predicted if predicted <= t else t
                t_arrival = arrived
                changes = _padded([(arrived, 0.0)])
            else:
                t_arrival = t + decision.time_to_arrival
                changes = law.upcoming_changes(decision, t)
        (t_next, u_next), (t_2, u_2), (t_3, u_3) = changes
        outputs = {
            "u": u,
            "phase": int(phase),
            "t_arrival": t_arrival,
            "t_next_switch": t_next,
            "u_next": u_next,
            "t_switch_2": t_2,
            "u_after_2": u_2,
            "t_switch_3": t_3,
            "u_after_3": u_3,
            "x1": decision.x[0],
            "x2": decision.x[1],
            "switching_function": decision.switching_function,
            "k_shift": solution.k_shift,
        }
        return outputs, solution, int(phase), int(direction)

    def step(self, values, internal, t, h):
        _check_measured(values)
        memo = self._memo
        if (memo is not None and self._outputs is not None and memo[0] is self._internal
                and _same_time(memo[0]["t"], t)):
            # the outputs read since the last change of the inputs were computed from this very
            # state (parameters, inputs, internal state, time): the same evaluation, not redone
            outputs, solution, phase, direction = memo[1]
        else:
            outputs, solution, phase, direction = self._evaluate(values, internal)
        new = dict(internal)
        if self._waits_now(values, internal):  # no valid measurement yet: u = 0 over this step, nothing frozen
            self.event(f"t = {t!r} s: measurement_valid = false (no measurement yet: the importer exchanged no "
                       "values before this step); u = 0, nothing announced")
            new["waited"] = True
            return new
        if solution is None:  # the doStep after the wait: the law from this measurement on
            outputs, solution, phase, direction = self._evaluate_law(values, internal)
        if not internal["frozen"]:
            new["frozen"] = True
            q_start = tuple(float(v) for v in _measured(values, internal["t"]))  # as _evaluate saw it
            t_start = t
            announced = getattr(self, "_announced", None)
            if (not values["feedback"] and not internal["waited"] and announced is not None
                    and _same_time(announced[0], t) and announced[1] != q_start):
                # the master read the outputs (and handed them on) before it changed the inputs: a
                # Gauss-Seidel master that steps the plant first gives the controller q(t + h) here.
                # The schedule committed to is the one already announced, which the plant is flying.
                q_start = tuple(float(v) for v in announced[1])
                solution = self._plan(values, q_start)[0]
            if internal["waited"] and not values["feedback"]:
                # a Jacobi master without a start-up exchange: the plant flies the u = 0 read before
                # this step over [t, t + h]; the schedule starts where its first command arrives
                q_start, t_start = _coast(self._problem(values)[0], values["P0"], q_start, h), t + h
                solution = self._plan(values, q_start)[0]
            new["q_start"], new["t_start"] = q_start, t_start
            self.event(
                f"t = {t_start!r} s: plan from psi = {q_start[0]!r}, theta = {q_start[1]!r} rad: case {solution.case}, "
                f"k_shift = {solution.k_shift}, T = {solution.T!r} s, switches at "
                f"{[t_start + s for s in solution.switch_times]!r} s, mode {'feedback' if values['feedback'] else 'schedule'}"
            )
        if values["feedback"]:
            new["phase"], new["direction"] = phase, direction
        if phase == int(Phase.ARRIVED) and math.isnan(internal["arrived_time"]):
            new["arrived_time"] = outputs["t_arrival"]
        elif phase != int(Phase.ARRIVED):
            new["predicted_arrival"] = outputs["t_arrival"]
        if phase != internal["last_phase"]:
            if internal["last_phase"]:
                self.event(
                    f"t = {t!r} s: {Phase(internal['last_phase']).name} -> {Phase(phase).name}, u = {outputs['u']!r} rad/s"
                )
            new["last_phase"] = phase
        if not values["feedback"] and new["t_start"] <= t:
            t_start = new["t_start"]
            for ts in tuple(solution.switch_times) + (solution.T,):
                if t < t_start + ts < t + h:
                    self.event(f"t = {t_start + ts!r} s: scheduled switch inside the step [{t!r}, {t + h!r}] s "
                               "(the command changes at the next communication point)")
        return new


workarounds.keep_first_definitions()  # pythonfmu re-runs this file per instance: free the copies
