"""Sweep files: one TOML file names a base problem and what varies, by the problem file's own keys.

    problem = "diver.toml"          # a problem file, relative to this file; or its sections inline
    [sweep]
    kind = "cosim"                  # or "closed_form"
    samples = 200                   # draws of the distributions (default 1)
    seed = 1
    [vary]                          # dotted problem-file keys; [i] picks an array element
    "plant_body.M" = { relative_normal = 0.05 }      # mean = the base value
    "motion.P0" = { uniform = [160.0, 180.0] }
    "motion.q0[1]" = { grid = [0.0, 3.14, 9] }       # grids and lists combine as a product
    "simulation.step" = [0.05, 0.01, 0.001]
    [[case]]                        # optional: named cases, one more factor of the product
    name = "leg CM 10 % out"
    "plant_body.l" = 0.88           # plain values of problem-file keys, applied together
    [[case]]
    name = "momentum 5 % up"
    "plant_motion.P0" = 178.5

The keys of ``[sweep]`` are declared once in :data:`SWEEP_SECTION` (the problem file's
:class:`~acrobat.problem.Key` records), the forms a ``[vary]`` value may take in :data:`VARY_FORMS`;
:func:`sweep_schema_markdown` renders both as the table of docs/sweeps.md (a test keeps them
equal). Every refusal is a :class:`~acrobat.problem.ProblemError` naming the key as the file spells
it (``sweep.samples``, ``vary."motion.q0[1]".grid``), the value and what is allowed.

A varied value is checked like the problem file's own value where that is possible before the
runs: every element of a list and of a grid, the bounds of a uniform and the mean of a normal.
A draw that falls outside the key's range (a normal's tail) is not an error of the file: that run
becomes a row with status ``bad-input`` and the problem file's one-line message.
"""
from __future__ import annotations

import copy
import hashlib
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from ..problem import (MISSING, SCHEMA, Key, ProblemError, Section, _show, boolean, check_document, choice, natural,
                       number, positive, problem_from_document)

__all__ = ["Axis", "Draw", "Case", "SweepSpec", "SWEEP_SECTION", "VARY_FORMS", "CASE_TABLE", "SCENARIO",
           "load_sweep", "parse_sweep", "sweep_schema_markdown", "MAX_RUNS"]

#: a sweep of more runs than this is refused (run ids are int64 and every run is a row in memory
#: at the merge only as columns; 10^9 rows of ~100 B are 100 GB of Parquet)
MAX_RUNS = 10**9

runs_count = number("must be a whole number in [1, 10^9]", lambda v: v == int(v) and 1 <= v <= MAX_RUNS)
chunk_count = number("must be a whole number >= 0 (0: chosen from the number of runs)",
                     lambda v: v == int(v) and 0 <= v <= MAX_RUNS)

#: ``[sweep]``: how the runs are made. The one place its keys are declared.
SWEEP_SECTION = Section(
    {
        "kind": Key(choice("cosim", "closed_form"), default="cosim",
                    doc='"cosim": the two FMUs under the event master, one co-simulation per run; "closed_form": '
                    "the law alone (controller.solve_batch), millions of states"),
        "samples": Key(runs_count, default=1, doc="draws of the distributions per point of the grids and lists"),
        "seed": Key(natural, default=0, doc="seed of the draws: run r's draws are a function of (seed, its sample index)"),
        "chunk": Key(chunk_count, default=0, doc="runs per task; 0: 50 (cosim) or 50,000 (closed_form), more "
                     "for sweeps over 10,000 chunks"),
        "max_wall_time": Key(positive, default=60.0, unit="s", doc="cosim: per-run wall-time limit (the run becomes a "
                             "row with status timeout)"),
        "isolated": Key(boolean, default=False, doc="cosim: each run in a child process (cosim.simulate_isolated: a "
                        "hung or crashing FMU is killed, its run a row); slower"),
    },
    required=False,
    doc="how the runs are made",
)


@dataclass(frozen=True)
class Form:
    """One form of a ``[vary]`` value: how it is written and what it gives."""

    example: str
    gives: str
    numeric: bool = True  # only for keys whose values are numbers


