"""The two FMUs: build, modelDescription, and several FMUs in one process (the controller's slave class
driven directly, with no binary: tests/test_controller_slave.py).

References: the closed forms of ``plant.flow`` (3) and ``controller.solve`` (section III), an
independent ``scipy.integrate.solve_ivp`` integration of (3), and the paper's diver example
(case B, switch at 0.5939 s, T = 1.1878 s). Scenarios that load FMU binaries into one process run
in a fresh interpreter (subprocess), so a crash there cannot take pytest down and no module
imported by the tests leaks into them.
"""
from __future__ import annotations

import ast
import importlib.util
import json
import math
import os
import subprocess
import sys
import textwrap
import time
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu
from scipy.integrate import solve_ivp

from fmu_fixtures import ROOT, built_fmus, slave_modules  # noqa: F401  (fixture)

import controller
import plant
from build_scripts import build

PI = math.pi
DIVER_T = controller.solve(controller.DIVER, 170.0, 5.0, (0.0, PI / 2), (0.0, 3.5 * PI)).T

INTERFACE = {
    "AcrobatController": {
        "parameter": {"M", "L", "J_L", "m", "l", "J_l", "P0", "u_max", "psi_r", "theta_r", "feedback",
                      "fold_margin", "target_modulo"},
        "input": {"psi", "theta"},
        "output": {"u", "phase", "t_arrival", "t_next_switch", "u_next", "t_switch_2", "u_after_2", "t_switch_3",
                   "u_after_3", "x1", "x2", "switching_function", "k_shift"},
    },
    "AcrobatPlant": {
        "parameter": {"M", "L", "J_L", "m", "l", "J_l", "P0", "psi0", "theta0", "apply_switch"},
        "input": {"u", "t_switch", "u_after", "t_switch_2", "u_after_2", "t_switch_3", "u_after_3"},
        "output": {"psi", "theta", "psi_dot", "theta_dot", "angular_momentum", "inertia", "x1", "x2",
                   "cm_x", "cm_y", "body_end_x", "body_end_y", "leg_end_x", "leg_end_y"},
    },
}



def _md_xml(fmu: Path) -> ET.Element:
    with zipfile.ZipFile(fmu) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


# ---------------------------------------------------------------------------------------------
# build
# ---------------------------------------------------------------------------------------------
def test_build_writes_both_fmus_with_bundled_sources(built_fmus):
    assert set(built_fmus) == {"AcrobatController", "AcrobatPlant", "AcrobatPlant3"}
    for name, path in built_fmus.items():
        assert path.name == f"{name}.fmu" and path.is_file()
    for name, path in {"AcrobatController": built_fmus["AcrobatController"]}.items():  # the plant: tests/test_plant_fmu.py
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
            script = {"AcrobatController": "acrobat_controller_fmu"}[name]
            assert z.read("resources/slavemodule.txt").decode() == script
            assert f"resources/{script}.py" in names
            for module in build.SUPPORT:  # the slave core and its helpers, beside the script
                assert z.read(f"resources/{module.name}") == module.read_bytes(), module.name
            assert f"binaries/linux64/{name}.so" in names
            # bytecode for this CPython beside every source, checked against the source's hash when
            # imported (PEP 552: flags 0b11), so a host never runs code that differs from the source
            sources = sorted(n for n in names if n.startswith("resources/") and n.endswith(".py"))
            pycs = {importlib.util.cache_from_source(n) for n in sources}
            assert pycs == {n for n in names if n.endswith(".pyc")} and len(sources) > 20
            for source in sources:
                header = z.read(importlib.util.cache_from_source(source))[:16]
                assert header[:4] == importlib.util.MAGIC_NUMBER and int.from_bytes(header[4:8], "little") == 0b11
                assert header[8:] == importlib.util.source_hash(z.read(source)), source
            # the bundled packages are byte-identical copies of the sources the tests use; the
            # controller bundles only controller/ (its scalar law needs no numpy, the plant's does)
            bundled = ("controller",) if name == "AcrobatController" else ("controller", "plant")
            for package in ("controller", "plant"):
                sources = sorted(p for p in (ROOT / package).glob("*.py"))
                assert sources
                for src in sources:
                    entry = f"resources/acrobat_bundle/{package}/{src.name}"
                    if package in bundled:
                        assert z.read(entry) == src.read_bytes(), src
                    else:
                        assert entry not in names, entry
            requirements = z.read("resources/requirements.txt").decode()
            if name == "AcrobatController":  # nothing to install: every line is a comment
                assert requirements.strip() and all(line.startswith("#") for line in requirements.splitlines())
                assert "documentation/index.html" in names
            else:
                assert "numpy" in requirements


