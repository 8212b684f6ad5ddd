"""Bad input at the master's doors: system files (SSP) and FMU archives.

Every refusal is a :class:`cosim.ConfigurationError` raised before any FMU is instantiated, one
line "`field` = value: allowed" naming what to fix; through the command line (``acrobat cosim``)
it is that one line on stderr and exit status 2. Archives with absolute or ``..`` entries are
refused and nothing is written outside the extraction folder (fmpy's own ``extract`` refuses
absolute entries but lets ``zipfile`` rewrite ``..`` entries silently, measured below).

The bad files are made here from the small test FMUs of tests/fmus/ (built with pythonfmu into
tmp_path), each a copy of a good file with one thing broken.
"""
from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from cosim import AlgebraicLoopError, Component, ConfigurationError, Connection, System, read_ssp, simulate, write_ssp
from master_test_fmus import build_test_fmu

ROOT = Path(__file__).resolve().parents[1]
FMU_SRC = Path(__file__).resolve().parent / "fmus"
SCRIPTS = {"integrator": "cosim_test_integrator.py", "gain": "cosim_test_gain.py",
           "schedule": "cosim_test_schedule.py"}


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> dict[str, Path]:
    dest = tmp_path_factory.mktemp("door_fmus")
    return {key: build_test_fmu(FMU_SRC / script, dest=dest,
                                canGetAndSetFMUstate="true", canHandleVariableCommunicationStepSize="true")
            for key, script in SCRIPTS.items()}


def copy_zip(src: Path, dst: Path, rename=lambda n: n, extra=(), compression=zipfile.ZIP_DEFLATED) -> Path:
    """``src`` rewritten entry by entry: ``rename(name)`` -> new name or None (dropped), plus ``extra``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", compression) as zout:
        for name in zin.namelist():
            new = rename(name)
            if new is not None:
                zout.writestr(new, zin.read(name))
        for name, data in extra:
            zout.writestr(name, data)
    return dst


def refusal(call) -> ConfigurationError:
    with pytest.raises(ConfigurationError) as info:
        call()
    err = info.value
    assert "\n" not in str(err) and str(err).startswith(f"`{err.field}` = ")  # one line: field, value, allowed
    return err


def run_one(fmu: Path):
    return simulate(System([Component("g", fmu)]), stop_time=0.1, step_size=0.01)


def files_under(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


# ---------------------------------------------------------------------------------- FMU archives
def test_fmu_that_is_not_a_zip_or_is_truncated(fmus, tmp_path):
    text = tmp_path / "text.fmu"
    text.write_text("<fmiModelDescription/>")
    data = fmus["gain"].read_bytes()
    for path, content in ((tmp_path / "half.fmu", data[: len(data) // 2]), (tmp_path / "tail.fmu", data[:-22])):
        path.write_bytes(content)  # -22: the end-of-central-directory record is gone
    for path in (text, tmp_path / "half.fmu", tmp_path / "tail.fmu"):
        err = refusal(lambda: run_one(path))
        assert (err.field, err.value) == ("g.fmu_path", str(path))
        assert "zip archive" in err.allowed and "truncated" in err.allowed


def test_fmu_with_a_damaged_member(fmus, tmp_path):
    stored = copy_zip(fmus["gain"], tmp_path / "stored.fmu", compression=zipfile.ZIP_STORED)
    raw = stored.read_bytes()
    assert raw.count(b"lambda: self.k * self.u") == 1
    (tmp_path / "crc.fmu").write_bytes(raw.replace(b"lambda: self.k * self.u", b"lambda: self.k * self.v"))  # same size, wrong CRC
    err = refusal(lambda: run_one(tmp_path / "crc.fmu"))
    assert "resources/cosim_test_gain.py" in err.allowed and "CRC" in err.allowed
    assert run_one(stored).success  # the stored copy itself is fine


def test_fmu_with_a_damaged_central_directory(fmus, tmp_path):
    """'version needed to extract' = 7.1 in the first central directory record: zipfile raised
    NotImplementedError, which escaped as a bare exception (found by flipping bytes of an FMU)."""
    raw = bytearray(fmus["gain"].read_bytes())
    at = raw.index(b"PK\x01\x02") + 6
    raw[at:at + 2] = (71).to_bytes(2, "little")
    (tmp_path / "version.fmu").write_bytes(bytes(raw))
    err = refusal(lambda: run_one(tmp_path / "version.fmu"))
    assert "damaged zip archive (NotImplementedError: zip file version 7.1)" in err.allowed


def test_fmu_without_model_description(fmus, tmp_path):
    bad = copy_zip(fmus["gain"], tmp_path / "nomd.fmu", rename=lambda n: None if n == "modelDescription.xml" else n)
    err = refusal(lambda: run_one(bad))
    assert "no modelDescription.xml" in err.allowed


@pytest.mark.parametrize("platforms", [("win64",), ("darwin64",), ("darwin64", "win64")])
def test_fmu_for_another_platform_names_what_it_has_and_what_is_needed(fmus, tmp_path, platforms):
    """pythonfmu ships linux64 and win64; keep only the named platforms' binaries (a darwin64 copy
    made from the linux .so). Before this check fmpy raised a bare Exception 'Cannot find shared
    library' from inside the run, after extracting into a temporary folder that was never removed."""
    def rename(name):
        return None if name.startswith("binaries/") else name

    extra = []
    with zipfile.ZipFile(fmus["gain"]) as z:
        for p in platforms:
            extra.append((f"binaries/{p}/CosimTestGain.{'dll' if p == 'win64' else 'dylib'}",
                          z.read("binaries/linux64/CosimTestGain.so")))
    bad = copy_zip(fmus["gain"], tmp_path / "other.fmu", rename=rename, extra=extra)
    err = refusal(lambda: run_one(bad))
    assert "needs binaries/linux64/CosimTestGain.so" in err.allowed
    assert f"has binaries for {', '.join(platforms)};" in err.allowed


