"""Test FMU: a clock y = t that fails on purpose in the step that would pass t_fail.

mode = 1: do_step returns False (pythonfmu turns it into fmi2Discard and marks the FMU terminated)
          for a step past t_fail longer than h_ok; a shorter step is accepted.
mode = 2: do_step raises (pythonfmu turns any Python exception into fmi2Fatal).
Each failure logs one line first, so the master's error can quote it.
"""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status
from pythonfmu.enums import Fmi2Initial

from cosim_testkit import declare_output_dependencies, guard_runtime_exit


class CosimTestFaulty(Fmi2Slave):
    description = "Clock that discards or fails at t_fail for the co-simulation master's tests"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        guard_runtime_exit(self.resources)
        self.t_fail = 0.5
        self.mode = 1.0
        self.h_ok = 0.0
        self.y = 0.0
        self.register_variable(Real("t_fail", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                    initial=Fmi2Initial.exact, description="failure instant"))
        self.register_variable(Real("mode", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                    initial=Fmi2Initial.exact, description="1 = discard, 2 = raise"))
        self.register_variable(Real("h_ok", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                    initial=Fmi2Initial.exact, description="longest step accepted past t_fail"))
        self.register_variable(Real("y", causality=Fmi2Causality.output, description="time"))

    def do_step(self, current_time, step_size):
        t_end = current_time + step_size
        if t_end > self.t_fail and step_size > self.h_ok:
            if self.mode == 1.0:
                self.log(f"cannot step past t_fail = {self.t_fail} (asked t = {t_end})", Fmi2Status.discard)
                return False
            self.log(f"about to raise at t = {t_end}", Fmi2Status.error)
            raise RuntimeError(f"deliberate failure past t_fail = {self.t_fail}")
        self.y = t_end
        return True

    def to_xml(self, model_options=dict()):
        return declare_output_dependencies(super().to_xml(model_options), {"y": []})
