"""Problem files: one TOML file describes one posture-control problem of the paper.

The file has the sections of :data:`SCHEMA`; each key is declared once there, with its checker,
its default (or :data:`REQUIRED`), its unit and a one-line description. Adding a section later
(``[simulation]``, ``[plant_body]``) is one more entry in that table, one field of
:class:`Problem` and one line in :func:`_build` that puts the checked values into it (a second
body goes through :func:`make_body` with its own section name, so its errors say ``plant_body.M``).

    [body]                       # Fig. 1; the constants (2) follow from these
    M = 30.0                     # kg      mass of the body (trunk)
    L = 0.75                     # m       joint to the body's CM
    J_L = 5.0                    # kg m^2  body's inertia about its CM
    m = 25.0                     # kg      mass of the leg
    l = 0.8                      # m       joint to the leg's CM
    J_l = 4.5                    # kg m^2  leg's inertia about its CM

    [motion]
    P0 = 170.0                   # kg m^2/s  angular momentum (1), nonzero
    u_max = 5.0                  # rad/s     bound on u = d psi/dt (13)
    q0 = [0.0, 1.5707963267948966]    # [psi, theta] at t = 0, rad
    q_r = [0.0, 10.995574287564276]   # [psi_r, theta_r], rad (7*pi/2)

    [plant_motion]               # optional: the plant's own take-off momentum (mismatch studies)
    P0 = 178.5                   # kg m^2/s  default: motion.P0

    [flight]                     # optional
    v0 = [1.5, 1.8]              # m/s  initial velocity of the common CM

    [options]                    # optional
    target = "nearest"           # "nearest" | "modulo": which theta_r + 2 pi k to reach
    fold_margin = 0.0            # rad, Remark 1: singular line at |psi| = pi - fold_margin

Every error is a :class:`ProblemError` naming the field (``motion.u_max``), the value found and
what is allowed; the command line prints it as one line.
"""
from __future__ import annotations

import json
import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

from build_scripts.system import PairSetup
from controller import example
from controller.body import BODY_RANGE, Body, ParameterError
from controller.errors import FieldError
from controller.canonical import MOTION_RANGE

__all__ = [
    "Problem",
    "ProblemError",
    "Key",
    "Section",
    "SCHEMA",
    "REQUIRED",
    "MISSING",
    "load_problem",
    "parse_problem",
    "diver_problem",
    "solve_problem",
    "schema_markdown",
    "check_document",
    "problem_from_document",
    "make_body",
    "controller_field",
]


class ProblemError(FieldError):
    """A problem file (or problem value) that cannot be used.

    ``field`` is the dotted name in the file (``motion.u_max``) or ``FILE`` for the file itself,
    ``value`` the value found, ``allowed`` what would be accepted. ``source`` is the file it came
    from, if any. ``str(err)`` is the one line the command line prints.
    """

    def __init__(self, field: str, value: object, allowed: str, source: str | None = None):
        self.source = source
        super().__init__(field, value, allowed)

    def message(self) -> str:
        return f"`{self.field}` = {_show(self.value)}: {self.allowed}"  # the value as TOML spells it

    def with_source(self, source: str | None) -> "ProblemError":
        return ProblemError(self.field, self.value, self.allowed, source)

    @classmethod
    def from_parameter_error(
        cls, err: ParameterError, *, body_section: str = "body", source: str | None = None
    ) -> "ProblemError":
        """Map a ``controller.ParameterError`` (``P0``, ``q0[0]``, ``M``...) onto the file's names."""
        return cls(controller_field(err.field, body_section=body_section), err.value, err.allowed, source)


