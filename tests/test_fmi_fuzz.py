"""Fuzzing the FMI surface of both FMUs through fmpy, each call sequence in a child process.

Hypothesis generates FMI 2.0 call sequences as plain data (``tests/fuzz_driver.py`` lists the
ops): set/get of every variable (and of value references that do not exist) with random and
extreme values, doStep with odd communication points and step sizes (zero, negative, tiny, huge,
non-finite), get/set/free/serialize/deserialize of FMU states (also truncated or corrupted bytes),
reset, terminate, re-instantiation, debug logging switched off, the functions pythonfmu does not
implement, and all of it in any order (calls that FMI forbids in the current state included).

The sequences run in a child process (``fuzz_driver.py --serve``, at most ``RECYCLE`` sequences
per child, a fresh child after any sequence that ended in fmi2Fatal), so a segfault is a failed
example and not a dead test session. A child that dies is replaced and the sequence is rerun
alone in a fresh child, to tell "crashes on its own" from "crashes after what ran before".

What each sequence must show (:func:`problems`):

* the child survives (no signal, return code 0) within ``TIMEOUT`` s;
* no fmi2Fatal: in pythonfmu a Fatal means a Python exception escaped into the C++ layer, which
  can leave dangling references (docs/fmi-findings.md); the FMUs catch everything instead;
* every non-OK status of a call is explained by at least one non-OK log message during that call
  (checked while debug logging is on for all categories: with ``fmi2SetDebugLogging(false)``
  pythonfmu's C++ layer drops every message, and the FMUs can only print to stderr);
* no call makes fmpy itself fail (a Python exception in the driver other than FMICallException:
  e.g. the host's own interpreter left with a pending exception by the FMU);
* state round trips (:func:`roundtrip_problems`): everything read after fmi2SetFMUstate equals,
  bit for bit, what was read when the state was saved (in memory or serialized and back),
  whatever ran in between (steps, odd steps, sets, reset, terminate...).

The second half checks parameters and inputs set by another tool (non-finite, masses/lengths/
inertias <= 0, P0 = 0, u_max <= 0, psi outside [-pi, pi]; NaN/inf arriving on an input during
the run): a non-OK status and a log line naming the variable and its value. The pythonfmu
controller can only refuse at doStep (fmi2Discard); the compiled plant returns fmi2Error where it
learns the problem (fmi2ExitInitializationMode, fmi2DoStep, fmi2SetReal) and then stays in the
FMI error state, each refused call repeating the reason.
"""
from __future__ import annotations

import json
import math
import os
import re
import selectors
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from fmpy import read_model_description
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from fmu_fixtures import built_fmus  # noqa: F401  (fixture)

DRIVER = Path(__file__).resolve().parent / "fuzz_driver.py"
ROOT = DRIVER.parents[1]
# sequences per child process: a fresh interpreter every 50 (and after any Fatal), each sequence with
# instances of its own; a child's start-up (~0.3 s of CPU) is most of a sequence's cost, so fewer
# starts halve the fuzz's CPU, and more sequences after one another in a process is a harder test
RECYCLE = 50
TIMEOUT = 60.0  # s for one sequence (they take milliseconds; a hang is a failure)
# sequences per FMU (20-45 ms each on the 2 shared cores: 12-25 s per FMU); more when hunting bugs:
# ACROBAT_FUZZ_EXAMPLES=5000 HYPOTHESIS_PROFILE=explore python -m pytest tests/test_fmi_fuzz.py
MAX_EXAMPLES = int(os.environ.get("ACROBAT_FUZZ_EXAMPLES", "600"))
#: the sequences of one FMU in this many independent parts (each its own random stream and children),
#: so that pytest-xdist spreads them over the cores instead of one long test ending the run
SHARDS = 4
FMUS = ("AcrobatController", "AcrobatPlant")
#: pythonfmu's semantics (Discard at doStep, messages prefixed with the instance) vs compiled C (fmi2Error
#: where the FMU learns the problem, then the error state): the regression tests below take each in turn
PYTHON_FMUS = ("AcrobatController",)
OK, WARNING, DISCARD, ERROR, FATAL = range(5)
STATUS_NAMES = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
PI = math.pi


# ------------------------------------------------------------------------------ child processes
class ChildDied(RuntimeError):
    pass


def _how(returncode: int | None) -> str:
    if returncode is None:
        return "hung (killed after the timeout)"
    if returncode < 0:
        return f"was killed by {signal.Signals(-returncode).name}"
    return f"exited with {returncode}"


