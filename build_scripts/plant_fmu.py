"""Build AcrobatPlant.fmu: the plant of plant/ in C, compiled for linux64, win64 and darwin64, with its sources.

The C sources are laid out like the Modelica Reference-FMUs (``fmu_src/c/``): ``include/model.h`` (the
model interface), ``src/instance.c`` (what every FMI version's layer shares: logging, state-machine
checks, get/set checks, the saved state), ``src/fmi2Functions.c`` (the FMI 2.0 layer, co-simulation and
model exchange; these know nothing of acrobats) and ``AcrobatPlant/config.h`` + ``AcrobatPlant/model.c``
(the physics). The variable table is generated here from ``plant.FMU_VARIABLES`` into ``variables.h``
(value references, types, causalities, start values, min/max, units) together with the model's
constants from their Python definitions, and the modelDescription.xml is written from the same
table: C, Python and the model description cannot drift.

The archive (FMI 2.0 co-simulation, ``needsExecutionTool = false``)::

    modelDescription.xml
    binaries/linux64/AcrobatPlant.so      glibc >= 2.17, no libstdc++
    binaries/win64/AcrobatPlant.dll       KERNEL32 + the Universal C runtime
    binaries/darwin64/AcrobatPlant.dylib  universal: x86_64 and arm64
    sources/                              every file needed to compile it elsewhere (listed in SourceFiles)
    documentation/index.html

The FMI headers (``fmi2Functions.h`` ...) come from fmpy's copy of the standard's headers
(``fmpy/c-code``); as the standard asks, a source FMU does not carry them: the importing tool has its own.
"""
from __future__ import annotations

import hashlib
import html
import math
import shutil
import tempfile
import uuid
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import controller.body
import plant
import plant.dynamics
import plant.geometry
import plant.model
from fmu_src.model_description import model_description, model_description_3, to_bytes

from . import toolchain

__all__ = ["MODEL_NAME", "C_SOURCES", "EDITIONS", "variables_header", "plant_model_description",
           "plant_model_description_3", "build_plant_fmus", "build_plant_fmu"]

REPO = Path(__file__).resolve().parent.parent
C_DIR = REPO / "fmu_src" / "c"
MODEL_NAME = "AcrobatPlant"
#: the files of sources/ (flat), from fmu_src/c/; variables.h is generated beside them
SOURCE_FILES: dict[str, Path] = {
    "model.h": C_DIR / "include" / "model.h",
    "instance.h": C_DIR / "src" / "instance.h",
    "instance.c": C_DIR / "src" / "instance.c",
    "fmi2Functions.c": C_DIR / "src" / "fmi2Functions.c",
    "fmi3Functions.c": C_DIR / "src" / "fmi3Functions.c",
    "config.h": C_DIR / MODEL_NAME / "config.h",
    "model.c": C_DIR / MODEL_NAME / "model.c",
}
#: the FMI 2.0 archive's sources (the FMI 3.0 one has fmi3Functions.c instead)
C_SOURCES: dict[str, Path] = {k: v for k, v in SOURCE_FILES.items() if k != "fmi3Functions.c"}
COMPILED = ("fmi2Functions.c", "instance.c", "model.c")


def compiled_files(edition) -> tuple[str, ...]:
    """The ``.c`` files of an edition's ``sources/`` (listed in its model description for FMI 2.0)."""
    return (edition.layer, "instance.c", "model.c")


def edition_sources(edition) -> list[str]:
    """Every file of an edition's ``sources/`` except the generated variables.h."""
    return [n for n in SOURCE_FILES if not n.startswith("fmi") or n == edition.layer]
VERSION = "0.1.0"
DESCRIPTION = (
    "Two-link free-flying acrobat (Mita, Hyon, Nam 2001): constraint dynamics (3) with conserved angular "
    "momentum (1), exact flow per step for the joint rate held constant. Compiled C: needs nothing on the "
    "target (linux64 glibc >= 2.17, win64, darwin64 x86_64 + arm64; sources/ for any other platform)"
)
DEFAULT_EXPERIMENT = {"startTime": 0.0, "stopTime": 1.5, "stepSize": 0.01}
MODEL_EXCHANGE = {
    "needsExecutionTool": False,
    "completedIntegratorStepNotNeeded": True,  # no events, nothing to do after a step
    "canBeInstantiatedOnlyOncePerProcess": False,
    "canNotUseMemoryManagementFunctions": True,
    "canGetAndSetFMUstate": True,
    "canSerializeFMUstate": True,
    "providesDirectionalDerivative": False,
}
CO_SIMULATION = {
    "needsExecutionTool": False,
    # each doStep integrates exactly over whatever step it is given
    "canHandleVariableCommunicationStepSize": True,
    # inputs are held constant over a step (zero-order hold); no input derivatives
    "canInterpolateInputs": False,
    "maxOutputDerivativeOrder": 0,
    "canRunAsynchronuously": False,
    "canBeInstantiatedOnlyOncePerProcess": False,
    "canNotUseMemoryManagementFunctions": True,
    # the whole state is saved, restored and serialized exactly
    "canGetAndSetFMUstate": True,
    "canSerializeFMUstate": True,
    "providesDirectionalDerivative": False,
}

