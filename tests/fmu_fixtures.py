"""Shared by the FMU tests: build the FMUs once, load the controller's slave class, drive the C plant.

The FMUs are built once per test run, whatever the number of xdist workers: :func:`build_folder`
is the folder ``acrobat build`` writes (``build_scripts.build.build_all``: AcrobatController.fmu,
AcrobatPlant.fmu, AcrobatPlant3.fmu, acrobat.ssp, the cross-check references); the first worker that
asks builds it (tests/run_shared.py), the others wait for it, and each worker then reads its own copy
(so a test that touches a file there, e.g. its mtime, touches it for its own process only). A build is
~4 s of CPU (Zig compiling the plant for every platform), once instead of once per module and worker.
``built_fmus`` is the three FMUs of that folder. ``slave_classes()`` imports the controller's
slave script from ``fmu_src/`` the way the builder does (``fmu_src`` on ``sys.path``, top-level
module names), so the unit tests create the pythonfmu class directly with no binary. The plant is
compiled C: :class:`PlantFMU` runs its real binary (from the same build) through fmpy's
``FMU2Slave`` with the same small interface as :class:`Slave` (set/get by name, init, step, messages).
"""
from __future__ import annotations

import importlib
import math
import shutil
import sys
import tempfile
from pathlib import Path
from types import SimpleNamespace

import pytest

import run_shared

ROOT = Path(__file__).resolve().parents[1]
FMU_SRC = ROOT / "fmu_src"

_BUILD: dict[str, Path] = {}


def build_folder() -> Path:
    """This process's copy of the run's ``acrobat build`` folder (mtimes kept: not stale)."""
    if "folder" not in _BUILD:
        from build_scripts.build import build_all

        own = run_shared.own_folder() / "acrobat-build"
        shutil.copytree(run_shared.folder_once_per_run("acrobat-build", build_all), own)
        _BUILD["folder"] = own
    return _BUILD["folder"]


def user_build():
    """``acrobat build --out build/fmus`` typed in a user's folder, once per test run: (the finished
    command, the folder). The folder is shared by the run's workers: copy it before writing into it."""
    acrobat = Path(sys.executable).parent / "acrobat"
    return run_shared.command_once_per_run("user-acrobat-build", [acrobat, "build", "--out", "build/fmus"])


@pytest.fixture(scope="session")
def built_fmus() -> dict[str, Path]:
    """``{"AcrobatController": path, "AcrobatPlant": path, "AcrobatPlant3": path}``, built once per test run."""
    from build_scripts.build import MODELS

    folder = build_folder()
    return {name: folder / f"{name}.fmu" for name in MODELS}


_SLAVE_MODULES: dict = {}
#: the slave core's helpers, the core and the script, as the builder bundles them (build.SUPPORT)
_SCRIPT_NAMES = ("acrobat_fmu_workarounds", "acrobat_fmu_state", "acrobat_fmu_description", "acrobat_fmu_support",
                 "acrobat_controller_fmu")


def slave_modules() -> dict:
    """The slave core, its helpers and the slave script, imported from fmu_src/ as top-level modules (as the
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
    """``(AcrobatController,)``: the pythonfmu slave class, to create with no binary."""
    return (slave_modules()["acrobat_controller_fmu"].AcrobatController,)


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


_PLANT: dict[str, object] = {}


def plant_binary(name: str = "AcrobatPlant"):
    """``(extracted folder, model description)`` of the plant FMU ``name`` (``AcrobatPlant``, FMI 2.0, or
    ``AcrobatPlant3``, FMI 3.0), from the run's build (:func:`build_folder`), extracted once per process."""
    if not _PLANT:
        from fmpy import extract, read_model_description

        from build_scripts.plant_fmu import EDITIONS

        tmp = Path(tempfile.mkdtemp(prefix="acrobat_plant_test_"))
        for key, edition in EDITIONS.items():
            fmu = build_folder() / edition.file_name
            _PLANT[key] = (str(fmu), extract(str(fmu), str(tmp / key)), read_model_description(str(fmu)))
    _, folder, md = _PLANT[name]
    return folder, md


class PlantFMU:
    """The C plant's binary driven by names through fmpy's FMU2Slave (a real importer), like :class:`Slave`.

    ``messages(status)`` are what the FMU logged through the host's logger, as records with ``msg``,
    ``category`` and ``status``; ``step`` returns True for fmi2OK/fmi2Warning, False otherwise; the
    last call's status is ``last_status``.
    """

    def __init__(self, name="test", logging=True, **values):
        from fmpy.fmi1 import FMICallException
        from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

        self._failure = FMICallException
        folder, md = plant_binary()
        self.md = md
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.types = {v.name: v.type for v in md.modelVariables}
        self.log: list = []

        def logger(env, instance, status, category, message):
            self.log.append(SimpleNamespace(msg=message.decode(), category=category.decode(), status=status))

        self._logger = fmi2CallbackLoggerTYPE(logger)  # kept alive with the instance
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = self._logger
        self._callbacks.allocateMemory = defaultCallbacks.allocateMemory
        self._callbacks.freeMemory = defaultCallbacks.freeMemory
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName=name)
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=logging)
        self.last_status = 0
        self.set(**values)

    def _call(self, function, *args):
        try:
            result = getattr(self.fmu, function)(*args)
            self.last_status = 0
            return True, result
        except self._failure as exc:
            self.last_status = exc.status
            return False, None

    def set(self, **values):
        for name, value in values.items():
            kind = self.types[name]
            ok, _ = self._call(f"set{kind}", [self.vr[name]], [value])
            if not ok:
                return False
        return True

    def get(self, *names):
        out = []
        for name in names:
            ok, value = self._call(f"get{self.types[name]}", [self.vr[name]])
            out.append(value[0] if ok else math.nan)
        return out if len(names) != 1 else out[0]

    def init(self, start=0.0):
        self._call("setupExperiment", None, start)
        self._call("enterInitializationMode")
        self.init_ok, _ = self._call("exitInitializationMode")
        return self

    def step(self, t, h):
        ok, _ = self._call("doStep", t, h)
        return ok

    def messages(self, status=None):
        return [m for m in self.log if status is None or m.status == int(status)]

    def all_values(self):
        """Every variable's value (outputs included), by name: what an importer can observe."""
        return {name: self.get(name) for name in self.vr}

    def get_state(self):
        return self.fmu.getFMUstate()

    def set_state(self, state):
        return self._call("setFMUstate", state)[0]

    def serialize(self, state) -> bytes:
        return bytes(self.fmu.serializeFMUstate(state))

    def deserialize(self, blob: bytes):
        return self.fmu.deSerializeFMUstate(blob)

    def free(self):
        self.fmu.fmi2FreeInstance(self.fmu.component)
