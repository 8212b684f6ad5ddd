"""``summary.json``: what a person reads first about a sweep.

    runs            rows in runs.parquet (every run of the sweep, once)
    by_status       {status: rows}; "ok" is a run that arrived (cosim) or was solved (closed_form)
    arrival_error   {p50, p90, p99, max, count} over the rows that have one (cosim), rad
    T               the same over the closed-form terminal times, s
    worst           the ten worst rows with their varied values: by arrival error (cosim) or by T
                    (closed_form), failed rows first (they are the worst of all)
    engine, workers, wall_time_s, sweep, kind, chunk

Percentiles are numpy's default (linear interpolation between order statistics).
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["summarize_runs", "WORST"]

WORST = 10


def _stats(values: np.ndarray) -> dict:
    v = values[np.isfinite(values)]
    if len(v) == 0:
        return {"count": 0, "p50": None, "p90": None, "p99": None, "max": None}
    p50, p90, p99 = np.percentile(v, [50, 90, 99])
    return {"count": int(len(v)), "p50": float(p50), "p90": float(p90), "p99": float(p99), "max": float(v.max())}


def _plain(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, list):
        return [_plain(v) for v in value]
    return value


def summarize_runs(table, spec, *, engine: str, workers: int, wall_time_s: float) -> dict:
    """The summary of a sweep's rows (an Arrow table of runs.parquet's columns)."""
    import pyarrow.compute as pc

    counts = pc.value_counts(table.column("status")).to_pylist()  # no Python object per row: 10^7 rows fit
    by_status = {str(c["values"]): int(c["counts"]) for c in sorted(counts, key=lambda c: (-c["counts"], str(c["values"])))}
    err = table.column("arrival_error").to_numpy(zero_copy_only=False).astype(float)
    T = table.column("T").to_numpy(zero_copy_only=False).astype(float)
    failed = pc.not_equal(table.column("status"), "ok").to_numpy(zero_copy_only=False)
    key = err if spec.kind == "cosim" else T
    score = np.where(failed, np.inf, np.nan_to_num(key, nan=-np.inf))
    order = np.lexsort((table.column("run").to_numpy(), -score))[:WORST]  # worst first, then by run
    worst = []
    for i in order:
        row = {"run": int(table.column("run")[int(i)].as_py()), "status": table.column("status")[int(i)].as_py()}
        row.update({name: _plain(table.column(name)[int(i)].as_py()) for name in spec.columns})
        row.update(arrival_error=_plain(float(err[i])), T=_plain(float(T[i])),
                   message=table.column("message")[int(i)].as_py())
        worst.append(row)
    return {
        "sweep": spec.source, "kind": spec.kind, "runs": int(table.num_rows), "by_status": by_status,
        "arrival_error": _stats(err), "T": _stats(T), "worst": worst,
        "engine": engine, "workers": int(workers), "chunk": spec.chunk_size, "wall_time_s": float(wall_time_s),
    }