_TYPES = {"Real": "TypeReal", "Integer": "TypeInteger", "Boolean": "TypeBoolean"}
_CAUSALITIES = {"parameter": "CausalityParameter", "input": "CausalityInput", "output": "CausalityOutput",
                "local": "CausalityLocal"}


def _c_double(value: float | None, missing: str) -> str:
    if value is None:
        return missing
    value = float(value)
    if math.isinf(value):
        return "HUGE_VAL" if value > 0 else "-HUGE_VAL"
    return repr(value)


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _constants() -> dict[str, float]:
    """The reference model's constants that the C model uses, from their Python definitions."""
    low, high = controller.body.BODY_RANGE
    return {
        "TWO_PI": 2.0 * math.pi,
        "PI": math.pi,
        "FOLD_SLACK": plant.model.FOLD_SLACK,
        "ANGLE_SLACK": plant.model.ANGLE_SLACK,
        "NEGLIGIBLE_MOVE": plant.dynamics.NEGLIGIBLE_MOVE,
        "BODY_MIN": low,
        "BODY_MAX": high,
        "BODY_DRAW_FACTOR": plant.geometry.BODY_DRAW_FACTOR,
        "LEG_DRAW_FACTOR": plant.geometry.LEG_DRAW_FACTOR,
    }


def variables_header(token: str, variables=plant.FMU_VARIABLES) -> str:
    """``variables.h``: the value references, the table, min/max, the constants and the token."""
    lines = [
        "/* Generated by build_scripts/plant_fmu.py from plant/variables.py (FMU_VARIABLES): do not edit. */",
        "#ifndef VARIABLES_H",
        "#define VARIABLES_H",
        "",
        "#include <math.h>",
        "",
        f"#define INSTANTIATION_TOKEN {_c_string(token)}",
        f"#define N_VARIABLES {len(variables)}",
        "",
    ]
    lines += [f"#define {name} {value!r}" for name, value in _constants().items()]
    lines += ["", "enum {"]
    lines += [f"    vr_{v.name} = {i}," for i, v in enumerate(variables)]
    lines += ["};", "", "static const VariableInfo VARIABLES[N_VARIABLES] = {"]
    for v in variables:
        start = float(v.start)
        lines.append(f"    {{{_c_string(v.name)}, {_TYPES[v.type]}, {_CAUSALITIES[v.causality]}, "
                     f"{'true' if v.variability == 'fixed' else 'false'}, {_c_double(start, '0.0')}, {_c_string(v.unit)}}},")
    lines += ["};", "", "static const double VARIABLE_MIN[N_VARIABLES] = {"]
    lines += [f"    {_c_double(v.min, '-HUGE_VAL')}, /* {v.name} */" for v in variables]
    lines += ["};", "", "static const double VARIABLE_MAX[N_VARIABLES] = {"]
    lines += [f"    {_c_double(v.max, 'HUGE_VAL')}, /* {v.name} */" for v in variables]
    lines += ["};", "", "#endif /* VARIABLES_H */", ""]
    return "\n".join(lines)


def _token(edition=None) -> str:
    """A GUID that changes whenever the table or a C source changes (the same sources, the same GUID)."""
    digest = hashlib.sha256()
    digest.update((edition.fmi_version if edition else "2.0").encode())
    digest.update(repr(plant.FMU_VARIABLES).encode())
    digest.update(repr(sorted(CO_SIMULATION.items())).encode() + repr(sorted(MODEL_EXCHANGE.items())).encode())
    digest.update(repr(plant.STATES).encode() + repr(plant.STATE_DEPENDENCIES).encode())
    digest.update(repr(sorted(_constants().items())).encode())
    for name, path in sorted(SOURCE_FILES.items()):
        digest.update(name.encode() + b"\0" + path.read_bytes())
    return "{" + str(uuid.UUID(bytes=digest.digest()[:16], version=5)) + "}"


