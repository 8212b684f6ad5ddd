"""What a worker does: one chunk of runs in, one table of rows out.

:func:`run_chunk` is the task the engine sends; it is a plain function of plain, picklable
arguments (the checked :class:`~acrobat.sweep.spec.SweepSpec`, the FMU files' bytes, a run range),
so the same call runs on a :class:`distributed.LocalCluster`, on a remote ``dask worker`` and in
this process (``acrobat sweep --run ID``, the tests' serial references).

A worker writes the FMUs it receives once (a folder per process, by content hash) and turns on
:func:`cosim.reuse_instances`: an instance is reset (fmi2Reset) and set up again for the next run
instead of being loaded and instantiated anew (about half of a diver run at 10 ms steps); an
instance whose run failed is freed and the next run instantiates a fresh one.
"""
from __future__ import annotations

import atexit
import hashlib
import os
import shutil
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from .runs import ProblemError, run_problem, varied_columns
from .spec import SweepSpec

__all__ = ["RESULT_COLUMNS", "FmuBundle", "run_chunk", "run_chunk_to_part", "bundle_fmus"]

#: the columns after ``run`` and the varied keys, with their Arrow types (docs/sweeps.md)
RESULT_COLUMNS = {
    "status": "string",        # ok, no-arrival, bad-input, refused, timeout, error, fatal, discard, non-finite, crash, ...
    "message": "string",       # "" for ok; else the one line acrobat simulate / solve would print
    "case": "string",          # the closed form's case (controller.CASES)
    "k_shift": "int64",        # the 2 pi k shift of the target
    "T": "float64",            # the closed-form terminal time, s from take-off
    "arrival_error": "float64",  # cosim: max |q - q_r| at the first row in phase ARRIVED, rad
    "arrival_time": "float64",   # cosim: that row's time, s
    "steps": "int64",          # cosim: the master's accepted steps
    "rollbacks": "int64",      # cosim: the master's rollbacks (event location)
    "wall_time_s": "float64",  # the run's own wall time (the only column that differs between two sweeps)
}

#: the columns a run records: what its summary reads (the arrival, the switches); every other
#: output is left unread (the same run, about 7 % less work per step than recording all 22)
SUMMARY_COLUMNS = ("plant.psi", "plant.theta", "controller.u", "controller.phase")

#: name -> (sha256 hex, bytes): the FMU files as they travel to the workers
FmuBundle = dict[str, tuple[str, bytes]]


def bundle_fmus(paths: dict[str, Path]) -> FmuBundle:
    out = {}
    for name, path in paths.items():
        data = Path(path).read_bytes()
        out[name] = (hashlib.sha256(data).hexdigest(), data)
    return out


_HERE: dict[tuple, dict[str, Path]] = {}
_HERE_LOCK = threading.Lock()


def _fmus_here(bundle: FmuBundle) -> dict[str, Path]:
    """The bundle's FMU files on this machine (written once per process and content)."""
    key = tuple(sorted((name, sha) for name, (sha, _) in bundle.items()))
    with _HERE_LOCK:
        if key not in _HERE:
            folder = Path(tempfile.gettempdir()) / f"acrobat-sweep-fmus-{os.getpid()}"
            if not _HERE:  # the process's folder goes with it (a SIGKILLed worker's stays in the temp folder)
                atexit.register(shutil.rmtree, folder, True)
            paths = {}
            for name, (sha, data) in bundle.items():
                target = folder / sha[:16] / f"{name}.fmu"
                if not target.is_file():
                    target.parent.mkdir(parents=True, exist_ok=True)
                    scratch = target.with_suffix(".part")
                    scratch.write_bytes(data)
                    os.replace(scratch, target)
                paths[name] = target
            _HERE[key] = paths
            import cosim

            cosim.reuse_instances(True)
        return _HERE[key]


