"""Robustness study: the arrival error of the schedule and of the feedback law when the plant is not the model.

    python bench/robustness.py [--out docs/robustness] [--fmu-dir DIR] [--quick] [--json FILE]

Every run is the paper's diver example (section III-B: P0 = 170, u_max = 5, q0 = (0, pi/2),
q_r = (0, 7 pi/2)) through the two FMUs and the event master (:mod:`cosim`, as
``acrobat.simulation.simulate_problem`` runs it), with the controller keeping the paper's body and
``P0`` while the plant gets

* ``body``: one body parameter (M, L, J_L, m, l, J_l) scaled by 0.9 or 1.1 (``[plant_body]``);
* ``P0``: the plant's angular momentum scaled by 0.95 or 1.05 (``plant_P0``);
* ``noise``: the nominal plant, sensor noise of standard deviation 1e-4, 1e-3, 1e-2 rad on the
  measured psi and theta (controller FMU ``noise_std``; seeds 0-4).

Each case runs in three controller configurations at 10 ms and 1 ms: the schedule (solved once
from the first measurement, section III-B), the feedback law as designed (``robust_margin = 0``:
the optimal lines plus the sliding correction) and the feedback law with :data:`MARGIN` (lines of
a model ``1 + MARGIN`` times faster, see :func:`required_margin`). The arrival error is
``max(|psi - psi_r|, |theta - theta_r|)`` of the plant (the truth, noise-free) at the first row
whose controller phase is ARRIVED, as ``acrobat simulate`` reports it.

Writes ``arrival_errors.png``, ``noise.png``, ``steps.png``, ``sliding.png`` and ``results.md`` (the
tables) into ``--out`` (every run's numbers also to ``--json FILE``). About 1 min on one core.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from acrobat.problem import Problem, diver_problem, solve_problem  # noqa: E402
from acrobat.simulation import (  # noqa: E402
    BODY_NAMES,
    CONTROLLER_OUTPUTS,
    PLANT_OUTPUTS,
    acrobat_system,
    default_stop_time,
    ensure_fmus,
    summarize,
)
from controller import DIVER, Body  # noqa: E402

#: The robustness margin of the study: :func:`required_margin` over every mismatch case of the
#: study is 0.108 (the leg's CM 10 % closer to the joint, l = 0.72 m); 0.12 leaves 1 % headroom.
MARGIN = 0.12
STEPS = (0.01, 0.001)  # s: the communication steps
BODY_FACTORS = (0.9, 1.1)
P0_FACTORS = (0.95, 1.05)
NOISE_LEVELS = (1e-4, 1e-3, 1e-2)  # rad
NOISE_SEEDS = (0, 1, 2, 3, 4)
#: configurations: (label, mode, robust_margin, robust_settle)
CONFIGS = (("schedule", "schedule", 0.0, False), ("feedback", "feedback", 0.0, False),
           (f"feedback, margin {MARGIN:g}", "feedback", MARGIN, False),
           (f"feedback, margin {MARGIN:g}, settle", "feedback", MARGIN, True))


@dataclass(frozen=True)
class Case:
    """One plant/sensor departure from the controller's model."""

    family: str  # "body", "P0", "noise", "none"
    label: str
    plant_body: Body | None = None
    plant_P0: float | None = None
    noise_std: float = 0.0
    noise_seed: int = 0


def body_case(name: str, factor: float) -> Case:
    return Case("body", f"{name} x{factor:g}", plant_body=dataclasses.replace(DIVER, **{name: getattr(DIVER, name) * factor}))


def p0_case(factor: float, P0: float = 170.0) -> Case:
    return Case("P0", f"P0 x{factor:g}", plant_P0=P0 * factor)


def noise_case(std: float, seed: int) -> Case:
    return Case("noise", f"noise {std:g} rad, seed {seed}", noise_std=std, noise_seed=seed)


NOMINAL = Case("none", "nominal")


def mismatch_cases() -> list[Case]:
    return [body_case(n, f) for n in BODY_NAMES for f in BODY_FACTORS] + [p0_case(f) for f in P0_FACTORS]


def noise_cases() -> list[Case]:
    return [noise_case(s, k) for s in NOISE_LEVELS for k in NOISE_SEEDS]