def test_build_cli_is_quick_and_leaves_no_trace(tmp_path):
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "build_scripts.build", "--out", str(tmp_path / "out")],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    elapsed = time.perf_counter() - start
    assert done.returncode == 0, done.stderr
    assert "AcrobatController:" in done.stdout and "AcrobatPlant:" in done.stdout
    assert (tmp_path / "out/AcrobatController.fmu").is_file() and (tmp_path / "out/AcrobatPlant.fmu").is_file()
    assert elapsed < 60.0  # "a few seconds" on an idle machine; 2 shared cores here
    # building in-process restores sys.path and drops the scripts' modules, also in a process that
    # ran the controller FMU first (its script and support modules are in sys.modules then, under
    # the names of fmu_src's: the build must import fmu_src's, and give the FMU's back after)
    from acrobat.problem import diver_problem
    from acrobat.simulation import simulate_problem
    from build_scripts.build import build_fmus

    fmus = {"AcrobatController": tmp_path / "out/AcrobatController.fmu", "AcrobatPlant": tmp_path / "out/AcrobatPlant.fmu"}
    assert simulate_problem(diver_problem(), fmus, keep_samples=False).summary["arrival_error"] < 1e-12
    path_before, had = list(sys.path), dict(sys.modules)
    again = build_fmus(tmp_path / "again")
    assert sys.path == path_before
    ours = {"acrobat_controller_fmu", *(m.stem for m in build.SUPPORT)}
    assert not (ours & (set(sys.modules) - set(had)))
    assert all(sys.modules[name] is had[name] for name in ours if name in had)
    with zipfile.ZipFile(again["AcrobatController"]) as zf:
        assert "binaries/linux64/AcrobatController.so" in zf.namelist()


def test_fmus_are_stale(tmp_path, built_fmus):
    from build_scripts.build import fmus_are_stale, source_files

    assert fmus_are_stale(tmp_path / "nothing-here")
    out = next(iter(built_fmus.values())).parent
    assert not fmus_are_stale(out)
    old = min(p.stat().st_mtime for p in source_files()) - 10.0
    plant_fmu = out / "AcrobatPlant.fmu"
    stat = plant_fmu.stat()
    os.utime(plant_fmu, (old, old))
    try:
        assert fmus_are_stale(out)
    finally:
        os.utime(plant_fmu, (stat.st_atime, stat.st_mtime))
    assert not fmus_are_stale(out)


# ---------------------------------------------------------------------------------------------
# modelDescription
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["AcrobatController", "AcrobatPlant"])
def test_fmpy_validate_reports_no_problems(built_fmus, name):
    assert validate_fmu(str(built_fmus[name])) == []


