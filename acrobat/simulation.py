"""The acrobat as a co-simulation: the controller FMU and the plant FMU coupled by :mod:`cosim`.

This module knows both sides: it turns a :class:`~acrobat.problem.Problem` into a
:class:`cosim.System` (FMUs, parameter values, connections: :func:`build_scripts.system.acrobat_system`,
the system the build writes as ``acrobat.ssp``), tells the master which outputs
announce events, runs it, and reduces the result to the quantities a user checks against the
paper: the switch instants, the arrival time and posture, the arrival error.

Events (``master = "event"``):

* time events: the controller's ``t_next_switch`` and ``t_arrival`` (absolute times of the next
  change of ``u`` and of the arrival), so every switch of the schedule is a step end;
* state events: the controller's ``switching_function``, rising through zero (it is negative
  inside each phase and reaches 0 at the phase's end, see :mod:`controller.feedback`), so that a
  switch the predictions missed (model mismatch, noise) is still located by rollback.

``master = "fixed"`` is the baseline with no event handling: the command changes at the first
communication point after a switch, an O(h) error.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from build_scripts.system import BODY_NAMES, acrobat_system, default_stop_time
from controller import Phase, Solution

from .problem import Problem, solve_problem

__all__ = ["SimulationRun", "RunTracker", "acrobat_system", "simulate_problem", "default_stop_time", "ensure_fmus",
           "PAPER", "OUTPUT_NAMES"]

#: every file ``acrobat simulate`` may write into its output folder
OUTPUT_NAMES = ("results.csv", "events.csv", "summary.json", "time_responses.png", "phase_plane.png", "strobe.png",
                "flight.gif")

#: The paper's printed numbers for its example (section III-B).
PAPER = {"switch_times": (0.5939,), "T": 1.1878, "x_switch": (-2.9694, -4.7124)}

PLANT_OUTPUTS = ("psi", "theta", "psi_dot", "theta_dot", "angular_momentum", "inertia",
                 "cm_x", "cm_y", "joint_x", "joint_y", "body_end_x", "body_end_y", "leg_end_x", "leg_end_y")
CONTROLLER_OUTPUTS = ("u", "phase", "t_arrival", "t_next_switch", "u_next", "x1", "x2", "switching_function")


def ensure_fmus(fmu_dir: str | Path) -> dict[str, Path]:
    """The two FMUs in ``fmu_dir``, built first when missing or older than their sources.

    A build takes the folder's lock (``acrobat build`` holds the same one), waiting for a build in
    progress, so two commands never write the same FMU at once."""
    from build_scripts.build import MODELS, build_fmus, fmus_are_stale

    from .output import folder_lock

    fmu_dir = Path(fmu_dir)
    if fmus_are_stale(fmu_dir):
        with folder_lock(fmu_dir, "--fmu-dir"):
            if fmus_are_stale(fmu_dir):  # not built meanwhile by the holder of the lock
                return build_fmus(fmu_dir)
    return {name: fmu_dir / f"{name}.fmu" for name in MODELS}


@dataclass
class SimulationRun:
    """One co-simulation of a problem: the master's result, the closed form and the summary."""

    problem: Problem
    solution: Solution
    result: object  # cosim.Result
    mode: str
    master: str
    step: float
    summary: dict = field(default_factory=dict)

    def write(self, out_dir: str | Path, *, results: bool = True) -> dict[str, Path]:
        """``results.csv`` (fmpy.util.read_csv reads it; ``results=False``: already streamed
        there), ``events.csv`` and ``summary.json``."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = {
            "results": self.result.write_csv(out / "results.csv") if results else out / "results.csv",
            "events": self.result.write_events_csv(out / "events.csv"),
            "summary": out / "summary.json",
        }
        paths["summary"].write_text(json.dumps(self.summary, indent=2, allow_nan=False, default=_json_default) + "\n")
        return paths

    def pictures(self, out_dir: str | Path, *, animate: bool = False, samples=None,
                 should_stop: Callable[[], bool] | None = None) -> dict[str, Path]:
        """Fig. 6 (time responses), Figs. 3-5 (phase plane), Fig. 7 (strobe; GIF with ``animate``),
        from ``samples`` (default ``result.samples``; the command line reads back results.csv).
        ``should_stop()`` is asked before each picture (a signal arrived): the ones done are returned."""
        from . import plots

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        series = plots.series_from_table(self.result.samples if samples is None else samples)
        makers = {
            "time_responses": lambda: plots.plot_time_responses(series, self.solution, out / "time_responses.png"),
            "phase_plane": lambda: plots.plot_phase_plane(series, self.solution, out / "phase_plane.png"),
            "strobe": lambda: plots.strobe_diver(series, out / "strobe.png", solution=self.solution),
        }
        if animate:
            makers["animation"] = lambda: plots.animate_diver(series, out / "flight.gif", solution=self.solution)
        paths = {}
        for key, make in makers.items():
            if should_stop is not None and should_stop():
                break
            paths[key] = Path(make().path)
        return paths


def _json_default(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    raise TypeError(f"not JSON serializable: {type(value).__name__}")


def _finite_or_none(x: float):
    return float(x) if math.isfinite(x) else None


class RunTracker:
    """What :func:`summarize` needs, read from the rows as the master makes them (a master sink):
    the first row in phase ARRIVED and every change of ``controller.u`` before it. Memory stays
    bounded whatever the run's length; ``downstream`` (e.g. a :class:`cosim.CsvSink`) gets the
    rows next, and ``on_rows(t)`` is called after each batch (a progress bar)."""

    def __init__(self, columns, downstream=None, on_rows: Callable[[float], object] | None = None):
        names = ("time", *columns)
        self.i_u, self.i_phase = names.index("controller.u"), names.index("controller.phase")
        self.i_psi, self.i_theta = names.index("plant.psi"), names.index("plant.theta")
        self.downstream, self.on_rows = downstream, on_rows
        self.prev_u = None
        self.switch_times: list[float] = []
        self.arrival: tuple[float, float, float] | None = None  # (t, psi, theta)
        self.arrived = float(int(Phase.ARRIVED))

    def write(self, rows) -> None:
        if self.arrival is None:
            iu, ip = self.i_u, self.i_phase
            for r in rows:
                if r[ip] == self.arrived:
                    self.arrival = (float(r[0]), float(r[self.i_psi]), float(r[self.i_theta]))
                    break
                u = r[iu]
                if self.prev_u is not None and u != self.prev_u:
                    self.switch_times.append(float(r[0]))  # on the event master these are event rows
                self.prev_u = u
        if self.downstream is not None:
            self.downstream.write(rows)
        if self.on_rows is not None and len(rows):
            self.on_rows(float(rows[-1][0]))

    @classmethod
    def of_samples(cls, samples) -> "RunTracker":
        tracker = cls(samples.dtype.names[1:])
        names = samples.dtype.names
        tracker.write(np.column_stack([samples[n] for n in names]).tolist() if len(samples) else [])
        return tracker


def summarize(problem: Problem, solution: Solution, result, *, mode: str, master: str, step: float,
              tracker: RunTracker | None = None) -> dict:
    """The numbers a user checks: switches, arrival, its error, and the master's counters (from
    ``tracker``, which saw the rows as they were made, or from ``result.samples``)."""
    if tracker is None:
        tracker = RunTracker.of_samples(result.samples)
    q_target = solution.q_target
    start = problem.start_time
    if tracker.arrival is not None:
        arrival_time, psi, theta = tracker.arrival
        q_arr = (psi, theta)
        arrival_error = max(abs(q_arr[0] - q_target[0]), abs(q_arr[1] - q_target[1]))
    else:
        arrival_time, q_arr, arrival_error = None, None, None
    switch_times = list(tracker.switch_times)
    ref_switches = [start + ts for ts in solution.switch_times]
    events = [
        {"time": e.time, "kind": e.kind, "component": e.component, "variable": e.variable,
         "left": _finite_or_none(e.left), "right": _finite_or_none(e.right)}
        for e in result.events
    ]
    summary = {
        "arrival_time": arrival_time,
        "q_arrival": list(q_arr) if q_arr else None,
        "q_r": [float(q_target[0]), float(q_target[1])],
        "arrival_error": arrival_error,
        "switch_times": switch_times,
        "events": events,
        "steps": int(result.steps),
        "rollbacks": int(result.rollbacks),
        "wall_time_s": float(result.wall_time_s),
        "status": result.status,
        "message": result.message,
        "mode": mode,
        "master": master,
        "step": step,
        "closed_form": {
            "case": solution.case,
            "k_shift": solution.k_shift,
            "T": start + solution.T,
            "switch_times": ref_switches,
        },
        "errors_vs_closed_form": {
            "arrival_time": None if arrival_time is None else arrival_time - (start + solution.T),
            "switch_times": [a - b for a, b in zip(switch_times, ref_switches)] if len(switch_times) == len(ref_switches) else None,
        },
    }
    return summary


def simulate_problem(problem: Problem, fmus: dict[str, Path], *, step: float | None = None, mode: str | None = None,
                     master: str | None = None, stop_time: float | None = None, plant_P0: float | None = None,
                     announce_switch: bool = False, controller_parameters: dict | None = None,
                     progress: Callable[[float, float], object] | None = None,
                     max_wall_time: float | None = None, state_saving: str = "predict", sink=None,
                     keep_samples: bool = True, stop=None, isolated: bool = False,
                     record=None) -> SimulationRun:
    """Co-simulate ``problem`` through the two FMUs under :mod:`cosim` and summarize the run.

    Arguments left ``None`` come from the problem's ``[simulation]`` section (``plant_P0``: from
    ``[plant_motion]``). A run that the master
    stops (an FMU error, a timeout, ``stop`` requested) raises :class:`cosim.MasterError`, whose
    ``.result`` holds the rows computed so far and ``.run`` the summarized run. ``sink`` gets the
    rows as they are made (``cosim.simulate(sink=...)``, e.g. a :class:`cosim.CsvSink`); with
    ``keep_samples=False`` they are not also kept in memory (a long run in bounded memory).
    ``isolated``: the master runs in a child process (:func:`cosim.simulate_isolated`: a hung or
    crashing FMU is killed or reported; ``sink`` and ``keep_samples`` do not apply). ``record``:
    the columns to record (default every output of both FMUs; the summary needs ``plant.psi``,
    ``plant.theta``, ``controller.u`` and ``controller.phase``): fewer columns, the same run.
    """
    from cosim import MasterError, simulate, simulate_isolated

    solution = solve_problem(problem)
    if plant_P0 is None:  # [plant_motion] P0 (None: the plant turns with the controller's P0)
        plant_P0 = getattr(problem, "plant_P0", None)
    step = float(step if step is not None else problem.step)
    mode = mode or problem.mode
    master = master or problem.master
    if stop_time is None:
        stop_time = problem.stop_time or default_stop_time(solution, problem.start_time)
    system = acrobat_system(problem, fmus, mode=mode, plant_P0=plant_P0, announce_switch=announce_switch,
                            controller_parameters=controller_parameters)
    if record is None:
        record = [f"plant.{v}" for v in PLANT_OUTPUTS] + [f"controller.{v}" for v in CONTROLLER_OUTPUTS]
    events = master == "event"
    wall = time.perf_counter()
    failure = None
    tracker = None if isolated else RunTracker(record, downstream=sink)
    options = dict(start_time=problem.start_time, stop_time=stop_time, step_size=step, record=record, events=events,
                   time_event_outputs={"controller": ["t_next_switch", "t_arrival"]} if events else None,
                   state_event_outputs={"controller": {"switching_function": +1}},
                   progress=progress, max_wall_time=max_wall_time, state_saving=state_saving, stop=stop)
    try:
        if isolated:
            result = simulate_isolated(system, **options)
        else:
            result = simulate(system, **options, sink=tracker, keep_samples=keep_samples)
    except MasterError as err:  # keep what was computed: the caller may write it
        failure, result = err, err.result
    run = SimulationRun(problem, solution, result, mode, master, step)
    run.summary = summarize(problem, solution, result, mode=mode, master=master, step=step, tracker=tracker)
    run.summary["rows"] = int(result.n_rows if result.n_rows is not None else len(result.samples))
    run.summary["last_time"] = None if result.last_time is None else float(result.last_time)
    run.summary["wall_time_total_s"] = time.perf_counter() - wall
    if failure is not None:
        run.summary["status"], run.summary["message"] = failure.status, str(failure)
        failure.run = run
        raise failure
    return run
