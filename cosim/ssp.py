"""SSP files (System Structure and Parameterization 1.0) to and from :class:`cosim.System`.

Written files are flat: one top-level system, FMU components with connectors for their inputs and
outputs, connections between components (a linear map as ``ssc:LinearTransformation`` with
``suppressUnitConversion``), and each component's parameter values as an inline
``ssv:ParameterSet`` in its ``ParameterBindings``. No system-level connectors (libcosim rejects
them, docs/fmi-findings.md). Reading validates with fmpy's SSD parser (``fmpy.ssp.ssd.read_ssd``,
the SSP 1.0 schema), then walks the document itself: fmpy's reader models the document but applies
none of it (units, transformations, mappings), and nothing may be dropped silently. What is
implemented and what is refused: docs/ssp-support.md.
"""
from __future__ import annotations

import math
import tempfile
import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

from fmpy import read_model_description

from .archive import check_xml_sizes, open_archive, safe_extract, unsafe_entry
from .errors import ConfigurationError
from .system import Component, Connection, System

_NS = ('xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
       'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
       'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"')
#: FMU variable type -> SSP connector type (FMI 3.0's Float64 and Int32 are SSP's Real and Integer)
_SSC_TYPE = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean", "String": "String",
             "Float64": "Real", "Int32": "Integer"}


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
            head = (f'      <ssd:Connection startElement={quoteattr(c.src_comp)} '
                    f'startConnector={quoteattr(c.src_var)} endElement={quoteattr(c.dst_comp)} '
                    f'endConnector={quoteattr(c.dst_var)}')
            if c.is_identity:
                lines.append(head + '/>')
            else:  # exact: the master reads it back bit for bit (repr floats)
                lines += [head + ' suppressUnitConversion="true">',
                          f'        <ssc:LinearTransformation factor="{c.factor!r}" offset="{c.offset!r}"/>',
                          '      </ssd:Connection>']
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


# --- what the reader understands: every SSP 1.0 element and attribute, implemented or refused ------
_SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
_SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
_SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
_PREFIX = {_SSD: "ssd", _SSC: "ssc", _SSV: "ssv", "http://ssp-standard.org/SSP1/SystemStructureParameterMapping": "ssm",
           "http://ssp-standard.org/SSP1/SystemStructureSignalDictionary": "ssb"}
_BASE = {"id", "description"}
_TOP = _BASE | {"version", "name", "author", "fileversion", "copyright", "license", "generationTool",
                "generationDateAndTime"}
#: element -> the attributes it may carry. Each is implemented as SSP 1.0 says (docs/ssp-support.md).
_KNOWN = {
    "ssd:SystemStructureDescription": _TOP, "ssd:System": _BASE | {"name"}, "ssd:Elements": set(),
    "ssd:Component": _BASE | {"name", "type", "source", "implementation"}, "ssd:Connectors": set(),
    "ssd:Connector": _BASE | {"name", "kind"}, "ssc:Real": {"unit"}, "ssc:Integer": set(), "ssc:Boolean": set(),
    "ssc:String": set(), "ssc:Enumeration": {"name"}, "ssd:Connections": set(),
    "ssd:Connection": _BASE | {"startElement", "startConnector", "endElement", "endConnector",
                               "suppressUnitConversion"},
    "ssc:LinearTransformation": {"factor", "offset"}, "ssd:ParameterBindings": set(),
    "ssd:ParameterBinding": _BASE | {"type", "source", "sourceBase", "prefix"}, "ssd:ParameterValues": set(),
    "ssd:DefaultExperiment": {"startTime", "stopTime"}, "ssd:Units": set(), "ssv:Units": set(),
    "ssc:Unit": _BASE | {"name"}, "ssc:BaseUnit": {"kg", "m", "s", "A", "K", "mol", "cd", "rad", "factor", "offset"},
    "ssd:Enumerations": set(), "ssv:Enumerations": set(), "ssc:Enumeration@def": _BASE | {"name"},
    "ssc:Item": {"name", "value"},
    "ssv:ParameterSet": _TOP, "ssv:Parameters": set(), "ssv:Parameter": _BASE | {"name"},
    "ssv:Real": {"value", "unit"}, "ssv:Integer": {"value"}, "ssv:Boolean": {"value"}, "ssv:String": {"value"},
}
#: subtrees with no effect on what is simulated (SSP 1.0: graphics and tool annotations), skipped whole
_NO_EFFECT = {"ssc:Annotations", "ssd:Annotations", "ssv:Annotations", "ssd:ElementGeometry", "ssd:ConnectorGeometry", "ssd:ConnectionGeometry",
              "ssd:SystemGeometry", "ssd:GraphicalElements"}
