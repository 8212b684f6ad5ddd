"""Benchmark: the acrobat co-simulation (controller FMU + plant FMU under cosim), all numbers from one run.

    python bench/bench_cosim.py [--seconds 10] [--repeat 3]

Prints three tables:

1. step rates at h = 1 ms (communication steps per second of wall clock): our master on the coupled
   pair (event mode and fixed-step mode, set-up and recording of every output included), against
   ``fmpy.simulate_fmu`` on the plant FMU ALONE (constant u from a start value, the same step and
   duration, set-up and recording included) and libcosim on the same pair (its fixed-step algorithm,
   in a child process; the stepping alone, so the comparison is conservative for us). Targets: our
   master >= 0.5 x fmpy's single-FMU rate, and faster than libcosim. Best of ``--repeat`` (the
   machine is shared). For scale: the controller FMU alone in simulate_fmu, the two single-FMU times
   added (what the pair costs in the FMUs themselves, whatever the master) and a hand-written loop on
   fmpy's FMU2Slave doing only the exchange, the two doSteps and the output reads;
2. arrival error against the closed form (paper's example, III-B) of the event master and of the
   fixed-step baseline at h = 50, 10, 1 ms, in both controller modes, and the gain;
3. wall time of the README's main command, ``acrobat simulate --out DIR --plot`` (the diver through
   both FMUs, results and pictures), run as a subprocess of ``.venv/bin/acrobat`` with the FMUs already
   built, and its two parts measured in this process (simulate_problem, pictures).

The FMUs are built fresh into a temporary folder (``build_scripts.build.build_fmus``).
"""
from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "tests"), str(ROOT)]

from importer_helpers import PAIR_CONNECTIONS, pair_models, pair_start_values, run_isolated  # noqa: E402

from acrobat.problem import diver_problem  # noqa: E402
from acrobat.simulation import simulate_problem  # noqa: E402

H = 1e-3  # s: the step of the rate comparison


def hand_loop(fmus: dict[str, Path], seconds: float) -> float:
    """Steps/s of the least a master on fmpy must do for the pair, written out by hand: at each point the
    posture to the controller, its command to the plant, both doSteps, and every output read (as the
    master records them). No events, no checks, no rows: the ceiling for any master on fmpy's FMU2Slave."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from acrobat.simulation import CONTROLLER_OUTPUTS, PLANT_OUTPUTS, acrobat_system

    system = acrobat_system(diver_problem(), fmus)
    units = {}
    for comp in system.components:
        md = read_model_description(str(comp.fmu_path), validate=False)
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(comp.fmu_path)),
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName=comp.name)
        vr = {v.name: (v.valueReference, v.type) for v in md.modelVariables}
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        for name, value in comp.parameters.items():
            ref, kind = vr[name]
            {"Real": fmu.setReal, "Boolean": fmu.setBoolean, "Integer": fmu.setInteger}[kind]([ref], [value])
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        units[comp.name] = (fmu, vr)
    (c, cvr), (p, pvr) = units["controller"], units["plant"]
    posture, command = [pvr["psi"][0], pvr["theta"][0]], [cvr["u"][0]]
    c_in, p_in = [cvr["psi"][0], cvr["theta"][0]], [pvr["u"][0]]
    c_out = [cvr[n][0] for n in CONTROLLER_OUTPUTS if cvr[n][1] == "Real"]
    c_int = [cvr[n][0] for n in CONTROLLER_OUTPUTS if cvr[n][1] == "Integer"]
    p_out = [pvr[n][0] for n in PLANT_OUTPUTS]
    n = round(seconds / H)
    started = time.perf_counter()
    for k in range(n):
        t = k * H
        c.setReal(c_in, p.getReal(posture))
        p.setReal(p_in, c.getReal(command))
        c.doStep(t, H)
        p.doStep(t, H)
        c.getReal(c_out), c.getInteger(c_int), p.getReal(p_out)
    rate = n / (time.perf_counter() - started)
    for fmu, _ in units.values():
        fmu.terminate()
        fmu.freeInstance()
    return rate


def step_rates(fmus: dict[str, Path], seconds: float, repeat: int) -> dict[str, float]:
    """Best steps/s over ``repeat`` runs of ``seconds`` simulated time at 1 ms, per contender."""
    from fmpy import simulate_fmu

    n = round(seconds / H)
    problem = diver_problem()
    best = {"fmpy.simulate_fmu, plant FMU alone": 0.0, "fmpy.simulate_fmu, controller FMU alone": 0.0,
            "hand loop on FMU2Slave, pair (stepping only)": 0.0, "cosim, pair, event master": 0.0,
            "cosim, pair, fixed step": 0.0, "libcosim, pair (stepping only)": 0.0}
    for _ in range(repeat):
        started = time.perf_counter()
        simulate_fmu(str(fmus["AcrobatController"]), start_values={"psi": 0.0, "theta": 1.5707963267948966},
                     stop_time=seconds, output_interval=H)
        key = "fmpy.simulate_fmu, controller FMU alone"
        best[key] = max(best[key], n / (time.perf_counter() - started))
        key = "hand loop on FMU2Slave, pair (stepping only)"
        best[key] = max(best[key], hand_loop(fmus, seconds))
        started = time.perf_counter()
        rows = simulate_fmu(str(fmus["AcrobatPlant"]), start_values={"u": 0.1}, stop_time=seconds,
                            output_interval=H)
        wall = time.perf_counter() - started
        if abs(len(rows) - (n + 1)) > 1:
            raise RuntimeError(f"fmpy.simulate_fmu returned {len(rows)} rows for {n} steps")
        best["fmpy.simulate_fmu, plant FMU alone"] = max(best["fmpy.simulate_fmu, plant FMU alone"], n / wall)
        for label, master in (("cosim, pair, event master", "event"), ("cosim, pair, fixed step", "fixed")):
            run = simulate_problem(problem, fmus, step=H, master=master, stop_time=seconds)
            if run.summary["status"] != "success":
                raise RuntimeError(f"{label}: {run.summary['message']}")
            best[label] = max(best[label], run.result.steps / run.result.wall_time_s)
        trajectory = run_isolated("libcosim", models=pair_models(fmus), connections=PAIR_CONNECTIONS,
                                  start_values=pair_start_values(feedback=False, announced=False),
                                  step=H, n_steps=n, observe={"plant": ["psi", "theta"], "controller": ["u"]},
                                  timeout=600.0)
        best["libcosim, pair (stepping only)"] = max(best["libcosim, pair (stepping only)"],
                                                     trajectory.steps_per_second)
    return best


def arrival_errors(fmus: dict[str, Path]) -> list[tuple[str, float, float, float]]:
    """``(mode, h, event error, fixed error)`` on the paper's example (rad)."""
    rows = []
    for mode in ("schedule", "feedback"):
        for h in (0.05, 0.01, 0.001):
            e, f = (simulate_problem(diver_problem(), fmus, step=h, mode=mode, master=m).summary["arrival_error"]
                    for m in ("event", "fixed"))
            rows.append((mode, h, e, f))
    return rows


