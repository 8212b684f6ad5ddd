"""Test FMU: a level signal v switched on at t_on and off at t_off, announcing both instants.

v(t) = 1 for t_on <= t < t_off, else 0, evaluated at the end of each step with an exact
comparison (no tolerance): it switches exactly at t_on only if the master ends a step exactly
there. Outputs t_next_on / t_next_off hold the absolute announced instants, as time-event
outputs (once passed, an instant not after the current time announces nothing; every output
stays finite, as the master requires of outputs it records).
"""

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Initial

from cosim_testkit import declare_output_dependencies, guard_runtime_exit


class CosimTestSchedule(Fmi2Slave):
    description = "Level signal with announced switch times for the co-simulation master's tests"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        guard_runtime_exit(self.resources)
        self.t_on = 0.25
        self.t_off = 0.75
        self.v = 0.0
        self.t_next_on = 0.0
        self.t_next_off = 0.0
        self._t0 = 0.0
        for name in ("t_on", "t_off"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                        initial=Fmi2Initial.exact, description=f"switch instant {name}"))
        self.register_variable(Real("v", causality=Fmi2Causality.output, description="level"))
        self.register_variable(Integer("level", causality=Fmi2Causality.output, variability=Fmi2Variability.discrete,
                                       description="v as an Integer", getter=lambda: int(self.v)))
        self.register_variable(Boolean("on", causality=Fmi2Causality.output, variability=Fmi2Variability.discrete,
                                       description="v as a Boolean", getter=lambda: self.v == 1.0))
        self.register_variable(Real("t_next_on", causality=Fmi2Causality.output, description="announced t_on"))
        self.register_variable(Real("t_next_off", causality=Fmi2Causality.output, description="announced t_off"))

    def _update(self, t):
        self.v = 1.0 if self.t_on <= t < self.t_off else 0.0
        self.t_next_on = self.t_on
        self.t_next_off = self.t_off

    def exit_initialization_mode(self):
        self._update(self._t0)

    def setup_experiment(self, start_time, stop_time, tolerance):
        self._t0 = start_time

    def do_step(self, current_time, step_size):
        self._update(current_time + step_size)
        return True

    def to_xml(self, model_options=dict()):
        return declare_output_dependencies(super().to_xml(model_options),
                                           {"v": [], "level": [], "on": [], "t_next_on": [], "t_next_off": []})
