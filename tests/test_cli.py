"""The command line as a user types it: ``acrobat solve``, problem files, bad input, the README
and the docs pages that show its output and schema.

Most tests run the installed ``acrobat`` script (``.venv/bin/acrobat``, put there by
``python3 dev.py test``) in a subprocess and read its stdout, stderr and exit status.
"""
from __future__ import annotations

import json
import time
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from acrobat.problem import (
    MISSING,
    REQUIRED,
    SCHEMA,
    Key,
    Problem,
    ProblemError,
    Section,
    check_document,
    diver_problem,
    load_problem,
    parse_problem,
    positive,
)
from fmu_fixtures import user_build

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
DIVER_TOML = (EXAMPLES / "diver.toml").read_text()
ACROBAT = Path(sys.executable).parent / "acrobat"  # the console script of `pip install -e .`


def acrobat(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([str(ACROBAT), *args], cwd=cwd, capture_output=True, text=True, timeout=120)


def solve_json(*args: str, cwd: Path = ROOT) -> dict:
    res = acrobat("solve", "--json", *args, cwd=cwd)
    assert res.returncode == 0, res.stderr
    assert res.stderr == ""
    return json.loads(res.stdout)


def test_the_acrobat_script_is_installed():
    assert ACROBAT.is_file(), f"{ACROBAT} missing: run `python3 dev.py test`, which installs the project"


# --- the paper's example, section III-B ---------------------------------------------------------

# Reference digits: the paper, section III-B, printed to 4 decimals: x(0) = (0, -3 pi),
# x1(t2) = -2.9694, x2(t2) = -4.7124, t2 = 0.5939 s, case B, T = 1.1878 s.
PAPER = {"t2": 0.5939, "T": 1.1878, "x1_t2": -2.9694, "x2_t2": -4.7124}


def test_diver_json_matches_the_paper():
    sol = solve_json()
    assert sol["case"] == "B"
    assert sol["k_shift"] == 0
    assert round(sol["T"], 4) == PAPER["T"]
    assert len(sol["switch_times"]) == 1
    assert round(sol["switch_times"][0], 4) == PAPER["t2"]
    x1, x2 = sol["switch_x"][0]
    assert round(x1, 4) == PAPER["x1_t2"]
    assert round(x2, 4) == PAPER["x2_t2"]
    psi, _theta = sol["switch_states"][0]
    assert round(psi, 4) == PAPER["x1_t2"]  # psi_r = 0, so psi = x1 (6)
    # x(0) = (0, theta0 - theta_r) = (0, -3 pi) exactly up to rounding (6)
    assert sol["x0"] == pytest.approx([0.0, -3 * math.pi], abs=1e-12)
    assert [a["u"] for a in sol["arcs"]] == [-5.0, 5.0]  # case B: -u_m, then +u_m on switching line II
    assert [a["phase"] for a in sol["arcs"]] == ["FIRST_ARC", "SECOND_ARC"]


def test_diver_table_prints_the_paper_digits():
    res = acrobat("solve")
    assert res.returncode == 0, res.stderr
    out = res.stdout
    assert "case B" in out
    assert "T = 1.1878 s" in out
    switch = next(line for line in out.splitlines() if line.strip().startswith("switch 1"))
    # t, psi, theta, x1, x2 of the switching point, as printed
    t, psi, _theta, x1, x2 = (float(v) for v in switch.split()[2:])
    assert (t, psi, x1, x2) == (0.5939, -2.9694, -2.9694, -4.7124)


def test_no_file_is_the_diver_file():
    assert acrobat("solve", "--json").stdout == acrobat("solve", "--json", "examples/diver.toml").stdout
    assert load_problem(None) == diver_problem() == load_problem(EXAMPLES / "diver.toml")


def test_python_m_acrobat_cli_from_elsewhere(tmp_path):
    res = subprocess.run([sys.executable, "-m", "acrobat.cli", "solve", "--json"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert round(json.loads(res.stdout)["T"], 4) == PAPER["T"]


@pytest.mark.parametrize("name", sorted(p.name for p in EXAMPLES.glob("*.toml")))
def test_examples_arrive_through_the_plant_flow(name):
    """Replay the printed arcs through the plant's exact flow of (3), an independent code path:
    it must pass through the switch states and reach q_target at T."""
    problem = load_problem(EXAMPLES / name)
    sol = solve_json(f"examples/{name}")
    arcs = sol["arcs"]
    assert arcs[0]["t_start"] == 0.0 and arcs[-1]["t_end"] == sol["T"]
    assert all(a["t_end"] == b["t_start"] for a, b in zip(arcs, arcs[1:]))
    assert [a["t_start"] for a in arcs[1:]] == sol["switch_times"]
    assert all(abs(a["u"]) in (0.0, problem.u_max) for a in arcs)  # bang-bang or singular (15), (38)

    from plant import flow

    q = np.array(problem.q0, dtype=float)
    for arc, q_switch in zip(arcs, sol["switch_states"] + [sol["q_target"]]):
        q = flow(q, arc["u"], arc["t_end"] - arc["t_start"], problem.body, problem.P0)
        # 1e-9 rad: both sides are closed forms; the only error is rounding over ~4 rad of travel
        np.testing.assert_allclose(q, q_switch, rtol=0, atol=1e-9)
    assert sol["q_target"][0] == problem.q_r[0]
    assert sol["q_target"][1] == pytest.approx(problem.q_r[1] + 2 * math.pi * sol["k_shift"], abs=1e-12)


def test_fold_margin_example_is_remark_1():
    sol = solve_json("examples/fold_margin.toml")
    assert sol["case"] == "B-singular"
    assert [a["phase"] for a in sol["arcs"]] == ["FIRST_ARC", "SINGULAR", "SECOND_ARC"]
    assert sol["switch_states"][0][0] == pytest.approx(-(math.pi - 0.5), abs=1e-12)  # singular line psi = -(pi - a)
    assert sol["T"] > 1.1878  # Remark 1 gives up optimality


# --- bad input: one line, field and value, exit status 2 ----------------------------------------

def set_key(text: str, key: str, value: str) -> str:
    new, n = re.subn(rf"(?m)^{re.escape(key)}\s*=.*$", f"{key} = {value}", text)
    assert n == 1, key
    return new


def drop_key(text: str, key: str) -> str:
    new, n = re.subn(rf"(?m)^{re.escape(key)}\s*=.*\n", "", text)
    assert n == 1, key
    return new


def after(text: str, anchor: str, line: str) -> str:
    assert anchor in text
    return text.replace(anchor, f"{anchor}\n{line}", 1)


def drop_section(text: str, name: str) -> str:
    new, n = re.subn(rf"(?ms)^\[{name}\].*?(?=^\[|\Z)", "", text)
    assert n == 1, name
    return new


# (id, edited problem text, field named, value shown)
BAD = [
    ("missing key", drop_key(DIVER_TOML, "u_max"), "motion.u_max", "(missing)"),
    ("missing section", drop_section(DIVER_TOML, "body"), "body", "(missing)"),
    ("unknown key", after(DIVER_TOML, "[motion]", "umax = 5.0"), "motion.umax", "5.0"),
    ("unknown section", DIVER_TOML + "\n[bogus]\nx = 1\n", "bogus", "{x = 1}"),
    ("key outside a section", "P0 = 170.0\n" + DIVER_TOML, "P0", "170.0"),
    ("duplicated key", after(DIVER_TOML, "[motion]", "u_max = 3.0"), "motion.u_max", "5.0"),  # the later one
    ("duplicated section", DIVER_TOML + "\n[motion]\nP0 = 1.0\n", "motion", "[motion]"),
    ("string for a number", set_key(DIVER_TOML, "M", '"30"'), "body.M", '"30"'),
    ("boolean for a number", set_key(DIVER_TOML, "J_L", "true"), "body.J_L", "true"),
    ("array for a number", set_key(DIVER_TOML, "P0", "[170.0]"), "motion.P0", "[170.0]"),
    ("nan", set_key(DIVER_TOML, "P0", "nan"), "motion.P0", "nan"),
    ("inf", set_key(DIVER_TOML, "u_max", "inf"), "motion.u_max", "inf"),
    ("-inf length", set_key(DIVER_TOML, "L", "-inf"), "body.L", "-inf"),
    ("negative mass", set_key(DIVER_TOML, "m", "-25.0"), "body.m", "-25.0"),
    ("zero length", set_key(DIVER_TOML, "l", "0"), "body.l", "0"),
    ("zero inertia", set_key(DIVER_TOML, "J_l", "0.0"), "body.J_l", "0.0"),
    ("P0 zero", set_key(DIVER_TOML, "P0", "0.0"), "motion.P0", "0.0"),
    ("u_max zero", set_key(DIVER_TOML, "u_max", "0"), "motion.u_max", "0"),
    ("u_max negative", set_key(DIVER_TOML, "u_max", "-5.0"), "motion.u_max", "-5.0"),
    ("psi0 above pi", set_key(DIVER_TOML, "q0", "[3.5, 1.0]"), "motion.q0[0]", "3.5"),
    ("psi_r below -pi", set_key(DIVER_TOML, "q_r", "[-4.0, 1.0]"), "motion.q_r[0]", "-4.0"),
    ("theta not a number", set_key(DIVER_TOML, "q0", '[0.0, "up"]'), "motion.q0[1]", '"up"'),
    ("posture of one angle", set_key(DIVER_TOML, "q0", "[0.0]"), "motion.q0", "[0.0]"),
    ("posture not an array", set_key(DIVER_TOML, "q_r", "3.0"), "motion.q_r", "3.0"),
    ("velocity nan", set_key(DIVER_TOML, "v0", "[nan, 1.8]"), "flight.v0[0]", "nan"),
    ("unknown target", set_key(DIVER_TOML, "target", '"closest"'), "options.target", '"closest"'),
    ("negative fold margin", set_key(DIVER_TOML, "fold_margin", "-0.1"), "options.fold_margin", "-0.1"),
    ("fold margin of pi", set_key(DIVER_TOML, "fold_margin", "3.5"), "options.fold_margin", "3.5"),
    # in [-pi, pi], but beyond the fold line pi - 0.5: found by controller.solve, named in file terms
    ("psi0 past the fold line", set_key(set_key(DIVER_TOML, "fold_margin", "0.5"), "q0", "[3.0, 1.0]"),
     "motion.q0[0]", "3.0"),
    ("TOML syntax error", set_key(DIVER_TOML, "M", "30 kg"), "FILE", '"problem.toml"'),
]


def assert_one_line_error(res: subprocess.CompletedProcess, field: str, value: str) -> str:
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    assert res.stdout == ""
    assert "Traceback" not in res.stderr
    lines = res.stderr.splitlines()
    assert len(lines) == 1, res.stderr
    line = lines[0]
    assert line.startswith("acrobat solve: error: "), line
    assert f"`{field}` = {value}: " in line, line
    assert len(line.split(f"`{field}` = {value}: ", 1)[1]) > 10, line  # says what is allowed
    return line


@pytest.mark.parametrize(("text", "field", "value"), [c[1:] for c in BAD], ids=[c[0] for c in BAD])
def test_bad_problem_file_is_one_line_and_status_2(tmp_path, text, field, value):
    (tmp_path / "problem.toml").write_text(text)
    line = assert_one_line_error(acrobat("solve", "problem.toml", cwd=tmp_path), field, value)
    if field != "FILE":
        assert line.startswith("acrobat solve: error: problem.toml: "), line  # names the file too


def test_missing_file(tmp_path):
    assert_one_line_error(acrobat("solve", "nope.toml", cwd=tmp_path), "FILE", '"nope.toml"')


def test_directory_for_a_file(tmp_path):
    assert_one_line_error(acrobat("solve", ".", cwd=tmp_path), "FILE", '"."')


def test_debug_adds_the_traceback(tmp_path):
    (tmp_path / "problem.toml").write_text(set_key(DIVER_TOML, "u_max", "-5.0"))
    plain = acrobat("solve", "problem.toml", cwd=tmp_path)
    debug = acrobat("solve", "problem.toml", "--debug", cwd=tmp_path)
    assert debug.returncode == 2
    assert "Traceback (most recent call last)" in debug.stderr
    assert "ProblemError" in debug.stderr
    assert debug.stderr.splitlines()[-1] == plain.stderr.strip()  # the same one line, last


def test_usage_errors_are_status_2():
    res = acrobat()
    assert res.returncode == 2 and "usage: acrobat" in res.stderr
    res = acrobat("solve", "--frobnicate")
    assert res.returncode == 2 and "--frobnicate" in res.stderr


def test_every_door_refuses_with_one_field_error_each_spelling_its_line():
    """One base (controller.errors.FieldError: field, value, allowed) under the model's, the problem
    file's and compare's refusals; each line is the one its door has always printed."""
    from acrobat.compare import CompareError
    from controller import ParameterError
    from controller.errors import FieldError

    cases = [(ParameterError("P0", float("nan"), "must be a finite number"), "P0", "`P0` = nan: must be a finite number"),
             (ProblemError("motion.q0", [0.0, True], "two numbers"), "motion.q0", "`motion.q0` = [0.0, true]: two numbers"),
             (ProblemError("FILE", "x.toml", "no such file"), "FILE", '`FILE` = "x.toml": no such file'),
             (CompareError("r.csv", "line 3", "not a number"), "r.csv", "r.csv: line 3: not a number")]
    for err, field, line in cases:
        assert isinstance(err, FieldError) and isinstance(err, ValueError)
        assert (err.field, str(err)) == (field, line)


def test_build_writes_the_two_fmus_and_the_system_file():
    import zipfile
    import xml.etree.ElementTree as ET

    res, tmp_path = user_build()  # `acrobat build --out build/fmus` in a user's folder, once per run
    assert res.returncode == 0, res.stderr
    names = ["AcrobatController", "AcrobatPlant"]  # the FMI 2.0 pair the SSP couples
    assert res.stdout.splitlines() == [f"{n}: build/fmus/{n}.fmu" for n in (*names, "AcrobatPlant3")] + [
        "acrobat (SSP system): build/fmus/acrobat.ssp", "cross-check references: build/fmus/cross-check"]
    tmp_path = tmp_path / "build"
    with zipfile.ZipFile(tmp_path / "fmus" / "acrobat.ssp") as ssp:
        assert set(ssp.namelist()) == {"SystemStructure.ssd", *(f"resources/{n}.fmu" for n in names)}
    for n, version in (("AcrobatController", "2.0"), ("AcrobatPlant", "2.0"), ("AcrobatPlant3", "3.0")):
        with zipfile.ZipFile(tmp_path / "fmus" / f"{n}.fmu") as fmu:
            md = ET.fromstring(fmu.read("modelDescription.xml"))
        assert (md.get("fmiVersion"), md.get("modelName")) == (version, n.rstrip("3"))
        assert md.find("CoSimulation") is not None


def test_build_into_a_file_is_bad_input_checked_before_the_build(tmp_path):
    (tmp_path / "taken").write_text("")
    for out, text in (("taken/fmus", "is under taken, which is a file"), ("taken", "is a file")):
        t0 = time.perf_counter()
        res = acrobat("build", "--out", out, cwd=tmp_path)
        assert res.returncode == 2 and time.perf_counter() - t0 < 20  # refused before building (a build takes longer)
        assert len(res.stderr.splitlines()) == 1 and "Traceback" not in res.stderr
        assert res.stderr.startswith(f'acrobat build: error: `--out` = "{out}": {text}')
    assert (tmp_path / "taken").read_text() == ""


def test_help_lists_the_subcommands():
    res = acrobat("--help")
    assert res.returncode == 0
    assert "solve" in res.stdout and "build" in res.stdout and "compare" in res.stdout


# --- the loader in-process: schema, extension, fuzzing ------------------------------------------

def test_optional_sections_take_their_defaults():
    text = drop_section(drop_section(DIVER_TOML, "flight"), "options")
    p = parse_problem(text)
    assert (p.v0, p.target, p.fold_margin) == ((0.0, 0.0), "nearest", 0.0)
    assert p.body == diver_problem().body and p.q_r == diver_problem().q_r


def test_problem_is_frozen():
    with pytest.raises(AttributeError):
        diver_problem().P0 = 1.0  # type: ignore[misc]


def test_schema_extends_by_one_entry():
    """A later section is one entry: an optional [plant_body] with required keys is None when
    absent and checked like [body] when present (the pattern the mismatch studies will use)."""
    schema = dict(SCHEMA, plant_body=Section(SCHEMA["body"].keys, required=False))
    doc = parse_toml(DIVER_TOML)
    assert check_document(doc, schema)["plant_body"] is None
    doc["plant_body"] = dict(doc["body"], M=31.0)
    assert check_document(doc, schema)["plant_body"]["M"] == 31.0
    del doc["plant_body"]["J_l"]
    with pytest.raises(ProblemError) as err:
        check_document(doc, schema)
    assert (err.value.field, err.value.value) == ("plant_body.J_l", MISSING)
    step = Section({"step": Key(positive, default=1e-3, unit="s")}, required=False)
    assert check_document(parse_toml(DIVER_TOML), dict(SCHEMA, simulation=step))["simulation"] == {"step": 1e-3}
    assert REQUIRED is SCHEMA["motion"].keys["P0"].default


def parse_toml(text: str) -> dict:
    import tomllib

    return tomllib.loads(text)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return str(v)


VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-10**6, 10**6),
    st.booleans(),
    st.text(alphabet="abc01 ", max_size=4),
    st.lists(st.floats(-10, 10), max_size=3),
)
KEYS = [(s, k) for s, sec in SCHEMA.items() for k in sec.keys]


@given(where=st.sampled_from(KEYS), value=VALUES)
def test_any_value_gives_a_problem_or_a_problem_error_naming_it(where, value):
    section, key = where
    doc = parse_toml(DIVER_TOML)
    if section not in doc:  # an optional section the diver file leaves out: start from valid values
        doc[section] = dict(doc["body"]) if section == "plant_body" else {}
    doc[section][key] = value
    text = "\n".join(
        f"[{s}]\n" + "\n".join(f"{k} = {_toml_value(v)}" for k, v in table.items()) for s, table in doc.items()
    )
    try:
        p = parse_problem(text)
    except ProblemError as err:
        # the key itself, or (for sizes whose constants (2) overflow) its whole section
        assert err.field.split("[")[0] in (f"{section}.{key}", section), err.field
        assert str(err).startswith(f"`{err.field}` = ")
    else:
        assert isinstance(p, Problem)
        if section == "plant_body":
            got = getattr(p.plant_body, key)
        elif section == "plant_motion":
            got = p.plant_P0
        elif section == "simulation":
            got = getattr(p, key)
        elif section == "robustness":
            got = getattr(p, {"margin": "robust_margin", "settle": "robust_settle"}.get(key, key))
        else:
            got = {"P0": p.P0, "u_max": p.u_max, "q0": p.q0, "q_r": p.q_r, "v0": p.v0, "target": p.target,
                   "fold_margin": p.fold_margin}.get(key, getattr(p.body, key, None))
        expected = tuple(float(x) for x in value) if isinstance(value, list) else value
        assert got == expected


# --- the README and docs/ show real output and every key ----------------------------------------

README = (ROOT / "README.md").read_text()
PROBLEM_FILES = (ROOT / "docs" / "problem-files.md").read_text()  # the schema's reference page
PYTHON_API = (ROOT / "docs" / "python-api.md").read_text()


def test_readme_shows_the_real_solve_output():
    block = re.search(r"<!-- acrobat solve output -->\n```text\n(.*?)```", README, re.S)
    assert block, "README lost its pasted `acrobat solve` output"
    res = acrobat("solve")
    assert res.returncode == 0
    assert block.group(1) == res.stdout


def test_problem_files_page_table_is_the_schema():
    from acrobat.problem import schema_markdown

    assert schema_markdown() in PROBLEM_FILES, "regenerate the table: python -c 'from acrobat.problem import schema_markdown; print(schema_markdown())'"


def test_readme_bad_input_example_is_real(tmp_path):
    block = re.search(r"<!-- bad input example: .*? -->\n```text\n\$ acrobat solve bad.toml\n(.*?)\n\$ echo \$\?\n(\d+)\n```", README, re.S)
    assert block, "README lost its bad-input example"
    (tmp_path / "bad.toml").write_text(set_key(DIVER_TOML, "u_max", "-5.0"))
    res = acrobat("solve", "bad.toml", cwd=tmp_path)
    assert (res.stderr.strip(), res.returncode) == (block.group(1), int(block.group(2)))


def test_problem_files_page_shows_the_real_diver_file():
    assert f"```toml\n{DIVER_TOML}```" in PROBLEM_FILES


def test_problem_files_page_documents_every_key():
    for section, sec in SCHEMA.items():
        assert f"[{section}]" in PROBLEM_FILES, section
        for key in sec.keys:
            assert f"`{key}`" in PROBLEM_FILES, f"{section}.{key}"


def test_python_api_page_example_runs():
    code = re.search(r"<!-- python api -->\n```python\n(.*?)```", PYTHON_API, re.S)
    assert code, "docs/python-api.md lost its example"
    res = subprocess.run([sys.executable, "-c", code.group(1)], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "B 1.1878" in res.stdout


def test_readme_links_every_docs_page():
    """The README is the front door: every page of docs/ is reachable from it."""
    pages = sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "docs").glob("*.md"))
    assert pages, "docs/ has no pages"
    assert [p for p in pages if f"]({p})" not in README] == []


def test_readme_stays_a_front_door():
    """What a newcomer reads in the first minutes; the reference lives in docs/ (about 8 kB)."""
    assert len(README.encode()) <= 9000, f"README is {len(README.encode())} bytes: move reference to docs/"


def test_readme_opens_with_the_two_commands():
    head = README[:1500]
    assert "python3 dev.py run" in head and "python3 dev.py test" in head
    assert (ROOT / ".ci" / "run").read_text().strip().endswith("exec python3 dev.py test")
