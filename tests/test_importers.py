"""System tests: our FMUs in other tools (libcosim, ecos) and in a native C host, against the closed form.

Reference: the paper's diver example (III-B), solved in closed form by ``controller.solve``
(case B, switch at 0.5939 s, arrival T = 1.1878 s) and the plant's exact flow ``plant.flow`` of (3).

Both libcosim and ecos are fixed-step Jacobi masters (measured, see ``importer_helpers``): every
link is a zero-order hold of the sender's output at the step start. Played back on such a grid the
schedule switches at the next grid point after ``t_s`` and stops at the next one after ``T``, so
the coupled result is O(h) off the closed form; ``importer_helpers.jacobi_schedule`` is our own
model of that scheme and ``late_switch_bound`` the worst case over grid alignments. With the
announced switch (plant inputs ``t_switch``/``u_after`` and, for the second and third upcoming
changes, ``t_switch_2``/``u_after_2``, ``t_switch_3``/``u_after_3``; parameter ``apply_switch``) the
plant changes ``u`` inside its own step, up to three times, and the coupled result is exact on any
grid.

Every importer run happens in a child process (``run_isolated``): a crash inside an FMU binary
fails the test instead of killing the session. Nothing here skips: a missing tool fails.
"""
from __future__ import annotations

import math
from pathlib import Path
import subprocess

import numpy as np
import pytest

from importer_helpers import (
    ANNOUNCED_CONNECTIONS,
    DIVER_PROBLEM,
    PAIR_CONNECTIONS,
    PAIR_OBSERVED,
    compile_native_host,
    diver_solution,
    extract_fmu,
    fmu_info,
    jacobi_feedback,
    jacobi_schedule,
    late_switch_bound,
    native_host_environment,
    pair_models,
    pair_start_values,
    run_isolated,
    run_native_host,
    ssp_parameter_set_names,
)
from fmu_fixtures import built_fmus  # noqa: F401  (fixture)

T_END = 1.5  # s: past the arrival T = 1.1878 s, so the hold after arrival is checked too
ROUNDING = 1e-11  # rad: 150 exact flow steps, each exact to ~1e-15 relative on |theta| < 13 rad
EXACT = 1e-9  # rad: "does not depend on the grid" for the announced switch (measured: 2e-14)


@pytest.fixture(scope="module")
def fmus(built_fmus):  # noqa: F811
    """Both FMUs, freshly built from the sources (the run's build, tests/fmu_fixtures.py)."""
    built = built_fmus
    assert set(built) == {"AcrobatController", "AcrobatPlant", "AcrobatPlant3"}, built
    return built


@pytest.fixture(scope="module")
def solution():
    return diver_solution()


def _run_pair(tool, fmus, step, *, feedback, announced, t_end=T_END):
    n_steps = round(t_end / step)
    assert abs(n_steps * step - t_end) < 1e-12, "choose steps that divide t_end"
    trajectory = run_isolated(
        tool,
        models=pair_models(fmus),
        connections=ANNOUNCED_CONNECTIONS if announced else PAIR_CONNECTIONS,
        start_values=pair_start_values(feedback=feedback, announced=announced),
        step=step,
        n_steps=n_steps,
        observe=PAIR_OBSERVED,
    )
    print(f"ran in {trajectory.tool}: {n_steps} steps, {trajectory.steps_per_second:.0f} steps/s")
    assert np.allclose(trajectory.time, np.arange(n_steps + 1) * step, rtol=0, atol=1e-9)
    return trajectory


def _state(trajectory):
    return np.array([trajectory["plant.psi"], trajectory["plant.theta"]])


# ------------------------------------------------------------------------ fixed-step masters


