"""The FMUs through the fmpy command line, as a user types it: ``fmpy info``, ``fmpy validate``, ``fmpy simulate``.

References: the plant's closed form ``psi = psi0 + integral of u`` and ``plant.flow`` (exact flow of
(3) for piecewise-constant u), and ``controller.solve`` (section III) for the controller's outputs.
Tolerances: 1e-12 rad for the plant (rounding of the exact flow over ~150 steps); the controller's
outputs are compared exactly (the FMU calls the same closed form).
"""
from __future__ import annotations

import csv
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from fmu_fixtures import ROOT, built_fmus  # noqa: F401  (fixture)

import controller
import plant

PI = math.pi
FMPY = shutil.which("fmpy", path=str(Path(__import__("sys").executable).parent))


def fmpy(*args, cwd) -> subprocess.CompletedProcess:
    assert FMPY is not None, "the `fmpy` command is missing from the venv (pip install fmpy)"
    done = subprocess.run([FMPY, *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, f"fmpy {' '.join(map(str, args))} failed:\n{done.stdout}\n{done.stderr}"
    return done


def read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    booleans = {"True": 1.0, "False": 0.0}  # fmpy writes Boolean outputs (the plant's valid) as True/False
    header, data = rows[0], np.array([[booleans.get(x) if x in booleans else float(x) for x in r] for r in rows[1:]])
    return {name: data[:, i] for i, name in enumerate(header)}


@pytest.mark.parametrize("name", ["AcrobatController", "AcrobatPlant"])
def test_fmpy_info(built_fmus, name, tmp_path):
    out = fmpy("info", built_fmus[name], cwd=tmp_path).stdout
    assert name in out and "Co-Simulation" in out and "Stop Time          1.5" in out
    # fmpy info lists the inputs and outputs, with units and descriptions
    for variable, unit in {"AcrobatController": (("psi", "rad"), ("t_next_switch", "s"), ("u", "rad/s")),
                           "AcrobatPlant": (("u", "rad/s"), ("t_switch", "s"), ("angular_momentum", "kg.m2/s"))}[name]:
        assert any(line.split()[:1] == [variable] and unit in line.split() for line in out.splitlines()), variable


@pytest.mark.parametrize("name", ["AcrobatController", "AcrobatPlant"])
def test_fmpy_validate(built_fmus, name, tmp_path):
    out = fmpy("validate", built_fmus[name], cwd=tmp_path).stdout
    assert out.strip() == "No problems found."


def _plant_reference(t: np.ndarray, pieces, q0=(0.0, PI / 2)):
    """Exact (psi, theta) at times t for u piecewise constant: pieces = [(t_start, u), ...]."""
    body = controller.DIVER
    psi = np.empty_like(t)
    theta = np.empty_like(t)
    for i, ti in enumerate(t):
        q, t_prev = q0, 0.0
        for k, (t_start, u) in enumerate(pieces):
            t_end = pieces[k + 1][0] if k + 1 < len(pieces) else math.inf
            dt = min(ti, t_end) - t_start
            if dt <= 0:
                break
            q = plant.flow(q, u, dt, body, 170.0)
        psi[i], theta[i] = q[0], q[1]
    return psi, theta


def test_fmpy_simulate_plant_with_constant_u(built_fmus, tmp_path):
    fmpy("simulate", built_fmus["AcrobatPlant"], "--start-values", "u", "2.0", "psi0", "-1.0",
         "--output-file", "plant.csv", cwd=tmp_path)
    r = read_csv(tmp_path / "plant.csv")
    t = r["time"]
    assert t[0] == 0.0 and t[-1] == pytest.approx(1.5)  # the DefaultExperiment
    assert np.max(np.abs(r["psi"] - (-1.0 + 2.0 * t))) < 1e-12  # psi = psi0 + u t
    psi_ref, theta_ref = _plant_reference(t, [(0.0, 2.0)], q0=(-1.0, PI / 2))
    assert np.max(np.abs(r["theta"] - theta_ref)) < 1e-12
    assert np.all(r["psi_dot"] == 2.0)
    assert np.max(np.abs(r["angular_momentum"] - 170.0)) < 1e-10  # (1) conserved


def test_fmpy_simulate_plant_with_input_csv(built_fmus, tmp_path):
    # u steps from 1 to -2 at 0.375 s (off the 0.01 s output grid: fmpy shortens the step to it)
    (tmp_path / "u.csv").write_text('"time","u"\n0.0,1.0\n0.375,1.0\n0.375,-2.0\n1.5,-2.0\n')
    fmpy("simulate", built_fmus["AcrobatPlant"], "--input-file", "u.csv", "--output-file", "plant.csv",
         cwd=tmp_path)
    r = read_csv(tmp_path / "plant.csv")
    t = r["time"]
    assert 0.375 in t
    psi_exact = np.where(t <= 0.375, t, 0.375 - 2.0 * (t - 0.375))
    assert np.max(np.abs(r["psi"] - psi_exact)) < 1e-12
    _, theta_ref = _plant_reference(t, [(0.0, 1.0), (0.375, -2.0)])
    assert np.max(np.abs(r["theta"] - theta_ref)) < 1e-12


def test_fmpy_simulate_controller_default_experiment(built_fmus, tmp_path):
    fmpy("simulate", built_fmus["AcrobatController"], "--output-file", "controller.csv", cwd=tmp_path)
    r = read_csv(tmp_path / "controller.csv")
    sol = controller.solve(controller.DIVER, 170.0, 5.0, (0.0, PI / 2), (0.0, 3.5 * PI))
    assert sol.case == "B" and sol.T == pytest.approx(1.1878, abs=1e-4)  # the paper's diver, III-B
    t = r["time"]
    assert t[-1] == pytest.approx(1.5)
    for i, ti in enumerate(t):
        t_next, u_next = sol.next_switch(ti)
        assert r["u"][i] == sol.control(ti), ti
        assert r["phase"][i] == int(sol.phase(ti)), ti
        assert r["t_arrival"][i] == sol.T
        assert r["t_next_switch"][i] == (sol.T if math.isinf(t_next) else t_next)
        assert r["u_next"][i] == u_next
    assert np.all(r["k_shift"] == 0)
    assert np.all(r["x1"] == 0.0) and np.all(r["x2"] == sol.x0[1])  # the inputs stay at the start posture
    assert set(r["phase"]) == {1.0, 3.0, 4.0} and r["u"][-1] == 0.0  # arrived, u = 0 held