@pytest.mark.parametrize("name", ["AcrobatController", "AcrobatPlant"])
def test_model_description(built_fmus, name):
    fmu = built_fmus[name]
    md = read_model_description(str(fmu), validate=True)
    root = _md_xml(fmu)
    by_causality: dict[str, set[str]] = {}
    for v in md.modelVariables:
        by_causality.setdefault(v.causality, set()).add(v.name)
    for causality, names in INTERFACE[name].items():
        assert names <= by_causality.get(causality, set()), (causality, names - by_causality.get(causality, set()))

    units = {u.name for u in md.unitDefinitions}
    for v in md.modelVariables:
        assert v.description and len(v.description) > 10, v.name
        if v.type == "Real":
            assert v.unit in units, (v.name, v.unit)
        elif v.causality != "parameter":
            assert v.variability == "discrete", v.name  # Integer/Boolean outputs
        else:
            assert v.variability == "fixed", v.name
    unit_nodes = {u.get("name"): u for u in root.find("UnitDefinitions")}
    assert unit_nodes["rad/s"].find("BaseUnit").attrib == {"rad": "1", "s": "-1"}
    assert unit_nodes["kg.m2/s"].find("BaseUnit").attrib == {"kg": "1", "m": "2", "s": "-1"}

    # physics bounds
    var = {v.name: v for v in md.modelVariables}
    for positive in ("M", "L", "J_L", "m", "l", "J_l"):
        # the controller's bounds are the law's (controller.body.BODY_RANGE): what it refuses outside
        assert float(var[positive].min) == (1e-9 if name == "AcrobatController" else 0.0)
    joint = "psi" if name == "AcrobatController" else "psi0"
    assert float(var[joint].min) == -PI and float(var[joint].max) == PI
    if name == "AcrobatController":
        assert (int(var["phase"].min), int(var["phase"].max)) == (1, 4)
        assert var["feedback"].type == "Boolean" and var["feedback"].start == "false"
    # start values read back exactly (repr, not pythonfmu's 16 digits): pi/2 needs 17
    theta_start = var["theta" if name == "AcrobatController" else "theta0"].start
    assert float(theta_start) == PI / 2

    # ModelStructure: every output, its dependencies, InitialUnknowns
    outputs = {v.name for v in md.modelVariables if v.causality == "output"}
    assert {u.variable.name for u in md.outputs} == outputs
    assert {u.variable.name for u in md.initialUnknowns} == outputs
    # the inputs each output depends on at the same instant (the plant also lists its states, for
    # model exchange; a co-simulation master reads the inputs)
    deps = {u.variable.name: {d.name for d in u.dependencies if d.causality == "input"} for u in md.outputs}
    if name == "AcrobatController":
        # direct feedthrough of the measured state (and of whether it is one yet)
        assert all(d == {"psi", "theta", "measurement_valid"} for d in deps.values())
    else:
        assert deps["psi"] == deps["theta"] == deps["cm_x"] == set()  # state only: no algebraic loop
        assert deps["psi_dot"] == deps["theta_dot"] == deps["angular_momentum"] == {"u"}

    # experiment, log categories, capability flags
    de = md.defaultExperiment
    assert float(de.startTime) == 0.0 and float(de.stopTime) > DIVER_T and 0.0 < float(de.stepSize) <= 0.05
    categories = {c.get("name") for c in root.find("LogCategories")}
    assert {"logEvents", "logStatusWarning", "logStatusError"} <= categories
    cs = root.find("CoSimulation").attrib
    # the controller runs Python code; the plant is compiled C and needs nothing
    assert cs["needsExecutionTool"] == ("true" if name == "AcrobatController" else "false")
    assert cs["canHandleVariableCommunicationStepSize"] == "true"
    assert cs["canGetAndSetFMUstate"] == "true" and cs["canSerializeFMUstate"] == "true"
    assert cs["canBeInstantiatedOnlyOncePerProcess"] == "false"
    assert cs["modelIdentifier"] == name


# ---------------------------------------------------------------------------------------------
# isolation of the bundled packages
# ---------------------------------------------------------------------------------------------
def test_bundled_packages_only_import_themselves_at_module_top():
    """isolated_import relies on it: an import of controller/plant (or a relative one) inside a
    function would run after sys.modules is restored and find someone else's package."""
    for package in ("controller", "plant"):
        for path in (ROOT / package).glob("*.py"):
            tree = ast.parse(path.read_text())
            top = set(map(id, tree.body))
            for node in ast.walk(tree):
                if isinstance(node, (ast.Import, ast.ImportFrom)) and id(node) not in top:
                    names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
                    relative = isinstance(node, ast.ImportFrom) and node.level > 0
                    ours = [n for n in names if n.split(".")[0] in ("controller", "plant")]
                    assert not relative and not ours, f"{path.name}:{node.lineno} imports {names} below module top"


