"""Test FMU: a clock y = t that misbehaves from t_fail on, and can record every call it gets.

mode = 1: do_step returns False (fmi2Discard, FMU marked terminated) for a step ending past t_fail
          that is longer than h_ok (h_ok = 0: every such step; the master cannot retry it away).
mode = 2: do_step raises past t_fail (pythonfmu turns it into fmi2Fatal).
mode = 3: y = NaN from the step that ends past t_fail on (fmi2OK: the FMU does not notice).
mode = 4: y = +inf likewise.
mode = 5: every step ending past t_fail takes ``delay`` seconds of wall clock (slow but returns).
mode = 6: the step that ends past t_fail never returns (sleeps an hour: a hung doStep).
mode = 7: the step that ends past t_fail kills the process with a segfault (reads address 0).

When the environment variable COSIM_TEST_CALL_LOG names a file, every call from the importer
(do_step, get/set, terminate, ...) is appended to it as one line "<instance> <call> [args]", so a
test can check which calls an instance got after it failed.
"""
import math
import os
import time

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Initial, Fmi2Status

from cosim_testkit import declare_output_dependencies, guard_runtime_exit


class CosimTestFaults(Fmi2Slave):
    description = "Clock with injectable faults (discard, fatal, NaN, inf, slow, hung) for the master's tests"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        guard_runtime_exit(self.resources)
        self.t_fail = 0.5
        self.mode = 1.0
        self.h_ok = 0.0
        self.delay = 0.0
        self.y = 0.0
        for name, text in (("t_fail", "fault instant"), ("mode", "1 discard, 2 raise, 3 NaN, 4 inf, 5 slow, 6 hang, 7 segfault"),
                           ("h_ok", "longest step accepted past t_fail (mode 1)"),
                           ("delay", "seconds of wall clock per step past t_fail (mode 5)")):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                        initial=Fmi2Initial.exact, description=text))
        self.register_variable(Real("y", causality=Fmi2Causality.output, description="time (or the fault)"))

    def _record(self, call, *args):
        path = os.environ.get("COSIM_TEST_CALL_LOG")
        if path:
            with open(path, "a") as f:
                f.write(" ".join([self.instance_name, call, *map(repr, args)]) + "\n")

    def do_step(self, current_time, step_size):
        self._record("do_step", current_time, step_size)
        t_end = current_time + step_size
        if t_end <= self.t_fail:
            self.y = t_end
            return True
        mode = int(self.mode)
        if mode == 1 and step_size > self.h_ok:
            self.log(f"cannot step past t_fail = {self.t_fail} (asked t = {t_end})", Fmi2Status.discard)
            return False
        if mode == 2:
            self.log(f"about to raise at t = {t_end}", Fmi2Status.error)
            raise RuntimeError(f"deliberate failure past t_fail = {self.t_fail}")
        if mode == 5:
            time.sleep(self.delay)
        if mode == 6:
            time.sleep(3600.0)
        if mode == 7:
            import ctypes
            ctypes.string_at(0)  # SIGSEGV: what a broken native FMU does to its host
        self.y = math.nan if mode == 3 else (math.inf if mode == 4 else t_end)
        return True

    def get_real(self, vrs):
        self._record("get_real", list(vrs))
        return super().get_real(vrs)

    def set_real(self, vrs, values):
        self._record("set_real", list(vrs))
        return super().set_real(vrs, values)

    def setup_experiment(self, start_time, stop_time, tolerance):
        self._record("setup_experiment")
        return super().setup_experiment(start_time, stop_time, tolerance)

    def enter_initialization_mode(self):
        self._record("enter_initialization_mode")
        return super().enter_initialization_mode()

    def exit_initialization_mode(self):
        self._record("exit_initialization_mode")
        return super().exit_initialization_mode()

    def terminate(self):
        self._record("terminate")
        return super().terminate()

    def _get_fmu_state(self):
        self._record("get_fmu_state")
        return super()._get_fmu_state()

    def _set_fmu_state(self, state):
        self._record("set_fmu_state")
        return super()._set_fmu_state(state)

    def to_xml(self, model_options=dict()):
        return declare_output_dependencies(super().to_xml(model_options), {"y": []})
