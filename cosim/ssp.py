"""SSP files (System Structure and Parameterization 1.0) to and from :class:`cosim.System`.

Written files are flat: one top-level system, FMU components with connectors for their inputs and
outputs, connections between components, and each component's parameter values as an inline
``ssv:ParameterSet`` in its ``ParameterBindings``. No system-level connectors (libcosim rejects
them, FMI-FIELD-NOTES). Reading uses fmpy's own SSD parser (``fmpy.ssp.ssd.read_ssd``, which
validates against the SSP 1.0 schema).
"""
from __future__ import annotations

import math
import tempfile
import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

from fmpy import read_model_description

from .archive import open_archive, safe_extract, unsafe_entry
from .errors import ConfigurationError
from .system import Component, Connection, System

_NS = ('xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
       'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
       'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"')
_SSC_TYPE = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean", "String": "String"}


def _literal(kind: str, value) -> str:
    if kind == "Real":
        v = float(value)
        if not math.isfinite(v):
            raise ConfigurationError("parameter", value, "Real parameter values must be finite")
        return repr(v)
    if kind == "Integer":
        return str(int(value))
    if kind == "Boolean":
        if isinstance(value, str):
            return "true" if value.lower() in ("true", "1") else "false"
        return "true" if value else "false"
    return str(value)


def write_ssp(system: System, path: str | Path, *, start_time: float | None = None,
              stop_time: float | None = None) -> Path:
    """Write ``system`` as a flat ``.ssp`` archive (FMUs copied to ``resources/``); returns the path.

    ``start_time``/``stop_time`` go into ``ssd:DefaultExperiment`` when given.
    """
    path = Path(path)
    if path.suffix != ".ssp":
        raise ConfigurationError("write_ssp.path", str(path), "must end in .ssp")
    sources: dict[Path, str] = {}
    used: set[str] = set()
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<ssd:SystemStructureDescription {_NS} version="1.0" name={quoteattr(system.name)}>',
             f'  <ssd:System name={quoteattr(system.name)}>',
             '    <ssd:Elements>']
    for comp in system.components:
        fmu = comp.fmu_path.resolve()
        if not fmu.is_file():
            raise ConfigurationError(f"{comp.name}.fmu_path", str(comp.fmu_path), "no such file")
        if fmu not in sources:
            name = fmu.name if fmu.name not in used else f"{comp.name}_{fmu.name}"
            used.add(name)
            sources[fmu] = f"resources/{name}"
        md = read_model_description(str(fmu), validate=False)
        variables = {v.name: v for v in md.modelVariables}
        lines.append(f'      <ssd:Component name={quoteattr(comp.name)} type="application/x-fmu-sharedlibrary" '
                     f'source={quoteattr(sources[fmu])}>')
        connectors = [v for v in md.modelVariables if v.causality in ("input", "output") and v.type in _SSC_TYPE]
        if connectors:
            lines.append('        <ssd:Connectors>')
            for v in connectors:
                lines.append(f'          <ssd:Connector name={quoteattr(v.name)} kind="{v.causality}">'
                             f'<ssc:{_SSC_TYPE[v.type]}/></ssd:Connector>')
            lines.append('        </ssd:Connectors>')
        if comp.parameters:
            lines += ['        <ssd:ParameterBindings>', '          <ssd:ParameterBinding>',
                      '            <ssd:ParameterValues>',
                      # one set name in every component: ecos applies only the set of one name at
                      # initialization (measured with ecospy 0.7.2); libcosim applies any
                      '              <ssv:ParameterSet version="1.0" name="parameters">',
                      '                <ssv:Parameters>']
            for pname, value in comp.parameters.items():
                v = variables.get(pname)
                if v is None or v.type not in _SSC_TYPE:
                    raise ConfigurationError(f"{comp.name}.parameters", pname,
                                             f"no such variable of a supported type in {fmu.name}")
                kind = _SSC_TYPE[v.type]
                lines.append(f'                  <ssv:Parameter name={quoteattr(pname)}>'
                             f'<ssv:{kind} value={quoteattr(_literal(kind, value))}/></ssv:Parameter>')
            lines += ['                </ssv:Parameters>', '              </ssv:ParameterSet>',
                      '            </ssd:ParameterValues>', '          </ssd:ParameterBinding>',
                      '        </ssd:ParameterBindings>']
        lines.append('      </ssd:Component>')
    lines.append('    </ssd:Elements>')
    if system.connections:
        lines.append('    <ssd:Connections>')
        for c in system.connections:
            lines.append(f'      <ssd:Connection startElement={quoteattr(c.src_comp)} '
                         f'startConnector={quoteattr(c.src_var)} endElement={quoteattr(c.dst_comp)} '
                         f'endConnector={quoteattr(c.dst_var)}/>')
        lines.append('    </ssd:Connections>')
    lines.append('  </ssd:System>')
    if start_time is not None or stop_time is not None:
        attrs = "".join(f' {k}="{float(v)!r}"' for k, v in (("startTime", start_time), ("stopTime", stop_time))
                        if v is not None)
        lines.append(f'  <ssd:DefaultExperiment{attrs}/>')
    lines.append('</ssd:SystemStructureDescription>')
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", "\n".join(lines) + "\n")
        for fmu, arc in sources.items():
            zf.write(fmu, arc)
    return path


