"""A host made of a stock CPython with only libcosimpy and ecospy installed: standard library only.

Run by tests/test_other_tools.py with the interpreter of the second venv (``importer_helpers.stock_python``),
in which numpy cannot be imported. It runs either the controller FMU alone or the SSP system in
libcosim or ecos, one step at a time, and prints one JSON object: the observed values after every
step, whether ``sys.path`` is as it was before the FMU was loaded, and what the interpreter had
(numpy importable, numpy imported). Nothing here may import numpy, or the check would be void.

    python stock_host.py '{"tool": "libcosim", "ssp": "acrobat.ssp", "fmus": {...}, "step": 0.01,
                           "n_steps": 150, "observe": {"plant": ["psi"]}}'
    python stock_host.py '{"tool": "ecos", "fmu": "AcrobatController.fmu", "instance": "controller", ...}'
"""
from __future__ import annotations

import importlib.util
import json
import os
import sys
import zipfile
from xml.etree import ElementTree


def _value_references(fmu: str) -> dict[str, tuple[int, str]]:
    with zipfile.ZipFile(fmu) as archive:
        root = ElementTree.fromstring(archive.read("modelDescription.xml"))
    refs = {}
    for sv in root.find("ModelVariables"):
        refs[sv.get("name")] = (int(sv.get("valueReference")), next(iter(sv)).tag)
    return refs


def _libcosim(spec: dict) -> list[dict]:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    step_ns = round(spec["step"] * 1e9)
    keep = []
    if spec.get("ssp"):
        execution = CosimExecution.from_ssp_file(os.path.abspath(spec["ssp"]), step_ns)
        fmus = spec["fmus"]
    else:
        execution = CosimExecution.from_step_size(step_ns)
        local = CosimLocalSlave(os.path.abspath(spec["fmu"]), spec["instance"])
        keep.append(local)
        execution.add_local_slave(local)
        fmus = {spec["instance"]: spec["fmu"]}
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    slaves = {name: execution.slave_index_from_instance_name(name) for name in fmus}
    refs = {name: _value_references(path) for name, path in fmus.items()}
    rows = []
    for _ in range(spec["n_steps"]):
        if not execution.step(1):
            raise RuntimeError(f"libcosim: step failed ({execution.status()})")
        row = {}
        for instance, names in spec["observe"].items():
            for name in names:
                vr, kind = refs[instance][name]
                getter = {"Real": observer.last_real_values, "Integer": observer.last_integer_values,
                          "Boolean": observer.last_boolean_values}[kind]
                row[f"{instance}.{name}"] = float(getter(slaves[instance], [vr])[0])
        rows.append(row)
    del keep
    return rows


def _ecos(spec: dict) -> list[dict]:
    from ecospy.EcosSimulation import EcosSimulation
    from ecospy.EcosSimulationStructure import EcosSimulationStructure
    from ecospy.lib import EcosLib

    EcosLib.set_log_level("warn")
    rows = []

    def run(sim, refs):
        if not sim.init():  # no parameter set named: the SSP's bindings, if any, are not applied
            raise RuntimeError(f"ecos: init failed: {EcosLib.get_last_error()}")
        for _ in range(spec["n_steps"]):
            sim.step(1)
            row = {}
            for instance, names in spec["observe"].items():
                for name in names:
                    kind = refs[instance][name][1]
                    getter = {"Real": sim.get_real, "Integer": sim.get_integer, "Boolean": sim.get_bool}[kind]
                    row[f"{instance}.{name}"] = float(getter(f"{instance}::{name}"))
            rows.append(row)
        sim.terminate()

    if spec.get("ssp"):
        refs = {name: _value_references(path) for name, path in spec["fmus"].items()}
        with EcosSimulation(ssp_path=os.path.abspath(spec["ssp"]), step_size=spec["step"]) as sim:
            run(sim, refs)
    else:
        refs = {spec["instance"]: _value_references(spec["fmu"])}
        with EcosSimulationStructure() as structure:
            structure.add_model(spec["instance"], os.path.abspath(spec["fmu"]))
            with EcosSimulation(structure=structure, step_size=spec["step"]) as sim:
                run(sim, refs)
    return rows


def main() -> None:
    spec = json.loads(sys.argv[1])
    path_before = list(sys.path)
    rows = {"libcosim": _libcosim, "ecos": _ecos}[spec["tool"]](spec)
    print(json.dumps({
        "rows": rows,
        "sys_path_unchanged": sys.path == path_before,
        "sys_path_added": [p for p in sys.path if p not in path_before],
        "numpy_importable": importlib.util.find_spec("numpy") is not None,
        "numpy_imported": "numpy" in sys.modules,
        "python": sys.version.split()[0],
    }))


if __name__ == "__main__":
    main()