def plant_model_description(token: str) -> bytes:
    """modelDescription.xml of AcrobatPlant.fmu, from ``plant.FMU_VARIABLES``."""
    root = model_description(guid=token, description=DESCRIPTION, co_simulation=CO_SIMULATION,
                             model_exchange=MODEL_EXCHANGE, source_files=COMPILED, **_table_parts())
    return to_bytes(root)


def _table_parts() -> dict:
    """What both FMI versions' model descriptions take from plant/ and this recipe alike."""
    return dict(
        model_name=MODEL_NAME,
        version=VERSION,
        generation_tool=f"acrobat {VERSION} (build_scripts/plant_fmu.py, Zig {toolchain.ZIG_VERSION})",
        variables=plant.FMU_VARIABLES,
        units=plant.UNIT_DEFINITIONS,
        default_experiment=DEFAULT_EXPERIMENT,
        feedthrough=plant.FEEDTHROUGH,
        states=plant.STATES,
        state_dependencies=plant.STATE_DEPENDENCIES,
    )


CO_SIMULATION_3 = {
    "canHandleVariableCommunicationStepSize": True,
    "canGetAndSetFMUState": True,
    "canSerializeFMUState": True,
    "hasEventMode": False,  # the model has no events and no clocks
    "providesIntermediateUpdate": False,
    "canReturnEarlyAfterIntermediateUpdate": False,
    "maxOutputDerivativeOrder": 0,
    "providesDirectionalDerivatives": False,
    "providesAdjointDerivatives": False,
}
MODEL_EXCHANGE_3 = {
    "needsCompletedIntegratorStep": False,
    "canGetAndSetFMUState": True,
    "canSerializeFMUState": True,
    "providesDirectionalDerivatives": False,
    "providesAdjointDerivatives": False,
}
#: the value reference of FMI 3.0's independent variable ``time`` (after the table's)
TIME_VALUE_REFERENCE = len(plant.FMU_VARIABLES)


def plant_model_description_3(token: str) -> bytes:
    """modelDescription.xml of AcrobatPlant3.fmu (FMI 3.0), from the same table."""
    description = DESCRIPTION.replace("linux64 glibc >= 2.17, win64, darwin64 x86_64 + arm64",
                                      "x86_64/aarch64 Linux glibc >= 2.17, x86_64 Windows, x86_64/aarch64 macOS")
    root = model_description_3(token=token, description=description, co_simulation=CO_SIMULATION_3,
                               model_exchange=MODEL_EXCHANGE_3, time_value_reference=TIME_VALUE_REFERENCE,
                               **_table_parts())
    return to_bytes(root)


def fmi_headers() -> Path:
    """The FMI 2.0 and 3.0 standard headers (fmpy's copy, ``fmpy/c-code``)."""
    import fmpy  # noqa: PLC0415  (only the build needs it)

    path = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (path / "fmi2Functions.h").is_file():
        raise toolchain.ToolchainError(f"the FMI 2.0 headers are not in {path}: reinstall fmpy")
    return path