def test_slave_modules_are_isolated_from_the_host():
    acrobat_controller_fmu = slave_modules()["acrobat_controller_fmu"]

    # the FMU script holds its own module objects, not the ones the host (these tests) imported
    assert acrobat_controller_fmu._controller is not controller
    assert sys.modules["plant"] is plant and sys.modules["controller"] is controller
    # (an FMU binary run earlier in this process may have its own copies there: never ours)
    assert sys.modules.get("acrobat_controller_fmu") is not acrobat_controller_fmu
    assert acrobat_controller_fmu.__file__.startswith(str(ROOT / "fmu_src"))
    # and nothing of theirs is left in sys.modules
    theirs = {id(m) for m in acrobat_controller_fmu._MODULES.values()}
    assert not [n for n, m in sys.modules.items() if id(m) in theirs]


# ---------------------------------------------------------------------------------------------
# several FMUs in one process (fresh interpreter)
# ---------------------------------------------------------------------------------------------
THIRD_SCRIPT = '''
from pythonfmu import Fmi2Slave, Fmi2Causality, Real
import controller
import plant


class Model(Fmi2Slave):
    """Another pythonfmu FMU whose script is model.py, with its own packages named controller and plant."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.y = 0.0
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, t, h):
        self.y = controller.VALUE + plant.VALUE
        return True
'''

SCENARIO = r'''
import gc, json, math, sys
from fmpy import read_model_description, extract
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE,
                       fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, calloc, free)

LOG = []
def _log(env, name, status, category, message):
    LOG.append([name.decode(), status, (category or b"").decode(), message.decode()])
CALLBACKS = fmi2CallbackFunctions()
CALLBACKS.logger = fmi2CallbackLoggerTYPE(_log)
CALLBACKS.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
CALLBACKS.freeMemory = fmi2CallbackFreeMemoryTYPE(free)

def load(path, name, logging=True, **start):
    md = read_model_description(path)
    f = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=name)
    f.instantiate(loggingOn=logging, callbacks=CALLBACKS)
    vr = {v.name: (v.valueReference, v.type) for v in md.modelVariables}
    for k, v in start.items():
        ref, kind = vr[k]
        {"Real": f.setReal, "Boolean": f.setBoolean, "Integer": f.setInteger}[kind]([ref], [v])
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    f.vr = {k: r for k, (r, _) in vr.items()}
    f.resources = str(f.unzipDirectory) + "/resources"
    return f

def third(path, name):
    f = load(path, name)
    f.doStep(0.0, 0.1)
    y = f.getReal([f.vr["y"]])[0]
    f.terminate(); f.freeInstance()
    return y

ANNOUNCED_OUT = ["u", "t_next_switch", "u_next", "t_switch_2", "u_after_2", "t_switch_3", "u_after_3"]
ANNOUNCED_IN = ["u", "t_switch", "u_after", "t_switch_2", "u_after_2", "t_switch_3", "u_after_3"]

def announce(c, p):
    p.setReal([p.vr[n] for n in ANNOUNCED_IN], c.getReal([c.vr[n] for n in ANNOUNCED_OUT]))

def pair(paths, tag, h=0.01, n=150, P0=170.0):
    c = load(paths["AcrobatController"], "c" + tag, P0=P0)
    p = load(paths["AcrobatPlant"], "p" + tag, apply_switch=True, P0=P0)
    for k in range(n):
        t = k * h
        psi, theta = p.getReal([p.vr["psi"], p.vr["theta"]])
        c.setReal([c.vr["psi"], c.vr["theta"]], [psi, theta])
        announce(c, p)
        c.doStep(t, h); p.doStep(t, h)
    out = {"psi": p.getReal([p.vr["psi"]])[0], "theta": p.getReal([p.vr["theta"]])[0],
           "phase": c.getInteger([c.vr["phase"]])[0], "u": c.getReal([c.vr["u"]])[0],
           "resources_on_path": [r for r in (c.resources, p.resources) if r in sys.path]}
    for f in (c, p):
        f.terminate(); f.freeInstance()
    gc.collect()
    return out

def bad(path, name, logging=True, **start):
    try:  # pythonfmu: instantiate .. exitInitializationMode all fmi2OK; compiled C: fmi2Error at exit
        f = load(path, name, logging=logging, **start)
    except FMICallException as e:
        return {"status": e.status, "at": e.function}
    try:
        f.doStep(0.0, 0.01)
        status = 0
    except FMICallException as e:
        status = e.status
    terminated = f.getBooleanStatus(3)  # fmi2Terminated
    f.terminate(); f.freeInstance()
    gc.collect()
    return {"status": status, "terminated": terminated}
'''


