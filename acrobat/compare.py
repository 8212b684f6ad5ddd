"""``acrobat compare``: check another tool's result against the cross-check references of the acrobat FMUs.

A reference is one model of one case written by :mod:`build_scripts.cross_check` (``acrobat build``
puts them in ``build/fmus/cross-check/<case>/<Model>/``): ``<Model>_ref.csv``, ``<Model>_ref.opt``
and the case's ``case.json``. The checks, each one line:

* every signal of ``<Model>_ref.csv``, by the FMI Cross-Check band method, fmpy's own
  :func:`fmpy.util.validate_signal` (the reference resampled to 1000 points, a band 20 of them
  wide and 10 % of the signal's range high): it fails if any sample of the result lies outside.
  The line also gives the largest ``|y - y_ref|`` (against the nearer one-sided limit of the
  reference at its jumps) and where;
* the result covers ``[StartTime, StopTime]`` of ``<Model>_ref.opt`` (read by
  :func:`fmpy.util.read_ref_opt_file`);
* the arrival: the posture at the first sample at or after T (closed form) against the exact
  motion at that sample's time, or (feedback under mismatch, where the arrival time depends on the
  step) the posture at the first sample with ``phase = 4`` against the target; within
  ``ARRIVAL_TOL`` rad. The band cannot see a switch one step late; this does (0.05 rad on the diver
  at 10 ms);
* each switch: the result's command ``u`` must change from the arc's value to the next arc's
  between the two samples that enclose the closed form's switch time (any grid passes when the
  coupling is right; a master that switches a step late, or a wrong parameter, does not).

Result files: CSV with a header of names (quoted or not), ``time`` first and non-decreasing (two
rows with one time mark an event), numbers after: what ``fmpy simulate`` and the cosim master
write. A reference signal ``psi`` is found as column ``psi`` or as the one column ``<instance>.psi``.
Bad input (not a CSV, a missing column, time going back) is a :class:`CompareError`: one line, exit 2.
"""
from __future__ import annotations

import csv
import json
import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from controller.errors import FieldError

__all__ = ["CompareError", "Reference", "Check", "Report", "read_table", "load_reference", "case_reference",
           "compare", "plot_failures"]


#: the largest result file read (a 1 ms result of 100 signals over an hour is about 350 MB... of which
#: a cross-check result at its output interval is a small part)
MAX_RESULT_BYTES = 256 << 20


class CompareError(FieldError):
    """A result or reference file that cannot be compared: ``field`` (the file), ``value``, ``allowed``."""

    def message(self) -> str:
        return f"{self.field}: {self.value}: {self.allowed}"  # the file first, as a compiler names it


# --------------------------------------------------------------------------- reading


def read_table(path: str | Path) -> tuple[tuple[str, ...], np.ndarray]:
    """``(names, data)`` of a cross-check CSV (``data`` float, one row per line); :class:`CompareError` if it is not one.

    (fmpy's own readers raise bare ``ValueError``s without the line, or read any text; this one
    says what is wrong where.)
    """
    path = Path(path)
    where = str(path)
    from .output import read_input_file  # regular files only, a size limit, a BOM accepted
    from .problem import ProblemError

    try:
        text = read_input_file(path, where, limit=MAX_RESULT_BYTES, kind="a CSV result file")
    except ProblemError as e:
        if "UTF-8" in e.allowed:  # an FMU, a picture: bytes, not text
            raise CompareError(where, "not a text file", f"{e.allowed}; give a CSV file (a header line of names, "
                               "time first)") from None
        raise CompareError(where, "refused", e.allowed) from None
    lines = list(csv.reader(text.splitlines()))
    if not lines or not lines[0]:
        raise CompareError(where, "empty", "give a CSV file with a header line of names, time first")
    names = tuple(n.strip() for n in lines[0])
    if len(names) < 2 or names[0].lower() != "time":
        raise CompareError(where, f"header {lines[0][:3]!r}...", "not a result CSV: the first line must name the columns, "
                           "'time' first, separated by commas")
    rows = []
    for number, row in enumerate(lines[1:], start=2):
        if not row or all(not cell.strip() for cell in row):
            continue
        if len(row) != len(names):
            raise CompareError(f"{where} line {number}", f"{len(row)} fields", f"the header has {len(names)}")
        try:
            rows.append([_number(cell) for cell in row])
        except ValueError:
            bad = next(c for c in row if not _is_float(c))
            raise CompareError(f"{where} line {number}", f"{bad.strip()!r}", "every field after the header must be a number") from None
    if len(rows) < 2:
        raise CompareError(where, f"{len(rows)} rows", "at least two rows of numbers are needed")
    data = np.array(rows, dtype=float)
    t = data[:, 0]
    if not np.all(np.isfinite(t)):
        k = int(np.flatnonzero(~np.isfinite(t))[0])
        raise CompareError(f"{where} line {k + 2}", f"time = {t[k]!r}", "time must be finite")
    back = np.flatnonzero(np.diff(t) < 0)
    if back.size:
        k = int(back[0]) + 1
        raise CompareError(f"{where} line {k + 2}", f"time {t[k]!r} after {t[k - 1]!r}",
                           "time must not decrease (equal times mark an event)")
    return names, data


