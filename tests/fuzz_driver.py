"""Child-process driver of tests/test_fmi_fuzz.py: runs FMI call sequences on one FMU through fmpy.

    python tests/fuzz_driver.py FMU_PATH [SPEC_JSON]      (the spec on stdin when not given)
    python tests/fuzz_driver.py FMU_PATH --serve          (one sequence per stdin line, one result line each)

The spec is ``{"sequences": [[op, ...], ...]}``; each op is plain data, a list whose first entry
names the FMI call (see :data:`OPS`). Every sequence gets a fresh instance (``FMU2Slave``,
``loggingOn=True``, a logger callback that records each message) and ends with freeing its FMU
states and the instance. The results go to stdout, one JSON line per sequence as soon as it is
done (so a crash in sequence k still leaves the lines of 0..k-1 for the parent):

    {"index": k, "calls": [{"op": [...], "statuses": [[fmi function, status], ...],
                            "logs": [[status, category, message], ...], "logging": bool,
                            "skipped": bool, "error": str | null}, ...], "aborted": str | null}

``statuses`` are what each fmi2* function returned in that op (fmpy raises ``FMICallException``
above fmi2Warning; a subclass of ``FMU2Slave`` records every status before that). ``logs`` are the
logger callback's messages during that op. ``logging`` says whether debug logging was on for all
categories during the op (an importer can switch it off with ``fmi2SetDebugLogging``). After an
fmi2Fatal the sequence is abandoned without freeing anything (the FMI standard allows no further
call, and pythonfmu may crash on one, docs/fmi-findings.md): ``aborted`` says so.

The process's own stdout is redirected to stderr first: the C layer or fmpy printing something
cannot corrupt the result lines. A crash (signal) is seen by the parent as a negative return code.
"""
from __future__ import annotations

import ctypes
import json
import os
import shutil
import sys
import tempfile

from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                       fmi2CallbackLoggerTYPE, fmi2Warning)
from fmpy.logging import addLoggerProxy

FATAL = 4

_LOG: list[list] = []  # (status, category, message) of every logger call, in order


def _text(raw) -> str:
    if raw is None:
        return ""
    return raw.decode("utf-8", errors="replace") if isinstance(raw, bytes) else str(raw)


def _logger(env, instance_name, status, category, message):
    try:
        _LOG.append([int(status), _text(category), _text(message)])
    except Exception:  # noqa: BLE001  (an exception must not unwind into C)
        pass


# fmpy's own set-up (fmpy.fmi2.defaultCallbacks) with our logger: libc's calloc/free, and fmpy's native
# proxy that formats the FMU's printf-style message before it reaches Python
CALLBACKS = fmi2CallbackFunctions()
CALLBACKS.logger = fmi2CallbackLoggerTYPE(_logger)
CALLBACKS.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
CALLBACKS.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
addLoggerProxy(ctypes.byref(CALLBACKS))


class FMU2RecordingSlave(FMU2Slave):  # fmpy picks the fmi2 prefix from a class name starting with FMU2
    """``FMU2Slave`` that records the status of every fmi2* call (fmpy only raises above Warning)."""

    def __init__(self, **kwargs):
        self.statuses: list[list] = []
        super().__init__(**kwargs)

    def _call(self, fname, *args):
        f = self._functions[fname]
        res = f(*args)
        if f.restype == ctypes.c_int:
            self.statuses.append([fname, int(res)])
            if res > fmi2Warning:
                raise FMICallException(function=fname, status=res)
        return res


