"""Benchmark: the FMU pair in other tools (libcosim, ecos) and the plant in the native C host.

    python bench/bench_importers.py [--steps N]

Prints (1) the terminal error against the closed form (paper's diver example, III-B; t_end = 1.5 s)
of the coupled pair under libcosim's fixed step of 10 ms, schedule and feedback mode, without and
with the announced-switch inputs, and the plain loop's error for h = 20 ... 2.5 ms; (2) step rates (communication steps per second of the coupled
pair, wall clock of the stepping alone, nothing recorded per step) for libcosim and ecos, and of
the plant alone in the native C host (tests/native_host/fmi2_host.c).

Every run happens in its own child process (tests/importer_helpers.run_isolated). The FMUs are
built fresh into a temporary folder.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "tests"), str(ROOT)]

from importer_helpers import (  # noqa: E402
    ANNOUNCED_CONNECTIONS,
    PAIR_CONNECTIONS,
    compile_native_host,
    diver_solution,
    extract_fmu,
    pair_models,
    pair_start_values,
    run_isolated,
    run_native_host,
)

T_END = 1.5


def terminal_errors(fmus, step: float = 0.01) -> list[tuple[str, float, float]]:
    """``(label, |d psi|, |d theta|)`` at T_END for libcosim at ``step``, all four modes."""
    solution = diver_solution()
    exact = np.asarray(solution.state(T_END), dtype=float)
    rows = []
    for feedback in (False, True):
        for announced in (False, True):
            trajectory = run_isolated(
                "libcosim", models=pair_models(fmus),
                connections=ANNOUNCED_CONNECTIONS if announced else PAIR_CONNECTIONS,
                start_values=pair_start_values(feedback=feedback, announced=announced),
                step=step, n_steps=round(T_END / step), observe={"plant": ["psi", "theta"]},
            )
            q = np.array([trajectory["plant.psi"][-1], trajectory["plant.theta"][-1]])
            label = f"{'feedback' if feedback else 'schedule'}, {'announced switch' if announced else 'plain loop'}"
            rows.append((label, abs(q[0] - exact[0]), abs(q[1] - exact[1])))
    return rows


def error_vs_step(fmus, steps=(0.02, 0.01, 0.005, 0.0025)) -> list[tuple[float, float, float]]:
    """``(h, |d psi| + |d theta| schedule, same feedback)`` at T_END, plain loop in libcosim: O(h)."""
    exact = np.asarray(diver_solution().state(T_END), dtype=float)
    rows = []
    for h in steps:
        errors = []
        for feedback in (False, True):
            trajectory = run_isolated(
                "libcosim", models=pair_models(fmus), connections=PAIR_CONNECTIONS,
                start_values=pair_start_values(feedback=feedback, announced=False),
                step=h, n_steps=round(T_END / h), observe={"plant": ["psi", "theta"]},
            )
            q = np.array([trajectory["plant.psi"][-1], trajectory["plant.theta"][-1]])
            errors.append(float(np.abs(q - exact).sum()))
        rows.append((h, *errors))
    return rows


def step_rates(fmus, n_steps: int, step: float = 1e-3) -> list[tuple[str, float]]:
    """Steps/s of the coupled pair (schedule mode, announced switch) in libcosim and ecos."""
    common = dict(models=pair_models(fmus), connections=ANNOUNCED_CONNECTIONS,
                  start_values=pair_start_values(feedback=False, announced=True), step=step, n_steps=n_steps)
    rates = []
    libcosim = run_isolated("libcosim", observe={}, **common)
    rates.append((libcosim.tool, libcosim.steps_per_second))
    ecos = run_isolated("ecos", observe={"plant": ["psi"]}, record=False, **common)
    rates.append((ecos.tool, ecos.steps_per_second))
    feedback = dict(common, start_values=pair_start_values(feedback=True, announced=False),
                    connections=PAIR_CONNECTIONS)
    libcosim_fb = run_isolated("libcosim", observe={}, **feedback)
    rates.append((libcosim_fb.tool + " [feedback mode]", libcosim_fb.steps_per_second))
    return rates


def native_rate(fmus, n_steps: int, tmp: Path) -> tuple[str, float]:
    host = compile_native_host(tmp)
    extracted = extract_fmu(fmus["AcrobatPlant"], tmp / "plant")
    trajectory, _ = run_native_host(host, extracted, 1e-3, n_steps, inputs={"u": 0.5}, outputs=["psi", "theta"])
    return trajectory.tool + " [plant alone]", trajectory.steps_per_second


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000, help="steps of the rate runs (default 20000)")
    args = parser.parse_args(argv)
    from build_scripts.build import build_fmus

    with tempfile.TemporaryDirectory(prefix="bench_importers_") as tmp:
        fmus = build_fmus(Path(tmp) / "fmus")
        print("terminal error at t = 1.5 s against the closed form, libcosim fixed step h = 10 ms:")
        for label, e_psi, e_theta in terminal_errors(fmus):
            print(f"  {label:34s} |d psi| = {e_psi:.3e} rad   |d theta| = {e_theta:.3e} rad")
        print("terminal |d psi| + |d theta| (rad) against h, libcosim, plain loop (one-step-late decisions: O(h)):")
        for h, e_schedule, e_feedback in error_vs_step(fmus):
            print(f"  h = {h * 1e3:5.2f} ms   schedule {e_schedule:.3e}   feedback {e_feedback:.3e}")
        print(f"step rates ({args.steps} steps of 1 ms, nothing recorded per step):")
        for tool, rate in step_rates(fmus, args.steps):
            print(f"  {rate:10.0f} steps/s  {tool}")
        tool, rate = native_rate(fmus, args.steps, Path(tmp))
        print(f"  {rate:10.0f} steps/s  {tool}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
