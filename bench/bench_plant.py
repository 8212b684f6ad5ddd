"""The plant FMU's step rate, compiled C against the pythonfmu plant it replaced and the controller FMU.

Run: ``.venv/bin/python bench/bench_plant.py [--steps 20000] [--repeat 3] [--baseline-rev 26d3bb8]``.

One table, every row in a fresh process (nothing instantiated before it), the same steps (``h`` =
1 ms, ``--steps`` of them, ``u`` = 1 rad/s for the plants):

* ``fmpy.simulate_fmu``: fmpy's own master on the one FMU, all outputs recorded, validation off;
  steps per second of the ``simulate_fmu`` call (CPU time of the child, best of ``--repeat``);
* ``C loop``: tests/native_host/fmi2_host.c, a plain C host (setReal, doStep, getReal of psi and
  theta per step), its own steps/s; the pythonfmu FMUs need LD_PRELOAD/PYTHONHOME/PYTHONPATH there.

The pythonfmu plant is built from the repository at ``--baseline-rev`` (the last revision that had
it: ``git archive`` into a temporary folder, its own build script), so the comparison is with the
very FMU users had. Ratios are against the C plant in the same column. Prints only; asserts nothing.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from build_scripts.build import build_fmus  # noqa: E402

BASELINE_REV = "26d3bb8"  # the last revision with the pythonfmu plant (fmu_src/acrobat_plant_fmu.py)

_CHILD = r"""
import json, sys, time
from fmpy import simulate_fmu
fmu, steps, start = sys.argv[1], int(sys.argv[2]), json.loads(sys.argv[3])
h = 1e-3
t = time.process_time()
rows = simulate_fmu(fmu, validate=False, stop_time=steps * h, output_interval=h, start_values=start)
print(json.dumps({"rate": (len(rows) - 1) / (time.process_time() - t)}))
"""


def simulate_rate(fmu: Path, steps: int, start: dict) -> float:
    """Steps per CPU second of fmpy.simulate_fmu on ``fmu`` in a fresh process."""
    done = subprocess.run([sys.executable, "-c", _CHILD, str(fmu), str(steps), json.dumps(start)],
                          capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])["rate"]


def c_loop_rate(host: Path, fmu: Path, steps: int, tmp: Path, python: bool) -> float:
    """Steps per second of the native C host on ``fmu`` (u = 1 rad/s), as it reports them."""
    from importer_helpers import extract_fmu, native_host_environment, run_native_host

    extracted = extract_fmu(fmu, tmp / f"x_{fmu.stem}_{abs(hash(str(fmu)))}")
    environment = native_host_environment() if python else {"PATH": "/usr/bin:/bin"}
    trajectory, _ = run_native_host(host, extracted, 1e-3, steps, inputs={"u": 1.0}, outputs=["psi", "theta"],
                                    instance="bench", env=environment)
    return trajectory.steps_per_second


def build_baseline_plant(rev: str, out: Path) -> Path:
    """AcrobatPlant.fmu (pythonfmu) as built by the repository at ``rev``."""
    tree = out / "tree"
    tree.mkdir(parents=True)
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev], capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
    subprocess.run([sys.executable, "-c", "import sys; sys.path.insert(0, '.'); from build_scripts.build import "
                    f"build_fmus; build_fmus({str(out / 'fmus')!r})"], cwd=tree, check=True, capture_output=True)
    return out / "fmus" / "AcrobatPlant.fmu"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--baseline-rev", default=BASELINE_REV)
    args = parser.parse_args(argv)
    from importer_helpers import compile_native_host

    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        fmus = build_fmus(tmp / "fmus")
        old_plant = build_baseline_plant(args.baseline_rev, tmp / "baseline")
        host = compile_native_host(tmp)
        rows = {
            "AcrobatPlant (C)": (fmus["AcrobatPlant"], {"u": 1.0}, False),
            f"AcrobatPlant (pythonfmu, {args.baseline_rev})": (old_plant, {"u": 1.0}, True),
            "AcrobatController (pythonfmu)": (fmus["AcrobatController"], {}, True),
        }
        table = {}
        for name, (fmu, start, python) in rows.items():
            sim = max(simulate_rate(fmu, args.steps, start) for _ in range(args.repeat))
            loop = max(c_loop_rate(host, fmu, args.steps, tmp, python) for _ in range(args.repeat)) if "Plant" in name else None
            table[name] = (sim, loop)
        c_sim, c_loop = table["AcrobatPlant (C)"]
        print(f"{args.steps} steps of 1 ms, best of {args.repeat}, each in a fresh process")
        print(f"{'FMU':40s} {'simulate_fmu steps/s':>21s} {'x C':>7s} {'C loop steps/s':>15s} {'x C':>7s}")
        for name, (sim, loop) in table.items():
            loop_text = f"{loop:15.0f} {loop / c_loop:7.3f}" if loop else f"{'':15s} {'':7s}"
            print(f"{name:40s} {sim:21.0f} {sim / c_sim:7.3f} {loop_text}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