class Run:
    """One sequence on one instance: the op implementations and the bookkeeping they need."""

    def __init__(self, unzipdir: str, description, index: int):
        self.unzipdir, self.md, self.index = unzipdir, description, index
        self.fmu: FMU2RecordingSlave | None = None
        self.states: list = []  # live fmi2FMUstate handles of this instance
        self.blobs: list[bytes] = []  # serialized states
        self.now = 0.0  # the communication point a doStep with t = None uses
        self.logging = True
        self.generation = 0

    def instantiate(self) -> None:
        self.generation += 1
        self.fmu = FMU2RecordingSlave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                                  modelIdentifier=self.md.coSimulation.modelIdentifier,
                                  instanceName=f"fuzz{self.index}_{self.generation}")
        self.fmu.instantiate(loggingOn=True, callbacks=CALLBACKS)
        self.logging = True
        self.now = 0.0

    def free_all(self) -> None:
        for state in self.states:
            self.fmu.freeFMUstate(state)
        self.states.clear()
        self.fmu.freeInstance()
        self.fmu = None

    # ---- ops (each returns False if it had nothing to act on: recorded as skipped) ----------
    def op_setupExperiment(self, tolerance=None, start=0.0, stop=None):
        self.fmu.setupExperiment(tolerance=tolerance, startTime=start, stopTime=stop)
        self.now = start

    def op_enterInit(self):
        self.fmu.enterInitializationMode()

    def op_exitInit(self):
        self.fmu.exitInitializationMode()

    def op_doStep(self, t, h, no_set_prior=True):
        t = self.now if t is None else t
        self.fmu.doStep(t, h, 1 if no_set_prior else 0)
        self.now = t + h

    def op_terminate(self):
        self.fmu.terminate()

    def op_reset(self):
        self.fmu.reset()
        self.now = 0.0

    def op_setReal(self, vrs, values):
        self.fmu.setReal(vrs, values)

    def op_setInteger(self, vrs, values):
        self.fmu.setInteger(vrs, values)

    def op_setBoolean(self, vrs, values):
        self.fmu.setBoolean(vrs, values)

    def op_setString(self, vrs, values):
        self.fmu.setString(vrs, values)

    def op_getReal(self, vrs):
        return self.fmu.getReal(vrs)

    def op_getInteger(self, vrs):
        return self.fmu.getInteger(vrs)

    def op_getBoolean(self, vrs):
        return self.fmu.getBoolean(vrs)

    def op_getString(self, vrs):
        return [_text(s) for s in self.fmu.getString(vrs)]

    def op_getFMUstate(self):
        self.states.append(self.fmu.getFMUstate())

    def op_setFMUstate(self, idx):
        if not self.states:
            return False
        self.fmu.setFMUstate(self.states[idx % len(self.states)])

    def op_freeFMUstate(self, idx):
        if not self.states:
            return False
        self.fmu.freeFMUstate(self.states.pop(idx % len(self.states)))

    def op_serialize(self, idx):
        if not self.states:
            return False
        self.blobs.append(self.fmu.serializeFMUstate(self.states[idx % len(self.states)]))
        return len(self.blobs[-1])

    def op_deserialize(self, idx, mangle=None):
        """De-serialize blob ``idx`` as is, or mangled: ``truncate``, ``flip`` (one byte), ``empty``, ``junk``."""
        if mangle in ("empty", "junk"):
            blob = b"" if mangle == "empty" else bytes(range(256)) * 3
        elif not self.blobs:
            return False
        else:
            blob = self.blobs[idx % len(self.blobs)]
            if mangle == "truncate":
                blob = blob[: len(blob) // 2]
            elif mangle == "flip" and blob:
                k = (idx * 7919) % len(blob)
                blob = blob[:k] + bytes([blob[k] ^ 0x5A]) + blob[k + 1:]
        self.states.append(self.fmu.deSerializeFMUstate(blob))

    def op_getStatus(self, which, kind):
        return getattr(self.fmu, f"get{which}Status")(kind)

    def op_setDebugLogging(self, on, categories):
        self.fmu.setDebugLogging(bool(on), list(categories))
        self.logging = bool(on) and not categories

    def op_cancelStep(self):
        self.fmu.cancelStep()

    def op_setRealInputDerivatives(self, vrs, orders, values):
        self.fmu.setRealInputDerivatives(vrs, orders, values)

    def op_getRealOutputDerivatives(self, vrs, orders):
        return self.fmu.getRealOutputDerivatives(vrs, orders)

    def op_getDirectionalDerivative(self, unknowns, knowns, seed):
        return self.fmu.getDirectionalDerivative(unknowns, knowns, seed)

    def op_note(self, *text):
        """No FMI call: a marker the parent uses to find a block of calls (a state round trip)."""

    def op_selfTestCrash(self):
        """Not FMI: dereference NULL (SIGSEGV), so the parent's test can check that it sees a crash."""
        ctypes.string_at(0)

    def op_selfTestHang(self, seconds):
        """Not FMI: sleep, so the parent's test can check its timeout."""
        import time

        time.sleep(seconds)

    def op_reinstantiate(self):
        """Free this instance (and its states) and instantiate again, as a host that runs twice."""
        self.free_all()
        self.blobs.clear()
        self.instantiate()


OPS = sorted(name[3:] for name in vars(Run) if name.startswith("op_"))


def _plain(value):
    """Return values as JSON-able data (NaN/inf kept: both ends are Python's json)."""
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    return repr(value)


def run_sequence(unzipdir: str, description, index: int, ops: list) -> dict:
    run = Run(unzipdir, description, index)
    calls: list[dict] = []

    def record(op, fn):
        run_fmu = run.fmu
        if run_fmu is not None:
            run_fmu.statuses = []
        log_start = len(_LOG)
        logging = run.logging
        entry = {"op": op, "statuses": [], "logs": [], "logging": logging, "skipped": False, "error": None,
                 "returned": None}
        try:
            out = fn()
            entry["skipped"] = out is False
            entry["returned"] = None if out is False else _plain(out)
        except FMICallException:
            pass  # the status is in statuses
        except Exception as exc:  # noqa: BLE001  (e.g. fmpy's "Failed to instantiate model")
            entry["error"] = f"{type(exc).__name__}: {exc}"
        if run_fmu is not None:
            entry["statuses"] = list(run_fmu.statuses)
        if run.fmu is not None and run.fmu is not run_fmu:
            entry["statuses"] += list(run.fmu.statuses)
        entry["logs"] = _LOG[log_start:]
        entry["logging"] = logging and run.logging
        calls.append(entry)
        return entry

    first = record(["instantiate"], run.instantiate)
    if first["error"] is not None:
        return {"index": index, "calls": calls, "aborted": "instantiate failed"}
    for op in ops:
        name, args = op[0], op[1:]
        entry = record(op, lambda: getattr(run, f"op_{name}")(*args))
        if any(status >= FATAL for _, status in entry["statuses"]):
            return {"index": index, "calls": calls, "aborted": f"fmi2Fatal in {op!r}: nothing freed"}
    record(["freeInstance"], run.free_all)
    return {"index": index, "calls": calls, "aborted": None}


def main(argv: list[str]) -> int:
    fmu_path = argv[1]
    serve = argv[2:] == ["--serve"]
    spec = None if serve else json.loads(argv[2] if len(argv) > 2 else sys.stdin.read())
    results = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)  # stray prints (C layer, fmpy) go to stderr, never into the result lines
    sys.stdout = sys.stderr
    description = read_model_description(fmu_path)
    tmp = tempfile.mkdtemp(prefix="fmi_fuzz_")
    try:
        unzipdir = extract(fmu_path, unzipdir=os.path.join(tmp, "fmu"))
        lines = (json.loads(line) for line in iter(sys.stdin.readline, "") if line.strip()) if serve else spec["sequences"]
        for index, ops in enumerate(lines):
            result = run_sequence(unzipdir, description, index, ops)
            results.write(json.dumps(result) + "\n")
            results.flush()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
