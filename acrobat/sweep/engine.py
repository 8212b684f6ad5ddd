"""The engine: chunks of runs as Dask tasks, rows to disk as each chunk finishes.

* Cluster: an embedded :class:`distributed.LocalCluster` (``--workers N`` worker processes, one
  thread each; default one per core), started and stopped here; or ``--scheduler ADDRESS``, an
  existing cluster (``dask scheduler`` + ``dask worker``), used as it is and left running.
* Work: the sweep is cut into chunks of ``[sweep] chunk`` consecutive runs (the cut depends on the
  sweep alone, never on the workers); each chunk is one task, :func:`acrobat.sweep.work.run_chunk`
  (through :func:`acrobat.sweep.plugin.run_chunk_on_worker`).
  The sweep and the FMU files reach every worker once, as a worker plugin the scheduler keeps
  (:mod:`acrobat.sweep.plugin`: also the workers that join later, and nothing lost with a worker);
  at most a few tasks per worker are in flight, so the scheduler holds thousands of tasks at
  most and the command can stop at once.
* Nothing lost: a finished chunk's rows are written to its Parquet part at once
  (:class:`~acrobat.sweep.store.PartStore`): by the worker itself on the local cluster (the
  rows do not travel), by this process for a remote cluster (the rows come back as Arrow tables); a worker that dies (SIGKILL) has its chunks
  rescheduled by the scheduler on the others, and a finished chunk whose result is not back
  within :data:`GATHER_TIMEOUT_S` (its worker died holding it) is run again under a new key; a
  chunk whose worker died
  ``distributed.scheduler.allowed-failures`` + 1 times (a run that crashes its process) is run
  once more with every run in a child process (``cosim.simulate_isolated``), so the crashing run
  becomes a row with status ``crash``. SIGINT / SIGTERM stop the sweep after the chunks in flight
  are dropped; the parts on disk stay for ``--resume``.
"""
from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import signal
import threading
import time
from dataclasses import dataclass, field

from .spec import SweepSpec
from .store import PartStore, failed_rows, to_table
from .work import RESULT_COLUMNS

__all__ = ["Engine", "SweepProgress", "SchedulerLost"]

#: tasks in flight per worker: enough to keep each busy while a result travels back
IN_FLIGHT_PER_WORKER = 3
#: connecting to a scheduler, and reconnecting after the connection was lost, give up after dask's
#: ``distributed.comm.timeouts.connect`` (its default: 30 s; e.g. DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT=10s)
CONNECT_TIMEOUT_KEY = "distributed.comm.timeouts.connect"
#: a finished chunk's result (a table of rows, or two counts) comes back in well under a second;
#: one that does not within this time was held by a worker that died after finishing it, and the
#: chunk is run again under a new key. Dask reschedules such a chunk itself, but was seen to hang
#: the sweep ("Couldn't gather 1 keys, rescheduling", then nothing for minutes) while the inputs were
#: scattered data, which the dead worker could take with it (now a worker plugin, :mod:`.plugin`):
#: kept as a bound on the wait, whatever dask does
GATHER_TIMEOUT_S = 20


class SchedulerLost(RuntimeError):
    """The client lost its scheduler and could not reconnect: the chunks on disk stay for ``--resume``."""


def _connect_timeout() -> float:
    import dask
    from dask.utils import parse_timedelta

    return float(parse_timedelta(dask.config.get(CONNECT_TIMEOUT_KEY, "30s"), default="s"))


@dataclass
class SweepProgress:
    """What the sweep did: runs done now and before, failed rows, wall time."""

    runs: int
    done_before: int = 0
    done: int = 0
    failed: int = 0
    wall_time_s: float = 0.0
    workers: int = 0
    interrupted: str | None = None
    by_status: dict = field(default_factory=dict)