def run_chunk(spec: SweepSpec, bundle: FmuBundle | None, start: int, stop: int,
              isolated: bool | None = None) -> dict[str, Any]:
    """Rows of runs ``start .. stop - 1`` as an Arrow table (``run``, the varied keys,
    :data:`RESULT_COLUMNS`; :func:`acrobat.sweep.store.arrow_schema`). ``isolated`` overrides ``[sweep] isolated``
    (the engine's second try of a chunk whose worker died)."""
    values = varied_columns(spec, start, stop)
    if spec.kind == "closed_form":
        results = _closed_form(spec, values, stop - start)
    else:
        fmus = _fmus_here(bundle)
        iso = spec.isolated if isolated is None else isolated
        results = [_cosim_row(spec, {k: v[i] for k, v in values.items()}, fmus, iso) for i in range(stop - start)]
        results = {c: [r[c] for r in results] for c in RESULT_COLUMNS}
    from .store import to_table

    return to_table(spec, {"run": np.arange(start, stop, dtype=np.int64), **values, **results})


def run_chunk_to_part(spec: SweepSpec, bundle: FmuBundle | None, start: int, stop: int, isolated: bool | None,
                      part: str) -> tuple[int, int]:
    """:func:`run_chunk`, its rows written by the worker to the Parquet part ``part`` (a worker
    on the machine of the output folder: the rows do not travel); returns (rows, failed rows)."""
    from .store import failed_rows, write_part

    table = run_chunk(spec, bundle, start, stop, isolated)
    write_part(table, Path(part))
    return table.num_rows, failed_rows(table)


def _row(status: str, message: str = "", **numbers) -> dict:
    row = dict.fromkeys(RESULT_COLUMNS)
    row.update(status=status, message=" ".join(str(message).split()), **numbers)
    return row


def _cosim_row(spec: SweepSpec, values: dict, fmus: dict[str, Path], isolated: bool) -> dict:
    """One co-simulation, as ``acrobat simulate`` runs it (acrobat.simulation.simulate_problem)."""
    from cosim import ConfigurationError, MasterError

    from ..simulation import simulate_problem

    wall = time.perf_counter()
    try:
        problem = run_problem(spec, values)
        run = simulate_problem(problem, fmus, max_wall_time=spec.max_wall_time, keep_samples=False, isolated=isolated,
                               record=SUMMARY_COLUMNS)
        failure = None
    except ProblemError as err:  # the run's values out of range, or the law refuses them
        return _row("bad-input", str(err), wall_time_s=time.perf_counter() - wall)
    except ConfigurationError as err:  # an FMU refuses a parameter value (its declared range)
        return _row("refused", str(err), wall_time_s=time.perf_counter() - wall)
    except MasterError as err:
        run, failure = getattr(err, "run", None), err
        if run is None:
            return _row(err.status, str(err), wall_time_s=time.perf_counter() - wall)
    except Exception as err:  # anything else is this run's failure, not the sweep's
        return _row("exception", f"{type(err).__name__}: {err}", wall_time_s=time.perf_counter() - wall)
    s = run.summary
    if failure is not None:
        status, message = failure.status, str(failure)
    elif s["arrival_error"] is None:
        status, message = "no-arrival", f"no arrival by the stop time {s.get('last_time')!r} s"
    else:
        status, message = "ok", ""
    return _row(status, message, case=run.solution.case, k_shift=int(run.solution.k_shift), T=float(run.solution.T),
                arrival_error=s["arrival_error"], arrival_time=s["arrival_time"], steps=s["steps"],
                rollbacks=s["rollbacks"], wall_time_s=time.perf_counter() - wall)


class _Failures:
    """The failed rows of a chunk: row -> one line (most chunks have none: no Python object per row)."""

    def __init__(self, n: int):
        self.n, self.lines, self.code = n, [""], np.zeros(n, dtype=np.int32)

    def mark(self, rows, message: str) -> None:
        self.lines.append(" ".join(str(message).split()))
        self.code[rows] = len(self.lines) - 1

    @property
    def failed(self) -> np.ndarray:
        return self.code > 0

    def columns(self):
        import pyarrow as pa

        status = pa.DictionaryArray.from_arrays(pa.array(np.minimum(self.code, 1)), pa.array(["ok", "bad-input"]))
        message = pa.DictionaryArray.from_arrays(pa.array(self.code), pa.array(self.lines))
        return status.cast(pa.string()), message.cast(pa.string())


