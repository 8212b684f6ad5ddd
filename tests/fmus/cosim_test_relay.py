"""Test FMU: bang-bang relay with hysteresis and a switching-function output.

Mode "up" gives u = u_up until the input y reaches hi, then mode "down" gives u = u_down until y
falls to lo. The mode flips as soon as an input value crosses the threshold (direct feedthrough
y -> u). The switching function s = hi - y (up) or lo - y (down) keeps its sign across a flip, so
each crossing shows as exactly one sign change to the master. With continuous = 1 it is evaluated
in the mode held before the latest input (continuous in time through the crossing); with
continuous = 0 in the mode after it (it jumps at the crossing: a harder case for root finding). The mode is Python-side state
that pythonfmu does not save by itself: ``_get_fmu_state``/``_set_fmu_state`` carry it.
"""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Initial

from cosim_testkit import declare_output_dependencies, guard_runtime_exit


class CosimTestRelay(Fmi2Slave):
    description = "Relay with hysteresis and switching function for the co-simulation master's tests"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        guard_runtime_exit(self.resources)
        self.hi = 1.0
        self.lo = -1.0
        self.u_up = 1.0
        self.u_down = -1.0
        self._y = 0.0
        self._up = True
        self.switches = 0.0
        self.continuous = 1.0
        self._s = self.hi - self._y
        for name, text in (("hi", "upper threshold"), ("lo", "lower threshold"), ("continuous", "1: s before flip"),
                           ("u_up", "output in mode up"), ("u_down", "output in mode down")):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                        initial=Fmi2Initial.exact, description=text))
        self.register_variable(Real("y", causality=Fmi2Causality.input, description="measured value",
                                    getter=lambda: self._y, setter=self._set_y))
        self.register_variable(Real("u", causality=Fmi2Causality.output, description="relay output",
                                    getter=lambda: self.u_up if self._up else self.u_down))
        self.register_variable(Real("switching_function", causality=Fmi2Causality.output,
                                    description="hi - y in mode up, lo - y in mode down",
                                    getter=self._switching_function))
        self.register_variable(Real("switches", causality=Fmi2Causality.output, description="number of mode flips"))

    def _mode_function(self):
        return (self.hi - self._y) if self._up else (self.lo - self._y)

    def _switching_function(self):
        return self._s if self.continuous else self._mode_function()

    def exit_initialization_mode(self):
        self._s = self._mode_function()

    def _set_y(self, value):
        self._y = value
        self._s = self._mode_function()
        if self._up and value >= self.hi:
            self._up = False
            self.switches += 1.0
        elif not self._up and value <= self.lo:
            self._up = True
            self.switches += 1.0

    def do_step(self, current_time, step_size):
        return True

    def _get_fmu_state(self):
        return {"y": self._y, "up": self._up, "switches": self.switches, "s": self._s}

    def _set_fmu_state(self, state):
        self._y = state["y"]
        self._up = state["up"]
        self.switches = state["switches"]
        self._s = state["s"]

    def to_xml(self, model_options=dict()):
        return declare_output_dependencies(super().to_xml(model_options),
                                           {"u": ["y"], "switching_function": ["y"], "switches": ["y"]})