class Engine:
    """A Dask client on a local or an existing cluster. Use as a context manager."""

    def __init__(self, scheduler: str | None = None, workers: int | None = None):
        self.scheduler, self.n_workers = scheduler, workers
        self.cluster = self.client = None

    def __enter__(self) -> "Engine":
        import dask
        from distributed import Client, LocalCluster

        # a task holds its worker's thread for a chunk (seconds): not an unresponsive event loop; the
        # workers' statistical profiler (a stack sample every 10 ms) and a twice-a-second system
        # monitor are CPU a sweep's runs would rather have (the local cluster's workers take this
        # configuration; a remote cluster's workers keep their own)
        dask.config.set({"distributed.admin.tick.limit": "60s", "distributed.worker.profile.enabled": False,
                         "distributed.admin.system-monitor.interval": "5s"})
        if self.scheduler is None:
            n = self.n_workers or os.cpu_count() or 1
            if (dask.config.get("distributed.worker.multiprocessing-method") == "spawn"
                    and "forkserver" in multiprocessing.get_all_start_methods()):
                # the local workers forked from one process that imported Dask once, not each a fresh
                # interpreter importing it again (dask's default, spawn): 1.1 s of CPU and 0.3 s less
                # per sweep on 2 workers (measured on examples/sweeps/noise.toml); a method other than
                # spawn set in dask's configuration is kept
                dask.config.set({"distributed.worker.multiprocessing-method": "forkserver"})
            with _children_ignore_terminal_signals():
                # the scheduler's HTTP server always starts (None means its default port 8787, with a
                # warning on stderr when that is taken): a free port on this machine only
                self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                            dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR,
                                            host="127.0.0.1", memory_limit=0)
            self.client = Client(self.cluster, timeout=_connect_timeout())
        else:
            self.client = Client(self.scheduler, timeout=_connect_timeout())
            if self.n_workers:
                self.client.wait_for_workers(self.n_workers, timeout=_connect_timeout())
        self.client.run(_warm_up)  # every worker imports the numerics now, not inside its first chunk
        # and sends a table back once: the first result's transfer set-up is not a chunk's (measured: ~2 s)
        workers = list(self.client.scheduler_info(n_workers=-1).get("workers", {}))
        self.client.gather([self.client.submit(_small_table, w, workers=[w], pure=False) for w in workers])
        return self

    def __exit__(self, *exc) -> None:
        for thing in (self.client, self.cluster):
            if thing is not None:
                try:
                    thing.close()
                except Exception:  # pragma: no cover - a cluster already gone
                    pass

    @property
    def description(self) -> str:
        return f"dask.distributed {'LocalCluster' if self.scheduler is None else self.scheduler}"

    def workers(self) -> int:
        return len(self.client.scheduler_info(n_workers=-1).get("workers", {}))

    def run(self, spec: SweepSpec, store: PartStore, todo: list[int], bundle, stop, on_chunk=None) -> SweepProgress:
        """Run the chunks ``todo``; each finished one goes to ``store`` and to ``on_chunk(rows,
        failed)``. Returns when all are on disk or ``stop.requested``."""
        from distributed import wait
        from distributed.client import FutureCancelledError

        try:
            from distributed.scheduler import KilledWorker
        except ImportError:  # pragma: no cover
            from distributed import KilledWorker

        progress = SweepProgress(runs=spec.runs)
        wall = time.perf_counter()
        client = self.client
        if self.workers() == 0:
            client.wait_for_workers(1, timeout=_connect_timeout())
        progress.workers = self.workers()
        from .plugin import SweepInputs, plugin_name, run_chunk_on_worker, run_chunk_to_part_on_worker

        inputs = plugin_name(spec, bundle)
        client.register_plugin(SweepInputs(spec, bundle), name=inputs)  # every worker, also later ones
        queue = list(reversed(todo))
        running: dict = {}
        retried: set[int] = set()
        resubmitted: dict[int, int] = {}  # chunk -> times its result was lost and it was run again
        tag = spec.digest[:12]
        local = self.cluster is not None

        def submit(cid: int, isolated=None) -> None:
            start, end = store.chunk_range(cid)
            key = f"acrobat-sweep-{tag}-{cid}" + ("-isolated" if isolated else "")
            if resubmitted.get(cid):
                key += f"-again-{resubmitted[cid]}"
            if local:  # the worker writes the part itself: on this machine, the rows need not travel
                future = client.submit(run_chunk_to_part_on_worker, inputs, start, end, isolated,
                                       str(store.part_path(cid)), key=key, pure=False, retries=0)
            else:
                future = client.submit(run_chunk_on_worker, inputs, start, end, isolated, key=key, pure=False, retries=0)
            running[future] = cid

        def fill() -> None:
            limit = max(2, IN_FLIGHT_PER_WORKER * max(progress.workers, 1))
            while queue and len(running) < limit and not stop.requested:
                submit(queue.pop())

        fill()
        while running and not stop.requested:
            if client.status not in ("running", "connecting"):  # it gave up reconnecting: nothing will come
                raise SchedulerLost(f"the connection to the scheduler {self.scheduler or 'of the local cluster'} was "
                                    f"lost and not regained within {_connect_timeout():g} s ({CONNECT_TIMEOUT_KEY})")
            try:
                done, _ = wait(list(running), timeout=0.25, return_when="FIRST_COMPLETED")
            except TimeoutError:
                continue
            except Exception:  # futures cancelled under us (a stop, a scheduler that forgot them): redo those
                if stop.requested:
                    break
                if client.status != "running":  # reconnecting: wait for it, without spinning meanwhile
                    time.sleep(0.25)
                    continue
                for future, cid in list(running.items()):
                    if future.status == "cancelled":
                        del running[future]
                        submit(cid)
                continue
            for future in done:
                cid = running.pop(future)
                table = None
                try:
                    try:
                        result = future.result(timeout=GATHER_TIMEOUT_S)
                    except TimeoutError:  # its result was lost with its worker: the chunk again, new key
                        future.cancel()
                        resubmitted[cid] = resubmitted.get(cid, 0) + 1
                        submit(cid, isolated=cid in retried or None)
                        continue
                    if local:
                        rows, failed = result
                    else:
                        table = result
                except (KilledWorker, FutureCancelledError) as err:
                    if stop.requested:
                        break
                    if cid not in retried and spec.kind == "cosim":
                        retried.add(cid)  # every run of the chunk alone in a child process: the crash is a row
                        submit(cid, isolated=True)
                        continue
                    table = to_table(spec, _failed_chunk(spec, store, cid, "crash",
                                                         f"the worker running this chunk died ({err})"))
                except Exception as err:  # a bug in the task: the chunk's rows say so, the sweep goes on
                    table = to_table(spec, _failed_chunk(spec, store, cid, "exception", f"{type(err).__name__}: {err}"))
                if table is not None:
                    store.write(cid, table)
                    rows, failed = table.num_rows, failed_rows(table)
                progress.done += rows
                progress.failed += failed
                if on_chunk is not None:
                    on_chunk(rows, failed)
                future.release()
            fill()
        if stop.requested:
            progress.interrupted = stop.reason
            for future in running:
                future.cancel()
        try:  # the scheduler and the workers let go of the FMUs' bytes (a resume registers them again)
            client.unregister_worker_plugin(inputs)
        except Exception:  # pragma: no cover - a cluster going away as it stops
            pass
        progress.wall_time_s = time.perf_counter() - wall
        return progress


