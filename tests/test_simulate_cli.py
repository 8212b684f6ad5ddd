"""`acrobat simulate` as a user types it: the diver through both FMUs, its files, its errors.

Reference values: the closed form (`controller.solve`) for the switch and arrival times, the
paper's printed digits (III-B) for the diver; the issue's bound 1e-8 for the arrival error.
"""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from fmpy.util import read_csv

import run_shared
from fmu_fixtures import build_folder

ROOT = Path(__file__).resolve().parents[1]
ACROBAT = [sys.executable, "-m", "acrobat.cli"]
SUMMARY_KEYS = {"arrival_time", "q_arrival", "q_r", "arrival_error", "switch_times", "events", "steps", "rollbacks", "wall_time_s"}


@pytest.fixture(scope="module")
def fmu_dir():
    return build_folder()  # `acrobat build`'s folder, built once per run (tests/fmu_fixtures.py)


def acrobat(*args, cwd=ROOT):
    return subprocess.run([*ACROBAT, *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def main_job():
    """``python3 dev.py run``'s command (``acrobat simulate --out results --plot --animate``), run once
    per test run for the tests of its files and of its output: (the finished process, its results folder)."""
    res, folder = run_shared.command_once_per_run(
        "main-job", [*ACROBAT, "simulate", "--out", "results", "--plot", "--animate", "--fmu-dir", build_folder()])
    return res, folder / "results"


def test_simulate_the_diver_writes_results_summary_and_pictures(main_job):
    res, tmp_path = main_job
    assert res.returncode == 0, res.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(summary)
    assert summary["arrival_error"] <= 1e-8  # issue bound
    assert summary["arrival_time"] == pytest.approx(1.1878, abs=5e-5)  # paper, III-B
    assert summary["switch_times"] == pytest.approx([0.5939], abs=5e-5)
    assert summary["switch_times"][0] == pytest.approx(summary["closed_form"]["switch_times"][0], abs=1e-8)
    table = read_csv(tmp_path / "results.csv")
    same_time = (table["time"][1:] == table["time"][:-1]).nonzero()[0]
    assert len(same_time) == 2  # a left and a right row at the switch and at the arrival
    u, psi = table["controller.u"], table["plant.psi"]
    # the state is continuous across an event; u changes there (in schedule mode the controller's
    # outputs at a time event are its right values in both rows: FMI 2.0 co-simulation has no left
    # limit of a time-driven output, see docs/command-line.md)
    assert all(psi[i] == psi[i + 1] for i in same_time)
    assert [u[i - 1] != u[i + 1] for i in same_time] == [True, True]
    assert list(u[same_time + 1]) == [5.0, 0.0]
    for name in ("time_responses.png", "phase_plane.png", "strobe.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "paper (III-B)" in res.stdout and "results/phase_plane.png" in res.stdout


def test_readme_shows_the_real_simulate_output(main_job):
    readme = (ROOT / "README.md").read_text()
    block = re.search(r"<!-- acrobat simulate output -->\n```text\n(.*?)```", readme, re.S)
    assert block, "README lost its pasted `acrobat simulate` output"
    res, results = main_job
    assert res.returncode == 0, res.stderr

    def stable(text):  # the wall time varies from run to run
        return [line for line in text.strip().splitlines() if not line.startswith("master:")]

    assert stable(res.stdout) == stable(block.group(1))
    assert (results / "flight.gif").read_bytes()[:6] == b"GIF89a"


@pytest.mark.parametrize(
    "args,field",
    [
        (("--step", "-1"), "--step"),
        (("--step", "abc"), "--step"),
        (("--mode", "sometimes"), "--mode"),
        (("--master", "free"), "--master"),
        (("--stop-time", "0"), "--stop-time"),
        (("--stop-time", "nan"), "--stop-time"),
    ],
)
def test_bad_options_are_one_line_and_exit_2(tmp_path, fmu_dir, args, field):
    res = acrobat("simulate", "--out", tmp_path, "--fmu-dir", fmu_dir, *args)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and f"`{field}`" in lines[0] and "Traceback" not in res.stderr


def test_stop_time_before_start_in_the_file_is_refused(tmp_path, fmu_dir):
    problem = (ROOT / "examples" / "diver.toml").read_text() + "\n[simulation]\nstart_time = 1.0\nstop_time = 0.5\n"
    (tmp_path / "p.toml").write_text(problem)
    res = acrobat("simulate", tmp_path / "p.toml", "--out", tmp_path / "out", "--fmu-dir", fmu_dir)
    assert res.returncode == 2 and "`simulation.stop_time` = 0.5" in res.stderr


def test_a_stopped_run_keeps_its_results_and_says_why(tmp_path, fmu_dir):
    # a wall-clock budget far below what 500,000 steps take (about 30 s at the measured ~17k
    # steps/s), and above the instantiation time under load: the master stops with 'timeout'
    res = acrobat("simulate", "--out", tmp_path, "--fmu-dir", fmu_dir, "--step", "1e-5", "--stop-time", "5.0",
                  "--max-wall-time", "1.5")
    assert res.returncode == 1
    assert len(res.stderr.strip().splitlines()) == 1 and "wall-clock budget" in res.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "timeout" and "max_wall_time" in summary["message"]
    table = read_csv(tmp_path / "results.csv")
    assert 0 < table["time"][-1] < 5.0 and summary["steps"] > 0


def test_feedback_mode_and_fixed_master_from_the_command_line(tmp_path, fmu_dir):
    res = acrobat("simulate", "--out", tmp_path / "fb", "--fmu-dir", fmu_dir, "--mode", "feedback", "--step", "0.05")
    assert res.returncode == 0, res.stderr
    fb = json.loads((tmp_path / "fb" / "summary.json").read_text())
    assert fb["mode"] == "feedback" and fb["arrival_error"] <= 1e-8
    res = acrobat("simulate", "--out", tmp_path / "fixed", "--fmu-dir", fmu_dir, "--master", "fixed", "--step", "0.05")
    assert res.returncode == 0, res.stderr
    fixed = json.loads((tmp_path / "fixed" / "summary.json").read_text())
    # the baseline switches at the first grid point after 0.5939 s: 0.6 s, and arrives late (O(h))
    assert fixed["switch_times"] == pytest.approx([0.6], abs=1e-12)
    assert fixed["arrival_error"] > 1e-3


def test_a_damaged_fmu_in_the_fmu_folder_is_bad_input(tmp_path, fmu_dir):
    import os
    import shutil

    bad = tmp_path / "fmus"
    shutil.copytree(fmu_dir, bad)
    (bad / "AcrobatPlant.fmu").write_bytes(b"not a zip")
    for f in bad.iterdir():  # newer than the sources: not rebuilt, so the damaged file is used
        os.utime(f, (f.stat().st_atime, f.stat().st_mtime + 3600))
    res = acrobat("simulate", "--out", tmp_path / "out", "--fmu-dir", bad)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "AcrobatPlant.fmu" in lines[0] and "zip" in lines[0]


def test_model_mismatch_from_the_command_line(tmp_path, fmu_dir):
    """examples/mismatch.toml: the plant's leg CM 10 % closer to the joint than the controller's model.
    Reference numbers: docs/robustness/results.md (l x0.9: schedule 0.45 rad; feedback with margin
    0.12 and settle <= 1e-9 rad), here through the command line's [plant_body] and [robustness]."""
    example = ROOT / "examples" / "mismatch.toml"
    res = acrobat("simulate", example, "--out", tmp_path / "fb", "--fmu-dir", fmu_dir)
    assert res.returncode == 0, res.stderr
    fb = json.loads((tmp_path / "fb" / "summary.json").read_text())
    res = acrobat("simulate", example, "--out", tmp_path / "sch", "--fmu-dir", fmu_dir, "--mode", "schedule")
    assert res.returncode == 0, res.stderr
    sch = json.loads((tmp_path / "sch" / "summary.json").read_text())
    assert fb["mode"] == "feedback" and sch["mode"] == "schedule"
    assert sch["arrival_error"] > 0.1  # the model's error, played exactly
    assert fb["arrival_error"] <= 1e-8
    assert fb["arrival_error"] * 10 <= sch["arrival_error"]  # the "10 times more closely"


def test_the_plants_own_momentum_from_the_command_line(tmp_path, fmu_dir):
    """[plant_motion] P0: the plant FMU takes off with 5 % more momentum than the controller's model
    (the robustness study's "P0 x1.05"). Reference: the same run through the Python API's explicit
    ``simulate_problem(..., plant_P0=178.5)``, bit for bit (same FMUs, master and step); the
    schedule's error is the mismatch's (docs/robustness/results.md: 4.7e-01 rad at 10 ms), far above
    the nominal run's 3.6e-15 rad."""
    from acrobat.problem import diver_problem
    from acrobat.simulation import simulate_problem

    problem = (ROOT / "examples" / "diver.toml").read_text() + "\n[plant_motion]\nP0 = 178.5\n"
    (tmp_path / "p.toml").write_text(problem)
    res = acrobat("simulate", tmp_path / "p.toml", "--out", tmp_path / "out", "--fmu-dir", fmu_dir)
    assert res.returncode == 0, res.stderr
    got = json.loads((tmp_path / "out" / "summary.json").read_text())
    fmus = {name: Path(fmu_dir) / f"{name}.fmu" for name in ("AcrobatController", "AcrobatPlant")}
    ref = simulate_problem(diver_problem(), fmus, plant_P0=178.5, keep_samples=False).summary
    assert (got["arrival_error"], got["arrival_time"], got["steps"], got["rollbacks"]) == (
        ref["arrival_error"], ref["arrival_time"], ref["steps"], ref["rollbacks"])
    assert got["arrival_error"] > 0.1  # the plant turns faster than the schedule planned
    assert got["closed_form"]["T"] == ref["closed_form"]["T"]  # the controller kept motion.P0 = 170


@pytest.mark.parametrize("section, field", [
    ("[plant_motion]\nP0 = 0.0\n", "plant_motion.P0"),
    ("[plant_motion]\nP0 = \"fast\"\n", "plant_motion.P0"),
    ("[plant_motion]\n", "plant_motion.P0"),
    ("[plant_motion]\nP0 = 170.0\nu_max = 5.0\n", "plant_motion.u_max"),
])
def test_a_bad_plant_motion_is_one_line_and_exit_2(tmp_path, fmu_dir, section, field):
    (tmp_path / "p.toml").write_text((ROOT / "examples" / "diver.toml").read_text() + "\n" + section)
    res = acrobat("simulate", tmp_path / "p.toml", "--out", tmp_path / "out", "--fmu-dir", fmu_dir)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and f"`{field}`" in lines[0] and "Traceback" not in res.stderr, res.stderr
    assert not (tmp_path / "out" / "summary.json").exists()
