"""The system-integration kit: the cross-check reference files and ``acrobat compare``.

References: the closed form of section III (``controller.Solution.state``, (22)/(24), (38)) for the
schedule cases, ``plant.flow`` (exact flow of (3)) for the motion's pieces, fmpy's own cross-check
validation (``fmpy.cross_check.validate_vendor_repo.validate_test_fmu``, ``fmpy.util.read_csv``,
``read_ref_opt_file``) for the files. Results come from real tools: fmpy (each FMU alone, driven by
its ``_in.csv``), libcosim (the pair from an SSP file), ecos (the pair wired by hand) and our cosim
master; deliberately wrong results must fail ``acrobat compare`` for the reason named.
Every importer run happens in a child process (``importer_helpers.run_isolated``). Nothing skips.
"""
from __future__ import annotations

import contextlib
import io
import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fmu_fixtures import ROOT, built_fmus, user_build  # noqa: F401  (fixture)
from importer_helpers import ANNOUNCED_CONNECTIONS, PAIR_CONNECTIONS, pair_models, run_isolated

from build_scripts.cross_check import CASES, MODELS, PAIR_MODEL, reference, write_cross_check

ACROBAT = Path(sys.executable).parent / "acrobat"
SCHEDULE_CASES = [name for name, case in CASES.items() if not case.feedback]
FMU_MODELS = [(name, model) for name in CASES for model in ("AcrobatPlant", "AcrobatController")
              if not (CASES[name].feedback and model == "AcrobatController")]