def required_margin(model: Body, plant: Body, P0_model: float, P0_plant: float, u_max: float, n: int = 4001) -> float:
    """The least ``margin`` for which a state on the margin's line drifts *below* it on the last arc.

    In the controller's coordinates (6) the plant moves as ``dx1/dt = u``,
    ``dx2/dt = p_plant(psi) + u (w_model'(psi) - w_plant'(psi))`` (from (3) and (7)), while the
    margin's line II/I moves at ``(1 + margin) p_model(psi)`` along the last arc (|u| = u_max).
    The drift is downward (correctable, see controller.feedback) wherever
    ``(1 + margin) |p_model| > |p_plant| + u_max |w_model' - w_plant'|``; returns the max over psi
    in [-pi, pi] of the ratio minus 1 (<= 0: no margin needed)."""
    psi = np.linspace(-math.pi, math.pi, n)
    im, ip = model.inertia, plant.inertia
    p_model = abs(P0_model) / im.total(psi)
    p_plant = abs(P0_plant) / ip.total(psi)
    dw = im.coupling(psi) / im.total(psi) - ip.coupling(psi) / ip.total(psi)
    return float(np.max((p_plant + u_max * np.abs(dw)) / p_model) - 1.0)


def case_margin(case: Case, problem: Problem) -> float:
    return required_margin(problem.body, case.plant_body or problem.body, problem.P0,
                           problem.P0 if case.plant_P0 is None else case.plant_P0, problem.u_max)


def simulate_case(case: Case, fmus, *, mode: str, step: float, margin: float = 0.0, settle: bool = False,
                  problem: Problem | None = None, state_saving: str = "predict"):
    """One co-simulation of ``case`` (event master), returns ``(summary, cosim.Result)``.

    The same system and master call as ``acrobat.simulation.simulate_problem``, with the controller
    FMU's ``robust_margin``, ``robust_settle``, ``noise_std`` and ``noise_seed`` set (simulate_problem has no argument
    for controller parameters that are not in the problem file)."""
    from cosim import Component, System, simulate

    problem = problem or diver_problem()
    if case.plant_body is not None:
        problem = dataclasses.replace(problem, plant_body=case.plant_body)
    solution = solve_problem(problem)
    system = acrobat_system(problem, fmus, mode=mode, plant_P0=case.plant_P0)
    extra = {"robust_margin": float(margin), "robust_settle": bool(settle), "noise_std": float(case.noise_std), "noise_seed": int(case.noise_seed)}
    components = tuple(
        Component(c.name, c.fmu_path, {**c.parameters, **extra}) if c.name == "controller" else c for c in system.components
    )
    system = System(components, system.connections, name=system.name)
    record = [f"plant.{v}" for v in PLANT_OUTPUTS] + [f"controller.{v}" for v in CONTROLLER_OUTPUTS]
    wall = time.perf_counter()
    result = simulate(
        system, start_time=problem.start_time, stop_time=default_stop_time(solution, problem.start_time),
        step_size=step, record=record, events=True,
        time_event_outputs={"controller": ["t_next_switch", "t_arrival"]},
        state_event_outputs={"controller": {"switching_function": +1}},
        state_saving=state_saving,
    )
    summary = summarize(problem, solution, result, mode=mode, master="event", step=step)
    summary["wall_time_total_s"] = time.perf_counter() - wall
    return summary, result


def arrival_error(summary) -> float:
    """The summary's arrival error; ``inf`` if the run never arrived."""
    e = summary["arrival_error"]
    return math.inf if e is None else float(e)


def run_grid(cases, fmus, *, steps=STEPS, configs=CONFIGS, log=print) -> list[dict]:
    rows = []
    problem = diver_problem()
    for case in cases:
        for label, mode, margin, settle in configs:
            for h in steps:
                s, _ = simulate_case(case, fmus, mode=mode, step=h, margin=margin, settle=settle, problem=problem)
                row = {
                    "family": case.family, "case": case.label, "config": label, "mode": mode, "margin": margin,
                    "settle": settle,
                    "step": h, "arrival_error": arrival_error(s), "arrival_time": s["arrival_time"],
                    "steps": s["steps"], "rollbacks": s["rollbacks"], "wall_s": s["wall_time_total_s"],
                    "noise_std": case.noise_std, "seed": case.noise_seed, "required_margin": case_margin(case, problem),
                }
                rows.append(row)
                log(f"{case.label:>24} | {label:>22} | h = {h * 1e3:4g} ms | error {row['arrival_error']:.3e} rad | "
                    f"T {row['arrival_time']} s | {row['steps']} steps, {row['rollbacks']} rollbacks, {row['wall_s']:.2f} s")
    return rows


