"""Benchmark: the cost of streaming rows to disk, and the memory it saves.

    python bench/bench_streaming.py [--repeat 3]

1. The diver through both FMUs at h = 1e-4 s (15,000 steps), in this process: rows kept in memory
   (``simulate_problem``) against rows streamed to ``results.csv`` by a :class:`cosim.CsvSink`
   with ``keep_samples=False`` (what ``acrobat simulate`` does); best of ``--repeat``, the ratio.
2. Peak RSS of ``acrobat simulate`` in a child process at h = 1e-3, 3e-5 and 1e-5 s (1,500 to
   160,000 rows): flat when rows go to disk as they are made.

The FMUs are built fresh into a temporary folder (``build_scripts.build.build_fmus``).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from acrobat.problem import diver_problem  # noqa: E402
from acrobat.simulation import CONTROLLER_OUTPUTS, PLANT_OUTPUTS, simulate_problem  # noqa: E402
from cosim import CsvSink  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    from build_scripts.build import build_fmus

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        fmus = build_fmus(tmp / "fmus")
        columns = [f"plant.{v}" for v in PLANT_OUTPUTS] + [f"controller.{v}" for v in CONTROLLER_OUTPUTS]
        best = {"memory": float("inf"), "streamed": float("inf")}
        for _ in range(args.repeat):
            for label in best:
                kw = {} if label == "memory" else {"sink": CsvSink(tmp / "r.csv", columns), "keep_samples": False}
                t0 = time.perf_counter()
                simulate_problem(diver_problem(), fmus, step=1e-4, **kw)
                best[label] = min(best[label], time.perf_counter() - t0)
        print("diver at h = 1e-4 s (15,000 steps), best of", args.repeat)
        for label, t in best.items():
            print(f"  {label:9} {t:.3f} s")
        print(f"  streamed / memory = {best['streamed'] / best['memory']:.3f}")
        print("peak RSS of `acrobat simulate` (child process)")
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        for step in ("1e-3", "3e-5", "1e-5"):
            proc = subprocess.Popen([sys.executable, "-m", "acrobat", "simulate", "--fmu-dir", str(tmp / "fmus"),
                                     "--out", str(tmp / f"out{step}"), "--step", step], env=env,
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            _, _, usage = os.wait4(proc.pid, 0)
            rows = sum(1 for _ in open(tmp / f"out{step}" / "results.csv")) - 1
            print(f"  h = {step:5} s: {rows:7d} rows, peak RSS {usage.ru_maxrss / 1024:.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
