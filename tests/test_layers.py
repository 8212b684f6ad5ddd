"""The packages import one way: controller, plant <- fmu_src <- build_scripts <- acrobat; cosim beside
them, knowing none of them.

Every module's imports are read with :mod:`ast`, those inside functions and classes too (an import
hidden in a function is still a dependency), and each is checked against the allowed graph below.
``plant`` stands on ``controller`` (the body and its inertia (2) are the controller's); the FMU
scripts in ``fmu_src/`` import each other by their top-level names (as inside an FMU's
``resources/``), which count as ``fmu_src``; ``build_scripts`` writes the system file with
``cosim``'s SSP writer.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: layer -> the layers its modules may import (itself included)
ALLOWED: dict[str, set[str]] = {
    "controller": {"controller"},
    "plant": {"plant", "controller"},
    "fmu_src": {"fmu_src", "controller", "plant"},
    "build_scripts": {"build_scripts", "fmu_src", "controller", "plant", "cosim"},
    "acrobat": {"acrobat", "build_scripts", "fmu_src", "controller", "plant", "cosim"},
    "cosim": {"cosim"},
}
LAYERS = tuple(ALLOWED)
#: the FMU scripts' top-level module names (fmu_src/*.py), imported as such inside an FMU
FMU_SCRIPT_NAMES = frozenset(p.stem for p in (ROOT / "fmu_src").glob("*.py") if p.stem != "__init__")


def _modules(layer: str) -> list[Path]:
    return sorted(p for p in (ROOT / layer).rglob("*.py") if "__pycache__" not in p.parts)


def _imported_layers(path: Path, layer: str) -> list[tuple[int, str, str]]:
    """``(line, imported name, its layer)`` for every import in ``path`` that names a project layer."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: inside its own package
                names = [layer]
            else:
                names = [node.module]
        else:
            continue
        for name in names:
            top = name.split(".")[0]
            target = top if top in ALLOWED else ("fmu_src" if top in FMU_SCRIPT_NAMES else None)
            if target is not None:
                found.append((node.lineno, name, target))
    return found


def test_the_layers_are_found():
    """The walk sees every package and the imports hidden in functions (a check that could not fail otherwise)."""
    for layer in LAYERS:
        assert _modules(layer), layer
    inside_functions = _imported_layers(ROOT / "acrobat" / "simulation.py", "acrobat")
    assert any(name.startswith("build_scripts") for _, name, _ in inside_functions)
    assert any(target == "fmu_src" for _, _, target in _imported_layers(ROOT / "fmu_src" / "acrobat_controller_fmu.py",
                                                                          "fmu_src"))


@pytest.mark.parametrize("layer", LAYERS)
def test_imports_run_one_way(layer):
    wrong = [f"{path.relative_to(ROOT)}:{line}: imports `{name}` ({target})"
             for path in _modules(layer) for line, name, target in _imported_layers(path, layer)
             if target not in ALLOWED[layer]]
    assert not wrong, f"`{layer}` may import only {sorted(ALLOWED[layer])}:\n" + "\n".join(wrong)


def test_cosim_knows_no_acrobat():
    """The master is generic: nothing of the law, the plant, the FMU scripts, the build or the application."""
    named = {target for path in _modules("cosim") for _, _, target in _imported_layers(path, "cosim")}
    assert named <= {"cosim"}, named