# --- tables and figures ----------------------------------------------------------------------------

def _get(rows, case, config, step, key="arrival_error"):
    for r in rows:
        if r["case"] == case and r["config"] == config and r["step"] == step:
            return r[key]
    return math.nan


def _fmt(x: float) -> str:
    return "never" if x == math.inf else f"{x:.1e}"


def mismatch_table(rows, cases) -> str:
    fb, fbm, fbs = CONFIGS[1][0], CONFIGS[2][0], CONFIGS[3][0]
    head = ("| plant | margin needed | schedule 10 ms | schedule 1 ms | feedback 10 ms | feedback 1 ms | "
            f"margin {MARGIN:g} 10 ms | margin {MARGIN:g} 1 ms | gain (schedule / margin {MARGIN:g}) | T margin {MARGIN:g} 1 ms | "
            f"margin {MARGIN:g} + settle 10 ms | 1 ms | T settle 1 ms |")
    lines = [head, "|" + "|".join(["---"] * (head.count("|") - 1)) + "|"]
    for c in cases:
        need = next(r["required_margin"] for r in rows if r["case"] == c.label)
        sc = [_get(rows, c.label, "schedule", h) for h in STEPS]
        f0 = [_get(rows, c.label, fb, h) for h in STEPS]
        fm = [_get(rows, c.label, fbm, h) for h in STEPS]
        gain = min(s / f for s, f in zip(sc, fm))
        T = _get(rows, c.label, fbm, STEPS[-1], "arrival_time")
        fs = [_get(rows, c.label, fbs, h) for h in STEPS]
        Ts = _get(rows, c.label, fbs, STEPS[-1], "arrival_time")
        lines.append(f"| {c.label} | {need:+.3f} | {_fmt(sc[0])} | {_fmt(sc[1])} | {_fmt(f0[0])} | {_fmt(f0[1])} | "
                     f"{_fmt(fm[0])} | {_fmt(fm[1])} | {gain:.0f}x | {T:.4f} s | {_fmt(fs[0])} | {_fmt(fs[1])} | {Ts:.4f} s |")
    return "\n".join(lines)


