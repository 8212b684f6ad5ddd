"""Per-step cost of each FMU: the controller's Python slave class stepped directly, each FMU under fmpy's
FMU2Slave, and fmpy's ``simulate_fmu`` on the one FMU; then the coupled pair under our master (cosim)
against ``simulate_fmu`` on the controller alone (the plant is compiled C: with it the master and the
plant should be nearly free, target pair >= 0.8x the controller alone). The plant against the pythonfmu
plant it replaced: bench/bench_plant.py.

Run: ``.venv/bin/python bench/bench_fmu.py [--steps 5000] [--repeat 3] [--no-pair]``. Prints
microseconds per step and ratios; asserts nothing (timings on a shared 2-core machine are not a
test). Times are CPU time of this process (``time.process_time``), best of ``--repeat``: other
processes on the machine then stretch the wall clock but hardly these numbers (wall-clock rates are
printed too, for the pair). The FMUs are built into a temporary folder first.

One "step" is what a master does per communication step. Two orders are timed:

* ``set-step-get``: set the inputs, doStep, get the outputs (fmpy's ``simulate_fmu`` with an
  input). The controller then evaluates its law twice per step: once for the step (its inputs
  were just set) and once for the outputs read after it (new state).
* ``step-set-get`` (a co-simulation master: after the steps, the plant's new outputs are set into
  the controller and the controller's are read, then the next step): the controller evaluates
  once per step, and its doStep reuses the evaluation behind the outputs just read.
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
ORDERS = ("set-step-get", "step-set-get")


def _split(vr_types, names):
    by_type: dict[str, list[int]] = {}
    for n in names:
        vr, kind = vr_types[n]
        by_type.setdefault(kind, []).append(vr)
    return by_type


def _loop(set_real, do_step, gets, in_vrs, in_vals, steps, h, order):
    """CPU seconds per step of ``steps`` steps in ``order``. The controller's measured angle moves by
    1e-9 rad per step (new inputs every step, as in a loop with the plant); the plant's u is set to
    the same value (a master skips unchanged inputs, simulate_fmu sets them)."""
    vals = list(in_vals)
    moving = len(vals) > 1
    t0 = time.process_time()
    if order == "set-step-get":
        for k in range(steps):
            if moving:
                vals[0] += 1e-9
            set_real(in_vrs, vals)
            do_step(k * h, h)
            for get, vrs in gets:
                get(vrs)
    else:
        for k in range(steps):
            do_step(k * h, h)
            if moving:
                vals[0] += 1e-9
                set_real(in_vrs, vals)
            for get, vrs in gets:
                get(vrs)
    return (time.process_time() - t0) / steps


_SLAVE_MODULES: list = []


def _slave_modules():
    """The controller's slave script imported from fmu_src/ as the builder does, then taken out of
    ``sys.modules`` and ``sys.path`` again: the FMU binary loaded later in this process must import
    its own copy (all pythonfmu FMUs share one ``sys.modules``, docs/fmi-findings.md)."""
    if not _SLAVE_MODULES:
        import importlib

        names = ("acrobat_fmu_workarounds", "acrobat_fmu_state", "acrobat_fmu_description", "acrobat_fmu_support",
                 "acrobat_controller_fmu")
        path_before = list(sys.path)
        sys.path.insert(0, str(ROOT / "fmu_src"))
        try:
            _SLAVE_MODULES.extend(importlib.import_module(n) for n in names[-1:])
        finally:
            sys.path[:] = path_before
            for name in names:
                sys.modules.pop(name, None)
    return _SLAVE_MODULES


def bench_direct(model: str, steps: int, h: float, order: str = ORDERS[0]) -> float:
    """The slave class in this interpreter: set_real, do_step, get_real (no C++, no ctypes); NaN for the
    compiled plant, which has no Python class."""
    if model == "AcrobatPlant":
        return math.nan
    (controller_module,) = _slave_modules()
    cls = controller_module.AcrobatController
    inputs, outputs, start = CASES[model]
    slave = cls(instance_name="bench", resources=None)
    vr_types = {v.name: (v.value_reference, type(v).__name__) for v in slave.vars.values()}
    for name, value in start.items():
        getattr(slave, f"set_{vr_types[name][1].lower()}")([vr_types[name][0]], [value])
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    gets = [(getattr(slave, f"get_{kind.lower()}"), vrs) for kind, vrs in _split(vr_types, outputs).items()]
    return _loop(slave.set_real, slave.do_step, gets, [vr_types[n][0] for n in inputs], list(inputs.values()),
                 steps, h, order)


def bench_fmu2slave(model: str, fmu: Path, steps: int, h: float, order: str = ORDERS[0]) -> float:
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
    gets = [(getattr(f, f"get{kind}"), vrs) for kind, vrs in _split(vr_types, outputs).items()]
    elapsed = _loop(f.setReal, f.doStep, gets, [vr_types[n][0] for n in inputs], list(inputs.values()),
                    steps, h, order)
    f.terminate()
    f.freeInstance()
    return elapsed


def bench_simulate(model: str, fmu: Path, steps: int, h: float) -> float:
    """fmpy.simulate_fmu on the one FMU (validation off; includes instantiate/initialize/result)."""
    from fmpy import simulate_fmu

    inputs, outputs, start = CASES[model]
    t0 = time.process_time()
    simulate_fmu(str(fmu), validate=False, stop_time=steps * h, output_interval=h, start_values=dict(start),
                 output=list(outputs))
    return (time.process_time() - t0) / steps


def bench_pair(fmus: dict[str, Path], stop_time: float = 10.0, h: float = 1e-3) -> dict[str, float]:
    """The diver pair under cosim (acrobat.simulation, event master, schedule mode, everything
    recorded) and ``fmpy.simulate_fmu`` on the controller alone (all outputs recorded, its measured
    posture held at the start), both at ``h`` for ``stop_time``: CPU per step with the set-up
    subtracted (a 10 ms run of each), and wall rates (steps / wall clock, set-up included)."""
    from fmpy import simulate_fmu

    from acrobat.problem import diver_problem
    from acrobat.simulation import simulate_problem

    def pair(stop):
        c = time.process_time()
        run = simulate_problem(diver_problem(), fmus, step=h, stop_time=stop)
        return time.process_time() - c, run.summary["steps"], run.summary["steps"] / run.summary["wall_time_s"]

    def alone(stop):
        c, w = time.process_time(), time.perf_counter()
        rows = simulate_fmu(str(fmus["AcrobatController"]), stop_time=stop, output_interval=h, validate=False)
        return time.process_time() - c, len(rows), len(rows) / (time.perf_counter() - w)

    out = {}
    for name, run in (("pair", pair), ("simulate_fmu(controller)", alone)):
        run(0.01)  # first instantiation in this process: imports, extraction caches
        c0, n0, _ = run(0.01)
        c1, n1, wall_rate = run(stop_time)
        out[name] = (c1 - c0) / (n1 - n0)
        out[name + " wall"] = wall_rate
    return out


def bench_pair_isolated(fmu_dir: Path) -> dict[str, float]:
    """:func:`bench_pair` in a fresh child process: FMUs instantiated earlier in this one (the per-FMU
    rows above) stay alive in its interpreter and slow every later run down (measured: simulate_fmu
    about 1.5x slower after them), which is not what a user's first run sees."""
    import json
    import subprocess

    child = subprocess.run([sys.executable, __file__, "--pair-child", str(fmu_dir)], capture_output=True,
                           text=True, check=True)
    return json.loads(child.stdout.strip().splitlines()[-1])