def acrobat(*args, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([str(ACROBAT), *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=300)


def compare(*args) -> subprocess.CompletedProcess:
    """``acrobat compare ARGS`` through ``acrobat.cli.main`` in this process (a second each saved;
    the bad-input tests, the plain-wiring test and the docs' examples run the real command)."""
    from acrobat.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(["compare", *map(str, args)])
    return subprocess.CompletedProcess(["acrobat", "compare", *map(str, args)], status, out.getvalue(), err.getvalue())


def case_name(case: str, model: str) -> str:
    return case if model == PAIR_MODEL else f"{case}/{model}"


@pytest.fixture(scope="module")
def cross_check_dir(tmp_path_factory) -> Path:
    """All cases' files, as ``acrobat build`` writes them (``build_scripts.cross_check.write_cross_check``)."""
    out = tmp_path_factory.mktemp("build")
    written = write_cross_check(out)
    return written["cross-check references"]


def meta(cross_check_dir: Path, case: str) -> dict:
    return json.loads((cross_check_dir / case / "case.json").read_text())


def write_result(path: Path, time: np.ndarray, columns: dict[str, np.ndarray]) -> Path:
    """A result as a cross-check CSV (``repr`` floats), the way a user's script would write a tool's output."""
    with open(path, "w") as f:
        f.write(",".join(f'"{n}"' for n in ["time", *columns]) + "\n")
        for k in range(len(time)):
            f.write(",".join(repr(float(v)) for v in [time[k], *(c[k] for c in columns.values())]) + "\n")
    return path


def assert_passes(result: Path, case: str) -> str:
    done = compare(result, "--case", case)
    assert done.returncode == 0, f"{result} fails case {case}:\n{done.stdout}{done.stderr}"
    assert done.stderr == ""
    lines = done.stdout.splitlines()
    assert all(line.startswith("PASS") for line in lines[1:-1]) and lines[-1].startswith("passed"), done.stdout
    return done.stdout


def failing(stdout: str) -> dict[str, str]:
    """``{check name: line}`` of the FAIL lines."""
    return {line.split()[1]: line for line in stdout.splitlines() if line.startswith("FAIL  ")}


# ------------------------------------------------------------------------------ the files


def test_every_case_and_model_has_the_cross_check_files(cross_check_dir):
    for name, case in CASES.items():
        for model in MODELS:
            folder = cross_check_dir / name / model
            if case.feedback and model == "AcrobatController":
                assert not folder.exists()
                continue
            expected = {f"{model}_ref.csv", f"{model}_ref.opt", "ReadMe.txt"}
            if model != PAIR_MODEL:
                expected.add(f"{model}_in.csv")  # both FMUs have inputs; the pair has none
            assert {p.name for p in folder.iterdir()} == expected, folder
        assert (cross_check_dir / name / "case.json").is_file()


@pytest.mark.parametrize("case, model", FMU_MODELS)
def test_reference_files_pass_fmpys_cross_check_validation(case, model, cross_check_dir, built_fmus, tmp_path):
    """fmpy's validation of an exported FMU's folder (the vendor-repository layout it expects:
    ``fmus/2.0/cs/<platform>/<tool>/<version>/<Model>/``): the modelDescription, the _ref.opt,
    every column of _ref.csv and _in.csv a variable of the FMU, time not decreasing, sizes."""
    from fmpy import read_model_description
    from fmpy.cross_check.validate_vendor_repo import validate_test_fmu
    from fmpy.util import read_csv, read_ref_opt_file

    folder = tmp_path / "fmus" / "2.0" / "cs" / "linux64" / "acrobat" / "0.1" / model
    shutil.copytree(cross_check_dir / case / model, folder)
    shutil.copy(built_fmus[model], folder / f"{model}.fmu")
    assert validate_test_fmu(str(folder)) == []
    # what fmpy.cross_check.cross_check reads: the options, and the input file with every input
    opts = read_ref_opt_file(str(folder / f"{model}_ref.opt"))
    assert opts["StartTime"] == 0.0 and opts["StopTime"] > 0 and 0 < opts["StepSize"] <= opts["StopTime"]
    inputs = [v.name for v in read_model_description(str(folder / f"{model}.fmu")).modelVariables if v.causality == "input"]
    traj = read_csv(folder / f"{model}_in.csv", variable_names=inputs)
    assert traj.size <= 1000  # the cross-check rules' limit for a result without a warning
    assert np.all(np.diff(traj["time"]) >= 0)


def test_pair_reference_names_variables_of_the_two_fmus(cross_check_dir, built_fmus):
    """The pair's columns are ``<instance>.<variable>`` of the FMUs wired in acrobat.ssp."""
    from fmpy import read_model_description
    from fmpy.cross_check.validate_vendor_repo import read_csv
    from fmpy.util import read_ref_opt_file

    names = [f"{instance}.{v.name}" for instance, fmu in pair_models(built_fmus).items()
             for v in read_model_description(str(fmu)).modelVariables]
    for case in CASES:
        folder = cross_check_dir / case / PAIR_MODEL
        read_csv(str(folder / f"{PAIR_MODEL}_ref.csv"), variable_names=names)  # raises on an unknown column
        read_ref_opt_file(str(folder / f"{PAIR_MODEL}_ref.opt"))


@pytest.mark.parametrize("case", SCHEDULE_CASES)
def test_schedule_references_are_the_closed_form(case, cross_check_dir):
    """Rows: the closed form (Solution.state); the motion's constant-u pieces flown by plant.flow
    agree with it to rounding (1e-12 rad: two exact formulas of (3)); the switch times and T are
    the closed form's; the pair's u is the optimal control, +-u_max on the arcs and 0 after T."""
    from acrobat.compare import load_reference

    spec = CASES[case]
    solution = spec.solution()
    ref = load_reference(cross_check_dir / case / PAIR_MODEL / f"{PAIR_MODEL}_ref.csv")
    t, psi, theta, u = ref.data[:, 0], ref.data[:, 1], ref.data[:, 2], ref.data[:, 3]
    exact = np.asarray(solution.state(t), dtype=float)
    assert np.array_equal(np.vstack([psi, theta]), exact)  # written with repr: the closed form itself
    flown = np.array([ref.motion_state(tk) for tk in t]).T
    assert np.abs(flown - exact).max() < 1e-12
    assert ref.meta["checked"]["switch_times"] == list(solution.switch_times)
    assert ref.meta["checked"]["arrival_time"] == solution.T
    assert set(np.unique(u[t < solution.T])) <= {-spec.u_max, 0.0, spec.u_max}
    assert np.all(u[t > solution.T] == 0.0)
    # each change of u is two rows with one time (left value, right value)
    for t_s in (*solution.switch_times, solution.T):
        rows = np.flatnonzero(t == t_s)
        assert len(rows) == 2 and u[rows[0]] != u[rows[1]], t_s
    # the target: psi_r and theta_r + 2 pi k_shift (the shifted case reaches 3 pi/2 for -pi/2)
    q_T = np.asarray(solution.state(solution.T), dtype=float)
    assert np.abs(q_T - np.asarray(ref.meta["closed_form"]["q_target"])).max() < 1e-12
    if case == "shifted_target":
        assert solution.k_shift == 1 and ref.meta["closed_form"]["q_target"][1] == pytest.approx(1.5 * math.pi, abs=1e-15)


def test_feedback_reference_switches_on_the_line_and_arrives_at_the_target(cross_check_dir):
    """The feedback case has no closed form: its first switch must be where the plant's state
    (plant.flow with the plant's body) meets the margin model's switching line II (the law's
    switching function 0 there, to the 1e-13 s location), its arrival at the target (settle: x = 0)."""
    from acrobat.compare import load_reference
    from controller import FeedbackLaw, Phase

    spec = CASES["feedback_mismatch"]
    ref = load_reference(cross_check_dir / "feedback_mismatch" / PAIR_MODEL / f"{PAIR_MODEL}_ref.csv")
    law = FeedbackLaw.for_solution(spec.solution(), margin=spec.robust_margin, settle=spec.robust_settle)
    (t_s,) = ref.meta["checked"]["switch_times"]
    at_switch = law.decide(ref.motion_state(t_s), Phase.FIRST_ARC, -1)
    # the law switches within its tol (1e-9 rad) of the line: here at the predicted switch time (a
    # time event), 5.7e-10 rad short of it; a located state event would be at 0 to ~2e-12 rad
    assert at_switch.phase is Phase.SECOND_ARC and abs(at_switch.switching_function) <= law.tol
    assert t_s == pytest.approx(0.5752130460, abs=1e-10)  # the event master's switch (acrobat simulate)
    q_arrival = ref.motion_state(ref.meta["checked"]["arrival_time"])
    assert np.abs(np.asarray(q_arrival) - np.asarray(ref.meta["closed_form"]["q_target"])).max() < 1e-9


def test_case_start_values_are_acrobat_systems(tmp_path):
    """The cases' start values equal what ``acrobat simulate`` gives the FMUs (acrobat.simulation.acrobat_system
    with the announced switches), plus the controller's measured posture at q0."""
    from acrobat.simulation import acrobat_system

    for spec in CASES.values():
        system = acrobat_system(case_problem(spec), {"AcrobatController": tmp_path / "c.fmu",
                                                     "AcrobatPlant": tmp_path / "p.fmu"}, announce_switch=True)
        ours = spec.start_values()
        for component in system.components:
            theirs = dict(component.parameters)
            mine = {k: v for k, v in ours[component.name].items() if not (component.name == "controller" and k in ("psi", "theta"))}
            assert {k: theirs[k] for k in mine} == mine, component.name
            extra = set(theirs) - set(mine)
            assert extra <= {"noise_std", "noise_seed", "noise_period"}, extra  # left at the FMU's defaults (0)
            assert all(theirs[k] == 0 for k in extra if k != "noise_period")
        connections = {(c.src_comp, c.src_var, c.dst_comp, c.dst_var) for c in system.connections}
        assert connections == {tuple(c) for c in meta_connections(spec.name)}


def meta_connections(name: str):
    return reference(CASES[name]).meta["connections"]


def test_acrobat_build_writes_the_references(tmp_path):
    """``acrobat build`` (build_scripts.build.build_all) puts the cross-check folder beside the FMUs,
    with the same bytes as ``write_cross_check``."""
    done, folder = user_build()  # `acrobat build --out build/fmus` in a user's folder, once per run
    assert done.returncode == 0, done.stderr
    assert "cross-check references" in done.stdout
    write_cross_check(tmp_path / "again")
    built, again = folder / "build" / "fmus" / "cross-check", tmp_path / "again" / "cross-check"
    files = sorted(p.relative_to(built) for p in built.rglob("*") if p.is_file())
    assert len(files) == 5 + 5 * 3 + 5 * 4 + 4 * 4  # case.json, pair 3 files, plant 4, controller 4 (not in feedback)
    assert files == sorted(p.relative_to(again) for p in again.rglob("*") if p.is_file())
    assert all((built / f).read_bytes() == (again / f).read_bytes() for f in files)


# ------------------------------------------------------------------------- real tools pass


def _fmpy_alone(case: str, model: str, fmu: Path, folder: Path, out: Path) -> Path:
    """fmpy.simulate_fmu of one FMU with the case's start values and its _in.csv, at the _ref.opt step."""
    from fmpy import simulate_fmu
    from fmpy.util import read_csv, read_ref_opt_file, write_csv

    opts = read_ref_opt_file(str(folder / f"{model}_ref.opt"))
    instance = "plant" if model == "AcrobatPlant" else "controller"
    start = json.loads((folder.parent / "case.json").read_text())["start_values"][instance]
    names = list(read_csv(folder / f"{model}_ref.csv").dtype.names[1:])
    result = simulate_fmu(str(fmu), start_values=start, input=read_csv(folder / f"{model}_in.csv"),
                          stop_time=opts["StopTime"], output_interval=opts["StepSize"], output=names)
    write_csv(out, result)
    return out


@pytest.mark.parametrize("case, model", FMU_MODELS)
def test_fmpy_runs_each_fmu_from_its_input_file_and_passes(case, model, cross_check_dir, built_fmus, tmp_path):
    """fmpy.simulate_fmu, as the cross-check rules run an FMU: passes acrobat compare, and fmpy's own
    verdict (fmpy.util.validate_result, the share of samples outside the band) is 0."""
    from fmpy.util import read_csv, validate_result

    folder = cross_check_dir / case / model
    result = _fmpy_alone(case, model, built_fmus[model], folder, tmp_path / "fmpy.csv")
    print(assert_passes(result, case_name(case, model)))
    assert validate_result(read_csv(result), read_csv(folder / f"{model}_ref.csv")) == 0


def case_problem(spec):
    """The case as an acrobat problem (what a problem file with these values gives)."""
    from acrobat.problem import Problem

    return Problem(body=spec.body, P0=spec.P0, u_max=spec.u_max, q0=spec.q0, q_r=spec.q_r, v0=spec.v0,
                   target=spec.target, fold_margin=spec.fold_margin, plant_body=spec.plant_body, mode=spec.mode,
                   step=spec.step, robust_margin=spec.robust_margin, robust_settle=spec.robust_settle)


@pytest.mark.parametrize("case", list(CASES))
def test_our_master_passes(case, built_fmus, tmp_path):
    """Our event master (acrobat.simulation.simulate_problem, what ``acrobat simulate`` runs; the
    docs' worked example runs the command) on each case: its results.csv passes."""
    from acrobat.simulation import simulate_problem

    spec = CASES[case]
    run = simulate_problem(case_problem(spec), built_fmus, stop_time=reference(spec).opt["StopTime"])
    print(assert_passes(run.write(tmp_path)["results"], case))


def _pair_ssp(case: str, fmus, path: Path) -> Path:
    """The pair of ``case`` as an SSP file (cosim.write_ssp: the FMUs, the announced wiring, the
    case's start values as ParameterBindings), as a user would hand it to libcosim."""
    from cosim import write_ssp
    from cosim.system import Component, Connection, System

    spec = reference(CASES[case])
    values = spec.meta["start_values"]
    system = System(components=tuple(Component(n, p, values[n]) for n, p in pair_models(fmus).items()),
                    connections=tuple(Connection(*c) for c in spec.meta["connections"]), name="acrobat")
    return write_ssp(system, path, start_time=0.0, stop_time=spec.opt["StopTime"])


PAIR_OBSERVE = {"plant": ["psi", "theta"], "controller": ["u", "phase"]}


def _pair_result(trajectory, path: Path) -> Path:
    return write_result(path, trajectory.time, {k: trajectory[k] for k in
                                                ("plant.psi", "plant.theta", "controller.u", "controller.phase")})


def _n_steps(case: str) -> tuple[float, int]:
    spec = reference(CASES[case])
    h = spec.opt["StepSize"]
    return h, round(spec.opt["StopTime"] / h)


@pytest.mark.parametrize("case", SCHEDULE_CASES)
def test_libcosim_runs_the_pair_from_an_ssp_file_and_passes(case, built_fmus, tmp_path):
    h, n = _n_steps(case)
    ssp = _pair_ssp(case, built_fmus, tmp_path / "acrobat.ssp")
    trajectory = run_isolated("libcosim_ssp", ssp=ssp, step=h, n_steps=n, observe=PAIR_OBSERVE, fmus=pair_models(built_fmus))
    print(trajectory.tool)
    print(assert_passes(_pair_result(trajectory, tmp_path / "libcosim.csv"), case))


@pytest.mark.parametrize("case", SCHEDULE_CASES)
def test_ecos_runs_the_pair_and_passes(case, built_fmus, tmp_path, cross_check_dir):
    h, n = _n_steps(case)
    trajectory = run_isolated("ecos", models=pair_models(built_fmus), connections=ANNOUNCED_CONNECTIONS,
                              start_values=meta(cross_check_dir, case)["start_values"], step=h, n_steps=n,
                              observe=PAIR_OBSERVE)
    print(trajectory.tool)
    print(assert_passes(_pair_result(trajectory, tmp_path / "ecos.csv"), case))


def test_a_fixed_step_master_fails_the_feedback_case_at_the_arrival(built_fmus, tmp_path, cross_check_dir):
    """The feedback case is there to catch a master without events: libcosim (fixed step, no state
    events) switches and settles at communication points, so it misses the target by far more than
    the tolerance; the posture still lies in the band, so only the arrival check can tell."""
    h, n = _n_steps("feedback_mismatch")
    trajectory = run_isolated("libcosim_ssp", ssp=_pair_ssp("feedback_mismatch", built_fmus, tmp_path / "a.ssp"),
                              step=h, n_steps=n, observe=PAIR_OBSERVE, fmus=pair_models(built_fmus))
    done = compare(_pair_result(trajectory, tmp_path / "libcosim.csv"), "--case", "feedback_mismatch")
    print(done.stdout)
    assert done.returncode == 1, done.stdout + done.stderr
    assert "arrival" in failing(done.stdout)


# ----------------------------------------------------------------- wrong results fail right


def test_the_plain_wiring_is_one_step_late_and_fails_the_arrival(built_fmus, tmp_path, cross_check_dir):
    """ecos with psi, theta -> controller and u -> plant only (no announced switches): the switch
    and the stop act at the next communication point. The command's switch itself is in the right
    sample interval and the motion inside the band; the arrival is 0.05 rad off (test_importers)."""
    h, n = _n_steps("diver")
    trajectory = run_isolated("ecos", models=pair_models(built_fmus), connections=PAIR_CONNECTIONS,
                              start_values=meta(cross_check_dir, "diver")["start_values"], step=h, n_steps=n,
                              observe=PAIR_OBSERVE)
    done = acrobat("compare", _pair_result(trajectory, tmp_path / "lag.csv"), "--case", "diver")
    print(done.stdout)
    assert done.returncode == 1
    assert set(failing(done.stdout)) == {"arrival"}, done.stdout
    d_psi = float(re.search(r"\|d psi\| = ([0-9.e+-]+)", failing(done.stdout)["arrival"]).group(1))
    assert d_psi == pytest.approx(0.05, abs=1e-9)  # switch late by 6.12 ms, stop by 2.24 ms: 5 (2 * 6.12 - 2.24) ms
    # docs/verify-import.md shows this output
    doc = (ROOT / "docs" / "verify-import.md").read_text()
    shown = re.search(r"```text\nlag\.csv against case diver.*?\n(.*?)```", doc, flags=re.S).group(1)
    assert shown.splitlines() == done.stdout.splitlines()[1:]


def test_a_parameter_ten_percent_off_fails_the_arrival(built_fmus, tmp_path):
    """The plant's leg l = 0.88 m instead of 0.8 m (the controller keeps 0.8): the schedule is
    played back on another body. theta ends 0.49 rad off at T: inside the cross-check band (10 %
    of theta's 9.4 rad range), so only the arrival check sees it."""
    import dataclasses

    from acrobat.problem import diver_problem
    from acrobat.simulation import simulate_problem
    from controller import Body

    problem = dataclasses.replace(diver_problem(), plant_body=Body(30.0, 0.75, 5.0, 25.0, 0.88, 4.5))
    run = simulate_problem(problem, built_fmus, stop_time=1.5)
    result = run.write(tmp_path)["results"]
    done = compare(result, "--case", "diver")
    print(done.stdout)
    assert done.returncode == 1
    assert set(failing(done.stdout)) == {"arrival"}, done.stdout
    d_theta = float(re.search(r"\|d theta\| = ([0-9.e+-]+)", failing(done.stdout)["arrival"]).group(1))
    assert 0.1 < d_theta < 1.0


def test_a_wrong_u_max_switches_in_the_wrong_interval(cross_check_dir, built_fmus, tmp_path):
    """The controller alone with u_max 10 % high (5.5 rad/s): its schedule, solved for the faster
    joint, switches at another time than the closed form's 0.5939 s, outside the sample interval
    that holds it, and its u (+-5.5) leaves the band; --plot draws the failing signals."""
    folder = cross_check_dir / "diver" / "AcrobatController"
    wrong = tmp_path / "case" / "AcrobatController"
    shutil.copytree(folder, wrong)
    values = json.loads((folder.parent / "case.json").read_text())
    values["start_values"]["controller"]["u_max"] = 5.5
    (wrong.parent / "case.json").write_text(json.dumps(values))
    result = _fmpy_alone("diver", "AcrobatController", built_fmus["AcrobatController"], wrong, tmp_path / "r.csv")
    done = compare(result, "--case", "diver/AcrobatController", "--plot")
    print(done.stdout)
    assert done.returncode == 1
    fails = failing(done.stdout)
    assert "switch" in fails and "u" in fails, done.stdout
    picture = tmp_path / "r.u.png"  # beside the result, named after it and the signal
    assert picture.is_file() and picture.stat().st_size > 10_000
    assert f"picture: {picture}" in done.stdout


@pytest.fixture(scope="module")
def good_result(tmp_path_factory) -> Path:
    """The exact pair motion of the diver, from the reference itself (it passes)."""
    ref = reference(CASES["diver"])
    names, rows = ref.tables[PAIR_MODEL]["ref"]
    data = np.array(rows)
    path = write_result(tmp_path_factory.mktemp("good") / "good.csv", data[:, 0],
                        {n: data[:, j] for j, n in enumerate(names[1:], start=1)})
    assert_passes(path, "diver")
    return path


def assert_bad_input(done: subprocess.CompletedProcess, *words: str) -> None:
    assert done.returncode == 2, done.stdout + done.stderr
    assert done.stdout == ""
    lines = done.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("acrobat compare: error: "), done.stderr
    for word in words:
        assert word in lines[0], lines[0]


def test_a_missing_column_is_bad_input(good_result, tmp_path):
    lines = good_result.read_text().splitlines()
    dropped = [",".join(cell for j, cell in enumerate(line.split(",")) if j != 2) for line in lines]
    (tmp_path / "r.csv").write_text("\n".join(dropped) + "\n")
    assert_bad_input(acrobat("compare", tmp_path / "r.csv", "--case", "diver"), "no column 'plant.theta'")


def test_time_going_back_is_bad_input(good_result, tmp_path):
    lines = good_result.read_text().splitlines()
    lines[10], lines[11] = lines[11], lines[10]
    (tmp_path / "r.csv").write_text("\n".join(lines) + "\n")
    assert_bad_input(acrobat("compare", tmp_path / "r.csv"), "line 12", "time must not decrease")


@pytest.mark.parametrize("what", ["fmu", "toml", "empty", "ragged", "word"])
def test_a_file_that_is_not_csv_is_bad_input(what, built_fmus, good_result, tmp_path):
    path = tmp_path / "r.csv"
    if what == "fmu":
        path = Path(built_fmus["AcrobatPlant"])
        expect = "not a text file"
    elif what == "toml":
        shutil.copy(ROOT / "examples" / "diver.toml", path)
        expect = "the first line must name the columns"
    elif what == "empty":
        path.write_text("")
        expect = "empty"
    elif what == "ragged":
        lines = good_result.read_text().splitlines()
        path.write_text("\n".join(lines[:5] + [lines[5] + ",1.0"] + lines[6:]) + "\n")
        expect = "line 6"
    else:
        lines = good_result.read_text().splitlines()
        path.write_text("\n".join(lines[:3] + [lines[3].replace("-5.0", "minus five", 1)] + lines[4:]) + "\n")
        expect = "'minus five'"
    assert_bad_input(acrobat("compare", path), expect)


def test_unknown_case_and_reference_without_case_json_are_bad_input(good_result, tmp_path):
    assert_bad_input(acrobat("compare", good_result, "--case", "moon"), "not a case", "singular/AcrobatPlant")
    lone = tmp_path / "x_ref.csv"
    shutil.copy(good_result, lone)
    assert_bad_input(acrobat("compare", good_result, "--reference", lone), "missing")


def test_reference_file_and_case_give_the_same_verdict(good_result, cross_check_dir):
    """--reference FILE (the files acrobat build wrote) and --case NAME (computed now) are the same reference."""
    by_file = compare(good_result, "--reference", cross_check_dir / "diver" / "acrobat" / "acrobat_ref.csv")
    by_case = compare(good_result, "--case", "diver")
    assert by_file.returncode == by_case.returncode == 0
    assert by_file.stdout.splitlines()[1:] == by_case.stdout.splitlines()[1:]


def test_non_finite_values_fail_the_signal(good_result, tmp_path):
    lines = good_result.read_text().splitlines()
    cells = lines[20].split(",")
    cells[1] = "nan"
    lines[20] = ",".join(cells)
    (tmp_path / "r.csv").write_text("\n".join(lines) + "\n")
    done = compare(tmp_path / "r.csv")
    assert done.returncode == 1 and "non-finite" in failing(done.stdout)["plant.psi"]


@given(text=st.text(alphabet=st.sampled_from(list('time,"psi.0123456789e-+nan\n\r x')), max_size=200))
def test_any_text_is_a_table_or_one_compare_error(text, tmp_path_factory):
    """The result reader never lets another exception through: a table (time first, not
    decreasing) or a CompareError naming the file (what the command prints as one line)."""
    from acrobat.compare import CompareError, read_table

    path = tmp_path_factory.mktemp("text") / "r.csv"
    path.write_text(text)
    try:
        names, data = read_table(path)
    except CompareError as err:
        assert str(path) in str(err) and "\n" not in str(err)
    else:
        assert names[0].lower() == "time" and data.shape[1] == len(names) and np.all(np.diff(data[:, 0]) >= 0)