_BOOLEANS = {"true": 1.0, "false": 0.0}


def _number(cell: str) -> float:
    """A CSV field as a number; ``True``/``False`` (how fmpy writes a Boolean output) as 1/0."""
    text = cell.strip()
    return _BOOLEANS[text.lower()] if text.lower() in _BOOLEANS else float(text)


def _is_float(cell: str) -> bool:
    try:
        _number(cell)
        return True
    except ValueError:
        return False


@dataclass
class Reference:
    """One model of one case: its ``_ref.csv`` table, ``_ref.opt`` values and the case's ``case.json``."""

    case: str
    model: str
    names: tuple[str, ...]
    data: np.ndarray
    opt: dict
    meta: dict
    source: Path

    def motion_state(self, t: float) -> tuple[float, float]:
        """The exact posture of the reference motion at ``t`` (constant-u pieces flown by :func:`plant.flow`)."""
        from controller import Body
        from plant import flow

        m = self.meta["motion"]
        i = int(np.searchsorted(np.asarray(m["breaks"]), t, side="left"))
        t0 = m["start"] if i == 0 else m["breaks"][i - 1]
        psi, theta = flow(tuple(m["q"][i]), m["u"][i], t - t0, Body(**m["body"]), m["P0"])
        return float(psi), float(theta)

    def command_around(self, t: float) -> tuple[float, float]:
        """The reference command just before and just after ``t``."""
        m = self.meta["motion"]
        b = np.asarray(m["breaks"])
        return m["u"][int(np.searchsorted(b, t, side="left"))], m["u"][int(np.searchsorted(b, t, side="right"))]


def load_reference(path: str | Path) -> Reference:
    """The reference ``<case>/<Model>/<Model>_ref.csv`` with its ``_ref.opt`` and ``<case>/case.json``."""
    from fmpy.util import read_ref_opt_file

    path = Path(path)
    if not path.name.endswith("_ref.csv"):
        raise CompareError("--reference", str(path), "must be a <Model>_ref.csv file of a cross-check case "
                           "(e.g. build/fmus/cross-check/diver/acrobat/acrobat_ref.csv)")
    model = path.name[: -len("_ref.csv")]
    names, data = read_table(path)
    opt_file = path.with_name(f"{model}_ref.opt")
    meta_file = path.parent.parent / "case.json"
    for needed in (opt_file, meta_file):
        if not needed.is_file():
            raise CompareError("--reference", str(path), f"{needed} is missing beside it (acrobat build writes both)")
    try:
        opt = read_ref_opt_file(str(opt_file))
    except Exception as err:  # fmpy raises bare Exceptions
        raise CompareError(str(opt_file), str(err), "a _ref.opt needs StartTime, StopTime, StepSize, RelTol") from None
    meta = json.loads(meta_file.read_text())
    if model not in meta.get("models", {}):
        raise CompareError("--reference", str(path), f"model {model!r} is not in {meta_file}; it has "
                           f"{', '.join(meta.get('models', {}))}")
    return Reference(meta["case"], model, names, data, opt, meta, path)


def case_reference(name: str) -> Reference:
    """The reference of ``--case NAME``: ``diver`` (the coupled pair) or ``diver/AcrobatPlant``,
    ``diver/AcrobatController``; computed now by :mod:`build_scripts.cross_check` (the same
    function ``acrobat build`` writes the files with) and read back from a temporary folder."""
    from build_scripts.cross_check import CASES, MODELS, PAIR_MODEL, reference, write_case

    case, _, model = name.partition("/")
    model = model or PAIR_MODEL
    allowed = [f"{c}/{m}" if m != PAIR_MODEL else c for c, spec in CASES.items() for m in MODELS
               if not (spec.feedback and m == "AcrobatController")]  # see cross_check.reference
    if (f"{case}/{model}" if model != PAIR_MODEL else case) not in allowed:
        raise CompareError("--case", repr(name), f"not a case; allowed: {', '.join(allowed)}")
    with tempfile.TemporaryDirectory(prefix="acrobat_compare_") as tmp:
        write_case(reference(CASES[case]), Path(tmp) / case)
        ref = load_reference(Path(tmp) / case / model / f"{model}_ref.csv")
    ref.source = Path(f"case {name}")
    return ref