def _best(fn, repeat):
    return min(fn() for _ in range(repeat))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--repeat", type=int, default=3, help="best of this many runs (default 3)")
    parser.add_argument("--no-pair", action="store_true", help="skip the coupled pair against simulate_fmu")
    parser.add_argument("--pair-child", type=Path, help=argparse.SUPPRESS)  # bench_pair_isolated's child
    args = parser.parse_args(argv)
    if args.pair_child:
        import json

        fmus = {name: args.pair_child / f"{name}.fmu" for name in ("AcrobatController", "AcrobatPlant")}
        print(json.dumps(bench_pair(fmus)))
        return 0
    steps, rep = args.steps, args.repeat
    h = 1.5 / steps  # the diver's default experiment, cut into `steps` communication steps
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        fmus = build_fmus(Path(tmp) / "fmus")
        print(f"build_fmus: {time.perf_counter() - t0:.2f} s for both FMUs")
        print(f"{steps} steps of h = {h:.3g} s each; CPU microseconds per step, best of {rep}")
        print(f"{'FMU':30s} {'order':13s} {'direct':>8s} {'FMU2Slave':>10s} {'simulate':>9s} {'FMU2Slave/direct':>17s}")
        for model in CASES:
            fmu = fmus[model.split("(")[0]]
            for order in ORDERS:
                direct = bench_direct(model, steps, h, order) if model == "AcrobatPlant" else _best(
                    lambda: bench_direct(model, steps, h, order), rep)
                slave = _best(lambda: bench_fmu2slave(model, fmu, steps, h, order), rep)
                sim = _best(lambda: bench_simulate(model, fmu, steps, h), rep) if order == ORDERS[0] else math.nan
                sim_text = f"{sim * 1e6:9.1f}" if math.isfinite(sim) else f"{'':9s}"
                print(f"{model:30s} {order:13s} {direct * 1e6:8.1f} {slave * 1e6:10.1f} {sim_text} {slave / direct:17.2f}")
        if not args.no_pair:
            runs = [bench_pair_isolated(Path(tmp) / "fmus") for _ in range(rep)]
            best = {k: (min if "wall" not in k else max)(r[k] for r in runs) for k in runs[0]}
            pair, alone = best["pair"], best["simulate_fmu(controller)"]
            print("coupled pair (cosim, event master, 1 ms, 10 s) against simulate_fmu on the controller alone:")
            print(f"  CPU per step: pair {pair * 1e6:.1f} us, simulate_fmu(controller) {alone * 1e6:.1f} us; "
                  f"pair rate / controller-alone rate = {alone / pair:.3f} (target >= 0.8)")
            print(f"  wall (set-up included): pair {best['pair wall']:.0f} steps/s, simulate_fmu(controller) "
                  f"{best['simulate_fmu(controller) wall']:.0f} steps/s; ratio "
                  f"{best['pair wall'] / best['simulate_fmu(controller) wall']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
