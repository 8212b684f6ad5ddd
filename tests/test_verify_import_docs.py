"""docs/verify-import.md: its worked examples (fmpy, libcosim, ecos, our master) run as written and pass ``acrobat compare``.

Each ``<!-- worked example: NAME -->`` is followed by a ``sh`` block; the test runs it with bash in
a folder where ``acrobat build --out build/fmus`` was run (the venv's ``python``, ``fmpy`` and
``acrobat`` first on PATH), and every ``acrobat compare`` in it must print ``passed`` (exit 0).
The reference is the cross-check case (closed form) the block names. Nothing skips.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from build_scripts.cross_check import CASES
from fmu_fixtures import user_build

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "verify-import.md"
BIN = Path(sys.executable).parent


def worked_examples() -> dict[str, str]:
    text = DOC.read_text()
    return dict(re.findall(r"<!-- worked example: (\w+) -->\n```sh\n(.*?)```", text, flags=re.S))


@pytest.fixture(scope="module")
def build_folder(tmp_path_factory) -> Path:
    """A user's folder after ``acrobat build --out build/fmus``: the command runs once per test run,
    each worker's examples run in a copy of its folder of their own (they write their results there)."""
    done, shared = user_build()
    assert done.returncode == 0, done.stderr
    folder = tmp_path_factory.mktemp("user") / "work"
    shutil.copytree(shared, folder)
    return folder


def test_the_page_has_the_four_worked_examples():
    assert set(worked_examples()) == {"fmpy", "libcosim", "ecos", "master"}


def test_the_page_lists_every_case():
    text = DOC.read_text()
    listed = re.findall(r"^\| `(\w+)` \|", text, flags=re.M)
    assert listed[: len(CASES)] == list(CASES)


@pytest.mark.parametrize("name", ["fmpy", "libcosim", "ecos", "master"])
def test_worked_example_runs_and_passes(name, build_folder):
    script = worked_examples()[name]
    env = {"PATH": f"{BIN}:/usr/bin:/bin", "PYTHONPATH": str(ROOT), "HOME": os.environ.get("HOME", "/tmp"),
           "MPLBACKEND": "Agg"}
    done = subprocess.run(["bash", "-e", "-c", script], cwd=build_folder, capture_output=True, text=True, env=env,
                          timeout=600)
    print(done.stdout)
    assert done.returncode == 0, f"{name}:\n{done.stdout}\n{done.stderr[-3000:]}"
    compares = len(re.findall(r"^acrobat compare ", script, flags=re.M))
    assert done.stdout.count("\npassed: ") == compares, done.stdout
    assert "FAIL" not in done.stdout