def main_command(fmu_dir: Path, out: Path) -> dict[str, float]:
    """Wall time of ``acrobat simulate --out DIR --plot`` (subprocess) and of its parts in this process."""
    acrobat = Path(sys.executable).parent / "acrobat"
    if not acrobat.is_file():
        raise RuntimeError(f"`{acrobat}`: no such command; install the project into the venv (python3 dev.py test)")
    started = time.perf_counter()
    done = subprocess.run([str(acrobat), "simulate", "--out", str(out / "cli"), "--plot", "--fmu-dir", str(fmu_dir)],
                          capture_output=True, text=True, cwd=str(ROOT))
    cli = time.perf_counter() - started
    if done.returncode != 0:
        raise RuntimeError(f"acrobat simulate exited with {done.returncode}: {done.stderr.strip()}")
    fmus = {p.stem: p for p in fmu_dir.glob("*.fmu")}
    started = time.perf_counter()
    run = simulate_problem(diver_problem(), fmus)
    sim = time.perf_counter() - started
    run.write(out / "direct")
    started = time.perf_counter()
    run.pictures(out / "direct")
    pictures = time.perf_counter() - started
    return {"acrobat simulate --out DIR --plot (subprocess)": cli,
            "  of which, in-process: simulate_problem": sim, "  of which, in-process: pictures": pictures}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds of the rate runs (default 10)")
    ap.add_argument("--repeat", type=int, default=3, help="runs per contender, best kept (default 3)")
    args = ap.parse_args(argv)
    from build_scripts.build import build_fmus

    with tempfile.TemporaryDirectory(prefix="bench_cosim_") as tmp:
        tmp = Path(tmp)
        fmus = build_fmus(tmp / "fmus")

        rates = step_rates(fmus, args.seconds, args.repeat)
        ref = rates["fmpy.simulate_fmu, plant FMU alone"]
        lib = rates["libcosim, pair (stepping only)"]
        print(f"1. step rates, h = 1 ms, {round(args.seconds / H)} steps, best of {args.repeat}")
        print(f"   {'':46s} {'steps/s':>9} {'x fmpy plant':>13} {'x libcosim':>11}")
        for name, rate in rates.items():
            print(f"   {name:46s} {rate:9.0f} {rate / ref:13.2f} {rate / lib:11.2f}")
        ours = rates["cosim, pair, event master"]
        alone = 1.0 / (1.0 / ref + 1.0 / rates["fmpy.simulate_fmu, controller FMU alone"])
        print(f"   {'both FMUs alone in fmpy, time added':46s} {alone:9.0f} {alone / ref:13.2f} {alone / lib:11.2f}"
              f"   (event master: {ours / alone:.2f} x this)")
        print(f"   target: event master >= 0.5 x fmpy's single-FMU rate: {ours / ref:.2f} "
              f"({'met' if ours >= 0.5 * ref else 'NOT met'}); faster than libcosim: {ours / lib:.2f} "
              f"({'met' if ours > lib else 'NOT met'})")

        print("\n2. arrival error against the closed form, paper's example (rad)")
        print(f"   {'mode':9s} {'h':>6} {'event master':>13} {'fixed step':>11} {'gain':>9}")
        for mode, h, e, f in arrival_errors(fmus):
            print(f"   {mode:9s} {h * 1e3:4g}ms {e:13.2e} {f:11.2e} {f / max(e, 1e-300):9.1e}")

        print("\n3. the README's main command (FMUs already built)")
        for name, seconds in main_command(tmp / "fmus", tmp / "out").items():
            print(f"   {name:48s} {seconds:7.2f} s")
        shutil.rmtree(tmp / "out", ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
