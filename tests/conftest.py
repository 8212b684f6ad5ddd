"""Shared test set-up: the repo root on sys.path, a headless matplotlib, one Hypothesis profile, the
places of what the run's xdist workers share (tests/run_shared.py).

Nothing here disables a test or hides a missing tool: a test that cannot run fails.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # the packages import from a plain checkout too (before `pip install -e`)
    sys.path.insert(0, str(ROOT))

os.environ["MPLBACKEND"] = "Agg"  # before anything imports matplotlib: no display in CI

import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

import run_shared  # noqa: E402

# "ci" (the default, used by .ci/run): reproducible (derandomize: the same examples every run, no
# example database) and bounded; deadline=None because 2 shared cores make timings meaningless.
settings.register_profile("ci", deadline=None, max_examples=100, derandomize=True, database=None, print_blob=True)
# "explore": more random examples when hunting bugs: HYPOTHESIS_PROFILE=explore python3 dev.py test
settings.register_profile("explore", deadline=None, max_examples=2000)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture(scope="session", autouse=True)
def _run_shared_places(tmp_path_factory, request):
    """This process's temporary folder and the run's: an xdist worker's is ``<run>/popen-gwN``."""
    own = tmp_path_factory.getbasetemp()
    shared = own.parent if hasattr(request.config, "workerinput") else own
    run_shared.set_places(own, shared)
