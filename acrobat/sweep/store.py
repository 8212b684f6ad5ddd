"""Where a sweep's rows go: one Parquet part per finished chunk, merged into ``runs.parquet`` at the end.

    DIR/parts/manifest.json         what the parts belong to: the sweep's digest, runs, chunk size
    DIR/parts/chunk-000017.parquet  the rows of chunk 17 (runs 17 * chunk .. 18 * chunk - 1)
    DIR/runs.parquet                every row, ordered by run (published with summary.json at the end)

A part is written to ``chunk-*.parquet.tmp``, synced and renamed (atomic on one file system), so a
part on disk is complete; a ``.tmp`` left by a killed command is removed by the next one. The
merge appends the parts in chunk order (their runs are disjoint, consecutive ranges: no sort, one
part in memory at a time), checks that every run is there once, and removes the parts; the
manifest stays and says the sweep is complete, so ``--resume`` on a finished folder has nothing to do.
"""
from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np

from ..problem import ProblemError
from .spec import SCENARIO, SweepSpec, column_kind
from .work import RESULT_COLUMNS

__all__ = ["PartStore", "arrow_schema", "to_table", "write_part", "failed_rows"]

_PART = re.compile(r"^chunk-(\d{6,})\.parquet$")
MANIFEST_VERSION = 1


def arrow_schema(spec: SweepSpec):
    import pyarrow as pa

    kinds = {"float": pa.float64(), "int": pa.int64(), "bool": pa.bool_(), "str": pa.string(),
             "pair": pa.list_(pa.float64(), 2)}
    fields = [pa.field("run", pa.int64(), nullable=False)]
    if spec.cases:
        fields.append(pa.field(SCENARIO, pa.string()))
    fields += [pa.field(name, kinds[column_kind(name)]) for name in spec.names]
    fields += [pa.field(name, getattr(pa, kind)()) for name, kind in RESULT_COLUMNS.items()]
    return pa.schema(fields, metadata={"acrobat.sweep": spec.digest})


def to_table(spec: SweepSpec, columns: dict):
    """A chunk's columns (lists and numpy arrays) as an Arrow table of :func:`arrow_schema`; NaN
    in a float column is a missing value (a run that has none)."""
    import pyarrow as pa

    schema = arrow_schema(spec)
    arrays = []
    for f in schema:
        values = columns[f.name]
        if isinstance(values, pa.Array):
            arrays.append(values if values.type == f.type else values.cast(f.type))
            continue
        if isinstance(values, np.ndarray) and values.ndim == 2:
            values = values.tolist()
        arrays.append(pa.array(values, type=f.type, from_pandas=True))
    return pa.Table.from_arrays(arrays, schema=schema)


def dictionary_columns(schema) -> list[str]:
    """The columns Parquet dictionary-encodes: the string ones (a status, a message, a case: a few
    distinct values). The numbers are left plain: Parquet's default tries a dictionary on every
    column and falls back for distinct floats, which took half the time of writing runs.parquet
    (10^6 closed-form rows: 0.34 -> 0.17 s, and 12 % smaller)."""
    import pyarrow as pa

    return [f.name for f in schema if pa.types.is_string(f.type) or pa.types.is_large_string(f.type)]