def _value(kind: str, literal: str, field: str):
    try:
        if kind == "Real":
            return float(literal)
        if kind in ("Integer", "Enumeration"):
            return int(literal)
        if kind == "Boolean":
            if literal not in ("true", "false", "1", "0"):
                raise ValueError(literal)
            return literal in ("true", "1")
        return literal
    except (TypeError, ValueError):
        raise ConfigurationError(field, literal, f"not a valid {kind} literal") from None


def read_ssp(path: str | Path, extract_to: str | Path | None = None) -> System:
    """Read a flat ``.ssp`` file into a :class:`System`.

    The FMUs are extracted to ``extract_to`` (default: a new temporary directory that lives as long
    as the process). Parameter values come from inline ``ssv:ParameterSet`` bindings and from
    ``.ssv`` files in the archive, on components (names relative to the component) and on the
    system (names 'component.variable'). System-level connectors and nested systems are rejected.
    """
    from fmpy.ssp.ssd import Component as SsdComponent, System as SsdSystem, read_ssd

    path = Path(path)
    if not path.is_file():
        raise ConfigurationError("read_ssp.path", str(path), "no such file")
    with open_archive(path, "read_ssp.path", "an SSP file") as zf:  # not a zip, unsafe entries: say so first
        if "SystemStructure.ssd" not in zf.namelist():
            raise ConfigurationError("read_ssp.path", str(path),
                                     "has no SystemStructure.ssd at the top of the archive (not an SSP file)")
    try:
        ssd = read_ssd(str(path), validate=True)
    except Exception as e:
        raise ConfigurationError("read_ssp.path", str(path), f"not a valid SSP 1.0 file: {e}") from None
    root = ssd.system
    if root.connectors:
        raise ConfigurationError("SystemStructure.ssd", f"system {root.name!r} connectors",
                                 "system-level connectors are not supported; connect components directly")
    with open_archive(path, "read_ssp.path", "an SSP file") as zf:
        entries = set(zf.namelist())
        for el in root.elements:
            source = getattr(el, "source", None)
            if not isinstance(el, SsdComponent) or source is None:
                continue
            problem = unsafe_entry(source) or (None if source in entries else "is not in the archive")
            if problem:
                fmus = sorted(e for e in entries if e.endswith(".fmu"))
                raise ConfigurationError(f"component {el.name}.source", source,
                                         f"{problem}; an SSP component names an FMU inside the .ssp "
                                         f"(it has: {', '.join(fmus) or 'no .fmu'})")
        dest = Path(extract_to) if extract_to is not None else Path(tempfile.mkdtemp(prefix="cosim_ssp_"))
        safe_extract(zf, dest)
    system_params: dict[str, dict] = {}
    for binding in root.parameterBindings:
        prefix = getattr(binding, "prefix", None) or ""
        for pset in binding.parameterValues:
            for p in pset.parameters:
                name = prefix + p.name
                comp, _, var = name.partition(".")
                system_params.setdefault(comp, {})[var] = _value(p.type, p.value, f"system parameter {name}")
    comps = []
    for el in root.elements:
        if isinstance(el, SsdSystem):
            raise ConfigurationError("SystemStructure.ssd", el.name, "nested systems are not supported")
        if not isinstance(el, SsdComponent):
            continue
        if el.source is None:
            raise ConfigurationError(f"component {el.name}", None, "needs a source FMU")
        params: dict = {}
        for binding in el.parameterBindings:
            prefix = getattr(binding, "prefix", None) or ""
            for pset in binding.parameterValues:
                for p in pset.parameters:
                    params[prefix + p.name] = _value(p.type, p.value, f"{el.name} parameter {p.name}")
        params.update(system_params.get(el.name, {}))
        comps.append(Component(el.name, dest / el.source, params))
    conns = [Connection(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in root.connections]
    for c in root.connections:
        if c.startElement is None or c.endElement is None:
            raise ConfigurationError("SystemStructure.ssd", f"{c.startConnector} -> {c.endConnector}",
                                     "connections to the system boundary are not supported")
    return System(tuple(comps), tuple(conns), root.name or "system")


def read_default_experiment(path: str | Path) -> tuple[float | None, float | None]:
    """``(startTime, stopTime)`` of the SSP file's ``ssd:DefaultExperiment`` (None where absent);
    fmpy's SSD reader does not read this element. Call after :func:`read_ssp` accepted the file."""
    from xml.etree import ElementTree

    path = Path(path)
    with open_archive(path, "read_ssp.path", "an SSP file") as zf:
        root = ElementTree.fromstring(zf.read("SystemStructure.ssd"))
    ns = "{http://ssp-standard.org/SSP1/SystemStructureDescription}"
    exp = root.find(f"{ns}DefaultExperiment")
    out = []
    for attr in ("startTime", "stopTime"):
        text = None if exp is None else exp.get(attr)
        out.append(None if text is None else _value("Real", text, f"DefaultExperiment.{attr}"))
    return out[0], out[1]


def fmpy_parameter_set(system: System):
    """The system's parameter values as one ``fmpy.ssp.ssd.ParameterSet`` with 'component.variable'
    names: ``fmpy.ssp.simulation.simulate_ssp`` ignores ParameterBindings and takes this instead."""
    from fmpy.ssp.ssd import Parameter, ParameterSet

    pset = ParameterSet(name="parameters")
    for comp in system.components:
        for name, value in comp.parameters.items():
            p = Parameter(name=f"{comp.name}.{name}")
            p.type = "Real" if isinstance(value, float) else ("Boolean" if isinstance(value, bool) else
                                                              ("Integer" if isinstance(value, int) else "String"))
            p.value = value
            pset.parameters.append(p)
    return pset
