"""`acrobat sweep` on a real engine: a local Dask cluster, a real `dask scheduler` with two real
`dask worker` processes on 127.0.0.1, real SIGKILLs; rows checked against single runs.

References: every row of a sweep against the same run made serially in this process
(``acrobat.sweep.work.run_chunk``, no Dask): bit for bit but ``wall_time_s``; cosim rows against
``acrobat simulate``'s summary.json of the row's problem file (``--run ID --problem-out``): bit
for bit (same FMUs, same master, same step); closed-form rows against ``acrobat solve --json``
(the scalar solver; ``solve_batch`` agrees with it to 1e-12 s on T, tests/test_controller.py).
"""
from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from waiting import wait_for

from fmu_fixtures import built_fmus  # noqa: F401  (fixture)

ROOT = Path(__file__).resolve().parents[1]
ACROBAT = [sys.executable, "-m", "acrobat.cli"]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
DIVER = (ROOT / "examples" / "diver.toml").resolve()
SKIP_COMPARE = {"wall_time_s"}  # the only column that differs between two makings of a row


def acrobat(*args, cwd=ROOT, timeout=300):
    return subprocess.run([*ACROBAT, *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          env=ENV)


def here(capsys, *args) -> tuple[int, str]:
    """``acrobat ARGS`` in this process (the same main() the console script runs): (exit status, stdout)."""
    from acrobat.cli import main

    capsys.readouterr()
    status = main([str(a) for a in args])
    captured = capsys.readouterr()
    here.stderr = captured.err
    return status, captured.out


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def serial_rows(sweep: Path, fmus) -> list[dict]:
    """Every row of the sweep made here, one chunk after the other, without Dask."""
    from acrobat.sweep.spec import load_sweep
    from acrobat.sweep.store import PartStore
    from acrobat.sweep.work import bundle_fmus, run_chunk

    spec = load_sweep(sweep)
    store = PartStore(sweep.parent, spec)
    bundle = bundle_fmus(fmus) if spec.kind == "cosim" else None
    rows = []
    for cid in range(store.n_chunks):
        rows += run_chunk(spec, bundle, *store.chunk_range(cid)).to_pylist()
    return rows


def same_rows(a: list[dict], b: list[dict]) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert {k: v for k, v in x.items() if k not in SKIP_COMPARE} == {k: v for k, v in y.items() if k not in SKIP_COMPARE}


def read_rows(out: Path) -> list[dict]:
    return pq.read_table(out / "runs.parquet").to_pylist()


def row_alone_and_simulated(capsys, tmp_path: Path, sweep: Path, fmu_dir, rows: list[dict], run: int) -> dict:
    """``acrobat sweep --run RUN --problem-out`` gives the sweep's row, and ``acrobat simulate`` of
    that problem file its arrival error, steps, rollbacks and arrival time, bit for bit; returns
    the simulate run's summary.json."""
    status, out = here(capsys, "sweep", sweep, "--run", run, "--json", "--problem-out", tmp_path / f"p{run}.toml",
                       "--fmu-dir", fmu_dir)
    assert status == 0
    same_rows([json.loads(out)], [rows[run]])
    status, _ = here(capsys, "simulate", tmp_path / f"p{run}.toml", "--out", tmp_path / f"sim{run}", "--fmu-dir", fmu_dir)
    assert status == 0
    s = json.loads((tmp_path / f"sim{run}" / "summary.json").read_text())
    assert (s["arrival_error"], s["steps"], s["rollbacks"], s["arrival_time"]) == (
        rows[run]["arrival_error"], rows[run]["steps"], rows[run]["rollbacks"], rows[run]["arrival_time"])
    return s


# --- the format -------------------------------------------------------------------------------

def test_docs_hold_the_generated_schema_table():
    from acrobat.sweep.spec import sweep_schema_markdown

    assert sweep_schema_markdown() in (ROOT / "docs" / "sweeps.md").read_text()


def test_the_issue_example_expands_to_grid_times_samples(tmp_path):
    from acrobat.sweep.runs import run_values, varied_columns
    from acrobat.sweep.spec import load_sweep

    sweep = write(tmp_path / "s.toml", f'''problem = "{DIVER}"
[sweep]
kind = "cosim"
samples = 200
seed = 1
[vary]
"plant_body.M" = {{ relative_normal = 0.05 }}
"motion.P0" = {{ uniform = [160.0, 180.0] }}
"motion.q0[1]" = {{ grid = [0.0, 3.14, 9] }}
"simulation.step" = [0.05, 0.01, 0.001]
''')
    spec = load_sweep(sweep)
    assert spec.runs == 9 * 3 * 200
    cols = varied_columns(spec, 0, spec.runs)
    # the grid is numpy.linspace, the last factor fastest, the samples innermost
    assert np.array_equal(np.unique(cols["motion.q0[1]"]), np.linspace(0.0, 3.14, 9))
    assert list(cols["simulation.step"][:600:200]) == [0.05, 0.01, 0.001]
    # uniform draws inside [160, 180); relative normal around the base M = 30 with std 1.5:
    # the sample mean within 4 standard errors (1.5 / sqrt(200) * 4 = 0.42)
    P0 = cols["motion.P0"]
    assert 160.0 <= P0.min() and P0.max() < 180.0
    assert abs(cols["plant_body.M"][:200].mean() - 30.0) < 0.42
    # common random numbers: sample s draws the same values at every grid point
    assert np.array_equal(cols["plant_body.M"][:200], cols["plant_body.M"][200:400])
    # a run's values depend on its id alone, not on the range it is made in
    assert run_values(spec, 4321) == {k: (v[4321].item()) for k, v in cols.items()}


@pytest.mark.parametrize("text, field", [
    ('problem = 3\n[vary]\n"motion.P0" = [170.0]\n', "problem"),
    ('problem = "nope.toml"\n[vary]\n"motion.P0" = [170.0]\n', "problem"),
    ('problem = "DIVER"\n[body]\nM = 30.0\n[vary]\n"motion.P0" = [170.0]\n', "problem"),
    ('[vary]\n"motion.P0" = [170.0]\n', "problem"),
    ('problem = "DIVER"\nsurprise = 1\n[vary]\n"motion.P0" = [170.0]\n', "surprise"),
    ('problem = "DIVER"\n', "vary"),
    ('problem = "DIVER"\n[vary]\n', "vary"),
    ('problem = "DIVER"\n[sweep]\nkind = "montecarlo"\n[vary]\n"motion.P0" = [170.0]\n', "sweep.kind"),
    ('problem = "DIVER"\n[sweep]\nsamples = 0\n[vary]\n"motion.P0" = [170.0]\n', "sweep.samples"),
    ('problem = "DIVER"\n[sweep]\nsamples = 2.5\n[vary]\n"motion.P0" = [170.0]\n', "sweep.samples"),
    ('problem = "DIVER"\n[sweep]\nseed = -1\n[vary]\n"motion.P0" = [170.0]\n', "sweep.seed"),
    ('problem = "DIVER"\n[sweep]\nchunk = -5\n[vary]\n"motion.P0" = [170.0]\n', "sweep.chunk"),
    ('problem = "DIVER"\n[sweep]\nmax_wall_time = 0\n[vary]\n"motion.P0" = [170.0]\n', "sweep.max_wall_time"),
    ('problem = "DIVER"\n[sweep]\nisolated = "yes"\n[vary]\n"motion.P0" = [170.0]\n', "sweep.isolated"),
    ('problem = "DIVER"\n[sweep]\nworkers = 3\n[vary]\n"motion.P0" = [170.0]\n', "sweep.workers"),
    ('problem = "DIVER"\n[vary]\n"motion.P0" = [0.0]\n', 'vary."motion.P0"[0]'),
    ('problem = "DIVER"\n[vary]\n"motion.P0" = []\n', 'vary."motion.P0"'),
    ('problem = "DIVER"\n[vary]\n"motion.P0" = 170.0\n', 'vary."motion.P0"'),
    ('problem = "DIVER"\n[vary]\n"motion.Q" = [1.0]\n', 'vary."motion.Q"'),
    ('problem = "DIVER"\n[vary]\n"motoin.P0" = [1.0]\n', 'vary."motoin.P0"'),
    ('problem = "DIVER"\n[vary]\n"P0" = [1.0]\n', 'vary."P0"'),
    ('problem = "DIVER"\n[vary]\n"motion.P0[0]" = [1.0]\n', 'vary."motion.P0[0]"'),
    ('problem = "DIVER"\n[vary]\n"motion.q0[2]" = [1.0]\n', 'vary."motion.q0[2]"'),
    ('problem = "DIVER"\n[vary]\n"motion.q0[0]" = [4.0]\n', 'vary."motion.q0[0]"[0]'),
    ('problem = "DIVER"\n[vary]\n"motion.q0" = { uniform = [0.0, 1.0] }\n', 'vary."motion.q0".uniform'),
    ('problem = "DIVER"\n[vary]\n"motion.q0" = [[0.0, 1.0]]\n"motion.q0[1]" = [1.0]\n', 'vary."motion.q0[1]"'),
    ('problem = "DIVER"\n[vary]\n"motion.P0" = { grid = [160.0, 180.0] }\n', 'vary."motion.P0".grid'),
    ('problem = "DIVER"\n[vary]\n"motion.P0" = { grid = [160.0, 180.0, 0] }\n', 'vary."motion.P0".grid'),
    ('problem = "DIVER"\n[vary]\n"motion.P0" = { grid = [-10.0, 10.0, 3] }\n', 'vary."motion.P0".grid[point 1]'),
    ('problem = "DIVER"\n[vary]\n"body.M" = { grid = [0.0, 30.0, 3] }\n', 'vary."body.M".grid[start]'),
    ('problem = "DIVER"\n[vary]\n"motion.P0" = { normal = [170.0] }\n', 'vary."motion.P0".normal'),
    ('problem = "DIVER"\n[vary]\n"motion.P0" = { normal = [170.0, -1.0] }\n', 'vary."motion.P0".normal'),
    ('problem = "DIVER"\n[vary]\n"motion.P0" = { normal = [0.0, 1.0] }\n', 'vary."motion.P0".normal[mean]'),
    ('problem = "DIVER"\n[vary]\n"motion.P0" = { uniform = [180.0, 160.0] }\n', 'vary."motion.P0".uniform'),
    ('problem = "DIVER"\n[vary]\n"body.M" = { uniform = [-1.0, 3.0] }\n', 'vary."body.M".uniform[low]'),
    ('problem = "DIVER"\n[vary]\n"body.M" = { relative_normal = -0.1 }\n', 'vary."body.M".relative_normal'),
    ('problem = "DIVER"\n[vary]\n"body.M" = { relative_uniform = 2.0 }\n', 'vary."body.M".relative_uniform'),
    ('problem = "DIVER"\n[vary]\n"body.M" = { poisson = 2.0 }\n', 'vary."body.M"'),
    ('problem = "DIVER"\n[vary]\n"body.M" = { normal = [30.0, 1.0], uniform = [1.0, 2.0] }\n', 'vary."body.M"'),
    ('problem = "DIVER"\n[vary]\n"simulation.mode" = { uniform = [0.0, 1.0] }\n', 'vary."simulation.mode".uniform'),
    ('problem = "DIVER"\n[vary]\n"simulation.mode" = ["schedule", "both"]\n', 'vary."simulation.mode"[1]'),
    ('problem = "DIVER"\n[vary]\n"robustness.noise_seed" = { grid = [0, 4, 5] }\n',
     'vary."robustness.noise_seed".grid'),
    ('problem = "DIVER"\n[sweep]\nkind = "closed_form"\n[vary]\n"simulation.step" = [0.01]\n',
     'vary."simulation.step"'),
    ('problem = "DIVER"\n[sweep]\nsamples = 1000000000\n[vary]\n"simulation.step" = [0.01, 0.02]\n', "sweep.samples"),
    # [plant_motion] P0 and the [[case]] tables
    ('problem = "DIVER"\n[vary]\n"plant_motion.P0" = [170.0, 0.0]\n', 'vary."plant_motion.P0"[1]'),
    ('problem = "DIVER"\n[vary]\n"plant_motion.u_max" = [5.0]\n', 'vary."plant_motion.u_max"'),
    ('problem = "DIVER"\n[vary]\n"plant_motion.P0" = { grid = [-10.0, 10.0, 3] }\n', 'vary."plant_motion.P0".grid[point 1]'),
    ('problem = "DIVER"\ncase = 3\n', "case"),
    ('problem = "DIVER"\n[case]\nname = "one"\n', "case"),
    ('problem = "DIVER"\ncase = []\n', "case"),
    ('problem = "DIVER"\n[[case]]\nname = 3\n', "case[0].name"),
    ('problem = "DIVER"\n[[case]]\nname = ""\n', "case[0].name"),
    ('problem = "DIVER"\n[[case]]\nname = "a"\n[[case]]\nname = "a"\n', "case[1].name"),
    ('problem = "DIVER"\n[[case]]\nlabel = "a"\n', 'case[0]."label"'),
    ('problem = "DIVER"\n[[case]]\n"motion.Q" = 1.0\n', 'case[0]."motion.Q"'),
    ('problem = "DIVER"\n[[case]]\n"plant_body.M" = -1.0\n', 'case[0]."plant_body.M"'),
    ('problem = "DIVER"\n[[case]]\n"plant_motion.P0" = 0.0\n', 'case[0]."plant_motion.P0"'),
    ('problem = "DIVER"\n[[case]]\n"simulation.mode" = "both"\n', 'case[0]."simulation.mode"'),
    ('problem = "DIVER"\n[[case]]\n"plant_body.M" = [27.0, 33.0]\n', 'case[0]."plant_body.M"'),
    ('problem = "DIVER"\n[[case]]\n"plant_body.M" = { uniform = [27.0, 33.0] }\n', 'case[0]."plant_body.M"'),
    ('problem = "DIVER"\n[[case]]\n"motion.q0[2]" = 1.0\n', 'case[0]."motion.q0[2]"'),
    ('problem = "DIVER"\n[[case]]\n"motion.q0" = [0.0, 1.0]\n"motion.q0[1]" = 1.0\n', 'case[0]."motion.q0[1]"'),
    ('problem = "DIVER"\n[[case]]\n"motion.q0" = [0.0, 1.0]\n[[case]]\n"motion.q0[1]" = 1.0\n',
     'case[1]."motion.q0[1]"'),
    ('problem = "DIVER"\n[vary]\n"plant_body.M" = [27.0]\n[[case]]\n"plant_body.M" = 33.0\n', 'vary."plant_body.M"'),
    ('problem = "DIVER"\n[vary]\n"motion.q0[0]" = [0.1]\n[[case]]\n"motion.q0" = [0.0, 1.0]\n', 'vary."motion.q0[0]"'),
    ('problem = "DIVER"\n[[case]]\n"simulation.start_time" = 1.0\n"simulation.stop_time" = 0.5\n', "case[0]"),
    ('problem = "DIVER"\n[sweep]\nkind = "closed_form"\n[[case]]\n"plant_body.M" = 33.0\n', 'case[0]."plant_body.M"'),
])
def test_a_bad_sweep_file_is_one_line_naming_the_key_and_exit_2(tmp_path, capsys, text, field):
    sweep = write(tmp_path / "bad.toml", text.replace("DIVER", str(DIVER)))
    status, _ = here(capsys, "sweep", sweep, "--out", tmp_path / "out")  # main(), as the console script calls it
    assert status == 2, here.stderr
    lines = here.stderr.strip().splitlines()
    assert len(lines) == 1, here.stderr
    assert f"`{field}`" in lines[0], lines[0]
    assert not (tmp_path / "out" / "runs.parquet").exists()


def test_bad_options_are_one_line_and_exit_2(tmp_path, capsys):
    sweep = write(tmp_path / "s.toml", f'problem = "{DIVER}"\n[sweep]\nkind = "closed_form"\n[vary]\n"motion.P0" = [170.0]\n')
    out = str(tmp_path / "out")
    for args, field in ((["--out", out, "--workers", "0"], "--workers"), (["--run", "1"], "--run"),
                        (["--run", "x"], "--run"), (["--out", out, "--json"], "--json"),
                        (["--run", "0", "--plot"], "--plot"), (["--run", "0", "--out", out], "--out")):
        status, _ = here(capsys, "sweep", sweep, *args)
        assert status == 2 and f"`{field}`" in here.stderr and len(here.stderr.strip().splitlines()) == 1, here.stderr
    res = acrobat("sweep", sweep, "--out", tmp_path / "out", "--workers", "-1")  # and through the console entry
    assert res.returncode == 2 and "`--workers`" in res.stderr, res.stderr


# --- local sweeps against single runs ----------------------------------------------------------

def test_local_cosim_sweep_equals_serial_runs_and_acrobat_simulate(tmp_path, built_fmus, capsys):
    fmu_dir = Path(built_fmus["AcrobatPlant"]).parent
    sweep = write(tmp_path / "s.toml", f'''problem = "{DIVER}"
[sweep]
samples = 3
seed = 7
chunk = 2
[vary]
"plant_body.m" = {{ relative_uniform = 0.1 }}
"simulation.mode" = ["schedule", "feedback"]
''')
    res = acrobat("sweep", sweep, "--out", tmp_path / "out", "--workers", "2", "--fmu-dir", fmu_dir, "--plot")
    assert res.returncode == 0, res.stderr
    rows = read_rows(tmp_path / "out")
    same_rows(rows, serial_rows(sweep, built_fmus))
    assert [r["run"] for r in rows] == list(range(6)) and {r["status"] for r in rows} == {"ok"}
    # runs.parquet as pandas and polars read it: the same columns and values as pyarrow's
    import pandas as pd
    import polars as pl

    frame = pd.read_parquet(tmp_path / "out" / "runs.parquet")
    assert list(frame.columns) == list(rows[0]) and frame["arrival_error"].tolist() == [r["arrival_error"] for r in rows]
    assert pl.read_parquet(tmp_path / "out" / "runs.parquet").to_dicts() == rows
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["runs"] == 6 and summary["by_status"] == {"ok": 6} and summary["workers"] == 2
    errors = sorted(r["arrival_error"] for r in rows)
    assert summary["arrival_error"]["max"] == errors[-1]
    assert summary["arrival_error"]["p50"] == pytest.approx(np.percentile(errors, 50), rel=1e-15)
    assert [w["run"] for w in summary["worst"]][0] == max(rows, key=lambda r: r["arrival_error"])["run"]
    for name in ("distribution.png", "by_parameter.png"):
        assert (tmp_path / "out" / name).stat().st_size > 10_000
    # a row again alone, and as a problem file through `acrobat simulate`: the same numbers
    for run in (1, 4):
        s = row_alone_and_simulated(capsys, tmp_path, sweep, fmu_dir, rows, run)
        assert (s["closed_form"]["case"], s["closed_form"]["k_shift"], s["closed_form"]["T"]) == (
            rows[run]["case"], rows[run]["k_shift"], rows[run]["T"])


def test_closed_form_sweep_equals_acrobat_solve(tmp_path, capsys):
    sweep = write(tmp_path / "s.toml", f'''problem = "{DIVER}"
[sweep]
kind = "closed_form"
chunk = 7
[vary]
"motion.q0[0]" = {{ grid = [-3.0, 3.0, 5] }}
"motion.q0[1]" = {{ grid = [-6.0, 6.0, 4] }}
''')
    res = acrobat("sweep", sweep, "--out", tmp_path / "out", "--workers", "1", "--plot")
    assert res.returncode == 0, res.stderr
    rows = read_rows(tmp_path / "out")
    same_rows(rows, serial_rows(sweep, None))
    assert len(rows) == 20 and {r["status"] for r in rows} == {"ok"}
    assert (tmp_path / "out" / "region.png").is_file() and (tmp_path / "out" / "map.png").is_file()
    # --resume --plot on the finished sweep: the pictures drawn again from its runs, nothing else touched
    runs_bytes = (tmp_path / "out" / "runs.parquet").read_bytes()
    for picture in (tmp_path / "out").glob("*.png"):
        picture.unlink()
    status, out = here(capsys, "sweep", sweep, "--out", tmp_path / "out", "--resume", "--plot")
    assert status == 0 and "nothing to run" in here.stderr and "map: " in out
    assert (tmp_path / "out" / "region.png").is_file() and (tmp_path / "out" / "map.png").is_file()
    assert (tmp_path / "out" / "runs.parquet").read_bytes() == runs_bytes
    for run in (0, 9, 19):
        status, out = here(capsys, "sweep", sweep, "--run", run, "--problem-out", tmp_path / "p.toml", "--json")
        assert status == 0
        same_rows([json.loads(out)], [rows[run]])
        status, out = here(capsys, "solve", tmp_path / "p.toml", "--json")
        solved = json.loads(out)
        assert solved["case"] == rows[run]["case"] and solved["k_shift"] == rows[run]["k_shift"]
        assert rows[run]["T"] == pytest.approx(solved["T"], abs=1e-12)  # batch vs scalar solver


def test_partly_failing_sweep_marks_the_failed_rows(tmp_path, built_fmus):
    fmu_dir = Path(built_fmus["AcrobatPlant"]).parent
    problem = write(tmp_path / "p.toml", DIVER.read_text().replace("fold_margin = 0.0", "fold_margin = 0.5"))
    assert "fold_margin = 0.5" in problem.read_text()
    # seed 3: the plant's J_l draws are -0.694, 0.806, 0.921 kg m^2 (the first a bad plant body)
    sweep = write(tmp_path / "s.toml", '''problem = "p.toml"
[sweep]
samples = 3
seed = 3
chunk = 5
[vary]
"motion.q_r[0]" = [0.0, 3.0]
"simulation.stop_time" = [0.0, 0.5]
"plant_body.J_l" = { normal = [0.3, 1.0] }
''')
    res = acrobat("sweep", sweep, "--out", tmp_path / "out", "--workers", "2", "--fmu-dir", fmu_dir)
    assert res.returncode == 0, res.stderr
    rows = read_rows(tmp_path / "out")
    same_rows(rows, serial_rows(sweep, built_fmus))
    assert len(rows) == 12
    for row in rows:
        if row["plant_body.J_l"] <= 0.0:  # a bad plant body: refused as the problem file refuses it
            assert row["status"] == "bad-input" and "plant_body.J_l" in row["message"], row
        elif row["motion.q_r[0]"] == 3.0:  # psi_r beyond the fold line pi - 0.5: an unreachable target
            assert row["status"] == "bad-input" and "q_r[0]" in row["message"], row
        elif row["simulation.stop_time"] == 0.5:  # stopped before the arrival at T = 1.19 s
            assert row["status"] == "no-arrival" and row["arrival_error"] is None, row
        else:
            assert row["status"] == "ok" and math.isfinite(row["arrival_error"]), row  # the schedule, open loop
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["runs"] == 12 and summary["by_status"] == {"bad-input": 8, "no-arrival": 2, "ok": 2}
    assert all(w["status"] != "ok" for w in summary["worst"][:10])


# --- a real cluster: a worker killed, the command killed, --resume --------------------------------

#: appended to the controller FMU's script: a segfault in fmi2ExitInitializationMode for P0 > 175
#: (ctypes reads address 0), the way a broken FMU takes its process down
CRASH_PATCH = """
import ctypes as _crash_ctypes
_crash_exit = AcrobatController.exit_initialization_mode
def _crashing_exit(self):
    if self._values["P0"] > 175.0:
        _crash_ctypes.string_at(0)
    return _crash_exit(self)
AcrobatController.exit_initialization_mode = _crashing_exit
"""


def test_a_run_that_kills_its_worker_is_a_crash_row_and_the_sweep_goes_on(tmp_path, built_fmus):
    """A run that segfaults its worker (a controller FMU patched to crash for P0 = 180): dask gives
    up on the chunk (KilledWorker; allowed-failures 0 here, so at the first death), the engine runs
    the chunk again with every run in a child process, and the crashing run is a ``crash`` row
    while its chunk's other run and the other chunk are the rows a serial run makes."""
    import zipfile

    fmu_dir = tmp_path / "fmus"
    fmu_dir.mkdir()
    for name in ("AcrobatPlant", "AcrobatPlant3"):  # a folder with every FMU is not rebuilt
        shutil.copy(built_fmus[name], fmu_dir / f"{name}.fmu")
    script = "resources/acrobat_controller_fmu.py"
    with zipfile.ZipFile(built_fmus["AcrobatController"]) as src, \
            zipfile.ZipFile(fmu_dir / "AcrobatController.fmu", "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            data = src.read(info)
            dst.writestr(info, data + CRASH_PATCH.encode() if info.filename == script else data)
    sweep = write(tmp_path / "s.toml", f'''problem = "{DIVER}"
[sweep]
chunk = 2
[vary]
"motion.P0" = [170.0, 180.0, 165.0, 170.0]
''')
    env = {**ENV, "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0"}
    res = subprocess.run([*ACROBAT, "sweep", str(sweep), "--out", str(tmp_path / "out"), "--workers", "2",
                          "--fmu-dir", str(fmu_dir)], capture_output=True, text=True, timeout=300, env=env)
    assert res.returncode == 0, res.stderr
    rows = read_rows(tmp_path / "out")
    assert [r["status"] for r in rows] == ["ok", "crash", "ok", "ok"], rows
    assert "SIGSEGV" in rows[1]["message"] and rows[1]["arrival_error"] is None, rows[1]
    good = [r for r in serial_rows(sweep, built_fmus) if r["motion.P0"] != 180.0]  # the unpatched FMUs
    same_rows([r for r in rows if r["status"] == "ok"], good)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["by_status"] == {"crash": 1, "ok": 3}


def _parts(out: Path) -> list[Path]:
    return sorted((out / "parts").glob("chunk-*.parquet"))


@pytest.fixture
def cluster(tmp_path):
    """A `dask scheduler` and two `dask worker` processes (no nanny: a killed worker stays dead).

    The scheduler picks its own port and writes its address to a scheduler file, which the workers
    read (a port chosen here and bound later by the scheduler could be taken meanwhile by another
    test's local cluster). Their logs go to ``tmp_path/*.log``, quoted by :func:`_logs`."""
    dask = str(Path(sys.executable).with_name("dask"))
    (tmp_path / "tmp").mkdir()
    env = {**ENV, "TMPDIR": str(tmp_path / "tmp")}  # the killed worker's FMU folder stays in the test's folder
    address_file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(address_file)],
                              env=env, stdout=subprocess.DEVNULL, stderr=open(tmp_path / "scheduler.log", "w"), cwd=tmp_path)]
    workers = [subprocess.Popen([dask, "worker", "--scheduler-file", str(address_file), "--nthreads", "1", "--no-nanny",
                                 "--no-dashboard", "--local-directory", str(tmp_path / f"w{i}"), "--name", f"w{i}"],
                                env=env, stdout=subprocess.DEVNULL, stderr=open(tmp_path / f"w{i}.log", "w"), cwd=tmp_path)
               for i in range(2)]  # they wait for the scheduler file
    wait_for(lambda: address_file.is_file() and "address" in address_file.read_text() or procs[0].poll() is not None,
             60, "the scheduler's address")
    assert procs[0].poll() is None, _logs(tmp_path)
    address = json.loads(address_file.read_text())["address"]
    try:
        yield address, procs[0], workers
    finally:
        for p in [*workers, *procs]:
            if p.poll() is None:
                p.terminate()  # a worker that closes itself removes its FMU folder
        for p in [*workers, *procs]:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)