def _show(value: object) -> str:
    """A value as TOML would spell it: ``true``, ``"30"``, ``nan``, ``[4.0, 1.0]``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str) and type(value) is str:
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_show(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_show(v)}" for k, v in value.items()) + "}"
    return repr(value)


# --- checkers: (field, raw value) -> checked value, or ProblemError ------------------------------

Checker = Callable[[str, object], Any]


def _type_name(value: object) -> str:
    return {str: "a string", bool: "a boolean", list: "an array", dict: "a table"}.get(type(value), type(value).__name__)


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def number(allowed: str, ok: Callable[[float], bool]) -> Checker:
    """A finite TOML number (int or float, not a boolean) with ``ok(value)``; ``allowed`` says which."""

    def check(field: str, raw: object) -> float:
        if not _is_number(raw):
            raise ProblemError(field, raw, f"{allowed} (got {_type_name(raw)})")
        v = float(raw)
        if not math.isfinite(v) or not ok(v):
            raise ProblemError(field, raw, allowed)
        return v

    check.allowed = allowed
    return check


def pair(allowed: str, first: Checker, second: Checker) -> Checker:
    """A TOML array of exactly two numbers, each checked under the name ``field[i]``."""

    def check(field: str, raw: object) -> tuple[float, float]:
        if not isinstance(raw, list) or len(raw) != 2:
            got = f"an array of {len(raw)}" if isinstance(raw, list) else _type_name(raw)
            raise ProblemError(field, raw, f"{allowed} (got {got})")
        return (first(f"{field}[0]", raw[0]), second(f"{field}[1]", raw[1]))

    check.allowed = allowed
    return check


def choice(*options: str) -> Checker:
    allowed = "must be one of " + ", ".join(f'"{o}"' for o in options)

    def check(field: str, raw: object) -> str:
        if raw not in options or not isinstance(raw, str):
            raise ProblemError(field, raw, allowed)
        return raw

    check.allowed = allowed
    return check


def boolean(field: str, raw: object) -> bool:
    if not isinstance(raw, bool):
        raise ProblemError(field, raw, f"must be true or false (got {_type_name(raw)})")
    return raw


boolean.allowed = "must be true or false"


def natural(field: str, raw: object) -> int:
    if isinstance(raw, bool) or not isinstance(raw, int) or not 0 <= raw < 2**31:
        raise ProblemError(field, raw, "must be an integer in [0, 2^31)")
    return raw


natural.allowed = "must be an integer in [0, 2^31)"

positive = number("must be a finite number > 0", lambda v: v > 0.0)
#: the body's and the motion's values: the range the closed form is exact in (controller.body, controller.canonical)
in_body_range = number(f"must be a finite number in [{BODY_RANGE[0]:g}, {BODY_RANGE[1]:g}]",
                       lambda v: BODY_RANGE[0] <= v <= BODY_RANGE[1])
in_motion_range = number(f"must be a finite number in [{MOTION_RANGE[0]:g}, {MOTION_RANGE[1]:g}]",
                         lambda v: MOTION_RANGE[0] <= v <= MOTION_RANGE[1])
nonzero = number("must be a finite number other than 0", lambda v: v != 0.0)
momentum = number(f"must be a finite number with |P0| in [{MOTION_RANGE[0]:g}, {MOTION_RANGE[1]:g}]",
                  lambda v: MOTION_RANGE[0] <= abs(v) <= MOTION_RANGE[1])
finite = number("must be a finite number", lambda v: True)
#: |start_time| beyond this costs the arrival more than the law's 1e-9 rad: the controller's times
#: are doubles near start_time (measured on the diver at h = 0.01 s: arrival error 3.6e-15 rad at
#: 0 s, 1.2e-13 at 1e3 s, 2.0e-10 at 1e5 s, 1.1e-9 at 1e6 s, 5.3e-9 at 1e7 s)
START_TIME_LIMIT = 1e5
take_off_time = number(f"must be a finite number in [-{START_TIME_LIMIT:g}, {START_TIME_LIMIT:g}] (farther from 0 the "
                    "spacing of doubles costs the arrival more than 1e-9 rad)",
                    lambda v: abs(v) <= START_TIME_LIMIT)
relative_angle = number("must be a finite number in [-pi, pi]", lambda v: -math.pi <= v <= math.pi)
margin = number("must be a finite number >= 0 and < pi", lambda v: 0.0 <= v < math.pi)
posture = pair("must be an array [psi, theta] of two finite numbers with psi in [-pi, pi]", relative_angle, finite)
velocity = pair("must be an array [vx, vy] of two finite numbers", finite, finite)


# --- the schema ------------------------------------------------------------------------------------

class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


#: Marks a key without default: it must be in the file whenever its section is.
REQUIRED: Any = _Required()


class _Missing:
    def __repr__(self) -> str:
        return "(missing)"


#: The ``value`` of a ProblemError for a key or section that is not in the file.
MISSING: Any = _Missing()


class _Text(str):
    """A value quoted from the file as typed (shown without quotes)."""

    def __repr__(self) -> str:
        return str(self)


@dataclass(frozen=True)
class Key:
    """One key of a section: how to check it, its default, unit and meaning."""

    check: Checker
    default: Any = REQUIRED
    unit: str = ""
    doc: str = ""


@dataclass(frozen=True)
class Section:
    """One ``[section]``. A section that is not ``required`` may be left out of the file: its keys
    then take their defaults, or, if one of them has none, the whole section is ``None``."""

    keys: Mapping[str, Key]
    required: bool = True
    doc: str = ""


def _body_keys(what: str) -> dict[str, Key]:
    return {
        "M": Key(in_body_range, unit="kg", doc=f"mass of the {what}'s body (trunk)"),
        "L": Key(in_body_range, unit="m", doc="distance from the joint to the body's CM"),
        "J_L": Key(in_body_range, unit="kg m^2", doc="inertia of the body about its CM"),
        "m": Key(in_body_range, unit="kg", doc=f"mass of the {what}'s leg"),
        "l": Key(in_body_range, unit="m", doc="distance from the joint to the leg's CM"),
        "J_l": Key(in_body_range, unit="kg m^2", doc="inertia of the leg about its CM"),
    }


#: section -> key -> (checker, default, unit, description). The one place a key is declared.
SCHEMA: dict[str, Section] = {
    "body": Section(_body_keys("acrobat"), doc="the two links of Fig. 1; (2) gives M1, A1, M2, A2"),
    "motion": Section(
        {
            "P0": Key(momentum, unit="kg m^2/s", doc="angular momentum about the common CM (1); its sign sets the turning direction"),
            "u_max": Key(in_motion_range, unit="rad/s", doc="bound |u| <= u_max on the joint speed u = d psi/dt (13)"),
            "q0": Key(posture, unit="rad", doc="initial posture [psi0, theta0]: joint angle, body angle"),
            "q_r": Key(posture, unit="rad", doc="reference posture [psi_r, theta_r] to pass through at T"),
        },
        doc="the posture-control problem of section II",
    ),
    "flight": Section(
        {"v0": Key(velocity, default=(0.0, 0.0), unit="m/s", doc="initial velocity [vx, vy] of the common CM (not controllable; for the flight path)")},
        required=False,
        doc="the free flight of the common CM",
    ),
    "plant_body": Section(
        _body_keys("plant"),
        required=False,
        doc="optional: a different body for the plant FMU (model mismatch studies); default: [body]",
    ),
    "plant_motion": Section(
        {"P0": Key(momentum, unit="kg m^2/s", doc="the plant FMU's angular momentum (1) at take-off; the controller "
                   "keeps motion.P0")},
        required=False,
        doc="optional: a different take-off momentum for the plant FMU (model mismatch studies); default: [motion] P0",
    ),
    "simulation": Section(
        {
            "step": Key(positive, default=0.01, unit="s", doc="communication step h of the co-simulation"),
            "start_time": Key(take_off_time, default=0.0, unit="s", doc="start time (take-off)"),
            "stop_time": Key(
                number("must be a finite number > 0, or 0 for automatic", lambda v: v >= 0.0),
                default=0.0, unit="s",
                doc="stop time; 0: the closed-form T plus 25 % (at least T + 0.1 s)",
            ),
            "mode": Key(choice("schedule", "feedback"), default="schedule", doc="controller FMU mode: precomputed schedule or state feedback"),
            "master": Key(choice("event", "fixed"), default="event", doc="event: switches hit exactly; fixed: fixed-step baseline"),
        },
        required=False,
        doc="how acrobat simulate runs the two FMUs",
    ),
    "robustness": Section(
        {
            "margin": Key(number("must be a finite number in [0, 1)", lambda v: 0.0 <= v < 1.0), default=0.0,
                          doc="feedback mode: switching lines of a model 1 + margin times faster (docs/robustness); 0: the optimal law"),
            "settle": Key(boolean, default=False, doc="feedback mode: hold u = 0 at x1 = 0 until x2 = 0 (exact arrival under mismatch)"),
            "noise_std": Key(number("must be a finite number >= 0", lambda v: v >= 0.0), default=0.0, unit="rad",
                             doc="sensor noise on the measured psi and theta (at the controller's input)"),
            "noise_seed": Key(natural, default=0, doc="seed of the sensor noise (a function of seed and time: replayable)"),
            "noise_period": Key(number("must be a finite number >= 1e-9", lambda v: v >= 1e-9), default=1e-3, unit="s",
                                doc="sensor noise: independent values every noise_period, linear in between"),
        },
        required=False,
        doc="the controller FMU's robustness options and sensor noise",
    ),
    "options": Section(
        {
            "target": Key(
                choice("nearest", "modulo"),
                default="nearest",
                doc='"nearest": theta_r as given if reachable, else shifted by 2 pi k, smallest |k| in the turning direction; '
                '"modulo": theta_r modulo 2 pi, the k of least T',
            ),
            "fold_margin": Key(margin, default=0.0, unit="rad", doc="Remark 1: singular line at |psi| = pi - fold_margin instead of pi"),
        },
        required=False,
        doc="how the controller reads the target",
    ),
}


def schema_markdown(schema: Mapping[str, Section] = SCHEMA) -> str:
    """The file format as a Markdown table (pasted into docs/problem-files.md; a test keeps the two equal)."""
    rows = ["| key | unit | default | allowed | meaning |", "| --- | --- | --- | --- | --- |"]
    for name, section in schema.items():
        need = "required" if section.required else "optional"
        rows.append(f"| **[{name}]** | | | {need} section | {section.doc} |")
        for k, key in section.keys.items():
            default = "required" if key.default is REQUIRED else f"`{_show(key.default)}`"
            allowed = getattr(key.check, "allowed", "").removeprefix("must be ").replace("|", "\\|")
            doc = key.doc.replace("|", "\\|")
            rows.append(f"| `{k}` | {key.unit} | {default} | {allowed} | {doc} |")
    return "\n".join(rows)


# --- the record ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Problem(PairSetup):
    """One posture-control problem: the body, ``P0`` and ``u_max`` of (1), (13), the postures
    ``q0 = (psi0, theta0)``, ``q_r = (psi_r, theta_r)`` of (6), the CM's initial velocity ``v0``,
    and the controller's ``target`` rule and Remark 1 ``fold_margin`` (the fields of
    :class:`build_scripts.system.PairSetup`, the system of the pair made from them), and how to
    simulate it.

    Build it with :func:`load_problem` (checked) or :func:`diver_problem`.
    """

    #: ``[simulation]``: communication step, stop time (0: automatic) and master (start time and
    #: mode: PairSetup's)
    step: float = 0.01
    stop_time: float = 0.0
    master: str = "event"
    #: ``[plant_motion] P0``: the plant FMU's angular momentum when it differs from ``P0`` (the
    #: controller's), else None; :func:`acrobat.simulation.simulate_problem` gives it to the plant
    plant_P0: float | None = None


def diver_problem() -> Problem:
    """The paper's example (section III-B, :mod:`controller.example`): the diver, ``P0 = 170``,
    ``u_m = 5``, ``q0 = (0, pi/2)``, ``q_r = (0, 7 pi/2)``, ``V_X = 1.5``, ``V_Y = 1.8`` m/s."""
    return Problem(body=example.BODY, P0=example.P0, u_max=example.U_MAX, q0=example.Q0, q_r=example.Q_R,
                   v0=example.V0)


# --- reading ---------------------------------------------------------------------------------------

def load_problem(path: str | Path | None = None) -> Problem:
    """Read a problem file; ``None`` gives :func:`diver_problem`. Raises :class:`ProblemError`."""
    if path is None:
        return diver_problem()
    from .output import read_input_file  # regular files only, a size limit, a BOM accepted

    source = str(path)
    text = read_input_file(Path(path), "FILE")
    try:
        return parse_problem(text, source)
    except ProblemError as err:
        raise err.with_source(source) from None


def parse_problem(text: str, source: str = "<string>") -> Problem:
    """Check the text of a problem file against :data:`SCHEMA` and build the :class:`Problem`."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        duplicate = _find_duplicate(text)
        if duplicate is not None:
            raise duplicate from None
        raise ProblemError("FILE", source, f"is not valid TOML: {err}") from None
    except RecursionError:  # tomllib recurses per nesting level (5,000 nested arrays)
        raise ProblemError("FILE", source, "is not a problem file: values nested too deeply") from None
    try:
        return _build(check_document(doc))
    except RecursionError:  # a deeply nested value under a known key, shown in the message
        raise ProblemError("FILE", source, "is not a problem file: values nested too deeply") from None