#: elements that change what is simulated and are not implemented: refused by name
_REFUSED = {
    "ssd:ParameterMapping": "parameter mappings (.ssm) are not implemented; give the values in a ParameterSet",
    "ssc:BooleanMappingTransformation": "mapping transformations are not implemented (LinearTransformation is)",
    "ssc:IntegerMappingTransformation": "mapping transformations are not implemented (LinearTransformation is)",
    "ssc:EnumerationMappingTransformation": "mapping transformations are not implemented (LinearTransformation is)",
    "ssd:SignalDictionaries": "signal dictionaries are not implemented; connect components directly",
    "ssd:SignalDictionaryReference": "signal dictionaries are not implemented; connect components directly",
    "ssc:Binary": "Binary connectors are not implemented",
    "ssv:Binary": "Binary parameter values are not implemented",
    "ssv:Enumeration": "Enumeration parameter values are not implemented; give the Integer value",
}


def _qname(el) -> str:
    tag = el.tag if isinstance(el.tag, str) else ""
    if tag.startswith("{"):
        ns, _, local = tag[1:].partition("}")
        return f"{_PREFIX.get(ns, ns)}:{local}"
    return tag


def _walk(el, where: str, parent: str = "") -> None:
    """Every element and attribute below ``el`` is one the reader implements, or a refusal naming it."""
    name = _qname(el)
    if name in _NO_EFFECT:
        return
    key = "ssc:Enumeration@def" if name == "ssc:Enumeration" and parent.endswith(":Enumerations") else name
    if name in _REFUSED:
        raise ConfigurationError(where, f"<{name}>", _REFUSED[name])
    if key not in _KNOWN:
        raise ConfigurationError(where, f"<{name}>", "an element this master does not implement (nothing is "
                                                     "ignored; see docs/ssp-support.md)")
    for attr in el.attrib:
        if attr not in _KNOWN[key]:
            raise ConfigurationError(where, f"<{name} {attr}=...>", "an attribute this master does not implement "
                                                                     "(nothing is ignored; see docs/ssp-support.md)")
    for child in el:
        if isinstance(child.tag, str):
            _walk(child, where, name)