@pytest.mark.parametrize("tool", ["libcosim", "ecos"])
def test_pair_schedule_on_fixed_step_grid_is_late_by_at_most_one_step(tool, fmus, solution):
    """Schedule mode, h = 10 ms, plain loop (psi, theta -> controller, u -> plant).

    The tool must reproduce our model of a Jacobi master to rounding, and its terminal error
    against the closed form must be nonzero (the grid matters: the switch at 0.5939 s takes effect
    at 0.60 s, the stop at 1.1878 s at 1.19 s) and within the one-step-late bound.
    """
    h = 0.01
    trajectory = _run_pair(tool, fmus, h, feedback=False, announced=False)
    q = _state(trajectory)
    model = jacobi_schedule(h, len(trajectory.time) - 1, announced=False)
    deviation = np.abs(q - model).max()
    assert deviation < ROUNDING, f"{tool} differs from a Jacobi fixed-step master by {deviation:.3g} rad"

    exact = np.asarray(solution.state(T_END), dtype=float)
    error = np.abs(q[:, -1] - exact)
    bound_psi, bound_theta = late_switch_bound(h, T_END)  # 0.1 rad, 0.32 rad at h = 10 ms
    print(f"{tool}: terminal error psi {error[0]:.4g} rad (bound {bound_psi:.3g}), theta {error[1]:.4g} rad "
          f"(bound {bound_theta:.3g})")
    assert error[0] <= bound_psi and error[1] <= bound_theta
    # the grid alignment of this problem: switch late by 6.12 ms, stop late by 2.24 ms, so
    # d psi = -2 u_max 6.12 ms + u_max 2.24 ms = -0.05 rad exactly (the flow is exact otherwise)
    assert q[0, -1] - exact[0] == pytest.approx(-0.05, abs=1e-12)

    # the command the tool passed on is the schedule sampled at the step starts, and u = 0 is held
    # after the arrival (phase 4)
    t = trajectory.time
    expected_u = np.array([solution.control(tk) for tk in t])
    assert np.array_equal(trajectory["controller.u"], expected_u)
    assert np.array_equal(trajectory["controller.phase"][t > solution.T], np.full((t > solution.T).sum(), 4.0))
    # the plant's own check: the angular momentum (1) stays P0 through every step
    assert np.abs(trajectory["plant.angular_momentum"] - DIVER_PROBLEM["P0"]).max() < 1e-10


@pytest.mark.parametrize("tool", ["libcosim", "ecos"])
@pytest.mark.parametrize("step", [0.01, 0.025, 0.0375])
def test_pair_announced_switch_is_exact_on_any_grid(tool, step, fmus, solution):
    """Schedule mode with t_next_switch -> t_switch and u_next -> u_after connected and the plant's
    ``apply_switch`` on: the plant changes u at the announced instant inside its step, so the coupled
    trajectory equals the closed form at every communication point, whatever the grid."""
    trajectory = _run_pair(tool, fmus, step, feedback=False, announced=True)
    q = _state(trajectory)
    exact = np.asarray(solution.state(trajectory.time), dtype=float)
    error = np.abs(q - exact).max(axis=1)
    print(f"{tool}, h = {step}: max error psi {error[0]:.3g}, theta {error[1]:.3g} rad")
    assert error.max() < EXACT
    assert np.abs(q - jacobi_schedule(step, len(trajectory.time) - 1, announced=True)).max() < ROUNDING