class Worker:
    """``fuzz_driver.py FMU --serve`` as a child: one sequence per line in, one result line out."""

    def __init__(self, fmu: Path, timeout: float = TIMEOUT):
        self.fmu, self.timeout = fmu, timeout
        self.proc: subprocess.Popen | None = None
        self.served = 0
        self.history: list[list] = []  # sequences this child ran, for a crash that needs them

    def _start(self) -> None:
        self.stderr = tempfile.TemporaryFile(mode="w+")  # a file, so a chatty child never blocks on a pipe
        self.proc = subprocess.Popen([sys.executable, str(DRIVER), str(self.fmu), "--serve"], cwd=str(ROOT),
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self.stderr, text=True)
        self.served, self.history = 0, []

    def stderr_tail(self, lines: int = 15) -> str:
        self.stderr.seek(0)
        return "\n".join(self.stderr.read().strip().splitlines()[-lines:])

    def run(self, ops: list) -> dict:
        if self.proc is None or self.served >= RECYCLE:
            self.close()
            self._start()
        self.history.append(ops)
        self.served += 1
        try:
            self.proc.stdin.write(json.dumps(ops) + "\n")
            self.proc.stdin.flush()
        except BrokenPipeError:
            pass
        with selectors.DefaultSelector() as sel:
            sel.register(self.proc.stdout, selectors.EVENT_READ)
            ready = sel.select(self.timeout)
        line = self.proc.stdout.readline() if ready else ""
        if not line:
            returncode = self.proc.poll() if ready else None
            if returncode is None and ready:
                returncode = self.proc.wait(timeout=self.timeout)
            if returncode is None:
                self.proc.kill()
                self.proc.wait()
            message = f"the driver {_how(returncode)}; its stderr ends with:\n{self.stderr_tail()}"
            history = self.history[:-1]
            self.proc = None
            raise ChildDied(message, history)
        result = json.loads(line)
        if result["aborted"]:
            self.close()  # after a Fatal nothing in that interpreter is to be trusted
        return result

    def close(self) -> None:
        if self.proc is not None:
            self.proc.stdin.close()
            try:
                self.proc.wait(timeout=self.timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
            returncode = self.proc.returncode
            self.proc = None
            if returncode != 0:  # dying at exit (freeing the library, finalizing) is a crash too
                raise ChildDied(f"the driver {_how(returncode)} at exit; stderr:\n{self.stderr_tail()}", self.history)


def run_alone(fmu: Path, sequences: list[list]) -> tuple[list[dict], subprocess.CompletedProcess]:
    """Run ``sequences`` in one fresh child (``fuzz_driver.py FMU`` with the spec on stdin)."""
    done = subprocess.run([sys.executable, str(DRIVER), str(fmu)], cwd=str(ROOT), capture_output=True, text=True,
                          input=json.dumps({"sequences": sequences}), timeout=TIMEOUT * max(1, len(sequences)))
    return [json.loads(line) for line in done.stdout.splitlines() if line.strip()], done


# --------------------------------------------------------------------------------- the checks
def problems(result: dict) -> list[str]:
    """What is wrong with one sequence's calls (empty if nothing)."""
    found = []
    for k, call in enumerate(result["calls"]):
        where = f"call {k} {call['op']!r}"
        if call["error"] is not None:
            found.append(f"{where}: fmpy failed: {call['error']}")
        worst = max((status for _, status in call["statuses"]), default=OK)
        if worst >= FATAL:
            found.append(f"{where}: returned {STATUS_NAMES[min(worst, 5)]} (a Python exception escaped into pythonfmu)")
        if any(not (isinstance(m, str) and m.strip()) for _, _, m in call["logs"]):
            found.append(f"{where}: an empty log message: {call['logs']!r}")
        if worst > OK and call["logging"] and not any(status > OK for status, _, _ in call["logs"]):
            found.append(f"{where}: returned {STATUS_NAMES[worst]} ({call['statuses']!r}) with no non-OK log message "
                         f"(logs: {call['logs']!r})")
    return found


def _same(a, b) -> bool:
    """Bit-identical values (NaN equal to NaN, 0.0 not equal to -0.0)."""
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or (a == b and math.copysign(1.0, a) == math.copysign(1.0, b))
    return a == b and type(a) is type(b)


def roundtrip_problems(result: dict) -> list[str]:
    """Each ``["note", "roundtrip"]`` block: everything read after restoring the state equals what
    was read before saving it, bit for bit (the whole state is saved, docs/fmi-findings.md)."""
    found = []
    calls = result["calls"]
    starts = [k for k, c in enumerate(calls) if c["op"] == ["note", "roundtrip"]]
    for k in starts:
        end = next((j for j in range(k + 1, len(calls)) if calls[j]["op"] == ["note", "end"]), None)
        if end is None:  # the sequence was abandoned inside the block (reported by problems())
            continue
        before, after = calls[k + 1:k + 4], calls[end - 3:end]
        for b, a in zip(before, after):
            if a["returned"] is None or b["returned"] is None:
                continue  # the read itself failed: reported by problems()
            if len(a["returned"]) != len(b["returned"]) or not all(map(_same, b["returned"], a["returned"])):
                found.append(f"calls {k}-{end}: {a['op'][0]} after setFMUstate {a['returned']!r} != before "
                             f"getFMUstate {b['returned']!r} (logs in between: "
                             f"{[m for c in calls[k:end] for _, _, m in c['logs']]!r})")
    return found


# ----------------------------------------------------------------------------- the strategies
EXTREME_REALS = (0.0, -0.0, 1.0, -1.0, PI, -PI, 3.5, -3.5, 4.0, 1e-300, -1e-300, 5e-324, 1e300, -1e300,
                 1.7976931348623157e308, -1.7976931348623157e308, math.inf, -math.inf, math.nan)
ODD_STEPS = (0.0, -0.0, -0.01, -1.0, -1e-300, 5e-324, 1e-300, 1e-12, 1e-9, 1e-3, 0.5, 1.0, 2.0, 10.0, 1e6,
             1e300, 1.7976931348623157e308, math.inf, -math.inf, math.nan)
ODD_TIMES = (0.0, -0.0, -1.0, 1e-300, 0.59, 1.2, 1e6, 1e300, -1e300, math.inf, -math.inf, math.nan)


def _reals(start):
    strategies = [st.sampled_from(EXTREME_REALS), st.floats(), st.floats(-10.0, 10.0)]
    if start is not None:
        strategies.insert(0, st.just(float(start)))
    return st.one_of(*strategies)


def sequences(md) -> st.SearchStrategy:
    """FMI call sequences for the FMU described by ``md`` (fmpy ModelDescription)."""
    by_type = {kind: [v for v in md.modelVariables if v.type == kind] for kind in ("Real", "Integer", "Boolean")}
    all_vrs = [v.valueReference for v in md.modelVariables]
    bogus = [len(all_vrs), 999, 2**31 - 1, 2**31, 2**32 - 1]
    any_vr = st.sampled_from(all_vrs + bogus)

    def pairs(kind, values_for):
        own = by_type[kind]
        stray = st.tuples(any_vr, values_for(None))  # a value reference of another type, or none at all
        if not own:  # the plant has no Integer variables
            return st.lists(stray, max_size=3)
        typed = st.sampled_from(own).flatmap(lambda v: st.tuples(st.just(v.valueReference), values_for(v)))
        return st.lists(st.one_of(typed, typed, typed, stray), min_size=0, max_size=3)

    def setter(kind, values_for):
        return pairs(kind, values_for).map(lambda ps: [f"set{kind}", [p[0] for p in ps], [p[1] for p in ps]])

    def getter(kind):
        own = [v.valueReference for v in by_type[kind]] or all_vrs
        return st.lists(st.one_of(st.sampled_from(own), st.sampled_from(own), any_vr), max_size=4).map(
            lambda vrs: [f"get{kind}", vrs])

    def start_of(v):
        return None if v is None or v.start is None else float(v.start)

    integers = st.one_of(st.integers(-3, 5), st.integers(-(2**31), 2**31 - 1))
    booleans = st.sampled_from([0, 1, 1, 0, 2, -1, 255])
    real_set = setter("Real", lambda v: _reals(start_of(v)))
    int_set = setter("Integer", lambda v: integers)
    bool_set = setter("Boolean", lambda v: booleans)
    normal_step = st.floats(0.0, 0.3).map(lambda h: ["doStep", None, h, True])
    odd_step = st.tuples(st.one_of(st.none(), st.none(), st.sampled_from(ODD_TIMES)),
                         st.one_of(st.sampled_from(ODD_STEPS), st.floats()), st.booleans()).map(
        lambda a: ["doStep", a[0], a[1], a[2]])
    idx = st.integers(0, 5)
    setup = st.tuples(st.sampled_from([None, 1e-6, 0.0, -1.0, math.nan]), st.sampled_from((0.0, 0.0, 0.0) + ODD_TIMES),
                      st.sampled_from([None, None, 1.5, -1.0, 0.0, math.nan, math.inf])).map(
        lambda a: ["setupExperiment", *a])
    # (strategy, weight): st.one_of would merge repeated branches, so a branch is drawn by weight first
    weighted = [
        (normal_step, 10), (odd_step, 3), (real_set, 5), (int_set, 1), (bool_set, 2),
        (getter("Real"), 3), (getter("Integer"), 1), (getter("Boolean"), 1),
        (st.lists(any_vr, max_size=2).map(lambda vrs: ["getString", vrs]), 1),
        (st.lists(any_vr, max_size=2).flatmap(lambda vrs: st.lists(st.text(max_size=4), min_size=len(vrs),
                                                                    max_size=len(vrs)).map(lambda s: ["setString", vrs, s])), 1),
        (setup, 1), (st.just(["enterInit"]), 1), (st.just(["exitInit"]), 1), (st.just(["terminate"]), 1),
        (st.just(["reset"]), 1), (st.just(["reinstantiate"]), 1),
        (st.just(["getFMUstate"]), 3), (idx.map(lambda i: ["setFMUstate", i]), 3), (idx.map(lambda i: ["freeFMUstate", i]), 1),
        (idx.map(lambda i: ["serialize", i]), 2),
        (st.tuples(idx, st.sampled_from([None, None, "truncate", "flip", "empty", "junk"])).map(
            lambda a: ["deserialize", *a]), 2),
        (st.tuples(st.sampled_from(["", "Real", "Integer", "Boolean", "String"]), st.sampled_from([0, 1, 2, 3, 99])).map(
            lambda a: ["getStatus", *a]), 1),
        (st.sampled_from([["setDebugLogging", True, []], ["setDebugLogging", False, []],
                          ["setDebugLogging", True, ["logEvents"]]]), 1),
        (st.sampled_from([["cancelStep"], ["setRealInputDerivatives", [all_vrs[0]], [1], [0.0]],
                          ["getRealOutputDerivatives", [all_vrs[-1]], [1]],
                          ["getDirectionalDerivative", [all_vrs[-1]], [all_vrs[0]], [1.0]]]), 1),
    ]
    op = st.sampled_from([strategy for strategy, weight in weighted for _ in range(weight)]).flatmap(lambda s: s)
    init = [["setupExperiment", None, 0.0, None], ["enterInit"], ["exitInit"]]
    prefix = st.one_of(
        st.just([]), st.just(init), st.just(init),
        st.lists(st.one_of(real_set, bool_set), max_size=3).map(lambda sets: sets[:1] + init[:2] + sets[1:] + init[2:]),
    )
    # a state round trip: read everything, save the state (in memory, or serialized and back), do
    # anything that keeps the instance, restore, read everything again (see roundtrip_problems)
    reads = [[f"get{kind}", [v.valueReference for v in by_type[kind]]] for kind in ("Real", "Integer", "Boolean")]
    meanwhile = st.sampled_from([normal_step] * 4 + [odd_step, real_set, bool_set, setup, st.just(["exitInit"]),
                                                     st.just(["terminate"]), st.just(["reset"])]).flatmap(lambda s: s)
    roundtrip = st.tuples(st.booleans(), st.lists(meanwhile, max_size=4)).map(
        lambda a: [["note", "roundtrip"], *reads, ["getFMUstate"]]
        + ([["serialize", -1], ["deserialize", -1]] if a[0] else []) + a[1] + [["setFMUstate", -1], *reads, ["note", "end"]])
    block = st.sampled_from([op.map(lambda o: [o])] * 12 + [roundtrip]).flatmap(lambda s: s)
    return st.tuples(prefix, st.lists(block, max_size=30)).map(lambda a: a[0] + [o for ops in a[1] for o in ops])


# ----------------------------------------------------------------------------------- the fuzz
_TALLY: dict[tuple[str, int], dict] = {}


@pytest.mark.parametrize("shard", range(SHARDS))
@pytest.mark.parametrize("name", FMUS)
def test_random_fmi_call_sequences_never_crash_and_explain_every_refusal(built_fmus, name, shard):  # noqa: F811
    fmu = built_fmus[name]
    md = read_model_description(str(fmu))
    worker = Worker(fmu)
    tally = _TALLY.setdefault((name, shard), {"sequences": 0, "calls": 0, "children": 0, "statuses": {}})
    started = time.perf_counter()
    examples = -(-MAX_EXAMPLES // SHARDS)

    @settings(max_examples=examples, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(ops=sequences(md))
    def one_sequence(ops):
        if worker.proc is None or worker.served >= RECYCLE:
            tally["children"] += 1
        try:
            result = worker.run(ops)
        except ChildDied as died:
            message, history = died.args
            alone, done = run_alone(fmu, [ops])
            if done.returncode != 0:
                pytest.fail(f"{name}: the sequence crashes a fresh child on its own: {message}\nsequence: {json.dumps(ops)}")
            pytest.fail(f"{name}: the child died running the sequence after {len(history)} others "
                        f"(alone it does not crash): {message}\nsequence: {json.dumps(ops)}\n"
                        f"the sequences before it: {json.dumps(history)}")
        tally["sequences"] += 1
        tally["calls"] += len(result["calls"])
        tally["roundtrips"] = tally.get("roundtrips", 0) + sum(c["op"] == ["note", "end"] for c in result["calls"])
        for call in result["calls"]:
            for fname, status in call["statuses"]:
                counts = tally["statuses"].setdefault(fname, {})
                counts[STATUS_NAMES[min(status, 5)]] = counts.get(STATUS_NAMES[min(status, 5)], 0) + 1
        found = problems(result) + roundtrip_problems(result)
        assert not found, f"{name}: " + "\n".join(found) + f"\nsequence: {json.dumps(ops)}"

    if settings.default.derandomize:  # the "ci" profile: each part its own fixed stream (not the same one 4 times)
        one_sequence = seed(shard)(one_sequence)
    try:
        one_sequence()
    finally:
        try:
            worker.close()
        except ChildDied as died:
            pytest.fail(f"{name}: {died.args[0]}")
    tally["seconds"] = time.perf_counter() - started
    print(f"\n{name} part {shard + 1} of {SHARDS}: {json.dumps(tally)}")
    assert tally["sequences"] >= examples // 2  # the fuzz really ran (hypothesis may stop early on a small space)


def test_the_harness_sees_a_crash_and_a_hang(built_fmus):  # noqa: F811
    """The checks above can fail: a child that segfaults or hangs is reported, not lost (the driver's
    selfTest ops are not FMI calls)."""
    fmu = built_fmus["AcrobatPlant"]
    worker = Worker(fmu, timeout=3.0)
    assert not problems(worker.run(INIT + _steps(1)))
    with pytest.raises(ChildDied, match="killed by SIGSEGV") as died:
        worker.run(INIT + [["selfTestCrash"]])
    assert len(died.value.args[1]) == 1  # the sequence that ran before in that child
    with pytest.raises(ChildDied, match="hung"):
        worker.run([["selfTestHang", 30.0]])
    assert worker.proc is None
    results, done = run_alone(fmu, [INIT, [["selfTestCrash"]], INIT])
    assert done.returncode == -signal.SIGSEGV and len(results) == 1  # the lines before the crash survive


# ------------------------------------------------------------ parameters and inputs set by another tool
def _steps(n=3, h=0.1):
    return [["doStep", None, h, True] for _ in range(n)]


INIT = [["setupExperiment", None, 0.0, None], ["enterInit"], ["exitInit"]]
BODY = ("M", "L", "J_L", "m", "l", "J_l")
BAD_BODY = (math.nan, math.inf, -math.inf, 0.0, -0.0, -1.0)
BAD_PARAMETERS = {
    "AcrobatController": [(n, v) for n in BODY for v in BAD_BODY] + [
        ("P0", 0.0), ("P0", -0.0), ("P0", math.nan), ("P0", math.inf), ("P0", -math.inf),
        ("u_max", 0.0), ("u_max", -5.0), ("u_max", math.nan), ("u_max", math.inf),
        ("psi_r", 3.5), ("psi_r", -4.0), ("psi_r", math.nan), ("psi_r", math.inf),
        ("theta_r", math.nan), ("theta_r", math.inf), ("fold_margin", -0.1), ("fold_margin", PI), ("fold_margin", math.nan),
        ("robust_margin", math.nan), ("robust_margin", -1.0), ("noise_std", -1.0), ("noise_std", math.inf),
        ("noise_period", 0.0), ("noise_period", math.nan),
    ],
    "AcrobatPlant": [(n, v) for n in BODY for v in BAD_BODY] + [
        ("P0", 0.0), ("P0", -0.0), ("P0", math.nan), ("P0", math.inf),
        ("psi0", 3.5), ("psi0", -4.0), ("psi0", math.nan), ("psi0", math.inf),
        ("psi_r", 3.5), ("psi_r", math.nan), ("theta0", math.nan), ("theta0", -math.inf), ("theta_r", math.nan),
        ("x0", math.nan), ("vy0", math.inf), ("gravity", math.nan),
    ],
}
#: (variable, bad value) arriving on an input after a few good steps
BAD_INPUTS = {
    "AcrobatController": [("psi", math.nan), ("psi", math.inf), ("psi", -math.inf), ("theta", math.nan),
                          ("theta", math.inf), ("theta", -math.inf)],
    "AcrobatPlant": [("u", math.nan), ("u", math.inf), ("u", -math.inf)],
}


def _value_texts(value: float) -> tuple[str, ...]:
    """How a log line may spell the value (``repr``: nan, inf, -inf, 0.0...)."""
    return (repr(value), repr(float(value)))


def _vr(md, name):
    return next(v.valueReference for v in md.modelVariables if v.name == name)


def _run_cases(fmu: Path, cases: list[list]) -> list[dict]:
    results, done = run_alone(fmu, cases)
    assert done.returncode == 0 and len(results) == len(cases), f"the driver {_how(done.returncode)}:\n{done.stderr[-3000:]}"
    for result in results:
        assert not problems(result), problems(result)
    return results


def _refusal(call: dict, name: str, value: float) -> list[str]:
    """The log lines of ``call`` that name ``name`` and its value (``"`name` = value"``)."""
    return [m for status, _, m in call["logs"] if status > OK and any(f"`{name}` = {t}" in m for t in _value_texts(value))]


@pytest.mark.parametrize("model", PYTHON_FMUS)
def test_bad_parameters_from_another_tool_refuse_the_run_naming_variable_and_value(built_fmus, model):  # noqa: F811
    fmu = built_fmus[model]
    md = read_model_description(str(fmu))
    cases = BAD_PARAMETERS[model]
    # set before initialization (the FMI way for fixed parameters), then initialize and step
    sequences_ = [[["setReal", [_vr(md, n)], [v]]] + INIT + _steps(2) + [["getReal", [_vr(md, "u" if model == "AcrobatController" else "psi")]]]
                  for n, v in cases]
    for (n, v), result in zip(cases, _run_cases(fmu, sequences_)):
        calls = result["calls"]
        exit_init, first_step, second_step, read = calls[4], calls[5], calls[6], calls[7]
        assert exit_init["statuses"] == [["fmi2ExitInitializationMode", OK]]  # pythonfmu ignores its return value
        # the error is logged (with status Error) where the FMU learns it, at exitInitializationMode
        assert _refusal(exit_init, n, v), (n, v, exit_init["logs"])
        assert [s for s in exit_init["logs"] if s[0] == ERROR], (n, v, exit_init["logs"])
        # and every doStep is refused, each with its own message naming the variable and the value
        for step in (first_step, second_step):
            assert step["statuses"] == [["fmi2DoStep", DISCARD]], (n, v, step)
            assert _refusal(step, n, v), (n, v, step["logs"])
        # no output is computed from bad parameters: NaN (the getter itself is fine)
        assert read["statuses"] == [["fmi2GetReal", OK]] and math.isnan(read["returned"][0]), (n, v, read)


@pytest.mark.parametrize("model", PYTHON_FMUS)
def test_bad_input_during_the_run_stops_with_a_clear_error(built_fmus, model):  # noqa: F811
    fmu = built_fmus[model]
    md = read_model_description(str(fmu))
    outputs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    cases = [(n, v, feedback) for n, v in BAD_INPUTS[model] for feedback in ((False, True) if model == "AcrobatController" else (False,))]
    sequences_ = []
    for n, v, feedback in cases:
        pre = [["setBoolean", [_vr(md, "feedback")], [1]]] if feedback else []
        sequences_.append(pre + INIT + _steps(3) + [["setReal", [_vr(md, n)], [v]], ["doStep", None, 0.1, True],
                                                    ["getReal", outputs], ["doStep", None, 0.1, True]])
    for (n, v, feedback), result in zip(cases, _run_cases(fmu, sequences_)):
        calls = result["calls"][1 + len(INIT) + bool(feedback):]
        good, set_bad, bad_step, read, next_step = calls[:3], calls[3], calls[4], calls[5], calls[6]
        assert all(c["statuses"] == [["fmi2DoStep", OK]] for c in good), (n, v, good)
        assert set_bad["statuses"] == [["fmi2SetReal", OK]]
        assert bad_step["statuses"] == [["fmi2DoStep", DISCARD]], (n, v, feedback, bad_step)
        assert _refusal(bad_step, n, v), (n, v, feedback, bad_step["logs"])
        assert [s for s in bad_step["logs"] if s[0] == ERROR], (n, v, bad_step["logs"])
        # after the refusal nothing is commanded: every Real output reads NaN, not a stale or garbage value
        assert all(math.isnan(x) for x in read["returned"]), (n, v, feedback, read["returned"])
        # and the run stays stopped, saying why at every further doStep
        assert next_step["statuses"] == [["fmi2DoStep", DISCARD]] and _refusal(next_step, n, v), (n, v, next_step)


# --------------------------------------------------------------------- regressions found by the fuzz
@pytest.mark.parametrize("model", PYTHON_FMUS)
def test_every_refused_step_logs_why_even_when_the_reason_was_logged_before(built_fmus, model):  # noqa: F811
    """Found by the fuzz: the reason of a refusal was logged once, so the 2nd refused doStep (and a
    failure repeated after restoring a state saved before it) returned fmi2Discard with no message."""
    fmu = built_fmus[model]
    md = read_model_description(str(fmu))
    bad_step = [["doStep", None, -0.01, False], ["doStep", None, 0.0, True], ["doStep", None, 0.0, True]]
    # a state saved with a bad parameter before initialization; the failure repeats after restoring it
    restore = [["setReal", [_vr(md, "M")], [-1.0]], ["getFMUstate"], ["setupExperiment", None, 0.0, None], ["enterInit"],
               ["exitInit"], ["setFMUstate", 0], ["doStep", None, 0.1, True], ["setFMUstate", 0], ["doStep", None, 0.1, True]]
    first, second = _run_cases(fmu, [bad_step, restore])  # _run_cases asserts problems() == [] for each
    steps = [c for c in first["calls"] if c["op"][0] == "doStep"]
    assert [c["statuses"] for c in steps] == [[["fmi2DoStep", DISCARD]]] * 3
    assert all(any(s > OK and "communicationStepSize = -0.01" in m for s, _, m in c["logs"]) for c in steps), steps
    steps = [c for c in second["calls"] if c["op"][0] == "doStep"]
    assert [c["statuses"] for c in steps] == [[["fmi2DoStep", DISCARD]]] * 2
    assert all(_refusal(c, "M", -1.0) for c in steps), [c["logs"] for c in steps]


@pytest.mark.parametrize("model", PYTHON_FMUS)
def test_getters_and_setters_name_what_is_wrong_with_a_value_reference(built_fmus, model):  # noqa: F811
    """Found by the fuzz: an unknown value reference was logged as ``...: 99999`` (a bare KeyError),
    4294967295 as -1 (pythonfmu passes it as a C int), a wrong type without the variable's name."""
    fmu = built_fmus[model]
    md = read_model_description(str(fmu))
    n = len(md.modelVariables)
    boolean = next(v for v in md.modelVariables if v.type == "Boolean")
    (result,) = _run_cases(fmu, [[["getReal", [2**32 - 1]], ["setReal", [n], [1.0]], ["getReal", [boolean.valueReference]]]])
    unknown_get, unknown_set, wrong_type = result["calls"][1:4]
    assert unknown_get["returned"] == [pytest.approx(math.nan, nan_ok=True)]
    assert [m for s, _, m in unknown_get["logs"] if s == ERROR] == [
        f"{model} `fuzz0_1`: getReal(valueReference = 4294967295): no variable has this value reference "
        f"(this FMU has 0 to {n - 1})"]
    assert [m for s, _, m in unknown_set["logs"] if s == ERROR] == [
        f"{model} `fuzz0_1`: setReal(valueReference = {n}, value = 1.0): no variable has this value reference "
        f"(this FMU has 0 to {n - 1})"]
    assert [m for s, _, m in wrong_type["logs"] if s == ERROR] == [
        f"{model} `fuzz0_1`: getReal(valueReference = {boolean.valueReference}): `{boolean.name}` is a Boolean, not a Real"]


@pytest.mark.parametrize("model", PYTHON_FMUS)
def test_a_fixed_parameter_changed_after_initialization_stops_the_run(built_fmus, model):  # noqa: F811
    """Found by the fuzz: setting ``M`` (or ``feedback``) mid-run silently re-solved the plan with
    another body (controller: t_arrival 1.1878 -> 1.2469 s for M = 60). FMI 2.0 allows fixed
    parameters to be set only before exitInitializationMode; pythonfmu cannot return the fmi2Error,
    so the value is not applied, an Error is logged and every later doStep is refused naming it.
    The same value again (a master re-applying its start values) is no change and passes."""
    fmu = built_fmus[model]
    md = read_model_description(str(fmu))
    M, boolean = _vr(md, "M"), next(v.valueReference for v in md.modelVariables if v.type == "Boolean")
    # its start value (the plant's apply_switch starts true, the controller's feedback false)
    b_start = int(str(next(v.start for v in md.modelVariables if v.valueReference == boolean and v.type == "Boolean")).lower()
                  in ("true", "1"))
    reads = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"][:3]
    same_again = INIT + _steps(1) + [["setReal", [M], [30.0]], ["setBoolean", [boolean], [b_start]], ["doStep", None, 0.1, True]]
    changed = INIT + _steps(1) + [["getReal", reads], ["setReal", [M], [60.0]], ["getReal", [M] + reads], ["doStep", None, 0.1, True],
                                  ["doStep", None, 0.1, True]]
    flag = INIT + _steps(1) + [["setBoolean", [boolean], [1 - b_start]], ["getBoolean", [boolean]], ["doStep", None, 0.1, True]]
    # before initialization (and again after reset) any value is taken
    before = [["setReal", [M], [60.0]]] + INIT + _steps(1) + [["reset"], ["setReal", [M], [45.0]]] + INIT + _steps(1) + [["getReal", [M]]]
    r_same, r_changed, r_flag, r_before = (res["calls"][1:-1] for res in _run_cases(fmu, [same_again, changed, flag, before]))
    assert [c["statuses"] for c in r_same[-3:]] == [[["fmi2SetReal", OK]], [["fmi2SetBoolean", OK]], [["fmi2DoStep", OK]]]
    assert not [m for c in r_same for s, _, m in c["logs"] if s > OK]
    read_before, set_m, read_after, step, step2 = r_changed[-5:]
    assert [m for s, _, m in set_m["logs"] if s == ERROR] == [
        f"{model} `fuzz1_1`: `M` = 60.0: a fixed parameter cannot change after initialization "
        "(it stays 30.0; set it before exitInitializationMode, or reset)"]
    assert read_after["returned"][0] == 30.0 and all(math.isnan(x) for x in read_after["returned"][1:]), read_after
    assert not any(math.isnan(x) for x in read_before["returned"]), read_before
    assert step["statuses"] == step2["statuses"] == [["fmi2DoStep", DISCARD]]
    assert _refusal(step, "M", 60.0) and _refusal(step2, "M", 60.0)
    assert r_flag[-2]["returned"] == [bool(b_start)] and r_flag[-1]["statuses"] == [["fmi2DoStep", DISCARD]]
    assert any("a fixed parameter cannot change after initialization" in m for s, _, m in r_flag[-1]["logs"] if s > OK)
    assert r_before[-1]["returned"] == [45.0] and not [m for c in r_before for s, _, m in c["logs"] if s > OK]


def test_a_huge_theta_r_is_refused_and_integer_outputs_stay_in_range(built_fmus):  # noqa: F811
    """Found by the fuzz: theta_r = -1e300 made k_shift a 300-digit Python int; pythonfmu's
    fmi2GetInteger (PyLong_AsLong, unchecked) left an OverflowError pending, so the host's own
    Python failed on return ("SystemError: ... returned a result with an exception set"). Now the
    controller bounds |theta_r| <= 1e6 rad (controller.canonical.THETA_LIMIT), so k_shift stays far
    inside the fmi2Integer range; the FMU refuses the value at exitInitializationMode naming it, and
    the Integer outputs read as 0 (the range guard in acrobat_fmu_support stays as a second line)."""
    fmu = built_fmus["AcrobatController"]
    md = read_model_description(str(fmu))
    k_shift, phase = _vr(md, "k_shift"), _vr(md, "phase")
    (result,) = _run_cases(fmu, [[["setReal", [_vr(md, "theta_r")], [-1e300]]] + INIT
                                 + [["getInteger", [phase, k_shift]], ["getReal", [_vr(md, "u")]]]])
    exit_init, read, after = result["calls"][-4:-1]
    assert [m for s, _, m in exit_init["logs"] if s == ERROR] == [
        "AcrobatController `fuzz0_1`: `theta_r` = -1e+300: |theta| must be <= 1e+06 rad"]
    assert read["error"] is None and read["statuses"] == [["fmi2GetInteger", OK]] and read["returned"] == [0, 0]
    assert after["error"] is None and after["statuses"] == [["fmi2GetReal", OK]]  # the host's interpreter is fine
    assert math.isnan(after["returned"][0])  # nothing is commanded


# ------------------------------------------------------------------ the compiled plant's own semantics
def _plant_md(built_fmus):  # noqa: F811
    fmu = built_fmus["AcrobatPlant"]
    return fmu, read_model_description(str(fmu))


def test_plant_refuses_bad_parameters_at_initialization_and_stays_refused(built_fmus):  # noqa: F811
    """fmi2ExitInitializationMode returns fmi2Error with the parameter, its value and what is
    allowed; every later doStep is refused (fmi2Error) repeating that reason; outputs read NaN."""
    fmu, md = _plant_md(built_fmus)
    cases = BAD_PARAMETERS["AcrobatPlant"]
    sequences_ = [[["setReal", [_vr(md, n)], [v]]] + INIT + _steps(2) + [["getReal", [_vr(md, "psi")]]] for n, v in cases]
    for (n, v), result in zip(cases, _run_cases(fmu, sequences_)):
        exit_init, first_step, second_step, read = result["calls"][4:8]
        assert exit_init["statuses"] == [["fmi2ExitInitializationMode", ERROR]], (n, v, exit_init)
        assert _refusal(exit_init, n, v), (n, v, exit_init["logs"])
        for step in (first_step, second_step):
            assert step["statuses"] == [["fmi2DoStep", ERROR]] and _refusal(step, n, v), (n, v, step)
        assert read["statuses"] == [["fmi2GetReal", OK]] and math.isnan(read["returned"][0]), (n, v, read)


def test_plant_refuses_a_bad_input_at_the_step_that_meets_it(built_fmus):  # noqa: F811
    fmu, md = _plant_md(built_fmus)
    outputs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    cases = BAD_INPUTS["AcrobatPlant"]
    sequences_ = [INIT + _steps(3) + [["setReal", [_vr(md, n)], [v]], ["doStep", None, 0.1, True], ["getReal", outputs],
                                      ["doStep", None, 0.1, True]] for n, v in cases]
    for (n, v), result in zip(cases, _run_cases(fmu, sequences_)):
        calls = result["calls"][1 + len(INIT):]  # after the instantiation and INIT
        good, (set_bad, bad_step, read, next_step) = calls[:3], calls[3:7]
        assert all(c["statuses"] == [["fmi2DoStep", OK]] for c in good), (n, v, good)
        assert set_bad["statuses"] == [["fmi2SetReal", OK]]
        assert bad_step["statuses"] == [["fmi2DoStep", ERROR]] and _refusal(bad_step, n, v), (n, v, bad_step)
        assert all(math.isnan(x) for x in read["returned"]), (n, v, read["returned"])  # nothing stale after it
        assert next_step["statuses"] == [["fmi2DoStep", ERROR]] and _refusal(next_step, n, v), (n, v, next_step)


def test_plant_names_what_is_wrong_with_a_value_reference(built_fmus):  # noqa: F811
    fmu, md = _plant_md(built_fmus)
    n = len(md.modelVariables)
    boolean = next(v for v in md.modelVariables if v.type == "Boolean")
    cases = [[["getReal", [2**32 - 1]]], [["setReal", [n], [1.0]]], [["getReal", [boolean.valueReference]]]]
    results = _run_cases(fmu, [INIT + case for case in cases])
    texts = [[m for s, _, m in r["calls"][len(INIT) + 1]["logs"] if s == ERROR] for r in results]
    assert texts == [
        [f"fmi2GetReal: `valueReference` = 4294967295: no such variable (this FMU has 0 to {n - 1})"],
        [f"fmi2SetReal: `valueReference` = {n}: no such variable (this FMU has 0 to {n - 1})"],
        [f"fmi2GetReal: `valueReference` = {boolean.valueReference} is `{boolean.name}`, a Boolean, not a Real"],
    ]


def test_plant_refuses_a_fixed_parameter_changed_after_initialization(built_fmus):  # noqa: F811
    """FMI 2.0: fixed parameters are set before exitInitializationMode only: after it a change is
    fmi2Error naming the parameter and not applied; the same value again is no change; before
    initialization and after fmi2Reset any value is taken."""
    fmu, md = _plant_md(built_fmus)
    M, flag = _vr(md, "M"), _vr(md, "apply_switch")
    same_again = INIT + _steps(1) + [["setReal", [M], [30.0]], ["setBoolean", [flag], [1]], ["doStep", None, 0.1, True]]
    changed = INIT + _steps(1) + [["setReal", [M], [60.0]], ["getReal", [M]], ["doStep", None, 0.1, True]]
    before = [["setReal", [M], [60.0]]] + INIT + _steps(1) + [["reset"], ["setReal", [M], [45.0]]] + INIT + _steps(1) + [["getReal", [M]]]
    r_same, r_changed, r_before = (res["calls"][1:-1] for res in _run_cases(fmu, [same_again, changed, before]))
    assert [c["statuses"] for c in r_same[-3:]] == [[["fmi2SetReal", OK]], [["fmi2SetBoolean", OK]], [["fmi2DoStep", OK]]]
    set_m, read, step = r_changed[-3:]
    assert set_m["statuses"] == [["fmi2SetReal", ERROR]]
    assert [m for s, _, m in set_m["logs"] if s == ERROR] == [
        "fmi2SetReal: `M` is a fixed parameter: set it before fmi2ExitInitializationMode (or after fmi2Reset)"]
    assert read["returned"] == [30.0]  # not applied
    assert step["statuses"] == [["fmi2DoStep", ERROR]] and any("`M` is a fixed parameter" in m for _, _, m in step["logs"])
    assert r_before[-1]["returned"] == [45.0] and not [m for c in r_before for s, _, m in c["logs"] if s > OK]