def _units(container, where: str) -> dict:
    """``name -> (exponents, factor, offset)`` of the ``ssc:Unit`` definitions under ``container``."""
    out = {}
    if container is None:
        return out
    for unit in container.findall(f"{{{_SSC}}}Unit"):
        base = unit.find(f"{{{_SSC}}}BaseUnit")
        attrs = base.attrib if base is not None else {}
        try:
            exps = tuple(int(attrs.get(k, 0)) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad"))
            factor, offset = float(attrs.get("factor", 1.0)), float(attrs.get("offset", 0.0))
        except ValueError as e:
            raise ConfigurationError(where, f"unit {unit.get('name')!r}", f"bad BaseUnit ({e})") from None
        if not (math.isfinite(factor) and math.isfinite(offset)) or factor == 0.0:
            raise ConfigurationError(where, f"unit {unit.get('name')!r}", "BaseUnit factor must be finite and "
                                                                          "nonzero, offset finite")
        out[unit.get("name")] = (exps, factor, offset)
    return out


def _fmu_unit(var, md):
    """The FMU variable's unit name and its (exponents, factor, offset) if modelDescription defines it."""
    name = var.unit or (var.declaredType.unit if var.declaredType is not None else None)
    if not name:
        return None, None
    for u in md.unitDefinitions:
        if u.name == name and u.baseUnit is not None:
            b = u.baseUnit
            return name, ((b.kg, b.m, b.s, b.A, b.K, b.mol, b.cd, b.rad), float(b.factor), float(b.offset))
    return name, None


def _conversion(src_unit, src_def, dst_unit, dst_def, what: str, where: str) -> tuple[float, float]:
    """``(a, b)`` with value_in_dst = a * value_in_src + b (both through the SI base unit:
    base = factor * value + offset, SSP 1.0 ssc:BaseUnit and FMI 2.0 BaseUnit alike)."""
    if src_unit is None or dst_unit is None or src_unit == dst_unit:
        if src_unit is not None and dst_unit is None:
            raise ConfigurationError(where, f"{what} unit {src_unit!r}", "the FMU variable declares no unit to "
                                     "convert to; give the value in the FMU's own terms, without a unit")
        return 1.0, 0.0
    for unit, definition in ((src_unit, src_def), (dst_unit, dst_def)):
        if definition is None:
            raise ConfigurationError(where, f"{what} unit {unit!r}", "no definition (ssc:Unit with a BaseUnit) to "
                                     "convert with; define it in the file's Units")
    if src_def[0] != dst_def[0]:
        raise ConfigurationError(where, f"{what} unit {src_unit!r} -> {dst_unit!r}",
                                 "the units have different dimensions (BaseUnit exponents); cannot convert")
    a = src_def[1] / dst_def[1]
    return a, (src_def[2] - dst_def[2]) / dst_def[1]


_SSV_KIND = {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean", "String": "String"}
_FMU_KIND = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean", "String": "String",
             "Float64": "Real", "Int32": "Integer"}


def _parameter_sets(binding, zf, entries, where: str):
    """The ``ssv:ParameterSet`` elements of one ParameterBinding (inline or from its .ssv file),
    each with the unit definitions visible to it and the name of the file it is in."""
    from xml.etree import ElementTree

    if binding.get("type", "application/x-ssp-parameter-set") != "application/x-ssp-parameter-set":
        raise ConfigurationError(where, f"ParameterBinding type {binding.get('type')!r}",
                                 "only application/x-ssp-parameter-set is implemented")
    if binding.get("sourceBase", "SSD") != "SSD":
        raise ConfigurationError(where, f"ParameterBinding sourceBase {binding.get('sourceBase')!r}",
                                 "only sourceBase=\"SSD\" (a file in the .ssp) is implemented")
    sets = []
    inline = binding.find(f"{{{_SSD}}}ParameterValues")
    source = binding.get("source")
    if source is not None:
        problem = unsafe_entry(source) or (None if source in entries else "is not in the archive")
        if problem:
            raise ConfigurationError(where, f"ParameterBinding source {source!r}", problem)
        try:
            doc = ElementTree.fromstring(zf.read(source))
        except ElementTree.ParseError as e:
            raise ConfigurationError(source, "XML", f"not well-formed: {e}") from None
        if _qname(doc) != "ssv:ParameterSet":
            raise ConfigurationError(source, f"<{_qname(doc)}>", "a parameter binding's source must be an "
                                                                  "ssv:ParameterSet (.ssv)")
        _walk(doc, source)
        sets.append((doc, source))
    if inline is not None:
        sets += [(ps, where) for ps in inline.findall(f"{{{_SSV}}}ParameterSet")]
    return sets


def _parameter_value(param, var, md, units, field: str):
    """An ``ssv:Parameter``'s value for FMU variable ``var``: types must match, units converted;
    ``field`` names it in a refusal ('src parameter t_on')."""
    typed = next((c for c in param if isinstance(c.tag, str) and _qname(c).startswith("ssv:")), None)
    kind = _qname(typed).split(":", 1)[1] if typed is not None else None
    name = param.get("name")
    fmu_kind = _FMU_KIND.get(var.type)
    if kind not in _SSV_KIND or _SSV_KIND[kind] != fmu_kind:
        literal = typed.get("value") if typed is not None else None
        raise ConfigurationError(field, f"<ssv:{kind} value={literal!r}>",
                                 f"the FMU variable {name} is {var.type}: give an ssv:{fmu_kind} value (types must "
                                 "match; nothing is converted between types)")
    value = _value(kind, typed.get("value"), field)
    if kind == "Real":
        unit = typed.get("unit")
        fmu_unit, fmu_def = _fmu_unit(var, md)
        if unit is not None and unit != fmu_unit and unit not in units:
            raise ConfigurationError(field, f"unit {unit!r}", "not defined in the file's Units (SSP 1.0: a unit "
                                                              "must reference a unit definition)")
        a, b = _conversion(unit, units.get(unit), fmu_unit, fmu_def or units.get(fmu_unit), "value", field)
        value = a * value + b
    return value


def read_ssp(path: str | Path, extract_to: str | Path | None = None) -> System:
    """Read a flat ``.ssp`` file into a :class:`System`.

    The FMUs are extracted to ``extract_to`` (default: a new temporary directory that lives as long
    as the process). Every SSP 1.0 element and attribute that changes what is simulated is either
    implemented as the standard says or refused with one line naming it (docs/ssp-support.md):
    parameter values come from inline ``ssv:ParameterSet`` bindings and from ``.ssv`` files in the
    archive, on components (names relative to the component) and on the system (names
    'component.variable', each naming a component and a variable that exist), with their types
    checked against the FMU's and Real values converted from their unit to the FMU variable's;
    connections carry unit conversion and ``LinearTransformation`` as ``Connection.factor/offset``.
    System-level connectors, nested systems, parameter mappings, mapping transformations and
    signal dictionaries are refused.
    """
    from xml.etree import ElementTree

    from fmpy.ssp.ssd import read_ssd

    path = Path(path)
    if not path.is_file():
        raise ConfigurationError("read_ssp.path", str(path), "no such file" if not path.exists() else
                                 "not a regular file (give the .ssp archive)")
    with open_archive(path, "read_ssp.path", "an SSP file") as zf:  # not a zip, unsafe entries: say so first
        check_xml_sizes(zf, "read_ssp.path", path)
        if "SystemStructure.ssd" not in zf.namelist():
            raise ConfigurationError("read_ssp.path", str(path),
                                     "has no SystemStructure.ssd at the top of the archive (not an SSP file)")
    try:
        read_ssd(str(path), validate=True)  # the SSP 1.0 schema, with fmpy's own parser
    except Exception as e:
        raise ConfigurationError("read_ssp.path", str(path), f"not a valid SSP 1.0 file: {e}") from None
    where = "SystemStructure.ssd"
    q = lambda local: f"{{{_SSD}}}{local}"  # noqa: E731
    with open_archive(path, "read_ssp.path", "an SSP file") as zf:
        doc = ElementTree.fromstring(zf.read(where))
        _walk(doc, where)
        root = doc.find(q("System"))
        if root.find(q("Connectors")) is not None:
            raise ConfigurationError(where, f"system {root.get('name')!r} connectors",
                                     "system-level connectors are not supported; connect components directly")
        elements = root.find(q("Elements"))
        elements = list(elements) if elements is not None else []
        for el in elements:
            if _qname(el) == "ssd:System":
                raise ConfigurationError(where, el.get("name"), "nested systems are not supported")
        components = [el for el in elements if _qname(el) == "ssd:Component"]
        entries = set(zf.namelist())
        for el in components:
            source = el.get("source")
            kind = el.get("type", "application/x-fmu-sharedlibrary")
            if kind != "application/x-fmu-sharedlibrary":
                raise ConfigurationError(f"component {el.get('name')}.type", kind,
                                         "only FMU components (application/x-fmu-sharedlibrary) are implemented")
            if el.get("implementation", "any") not in ("any", "CoSimulation"):
                raise ConfigurationError(f"component {el.get('name')}.implementation", el.get("implementation"),
                                         "this master runs FMUs as co-simulation (any or CoSimulation)")
            problem = unsafe_entry(source) or (None if source in entries else "is not in the archive")
            if problem:
                fmus = sorted(e for e in entries if e.endswith(".fmu"))
                raise ConfigurationError(f"component {el.get('name')}.source", source,
                                         f"{problem}; an SSP component names an FMU inside the .ssp "
                                         f"(it has: {', '.join(fmus) or 'no .fmu'})")
        dest = Path(extract_to) if extract_to is not None else Path(tempfile.mkdtemp(prefix="cosim_ssp_"))
        safe_extract(zf, dest)
        ssd_units = _units(doc.find(q("Units")), where)
        mds, connectors = {}, {}
        for el in components:
            cname = el.get("name")
            try:
                mds[cname] = read_model_description(str(dest / el.get("source")), validate=False)
            except Exception as e:
                raise ConfigurationError(f"component {cname}.source", el.get("source"),
                                         f"not a readable FMU: {e}") from None
            variables = {v.name: v for v in mds[cname].modelVariables}
            connectors[cname] = {}
            for conn in el.findall(f"{q('Connectors')}/{q('Connector')}"):
                v = variables.get(conn.get("name"))
                if v is None:
                    raise ConfigurationError(where, f"connector {cname}.{conn.get('name')}",
                                             f"the FMU {Path(el.get('source')).name} has no such variable")
                typed = next((c for c in conn if isinstance(c.tag, str) and _qname(c).startswith("ssc:")), None)
                ckind = _qname(typed).split(":", 1)[1] if typed is not None else None
                if ckind is not None and {"Enumeration": "Integer"}.get(ckind, ckind) != _FMU_KIND.get(v.type):
                    raise ConfigurationError(where, f"connector {cname}.{v.name} <ssc:{ckind}>",
                                             f"the FMU variable is {v.type} (types must match)")
                unit = typed.get("unit") if typed is not None else None
                fmu_unit, fmu_def = _fmu_unit(v, mds[cname])
                if unit is not None and fmu_unit is not None and unit != fmu_unit:
                    raise ConfigurationError(where, f"connector {cname}.{v.name} unit {unit!r}",
                                             f"the FMU variable's unit is {fmu_unit!r}; a connector takes the "
                                             "FMU's unit (convert on the connection)")
                if unit is not None and unit not in ssd_units and unit != fmu_unit:
                    raise ConfigurationError(where, f"connector {cname}.{v.name} unit {unit!r}",
                                             "not defined in the file's Units (SSP 1.0: a unit must reference a "
                                             "unit definition)")
                connectors[cname][v.name] = unit
        system_params: dict[str, dict] = {}
        for binding in root.findall(f"{q('ParameterBindings')}/{q('ParameterBinding')}"):
            prefix = binding.get("prefix", "")
            for pset, origin in _parameter_sets(binding, zf, entries, f"system {root.get('name')} parameters"):
                units = {**ssd_units, **_units(pset.find(f"{{{_SSV}}}Units"), origin)}
                for p in pset.iter(f"{{{_SSV}}}Parameter"):
                    name = prefix + p.get("name")
                    comp, _, var = name.partition(".")
                    field = "system parameter" + (f" (in {origin})" if origin.endswith(".ssv") else "")
                    if comp not in mds or not var:
                        raise ConfigurationError(field, name, "a system-level name is 'component.variable' with a "
                                                              "component of the system (" + ", ".join(mds) + ")")
                    v = next((x for x in mds[comp].modelVariables if x.name == var), None)
                    if v is None:
                        raise ConfigurationError(field, name, f"component {comp} has no such variable; it has: "
                                                 + ", ".join(x.name for x in mds[comp].modelVariables))
                    system_params.setdefault(comp, {})[var] = _parameter_value(p, v, mds[comp], units,
                                                                               f"{field} {name}")
        comps = []
        for el in components:
            cname = el.get("name")
            md = mds[cname]
            variables = {v.name: v for v in md.modelVariables}
            params: dict = {}
            for binding in el.findall(f"{q('ParameterBindings')}/{q('ParameterBinding')}"):
                prefix = binding.get("prefix", "")
                for pset, origin in _parameter_sets(binding, zf, entries, f"component {cname} parameters"):
                    units = {**ssd_units, **_units(pset.find(f"{{{_SSV}}}Units"), origin)}
                    for p in pset.iter(f"{{{_SSV}}}Parameter"):
                        name = prefix + p.get("name")
                        v = variables.get(name)
                        where_from = f" (in {origin})" if origin.endswith(".ssv") else ""
                        if v is None:
                            raise ConfigurationError(f"{cname}.parameters{where_from}", f"{cname}.{name}",
                                                     f"no such variable in {Path(el.get('source')).name}; it has: "
                                                     + ", ".join(variables))
                        params[name] = _parameter_value(p, v, md, units, f"{cname} parameter {name}{where_from}")
            params.update(system_params.get(cname, {}))
            comps.append(Component(cname, dest / el.get("source"), params))
    conns = []
    for c in root.findall(f"{q('Connections')}/{q('Connection')}"):
        se, sc, ee, ec = c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector")
        if se is None or ee is None:
            raise ConfigurationError(where, f"{sc} -> {ec}", "connections to the system boundary are not supported")
        label = f"connection {se}.{sc} -> {ee}.{ec}"
        if se not in mds or ee not in mds:
            conns.append(Connection(se, sc, ee, ec))  # System names the unknown component
            continue
        vs = next((v for v in mds[se].modelVariables if v.name == sc), None)
        ve = next((v for v in mds[ee].modelVariables if v.name == ec), None)
        if vs is None or ve is None:
            conns.append(Connection(se, sc, ee, ec))  # the master names the unknown variable
            continue
        a, b = 1.0, 0.0
        if vs.type == "Real" and ve.type == "Real" and c.get("suppressUnitConversion", "false") not in ("true", "1"):
            su = connectors.get(se, {}).get(sc) or _fmu_unit(vs, mds[se])[0]
            eu = connectors.get(ee, {}).get(ec) or _fmu_unit(ve, mds[ee])[0]
            if su is not None and eu is not None and su != eu:
                sdef = ssd_units.get(su) or (_fmu_unit(vs, mds[se])[1] if su == _fmu_unit(vs, mds[se])[0] else None)
                edef = ssd_units.get(eu) or (_fmu_unit(ve, mds[ee])[1] if eu == _fmu_unit(ve, mds[ee])[0] else None)
                a, b = _conversion(su, sdef, eu, edef, label, where)
        lt = c.find(f"{{{_SSC}}}LinearTransformation")
        if lt is not None:
            if vs.type != "Real" or ve.type != "Real":
                raise ConfigurationError(where, f"{label} <ssc:LinearTransformation>",
                                         f"is for Real connectors (these are {vs.type} -> {ve.type})")
            factor, offset = float(lt.get("factor", 1.0)), float(lt.get("offset", 0.0))
            if not (math.isfinite(factor) and math.isfinite(offset)):
                raise ConfigurationError(where, f"{label} <ssc:LinearTransformation>", "factor and offset must be "
                                                                                         "finite")
            a, b = factor * a, factor * b + offset  # SSP 1.0: the unit conversion first, then the transformation
        conns.append(Connection(se, sc, ee, ec, a, b))
    return System(tuple(comps), tuple(conns), root.get("name") or "system")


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
