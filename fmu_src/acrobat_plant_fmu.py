"""AcrobatPlant: the two-link body's constraint dynamics (3) as an FMI 2.0 co-simulation slave.

A thin wrapper over :mod:`plant` (bundled under ``resources/acrobat_bundle`` and imported in
isolation): the variables are ``plant.PLANT_VARIABLES`` plus the optional announced switches
(``apply_switch``; ``t_switch``, ``u_after``, ``t_switch_2``, ``u_after_2``, ``t_switch_3``,
``u_after_3``); each doStep is the exact flow ``plant.flow`` of (3) for the joint rate held
constant over the step, so the result does not depend on the step size.

With ``apply_switch = true`` (the default) the plant applies the changes of u announced by the controller inside
its own step: each announced time with ``t < t_k < t + h`` (in order; times at or before the step
start, or at or after its end, are ignored) starts a piece flown exactly with ``u_after_k``, so the
coupled result is exact on any communication grid (even a fixed-step master's), also when two or
three changes (a singular arc shorter than the step, then the arrival) fall into one step. A
repeated change (same time, same u: the controller's padding) is a no-op. The announced times start
at -inf: an unconnected announced-switch input announces nothing, whatever the start time.

The Boolean output ``valid`` is always true: connected to the controller's ``measurement_valid``,
it tells the controller that ``psi, theta`` are the plant's, and not the 0 an importer starts every
input at when it exchanges no values before the first step (``fmpy.ssp``).
"""
from __future__ import annotations

import math

import acrobat_fmu_support as support

# pythonfmu 0.7.0 re-runs this script's text in the cached module's globals at every
# instantiation, with ``__file__`` still naming the first extraction folder (which libcosim and
# ecos delete after a run): import the bundle only once per process, or a second run segfaults.
_MODULES = globals().get("_MODULES") or support.isolated_import(support.bundle_root(__file__), ("controller", "plant"))
_plant = _MODULES["plant"]
_flow = _plant.flow_scalar  # plant.flow for floats (what it calls for them), without the array round trip
_output_values = _MODULES["plant._outputs"].output_values_scalar  # plant.outputs for floats calls it

_FOLD_SLACK = 1e-12  # rad: psi = +-pi reached by rounding is still the folded posture

_EXTRA_PARAMETERS = (
    _plant.Variable(
        "apply_switch", "parameter", "fixed", "Boolean", "1",
        "If true, apply the announced switches (inputs t_switch, u_after, t_switch_2, u_after_2, t_switch_3, "
        "u_after_3) inside the step that contains them (default); an unconnected one announces nothing",
        True,
    ),
)
_ANNOUNCED = (("t_switch", "u_after"), ("t_switch_2", "u_after_2"), ("t_switch_3", "u_after_3"))
_EXTRA_INPUTS = (
    _plant.Variable(
        "t_switch", "input", "continuous", "Real", "s",
        "Announced switch time (controller's t_next_switch); used only if apply_switch and t < t_switch < t + h",
        -math.inf,
    ),
    _plant.Variable(
        "u_after", "input", "continuous", "Real", "rad/s",
        "Joint rate from t_switch to the end of the step (controller's u_next); used only with apply_switch",
        0.0,
    ),
)
#: the second and third announced changes; after the outputs, so that the original value references stay
_MORE_INPUTS = (
    _plant.Variable(
        "t_switch_2", "input", "continuous", "Real", "s",
        "Second announced change time (controller's t_switch_2), >= t_switch; used only if apply_switch and "
        "t < t_switch_2 < t + h",
        -math.inf,
    ),
    _plant.Variable(
        "u_after_2", "input", "continuous", "Real", "rad/s",
        "Joint rate from t_switch_2 on (controller's u_after_2); used only with apply_switch",
        0.0,
    ),
    _plant.Variable(
        "t_switch_3", "input", "continuous", "Real", "s",
        "Third announced change time (controller's t_switch_3), >= t_switch_2; used only if apply_switch and "
        "t < t_switch_3 < t + h",
        -math.inf,
    ),
    _plant.Variable(
        "u_after_3", "input", "continuous", "Real", "rad/s",
        "Joint rate from t_switch_3 on (controller's u_after_3); used only with apply_switch",
        0.0,
    ),
)


#: appended last, so that every earlier value reference stays
_VALID = (
    _plant.Variable(
        "valid", "output", "discrete", "Boolean", "1",
        "Always true: psi, theta are the plant's state (connect to the controller's measurement_valid; an importer "
        "that starts inputs at false without a start-up exchange passes false before its first exchange)",
        True,
    ),
)


def _table():
    params = tuple(v for v in _plant.PLANT_VARIABLES if v.causality == "parameter")
    inputs = tuple(v for v in _plant.PLANT_VARIABLES if v.causality == "input")
    outputs = tuple(v for v in _plant.PLANT_VARIABLES if v.causality == "output")
    return params + _EXTRA_PARAMETERS + inputs + _EXTRA_INPUTS + outputs + _MORE_INPUTS + _VALID