@pytest.mark.parametrize("tool", ["libcosim", "ecos"])
@pytest.mark.parametrize(
    "P0, step",
    [
        pytest.param(140.0, 0.025, id="singular-45ms-step-25ms"),  # switches 0.6283, 0.6733 s: different steps
        pytest.param(150.0, 0.025, id="singular-2ms-step-25ms"),  # switches 0.6283, 0.6305 s: both in [0.625, 0.65]
    ],
)
def test_pair_announced_switch_is_exact_with_a_singular_arc(tool, P0, step, fmus):
    """Case B-singular (P0 = 140 and 150 kg m^2/s for the diver): first arc to the folded posture
    psi = -pi, a singular arc (u = 0), then the second arc. With the announced switch the coupled
    result must be the closed form on the grid also when the singular arc is shorter than a step,
    i.e. when two changes of u fall into one communication step."""
    solution = diver_solution(P0)
    assert solution.case == "B-singular" and len(solution.switch_times) == 2
    n_steps = round(T_END / step)
    trajectory = run_isolated(
        tool, models=pair_models(fmus), connections=ANNOUNCED_CONNECTIONS,
        start_values=pair_start_values(feedback=False, announced=True, P0=P0),
        step=step, n_steps=n_steps, observe=PAIR_OBSERVED,
    )
    print(f"ran in {trajectory.tool}: P0 = {P0}, switches at {solution.switch_times}")
    error = np.abs(_state(trajectory) - np.asarray(solution.state(trajectory.time), dtype=float)).max(axis=1)
    print(f"max error psi {error[0]:.3g}, theta {error[1]:.3g} rad")
    assert error.max() < EXACT, (
        f"P0 = {P0}: error {error.max():.3g} rad against the closed form; switches at {solution.switch_times} s, "
        f"arrival {solution.T} s (are t_switch_2/u_after_2, t_switch_3/u_after_3 connected?)"
    )
    model = jacobi_schedule(step, n_steps, announced=True, P0=P0)
    assert np.abs(_state(trajectory) - model).max() < ROUNDING


@pytest.mark.parametrize("tool", ["libcosim", "ecos"])
def test_pair_feedback_on_fixed_step_grid_arrives_within_a_few_steps(tool, fmus, solution):
    """State-feedback mode (``feedback = true``), h = 10 ms, plain loop.

    A Jacobi master gives the controller the plant's state of the previous step, so each decision
    of the law (switch, arrival) comes up to two steps late (one for the grid, one for the
    measurement delay). Checked: the tool reproduces our model of exactly that scheme
    (``jacobi_feedback``) to rounding; the law still reaches the target posture, psi is settled within
    two steps of joint motion (2 u_max h), the arrival is reported within 6 h of T (each late switch
    costs up to 2 h of extra travel back: 2 x 2 h, plus 2 h to notice the arrival), and afterwards
    u = 0 is held.
    """
    h, u_max = 0.01, DIVER_PROBLEM["u_max"]
    trajectory = _run_pair(tool, fmus, h, feedback=True, announced=False)
    q = _state(trajectory)
    deviation = np.abs(q - jacobi_feedback(h, len(trajectory.time) - 1)).max()
    assert deviation < ROUNDING, f"{tool} differs from a Jacobi master with a one-step delay by {deviation:.3g} rad"
    t_arrival = trajectory["controller.t_arrival"][-1]
    print(f"{tool}: arrival reported at {t_arrival:.4f} s (closed form {solution.T:.4f} s), "
          f"final psi {q[0, -1]:.4g} rad")
    assert solution.T <= t_arrival <= solution.T + 6 * h
    assert trajectory["controller.phase"][-1] == 4 and trajectory["controller.u"][-1] == 0.0
    assert abs(q[0, -1] - DIVER_PROBLEM["q_r"][0]) <= 2 * u_max * h + 1e-12
    # after the reported arrival the plant coasts with u = 0: psi constant
    settled = trajectory.time >= t_arrival + h
    assert np.ptp(q[0, settled]) < 1e-12


# ------------------------------------------------------------------------------------- SSP

SSP_P0 = 180.0  # kg m^2/s: not the FMUs' default (170), so a binding that is not applied shows; case B


@pytest.fixture(scope="module")
def pair_ssp(fmus, tmp_path_factory):
    """The pair as a flat SSP 1.0 archive written by the project's writer (cosim.write_ssp):
    announced-switch wiring, parameters (P0 = 150 in both, apply_switch = true) as ParameterBindings."""
    from cosim import write_ssp
    from cosim.system import Component, Connection, System

    values = pair_start_values(feedback=False, announced=True, P0=SSP_P0)
    models = pair_models(fmus)
    system = System(
        components=tuple(Component(name, path, values[name]) for name, path in models.items()),
        connections=tuple(Connection(*c) for c in ANNOUNCED_CONNECTIONS),
        name="acrobat_pair",
    )
    return write_ssp(system, tmp_path_factory.mktemp("ssp") / "acrobat_pair.ssp", start_time=0.0, stop_time=T_END)


