"""Step rates of the co-simulation master against fmpy.simulate_fmu.

    python bench/bench_master.py [--steps 20000] [--repeat 5]

Builds the master's test FMUs (tests/fmus/) into a temporary directory and runs, at 1 ms steps:
fmpy.simulate_fmu on ONE pythonfmu FMU (the reference rate), then the coupled integrator + relay
pair through ``cosim.simulate`` in several modes. Each rate is steps / wall clock including set-up
(as a user sees it), best of ``--repeat`` (the machine is shared). The relay's thresholds are out of
reach, so u stays constant (as between the switches of a bang-bang loop); the 'all inputs change'
row drives the integrator from a feedthrough gain instead, so every input changes every step.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cosim import Component, Connection, System, simulate  # noqa: E402

FMU_SRC = ROOT / "tests" / "fmus"


def build(dest: Path) -> dict[str, Path]:
    from pythonfmu.builder import FmuBuilder

    out = {}
    for key in ("integrator", "relay", "gain"):
        out[key] = FmuBuilder.build_FMU(FMU_SRC / f"cosim_test_{key}.py", dest=dest,
                                        project_files=[FMU_SRC / "cosim_testkit.py"],
                                        canGetAndSetFMUstate="true", canSerializeFMUstate="true")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    from fmpy import simulate_fmu

    h = 1e-3
    n = args.steps
    with tempfile.TemporaryDirectory() as tmp:
        fmus = build(Path(tmp))
        pair = System([Component("plant", fmus["integrator"]),
                       Component("ctrl", fmus["relay"], {"hi": 1e9, "lo": -1e9})],
                      [Connection("plant", "y", "ctrl", "y"), Connection("ctrl", "u", "plant", "u")])
        loop = System([Component("plant", fmus["integrator"], {"y0": 1.0}), Component("gain", fmus["gain"], {"k": -0.1})],
                      [Connection("plant", "y", "gain", "u"), Connection("gain", "y", "plant", "u")])
        state = {"ctrl": ["switching_function"]}
        cases = {
            "pair, fixed step (events=False)": (pair, dict(events=False)),
            "pair, events on, no event outputs": (pair, {}),
            "pair, state events, 'predict'": (pair, dict(state_event_outputs=state)),
            "pair, state events, 'always'": (pair, dict(state_event_outputs=state, state_saving="always")),
            "pair, state events, no input skipping": (pair, dict(state_event_outputs=state, skip_unchanged_inputs=False)),
            "integrator + gain, all inputs change": (loop, {}),
        }
        best = {"fmpy.simulate_fmu, ONE FMU": 0.0} | {k: 0.0 for k in cases}
        for _ in range(args.repeat):
            t = time.perf_counter()
            simulate_fmu(str(fmus["integrator"]), stop_time=n * h, output_interval=h, validate=False)
            best["fmpy.simulate_fmu, ONE FMU"] = max(best["fmpy.simulate_fmu, ONE FMU"], n / (time.perf_counter() - t))
            for name, (system, kw) in cases.items():
                r = simulate(system, stop_time=n * h, step_size=h, **kw)
                best[name] = max(best[name], r.steps / r.wall_time_s)
    ref = best["fmpy.simulate_fmu, ONE FMU"]
    print(f"{n} steps of {h} s, best of {args.repeat}")
    for name, rate in best.items():
        print(f"  {name:42s} {rate:9.0f} steps/s   {rate / ref:5.2f} x simulate_fmu")
    return 0


if __name__ == "__main__":
    sys.exit(main())
