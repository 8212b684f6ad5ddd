"""Test FMU: exact integrator y' = gain * u, y(0) = y0 (no direct feedthrough).

With u constant over a communication step the update y += gain*u*h is the exact solution, so
any difference from the analytic trajectory is the master's doing.
"""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Initial

from cosim_testkit import declare_output_dependencies, guard_runtime_exit


class CosimTestIntegrator(Fmi2Slave):
    description = "Exact integrator y' = gain*u for the co-simulation master's tests"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        guard_runtime_exit(self.resources)
        self.y0 = 0.0
        self.gain = 1.0
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("y0", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                    initial=Fmi2Initial.exact, description="initial value of y"))
        self.register_variable(Real("gain", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                    initial=Fmi2Initial.exact, description="rate gain"))
        self.register_variable(Real("u", causality=Fmi2Causality.input, description="rate input"))
        self.register_variable(Real("y", causality=Fmi2Causality.output, description="integral"))

    def exit_initialization_mode(self):
        self.y = self.y0

    def do_step(self, current_time, step_size):
        self.y += self.gain * self.u * step_size
        return True

    def to_xml(self, model_options=dict()):
        return declare_output_dependencies(super().to_xml(model_options), {"y": []})