def problem_from_document(doc: Mapping[str, Any]) -> Problem:
    """The :class:`Problem` of a parsed problem file (``tomllib``'s dict, or one built in code: a
    sweep's run), checked as :func:`parse_problem` checks the text."""
    try:
        return _build(check_document(doc))
    except RecursionError:
        raise ProblemError("FILE", "<document>", "is not a problem file: values nested too deeply") from None


def check_document(doc: Mapping[str, Any], schema: Mapping[str, Section] = SCHEMA) -> dict[str, Any]:
    """Parsed TOML -> ``{section: {key: checked value}}`` (or ``{section: None}``), by the schema."""
    sections = ", ".join(f"[{s}]" for s in schema)
    for name, table in doc.items():
        if name not in schema:
            raise ProblemError(name, table, f"unknown section; the sections are {sections}")
        if not isinstance(table, dict):
            raise ProblemError(name, table, f"keys belong inside a section; the sections are {sections}")
    values: dict[str, Any] = {}
    for name, section in schema.items():
        table = doc.get(name)
        if table is None:
            if section.required:
                raise ProblemError(name, MISSING, f"the section [{name}] is required ({section.doc})")
            if any(key.default is REQUIRED for key in section.keys.values()):
                values[name] = None
            else:
                values[name] = {k: key.default for k, key in section.keys.items()}
            continue
        for k, v in table.items():
            if k not in section.keys:
                known = ", ".join(section.keys)
                raise ProblemError(f"{name}.{k}", v, f"unknown key; [{name}] has {known}")
        checked = {}
        for k, key in section.keys.items():
            if k in table:
                try:
                    checked[k] = key.check(f"{name}.{k}", table[k])
                except ProblemError as err:
                    if not key.unit:
                        raise
                    head, got, tail = err.allowed.partition(" (got ")
                    raise ProblemError(err.field, err.value, f"{head} in {key.unit}{got}{tail}") from None
            elif key.default is REQUIRED:
                unit = f" ({key.unit})" if key.unit else ""
                raise ProblemError(f"{name}.{k}", MISSING, f"required{unit}: {key.doc}")
            else:
                checked[k] = key.default
        values[name] = checked
    return values