def _documentation(edition) -> str:
    rows = "\n".join(
        f"<tr><td><code>{html.escape(v.name)}</code></td><td>{i}</td><td>{v.causality}</td><td>{v.type}</td>"
        f"<td>{html.escape(v.unit)}</td><td>{html.escape(str(v.start)) if v.causality != 'output' else ''}</td>"
        f"<td>{html.escape(v.description)}</td></tr>"
        for i, v in enumerate(plant.FMU_VARIABLES)
    )
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{MODEL_NAME}</title></head><body>
<h1>{MODEL_NAME}</h1>
<p>{html.escape(DESCRIPTION)}.</p>
<p>FMI {edition.fmi_version}, Co-Simulation and Model Exchange. Needs nothing on the target: compiled C
with no interpreter, binaries for {", ".join(edition.platforms)} (Linux: glibc 2.17 or newer; Windows 10 or
newer). Any other platform: compile <code>sources/{"</code>, <code>sources/".join(compiled_files(edition))}</code>
with the FMI {edition.fmi_version} headers as a shared library named {MODEL_NAME}.</p>
<p>Each <code>DoStep</code> is the exact flow of (3) for the joint rate <code>u</code> held constant over
the step, so the result does not depend on the step size. With <code>apply_switch = true</code> the
announced changes of <code>u</code> (<code>t_switch</code>, <code>u_after</code>, ... from
AcrobatController's outputs of the same names) are applied inside the step that contains them, which keeps a
coupled run exact on any communication grid. A bad parameter is refused at
<code>ExitInitializationMode</code> (Error, the log names it and the allowed range); a non-finite
input is refused at <code>DoStep</code>; a non-finite output is never returned as OK. In Model Exchange
the states are <code>psi</code>, <code>theta</code> with the derivatives <code>psi_dot</code>,
<code>theta_dot</code> of (3); there are no events.</p>
<table border="1"><tr><th>name</th><th>value reference</th><th>causality</th><th>type</th><th>unit</th>
<th>start</th><th>description</th></tr>
{rows}
</table></body></html>
"""


@dataclass(frozen=True)
class Edition:
    """One FMI version's archive of the plant: its file, its FMI layer, its platforms, its description."""

    fmi_version: str
    file_name: str
    layer: str  #: the FMI layer's source in sources/
    platforms: dict
    describe: Callable[[str], bytes]  #: token -> modelDescription.xml


EDITIONS: dict[str, Edition] = {
    "AcrobatPlant": Edition("2.0", "AcrobatPlant.fmu", "fmi2Functions.c", toolchain.PLATFORMS,
                            lambda token: plant_model_description(token)),
    "AcrobatPlant3": Edition("3.0", "AcrobatPlant3.fmu", "fmi3Functions.c", toolchain.PLATFORMS_FMI3,
                             lambda token: plant_model_description_3(token)),
}


def build_plant_fmus(out_dir: str | Path, names=tuple(EDITIONS)) -> dict[str, Path]:
    """Write the plant's archives (default both: ``AcrobatPlant.fmu``, FMI 2.0, and ``AcrobatPlant3.fmu``,
    FMI 3.0) into ``out_dir``; returns ``{name: path}``.

    Every compile of every edition runs in parallel; each archive is written to a temporary name and
    renamed, so a failed build never leaves a partial FMU under the final name. ``ToolchainError``
    names the target and the compiler's first lines when a compile fails.
    """
    toolchain.zig_version()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    headers = fmi_headers()
    with tempfile.TemporaryDirectory(prefix="acrobat_plant_") as tmp:
        staged = {}
        for name in names:
            edition = EDITIONS[name]
            token = _token(edition)
            stage = Path(tmp) / name / "fmu"
            sources = stage / "sources"
            sources.mkdir(parents=True)
            for file_name in edition_sources(edition):
                shutil.copy2(SOURCE_FILES[file_name], sources / file_name)
            (sources / "variables.h").write_text(variables_header(token))
            jobs = []
            for platform, targets in edition.platforms.items():
                for target in targets:
                    output = Path(tmp) / name / "thin" / target.triple / f"{MODEL_NAME}{target.suffix}"
                    jobs.append((platform, toolchain.compile_shared(
                        target, [sources / f for f in compiled_files(edition)], [sources, headers], output)))
            staged[name] = (edition, token, stage, jobs)
        errors, built = [], {}
        for name, (edition, token, stage, jobs) in staged.items():
            binaries: dict[str, list[Path]] = {}
            for platform, job in jobs:
                try:
                    binaries.setdefault(platform, []).append(toolchain.finish(job))
                except toolchain.ToolchainError as exc:
                    errors.append(str(exc))
            if errors:
                continue
            for platform, files in binaries.items():
                target = stage / "binaries" / platform / files[0].name
                if len(files) > 1:
                    toolchain.write_universal_macho(files, target)
                else:
                    target.parent.mkdir(parents=True, exist_ok=True)
                    shutil.copy2(files[0], target)
            (stage / "modelDescription.xml").write_bytes(edition.describe(token))
            (stage / "documentation").mkdir()
            (stage / "documentation" / "index.html").write_text(_documentation(edition))
            built[name] = _archive(stage, out / edition.file_name)
        if errors:
            raise toolchain.ToolchainError(errors[0])
    return built


def _archive(stage: Path, target: Path) -> Path:
    partial = target.with_name(f".{target.name}.partial")
    with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as archive:
        for path in sorted(stage.rglob("*")):
            if path.is_file():
                archive.write(path, path.relative_to(stage).as_posix())
    partial.replace(target)
    return target


def build_plant_fmu(out_dir: str | Path) -> Path:
    """Only ``out_dir/AcrobatPlant.fmu`` (FMI 2.0): :func:`build_plant_fmus` for that edition."""
    return build_plant_fmus(out_dir, ("AcrobatPlant",))["AcrobatPlant"]