def _check_ssp_run(trajectory):
    from controller import DIVER, solve

    p = DIVER_PROBLEM
    reference = solve(DIVER, SSP_P0, p["u_max"], p["q0"], p["q_r"])
    error = np.abs(_state(trajectory) - np.asarray(reference.state(trajectory.time), dtype=float)).max()
    print(f"ran in {trajectory.tool}: max error {error:.3g} rad against the closed form for P0 = {SSP_P0}")
    # exact only if every binding was applied: P0 in both and apply_switch in the plant
    assert error < EXACT


def test_libcosim_runs_the_pair_from_the_ssp_file(pair_ssp, fmus):
    """libcosim loads the .ssp archive (cosim_ssp_fixed_step_execution_create), applies the
    ParameterBindings and wires the connections: the result is exact on a 25 ms grid."""
    trajectory = run_isolated("libcosim_ssp", ssp=pair_ssp, step=0.025, n_steps=60,
                              observe={"plant": ["psi", "theta"]}, fmus=pair_models(fmus))
    _check_ssp_run(trajectory)


def test_ecos_runs_the_pair_from_the_ssp_file(pair_ssp):
    """ecos loads the .ssp archive too, but applies exactly one *named* parameter set at init
    (it groups ParameterBindings by their ssv:ParameterSet name): every component's binding must
    carry the same set name for ecos to apply them all."""
    names = ssp_parameter_set_names(pair_ssp)
    assert len(names) == 1, (f"the SSP's ParameterSets are named {names}: ecos applies one named set at init, "
                             "so all components' bindings must share one ParameterSet name")
    trajectory = run_isolated("ecos_ssp", ssp=pair_ssp, step=0.025, n_steps=60,
                              observe={"plant": ["psi", "theta"]}, parameter_set=names[0])
    _check_ssp_run(trajectory)


# ------------------------------------------------------------------------------- native host


def test_native_c_host_runs_the_plant_with_constant_u(fmus, tmp_path):
    """tests/native_host/fmi2_host.c (gcc, -ldl; no Python in the host) runs AcrobatPlant.fmu with no
    environment at all (only PATH): the compiled plant needs nothing on the target.

    Constant u = 2 rad/s from psi0 = 0.3 rad, theta0 = 1.0 rad, 200 steps of 10 ms: psi = psi0 + u t
    (to rounding: 200 additions of u h), theta = plant.flow (exact flow of (3)), angular momentum
    = P0. psi passes pi at t = 1.42 s, so the plant's fold warning must reach the host's logger.
    """
    from controller import DIVER
    from plant import flow

    host = compile_native_host(tmp_path)
    extracted = extract_fmu(fmus["AcrobatPlant"], tmp_path / "plant")
    environment = {"PATH": "/usr/bin:/bin"}  # no LD_PRELOAD, PYTHONHOME or PYTHONPATH
    print("ran in native C host with environment", environment)
    psi0, theta0, u, h, n = 0.3, 1.0, 2.0, 0.01, 200
    trajectory, log = run_native_host(
        host, extracted, h, n,
        start_values={"psi0": psi0, "theta0": theta0},
        inputs={"u": u},
        outputs=["psi", "theta", "psi_dot", "angular_momentum"],
        instance="plant",
        env=environment,
    )
    print(trajectory.tool, f"{trajectory.steps_per_second:.0f} steps/s")
    t = trajectory.time
    assert np.array_equal(t, np.arange(n + 1) * h)
    assert np.abs(trajectory["plant.psi"] - (psi0 + u * t)).max() < 1e-13
    exact_theta = flow((psi0, theta0), u, t, DIVER, DIVER_PROBLEM["P0"])[1]
    assert np.abs(trajectory["plant.theta"] - exact_theta).max() < 1e-12
    assert np.all(trajectory["plant.psi_dot"] == u)
    assert np.abs(trajectory["plant.angular_momentum"] - DIVER_PROBLEM["P0"]).max() < 1e-10
    # the logger callback: the FMU's warning reached stderr through fmi2CallbackFunctions.logger
    assert "fmi2Warning" in log and "left [-pi, pi]" in log, log