# --------------------------------------------------------------------------- checking


@dataclass
class Check:
    name: str
    passed: bool
    detail: str
    band: tuple | None = None  #: (t_band, y_min, y_max, t, y, i_out, t_ref, y_ref) of a signal, for --plot

    def line(self) -> str:
        return f"{'PASS' if self.passed else 'FAIL'}  {self.name:<24} {self.detail}"


@dataclass
class Report:
    reference: Reference
    result: Path
    checks: list[Check] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks)

    def lines(self) -> list[str]:
        n_ok = sum(c.passed for c in self.checks)
        head = (f"{self.result} against {self.reference.source} (case {self.reference.case}, model "
                f"{self.reference.model})")
        tail = f"{'passed' if self.passed else 'FAILED'}: {n_ok} of {len(self.checks)} checks passed"
        return [head] + [c.line() for c in self.checks] + [tail]


def _column(names: tuple[str, ...], signal: str, result: Path, ref: Reference, needed: list[str]) -> int:
    if signal in names:
        return names.index(signal)
    matches = [i for i, n in enumerate(names) if n.endswith("." + signal)]
    if len(matches) == 1:
        return matches[0]
    found = ", ".join(names) if len(names) <= 12 else ", ".join(names[:12]) + ", ..."
    why = f"{len(matches)} columns end in .{signal}" if matches else f"no column {signal!r}"
    raise CompareError(str(result), why, f"case {ref.case}, model {ref.model} needs time, {', '.join(dict.fromkeys(needed))}; "
                       f"the result has {found}")