def _logs(folder: Path, lines: int = 12) -> str:
    """The last lines of the cluster's logs, for an assertion's message."""
    return "\n".join(f"--- {log.name}\n" + "\n".join(log.read_text(errors="replace").splitlines()[-lines:])
                     for log in sorted(folder.glob("*.log")))


def test_cluster_sweep_survives_a_killed_worker_and_a_killed_command(tmp_path, built_fmus, cluster, capsys):
    """A `dask scheduler` and two `dask worker` processes: one worker SIGKILLed mid-sweep (every run
    once, equal to the serial runs); the command SIGKILLed, then --resume; the scheduler SIGKILLed
    (the command gives up reconnecting after distributed.comm.timeouts.connect, 1 s here, says so in
    one line and exits 1; the parts on disk stay)."""
    address, scheduler, workers = cluster
    fmu_dir = Path(built_fmus["AcrobatPlant"]).parent
    sweep = write(tmp_path / "s.toml", f'''problem = "{DIVER}"
[sweep]
samples = 100
seed = 3
chunk = 4
[vary]
"plant_body.M" = {{ relative_normal = 0.05 }}
"robustness.noise_std" = {{ uniform = [0.0, 0.001] }}
"simulation.mode" = ["feedback"]
"simulation.step" = [0.02]
''')
    reference = serial_rows(sweep, built_fmus)

    # 1. one of the two workers SIGKILLed mid-sweep: its chunks are redone by the other
    out = tmp_path / "out"
    cmd = subprocess.Popen([*ACROBAT, "sweep", str(sweep), "--out", str(out), "--scheduler", address, "--workers", "2",
                            "--fmu-dir", str(fmu_dir)], env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True)
    wait_for(lambda: len(_parts(out)) >= 3 or cmd.poll() is not None, 120, "three chunks on disk")
    assert cmd.poll() is None, "the sweep finished before the worker could be killed"
    workers[0].send_signal(signal.SIGKILL)
    stdout, stderr = cmd.communicate(timeout=120)
    assert cmd.returncode == 0, stderr + _logs(tmp_path)
    assert workers[0].wait(timeout=10) == -signal.SIGKILL
    rows = read_rows(out)
    assert [r["run"] for r in rows] == list(range(100))  # every run once
    same_rows(rows, reference)
    # the sweep's inputs are a worker plugin the scheduler keeps, not data a worker took with it
    # (scattered data once lived on the killed worker alone, and the sweep waited for it for ever)
    assert "lose scattered data" not in (tmp_path / "scheduler.log").read_text()

    # 2. the command itself SIGKILLed mid-sweep (one worker left), then --resume
    out2 = tmp_path / "out2"
    args = [*ACROBAT, "sweep", str(sweep), "--out", str(out2), "--scheduler", address, "--fmu-dir", str(fmu_dir)]
    cmd = subprocess.Popen(args, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wait_for(lambda: len(_parts(out2)) >= 4 or cmd.poll() is not None, 120, "four chunks on disk")
    assert cmd.poll() is None, "the sweep finished before the command could be killed"
    cmd.send_signal(signal.SIGKILL)
    cmd.wait(timeout=10)
    before = {p.name: pq.read_table(p).to_pylist() for p in _parts(out2)}
    assert not (out2 / "runs.parquet").exists()
    status, _ = here(capsys, "sweep", sweep, "--out", out2, "--scheduler", address, "--fmu-dir", fmu_dir)
    assert status == 2 and "--resume" in here.stderr  # unfinished parts are not thrown away unasked
    res = acrobat("sweep", sweep, "--out", out2, "--scheduler", address, "--fmu-dir", fmu_dir, "--resume")
    assert res.returncode == 0, res.stderr + _logs(tmp_path)
    rows2 = read_rows(out2)
    assert [r["run"] for r in rows2] == list(range(100))
    same_rows(rows2, reference)
    # the chunks on disk before the resume were not run again: their wall times are the ones written then
    kept = [row for part in before.values() for row in part]
    assert kept and all(rows2[r["run"]]["wall_time_s"] == r["wall_time_s"] for r in kept)
    assert not _parts(out2)  # merged: the parts are gone, the manifest says complete
    status, out = here(capsys, "sweep", sweep, "--out", out2, "--scheduler", address, "--fmu-dir", fmu_dir, "--resume")
    assert status == 0 and "nothing to run" in here.stderr and out.startswith("100 runs")

    # 3. the scheduler SIGKILLed mid-sweep: one line, exit 1, the chunks written so far kept
    out3 = tmp_path / "out3"
    cmd = subprocess.Popen([*ACROBAT, "sweep", str(sweep), "--out", str(out3), "--scheduler", address, "--fmu-dir",
                            str(fmu_dir)], env={**ENV, "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "1s"},
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wait_for(lambda: len(_parts(out3)) >= 2 or cmd.poll() is not None, 120, "two chunks on disk")
    assert cmd.poll() is None, "the sweep finished before the scheduler could be killed"
    scheduler.send_signal(signal.SIGKILL)
    _, stderr = cmd.communicate(timeout=60)
    ours = [line for line in stderr.splitlines() if line.startswith("acrobat sweep:")]
    assert cmd.returncode == 1 and len(ours) == 1, stderr
    assert "connection to the scheduler" in ours[0] and "--resume" in ours[0], ours[0]
    on_disk = int(ours[0].split(" runs are on disk")[0].rsplit(";", 1)[1].split(" of ")[0])
    assert on_disk == sum(pq.read_table(part).num_rows for part in _parts(out3)) and on_disk >= 8


def test_ctrl_c_stops_a_local_sweep_and_resume_finishes_it(tmp_path, capsys):
    """SIGINT to the command's whole process group, as Ctrl-C in a terminal sends it (the local
    workers get it too): exit 130, one line, the chunks on disk; --resume finishes."""
    sweep = write(tmp_path / "s.toml", f'''problem = "{DIVER}"
[sweep]
kind = "closed_form"
samples = 200000
chunk = 5000
[vary]
"motion.q0[1]" = {{ uniform = [-6.0, 6.0] }}
"motion.q0[0]" = {{ uniform = [-3.0, 3.0] }}
''')  # 40 chunks: a test process the machine's load holds back between the two parts and its
    # SIGINT still finds the sweep running
    out = tmp_path / "out"
    cmd = subprocess.Popen([*ACROBAT, "sweep", str(sweep), "--out", str(out), "--workers", "2"], env=ENV,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    wait_for(lambda: len(_parts(out)) >= 2 or cmd.poll() is not None, 120, "two chunks on disk")
    os.killpg(cmd.pid, signal.SIGINT)
    _, stderr = cmd.communicate(timeout=60)
    if cmd.returncode == 0:
        pytest.fail("the sweep finished before SIGINT arrived; make it longer")
    assert cmd.returncode == 130 and "--resume" in stderr and len(stderr.strip().splitlines()) == 1, stderr
    on_disk = len(_parts(out))
    assert 2 <= on_disk < 40
    changed = write(tmp_path / "changed.toml", sweep.read_text().replace("chunk = 5000", "chunk = 5000\nseed = 5"))
    status, _ = here(capsys, "sweep", changed, "--out", out, "--resume")  # other runs: the parts are not theirs
    assert status == 2 and "`--resume`" in here.stderr and "another folder" in here.stderr, here.stderr
    assert len(_parts(out)) == on_disk
    res = acrobat("sweep", sweep, "--out", out, "--workers", "1", "--resume")
    assert res.returncode == 0, res.stderr
    table = pq.read_table(out / "runs.parquet", columns=["run", "status", "T"])
    assert table.num_rows == 200000 and np.array_equal(table.column("run").to_numpy(), np.arange(200000))
    assert table.column("status").unique().to_pylist() == ["ok"]
    assert math.isfinite(float(np.max(table.column("T").to_numpy())))


def test_a_cases_sweep_is_cases_times_product_and_equals_single_runs(tmp_path, built_fmus, capsys):
    """[[case]] tables: one more factor of the product, the slowest; each row equal to the same run
    alone (``run_chunk`` serially, no Dask) and to ``acrobat simulate`` of its problem file, bit for
    bit; the plant's momentum of a case (``[plant_motion] P0``) to ``simulate_problem``'s explicit
    ``plant_P0`` (the Python API's own argument)."""
    from acrobat.problem import diver_problem
    from acrobat.simulation import simulate_problem
    from acrobat.sweep.spec import load_sweep

    fmu_dir = Path(built_fmus["AcrobatPlant"]).parent
    sweep = write(tmp_path / "s.toml", f'''problem = "{DIVER}"
[sweep]
chunk = 2
[vary]
"simulation.mode" = ["schedule", "feedback"]
[[case]]
name = "nominal"
[[case]]
name = "leg CM 10 % out"
"plant_body.l" = 0.88
[[case]]
"plant_motion.P0" = 178.5
"robustness.margin" = 0.12
''')
    spec = load_sweep(sweep)
    assert spec.runs == 3 * 2 and spec.columns == ("scenario", "plant_body.l", "plant_motion.P0", "robustness.margin",
                                                   "simulation.mode")
    res = acrobat("sweep", sweep, "--out", tmp_path / "out", "--workers", "2", "--fmu-dir", fmu_dir)
    assert res.returncode == 0, res.stderr
    rows = read_rows(tmp_path / "out")
    same_rows(rows, serial_rows(sweep, built_fmus))
    # the cases are the slowest factor; a case's columns hold its values, else the base problem's
    assert [(r["scenario"], r["simulation.mode"]) for r in rows] == [
        ("nominal", "schedule"), ("nominal", "feedback"), ("leg CM 10 % out", "schedule"),
        ("leg CM 10 % out", "feedback"), ("case 2", "schedule"), ("case 2", "feedback")]
    assert [r["plant_body.l"] for r in rows] == [0.8, 0.8, 0.88, 0.88, 0.8, 0.8]
    assert [r["plant_motion.P0"] for r in rows] == [170.0] * 4 + [178.5] * 2
    assert [r["robustness.margin"] for r in rows] == [0.0] * 4 + [0.12] * 2
    assert {r["status"] for r in rows} == {"ok"}
    # the plant's own momentum reaches the plant, as the API's plant_P0 gives it (the schedule reads no margin)
    fmus = {name: Path(p) for name, p in built_fmus.items()}
    ref = simulate_problem(diver_problem(), fmus, plant_P0=178.5, mode="schedule", keep_samples=False).summary
    assert (rows[4]["arrival_error"], rows[4]["steps"], rows[4]["rollbacks"]) == (
        ref["arrival_error"], ref["steps"], ref["rollbacks"])
    assert rows[4]["arrival_error"] > 0.1 > 1e-9 > rows[0]["arrival_error"]
    for run in (3, 5):  # a row alone, and its problem file (with [plant_body] / [plant_motion]) through acrobat simulate
        row_alone_and_simulated(capsys, tmp_path, sweep, fmu_dir, rows, run)
    assert "[plant_motion]\nP0 = 178.5" in (tmp_path / "p5.toml").read_text()
    assert "[plant_motion]" not in (tmp_path / "p3.toml").read_text()  # a case's own keys only


def test_a_sweep_without_cases_keeps_its_runs_and_digest():
    """Run ids and the resume digest of a sweep without [[case]] are what they were before the
    tables existed: the digest's input has no "cases" entry (a --resume of an older folder works)."""
    import hashlib

    from acrobat.sweep.spec import parse_sweep

    text = f'problem = "{DIVER}"\n[vary]\n"simulation.step" = [0.01, 0.001]\n"simulation.mode" = ["schedule", "feedback"]\n'
    spec = parse_sweep(text)
    assert spec.runs == 4 and spec.columns == ("simulation.step", "simulation.mode") and spec.cases == ()
    import tomllib

    base = tomllib.loads(DIVER.read_text())
    what = {"base": base, "vary": {"simulation.step": [0.01, 0.001], "simulation.mode": ["schedule", "feedback"]},
            "kind": "cosim", "samples": 1, "seed": 0, "chunk": 50, "max_wall_time": 60.0, "isolated": False}
    assert spec.digest == hashlib.sha256(json.dumps(what, sort_keys=True, default=repr).encode()).hexdigest()


def test_the_example_sweep_files_load():
    from acrobat.sweep.spec import load_sweep

    studies = {name: load_sweep(ROOT / "examples" / "sweeps" / f"robustness-{name}.toml")
               for name in ("mismatch", "noise", "steps", "families")}
    assert studies["mismatch"].runs == 15 * 8 * 2  # nominal + 6 body x 2 + P0 x 2, mode x margin x settle, 2 steps
    assert studies["noise"].runs == 4 * 3 * 5 * 2  # 4 configurations x 3 levels x 5 seeds x 2 steps
    assert studies["steps"].runs == 4 * 8 * 5
    assert studies["families"].runs == 11 * 2 * 8 * 2

    robustness = load_sweep(ROOT / "examples" / "sweeps" / "robustness.toml")
    assert robustness.runs == 2**6 * 2 * 2 * 2  # the 64 corners of the +-10 % box x mode x margin x step
    assert load_sweep(ROOT / "examples" / "sweeps" / "noise.toml").runs == 3 * 10 * 2


def test_reused_instances_give_the_fresh_instances_rows_also_after_a_failed_run(built_fmus):
    """cosim.reuse_instances: fmi2Reset and set up again gives the rows of a new instance, bit for bit,
    also after a run that failed (the controller refused its target: an error logged, NaN outputs)."""
    import hashlib

    import cosim
    from acrobat.problem import diver_problem
    from acrobat.simulation import simulate_problem

    def digest(run):
        return hashlib.sha256(run.result.samples.tobytes()).hexdigest()

    problem = diver_problem()
    previous = cosim.reuse_instances(False)
    try:
        fresh = digest(simulate_problem(problem, built_fmus))
        assert cosim.reuse_instances(True) is False
        assert [digest(simulate_problem(problem, built_fmus)) for _ in range(3)] == [fresh] * 3
        # psi_r = 3.0 beyond the fold line pi - 0.5: the controller FMU refuses it at initialization
        with pytest.raises(cosim.MasterError) as err:
            simulate_problem(problem, built_fmus, controller_parameters={"psi_r": 3.0, "fold_margin": 0.5})
        assert err.value.status == "non-finite" and err.value.component == "controller"
        assert digest(simulate_problem(problem, built_fmus)) == fresh
    finally:
        cosim.reuse_instances(previous)


@pytest.mark.parametrize("isolated", ["false", "true"])
def test_a_run_over_its_wall_time_is_a_timeout_row(tmp_path, built_fmus, isolated):
    from acrobat.sweep.spec import load_sweep
    from acrobat.sweep.work import bundle_fmus, run_chunk

    sweep = write(tmp_path / "s.toml", f'''problem = "{DIVER}"
[sweep]
max_wall_time = 0.05
isolated = {isolated}
[vary]
"simulation.step" = [1e-5]
''')  # 1.2e5 steps: several seconds, far over 0.05 s
    row = run_chunk(load_sweep(sweep), bundle_fmus(built_fmus), 0, 1).to_pylist()[0]
    assert row["status"] == "timeout" and "wall" in row["message"], row
    assert row["arrival_error"] is None and row["wall_time_s"] < 30