def test_ecos_command_line_runs_the_plant_with_no_environment(fmus, tmp_path):
    """ecos's own command line (ecospy's ``binaries/ecos``, a C++ program: no Python in the process)
    simulates AcrobatPlant.fmu with an empty environment. u = 0 (its start value): psi stays at psi0
    = 0 and theta turns at P0/(M1 + A1) (3); reference plant.flow, the closed form."""
    import ecospy
    from controller import DIVER
    from plant import flow

    ecos = Path(ecospy.__file__).parent / "binaries" / "ecos"
    ecos.chmod(ecos.stat().st_mode | 0o111)  # pip does not keep the exec bit of the shipped binary
    fmu = tmp_path / "AcrobatPlant.fmu"
    fmu.write_bytes(Path(fmus["AcrobatPlant"]).read_bytes())
    done = subprocess.run([str(ecos), "simulate", "--path", str(fmu), "--stepSize", "0.01", "--stopTime", "1.5"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=120, env={"PATH": "/usr/bin:/bin"})
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    lines = (tmp_path / "AcrobatPlant.csv").read_text().splitlines()
    header = [h.strip() for h in lines[0].split(",")]  # "time", "instance::theta[REAL]", ...
    table = np.array([[float(x) for x in line.split(",")] for line in lines[1:]])
    t, theta = table[:, header.index("time")], table[:, header.index("instance::theta[REAL]")]
    exact = flow((0.0, DIVER_PROBLEM["q0"][1]), 0.0, t, DIVER, DIVER_PROBLEM["P0"])[1]
    # ecos writes 6 decimals ("%f"): the CSV's own rounding, 5e-7, is the tolerance
    assert len(t) == 150 and t[-1] == pytest.approx(1.49) and np.abs(theta - exact).max() <= 5e-7  # rows 0 .. 1.49 s


def test_native_host_value_references_come_from_the_model_description(fmus):
    """The value references passed to the host are the modelDescription's, by name."""
    info = fmu_info(fmus["AcrobatPlant"])
    names = {"u", "psi", "theta", "psi0", "theta0", "angular_momentum"}
    assert names <= set(info.variables)
    vrs = [info.variable(n).value_reference for n in names]
    assert len(set(vrs)) == len(vrs)
    assert info.variable("u").causality == "input" and info.variable("psi").causality == "output"
    assert math.isclose(float(info.variable("theta0").start), DIVER_PROBLEM["q0"][1], rel_tol=1e-15)


# ------------------------------------------------------------------------- one host, two runs


@pytest.mark.parametrize("tool", ["libcosim", "ecos"])
def test_pair_runs_twice_in_one_process(tool, fmus):
    """A host that simulates the pair twice in one process (a notebook, a parameter study) gets the
    same result both times. libcosim and ecos unpack each FMU afresh per execution and delete the
    folder afterwards, while pythonfmu's interpreter keeps the first run's modules."""
    kwargs = dict(
        models=pair_models(fmus), connections=PAIR_CONNECTIONS,
        start_values=pair_start_values(feedback=False, announced=False),
        step=0.05, n_steps=30, observe={"plant": ["psi", "theta"]},
    )
    first = run_isolated(tool, **kwargs)
    second = run_isolated(tool, repeat=2, **kwargs)
    print(f"ran twice in one process in {second.tool}")
    assert np.array_equal(first["plant.psi"], second["plant.psi"])
    assert np.array_equal(first["plant.theta"], second["plant.theta"])
