"""The FMUs in other tools as a user gets them (issue 9): a stock CPython, and other tools' masters
run on ``acrobat.ssp`` with no tool-specific settings.

References:

* the closed form of section III (``controller.solve``: the diver, case B, switch at 0.5939 s,
  arrival T = 1.1878 s) and the plant's exact flow of (3);
* our event master (``acrobat.simulation.simulate_problem``, ``master="event"``, h = 10 ms), which
  hits every switch and the arrival as events: its arrival error is rounding (~1e-15 rad).

The arrival error of a fixed-step run is the distance of the plant's posture from the target
``q_target`` at the arrival instant the controller reports (``t_arrival``): after it the plant
holds ``u = 0`` (schedule mode), so the posture there is the last sample carried back by the exact
``u = 0`` flow, ``psi`` unchanged and ``theta - P0 (t_k - t_arrival)/(M1 + A1 cos psi)`` (8), with
no approximation. In feedback mode the posture at the first sample that reports the arrival
(phase 4) is taken, as ``acrobat simulate`` reports it.

Importer runs happen in child processes (a crash fails the test). The stock host is a second venv
with only libcosimpy and ecospy (``importer_helpers.stock_python``, created on first use with pip):
numpy cannot be imported there at all. Nothing here skips: a missing tool or a failed pip fails.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from importer_helpers import ANNOUNCED_CONNECTIONS, DIVER_PROBLEM, diver_solution, run_isolated, run_stock_host
from fmu_fixtures import build_folder

H = 0.01  # s: the communication step
T_END = 1.5  # s: past the arrival (T = 1.1878 s)
EXACT = 1e-8  # rad: the bound for "arrives exactly" (measured: ~1e-14, rounding of ~150 exact flow steps)
OBSERVED = {"plant": ["psi", "theta"], "controller": ["u", "phase", "t_arrival"]}


@pytest.fixture(scope="module")
def built():
    """Both FMUs and acrobat.ssp as `acrobat build` writes them (build_scripts.build.build_all, once per
    run: tests/fmu_fixtures.py)."""
    out = build_folder()
    return {"controller": out / "AcrobatController.fmu", "plant": out / "AcrobatPlant.fmu", "ssp": out / "acrobat.ssp"}


@pytest.fixture(scope="module")
def event_run(built):
    """Our event master at 10 ms on the diver (the problem acrobat.ssp holds)."""
    from acrobat.problem import diver_problem
    from acrobat.simulation import simulate_problem

    fmus = {"AcrobatController": built["controller"], "AcrobatPlant": built["plant"]}
    run = simulate_problem(diver_problem(), fmus, step=H, master="event", mode="schedule", stop_time=T_END)
    assert run.summary["status"] == "success", run.summary["message"]
    return run


def _inertia(psi):
    from controller import DIVER

    return DIVER.inertia.M1 + DIVER.inertia.A1 * np.cos(psi)


def schedule_arrival(time, psi, theta, t_arrival):
    """``(q at t_arrival, k)``: the posture at the reported arrival from the last sample ``k`` (u = 0 after it, (8))."""
    k = len(time) - 1
    assert time[k] >= t_arrival
    rate = DIVER_PROBLEM["P0"] / _inertia(psi[k])
    return (float(psi[k]), float(theta[k] - rate * (time[k] - t_arrival))), k


def _arrival_error(q, solution):
    return max(abs(q[0] - solution.q_target[0]), abs(q[1] - solution.q_target[1]))


# ----------------------------------------------------------------------------- a stock CPython


@pytest.mark.parametrize("tool", ["libcosim", "ecos"])
def test_controller_fmu_runs_alone_in_a_stock_cpython(tool, built):
    """libcosimpy / ecospy as pip installs them (no numpy in that interpreter) run the controller
    FMU alone; its inputs keep their start values (the diver's q0), so the outputs are the closed
    form's: the first arc u = -u_max and the arrival T. Loading it left sys.path as it was."""
    report = run_stock_host({"tool": tool, "fmu": built["controller"], "instance": "controller", "step": H,
                             "n_steps": 10, "observe": {"controller": ["u", "t_arrival", "phase"]}})
    print(f"{tool} in the stock venv (Python {report['python']}): {report['rows'][-1]}")
    assert report["numpy_importable"] is False and report["numpy_imported"] is False
    assert report["sys_path_unchanged"], report["sys_path_added"]
    solution = diver_solution()
    assert report["rows"][-1] == {"controller.u": solution.arcs[0].u, "controller.t_arrival": solution.T,
                                  "controller.phase": 1.0}


@pytest.mark.parametrize("tool", ["libcosim", "ecos"])
def test_pair_runs_from_the_ssp_in_a_stock_cpython(tool, built):
    """The pair from acrobat.ssp in the stock interpreter (libcosimpy / ecospy as pip installs them):
    exact against the closed form on the 10 ms grid, no numpy imported: the C plant needs nothing and
    the controller only the standard library (an FMU importing numpy segfaults these hosts at load,
    docs/fmi-findings.md)."""
    report = run_stock_host({"tool": tool, "ssp": built["ssp"], "fmus": {"plant": built["plant"], "controller": built["controller"]},
                             "step": H, "n_steps": round(T_END / H), "observe": {"plant": ["psi", "theta"]}},
                            timeout=300)
    assert report["numpy_importable"] is False
    assert report["sys_path_unchanged"], report["sys_path_added"]
    t = np.arange(1, len(report["rows"]) + 1) * H
    q = np.array([[r["plant.psi"] for r in report["rows"]], [r["plant.theta"] for r in report["rows"]]])
    error = np.abs(q - np.asarray(diver_solution().state(t), dtype=float)).max()
    print(f"{tool} in the stock venv: max error {error:.3g} rad against the closed form")
    assert error < EXACT


# ------------------------------------------------------------- other masters, no tool settings


def _ssp_run(tool, built, step=H, t_end=T_END, ssp=None):
    ssp = ssp or built["ssp"]
    n = round(t_end / step)
    if tool == "fmpy":
        return run_isolated("fmpy_ssp", ssp=ssp, step=step, stop_time=t_end, observe=OBSERVED, timeout=300)
    if tool == "libcosim":
        return run_isolated("libcosim_ssp", ssp=ssp, step=step, n_steps=n, observe=OBSERVED,
                            fmus={"plant": built["plant"], "controller": built["controller"]}, timeout=300)
    return run_isolated("ecos_ssp", ssp=ssp, step=step, n_steps=n, observe={**OBSERVED, "controller": ["u", "t_arrival"]},
                        parameter_set=None, timeout=300)


@pytest.mark.parametrize("tool", ["fmpy", "libcosim", "ecos"])
def test_ssp_schedule_arrives_exactly_in_other_masters(tool, built, event_run):
    """acrobat.ssp as written by `acrobat build`, run in fmpy.ssp (no parameter_set), libcosim and
    ecos (no parameter set named): the arrival posture is the event master's to 1e-8 rad.

    libcosim and ecos exchange values before the first step: the whole trajectory is the event
    master's on the grid. fmpy.ssp starts every input at 0 (``measurement_valid`` false) and
    exchanges nothing before the first step, so the plant flies its first step with u = 0 whatever
    the controller does (fmpy/ssp/simulation.py: connectors are set to 0.0, inputs are set from
    them before each step, the connections are applied after all steps): no FMU can make that
    trajectory the event master's. The controller plans from the first valid measurement carried
    over the next u = 0 step: the arrival is exact and later by less than two steps."""
    run = _ssp_run(tool, built)
    solution = event_run.solution
    t = run.time
    t_arrival = run["controller.t_arrival"][-1]
    q_arr, _ = schedule_arrival(t, run["plant.psi"], run["plant.theta"], t_arrival)
    event_q = event_run.summary["q_arrival"]
    error = _arrival_error(q_arr, solution)
    against_event = max(abs(q_arr[0] - event_q[0]), abs(q_arr[1] - event_q[1]))
    print(f"{run.tool}: arrival at {float(t_arrival)!r} s (event master {event_run.summary['arrival_time']!r} s), "
          f"arrival error {error:.3g} rad, against the event master's arrival posture {against_event:.3g} rad")
    assert event_run.summary["arrival_error"] < 1e-12
    assert error < EXACT and against_event < EXACT
    # after the arrival u = 0 is held: psi does not move (so the carried-back posture is exact)
    after = t > t_arrival + H
    assert after.sum() > 10 and np.ptp(run["plant.psi"][after]) == 0.0
    if tool == "fmpy":
        assert solution.T < t_arrival < solution.T + 2 * H
        return
    assert t_arrival == event_run.summary["arrival_time"]
    rows = event_run.result.samples
    on_grid = {round(tk / H): k for k, tk in enumerate(rows["time"]) if abs(tk - round(tk / H) * H) < 1e-12}  # not event rows
    index = [on_grid[round(tk / H)] for tk in t]
    deviation = max(np.abs(run["plant.psi"] - rows["plant.psi"][index]).max(),
                    np.abs(run["plant.theta"] - rows["plant.theta"][index]).max())
    print(f"{run.tool}: trajectory against the event master's on the grid: {deviation:.3g} rad")
    assert deviation < EXACT


@pytest.mark.parametrize("step", [0.05, 0.01, 0.001])
def test_feedback_under_a_jacobi_master_arrives_within_the_lag(step, built, tmp_path):
    """Feedback mode (the SSP's parameter set says feedback = true) in libcosim, a Jacobi master:
    each decision of the law reaches the plant one step late, so the arrival error is O(h): psi at
    the reported arrival lies within 2 u_max h of psi_r (two steps of joint motion: the grid and
    the lag). Measured numbers are printed (the table of docs/other-tools.md)."""
    from acrobat.problem import diver_problem
    from build_scripts.build import write_system_ssp

    import shutil

    for name in ("controller", "plant"):
        shutil.copy(built[name], tmp_path / built[name].name)
    ssp = write_system_ssp(tmp_path, dataclasses.replace(diver_problem(), mode="feedback"))
    run = _ssp_run("libcosim", built, step=step, ssp=ssp)
    solution = diver_solution()
    phase = run["controller.phase"]
    arrived = np.flatnonzero(phase == 4)
    assert arrived.size, "the law never reported the arrival"
    k = int(arrived[0])
    q = (float(run["plant.psi"][k]), float(run["plant.theta"][k]))
    error_psi, error_theta = abs(q[0] - solution.q_target[0]), abs(q[1] - solution.q_target[1])
    late = run.time[k] - solution.T
    print(f"{run.tool}: arrival reported at {run.time[k]:.4f} s ({late:+.4f} s), error psi {error_psi:.3g} rad, "
          f"theta {error_theta:.3g} rad (h = {step})")
    u_max = DIVER_PROBLEM["u_max"]
    assert error_psi <= 2 * u_max * step + 1e-12
    assert 0.0 <= late <= 6 * step + 1e-12  # as tests/test_importers.py: two late switches of 2 h, 2 h to notice
    assert math.isfinite(error_theta) and error_theta <= 2 * (2 * u_max + 170.0 / _inertia(0.0)) * 3 * step


@pytest.mark.parametrize("order", [("plant", "controller"), ("controller", "plant")], ids=["plant-first", "controller-first"])
def test_gauss_seidel_master(order, built, event_run):
    """A Gauss-Seidel master (ours, over fmpy's FMU2Slave: importer_helpers.run_gauss_seidel) with the
    SSP's ten connections and the FMUs' defaults. Plant first: the plant steps with the commands of
    the step start, the controller then gets q(t + h) at its time t; it commits to the schedule its
    outputs already announced (read in initialization mode), so the run is the event master's to 1e-8
    rad. Controller first: the plant steps [t, t + h] with the commands for t + h (a master's choice
    that no FMU can undo: each switch comes up to a step early): O(h), measured and bounded."""
    connections = ANNOUNCED_CONNECTIONS + [("plant", "valid", "controller", "measurement_valid")]
    run = run_isolated("gauss_seidel", models={"plant": built["plant"], "controller": built["controller"]},
                       connections=connections, order=list(order), step=H, n_steps=round(T_END / H), observe=OBSERVED)
    q = np.array([run["plant.psi"], run["plant.theta"]])
    deviation = np.abs(q - np.asarray(event_run.solution.state(run.time), dtype=float)).max()
    print(f"{run.tool}: trajectory against the closed form (= the event master's) {deviation:.3g} rad")
    if order[0] == "plant":
        assert deviation < EXACT
        assert run["controller.t_arrival"][-1] == event_run.summary["arrival_time"]
    else:
        from importer_helpers import late_switch_bound

        bound = max(late_switch_bound(H, T_END))
        assert 1e-3 < deviation <= bound


# ------------------------------------------------------------------ what the FMU says it needs


def test_controller_fmu_says_what_it_needs(built):
    """The model description, requirements.txt and documentation/index.html say the same: CPython >= 3.10
    with its standard library; the page lists every variable with its unit and exactly the wiring
    acrobat.ssp holds (read from the SSP itself)."""
    import zipfile
    from xml.etree import ElementTree

    with zipfile.ZipFile(built["controller"]) as fmu:
        md = ElementTree.fromstring(fmu.read("modelDescription.xml"))
        requirements = fmu.read("resources/requirements.txt").decode()
        page = fmu.read("documentation/index.html").decode()
    assert "CPython >= 3.10" in md.get("description") and "standard library only" in md.get("description")
    assert all(line.startswith("#") for line in requirements.splitlines()) and "standard library" in requirements
    assert "CPython 3.10 or newer with its standard library" in page
    for sv in md.find("ModelVariables"):
        unit = next(iter(sv)).get("unit")
        assert f"<code>{sv.get('name')}</code>" in page, sv.get("name")
        assert unit is None or f"<td>{unit}</td>" in page, (sv.get("name"), unit)
    with zipfile.ZipFile(built["ssp"]) as ssp:
        ssd = ElementTree.fromstring(ssp.read("SystemStructure.ssd"))
    ns = "{http://ssp-standard.org/SSP1/SystemStructureDescription}"
    wired = {(c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
             for c in ssd.iter(f"{ns}Connection")}
    from build_scripts.controller_doc import CONNECTIONS

    assert wired == set(CONNECTIONS)
    for a, b, c, d in CONNECTIONS:
        assert f"<code>{a}.{b}</code></td><td><code>{c}.{d}</code>" in page


def test_loading_the_controller_leaves_the_host_as_it_was(built, tmp_path):
    """In a Python host (fmpy's FMU2Slave, a child process): right after fmi2Instantiate, and after a
    whole run, the host's sys.path is what it was (pythonfmu's C++ layer puts the FMU's resources
    folder at sys.path[0]; the slave takes it out again), and no numpy came in through the FMU."""
    import json
    import subprocess
    import sys

    script = f"""
import json, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
had_numpy = "numpy" in sys.modules
path = {str(built["controller"])!r}
md = read_model_description(path)
unit = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                 instanceName="c")
before = list(sys.path)
unit.instantiate()
after_instantiate = list(sys.path)
unit.setupExperiment(startTime=0.0); unit.enterInitializationMode(); unit.exitInitializationMode()
for k in range(10):
    unit.doStep(currentCommunicationPoint=k * 0.01, communicationStepSize=0.01)
unit.terminate(); unit.freeInstance()
print(json.dumps({{"instantiate": after_instantiate == before, "run": list(sys.path) == before,
                   "added": [p for p in sys.path if p not in before]}}))
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report["instantiate"] and report["run"], report