def test_fmu_with_a_malformed_or_foreign_model_description(fmus, tmp_path):
    md = zipfile.ZipFile(fmus["gain"]).read("modelDescription.xml").decode()
    for name, text, allowed in (
        ("cut", md[: len(md) // 2], "not a readable FMU"),
        ("fmi1", md.replace('fmiVersion="2.0"', 'fmiVersion="1.0"'), "fails fmpy's validation"),  # FMI 1.0 schema
    ):
        bad = copy_zip(fmus["gain"], tmp_path / f"{name}.fmu", rename=lambda n: None if n == "modelDescription.xml" else n,
                       extra=[("modelDescription.xml", text)])
        assert allowed in refusal(lambda: run_one(bad)).allowed


def test_bad_parameter_values_are_refused_before_any_fmu_is_instantiated(fmus, tmp_path, monkeypatch):
    """The faults FMU appends every call it gets (setup_experiment first) to COSIM_TEST_CALL_LOG:
    no file means no instance was created. Before the fix these refusals came from fmi2Set* inside
    the run, after every FMU had been instantiated."""
    faults = build_test_fmu(FMU_SRC / "cosim_test_faults.py", dest=tmp_path)
    log = tmp_path / "calls.log"
    monkeypatch.setenv("COSIM_TEST_CALL_LOG", str(log))
    for params, value, allowed in (({"t_fail": "soon"}, "f.t_fail = 'soon'", "Real needs a finite number"),
                                   ({"t_fail": float("inf")}, "f.t_fail = inf", "Real needs a finite number"),
                                   ({"y": 1.0}, "f.y", "only parameters and inputs can be set")):
        err = refusal(lambda: simulate(System([Component("f", faults, params)]), stop_time=1.0, step_size=0.1))
        assert (err.field, err.value) == ("f.parameters", value) and allowed in err.allowed
    assert not log.exists()
    r = simulate(System([Component("f", faults, {"t_fail": 2.0})]), stop_time=1.0, step_size=0.1)
    assert r.success and log.read_text().splitlines()[0] == "f setup_experiment"  # the log does work


def test_fmpy_extract_rewrites_dotdot_entries_inside_the_folder(fmus, tmp_path):
    """The reference behaviour the master's own check replaces (fmpy 0.3.32 on Python 3.11):
    fmpy.extract refuses an absolute entry, and passes '..' entries to zipfile, which strips the
    '..' parts: the file lands inside the folder under another name, with no word said."""
    from fmpy import extract

    slip = copy_zip(fmus["gain"], tmp_path / "slip.fmu", extra=[("../../slipped.txt", "x")])
    out = tmp_path / "a" / "b" / "unzip"
    out.mkdir(parents=True)
    extract(str(slip), str(out))
    assert (out / "slipped.txt").is_file() and not (tmp_path / "slipped.txt").exists()
    absolute = copy_zip(fmus["gain"], tmp_path / "abs.fmu", extra=[(str(tmp_path / "abs.txt"), "x")])
    with pytest.raises(Exception, match="leading slash"):
        extract(str(absolute), str(tmp_path / "unzip2"))


@pytest.mark.parametrize("entry, problem", [
    ("../../../slipped.txt", "'..' part"),
    ("resources/../../../../slipped.txt", "'..' part"),
    ("ABSOLUTE", "absolute path"),
    ("C:/slipped.txt", "drive or device letter"),
    ("resources\\..\\..\\slipped.txt", "backslash"),
])
def test_fmu_with_an_entry_outside_the_archive_is_refused_and_nothing_is_written(fmus, tmp_path, entry, problem):
    entry = str(tmp_path / "slipped.txt") if entry == "ABSOLUTE" else entry
    work = tmp_path / "deep" / "er" / "work"
    work.mkdir(parents=True)
    bad = copy_zip(fmus["gain"], work / "slip.fmu", extra=[(entry, "not for you")])
    before = files_under(tmp_path)
    err = refusal(lambda: run_one(bad))
    assert repr(entry) in err.allowed and problem in err.allowed
    assert files_under(tmp_path) == before  # refused before anything was extracted anywhere under tmp_path
    # the same archive inside an SSP, and the SSP itself with such an entry
    ssp = write_ssp(System([Component("g", fmus["gain"])]), work / "ok.ssp")
    bad_ssp = copy_zip(ssp, work / "slip.ssp", extra=[(entry, "not for you")])
    before = files_under(tmp_path)
    err = refusal(lambda: read_ssp(bad_ssp, extract_to=work / "x"))
    assert (err.field, err.value) == ("read_ssp.path", str(bad_ssp)) and problem in err.allowed
    assert files_under(tmp_path) == before


def test_a_good_fmu_extracts_into_a_fresh_folder_only(fmus, tmp_path, monkeypatch):
    """The master extracts with its own checked extraction into a new tempfile.mkdtemp folder
    (a fresh copy of the FMU, so no earlier extraction of the same file is reused)."""
    import shutil
    import tempfile

    fresh = shutil.copy(fmus["gain"], tmp_path / "fresh.fmu")
    temp = tmp_path / "temp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    r = run_one(Path(fresh))
    assert r.success and len(r.samples) == 11
    assert {p for p in files_under(tmp_path) if p.split("/")[0] != "temp"} == {"fresh.fmu"}  # nothing else written
    tops = {p.split("/")[0] for p in files_under(temp)}
    assert all(t.startswith("cosim_g_") for t in tops)  # only the master's extraction folder(s)


# ---------------------------------------------------------------------------------- system files
@pytest.fixture()
def good_ssp(fmus, tmp_path):
    system = System([Component("src", fmus["schedule"], {"t_on": 0.3}), Component("plant", fmus["integrator"])],
                    [Connection("src", "v", "plant", "u")], name="pulse")
    return write_ssp(system, tmp_path / "good.ssp", start_time=0.0, stop_time=1.0)


def ssd_variant(good: Path, out: Path, edit) -> Path:
    """``good`` with its SystemStructure.ssd replaced by ``edit(text)``."""
    text = zipfile.ZipFile(good).read("SystemStructure.ssd").decode()
    new = edit(text)
    assert new != text, "the edit did not apply"
    with zipfile.ZipFile(good) as zin, zipfile.ZipFile(out, "w") as zout:
        for name in zin.namelist():
            zout.writestr(name, new if name == "SystemStructure.ssd" else zin.read(name))
    return out


def test_ssp_malformed_xml_not_zip_or_without_ssd(good_ssp, tmp_path):
    cut = ssd_variant(good_ssp, tmp_path / "cut.ssp", lambda t: t[: len(t) // 2])
    err = refusal(lambda: read_ssp(cut, extract_to=tmp_path / "x"))
    assert err.field == "read_ssp.path" and "not a valid SSP 1.0 file" in err.allowed and "line" in err.allowed
    # well-formed XML that fails the SSP 1.0 schema: fmpy's message has several lines; ours has one
    schema = ssd_variant(good_ssp, tmp_path / "schema.ssp", lambda t: t.replace("<ssd:Elements>", "<ssd:Elementz>", 1)
                         .replace("</ssd:Elements>", "</ssd:Elementz>", 1))
    err = refusal(lambda: read_ssp(schema, extract_to=tmp_path / "z"))
    assert "Failed to validate SystemStructure.ssd: ERROR (line" in err.allowed
    garbage = ssd_variant(good_ssp, tmp_path / "garbage.ssp", lambda t: "garbage <<<")
    assert "not a valid SSP 1.0 file" in refusal(lambda: read_ssp(garbage, extract_to=tmp_path / "y")).allowed
    nossd = copy_zip(good_ssp, tmp_path / "nossd.ssp", rename=lambda n: None if n == "SystemStructure.ssd" else n)
    assert "no SystemStructure.ssd" in refusal(lambda: read_ssp(nossd)).allowed
    (tmp_path / "text.ssp").write_text("hello")
    assert "zip archive" in refusal(lambda: read_ssp(tmp_path / "text.ssp")).allowed
    assert "no such file" in refusal(lambda: read_ssp(tmp_path / "none.ssp")).allowed


def test_ssp_naming_a_missing_fmu(good_ssp, tmp_path):
    missing = copy_zip(good_ssp, tmp_path / "missing.ssp",
                       rename=lambda n: None if n == "resources/CosimTestIntegrator.fmu" else n)
    err = refusal(lambda: read_ssp(missing, extract_to=tmp_path / "x"))
    assert (err.field, err.value) == ("component plant.source", "resources/CosimTestIntegrator.fmu")
    assert "not in the archive" in err.allowed and "resources/CosimTestSchedule.fmu" in err.allowed
    outside = ssd_variant(good_ssp, tmp_path / "outside.ssp",
                          lambda t: t.replace('source="resources/CosimTestIntegrator.fmu"',
                                              'source="../CosimTestIntegrator.fmu"'))
    err = refusal(lambda: read_ssp(outside, extract_to=tmp_path / "y"))
    assert err.value == "../CosimTestIntegrator.fmu" and "'..' part" in err.allowed


def test_ssp_connection_to_an_unknown_variable_or_component(good_ssp, tmp_path):
    var = ssd_variant(good_ssp, tmp_path / "var.ssp", lambda t: t.replace('endConnector="u"', 'endConnector="uu"'))
    err = refusal(lambda: simulate(read_ssp(var, extract_to=tmp_path / "x"), stop_time=1.0, step_size=0.1))
    assert (err.field, err.value) == ("Connection", "plant.uu")
    assert "no such variable" in err.allowed and "y0, gain, u, y" in err.allowed
    comp = ssd_variant(good_ssp, tmp_path / "comp.ssp", lambda t: t.replace('endElement="plant"', 'endElement="plnt"'))
    err = refusal(lambda: read_ssp(comp, extract_to=tmp_path / "y"))
    assert err.field == "Connection" and "unknown component 'plnt'" in err.allowed and "src, plant" in err.allowed


def test_ssp_connection_between_mismatched_types(good_ssp, tmp_path):
    for output, kind in (("on", "Boolean"), ("level", "Integer")):
        bad = ssd_variant(good_ssp, tmp_path / f"{output}.ssp",
                          lambda t: t.replace('startConnector="v"', f'startConnector="{output}"'))
        err = refusal(lambda: simulate(read_ssp(bad, extract_to=tmp_path / output), stop_time=1.0, step_size=0.1))
        assert (err.field, err.value) == ("Connection", f"src.{output} -> plant.u")
        assert err.allowed == f"types differ ({kind} -> Real)"


def test_ssp_parameter_of_the_wrong_kind_or_name(good_ssp, tmp_path):
    bad = ssd_variant(good_ssp, tmp_path / "lit.ssp", lambda t: t.replace('value="0.3"', 'value="soon"'))
    err = refusal(lambda: read_ssp(bad, extract_to=tmp_path / "x"))
    assert (err.field, err.value, err.allowed) == ("src parameter t_on", "soon", "not a valid Real literal")
    bad = ssd_variant(good_ssp, tmp_path / "name.ssp", lambda t: t.replace('name="t_on"', 'name="t_onn"'))
    err = refusal(lambda: simulate(read_ssp(bad, extract_to=tmp_path / "y"), stop_time=1.0, step_size=0.1))
    assert (err.field, err.value) == ("src.parameters", "src.t_onn") and "t_on, t_off" in err.allowed


def test_ssp_with_an_algebraic_loop_names_it(fmus, tmp_path):
    loop = write_ssp(System([Component("g1", fmus["gain"]), Component("g2", fmus["gain"])],
                            [Connection("g1", "y", "g2", "u"), Connection("g2", "y", "g1", "u")]), tmp_path / "loop.ssp")
    with pytest.raises(AlgebraicLoopError) as info:
        simulate(read_ssp(loop, extract_to=tmp_path / "x"), stop_time=1.0, step_size=0.1)
    assert set(info.value.loop) == {"g1.y", "g2.u", "g2.y", "g1.u"}
    assert info.value.field == "connections" and "break it with a component" in info.value.allowed


# ---------------------------------------------------------------------------------- the command line
def acrobat(*args, env=None):
    return subprocess.run([sys.executable, "-m", "acrobat.cli", *map(str, args)], cwd=ROOT, capture_output=True,
                          text=True, timeout=120, env=env)


def bad_files(fmus, tmp_path) -> dict[str, Path]:
    """One broken SSP file per door (each from the good one), the name -> path."""
    good = write_ssp(System([Component("src", fmus["schedule"], {"t_on": 0.3}), Component("plant", fmus["integrator"])],
                            [Connection("src", "v", "plant", "u")], name="pulse"), tmp_path / "good.ssp", stop_time=1.0)
    files = {"good": good}
    (tmp_path / "text.ssp").write_text("hello")
    files["not a zip"] = tmp_path / "text.ssp"
    files["no such file"] = tmp_path / "none.ssp"
    files["malformed XML"] = ssd_variant(good, tmp_path / "cut.ssp", lambda t: t[: len(t) // 2])
    files["missing FMU"] = copy_zip(good, tmp_path / "missing.ssp",
                                    rename=lambda n: None if n == "resources/CosimTestIntegrator.fmu" else n)
    files["unknown variable"] = ssd_variant(good, tmp_path / "var.ssp",
                                            lambda t: t.replace('endConnector="u"', 'endConnector="uu"'))
    files["mismatched types"] = ssd_variant(good, tmp_path / "types.ssp",
                                            lambda t: t.replace('startConnector="v"', 'startConnector="on"'))
    files["'..' entry"] = copy_zip(good, tmp_path / "slip.ssp", extra=[("../../slipped.txt", "x")])
    files["algebraic loop"] = write_ssp(System([Component("g1", fmus["gain"]), Component("g2", fmus["gain"])],
                                               [Connection("g1", "y", "g2", "u"), Connection("g2", "y", "g1", "u")]),
                                        tmp_path / "loop.ssp", stop_time=1.0)
    win = copy_zip(fmus["gain"], tmp_path / "win.fmu", rename=lambda n: None if "linux64" in n else n)
    files["other platform"] = write_ssp(System([Component("g", win)]), tmp_path / "win.ssp", stop_time=1.0)
    files["no stop time"] = write_ssp(System([Component("g", fmus["gain"])]), tmp_path / "nostop.ssp")
    files["parameter on an output"] = ssd_variant(good, tmp_path / "output.ssp",
                                                  lambda t: t.replace('name="t_on"', 'name="v"'))
    return files


CLI_DOORS = [  # (file, extra args, the field named, a piece of what is allowed)
    ("no such file", (), "read_ssp.path", "no such file"),
    ("not a zip", (), "read_ssp.path", "zip archive"),
    ("malformed XML", (), "read_ssp.path", "not a valid SSP 1.0 file"),
    ("missing FMU", (), "component plant.source", "not in the archive"),
    ("unknown variable", (), "Connection", "no such variable"),
    ("mismatched types", (), "Connection", "types differ (Boolean -> Real)"),
    ("'..' entry", (), "read_ssp.path", "'..' part"),
    ("algebraic loop", (), "connections", "algebraic loop"),
    ("other platform", (), "g.fmu_path", "needs binaries/linux64/CosimTestGain.so; the FMU has binaries for win64"),
    ("no stop time", (), "--stop-time", "no DefaultExperiment stopTime"),
    ("parameter on an output", (), "src.parameters", "only parameters and inputs can be set"),
    ("good", ("--step", "0"), "--step", "> 0"),
    ("good", ("--stop-time", "nan"), "--stop-time", "finite"),
    ("good", ("--max-wall-time", "-1"), "--max-wall-time", "> 0"),
]


def test_the_good_file_runs_on_the_command_line(fmus, tmp_path):
    """The pulse: schedule v = 1 from t_on = 0.3 s to its default t_off = 0.75 s into the integrator:
    y(1) = 0.45 (both instants on the 0.01 grid, so the generic command, which declares no time
    events, gets the exact integral; rounding only)."""
    from fmpy.util import read_csv

    import os

    files = bad_files(fmus, tmp_path)
    temp = tmp_path / "temp"
    temp.mkdir()
    res = acrobat("cosim", files["good"], "--out", tmp_path / "run", env={**os.environ, "TMPDIR": str(temp)})
    assert res.returncode == 0, res.stderr
    assert list(temp.iterdir()) == []  # the SSP's and the FMUs' extraction folders are removed
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert {"status", "message", "steps", "rollbacks", "events", "wall_time_s"} <= set(summary)
    assert (summary["status"], summary["steps"], summary["stop_time"], summary["system"]) == ("success", 100, 1.0, "pulse")
    table = read_csv(tmp_path / "run" / "results.csv")
    assert len(table) == 101 and table["plant.y"][-1] == pytest.approx(0.45, abs=1e-12)