def _run_scenario(tmp_path, body: str) -> dict:
    script = tmp_path / "scenario.py"
    script.write_text(SCENARIO + "\n" + textwrap.dedent(body))
    env = dict(os.environ, PYTHONPATH="")  # nothing of the repo on sys.path: only what the FMUs bring
    done = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True,
                          timeout=300, env=env)
    assert done.returncode == 0, f"scenario crashed (rc {done.returncode}):\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    result = json.loads(done.stdout.strip().splitlines()[-1])
    result["stderr"] = done.stderr
    return result


@pytest.fixture(scope="module")
def third_fmu(tmp_path_factory) -> Path:
    from pythonfmu.builder import FmuBuilder

    src = tmp_path_factory.mktemp("third_src")
    (src / "model.py").write_text(THIRD_SCRIPT)
    for package, value in (("controller", 42.0), ("plant", 7.0)):
        (src / package).mkdir()
        (src / package / "__init__.py").write_text(f"VALUE = {value}\n")
    path_before = list(sys.path)
    try:
        fmu = FmuBuilder.build_FMU(src / "model.py", dest=tmp_path_factory.mktemp("third") / "Model.fmu",
                                   project_files=[src / "controller", src / "plant"])
    finally:
        sys.path[:] = path_before
        sys.modules.pop("model", None)
    return Path(fmu)


@pytest.mark.parametrize("order", ["third-first", "acrobat-first"])
def test_side_by_side_with_a_model_py_fmu(tmp_path, built_fmus, third_fmu, order):
    inertia = controller.DIVER.inertia
    theta_end = 3.5 * PI + 170.0 / (inertia.M1 + inertia.A1) * (1.5 - DIVER_T)
    paths = {k: str(v) for k, v in built_fmus.items()}
    body = f"""
    paths = {paths!r}
    third_path = {str(third_fmu)!r}
    res = {{}}
    if {order == "third-first"!r}:
        res["third_before"] = third(third_path, "m1")
    res["pair1"] = pair(paths, "1")
    res["third_after"] = third(third_path, "m2")
    res["pair2"] = pair(paths, "2", h=0.037, n=41)
    res["pair3"] = pair(paths, "3", h=0.025, n=60, P0=150.0)  # B-singular: both switches in [0.625, 0.65] s
    res["controller_in_sys_modules"] = getattr(sys.modules.get("controller"), "VALUE", None)
    res["bundled_left"] = [n for n, m in sys.modules.items()
                           if "acrobat_bundle" in (getattr(m, "__file__", None) or "")]
    print(json.dumps(res))
    """
    res = _run_scenario(tmp_path, body)
    if order == "third-first":
        assert res["third_before"] == 49.0
    assert res["third_after"] == 49.0  # its own controller + plant, not ours
    assert res["controller_in_sys_modules"] == 42.0  # the model.py FMU's package is still the one in sys.modules
    assert res["bundled_left"] == []  # ours never stay in sys.modules
    for key, t_end in (("pair1", 1.5), ("pair2", 41 * 0.037)):
        r = res[key]
        expect = theta_end + 170.0 / (inertia.M1 + inertia.A1) * (t_end - 1.5)
        assert abs(r["psi"]) < 1e-12 and abs(r["theta"] - expect) < 1e-9, r
        assert r["phase"] == 4 and r["u"] == 0.0
        assert r["resources_on_path"] == []  # the per-instantiation sys.path entry was removed
    # two changes of u inside one step, through the binaries: the closed form of section III
    exact = controller.solve(controller.DIVER, 150.0, 5.0, (0.0, PI / 2), (0.0, 3.5 * PI)).state(1.5)
    r = res["pair3"]
    assert abs(r["psi"] - exact[0]) < 1e-12 and abs(r["theta"] - exact[1]) < 1e-9, r
    assert r["phase"] == 4 and r["u"] == 0.0