def _reference_at(t_strict: np.ndarray, y_ref: np.ndarray, t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``|y - y_ref(t)|`` against the nearer one-sided limit where the reference jumps."""
    left = np.interp(t, t_strict, y_ref)
    right = np.interp(t + 5e-13, t_strict, y_ref)
    return np.minimum(np.abs(y - left), np.abs(y - right))


def _band_check(signal: str, t: np.ndarray, y: np.ndarray, ref: Reference, column: int) -> Check:
    from fmpy.util import validate_signal

    band = ref.meta["tolerances"]["band"]
    t_ref = ref.data[:, 0].copy()  # validate_signal nudges repeated times in place
    y_ref = ref.data[:, column]
    if not np.all(np.isfinite(y)):
        k = int(np.flatnonzero(~np.isfinite(y))[0])
        return Check(signal, False, f"non-finite value {y[k]!r} at t = {t[k]:.6g} s")
    t_band, y_min, y_max, i_out = validate_signal(t=t, y=y, t_ref=t_ref, y_ref=y_ref, **band)
    deviation = _reference_at(t_ref, y_ref, t, y)
    k = int(np.argmax(deviation))
    worst = f"max |y - y_ref| = {deviation[k]:.3g} at t = {t[k]:.6g} s"
    n_out = int(np.sum(i_out))
    data = (t_band, y_min, y_max, t, y, i_out, t_ref, y_ref)
    if n_out:
        lo, hi = np.interp(t, t_band, y_min), np.interp(t, t_band, y_max)
        excess = np.where(i_out, np.maximum(lo - y, y - hi), -np.inf)
        j = int(np.argmax(excess))
        return Check(signal, False, f"{n_out} of {len(t)} samples outside the band, the worst {excess[j]:.3g} outside "
                     f"at t = {t[j]:.6g} s; {worst}", data)
    return Check(signal, True, f"inside the band at all {len(t)} samples; {worst}", data)


def _coverage(t: np.ndarray, ref: Reference) -> Check:
    start, stop = ref.opt["StartTime"], ref.opt["StopTime"]
    ok = t[0] <= start + 1e-9 and t[-1] >= stop - 1e-9
    return Check("time", ok, f"the result spans [{t[0]:.6g}, {t[-1]:.6g}] s; the reference [{start:.6g}, {stop:.6g}] s"
                 + ("" if ok else " (StartTime, StopTime of the _ref.opt must be covered)"))


def _arrival_check(t, columns, ref: Reference) -> Check | None:
    spec = ref.meta["models"][ref.model]
    rule = spec["arrival"]
    if rule is None:
        return None
    tol = ref.meta["tolerances"]["arrival_rad"]
    psi, theta = (columns[n] for n in spec["posture"])
    T = ref.meta["checked"]["arrival_time"]
    if rule == "trajectory":
        after = np.flatnonzero(t >= T - 1e-9)
        if not after.size:
            return Check("arrival", False, f"the result ends at {t[-1]:.6g} s, before the arrival T = {T:.10g} s")
        k = int(after[0])
        exact = ref.motion_state(float(t[k]))
        what = f"at t = {t[k]:.10g} s (the first sample at or after T = {T:.10g} s) against the exact motion"
    else:  # "target": the first sample reported arrived
        phase = columns[spec["phase"]]
        arrived = np.flatnonzero(np.abs(phase - 4.0) < 1e-9)
        if not arrived.size:
            return Check("arrival", False, f"{spec['phase']} never reaches 4 (arrived); the reference arrives at {T:.10g} s")
        k = int(arrived[0])
        exact = tuple(ref.meta["closed_form"]["q_target"])
        what = f"at t = {t[k]:.10g} s (the first sample with {spec['phase']} = 4; reference {T:.10g} s) against the target"
    d_psi, d_theta = abs(psi[k] - exact[0]), abs(theta[k] - exact[1])
    ok = max(d_psi, d_theta) <= tol
    return Check("arrival", ok, f"|d psi| = {d_psi:.3g} rad, |d theta| = {d_theta:.3g} rad {what}; tolerance {tol:g} rad")


def _switch_checks(t, columns, ref: Reference) -> list[Check]:
    spec = ref.meta["models"][ref.model]
    if spec["command"] is None:
        return []
    u = columns[spec["command"]]
    slack = ref.meta["tolerances"]["switch_slack_s"]
    checks, start = [], 0
    for number, t_s in enumerate(ref.meta["checked"]["switch_times"], start=1):
        name = f"switch {number}"
        before, after = ref.command_around(t_s)
        changed = np.flatnonzero(np.abs(u[start:] - before) > 1e-9 * max(1.0, abs(before)))
        if not changed.size:
            checks.append(Check(name, False, f"{spec['command']} never changes from {before:g} after t = {t[start]:.6g} s; "
                                f"the closed form switches to {after:g} at {t_s:.10g} s"))
            continue
        k = start + int(changed[0])
        t_prev = t[k - 1] if k > 0 else -math.inf
        ok = t_prev < t_s + slack and t[k] >= t_s - slack and abs(u[k] - after) <= 1e-9 * max(1.0, abs(after))
        checks.append(Check(name, ok, f"{spec['command']} goes {u[k - 1] if k else before:g} -> {u[k]:g} between the samples "
                            f"{t_prev:.10g} and {t[k]:.10g} s; the closed form: {before:g} -> {after:g} at {t_s:.10g} s "
                            f"(late by {t[k] - t_s:.3g} s)"))
        start = k
    return checks


def compare(result: str | Path, ref: Reference) -> Report:
    """Every check of the module docstring for the result file against ``ref``."""
    result = Path(result)
    names, data = read_table(result)
    t = data[:, 0]
    report = Report(ref, result)
    spec = ref.meta["models"][ref.model]
    needed = list(ref.names[1:]) + [n for n in (*(spec["posture"] or ()), spec["command"], spec["phase"]) if n]
    columns = {signal: data[:, _column(names, signal, result, ref, needed)] for signal in dict.fromkeys(needed)}
    for j, signal in enumerate(ref.names[1:], start=1):
        report.checks.append(_band_check(signal, t, columns[signal], ref, j))
    report.checks.append(_coverage(t, ref))
    arrival = _arrival_check(t, columns, ref)
    if arrival is not None:
        report.checks.append(arrival)
    report.checks += _switch_checks(t, columns, ref)
    return report


def plot_failures(report: Report, out_dir: str | Path | None = None) -> list[Path]:
    """A picture per failing signal: the reference, its band and the result (outliers marked);
    ``<result stem>.<signal>.png`` in ``out_dir`` (default: beside the result)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir) if out_dir is not None else report.result.parent
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for check in report.checks:
        if check.passed or check.band is None:
            continue
        t_band, y_min, y_max, t, y, i_out, t_ref, y_ref = check.band
        fig, ax = plt.subplots(figsize=(8, 4))
        ax.fill_between(t_band, y_min, y_max, color="0.85", label="band (fmpy.util.validate_signal)")
        ax.plot(t_ref, y_ref, color="0.3", lw=1, label="reference")
        ax.plot(t, y, ".", ms=3, color="tab:blue", label="result")
        ax.plot(t[i_out], y[i_out], "x", color="tab:red", label="outside the band")
        ax.set_xlabel("time [s]")
        ax.set_ylabel(check.name)
        ax.set_title(f"{report.result.name}: {check.name} (case {report.reference.case}, {report.reference.model})")
        ax.legend(fontsize=8)
        path = out / f"{report.result.stem}.{check.name.replace('/', '_')}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        paths.append(path)
    return paths