#: ``[vary]``: the forms of a varied key's value. ``list`` is a TOML array; the others a one-key table.
VARY_FORMS: dict[str, Form] = {
    "list": Form('[0.05, 0.01, 0.001]', "these values (any type the key takes); a factor of the product", numeric=False),
    "grid": Form("{ grid = [start, stop, count] }", "count values evenly from start to stop, both included "
                 "(numpy.linspace); a factor of the product"),
    "normal": Form("{ normal = [mean, std] }", "a draw per sample from N(mean, std^2)"),
    "uniform": Form("{ uniform = [low, high] }", "a draw per sample, uniform on [low, high)"),
    "relative_normal": Form("{ relative_normal = r }", "a draw per sample from N(base, (r |base|)^2); base: the "
                            "problem's value (plant_body.*: body.* when the problem has no [plant_body]; "
                            "plant_motion.P0: motion.P0)"),
    "relative_uniform": Form("{ relative_uniform = r }", "a draw per sample, uniform on [base - r |base|, base + r |base|)"),
}
DISTRIBUTIONS = ("normal", "uniform", "relative_normal", "relative_uniform")
#: ``[[case]]``: what one case table holds (besides its dotted problem-file keys)
CASE_TABLE = {
    "name": "a string, unique among the cases (default \"case i\", i from 0 in the file's order): the run's "
            "`scenario` column",
    '"section.key"': "a plain value of that problem-file key (an array for motion.q0 etc., or \"motion.q0[1]\" = "
                     "one element), checked as the problem file checks it; the case's keys are applied together",
}
#: the column of runs.parquet naming a run's case (``case`` is the closed form's case letter)
SCENARIO = "scenario"
#: a plant section that defaults to another: plant_body.* to body.*, plant_motion.P0 to motion.P0
PLANT_DEFAULTS = {"plant_body": "body", "plant_motion": "motion"}
#: problem-file keys holding a pair ``[a, b]``: ``key[0]`` and ``key[1]`` vary one element
PAIR_KEYS = {"motion.q0", "motion.q_r", "flight.v0"}
_VARY_KEY = re.compile(r"^([A-Za-z_]+)\.([A-Za-z_0-9]+)(?:\[(\d+)\])?$")


def sweep_schema_markdown() -> str:
    """The sweep file format as Markdown tables (docs/sweeps.md holds this text; a test keeps them equal)."""
    from ..problem import schema_markdown

    top = ["| key | allowed | meaning |", "| --- | --- | --- |",
           "| `problem` | a string: a problem file's path, relative to the sweep file | the base problem; or leave it "
           "out and write the problem's sections ([body], [motion], ...) in the sweep file |"]
    forms = ["| form | written | gives |", "| --- | --- | --- |"]
    for name, form in VARY_FORMS.items():
        gives = form.gives.replace("|", "\\|")
        forms.append(f"| {name} | `{form.example}` | {gives} |")
    keys = ", ".join(f"`{s}.{k}`" + ("[i]" if f"{s}.{k}" in PAIR_KEYS else "")
                     for s, sec in SCHEMA.items() for k in sec.keys)
    cases = ["| `[[case]]` key | allowed |", "| --- | --- |"]
    cases += [f"| `{k}` | {v.replace('|', chr(92) + '|')} |" for k, v in CASE_TABLE.items()]
    return "\n".join([*top, "", schema_markdown({"sweep": SWEEP_SECTION}), "", *forms, "", *cases, "",
                      f"Keys of `[vary]` and `[[case]]`: {keys}."])


@dataclass(frozen=True)
class Axis:
    """A list or grid: a factor of the product of runs."""

    name: str          # as written: "motion.q0[1]"
    values: tuple      # the checked values


@dataclass(frozen=True)
class Draw:
    """A distribution: one draw per sample, at column ``index`` of the sweep's draws."""

    name: str
    kind: str          # "normal" or "uniform" (relative forms are resolved around the base)
    a: float           # mean or low
    b: float           # std or high
    index: int


@dataclass(frozen=True)
class Case:
    """One ``[[case]]`` table: its name and its values (dotted key as written -> checked value)."""

    name: str
    values: dict


