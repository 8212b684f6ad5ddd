"""The sweep's inputs on every worker: a Dask worker plugin that the scheduler keeps.

The checked sweep and the FMU files' bytes travel once per worker as :class:`SweepInputs`,
registered with the scheduler (``Client.register_plugin``): the scheduler gives it to every worker
of the cluster and to every worker that joins later, and it keeps its own copy. Data scattered to
the workers instead (``Client.scatter(broadcast=True)``) lives on the workers alone: a remote
sweep whose worker was SIGKILLed hung when that worker had held the only copy ("Removing worker
... caused the cluster to lose scattered data, which can't be recovered"; the broadcast had not
reached the other worker yet), and the tasks that needed it waited for ever.

The tasks (:func:`run_chunk_on_worker`, :func:`run_chunk_to_part_on_worker`) carry the plugin's
name and a run range only. The name is derived from the sweep's digest and the FMUs' hashes, so a
``--resume`` of the same sweep finds the plugin already there (idempotent), and two different
sweeps on one cluster never share one.
"""
from __future__ import annotations

import hashlib

from distributed import WorkerPlugin, get_worker

from .spec import SweepSpec
from .work import FmuBundle, run_chunk, run_chunk_to_part

__all__ = ["SweepInputs", "plugin_name", "run_chunk_on_worker", "run_chunk_to_part_on_worker"]


def plugin_name(spec: SweepSpec, bundle: FmuBundle | None) -> str:
    """``acrobat-sweep-<sweep digest>-<FMUs' digest>``: the same for the same sweep and FMUs."""
    fmus = hashlib.sha256("".join(f"{n}={sha};" for n, (sha, _) in sorted((bundle or {}).items())).encode())
    return f"acrobat-sweep-{spec.digest[:16]}-{fmus.hexdigest()[:16]}"


class SweepInputs(WorkerPlugin):
    """The sweep and its FMU files, held by each worker for the tasks of that sweep."""

    idempotent = True  # registered again (a resume): the workers keep the one they have

    def __init__(self, spec: SweepSpec, bundle: FmuBundle | None):
        self.spec, self.bundle = spec, bundle


def _inputs(name: str) -> SweepInputs:
    return get_worker().plugins[name]


def run_chunk_on_worker(name: str, start: int, stop: int, isolated: bool | None):
    """:func:`acrobat.sweep.work.run_chunk` with the inputs of the plugin ``name``."""
    inputs = _inputs(name)
    return run_chunk(inputs.spec, inputs.bundle, start, stop, isolated)


def run_chunk_to_part_on_worker(name: str, start: int, stop: int, isolated: bool | None, part: str):
    """:func:`acrobat.sweep.work.run_chunk_to_part` with the inputs of the plugin ``name``."""
    inputs = _inputs(name)
    return run_chunk_to_part(inputs.spec, inputs.bundle, start, stop, isolated, part)