@contextlib.contextmanager
def _children_ignore_terminal_signals():
    """SIGINT and SIGHUP ignored while the local workers start, so that they inherit "ignore":
    Ctrl-C (or a closed terminal) reaches the whole process group, but only this command acts on
    it; it then stops the sweep and closes the workers itself (otherwise each worker dies with a
    traceback and its chunk in flight is reported as lost)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.signal(sig, signal.SIG_IGN) for sig in (signal.SIGINT, signal.SIGHUP)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _warm_up() -> None:
    import pyarrow  # noqa: F401
    import scipy.special  # noqa: F401

    import controller  # noqa: F401

    from . import work  # noqa: F401


def _small_table(_worker: str):
    import pyarrow as pa

    return pa.table({"run": pa.array([0], pa.int64())})


def _failed_chunk(spec: SweepSpec, store: PartStore, cid: int, status: str, message: str) -> dict:
    """The rows of a chunk that could not run: its varied values, the status and one line each."""
    from .runs import varied_columns

    import numpy as np

    start, end = store.chunk_range(cid)
    n = end - start
    rows = {c: [None] * n for c in RESULT_COLUMNS}
    rows["status"], rows["message"] = [status] * n, [" ".join(message.split())] * n
    return {"run": np.arange(start, end, dtype=np.int64), **varied_columns(spec, start, end), **rows}