@dataclass(frozen=True)
class SweepSpec:
    """A checked sweep file: the base problem (as a parsed problem document), the axes and draws,
    and the ``[sweep]`` options. Picklable and plain: it goes to the workers as it is."""

    source: str
    base: dict                     # the problem document (tomllib's dict), every run starts from a copy
    kind: str = "cosim"
    samples: int = 1
    seed: int = 0
    chunk: int = 0
    max_wall_time: float = 60.0
    isolated: bool = False
    axes: tuple[Axis, ...] = ()
    draws: tuple[Draw, ...] = ()
    cases: tuple[Case, ...] = ()   # the [[case]] tables; () : no case factor
    names: tuple[str, ...] = ()    # every varied key: the cases' (first seen first), then [vary]'s (the runs' columns)
    digest: str = ""               # sha256 of what the runs depend on (a resume checks it)
    base_values: dict = field(default_factory=dict)  # name -> the base problem's value

    @property
    def combinations(self) -> int:
        return max(len(self.cases), 1) * math.prod(len(a.values) for a in self.axes)

    @property
    def columns(self) -> tuple[str, ...]:
        """The value columns of a row: ``scenario`` (with cases) and every varied key."""
        return ((SCENARIO,) if self.cases else ()) + self.names

    def case_named(self, name: str) -> Case:
        return next(c for c in self.cases if c.name == name)

    @property
    def runs(self) -> int:
        return self.combinations * self.samples

    @property
    def chunk_size(self) -> int:
        if self.chunk:
            return self.chunk
        base = 50 if self.kind == "cosim" else 50_000
        return max(base, -(-self.runs // 10_000))


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and check a sweep file (ProblemError naming the key on any refusal)."""
    from ..output import read_input_file

    path = Path(path)
    text = read_input_file(path, "SWEEPFILE", kind="a TOML sweep file")
    try:
        return parse_sweep(text, source=str(path), folder=path.parent)
    except ProblemError as err:
        raise err if err.source else err.with_source(str(path)) from None


def parse_sweep(text: str, source: str = "<string>", folder: Path = Path(".")) -> SweepSpec:
    """Check the text of a sweep file; a ``problem`` path is read relative to ``folder``."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ProblemError("SWEEPFILE", source, f"is not valid TOML: {err}") from None
    except RecursionError:
        raise ProblemError("SWEEPFILE", source, "is not a sweep file: values nested too deeply") from None
    known = ["problem", "sweep", "vary", "case", *SCHEMA]
    for name, value in doc.items():
        if name not in known:
            raise ProblemError(name, value, "unknown key; a sweep file has problem, [sweep], [vary], [[case]] and the "
                               "problem's sections (" + ", ".join(f"[{s}]" for s in SCHEMA) + ")")
    inline = {name: doc[name] for name in SCHEMA if name in doc}
    base, base_source = _base_problem(doc, inline, folder)
    options = _sweep_options(doc.get("sweep", {}))
    vary = doc.get("vary", MISSING)
    case_tables = doc.get("case", MISSING)
    if vary is MISSING and case_tables is MISSING:
        raise ProblemError("vary", MISSING, "the section [vary] (or [[case]] tables) is required: the problem-file keys "
                           'that vary, e.g. "motion.P0" = { uniform = [160.0, 180.0] }')
    if vary is MISSING:
        vary = {}
    elif not isinstance(vary, dict) or not vary:
        raise ProblemError("vary", vary, 'must be a table of at least one varied key, e.g. "simulation.step" = [0.01, 0.001]')
    checked_base = check_document(base)
    axes, draws, names, base_values = [], [], [], {}
    taken: dict[str, str] = {}  # what one name varies ("motion.q0[0]", "plant_body.M") -> that name
    cases = _cases(case_tables, base, checked_base, taken, names, base_values) if case_tables is not MISSING else ()
    for name, value in vary.items():
        section, key, index = _vary_key(name, value)
        if name in names:
            raise ProblemError(f'vary."{name}"', value, "is set by the [[case]] tables already; give each value once")
        _take(taken, name, section, key, index, f'vary."{name}"', value)
        base_value = _base_value(checked_base, section, key, index)
        base_values[name] = base_value
        field_name = f'vary."{name}"'
        if isinstance(value, list):
            if not value:
                raise ProblemError(field_name, value, "an empty list gives no runs; give at least one value")
            if len(value) > MAX_RUNS:
                raise ProblemError(field_name, f"a list of {len(value)}", f"at most {MAX_RUNS} values")
            values = tuple(_stored(name, _checked(base, section, key, index, v, f"{field_name}[{i}]")) for i, v in enumerate(value))
            axes.append(Axis(name, values))
        elif isinstance(value, dict):
            form = _form(field_name, value, section, key, index)
            arg = value[form]
            if form == "grid":
                axes.append(Axis(name, _grid(base, section, key, index, arg, f"{field_name}.grid")))
            else:
                draws.append(_draw(base, section, key, index, form, arg, base_value, f"{field_name}.{form}",
                                   name, len(draws)))
        else:
            raise ProblemError(field_name, value, "must be a list of values or a table with one of "
                               + ", ".join(f for f in VARY_FORMS if f != "list"))
        names.append(name)
    spec = SweepSpec(source=source, base=base, axes=tuple(axes), draws=tuple(draws), cases=cases, names=tuple(names),
                     base_values=base_values, **options)
    if spec.runs > MAX_RUNS:
        raise ProblemError("sweep.samples", spec.samples, f"gives {spec.runs} runs with the grids and lists; at most "
                           f"{MAX_RUNS}")
    if spec.kind == "closed_form":
        _check_closed_form(spec)
    what = {"base": base, "vary": vary, "kind": spec.kind, "samples": spec.samples, "seed": spec.seed,
            "chunk": spec.chunk_size, "max_wall_time": spec.max_wall_time, "isolated": spec.isolated}
    if cases:  # a sweep without cases keeps the digest it had before cases existed (its --resume)
        what["cases"] = [[c.name, c.values] for c in cases]
    digest = hashlib.sha256(json.dumps(what, sort_keys=True, default=repr).encode()).hexdigest()
    return _replace(spec, digest=digest)


def _take(taken: dict, name: str, section: str, key: str, index, field_name: str, value) -> None:
    """Record what ``name`` varies; refuse a value another name varies already."""
    whole = f"{section}.{key}"
    labels = [f"{whole}[0]", f"{whole}[1]"] if index is None and whole in PAIR_KEYS else [f"{whole}" if index is None else name]
    clash = next((taken[label] for label in labels if label in taken and taken[label] != name), None)
    if clash is not None:
        raise ProblemError(field_name, value, f'varies what "{clash}" varies already; give each value once (one '
                           "spelling in every case, and not also in [vary])")
    taken.update(dict.fromkeys(labels, name))


def _cases(tables, base: dict, checked_base, taken: dict, names: list, base_values: dict) -> tuple[Case, ...]:
    """The checked ``[[case]]`` tables; every key any case sets becomes a column (``names``), and
    a case that does not set it has the base value there."""
    if not isinstance(tables, list) or not tables or not all(isinstance(t, dict) for t in tables):
        raise ProblemError("case", tables, 'must be an array of tables: [[case]] blocks of name = "..." and '
                           'problem-file keys with plain values, e.g. "plant_body.l" = 0.88')
    if len(tables) > MAX_RUNS:
        raise ProblemError("case", f"{len(tables)} tables", f"at most {MAX_RUNS}")
    cases, seen = [], {}
    own: dict[str, str] = {}  # a case's own labels -> its key, so one case cannot give a value twice
    for i, table in enumerate(tables):
        where = f"case[{i}]"
        name = table.get("name", f"case {i}")
        if not isinstance(name, str) or type(name) is not str or not name.strip():
            raise ProblemError(f"{where}.name", name, "must be a non-empty string (the run's scenario column)")
        if name in seen:
            raise ProblemError(f"{where}.name", name, f"is the name of case[{seen[name]}] already; give each case its own")
        seen[name] = i
        doc = copy.deepcopy(base)
        values = {}
        own.clear()
        for dotted, value in table.items():
            if dotted == "name":
                continue
            field_name = f'{where}."{dotted}"'
            m = _VARY_KEY.match(dotted)
            if m is None:
                raise ProblemError(field_name, value, 'unknown key; a case has name and dotted problem-file keys such '
                                   'as "plant_body.M" or "motion.q0[1]"')
            section, key, index = _vary_key(dotted, value, field_name)
            if isinstance(value, dict):
                raise ProblemError(field_name, value, "a case gives plain values; lists, grids and distributions go in "
                                   "[vary]")
            _take(own, dotted, section, key, index, field_name, value)
            _take(taken, dotted, section, key, index, field_name, value)
            _checked(base, section, key, index, value, field_name)
            apply_value(doc, section, key, index, value)
            values[dotted] = _stored(dotted, value)
            if dotted not in names:
                names.append(dotted)
                base_values[dotted] = _base_value(checked_base, section, key, index)
        try:  # the case's values together (a plant body whose constants (2) overflow only with two of them)
            problem_from_document(doc)
        except ProblemError as err:
            raise ProblemError(where, {k: v for k, v in table.items()}, f"{err.field} {err.allowed}") from None
        cases.append(Case(name, values))
    return tuple(cases)


def case_value(spec: SweepSpec, case: Case, name: str):
    """A case's value of column ``name``: its own, or the base problem's."""
    return case.values.get(name, spec.base_values[name])


def _replace(spec: SweepSpec, **changes) -> SweepSpec:
    import dataclasses

    return dataclasses.replace(spec, **changes)


def _base_problem(doc: Mapping, inline: dict, folder: Path) -> tuple[dict, str]:
    from ..output import read_input_file

    problem = doc.get("problem", MISSING)
    if problem is MISSING:
        if not inline:
            raise ProblemError("problem", MISSING, 'required: a problem file (problem = "diver.toml", relative to the sweep '
                               "file) or the problem's sections ([body], [motion], ...) in the sweep file")
        problem_from_document(inline)  # the inline problem checked as a problem file is (its names)
        return copy.deepcopy(inline), "<inline>"
    if inline:
        raise ProblemError("problem", problem, "give a problem file or the problem's sections inline, not both "
                           f"(found [{next(iter(inline))}])")
    if not isinstance(problem, str) or type(problem) is not str:
        raise ProblemError("problem", problem, "must be a string: the path of a problem file, relative to the sweep file")
    path = folder / problem
    text = read_input_file(path, "problem")
    try:
        parsed = tomllib.loads(text)
        problem_from_document(parsed)
    except tomllib.TOMLDecodeError as err:
        raise ProblemError("FILE", str(path), f"is not valid TOML: {err}", source=str(path)) from None
    except ProblemError as err:
        raise err.with_source(str(path)) from None
    return parsed, str(path)


def _sweep_options(table) -> dict:
    if not isinstance(table, dict):
        raise ProblemError("sweep", table, "must be a section [sweep] (kind, samples, seed, chunk, max_wall_time, isolated)")
    checked = check_document({"sweep": table}, {"sweep": SWEEP_SECTION})["sweep"]
    return {"kind": checked["kind"], "samples": int(checked["samples"]), "seed": int(checked["seed"]),
            "chunk": int(checked["chunk"]), "max_wall_time": float(checked["max_wall_time"]),
            "isolated": bool(checked["isolated"])}


def _vary_key(name: str, value, field_name: str | None = None) -> tuple[str, str, int | None]:
    field_name = field_name or f'vary."{name}"'
    m = _VARY_KEY.match(name)
    if m is None:
        raise ProblemError(field_name, value, 'must be a dotted problem-file key such as "plant_body.M" or "motion.q0[1]"')
    section, key, index = m.group(1), m.group(2), m.group(3)
    if section not in SCHEMA:
        raise ProblemError(field_name, value, "unknown section " + section + "; the sections are "
                           + ", ".join(SCHEMA))
    if key not in SCHEMA[section].keys:
        raise ProblemError(field_name, value, f"unknown key {key}; [{section}] has " + ", ".join(SCHEMA[section].keys))
    if index is not None:
        if f"{section}.{key}" not in PAIR_KEYS:
            raise ProblemError(field_name, value, f"{section}.{key} is not an array; [i] picks an element of "
                               + ", ".join(sorted(PAIR_KEYS)))
        if int(index) > 1:
            raise ProblemError(field_name, value, f"{section}.{key} has two elements: [0] or [1]")
        return section, key, int(index)
    return section, key, None


def column_kind(name: str) -> str:
    """How a varied key's values are stored: "float", "int", "bool", "str" or "pair" (two floats)."""
    section, key, index = _vary_key(name, None)
    check = SCHEMA[section].keys[key].check
    if f"{section}.{key}" in PAIR_KEYS:
        return "float" if index is not None else "pair"
    if check is natural:
        return "int"
    if check is boolean:
        return "bool"
    if getattr(check, "allowed", "").startswith("must be one of"):
        return "str"
    return "float"


def _base_value(checked: Mapping, section: str, key: str, index: int | None):
    table = checked.get(section)
    if table is None and section in PLANT_DEFAULTS:  # the plant is the controller's body and P0 unless told otherwise
        table = checked[PLANT_DEFAULTS[section]]
    value = table[key] if table is not None else SCHEMA[section].keys[key].default
    if isinstance(value, tuple):
        value = list(value)
    return value[index] if index is not None else value


def apply_value(doc: dict, section: str, key: str, index: int | None, value) -> None:
    """Set one varied value in a problem document (its sections copied first by the caller)."""
    if section not in doc:  # a plant section starts as the controller's values it defaults to
        fallback = doc.get(PLANT_DEFAULTS.get(section), {})
        doc[section] = {k: copy.deepcopy(v) for k, v in fallback.items() if k in SCHEMA[section].keys}
    table = doc[section]
    if index is not None:
        pair = list(table.get(key, SCHEMA[section].keys[key].default))
        pair[index] = value
        table[key] = pair
    else:
        table[key] = value


def _checked(base: dict, section: str, key: str, index: int | None, value, field_name: str, what: str = ""):
    """``value`` checked as the problem file would check it in its place (the one line names the
    sweep's key; ``what`` says which value of a form it is)."""
    doc = {s: dict(t) if isinstance(t, dict) else t for s, t in base.items()}
    apply_value(doc, section, key, index, value)
    try:
        problem_from_document(doc)
    except ProblemError as err:
        raise ProblemError(field_name, value, f"{what}{err.field} {err.allowed}") from None
    return value


def _stored(name: str, value):
    """A checked list element as its column keeps it (the problem file reads 1 as 1.0)."""
    kind = column_kind(name)
    if kind == "float":
        return float(value)
    if kind == "pair":
        return (float(value[0]), float(value[1]))
    return value


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _numeric_key(field_name: str, value, section: str, key: str, index: int | None, form: str) -> None:
    check = SCHEMA[section].keys[key].check
    whole = f"{section}.{key}"
    if whole in PAIR_KEYS and index is None:
        raise ProblemError(field_name, value, f"{form} varies one number: pick an element, \"{whole}[0]\" or \"{whole}[1]\"")
    if check in (boolean, natural) or getattr(check, "allowed", "").startswith("must be one of"):
        raise ProblemError(field_name, value, f"{whole} is not a real number ({check.allowed.removeprefix('must be ')}); "
                           "give its values as a list")


def _form(field_name: str, value: dict, section: str, key: str, index: int | None) -> str:
    forms = [f for f in VARY_FORMS if f != "list"]
    unknown = [k for k in value if k not in forms]
    if unknown or len(value) != 1:
        shown = unknown[0] if unknown else ", ".join(value) or "{}"
        what = f"unknown form {shown}" if unknown else f"has {len(value)} forms ({shown})"
        raise ProblemError(field_name, value, f"{what}; give exactly one of " + ", ".join(forms))
    form = next(iter(value))
    _numeric_key(f"{field_name}.{form}", value[form], section, key, index, form)
    return form


def _numbers(field_name: str, arg, count: int, what: str) -> list[float]:
    if not isinstance(arg, list) or len(arg) != count or not all(_is_number(a) for a in arg):
        raise ProblemError(field_name, arg, f"must be {what}")
    if not all(math.isfinite(float(a)) for a in arg):
        raise ProblemError(field_name, arg, f"must be {what} (finite)")
    return [float(a) for a in arg]


def _grid(base, section, key, index, arg, field_name) -> tuple:
    import numpy as np

    if not (isinstance(arg, list) and len(arg) == 3 and all(_is_number(a) for a in arg)):
        raise ProblemError(field_name, arg, "must be [start, stop, count]: two numbers and a whole count >= 1")
    start, stop, count = arg
    if isinstance(count, float) and count != int(count) or not 1 <= count <= MAX_RUNS:
        raise ProblemError(field_name, arg, f"count = {_show(count)} must be a whole number in [1, {MAX_RUNS}]")
    if not (math.isfinite(float(start)) and math.isfinite(float(stop))):
        raise ProblemError(field_name, arg, "start and stop must be finite numbers")
    values = tuple(float(v) for v in np.linspace(float(start), float(stop), int(count)))
    for i, v in ((0, values[0]), (len(values) - 1, values[-1])):
        _checked(base, section, key, index, v, f"{field_name}[{'start' if i == 0 else 'stop'}]")
    if len(values) > 2 and not _interval_key(section, key):  # a range that is not an interval: each point
        for i, v in enumerate(values):
            _checked(base, section, key, index, v, f"{field_name}[point {i}]")
    return values


def _interval_key(section: str, key: str) -> bool:
    """Keys whose allowed values form an interval: a grid inside is checked by its two ends.
    ``motion.P0`` and ``plant_motion.P0`` (|P0| in a range: not an interval through 0) are checked
    point by point."""
    return f"{section}.{key}" not in ("motion.P0", "plant_motion.P0")


def _draw(base, section, key, index, form, arg, base_value, field_name, name, i) -> Draw:
    if form in ("relative_normal", "relative_uniform"):
        if not _is_number(arg) or not math.isfinite(float(arg)) or float(arg) < 0.0:
            raise ProblemError(field_name, arg, "must be a finite number >= 0 (the spread relative to the base value)")
        if not _is_number(base_value):
            raise ProblemError(field_name, arg, f"{section}.{key} has no number to vary around")
        r, b = float(arg), float(base_value)
        if form == "relative_normal":
            return Draw(name, "normal", b, r * abs(b), i)
        low, high = b - r * abs(b), b + r * abs(b)
        _checked(base, section, key, index, low, field_name, f"its low end {low!r} is out of range: ")
        _checked(base, section, key, index, high, field_name, f"its high end {high!r} is out of range: ")
        return Draw(name, "uniform", low, high, i)
    if form == "normal":
        mean, std = _numbers(field_name, arg, 2, "[mean, std]: two finite numbers, std >= 0")
        if std < 0.0:
            raise ProblemError(field_name, arg, "std must be >= 0")
        _checked(base, section, key, index, mean, f"{field_name}[mean]")
        return Draw(name, "normal", mean, std, i)
    low, high = _numbers(field_name, arg, 2, "[low, high]: two finite numbers, low <= high")
    if low > high:
        raise ProblemError(field_name, arg, "low must be <= high")
    _checked(base, section, key, index, low, f"{field_name}[low]")
    _checked(base, section, key, index, high, f"{field_name}[high]")
    return Draw(name, "uniform", low, high, i)


def _check_closed_form(spec: SweepSpec) -> None:
    """closed_form runs the law alone: a key that only the co-simulation reads is refused by name."""
    law = {"body", "motion", "options"}
    for name in spec.names:
        section = name.split(".", 1)[0]
        if section not in law:
            where = next((f'case[{i}]."{name}"' for i, c in enumerate(spec.cases) if name in c.values), f'vary."{name}"')
            raise ProblemError(where, "kind = \"closed_form\"",
                               f"the closed form reads only [body], [motion] and [options]; [{section}] is the "
                               'co-simulation\'s (use kind = "cosim")')