def test_a_host_that_ran_the_controller_imports_its_own_pythonfmu_after(tmp_path, built_fmus):
    """The controller FMU runs on its own copy of pythonfmu (resources/pythonfmu) and leaves none of
    it in the host's sys.modules: a Python host that ran the pair and then imports pythonfmu (to
    build an FMU of its own) gets the installed one, with its binaries; the FMU's copy has none, so
    an FMU built from it would have no binary for any platform."""
    paths = {k: str(v) for k, v in built_fmus.items()}
    body = f"""
    import importlib.machinery
    installed = importlib.machinery.PathFinder.find_spec("pythonfmu").origin
    pair({paths!r}, "1")
    import pythonfmu.builder
    left = sorted(n for n, m in sys.modules.items()
                  if n.split(".")[0] == "pythonfmu" and "resources" in (getattr(m, "__file__", None) or ""))
    binaries = [p.name for p in (Path(pythonfmu.builder.__file__).parent / "resources" / "binaries").glob("*")]
    print(json.dumps({{"installed": installed, "imported": pythonfmu.__file__, "left": left, "binaries": binaries}}))
    """
    res = _run_scenario(tmp_path, "from pathlib import Path\n" + textwrap.dedent(body))
    assert res["imported"] == res["installed"] and res["left"] == [], res
    assert "linux64" in res["binaries"], res


#: An electric fence for 128-byte C++ blocks, the size of pythonfmu 0.7.0's interpreter-state
#: block: LD_PRELOADed into a scenario, each such block gets a page of its own, made read-only when
#: deleted, so a write into it after its delete faults at once (SIGSEGV) instead of corrupting the
#: heap now and then ("corrupted double-linked list" at exit, seen once in a full suite run).
FENCE_C = r'''
#include <stdint.h>
#include <stdlib.h>
#include <sys/mman.h>
#define SIZE 128
#define PAGE 4096
#define MAX 65536
static void *pages[MAX];
static int n_pages;
static int ours(void *p) {
    for (int i = n_pages - 1; i >= 0; i--) if (pages[i] == p) return 1;
    return 0;
}
void *_Znwm(unsigned long size) {
    if (size == SIZE && n_pages < MAX) {
        void *p = mmap(NULL, PAGE, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
        if (p != MAP_FAILED) { pages[n_pages++] = p; return p; }
    }
    void *p = malloc(size ? size : 1);
    if (!p) abort();
    return p;
}
void _ZdlPv(void *p) {
    if (p && ((uintptr_t)p % PAGE) == 0 && ours(p)) { mprotect(p, PAGE, PROT_READ); return; }
    free(p);
}
void _ZdlPvm(void *p, unsigned long size) { (void)size; _ZdlPv(p); }
'''


@pytest.fixture(scope="module")
def fence(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("fence")
    (out / "fence.c").write_text(FENCE_C)
    subprocess.run(["gcc", "-shared", "-fPIC", "-O1", "-o", str(out / "fence.so"), str(out / "fence.c")],
                   check=True, capture_output=True, text=True, timeout=60)
    return out / "fence.so"


def _run_child(tmp_path, body: str, **env) -> subprocess.CompletedProcess:
    """:func:`_run_scenario` without the checks: the finished child, whatever its exit."""
    script = tmp_path / "scenario.py"
    script.write_text(SCENARIO + "\n" + textwrap.dedent(body))
    return subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=300,
                          env=dict(os.environ, PYTHONPATH="", **env))