def make_body(table: Mapping[str, float], section: str) -> Body:
    """``controller.Body`` from a checked ``[body]`` table; the constants (2) must come out finite
    with ``M1 > A1`` (sizes near the float range overflow them)."""
    try:
        body = Body(**table)
        inertia = body.inertia
        constants = (inertia.M1, inertia.A1, inertia.M2, inertia.A2)
        ok = all(math.isfinite(c) for c in constants) and inertia.M1 > inertia.A1 and inertia.root > 0.0
    except ParameterError as err:
        raise ProblemError.from_parameter_error(err, body_section=section) from None
    except ArithmeticError:  # OverflowError from L**2 etc.
        ok = False
    if not ok:
        raise ProblemError(section, dict(table), "the inertia constants M1, A1, M2, A2 of (2) overflow; give physical sizes")
    return body


def _build(values: Mapping[str, Any]) -> Problem:
    body = make_body(values["body"], "body")
    motion, flight, options, sim = values["motion"], values["flight"], values["options"], values["simulation"]
    rob = values["robustness"]
    plant_body = make_body(values["plant_body"], "plant_body") if values["plant_body"] is not None else None
    plant_P0 = values["plant_motion"]["P0"] if values["plant_motion"] is not None else None
    if sim["stop_time"] != 0.0 and sim["stop_time"] <= sim["start_time"]:
        raise ProblemError("simulation.stop_time", sim["stop_time"], f"must be > simulation.start_time = {sim['start_time']!r} (or 0 for automatic)")
    return Problem(
        body=body,
        P0=motion["P0"],
        u_max=motion["u_max"],
        q0=motion["q0"],
        q_r=motion["q_r"],
        v0=flight["v0"],
        target=options["target"],
        fold_margin=options["fold_margin"],
        plant_body=plant_body,
        step=sim["step"],
        start_time=sim["start_time"],
        stop_time=sim["stop_time"],
        mode=sim["mode"],
        master=sim["master"],
        plant_P0=plant_P0,
        robust_margin=rob["margin"],
        robust_settle=rob["settle"],
        noise_std=rob["noise_std"],
        noise_seed=rob["noise_seed"],
        noise_period=rob["noise_period"],
    )


