"""Per-step cost of each FMU: its Python slave class stepped directly, the FMU under fmpy's FMU2Slave,
and fmpy's ``simulate_fmu`` on the one FMU.

Run: ``.venv/bin/python bench/bench_fmu.py [--steps 5000]``. Prints microseconds per step and the
ratios to the direct Python loop; asserts nothing (timings on a shared 2-core machine are not a
test). One "step" is what a master does per communication step: set the inputs, doStep, get the
outputs. The FMUs are built into a temporary folder first.
"""
from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from build_scripts.build import build_fmus  # noqa: E402

PI = math.pi

#: per FMU: (inputs with a value to set each step, outputs read each step, start values)
CASES = {
    "AcrobatPlant": ({"u": 2.0}, ("psi", "theta", "psi_dot", "theta_dot", "angular_momentum", "inertia"), {}),
    "AcrobatController": ({"psi": 0.0, "theta": PI / 2}, ("u", "phase", "t_next_switch", "u_next"), {}),
    "AcrobatController(feedback)": ({"psi": 0.0, "theta": PI / 2}, ("u", "phase", "t_next_switch", "u_next"),
                                    {"feedback": True}),
}


def _split(vr_types, names):
    by_type: dict[str, list[int]] = {}
    for n in names:
        vr, kind = vr_types[n]
        by_type.setdefault(kind, []).append(vr)
    return by_type


def bench_direct(model: str, steps: int, h: float) -> float:
    """The slave class in this interpreter: set_real, do_step, get_real (no C++, no ctypes)."""
    sys.path.insert(0, str(ROOT / "fmu_src"))
    import acrobat_controller_fmu
    import acrobat_plant_fmu

    cls = {"AcrobatPlant": acrobat_plant_fmu.AcrobatPlant}.get(model, acrobat_controller_fmu.AcrobatController)
    inputs, outputs, start = CASES[model]
    slave = cls(instance_name="bench", resources=None)
    vr_types = {v.name: (v.value_reference, type(v).__name__) for v in slave.vars.values()}
    for name, value in start.items():
        getattr(slave, f"set_{vr_types[name][1].lower()}")([vr_types[name][0]], [value])
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    in_vrs = [vr_types[n][0] for n in inputs]
    in_vals = list(inputs.values())
    out = _split(vr_types, outputs)
    t0 = time.perf_counter()
    for k in range(steps):
        slave.set_real(in_vrs, in_vals)
        slave.do_step(k * h, h)
        for kind, vrs in out.items():
            getattr(slave, f"get_{kind.lower()}")(vrs)
    return (time.perf_counter() - t0) / steps


def bench_fmu2slave(model: str, fmu: Path, steps: int, h: float) -> float:
    """The FMU binary under fmpy.fmi2.FMU2Slave: setReal, doStep, getReal/getInteger."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu))
    f = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)), modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="bench")
    f.instantiate()
    vr_types = {v.name: (v.valueReference, v.type) for v in md.modelVariables}
    inputs, outputs, start = CASES[model]
    for name, value in start.items():
        vr, kind = vr_types[name]
        getattr(f, f"set{kind}")([vr], [value])
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    in_vrs = [vr_types[n][0] for n in inputs]
    in_vals = list(inputs.values())
    out = _split(vr_types, outputs)
    t0 = time.perf_counter()
    for k in range(steps):
        f.setReal(in_vrs, in_vals)
        f.doStep(k * h, h)
        for kind, vrs in out.items():
            getattr(f, f"get{kind}")(vrs)
    elapsed = (time.perf_counter() - t0) / steps
    f.terminate()
    f.freeInstance()
    return elapsed


def bench_simulate(model: str, fmu: Path, steps: int, h: float) -> float:
    """fmpy.simulate_fmu on the one FMU (validation off; includes instantiate/initialize/result)."""
    from fmpy import simulate_fmu

    inputs, outputs, start = CASES[model]
    t0 = time.perf_counter()
    simulate_fmu(str(fmu), validate=False, stop_time=steps * h, output_interval=h, start_values=dict(start),
                 output=list(outputs))
    return (time.perf_counter() - t0) / steps


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000)
    args = parser.parse_args(argv)
    steps = args.steps
    h = 1.5 / steps  # the diver's default experiment, cut into `steps` communication steps
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        fmus = build_fmus(Path(tmp) / "fmus")
        print(f"build_fmus: {time.perf_counter() - t0:.2f} s for both FMUs")
        print(f"{steps} steps of h = {h:.3g} s each; microseconds per step (set inputs, doStep, get outputs)")
        print(f"{'FMU':30s} {'direct':>9s} {'FMU2Slave':>10s} {'simulate':>9s} {'FMU2Slave/direct':>17s} {'simulate/direct':>16s}")
        for model in CASES:
            fmu = fmus[model.split("(")[0]]
            direct = bench_direct(model, steps, h)
            slave = bench_fmu2slave(model, fmu, steps, h)
            sim = bench_simulate(model, fmu, steps, h)
            print(f"{model:30s} {direct * 1e6:9.1f} {slave * 1e6:10.1f} {sim * 1e6:9.1f} "
                  f"{slave / direct:17.2f} {sim / direct:16.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
