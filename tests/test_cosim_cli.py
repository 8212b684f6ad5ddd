"""``python -m cosim``: the master's own command, and ``acrobat cosim`` as its alias.

Both are run as a user types them (a subprocess each) on the same SSP files, made from the small
test FMUs of tests/fmus/ (built with pythonfmu into tmp_path): the files they write are the same
byte for byte, their stdout is the same but for the wall time and the folder's name, their
refusals are the same line but for the program's name, and their exit statuses are the same.
"""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from test_reliability_doors import CLI_DOORS, bad_files
from test_reliability_doors import fmus  # noqa: F401  (fixture: the doors' test FMUs, built per module)

ROOT = Path(__file__).resolve().parents[1]


def command(which: str, *args):
    prefix = ["-m", "cosim"] if which == "cosim" else ["-m", "acrobat", "cosim"]
    return subprocess.run([sys.executable, *prefix, *map(str, args)], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)


def in_process(capsys, which: str, *args):
    """The command's ``main()`` (what the console script and ``python -m`` run) in this process, its
    stdout, stderr and exit status as a finished process's."""
    from acrobat.cli import main as acrobat_main
    from cosim.cli import main as cosim_main

    argv = [str(a) for a in args]
    capsys.readouterr()
    try:
        status = cosim_main(argv) if which == "cosim" else acrobat_main(["cosim", *argv])
    except SystemExit as stop:  # argparse's own refusals
        status = stop.code
    captured = capsys.readouterr()
    return subprocess.CompletedProcess(argv, status, captured.out, captured.err)


def masked(stdout: str, out: Path) -> str:
    """stdout without what differs by design: the wall time and the output folder."""
    return re.sub(r", [0-9.]+ s$", ", <wall> s", stdout.replace(str(out), "<out>"), flags=re.M)


def test_python_m_cosim_writes_what_the_acrobat_alias_writes(fmus, tmp_path):
    """The pulse system (schedule v = 1 on [0.3, 0.75) s into an integrator, 0.01 s grid): y(1) =
    0.45 up to rounding (both instants on the grid), and the two commands agree byte for byte."""
    from fmpy.util import read_csv

    good = bad_files(fmus, tmp_path)["good"]
    runs = {}
    for which in ("cosim", "acrobat"):
        out = tmp_path / f"out_{which}"
        res = command(which, good, "--out", out, "--step", "0.01")
        assert res.returncode == 0 and "error" not in res.stderr, (which, res.stderr)  # (a slow start may say the time to go)
        runs[which] = (res, out)
    (c_res, c_out), (a_res, a_out) = runs["cosim"], runs["acrobat"]
    for name in ("results.csv", "events.csv"):
        assert (c_out / name).read_bytes() == (a_out / name).read_bytes(), name
    c_sum, a_sum = (json.loads((o / "summary.json").read_text()) for o in (c_out, a_out))
    assert c_sum.pop("wall_time_s") >= 0.0 and a_sum.pop("wall_time_s") >= 0.0
    assert c_sum == a_sum and c_sum["status"] == "success" and c_sum["steps"] == 100
    assert masked(c_res.stdout, c_out) == masked(a_res.stdout, a_out)
    assert c_res.stdout.startswith("pulse: success: 101 rows up to t = 1.0 s, 100 steps, 0 rollbacks, ")
    # each command's folder lock is its own name (a cosim run and an acrobat run do not share a lock name)
    assert (c_out / ".cosim.lock").exists() and (a_out / ".acrobat.lock").exists()
    table = read_csv(c_out / "results.csv")
    assert len(table) == 101 and table["plant.y"][-1] == pytest.approx(0.45, abs=1e-12)  # rounding of 45 steps


def test_refusals_are_the_same_line_and_exit_status_2(fmus, tmp_path, capsys):
    """Every door of tests/test_reliability_doors.py on the command line, for both commands: exit 2, one
    line naming the field and what is allowed, nothing written, the same line from both. The first
    door through the real interpreters (``python -m cosim``, ``python -m acrobat cosim``), the others
    through the same ``main()`` in this process (a refusal starts no child process)."""
    files = bad_files(fmus, tmp_path)
    for k, (name, extra, field, allowed) in enumerate(CLI_DOORS):
        lines = {}
        for which, prog in (("cosim", "cosim"), ("acrobat", "acrobat cosim")):
            out = tmp_path / which / name.replace(" ", "_")
            if k == 0:
                res = command(which, files[name], "--out", out, *extra)
            else:
                res = in_process(capsys, which, files[name], "--out", out, *extra)
            assert res.returncode == 2 and "Traceback" not in res.stderr, (which, name, res.stderr)
            (line,) = res.stderr.strip().splitlines()
            assert line.startswith(f"{prog}: error: `{field}` = ") and allowed in line, (which, name, line)
            assert not out.exists(), (which, name)  # refused before anything ran or was written
            # the SSP's extraction folder is a fresh temporary one (its name random) for each run
            lines[which] = re.sub(r'"[^"]*/resources/', '"<tmp>/resources/', line.removeprefix(f"{prog}: "))
        assert lines["cosim"] == lines["acrobat"], name
    assert not (tmp_path / "slipped.txt").exists() and not (tmp_path.parent / "slipped.txt").exists()  # the '..' entry


def test_a_failed_run_is_exit_status_1_with_its_results_kept(fmus, tmp_path):
    """A wall-clock budget of 1 ns: the run stops after its first step (status 'timeout'), one line
    on stderr, exit status 1, the rows so far and summary.json written, for both commands."""
    good = bad_files(fmus, tmp_path)["good"]
    for which, prog in (("cosim", "cosim"), ("acrobat", "acrobat cosim")):
        out = tmp_path / which
        res = command(which, good, "--out", out, "--max-wall-time", "1e-9")
        assert res.returncode == 1, (which, res.stderr)
        (line,) = res.stderr.strip().splitlines()
        assert line.startswith(f"{prog}: error: RuntimeError: the co-simulation stopped: ") and "wall-clock budget max_wall_time = 1e-09 s used up at t = 0.01 s" in line
        assert json.loads((out / "summary.json").read_text())["status"] == "timeout"
        assert (out / "results.csv").read_text().startswith('"time"')


def test_cosim_and_its_command_import_no_application():
    """The layers: cosim (the master, its command line, its output folders) knows no acrobat."""
    code = ("import sys, cosim, cosim.cli, cosim.output; cosim.simulate, cosim.read_ssp, cosim.simulate_isolated; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('acrobat', 'controller', 'plant', 'fmu_src', 'build_scripts')))")
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and res.stdout.strip() == "[]", res.stderr


def test_cosim_errors_and_output_load_without_fmpy():
    """An application's command line may import cosim.output at start-up: that does not load fmpy."""
    code = "import sys, cosim, cosim.output, cosim.errors; print('fmpy' in sys.modules)"
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and res.stdout.strip() == "False", res.stderr