def _closed_form(spec: SweepSpec, values: dict, n: int) -> dict[str, Any]:
    """The law alone on every run: rows that share every value but the initial posture are solved
    together by ``controller.solve_batch`` (the runs of one chunk, so the arrays do not depend on
    the number of workers). A row the problem file or the law refuses is ``bad-input`` with its message."""
    import pyarrow as pa

    from controller import CASES, solve_batch

    from ..problem import ProblemError as PE
    from ..problem import problem_from_document, solve_problem
    from .runs import run_document

    wall = time.perf_counter()
    fails = _Failures(n)
    case = np.full(n, -1, dtype=np.int64)
    k_shift = np.zeros(n, dtype=np.int64)
    T = np.full(n, np.nan)
    posture = [k for k in values if k.startswith("motion.q0")]
    others = [k for k in values if k not in posture]
    if others:
        groups: dict[tuple, list[int]] = {}
        for i in range(n):
            groups.setdefault(tuple(_hashable(values[k][i]) for k in others), []).append(i)
        group_rows = [(dict(zip(others, key)), np.asarray(rows)) for key, rows in groups.items()]
    else:
        group_rows = [({}, np.arange(n))]
    for fixed, rows in group_rows:
        try:
            problem = problem_from_document(run_document(spec, fixed))
        except PE as err:
            fails.mark(rows, str(err))
            continue
        psi0 = np.full(len(rows), problem.q0[0])
        theta0 = np.full(len(rows), problem.q0[1])
        if "motion.q0" in values:
            pairs = np.asarray(values["motion.q0"], dtype=float)[rows]
            psi0, theta0 = pairs[:, 0].copy(), pairs[:, 1].copy()
        if "motion.q0[0]" in values:
            psi0 = np.asarray(values["motion.q0[0]"], dtype=float)[rows]
        if "motion.q0[1]" in values:
            theta0 = np.asarray(values["motion.q0[1]"], dtype=float)[rows]
        good = np.isfinite(psi0) & np.isfinite(theta0) & (np.abs(psi0) <= np.pi - problem.fold_margin)
        for j in np.flatnonzero(~good):  # the problem file's (or the law's) own message for each bad posture
            i = int(rows[j])
            try:
                solve_problem(problem_from_document(run_document(spec, {**fixed, **{k: values[k][i] for k in posture}})))
                message = f"motion.q0 = [{psi0[j]!r}, {theta0[j]!r}]: refused by the closed form"
            except PE as err:
                message = str(err)
            fails.mark(i, message)
        keep = rows[good]
        if len(keep) == 0:
            continue
        try:
            sol = solve_batch(problem.body, problem.P0, problem.u_max, psi0[good], theta0[good], problem.q_r,
                              target=problem.target, fold_margin=problem.fold_margin)
        except Exception as err:  # the law refuses the group's values
            fails.mark(keep, f"{type(err).__name__}: {err}")
            continue
        case[keep], k_shift[keep], T[keep] = sol.case, sol.k_shift, sol.T
    status, message = fails.columns()
    failed = fails.failed
    per_run = (time.perf_counter() - wall) / max(n, 1)
    return {
        "status": status, "message": message,
        "case": pa.DictionaryArray.from_arrays(pa.array(case, mask=case < 0), pa.array(list(CASES))).cast(pa.string()),
        "k_shift": pa.array(k_shift, pa.int64(), mask=failed),
        "T": pa.array(T, pa.float64(), mask=failed | ~np.isfinite(T)),
        "arrival_error": pa.nulls(n, pa.float64()), "arrival_time": pa.nulls(n, pa.float64()),
        "steps": pa.nulls(n, pa.int64()), "rollbacks": pa.nulls(n, pa.int64()),
        "wall_time_s": pa.array(np.full(n, per_run)),
    }


def _hashable(v):
    if isinstance(v, np.ndarray):
        return tuple(float(x) for x in v)
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, list):
        return tuple(v)
    return v
