"""Test FMU: static gain y = k*u. It declares no output dependencies (pythonfmu's default), so an
importer must assume direct feedthrough u -> y."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Initial

from cosim_testkit import guard_runtime_exit


class CosimTestGain(Fmi2Slave):
    description = "Static gain for the co-simulation master's tests"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        guard_runtime_exit(self.resources)
        self.k = 1.0
        self.u = 0.0
        self.register_variable(Real("k", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                    initial=Fmi2Initial.exact, description="gain"))
        self.register_variable(Real("u", causality=Fmi2Causality.input, description="input"))
        self.register_variable(Real("y", causality=Fmi2Causality.output, description="k*u",
                                    getter=lambda: self.k * self.u))

    def do_step(self, current_time, step_size):
        return True