@pytest.mark.parametrize("guarded", [True, False], ids=["guarded", "guard-disarmed"])
def test_process_exit_writes_no_freed_memory(tmp_path, built_fmus, third_fmu, fence, guarded):
    """pythonfmu 0.7.0's runtime decrements a count in its freed interpreter-state block at exit
    (``finalizePythonInterpreter`` after the static ``shared_ptr``'s destructor; the first runtime
    loaded stays mapped), which corrupted the heap once in a suite run; guard_runtime_exit resets
    the pointer at the interpreter's exit. Ours first, then the model.py FMU and ours again (the
    side-by-side scenario). Disarmed (the control), the fence must catch the write: if it no longer
    does, pythonfmu changed, so re-measure (valgrind) and drop the guard."""
    paths = {k: str(v) for k, v in built_fmus.items()}
    body = f"""
    paths = {paths!r}
    res = {{"pair1": pair(paths, "1"), "third": third({str(third_fmu)!r}, "m"), "pair2": pair(paths, "2", h=0.037, n=41)}}
    if not {guarded!r}:
        sys.modules["acrobat_fmu_workarounds"]._RUNTIMES.clear()
    print(json.dumps(res), flush=True)
    """
    done = _run_child(tmp_path, body, LD_PRELOAD=str(fence))
    res = json.loads(done.stdout.strip().splitlines()[-1])  # the child ran to its last line either way
    assert res["third"] == 49.0 and res["pair1"]["phase"] == 4 and res["pair2"]["phase"] == 4, res
    if guarded:
        assert done.returncode == 0, f"write after free at exit (rc {done.returncode}):\n{done.stderr[-3000:]}"
    else:
        assert done.returncode == -11, (f"rc {done.returncode}: the fence no longer catches pythonfmu's write after "
                                        f"free at exit (pythonfmu changed?)\n{done.stderr[-3000:]}")


def test_process_exit_after_ecos_writes_no_freed_memory(tmp_path, built_fmus, fence):
    """The same guard when ecos is the importer: it extracts the FMU to /tmp, passes ``resources`` as
    ``//tmp/...`` for a library it loaded as ``/tmp/...``, and deletes the folder after the run, so
    the guard must find the runtime by the loader's own name for it (a child that had run ecos died
    after its last line with "corrupted double-linked list" in CI). The fence turns pythonfmu's
    write after free at exit into SIGSEGV (rc -11 before the fix, every time)."""
    spec = {"tool": "ecos", "fmu": str(built_fmus["AcrobatController"]), "instance": "controller", "step": 0.01,
            "n_steps": 5, "observe": {"controller": ["u"]}}
    done = subprocess.run([sys.executable, str(ROOT / "tests" / "stock_host.py"), json.dumps(spec)], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120, env=dict(os.environ, LD_PRELOAD=str(fence)))
    rows = json.loads(done.stdout.strip().splitlines()[-1])["rows"]
    assert [r["controller.u"] for r in rows] == [-5.0] * 5  # the paper's first arc: u = -u_max
    assert done.returncode == 0, f"write after free at exit (rc {done.returncode}):\n{done.stderr[-3000:]}"


def test_script_globals_keep_exact_reference_counts(tmp_path, built_fmus, third_fmu):
    """pythonfmu 0.7.0's class finder releases one reference to the script's globals per
    instantiation that it never took; keep_first_definitions gives it back (and frees the re-run's
    classes). The reference count of each of our scripts' globals must equal its holders (the
    module and its functions, as gc sees them) exactly, and stay constant, across interleaved
    instantiations of both FMUs and of a plain pythonfmu FMU (model.py). The plain one shows the
    bug compensated here: one reference short per instantiation, hidden by the classes it leaks."""
    paths = {k: str(v) for k, v in built_fmus.items()}
    body = f"""
    paths = {paths!r}
    NAMES = ("acrobat_controller_fmu", "model")

    def census():
        gc.collect()
        out = {{}}
        for n in NAMES:
            if n in sys.modules:
                d = sys.modules[n].__dict__
                out[n] = [sys.getrefcount(d) - 2, len(gc.get_referrers(d))]  # minus the argument and d
                del d
        return out

    def alone(path, name):
        f = load(path, name)
        f.doStep(0.0, 0.01)
        f.terminate(); f.freeInstance()

    rows, models = [], 0
    for k in range(4):
        for step in ("c", "p", "m", "pair"):
            if step == "c":
                alone(paths["AcrobatController"], "c%d" % k)
            elif step == "p":
                alone(paths["AcrobatPlant"], "p%d" % k)
            elif step == "m":
                third({str(third_fmu)!r}, "m%d" % k)
                models += 1
            else:
                pair(paths, "%d" % k, n=30)
            rows.append([step, models, census()])
    print(json.dumps({{"rows": rows}}))
    """
    rows = _run_scenario(tmp_path, body)["rows"]
    for name in ("acrobat_controller_fmu",):
        counts = [census[name] for _, _, census in rows if name in census]
        assert all(refs == holders for refs, holders in counts), (name, counts)  # neither short nor over
        assert len({tuple(c) for c in counts}) == 1, (name, counts)  # and nothing kept per instantiation
    model = [(models, census["model"]) for _, models, census in rows if "model" in census]
    assert model and all(holders - refs == models for models, (refs, holders) in model), model


