"""Shared helper of the master's test FMUs (shipped inside each of them as a project file).

Every test FMU carries an identical copy, so the shared ``sys.modules`` entry of pythonfmu's
single interpreter (docs/fmi-findings.md) always holds the same code.
"""
from __future__ import annotations

from pathlib import Path
from xml.etree.ElementTree import Element


def guard_runtime_exit(resources: str | None) -> None:
    """Install the controller FMU's exit guard for this FMU's pythonfmu runtime (pythonfmu 0.7.0
    writes to freed memory at a process's exit, docs/fmi-findings.md). The guard's module is shipped
    beside this file (tests/master_test_fmus.py); pythonfmu's builder instantiates the slave from
    ``tests/fmus`` itself, where there is no runtime to guard."""
    if resources and (Path(resources) / "acrobat_fmu_workarounds.py").is_file():
        from acrobat_fmu_workarounds import guard_runtime_exit as guard

        guard(resources)


def declare_output_dependencies(root: Element, dependencies: dict[str, list[str]]) -> Element:
    """Write ``ModelStructure/Outputs/Unknown@dependencies`` (FMI 2.0 section 2.2.8).

    ``dependencies`` maps an output name to the input names it depends on directly; an empty
    list declares "no direct feedthrough". Outputs not named keep pythonfmu's default (no
    attribute: the importer must assume a dependency on every input).
    """
    names = [v.get("name") for v in root.find("ModelVariables")]
    outputs = root.find("ModelStructure/Outputs")
    for unknown in outputs:
        name = names[int(unknown.get("index")) - 1]
        if name in dependencies:
            unknown.set("dependencies", " ".join(str(names.index(d) + 1) for d in dependencies[name]))
    return root
