"""Robustness study: the arrival error of the schedule and of the feedback law when the plant is not the model.

    python bench/robustness.py [--out docs/robustness] [--runs DIR] [--fmu-dir DIR] [--workers N]
                               [--scheduler ADDRESS] [--json FILE]

The study's runs are four sweep files, run by ``acrobat sweep`` (docs/sweeps.md; this script calls
it, with ``--resume``: a finished sweep in ``--runs`` is not run again):

* ``examples/sweeps/robustness-mismatch.toml``: the paper's diver (section III-B: P0 = 170,
  u_max = 5, q0 = (0, pi/2), q_r = (0, 7 pi/2)), the controller keeping the paper's body and
  ``P0`` while the plant has one body parameter (M, L, J_L, m, l, J_l) x0.9 or x1.1
  (``[plant_body]``) or its take-off momentum x0.95 or x1.05 (``[plant_motion]``);
* ``robustness-noise.toml``: the nominal plant, sensor noise of standard deviation 1e-4, 1e-3,
  1e-2 rad on the measured psi and theta (``[robustness] noise_std``; seeds 0-4);
* ``robustness-steps.toml``: l and P0 off, five communication steps from 20 ms to 1 ms;
* ``robustness-families.toml``: the other problems of tests/test_controller.py's FAMILIES, l off.

Each runs in the controller configurations of :data:`CONFIGS` at 10 ms and 1 ms: the schedule
(solved once from the first measurement, section III-B), the feedback law as designed
(``robust_margin = 0``: the optimal lines plus the sliding correction), the feedback law with
:data:`MARGIN` (lines of a model ``1 + MARGIN`` times faster, see :func:`required_margin`) and with
it ``settle``. The arrival error is ``max(|psi - psi_r|, |theta - theta_r|)`` of the plant (the
truth, noise-free) at the first row whose controller phase is ARRIVED, as ``acrobat simulate``
reports it (runs.parquet's ``arrival_error``).

This script draws ``arrival_errors.png``, ``noise.png``, ``steps.png`` and ``results.md`` (the tables)
from the sweeps' runs.parquet into ``--out``, and ``sliding.png`` (one plant, the time series of
the ride along line II) from one co-simulation per configuration (:func:`simulate_case`, the
``acrobat simulate`` path). ``--json FILE``: every row the tables read. About 2 min on two workers.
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
from acrobat.simulation import BODY_NAMES, ensure_fmus, simulate_problem  # noqa: E402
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
    """One plant/sensor departure from the controller's model, for one run (:func:`simulate_case`:
    the tests, the sliding figure); the study's departures are the sweep files' ``[[case]]`` tables
    and lists (tests/test_robustness.py checks that the mismatch file's are :func:`mismatch_cases`)."""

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


def simulate_case(case: Case, fmus, *, mode: str, step: float, margin: float = 0.0, settle: bool = False,
                  problem: Problem | None = None, state_saving: str = "predict"):
    """One co-simulation of ``case``, returns ``(summary, cosim.Result)``: the problem (default the
    diver) with the case's plant (``[plant_body]``, ``[plant_motion] P0``) and sensor noise and the
    configuration's ``[simulation] mode``, ``step`` and ``[robustness] margin, settle``, run as
    ``acrobat simulate`` runs it (:func:`acrobat.simulation.simulate_problem`). For the tests and
    the one-run picture :func:`plot_sliding`; the study's runs are the sweep files'."""
    problem = dataclasses.replace(
        problem or diver_problem(), plant_body=case.plant_body, plant_P0=case.plant_P0, noise_std=float(case.noise_std),
        noise_seed=int(case.noise_seed), mode=mode, step=float(step), robust_margin=float(margin),
        robust_settle=bool(settle))
    run = simulate_problem(problem, fmus, state_saving=state_saving)
    return run.summary, run.result


def arrival_error(summary) -> float:
    """The summary's arrival error; ``inf`` if the run never arrived."""
    e = summary["arrival_error"]
    return math.inf if e is None else float(e)


# --- the sweeps ------------------------------------------------------------------------------------

#: the study's sweep files (examples/sweeps), by the name of their output folder under ``--runs``
SWEEPS = {name: ROOT / "examples" / "sweeps" / f"robustness-{name}.toml" for name in ("mismatch", "noise", "steps", "families")}


def run_sweeps(runs_dir: Path, *, fmu_dir: str, workers: int | None = None, scheduler: str | None = None,
               names=tuple(SWEEPS), log=print) -> dict[str, Path]:
    """``acrobat sweep FILE --out RUNS/NAME --resume`` for each sweep (a finished one is not run
    again); returns ``{name: RUNS/NAME/runs.parquet}``. A sweep that fails stops the study."""
    import subprocess

    out = {}
    for name in names:
        folder = Path(runs_dir) / name
        cmd = [sys.executable, "-m", "acrobat", "sweep", str(SWEEPS[name]), "--out", str(folder), "--resume",
               "--fmu-dir", str(fmu_dir)]
        cmd += ["--workers", str(workers)] if workers else []
        cmd += ["--scheduler", scheduler] if scheduler else []
        log("$ acrobat " + " ".join(cmd[3:]))
        env = {**__import__("os").environ, "PYTHONPATH": str(ROOT)}
        done = subprocess.run(cmd, cwd=ROOT, env=env)
        if done.returncode != 0:
            raise SystemExit(f"robustness.py: acrobat sweep {SWEEPS[name].name} failed (exit {done.returncode})")
        out[name] = folder / "runs.parquet"
    return out


def config_label(mode: str, margin: float, settle: bool) -> str | None:
    """The :data:`CONFIGS` label of a row's controller configuration; None for a row the study does
    not read (the schedule with a margin or settle: the same run as without; settle without margin)."""
    for label, m, mg, st in CONFIGS:
        if (mode, float(margin), bool(settle)) == (m, mg, st):
            return label
    return None


def read_rows(parquet: Path, sweep: str) -> list[dict]:
    """The rows of one sweep's runs.parquet as the tables read them: ``family``, ``case`` (the plant
    or the noise), ``config``, ``step``, ``arrival_error`` (``inf``: never arrived), ... A row whose
    status is neither ok nor no-arrival (a failed run) stops the study with its message."""
    import pyarrow.parquet as pq

    problem = diver_problem()
    rows = []
    for r in pq.read_table(parquet).to_pylist():
        if r["status"] not in ("ok", "no-arrival"):
            raise SystemExit(f"robustness.py: run {r['run']} of {sweep} failed: {r['status']}: {r['message']}")
        config = config_label(r["simulation.mode"], r["robustness.margin"], r["robustness.settle"])
        if config is None:
            continue
        row = {"config": config, "mode": r["simulation.mode"], "margin": r["robustness.margin"],
               "settle": r["robustness.settle"], "step": r["simulation.step"],
               "arrival_error": math.inf if r["arrival_error"] is None else r["arrival_error"],
               "arrival_time": r["arrival_time"], "steps": r["steps"], "rollbacks": r["rollbacks"],
               "wall_s": r["wall_time_s"], "noise_std": r.get("robustness.noise_std", 0.0),
               "seed": r.get("robustness.noise_seed", 0), "run": r["run"]}
        if sweep == "noise":
            row.update(family="noise", case=f"noise {row['noise_std']:g} rad, seed {row['seed']}")
        elif sweep == "families":
            row.update(problem=r["scenario"], case=f"l x{round(r['plant_body.l'] / DIVER.l, 6):g}")
        else:
            label = r["scenario"]
            row.update(family="none" if label == "nominal" else "P0" if label.startswith("P0") else "body", case=label)
            plant = dataclasses.replace(DIVER, **{n: r[f"plant_body.{n}"] for n in BODY_NAMES if f"plant_body.{n}" in r})
            row["required_margin"] = required_margin(problem.body, plant, problem.P0, r["plant_motion.P0"], problem.u_max)
        rows.append(row)
    return rows


def scenarios(parquet: Path) -> list[str]:
    """The sweep's case names in the file's order (runs.parquet's ``scenario``, first seen first)."""
    import pyarrow.parquet as pq

    return list(dict.fromkeys(pq.read_table(parquet, columns=["scenario"]).column("scenario").to_pylist()))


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
    for label in cases:
        c = Case("", label)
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
    labels = list(cases)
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
    ap.add_argument("--out", default=str(ROOT / "docs" / "robustness"), help="where the figures and results.md go")
    ap.add_argument("--runs", default=str(ROOT / "build" / "robustness"),
                    help="the sweeps' output folders (RUNS/mismatch, ...); default build/robustness")
    ap.add_argument("--fmu-dir", default=str(ROOT / "build" / "fmus"))
    ap.add_argument("--workers", type=int, default=None, help="acrobat sweep --workers (default: one per core)")
    ap.add_argument("--scheduler", default=None, help="acrobat sweep --scheduler: an existing Dask cluster")
    ap.add_argument("--json", default=None, help="also write every row the tables read to this JSON file")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    wall = time.perf_counter()
    parquet = run_sweeps(Path(args.runs), fmu_dir=args.fmu_dir, workers=args.workers, scheduler=args.scheduler)
    rows = read_rows(parquet["mismatch"], "mismatch") + read_rows(parquet["noise"], "noise")
    step_rows = read_rows(parquet["steps"], "steps")
    families = read_rows(parquet["families"], "families")
    plants = scenarios(parquet["mismatch"])
    same = [(a["case"], a["config"], a["step"]) for a in step_rows for b in rows
            if (a["case"], a["config"], a["step"]) == (b["case"], b["config"], b["step"])
            and a["arrival_error"] == b["arrival_error"] and a["steps"] == b["steps"]]
    print(f"the steps sweep's 10 ms and 1 ms rows bit-identical to the mismatch sweep's: {len(same)} of "
          f"{sum(1 for a in step_rows if a['step'] in STEPS)}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows + step_rows + families, indent=1, default=float) + "\n")
    plot_mismatch(rows, plants, out / "arrival_errors.png")
    plot_noise(rows, out / "noise.png")
    plot_steps(step_rows, out / "steps.png")
    plot_sliding(ensure_fmus(args.fmu_dir), out / "sliding.png")
    text = ["# Robustness study: tables", "",
            f"Written by `python bench/robustness.py` ({time.perf_counter() - wall:.0f} s) from the runs.parquet of "
            "`acrobat sweep examples/sweeps/robustness-{mismatch,noise,steps,families}.toml`. Arrival error in rad "
            "(plant posture at the first ARRIVED row against q_r); 'margin needed' is `required_margin` of "
            "bench/robustness.py (<= 0: the plant turns slower than the model everywhere).", "",
            "## Model mismatch (diver, controller with the paper's model)", "", mismatch_table(rows, plants), "",
            "## Sensor noise (nominal plant): median (max) over seeds " + ", ".join(map(str, NOISE_SEEDS)), "",
            noise_table(rows), "",
            "## The other problems of tests/test_controller.py (FAMILIES), the leg's CM distance l off by 10 %", "",
            family_table(families), ""]
    (out / "results.md").write_text("\n".join(text))
    print("\n".join(text))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
