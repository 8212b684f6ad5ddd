"""How a solution is written out: a table for people, a JSON object for programs.

Both read only the public fields of ``controller.Solution`` (case, k_shift, T, switch_times,
switch_states, switch_x, arcs, x0, q0, q_target); nothing here computes.
"""
from __future__ import annotations

import json
from typing import Any

from .problem import Problem

__all__ = ["solution_dict", "solution_json", "solution_table", "simulation_table"]


def _f(x) -> float:
    return float(x)


def _pair(p) -> list[float]:
    return [_f(p[0]), _f(p[1])]


def _phase_name(phase) -> str | None:
    if phase is None:
        return None
    return getattr(phase, "name", str(phase))


def solution_dict(solution) -> dict[str, Any]:
    """The JSON-ready form: ``case, k_shift, T, switch_times, switch_states`` (``[psi, theta]``),
    ``switch_x`` (canonical ``[x1, x2]`` of (6)), ``arcs`` (``{t_start, t_end, u, phase}``),
    ``x0`` and ``q_target`` (``[psi_r, theta_r + 2 pi k_shift]``)."""
    return {
        "case": str(solution.case),
        "k_shift": int(solution.k_shift),
        "T": _f(solution.T),
        "switch_times": [_f(t) for t in solution.switch_times],
        "switch_states": [_pair(q) for q in solution.switch_states],
        "switch_x": [_pair(x) for x in solution.switch_x],
        "arcs": [
            {"t_start": _f(a.t_start), "t_end": _f(a.t_end), "u": _f(a.u), "phase": _phase_name(a.phase)}
            for a in solution.arcs
        ],
        "x0": _pair(solution.x0),
        "q_target": _pair(solution.q_target),
    }


def solution_json(solution) -> str:
    return json.dumps(solution_dict(solution), indent=2)


def _num(x: float) -> str:
    """Parameters as typed: ``30``, ``0.75``, ``170`` (no trailing zeros)."""
    return f"{x:g}"


def solution_table(problem: Problem, solution, title: str) -> str:
    """The readable table of ``acrobat solve``: problem, case, events and arcs, 4 decimals."""
    b = problem.body
    lines = [
        f"problem: {title}",
        f"  body    M = {_num(b.M)} kg, L = {_num(b.L)} m, J_L = {_num(b.J_L)} kg m^2, "
        f"m = {_num(b.m)} kg, l = {_num(b.l)} m, J_l = {_num(b.J_l)} kg m^2",
        f"  motion  P0 = {_num(problem.P0)} kg m^2/s, u_max = {_num(problem.u_max)} rad/s, "
        f"q0 = ({problem.q0[0]:.4f}, {problem.q0[1]:.4f}) rad, q_r = ({problem.q_r[0]:.4f}, {problem.q_r[1]:.4f}) rad",
        f"  options target = {problem.target}, fold_margin = {_num(problem.fold_margin)} rad",
        "",
    ]
    n = len(solution.switch_times)
    k = int(solution.k_shift)
    shift = "" if k == 0 else f" (theta_r + 2 pi * {k} = {_f(solution.q_target[1]):.4f} rad)"
    lines += [
        f"solution: case {solution.case}, T = {_f(solution.T):.4f} s, "
        f"{n} switch{'es' if n != 1 else ''}, k_shift = {k}{shift}",
        "",
    ]
    header = f"  {'event':<10}{'t [s]':>9}{'psi [rad]':>12}{'theta [rad]':>13}{'x1 [rad]':>11}{'x2 [rad]':>11}"
    rows = [header]

    def row(name: str, t: float, q, x) -> str:
        return f"  {name:<10}{_f(t):>9.4f}{_f(q[0]):>12.4f}{_f(q[1]):>13.4f}{_f(x[0]):>11.4f}{_f(x[1]):>11.4f}"

    rows.append(row("start", 0.0, problem.q0, solution.x0))
    for i, (t, q, x) in enumerate(zip(solution.switch_times, solution.switch_states, solution.switch_x), start=1):
        rows.append(row(f"switch {i}", t, q, x))
    rows.append(row("arrival", solution.T, solution.q_target, (0.0, 0.0)))
    lines += rows
    lines += ["", f"  {'arc':<5}{'t_start [s]':>12}{'t_end [s]':>11}{'u [rad/s]':>11}  phase"]
    for i, a in enumerate(solution.arcs, start=1):
        u = _f(a.u)
        u_text = "0" if u == 0.0 else f"{u:+.4f}"  # the singular arc's u = 0 exactly, (38)
        lines.append(f"  {i:<5}{_f(a.t_start):>12.4f}{_f(a.t_end):>11.4f}{u_text:>11}  {_phase_name(a.phase)}")
    return "\n".join(lines)


def simulation_table(summary: dict, *, paper: dict | None = None, paths: dict | None = None) -> str:
    """The run next to the closed form (and next to the paper's printed numbers for its example)."""
    cf = summary["closed_form"]
    rows = []
    head = f"{'':28}{'switch times [s]':>34}{'T / arrival [s]':>18}{'arrival error [rad]':>22}"

    def fmt_times(ts):
        if len(ts) > 3:  # a sliding correction (feedback under mismatch) switches at every step
            return f"{ts[0]:.10f}, ... ({len(ts)} switches)"
        return ", ".join(f"{t:.10f}" for t in ts) if ts else "-"

    def row(label, times, t_end, error):  # one space at least between columns, however long a value
        return f"{label:28} {times:>33} {t_end:>17} {error:>21}"

    if paper is not None:
        rows.append(row("paper (III-B)", ", ".join(f"{t:.4f}" for t in paper["switch_times"]), f"{paper['T']:.4f}", ""))
    rows.append(row("closed form (solve)", fmt_times(cf["switch_times"]), f"{cf['T']:.10f}", "0 (exact)"))
    arr = summary["arrival_time"]
    err = summary["arrival_error"]
    label = f"this run ({summary['master']}, {summary['mode']})"
    rows.append(row(label, fmt_times(summary["switch_times"]), f"{arr:.10f}" if arr is not None else "not arrived",
                    f"{err:.3e}" if err is not None else "-"))
    lines = [
        f"co-simulation: AcrobatController.fmu + AcrobatPlant.fmu under cosim, h = {summary['step']} s, "
        f"case {cf['case']}, k_shift = {cf['k_shift']}",
        "",
        head,
        *rows,
        "",
        f"master: {summary['steps']} steps, {len(summary['events'])} events, {summary['rollbacks']} rollbacks, "
        f"{summary['wall_time_s']:.3f} s wall ({summary['status']})",
    ]
    if paths:
        lines.append("")
        lines.append("written:")
        lines += [f"  {name:15} {path}" for name, path in paths.items()]
    return "\n".join(line.rstrip() for line in lines)