def noise_table(rows) -> str:
    head = "| noise std | " + " | ".join(f"{label} {h * 1e3:g} ms" for label, *_ in CONFIGS for h in STEPS) + " |"
    lines = [head, "|" + "|".join(["---"] * (head.count("|") - 1)) + "|"]
    for std in NOISE_LEVELS:
        cells = []
        for label, *_ in CONFIGS:
            for h in STEPS:
                e = [r["arrival_error"] for r in rows if r["family"] == "noise" and r["noise_std"] == std
                     and r["config"] == label and r["step"] == h]
                cells.append(f"{np.median(e):.1e} (max {max(e):.1e})")
        lines.append(f"| {std:g} rad | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _figure(width, height):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    return fig


COLORS = {"schedule": "#7f7f7f", "feedback": "#1f77b4", f"feedback, margin {MARGIN:g}": "#d62728",
          f"feedback, margin {MARGIN:g}, settle": "#2ca02c"}


def plot_mismatch(rows, cases, path: Path) -> Path:
    fig = _figure(12, 6.2)
    ax = fig.add_subplot(1, 1, 1)
    labels = [c.label for c in cases]
    x = np.arange(len(labels))
    width = 0.1
    k = 0
    for label, *_ in CONFIGS:
        for h in STEPS:
            y = [_get(rows, c, label, h) for c in labels]
            hatch = "" if h == STEPS[0] else "//"
            ax.bar(x + (k - 3.5) * width, y, width, color=COLORS[label], hatch=hatch, edgecolor="white", linewidth=0.3,
                   label=f"{label}, h = {h * 1e3:g} ms")
            k += 1
    ax.set_yscale("log")
    ax.set_xticks(x, labels, rotation=30, ha="right")
    ax.set_ylabel("arrival error max(|psi - psi_r|, |theta - theta_r|) (rad)")
    ax.set_title("Diver (III-B), controller with the paper's model, plant off by one parameter: arrival error")
    ax.grid(axis="y", which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=4, loc="upper center", bbox_to_anchor=(0.5, -0.22))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def plot_noise(rows, path: Path) -> Path:
    fig = _figure(7.5, 4.8)
    ax = fig.add_subplot(1, 1, 1)
    stds = np.array(NOISE_LEVELS)
    for label, *_ in CONFIGS:
        for h, style in zip(STEPS, ("-o", "--s")):
            med, lo, hi = [], [], []
            for std in NOISE_LEVELS:
                e = [r["arrival_error"] for r in rows if r["family"] == "noise" and r["noise_std"] == std
                     and r["config"] == label and r["step"] == h]
                med.append(np.median(e)), lo.append(min(e)), hi.append(max(e))
            med, lo, hi = map(np.array, (med, lo, hi))
            ax.errorbar(stds * (1.0 if h == STEPS[0] else 1.08), med, yerr=[med - lo, hi - med], fmt=style,
                        color=COLORS[label], capsize=3, label=f"{label}, h = {h * 1e3:g} ms")
    ax.plot(stds, stds, ":", color="black", label="error = noise std")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("sensor noise std on psi and theta (rad)")
    ax.set_ylabel("arrival error (rad), median and range of 5 seeds")
    ax.set_title("Nominal plant, noisy measurement")
    ax.grid(which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


STEP_SWEEP = (0.02, 0.01, 0.005, 0.002, 0.001)
SWEEP_CASES = ("l x1.1", "l x0.9", "P0 x0.95", "P0 x1.05")


def plot_steps(rows, path: Path) -> Path:
    fig = _figure(7.5, 4.8)
    ax = fig.add_subplot(1, 1, 1)
    markers = ("o", "s", "^", "v")
    for case, marker in zip(SWEEP_CASES, markers):
        for label, *_ in CONFIGS:
            y = [_get(rows, case, label, h) for h in STEP_SWEEP]
            ax.plot(np.array(STEP_SWEEP) * 1e3, y, marker=marker, color=COLORS[label],
                    ls="-" if label != "schedule" else ":", label=f"{case}: {label}")
    hs = np.array(STEP_SWEEP)
    ax.plot(hs * 1e3, 0.1 * hs, color="black", lw=0.8, ls="--", label="slope 1 (O(h))")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("communication step h (ms)")
    ax.set_ylabel("arrival error (rad)")
    ax.set_title("Arrival error against the step (event master)")
    ax.grid(which="both", alpha=0.3)
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def plot_sliding(fmus, path: Path, case: Case | None = None, step: float = 0.01) -> Path:
    """The ride along line II for one case: ``x2 - line_II(x1)`` of the controller's model (paper's
    body, (24)) against time, and the command u, for the three configurations."""
    from controller import Canonical

    case = case or body_case("l", 1.1)
    problem = diver_problem()
    solution = solve_problem(problem)
    c = solution.canonical
    fig = _figure(8, 6)
    ax, axu = fig.add_subplot(2, 1, 1), fig.add_subplot(2, 1, 2)
    for label, mode, margin, settle in CONFIGS:
        summary, result = simulate_case(case, fmus, mode=mode, step=step, margin=margin, settle=settle, problem=problem)
        smp = result.samples
        t, x1, x2 = smp["time"], smp["controller.x1"], smp["controller.x2"]
        keep = (t > 0.55) & (smp["controller.phase"] != 4)
        ax.plot(t[keep], x2[keep] - c.line_II(x1[keep]), color=COLORS[label], lw=1, label=label)
        axu.step(t[keep], smp["controller.u"][keep], where="post", color=COLORS[label], lw=0.8, label=label)
        if margin and not settle:
            cm = Canonical(c.body, c.P0 * (1 + margin), c.u_max, c.psi_r, c.theta_t, c.fold_margin)
            ax.plot(t[keep], cm.line_II(x1[keep]) - c.line_II(x1[keep]), color=COLORS[label], lw=0.8, ls=":",
                    label=f"line II of the margin {margin:g} model")
    ax.axhline(0.0, color="black", lw=0.6)
    ax.set_ylim(-0.7, 0.1)
    ax.set_ylabel("x2 - line II (rad), model (6), (24)")
    ax.set_title(f"Plant {case.label}, h = {step * 1e3:g} ms: the ride along switching line II")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    axu.set_xlabel("t (s)")
    axu.set_ylabel("u (rad/s)")
    axu.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def family_rows(fmus, cases=None, log=print) -> list[dict]:
    """The other problems of tests/test_controller.py's FAMILIES (cases A, B, singular, psi_r != 0,
    P0 < 0, shifted targets), plant ``l`` x0.9 and x1.1, every configuration at both steps."""
    sys.path.insert(0, str(ROOT / "tests"))
    from test_controller import FAMILIES

    cases = cases or [body_case("l", 0.9), body_case("l", 1.1)]
    rows = []
    for name, P0, u_max, q0, q_r, kind, _ in FAMILIES[1:]:  # [0] is the diver, the study's problem
        problem = dataclasses.replace(diver_problem(), P0=P0, u_max=u_max, q0=q0, q_r=q_r)
        for case in cases:
            for label, mode, margin, settle in CONFIGS:
                for h in STEPS:
                    summary, _ = simulate_case(case, fmus, mode=mode, step=h, margin=margin, settle=settle, problem=problem)
                    rows.append({"problem": f"{name} ({kind})", "case": case.label, "config": label, "step": h,
                                 "arrival_error": arrival_error(summary)})
            log(f"{name:>32} | {case.label} done")
    return rows


def family_table(rows) -> str:
    head = "| problem | plant | " + " | ".join(f"{label} {h * 1e3:g} ms" for label, *_ in CONFIGS for h in STEPS) + " |"
    lines = [head, "|" + "|".join(["---"] * (head.count("|") - 1)) + "|"]
    seen = []
    for r in rows:
        if (r["problem"], r["case"]) not in seen:
            seen.append((r["problem"], r["case"]))
    for problem, case in seen:
        cells = [next(r["arrival_error"] for r in rows if r["problem"] == problem and r["case"] == case
                      and r["config"] == label and r["step"] == h) for label, *_ in CONFIGS for h in STEPS]
        lines.append(f"| {problem} | {case} | " + " | ".join(_fmt(e) for e in cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "robustness"))
    ap.add_argument("--fmu-dir", default=str(ROOT / "build" / "fmus"))
    ap.add_argument("--quick", action="store_true", help="two body cases, one P0 case, one noise seed (a smoke run)")
    ap.add_argument("--json", default=None, help="also write every run's numbers to this JSON file")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fmus = ensure_fmus(args.fmu_dir)
    cases = mismatch_cases()
    ncases = noise_cases()
    if args.quick:
        cases = [body_case("l", 0.9), body_case("l", 1.1), p0_case(1.05)]
        ncases = [noise_case(s, 0) for s in NOISE_LEVELS]
    wall = time.perf_counter()
    rows = run_grid([NOMINAL] + cases + ncases, fmus)
    sweep = [c for c in cases if c.label in SWEEP_CASES]
    rows += [r for r in run_grid(sweep, fmus, steps=tuple(h for h in STEP_SWEEP if h not in STEPS))]
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1, default=float) + "\n")
    plot_mismatch(rows, [NOMINAL] + cases, out / "arrival_errors.png")
    plot_noise(rows, out / "noise.png")
    plot_steps(rows, out / "steps.png")
    plot_sliding(fmus, out / "sliding.png")
    families = [] if args.quick else family_rows(fmus)
    text = ["# Robustness study: tables", "",
            f"Written by `python bench/robustness.py` ({time.perf_counter() - wall:.0f} s). Arrival error in rad "
            "(plant posture at the first ARRIVED row against q_r); 'margin needed' is `required_margin` of "
            "bench/robustness.py (<= 0: the plant turns slower than the model everywhere).", "",
            "## Model mismatch (diver, controller with the paper's model)", "", mismatch_table(rows, [NOMINAL] + cases), "",
            "## Sensor noise (nominal plant): median (max) over seeds " + ", ".join(map(str, NOISE_SEEDS)), "",
            noise_table(rows), ""]
    if families:
        text += ["## The other problems of tests/test_controller.py (FAMILIES), the leg's CM distance l off by 10 %", "",
                 family_table(families), ""]
    (out / "results.md").write_text("\n".join(text))
    print("\n".join(text))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
