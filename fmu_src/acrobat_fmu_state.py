"""The controller FMU's whole state, saved, restored and serialized exactly.

pythonfmu's own state save/restore keeps only registered variables, as lossy JSON; the slave
(:class:`acrobat_fmu_support.AcrobatSlave`) keeps the whole state (parameters, inputs, internal
memory) as Python objects in memory, and serializes it with pickle restricted to plain data
(floats round-trip bit-exactly; unpickling creates no object of any class). Standard library only.
"""
from __future__ import annotations

import io
import pickle
from typing import Any

__all__ = ["STATE_FORMAT", "plain", "check_plain", "to_bytes", "from_bytes"]

#: the ``format`` entry of every state of this FMU
STATE_FORMAT = "acrobat-fmu-state-1"


class _PlainUnpickler(pickle.Unpickler):
    """Unpickles plain data only (dict, list, tuple, str, bytes, int, float, bool, None)."""

    def find_class(self, module, name):  # noqa: D401  (pickle's API)
        raise pickle.UnpicklingError(f"FMU state holds a `{module}.{name}` object: only plain data is allowed")


def plain(value: Any, where: str) -> Any:
    """Check that ``value`` is plain data (so the state pickles without any class); returns it."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, tuple):
        return tuple(plain(v, where) for v in value)
    if isinstance(value, dict):
        return {str(k): plain(v, where) for k, v in value.items()}
    raise TypeError(f"state entry {where!r} holds a {type(value).__name__}: only plain data is allowed")


_FLAT_TYPES = frozenset({float, int, bool, str, type(None)})


def check_plain(internal: dict) -> None:
    """:func:`plain` for an internal state dict, cheap when every entry is a float, int, bool, str,
    None or a tuple of those (the per-step case); anything else takes the full check (same error)."""
    flat = _FLAT_TYPES
    if flat.issuperset(map(type, internal.values())):
        return
    for value in internal.values():
        if type(value) not in flat and (type(value) is not tuple or not flat.issuperset(map(type, value))):
            plain(internal, "internal")
            return


def to_bytes(state: dict) -> bytes:
    """The serialized ``state`` (without the in-memory derived cache); never raises: a state that
    cannot be serialized becomes a "broken" one that a restore refuses with the reason."""
    try:
        data = {k: plain(state[k], k) for k in ("format", "model", "values", "internal", "error") if k in state}
        if "broken" in state:
            data["broken"] = str(state["broken"])
        return pickle.dumps(data, protocol=4)
    except Exception as exc:
        return pickle.dumps({"format": STATE_FORMAT, "model": None, "broken": f"serialization failed: {exc}"}, protocol=4)


def from_bytes(data: bytes) -> dict:
    """The state :func:`to_bytes` wrote; never raises (a "broken" state with the reason instead)."""
    try:
        state = _PlainUnpickler(io.BytesIO(bytes(data))).load()
        if not isinstance(state, dict):
            raise ValueError("not a dict")
        state.setdefault("derived", None)
        return state
    except Exception as exc:
        return {"format": STATE_FORMAT, "model": None, "broken": f"deserialization failed: {exc}"}