def test_bad_fmu_then_good_fmu_in_one_process(tmp_path, built_fmus):
    paths = {k: str(v) for k, v in built_fmus.items()}
    body = f"""
    paths = {paths!r}
    res = {{}}
    res["bad_controller"] = bad(paths["AcrobatController"], "badc", u_max=0.0)
    res["bad_plant"] = bad(paths["AcrobatPlant"], "badp", M=-1.0)
    res["bad_quiet"] = bad(paths["AcrobatPlant"], "quiet", logging=False, psi0=4.0)
    res["good"] = pair(paths, "g")
    res["log"] = LOG
    print(json.dumps(res))
    """
    res = _run_scenario(tmp_path, body)
    assert res["bad_controller"] == {"status": 2, "terminated": True}  # pythonfmu: fmi2Discard, terminated
    for key in ("bad_plant", "bad_quiet"):  # compiled C: fmi2Error where the parameter is checked
        assert res[key] == {"status": 3, "at": "fmi2ExitInitializationMode"}, key
    errors = [entry for entry in res["log"] if entry[1] == 3]
    by_instance = {name: msg for name, _, _, msg in errors}
    assert "`u_max` = 0.0" in by_instance["badc"] and "> 0" in by_instance["badc"]
    assert "`M` = -1.0" in by_instance["badp"]
    assert all(cat == "logStatusError" for _, _, cat, _ in errors)
    assert "`psi0` = 4.0" in by_instance["quiet"]  # errors reach the logger even with loggingOn=False
    assert not [e for e in res["log"] if e[1] == 4]  # never fmi2Fatal
    good = res["good"]
    assert abs(good["psi"]) < 1e-12 and good["phase"] == 4


def test_rollback_through_the_binary_is_bit_identical(tmp_path, built_fmus):
    """fmi2GetFMUstate/SetFMUstate and the serialized round trip through pythonfmu's C++ layer."""
    paths = {k: str(v) for k, v in built_fmus.items()}
    body = f"""
    paths = {paths!r}
    c = load(paths["AcrobatController"], "c", feedback=True)
    p = load(paths["AcrobatPlant"], "p", apply_switch=True)
    def run(t0, n, h=0.013):
        rows = []
        for k in range(n):
            t = t0 + k * h
            psi, theta = p.getReal([p.vr["psi"], p.vr["theta"]])
            c.setReal([c.vr["psi"], c.vr["theta"]], [psi, theta])
            u, ts, un = c.getReal([c.vr["u"], c.vr["t_next_switch"], c.vr["u_next"]])
            announce(c, p)
            c.doStep(t, h); p.doStep(t, h)
            rows.append([psi, theta, u, ts, un, c.getInteger([c.vr["phase"]])[0]])
        return rows
    run(0.0, 30)
    states = [c.getFMUstate(), p.getFMUstate()]
    blobs = [c.serializeFMUstate(states[0]), p.serializeFMUstate(states[1])]
    reference = run(30 * 0.013, 80)
    c.setFMUstate(states[0]); p.setFMUstate(states[1])
    memory = run(30 * 0.013, 80)
    c.setFMUstate(c.deSerializeFMUstate(blobs[0])); p.setFMUstate(p.deSerializeFMUstate(blobs[1]))
    serialized = run(30 * 0.013, 80)
    c.freeFMUstate(states[0]); p.freeFMUstate(states[1])
    print(json.dumps({{"reference": [list(map(repr, r)) for r in reference],
                      "memory": [list(map(repr, r)) for r in memory],
                      "serialized": [list(map(repr, r)) for r in serialized],
                      "fatal": [e for e in LOG if e[1] == 4]}}))
    """
    res = _run_scenario(tmp_path, body)
    assert res["reference"][0][5] == "1" and res["reference"][-1][5] == "4"  # through the switch to arrival
    assert res["memory"] == res["reference"]  # repr of every float: bit-identical
    assert res["serialized"] == res["reference"]
    assert res["fatal"] == []