# --- duplicated keys: tomllib only says "Cannot overwrite a value" ---------------------------------

_HEADER = re.compile(r"^\s*\[\s*([^\[\]]+?)\s*\]\s*(#.*)?$")
_ASSIGN = re.compile(r"^\s*([A-Za-z0-9_\-.\"' ]+?)\s*=\s*(.*?)\s*$")


def _find_duplicate(text: str) -> ProblemError | None:
    """The first key or section defined twice, as a ProblemError, or None if there is none.

    A line scanner good enough for problem files (bare or quoted keys, ``[section]`` headers); it
    runs only after tomllib has rejected the text, to name the field tomllib's message leaves out.
    """
    seen: dict[str, int] = {}
    table = ""
    for lineno, line in enumerate(text.splitlines(), start=1):
        if line.lstrip().startswith("#") or line.lstrip().startswith("[["):
            continue
        header = _HEADER.match(line)
        if header:
            table = ".".join(part.strip().strip("\"'") for part in header.group(1).split("."))
            if table in seen:
                return ProblemError(table, _Text(f"[{table}]"), f"declared twice (lines {seen[table]} and {lineno}); each section may appear once")
            seen[table] = lineno
            continue
        assign = _ASSIGN.match(line)
        if assign:
            key = ".".join(part.strip().strip("\"'") for part in assign.group(1).split("."))
            full = f"{table}.{key}" if table else key
            value = assign.group(2).split("#", 1)[0].strip()
            if full in seen:
                return ProblemError(full, _Text(value), f"set twice (lines {seen[full]} and {lineno}); each key may appear once")
            seen[full] = lineno
    return None


# --- controller names -> file names ----------------------------------------------------------------

_OWNER = {k: s for s in ("motion", "options") for k in SCHEMA[s].keys}


def controller_field(name: str, *, body_section: str = "body") -> str:
    """``u_max`` -> ``motion.u_max``, ``q0[0]`` -> ``motion.q0[0]``, ``M`` -> ``body.M``; others unchanged."""
    root = re.split(r"[\[.(]", name, maxsplit=1)[0]
    if root in SCHEMA["body"].keys:
        return f"{body_section}.{name}"
    if root in _OWNER:
        return f"{_OWNER[root]}.{name}"
    return name


def solve_problem(problem: Problem):
    """``controller.solve`` on the problem; its ``ParameterError`` comes back as :class:`ProblemError`."""
    from controller import solve

    try:
        return solve(
            problem.body,
            problem.P0,
            problem.u_max,
            problem.q0,
            problem.q_r,
            target=problem.target,
            fold_margin=problem.fold_margin,
        )
    except ParameterError as err:
        raise ProblemError.from_parameter_error(err) from None
