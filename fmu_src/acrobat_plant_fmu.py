"""AcrobatPlant: the two-link body's constraint dynamics (3) as an FMI 2.0 co-simulation slave.

A thin wrapper over :mod:`plant` (bundled under ``resources/acrobat_bundle`` and imported in
isolation): the variables are ``plant.PLANT_VARIABLES`` plus the optional announced switch
(``apply_switch``, ``t_switch``, ``u_after``); each doStep is the exact flow ``plant.flow`` of (3)
for the joint rate held constant over the step, so the result does not depend on the step size.

With ``apply_switch = true`` the plant applies a switch announced by the controller inside its own
step: if ``t < t_switch < t + h`` it flows with ``u`` up to ``t_switch`` and with ``u_after`` from
there, so the coupled result is exact on any communication grid (even a fixed-step master's).
"""
from __future__ import annotations

import math

import acrobat_fmu_support as support

# pythonfmu 0.7.0 re-runs this script's text in the cached module's globals at every
# instantiation, with ``__file__`` still naming the first extraction folder (which libcosim and
# ecos delete after a run): import the bundle only once per process, or a second run segfaults.
_MODULES = globals().get("_MODULES") or support.isolated_import(support.bundle_root(__file__), ("controller", "plant"))
_plant = _MODULES["plant"]

_FOLD_SLACK = 1e-12  # rad: psi = +-pi reached by rounding is still the folded posture

_EXTRA_PARAMETERS = (
    support.Var(
        "apply_switch", "parameter", "fixed", "Boolean", "1",
        "If true, apply the announced switch (inputs t_switch, u_after) inside the step that contains it",
        False,
    ),
)
_EXTRA_INPUTS = (
    support.Var(
        "t_switch", "input", "continuous", "Real", "s",
        "Announced switch time (controller's t_next_switch); used only if apply_switch and t < t_switch < t + h",
        0.0,
    ),
    support.Var(
        "u_after", "input", "continuous", "Real", "rad/s",
        "Joint rate from t_switch to the end of the step (controller's u_next); used only with apply_switch",
        0.0,
    ),
)


def _table():
    params = tuple(v for v in _plant.PLANT_VARIABLES if v.causality == "parameter")
    inputs = tuple(v for v in _plant.PLANT_VARIABLES if v.causality == "input")
    outputs = tuple(v for v in _plant.PLANT_VARIABLES if v.causality == "output")
    return params + _EXTRA_PARAMETERS + inputs + _EXTRA_INPUTS + outputs


_PLANT_PARAMETERS = tuple(v.name for v in _plant.PLANT_VARIABLES if v.causality == "parameter")


class AcrobatPlant(support.AcrobatSlave):
    """The body's dynamics (3): input the joint rate ``u``, outputs the posture, rates, checks, geometry."""

    VARIABLES = _table()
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
        return _plant.outputs(t, (internal["psi"], internal["theta"]), values["u"], body, params)

    def step(self, values, internal, t, h):
        params, body = self._derived
        u = values["u"]
        if not math.isfinite(u):
            raise ValueError(f"`u` = {u!r}: must be a finite joint rate (rad/s)")
        q = (internal["psi"], internal["theta"])
        t_switch, u_after = values["t_switch"], values["u_after"]
        if values["apply_switch"] and t < t_switch < t + h:
            if not math.isfinite(u_after):
                raise ValueError(f"`u_after` = {u_after!r}: must be a finite joint rate (rad/s)")
            q = _plant.flow(q, u, t_switch - t, body, params["P0"])
            q = _plant.flow(q, u_after, (t + h) - t_switch, body, params["P0"])
            self.event(f"t = {t_switch!r} s: announced switch applied inside the step [{t!r}, {t + h!r}] s, "
                       f"u = {u!r} -> {u_after!r} rad/s")
        elif h > 0.0:
            q = _plant.flow(q, u, h, body, params["P0"])
        psi, theta = float(q[0]), float(q[1])
        new = dict(internal)
        if abs(psi) > math.pi + _FOLD_SLACK and not internal["fold_warned"]:
            self.warning(f"`psi` = {psi!r} rad at t = {t + h!r} s: left [-pi, pi], the joint passed the folded "
                         "posture (the leg went through the body); the dynamics go on but the motion is not physical")
            new["fold_warned"] = True
        new["psi"], new["theta"] = psi, theta
        return new