def write_part(table, target: Path) -> Path:
    """``table`` to ``target`` as a part is written: to ``.tmp``, synced, renamed (atomic)."""
    import pyarrow.parquet as pq

    target = Path(target)
    scratch = target.with_name(target.name + ".tmp")
    pq.write_table(table, scratch, use_dictionary=dictionary_columns(table.schema))
    with open(scratch, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(scratch, target)
    return target


def failed_rows(table) -> int:
    import pyarrow.compute as pc

    return int(pc.sum(pc.not_equal(table.column("status"), "ok")).as_py() or 0)


class PartStore:
    """The parts of one sweep in ``folder/parts`` (the caller holds the folder's lock)."""

    def __init__(self, folder: Path, spec: SweepSpec):
        self.folder, self.spec = Path(folder), spec
        self.parts = self.folder / "parts"
        self.chunk = spec.chunk_size
        self.n_chunks = -(-spec.runs // self.chunk)

    def chunk_range(self, cid: int) -> tuple[int, int]:
        return cid * self.chunk, min((cid + 1) * self.chunk, self.spec.runs)

    def _manifest(self) -> dict:
        return {"version": MANIFEST_VERSION, "sweep": self.spec.source, "digest": self.spec.digest,
                "runs": self.spec.runs, "chunk": self.chunk, "chunks": self.n_chunks, "complete": False}

    def open(self, resume: bool) -> set[int]:
        """Prepare the folder; the chunks already done (``resume``) or an empty set. Refuses
        (ProblemError on ``--out`` / ``--resume``) parts of another sweep, and unfinished parts
        without ``--resume`` (they are not thrown away unasked)."""
        path = self.parts / "manifest.json"
        old = None
        if path.is_file():
            try:
                old = json.loads(path.read_text())
            except (OSError, ValueError):
                old = None
        if old is not None and not resume and not old.get("complete"):
            done = len(self._part_files())
            raise ProblemError("--out", str(self.folder), f"holds an unfinished sweep ({done} of {old.get('chunks')} "
                               f"chunks done, from {old.get('sweep')}); add --resume to finish it, or give another folder")
        if resume and old is not None and (old.get("digest") != self.spec.digest or old.get("chunk") != self.chunk):
            raise ProblemError("--resume", str(self.folder), f"the sweep there was started from {old.get('sweep')} with "
                               "other runs (the sweep file or its problem changed); give another folder, or run "
                               "without --resume into an empty one")
        self.parts.mkdir(parents=True, exist_ok=True)
        for stale in self.parts.glob("*.tmp"):  # a part being written when the command was killed
            stale.unlink(missing_ok=True)
        if resume and old is not None and old.get("complete"):
            return set(range(self.n_chunks))  # nothing to run: runs.parquet has every row
        if not resume:
            for part in self._part_files().values():
                part.unlink()
        self._write_manifest(self._manifest())
        return set(self._part_files()) if resume else set()

    def complete_before(self) -> bool:
        path = self.parts / "manifest.json"
        try:
            return bool(json.loads(path.read_text()).get("complete")) and not self._part_files()
        except (OSError, ValueError):
            return False

    def runs_on_disk(self) -> int:
        """Runs whose chunk has a part on disk now."""
        return sum(b - a for a, b in map(self.chunk_range, self._part_files()))

    def _write_manifest(self, manifest: dict) -> None:
        path = self.parts / "manifest.json"
        scratch = path.with_suffix(".json.tmp")
        scratch.write_text(json.dumps(manifest, indent=2) + "\n")
        os.replace(scratch, path)

    def _part_files(self) -> dict[int, Path]:
        out = {}
        if self.parts.is_dir():
            for p in self.parts.iterdir():
                m = _PART.match(p.name)
                if m and int(m.group(1)) < self.n_chunks:
                    out[int(m.group(1))] = p
        return out

    def part_path(self, cid: int) -> Path:
        return self.parts / f"chunk-{cid:06d}.parquet"

    def write(self, cid: int, table) -> Path:
        """One finished chunk to disk: written, synced, renamed."""
        return write_part(table, self.part_path(cid))

    def merge(self, target: Path) -> int:
        """Every part in chunk order into ``target`` (runs.parquet); returns the row count. Raises
        RuntimeError naming the first missing or doubled run."""
        import pyarrow.parquet as pq

        parts = self._part_files()
        missing = [c for c in range(self.n_chunks) if c not in parts]
        if missing:
            raise RuntimeError(f"chunk {missing[0]} (runs {self.chunk_range(missing[0])[0]}..) has no part in {self.parts}")
        schema = arrow_schema(self.spec)
        rows = 0
        with pq.ParquetWriter(target, schema, use_dictionary=dictionary_columns(schema)) as writer:
            for cid in range(self.n_chunks):
                table = pq.read_table(parts[cid], schema=schema)
                start, stop = self.chunk_range(cid)
                runs = table.column("run").to_numpy()
                if len(runs) != stop - start or not np.array_equal(runs, np.arange(start, stop)):
                    raise RuntimeError(f"{parts[cid]} holds other runs than {start}..{stop - 1}")
                writer.write_table(table)
                rows += len(runs)
        with open(target, "rb") as fh:
            os.fsync(fh.fileno())
        return rows

    def finish(self) -> None:
        """After runs.parquet is published: the parts go, the manifest says complete."""
        for part in self._part_files().values():
            part.unlink(missing_ok=True)
        manifest = self._manifest()
        manifest["complete"] = True
        self._write_manifest(manifest)