_PLANT_PARAMETERS = tuple(v.name for v in _plant.PLANT_VARIABLES if v.causality == "parameter")


class AcrobatPlant(support.AcrobatSlave):
    """The body's dynamics (3): input the joint rate ``u``, outputs the posture, rates, checks, geometry."""

    VARIABLES = _table()
    UNIT_DEFINITIONS = _plant.UNIT_DEFINITIONS
    # rates and the angular momentum (1) use the u applied now; the posture and geometry do not
    FEEDTHROUGH = {"psi_dot": ("u",), "theta_dot": ("u",), "angular_momentum": ("u",)}
    DEFAULT_EXPERIMENT = {"startTime": 0.0, "stopTime": 1.5, "stepSize": 0.01}
    MODEL_DESCRIPTION = (
        "Two-link free-flying acrobat (Mita, Hyon, Nam 2001): constraint dynamics (3) with conserved "
        "angular momentum (1), exact flow per step for the joint rate held constant"
    )

    # ---- the AcrobatSlave contract ----------------------------------------------------------
    def check(self, values):
        _plant.check_parameters({name: values[name] for name in _PLANT_PARAMETERS})

    def rebuild_cache(self, values, internal):
        params = _plant.check_parameters({name: values[name] for name in _PLANT_PARAMETERS})
        return params, _plant.body_from(params)

    def initial_internal(self, values, start_time):
        params = _plant.check_parameters({name: values[name] for name in _PLANT_PARAMETERS})
        psi, theta = (float(x) for x in _plant.initial_state(params))
        return {"psi": psi, "theta": theta, "fold_warned": False}

    def compute_outputs(self, values, internal):
        params, body = self._derived
        t = internal["t"] - internal["start_time"]  # time since take-off
        psi, theta, u = internal["psi"], internal["theta"], values["u"]
        if type(t) is float and type(psi) is float and type(theta) is float and type(u) is float:
            # what plant.outputs computes for floats, without its copy into table order
            return dict(_output_values(t, psi, theta, u, body, params), valid=True)
        return dict(_plant.outputs(t, (psi, theta), u, body, params), valid=True)

    def step(self, values, internal, t, h):
        params, body = self._derived
        u = values["u"]
        if not math.isfinite(u):
            raise ValueError(f"`u` = {u!r}: must be a finite joint rate (rad/s)")
        q = (internal["psi"], internal["theta"])
        pieces = self._pieces(values, t, h) if values["apply_switch"] else []
        t_piece, u_piece = t, u
        for t_k, u_k in pieces:  # exact flow piece by piece, each with its u held constant
            if t_k > t_piece:
                q = _flow(q[0], q[1], u_piece, t_k - t_piece, body, params["P0"])
            if u_k != u_piece:
                self.event(f"t = {t_k!r} s: announced switch applied inside the step [{t!r}, {t + h!r}] s, "
                           f"u = {u_piece!r} -> {u_k!r} rad/s")
            t_piece, u_piece = t_k, u_k
        if pieces:
            q = _flow(q[0], q[1], u_piece, (t + h) - t_piece, body, params["P0"])
        elif h > 0.0:
            q = _flow(q[0], q[1], u, h, body, params["P0"])
        psi, theta = float(q[0]), float(q[1])
        new = dict(internal)
        if abs(psi) > math.pi + _FOLD_SLACK and not internal["fold_warned"]:
            self.warning(f"`psi` = {psi!r} rad at t = {t + h!r} s: left [-pi, pi], the joint passed the folded "
                         "posture (the leg went through the body); the dynamics go on but the motion is not physical")
            new["fold_warned"] = True
        new["psi"], new["theta"] = psi, theta
        return new

    @staticmethod
    def _pieces(values, t, h):
        """The announced changes ``(t_k, u_k)`` inside the open step ``(t, t + h)``, in order.

        Times at or before ``t`` (already passed, the arrival held after it, an input left at its
        start value 0) and at or after ``t + h`` (a later step's) are ignored. The times after ``t``
        must not decrease along ``t_switch, t_switch_2, t_switch_3`` and the rates inside the step
        must be finite, else the step is refused (``ValueError`` naming the input)."""
        pieces = []
        latest, latest_name = t, ""
        for name_t, name_u in _ANNOUNCED:
            t_k, u_k = values[name_t], values[name_u]
            if not t_k > t:
                continue  # NaN too
            if t_k < latest:
                raise ValueError(f"`{name_t}` = {t_k!r}: must be >= `{latest_name}` = {latest!r} s "
                                 "(the announced changes come in time order)")
            latest, latest_name = t_k, name_t
            if t_k < t + h:
                if not math.isfinite(u_k):
                    raise ValueError(f"`{name_u}` = {u_k!r}: must be a finite joint rate (rad/s)")
                pieces.append((t_k, u_k))
        return pieces


support.keep_first_definitions()  # pythonfmu re-runs this file per instance: free the copies
