"""How fast is the closed form? ``solve`` per call, ``solve_batch`` per state, and one CasADi solve.

Run: ``.venv/bin/python bench/bench_solve.py [--states 1000000] [--calls 20000]``. Prints numbers,
asserts nothing (timings on a shared 2-core machine are not a test). Targets from the project
brief: scalar under 50 us, batch under 200 ns/state, at least 10,000x faster than CasADi.

The problem is the paper's diver example (section III-B) unless a singular variant is asked for.
"""
from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from controller import DIVER, solve, solve_batch  # noqa: E402
from tests.reference_casadi import min_time  # noqa: E402

PI = math.pi


def _median_call(fn, calls: int, repeats: int = 7) -> tuple[float, float]:
    """(median, min) over ``repeats`` of the mean time of ``calls`` back-to-back calls (s per call).

    The min is the better estimate of the intrinsic cost on a loaded machine; both are printed.
    """
    per_call = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        per_call.append((time.perf_counter() - t0) / calls)
    return statistics.median(per_call), min(per_call)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=1_000_000, help="states for solve_batch (default 1e6)")
    ap.add_argument("--calls", type=int, default=20_000, help="scalar calls per repeat (default 20000)")
    ap.add_argument("--casadi-runs", type=int, default=3, help="CasADi solves to take the median of")
    args = ap.parse_args(argv)

    body, P0, u_max = DIVER, 170.0, 5.0
    q0, q_r = (0.0, PI / 2), (0.0, 7 * PI / 2)
    problems = {
        "paper (case B)": (q0, q_r),
        "A-singular": ((0.5, PI / 2), (0.0, 11 * PI / 2)),
        "shift k=1": ((0.3, 0.0), (0.0, -0.5)),
    }

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"machine: {sys.platform}, {os.cpu_count()} cores, load {load:.2f}, python {sys.version.split()[0]},"
          f" numpy {np.__version__}")
    print("scalar solve (median of 7 x %d calls):" % args.calls)
    t_scalar = {}
    for name, (a, b) in problems.items():
        t_scalar[name], t_min = _median_call(lambda a=a, b=b: solve(body, P0, u_max, a, b), args.calls)
        print(f"  {name:16s} {t_scalar[name] * 1e6:8.2f} us/call (min {t_min * 1e6:.2f})")

    rng = np.random.default_rng(20011)
    psi = rng.uniform(-PI, PI, args.states)
    theta = rng.uniform(-PI, PI, args.states)
    solve_batch(body, P0, u_max, psi[:1000], theta[:1000], q_r)  # warm-up
    runs = []
    for _ in range(5):
        t0 = time.perf_counter()
        batch = solve_batch(body, P0, u_max, psi, theta, q_r)
        runs.append(time.perf_counter() - t0)
    t_batch = statistics.median(runs) / args.states
    counts = np.bincount(batch.case, minlength=4)
    print(f"solve_batch on {args.states:.0e} random states (median of 5): {t_batch * 1e9:8.1f} ns/state"
          f" (min {min(runs) / args.states * 1e9:.1f})"
          f"   (cases A/B/A-sing/B-sing: {counts.tolist()})")

    t_cas = []
    for _ in range(args.casadi_runs):
        t0 = time.perf_counter()
        ref = min_time(body, P0, u_max, q0, q_r)
        t_cas.append(time.perf_counter() - t0)
    t_casadi = statistics.median(t_cas)
    print(f"CasADi min_time, paper example (free direct N=200 + phase-wise CVODES refinement,"
          f" median of {args.casadi_runs}): {t_casadi:.3f} s, T = {ref.T:.10f}")
    t0 = time.perf_counter()
    ref_h = min_time(body, P0, u_max, q0, q_r, structure_hint="-+")
    t_casadi_hint = time.perf_counter() - t0
    print(f"CasADi min_time with structure_hint='-+' (refinement only): {t_casadi_hint:.3f} s, T = {ref_h.T:.10f}")
    sol = solve(body, P0, u_max, q0, q_r)
    print(f"closed form T = {sol.T:.10f}   |dT|/T = {abs(sol.T - ref.T) / ref.T:.2e}")

    ts = t_scalar["paper (case B)"]
    print("ratios:")
    print(f"  CasADi / scalar solve          = {t_casadi / ts:12.0f}x   (target >= 10000x)")
    print(f"  CasADi(hint) / scalar solve    = {t_casadi_hint / ts:12.0f}x")
    print(f"  CasADi / batch per state       = {t_casadi / t_batch:12.0f}x")
    print(f"  scalar / batch per state       = {ts / t_batch:12.1f}x")
    print("targets: scalar < 50 us: %s; batch < 200 ns/state: %s; >= 1e4x CasADi: %s"
          % (ts < 50e-6, t_batch < 200e-9, t_casadi / ts >= 1e4))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
