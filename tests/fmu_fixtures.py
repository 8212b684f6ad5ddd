"""Shared by tests/test_fmu_build.py and tests/test_fmu_fmpy.py: build the FMUs once, load the slave classes.

``built_fmus`` builds AcrobatController.fmu and AcrobatPlant.fmu once per test process into a
temporary folder (``build_scripts.build.build_fmus``). ``slave_classes()`` imports the two slave
scripts from ``fmu_src/`` the way the builder does (``fmu_src`` on ``sys.path``, top-level module
names), so the unit tests create the pythonfmu classes directly with no binary.
"""
from __future__ import annotations

import importlib
import math
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FMU_SRC = ROOT / "fmu_src"

_BUILT: dict[str, Path] = {}


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory) -> dict[str, Path]:
    """``{"AcrobatController": path, "AcrobatPlant": path}``, built once per test process."""
    if not _BUILT:
        from build_scripts.build import build_fmus

        _BUILT.update(build_fmus(tmp_path_factory.mktemp("fmus")))
    return dict(_BUILT)


_SLAVE_MODULES: dict = {}
_SCRIPT_NAMES = ("acrobat_fmu_support", "acrobat_controller_fmu", "acrobat_plant_fmu")


def slave_modules() -> dict:
    """The helper and the two slave scripts, imported from fmu_src/ as top-level modules (as the
    builder does), then taken out of ``sys.modules`` and ``sys.path`` again: an FMU binary loaded
    later in this process (another test module's importer tests) must import its own copy from
    its ``resources/``, not find these."""
    if not _SLAVE_MODULES:
        path_before = list(sys.path)
        # an FMU binary run earlier in this process left its own copies in sys.modules: set them
        # aside, or import_module would hand those back instead of importing fmu_src/
        had = {n: sys.modules.pop(n) for n in _SCRIPT_NAMES if n in sys.modules}
        sys.path.insert(0, str(FMU_SRC))
        try:
            for name in _SCRIPT_NAMES:
                _SLAVE_MODULES[name] = importlib.import_module(name)
        finally:
            sys.path[:] = path_before
            for name in _SCRIPT_NAMES:
                sys.modules.pop(name, None)
            sys.modules.update(had)
    return _SLAVE_MODULES


def slave_classes():
    """``(AcrobatController, AcrobatPlant)``: the pythonfmu slave classes, to create with no binary."""
    mods = slave_modules()
    return mods["acrobat_controller_fmu"].AcrobatController, mods["acrobat_plant_fmu"].AcrobatPlant


class Slave:
    """A slave class instance driven by names (what an importer does by value reference)."""

    def __init__(self, cls, name="test", **values):
        self.fmu = cls(instance_name=name, resources=None)
        self.vr = {v.name: v.value_reference for v in self.fmu.vars.values()}
        self.types = {v.name: type(v).__name__ for v in self.fmu.vars.values()}
        self.set(**values)

    def set(self, **values):
        for name, value in values.items():
            kind = self.types[name]
            getattr(self.fmu, f"set_{kind.lower()}")([self.vr[name]], [value])

    def get(self, *names):
        out = []
        for name in names:
            kind = self.types[name]
            out.append(getattr(self.fmu, f"get_{kind.lower()}")([self.vr[name]])[0])
        return out if len(names) != 1 else out[0]

    def init(self, start=0.0):
        self.fmu.setup_experiment(start)
        self.fmu.enter_initialization_mode()
        self.fmu.exit_initialization_mode()
        return self

    def step(self, t, h):
        return self.fmu.do_step(t, h)

    def messages(self, status=None):
        return [m for m in self.fmu.log_queue if status is None or int(m.status) == int(status)]

    def all_values(self):
        """Every variable's value (outputs included), by name: what an importer can observe."""
        return {name: self.get(name) for name in self.vr}


def same(a, b):
    """Bit-identical, NaN equal to NaN."""
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b and type(a) is type(b)
