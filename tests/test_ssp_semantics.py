"""SSP 1.0 semantics: every element and attribute that changes what is simulated is implemented as
the standard says or refused with one line naming it (the list: docs/ssp-support.md).

References: SSP 1.0, ``ssc:LinearTransformation`` "target = factor * source + offset", the source
already converted to the target unit unless ``suppressUnitConversion`` (SystemStructureCommon.xsd,
SystemStructureDescription.xsd); ``ssc:BaseUnit``: value in SI = factor * value + offset (the
same as FMI 2.0's BaseUnit). libcosim (libcosimpy) implements LinearTransformation: the same file
runs there and must give the same trajectory.

The systems: ``src`` an exact integrator with no input (y = y0 = 0.75 for ever), driving the
input of ``dst``, an exact integrator from 0: dst.y(t_n) = u * t_n with u the value the
connection delivers, so any transformation shows as the slope (rounding only: n additions of
u*h, 1e-13 over 100 steps).
"""
from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim import ConfigurationError, read_ssp, simulate
from importer_helpers import run_libcosim_ssp
from fmu_fixtures import built_fmus  # noqa: F401  (the acrobat FMUs, built once per process)
from master_test_fmus import build_test_fmu

FMU_SRC = Path(__file__).resolve().parent / "fmus"
Y0, H, N = 0.75, 0.01, 100
NS = ('xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
      'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
      'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
      'xmlns:ssm="http://ssp-standard.org/SSP1/SystemStructureParameterMapping"')
UNITS = """<ssd:Units>
    <ssc:Unit name="m"><ssc:BaseUnit m="1"/></ssc:Unit>
    <ssc:Unit name="cm"><ssc:BaseUnit m="1" factor="0.01"/></ssc:Unit>
    <ssc:Unit name="s"><ssc:BaseUnit s="1"/></ssc:Unit>
    <ssc:Unit name="K"><ssc:BaseUnit K="1"/></ssc:Unit>
    <ssc:Unit name="degC"><ssc:BaseUnit K="1" offset="273.15"/></ssc:Unit>
    <ssc:Unit name="g"><ssc:BaseUnit kg="1" factor="0.001"/></ssc:Unit>
    <ssc:Unit name="cm_"><ssc:BaseUnit m="1" factor="0.01"/></ssc:Unit>
  </ssd:Units>"""


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> dict[str, Path]:
    dest = tmp_path_factory.mktemp("ssp_fmus")
    scripts = {"integrator": "cosim_test_integrator.py", "schedule": "cosim_test_schedule.py"}
    return {key: build_test_fmu(FMU_SRC / script, dest=dest,
                                canGetAndSetFMUstate="true", canHandleVariableCommunicationStepSize="true")
            for key, script in scripts.items()}


def params(*entries: str, units: str = "") -> str:
    return ('<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>'
            '<ssv:ParameterSet version="1.0" name="p"><ssv:Parameters>' + "".join(entries) +
            '</ssv:Parameters>' + units + '</ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding>'
            '</ssd:ParameterBindings>')


def real(name: str, value, unit: str | None = None) -> str:
    u = f' unit="{unit}"' if unit else ""
    return f'<ssv:Parameter name="{name}"><ssv:Real value="{value}"{u}/></ssv:Parameter>'


def connector(name: str, kind: str, unit: str | None = None) -> str:
    u = f' unit="{unit}"' if unit else ""
    return f'<ssd:Connector name="{name}" kind="{kind}"><ssc:Real{u}/></ssd:Connector>'


def pair(src_unit=None, dst_unit=None, connection_body="", connection_attrs="", src_params=None,
         system_bindings="", units=UNITS, annotations="") -> str:
    """The src -> dst system as SystemStructure.ssd text."""
    sc = f"<ssd:Connectors>{connector('y', 'output', src_unit)}</ssd:Connectors>" if src_unit else ""
    dc = f"<ssd:Connectors>{connector('u', 'input', dst_unit)}</ssd:Connectors>" if dst_unit else ""
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription {NS} version="1.0" name="pair">
  <ssd:System name="pair">
    {system_bindings}
    <ssd:Elements>
      <ssd:Component name="src" source="resources/integrator.fmu">{sc}{src_params if src_params is not None else params(real("y0", Y0))}{annotations}</ssd:Component>
      <ssd:Component name="dst" source="resources/integrator.fmu">{dc}</ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="src" startConnector="y" endElement="dst" endConnector="u"{connection_attrs}>{connection_body}</ssd:Connection>
    </ssd:Connections>
  </ssd:System>
  {units}
  <ssd:DefaultExperiment startTime="0.0" stopTime="1.0"/>
</ssd:SystemStructureDescription>
"""


def ssp(path: Path, ssd: str, fmus: dict[str, Path], extra: dict[str, str] | None = None) -> Path:
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("SystemStructure.ssd", ssd)
        for name, fmu in fmus.items():
            zf.write(fmu, f"resources/{name}.fmu")
        for name, text in (extra or {}).items():
            zf.writestr(name, text)
    return path


def slope(path: Path, tmp_path: Path) -> float:
    """The value the connection delivers: dst.y(1) / 1 s (dst integrates it exactly)."""
    r = simulate(read_ssp(path, extract_to=tmp_path / path.stem), stop_time=1.0, step_size=H)
    t, y = r.samples["time"], r.samples["dst.y"]
    u = y[-1] / t[-1]
    np.testing.assert_allclose(y, u * t, rtol=1e-13, atol=1e-13)  # a straight line: u constant from t = 0
    return u


def refusal(call) -> ConfigurationError:
    with pytest.raises(ConfigurationError) as info:
        call()
    err = info.value
    assert "\n" not in str(err) and str(err).startswith(f"`{err.field}` = ")  # one line: field, value, allowed
    return err


# ---------------------------------------------------------------------------------- connections
def test_linear_transformation_is_factor_times_source_plus_offset_as_in_libcosim(fmus, tmp_path):
    plain = ssp(tmp_path / "plain.ssp", pair(), {"integrator": fmus["integrator"]})
    lt = ssp(tmp_path / "lt.ssp", pair("m", "m", '<ssc:LinearTransformation factor="2" offset="1"/>'),
             {"integrator": fmus["integrator"]})  # libcosim needs the connectors declared
    assert slope(plain, tmp_path) == pytest.approx(Y0, rel=1e-14)
    assert slope(lt, tmp_path) == pytest.approx(2 * Y0 + 1, rel=1e-14)  # target = factor * source + offset
    defaults = ssp(tmp_path / "only_factor.ssp", pair(connection_body='<ssc:LinearTransformation factor="-3"/>'),
                   {"integrator": fmus["integrator"]})
    assert slope(defaults, tmp_path) == pytest.approx(-3 * Y0, rel=1e-14)  # offset defaults to 0.0
    # libcosim reads the same file and applies the same transformation
    ours = simulate(read_ssp(lt, extract_to=tmp_path / "ours"), stop_time=1.0, step_size=H)
    theirs = run_libcosim_ssp(lt, H, N, {"dst": ["y"]}, {"src": fmus["integrator"], "dst": fmus["integrator"]})
    np.testing.assert_allclose(theirs["dst.y"], ours.samples["dst.y"], rtol=0, atol=1e-12)  # rounding only


@pytest.mark.parametrize("src_unit, dst_unit, body, attrs, expected", [
    ("m", "cm", "", "", 100 * Y0),                                    # m -> cm: x / 0.01
    ("cm", "m", "", "", 0.01 * Y0),
    ("degC", "K", "", "", Y0 + 273.15),                               # an offset unit: SI = x + 273.15
    ("K", "degC", "", "", Y0 - 273.15),
    ("m", "cm", '<ssc:LinearTransformation factor="2" offset="1"/>', "", 2 * (100 * Y0) + 1),  # convert, then map
    ("m", "cm", '<ssc:LinearTransformation factor="2" offset="1"/>', ' suppressUnitConversion="true"', 2 * Y0 + 1),
    ("m", "cm", "", ' suppressUnitConversion="true"', Y0),
    ("cm", "cm_", "", "", Y0),                                        # two names of one unit: factor 1
])
def test_units_on_a_connection_are_converted_before_the_transformation(fmus, tmp_path, src_unit, dst_unit, body,
                                                                       attrs, expected):
    f = ssp(tmp_path / "u.ssp", pair(src_unit, dst_unit, body, attrs), {"integrator": fmus["integrator"]})
    assert slope(f, tmp_path) == pytest.approx(expected, rel=1e-13)


@pytest.mark.parametrize("src_unit, dst_unit, text", [
    ("m", "s", "different dimensions"),
    ("m", "furlong", "not defined in the file's Units"),
])
def test_units_that_cannot_be_converted_are_refused(fmus, tmp_path, src_unit, dst_unit, text):
    f = ssp(tmp_path / "u.ssp", pair(src_unit, dst_unit), {"integrator": fmus["integrator"]})
    err = refusal(lambda: read_ssp(f, extract_to=tmp_path / "x"))
    assert text in err.allowed and dst_unit in str(err)


def test_a_written_linear_map_reads_back_bit_for_bit(fmus, tmp_path):
    from cosim import Component, Connection, System, write_ssp

    system = System([Component("src", fmus["integrator"], {"y0": Y0}), Component("dst", fmus["integrator"])],
                    [Connection("src", "y", "dst", "u", factor=0.1, offset=-1 / 3)])
    back = read_ssp(write_ssp(system, tmp_path / "w.ssp"), extract_to=tmp_path / "x")
    assert (back.connections[0].factor, back.connections[0].offset) == (0.1, -1 / 3)


# ---------------------------------------------------------------------------------- parameters
def test_parameter_values_are_converted_from_their_unit_to_the_fmus(built_fmus, tmp_path):  # noqa: F811
    """The controller FMU declares M in kg and L in m (with BaseUnit definitions)."""
    doc = f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription {NS} version="1.0" name="c">
  <ssd:System name="c"><ssd:Elements>
    <ssd:Component name="controller" source="resources/c.fmu">{params(real("M", 30000, "g"), real("L", 75, "cm"), real("J_L", 5.0, "kg.m2"), units='<ssv:Units><ssc:Unit name="kg.m2"><ssc:BaseUnit kg="1" m="2"/></ssc:Unit></ssv:Units>')}</ssd:Component>
  </ssd:Elements></ssd:System>
  {UNITS}
</ssd:SystemStructureDescription>"""
    system = read_ssp(ssp(tmp_path / "c.ssp", doc, {"c": built_fmus["AcrobatController"]}), extract_to=tmp_path / "x")
    p = system.component("controller").parameters
    assert p["M"] == pytest.approx(30.0, rel=1e-15) and p["L"] == pytest.approx(0.75, rel=1e-15)  # g -> kg, cm -> m
    assert p["J_L"] == 5.0


@pytest.mark.parametrize("entry, text", [
    ('<ssv:Parameter name="feedback"><ssv:Real value="0.5"/></ssv:Parameter>', "is Boolean: give an ssv:Boolean"),
    ('<ssv:Parameter name="M"><ssv:Integer value="30"/></ssv:Parameter>', "is Real: give an ssv:Real"),
    ('<ssv:Parameter name="M"><ssv:Boolean value="true"/></ssv:Parameter>', "is Real: give an ssv:Real"),
    ('<ssv:Parameter name="M"><ssv:Real value="30" unit="s"/></ssv:Parameter>', "different dimensions"),
    ('<ssv:Parameter name="M"><ssv:Real value="30" unit="stone"/></ssv:Parameter>', "not defined in the file's Units"),
    ('<ssv:Parameter name="M"><ssv:Enumeration value="a"/></ssv:Parameter>', "Enumeration parameter values"),
    ('<ssv:Parameter name="M"><ssv:Binary value="00"/></ssv:Parameter>', "Binary parameter values"),
])
def test_parameter_values_of_another_type_or_unit_are_refused(built_fmus, tmp_path, entry, text):  # noqa: F811
    doc = f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription {NS} version="1.0" name="c">
  <ssd:System name="c"><ssd:Elements>
    <ssd:Component name="controller" source="resources/c.fmu">{params(entry)}</ssd:Component>
  </ssd:Elements></ssd:System>
  {UNITS}
</ssd:SystemStructureDescription>"""
    err = refusal(lambda: read_ssp(ssp(tmp_path / "c.ssp", doc, {"c": built_fmus["AcrobatController"]}),
                                   extract_to=tmp_path / "x"))
    assert text in str(err)


def test_a_unit_on_a_variable_without_one_is_refused(fmus, tmp_path):
    f = ssp(tmp_path / "p.ssp", pair(src_params=params(real("y0", 750, "cm"))), {"integrator": fmus["integrator"]})
    assert "declares no unit" in refusal(lambda: read_ssp(f, extract_to=tmp_path / "x")).allowed


@pytest.mark.parametrize("name, text", [
    ("srcc.y0", "component of the system (src, dst)"),   # a misspelt component
    ("src.y00", "component src has no such variable"),   # a misspelt variable
    ("y0", "component of the system"),                   # no component at all
])
def test_unknown_system_level_binding_names_are_refused(fmus, tmp_path, name, text):
    binding = params(real(name, 2.0))
    f = ssp(tmp_path / "s.ssp", pair(system_bindings=binding), {"integrator": fmus["integrator"]})
    err = refusal(lambda: read_ssp(f, extract_to=tmp_path / "x"))
    assert err.value == name and text in err.allowed


def test_system_level_bindings_with_a_prefix_and_from_an_ssv_file_apply(fmus, tmp_path):
    binding = ('<ssd:ParameterBindings><ssd:ParameterBinding prefix="src." source="resources/p.ssv"/>'
               '</ssd:ParameterBindings>')
    ssv = (f'<?xml version="1.0" encoding="UTF-8"?><ssv:ParameterSet {NS} version="1.0" name="p"><ssv:Parameters>'
           + real("y0", 50, "cm") + real("gain", 2.0) + '</ssv:Parameters><ssv:Units><ssc:Unit name="cm">'
           '<ssc:BaseUnit m="1" factor="0.01"/></ssc:Unit><ssc:Unit name="m"><ssc:BaseUnit m="1"/></ssc:Unit>'
           '</ssv:Units></ssv:ParameterSet>')
    # the integrator declares no unit: y0 in cm is refused; without a unit the values apply
    f = ssp(tmp_path / "s.ssp", pair(system_bindings=binding), {"integrator": fmus["integrator"]}, {"resources/p.ssv": ssv})
    assert "declares no unit" in refusal(lambda: read_ssp(f, extract_to=tmp_path / "x")).allowed
    f = ssp(tmp_path / "t.ssp", pair(system_bindings=binding), {"integrator": fmus["integrator"]},
            {"resources/p.ssv": ssv.replace(' unit="cm"', "")})
    system = read_ssp(f, extract_to=tmp_path / "y")
    assert dict(system.component("src").parameters) == {"y0": 50.0, "gain": 2.0}  # the system binding wins


# ---------------------------------------------------------------------------------- refused by name
MAPPING = '<ssc:{0}><ssc:MapEntry source="{1}" target="{2}"/></ssc:{0}>'


@pytest.mark.parametrize("variant, named", [
    (dict(connection_body=MAPPING.format("BooleanMappingTransformation", "true", "false")),
     "ssc:BooleanMappingTransformation"),
    (dict(connection_body=MAPPING.format("IntegerMappingTransformation", 1, 2)), "ssc:IntegerMappingTransformation"),
    (dict(connection_body=MAPPING.format("EnumerationMappingTransformation", "a", "b")),
     "ssc:EnumerationMappingTransformation"),
    (dict(src_params='<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterMapping source="resources/m.ssm"/>'
                     '</ssd:ParameterBinding></ssd:ParameterBindings>'), "ssd:ParameterMapping"),
    (dict(src_params='<ssd:ParameterBindings><ssd:ParameterBinding source="resources/p.ssv" sourceBase="component"/>'
                     '</ssd:ParameterBindings>'), "sourceBase"),
])
def test_what_is_not_implemented_is_refused_naming_it(fmus, tmp_path, variant, named):
    f = ssp(tmp_path / "r.ssp", pair(**variant), {"integrator": fmus["integrator"]},
            {"resources/m.ssm": f'<?xml version="1.0" encoding="UTF-8"?><ssm:ParameterMapping {NS} version="1.0">'
                                '<ssm:MappingEntry source="a" target="y0"/></ssm:ParameterMapping>',
             "resources/p.ssv": f'<?xml version="1.0" encoding="UTF-8"?><ssv:ParameterSet {NS} version="1.0" '
                                f'name="p"><ssv:Parameters>{real("y0", 1.0)}</ssv:Parameters></ssv:ParameterSet>'})
    err = refusal(lambda: read_ssp(f, extract_to=tmp_path / "x"))
    assert named in str(err)


def test_component_kinds_this_master_does_not_run_are_refused(fmus, tmp_path):
    for attr, value in (("implementation", "ModelExchange"), ("type", "application/x-ssp-definition")):
        doc = pair().replace('<ssd:Component name="dst"', f'<ssd:Component name="dst" {attr}="{value}"')
        err = refusal(lambda: read_ssp(ssp(tmp_path / f"{attr}.ssp", doc, {"integrator": fmus["integrator"]}),
                                       extract_to=tmp_path / attr))
        assert err.field == f"component dst.{attr}" and err.value == value


def test_a_linear_transformation_on_an_integer_connection_is_refused(fmus, tmp_path):
    doc = f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription {NS} version="1.0" name="i">
  <ssd:System name="i"><ssd:Elements>
    <ssd:Component name="src" source="resources/schedule.fmu"/><ssd:Component name="dst" source="resources/integrator.fmu"/>
  </ssd:Elements><ssd:Connections>
    <ssd:Connection startElement="src" startConnector="level" endElement="dst" endConnector="u"><ssc:LinearTransformation factor="2"/></ssd:Connection>
  </ssd:Connections></ssd:System>
</ssd:SystemStructureDescription>"""
    err = refusal(lambda: read_ssp(ssp(tmp_path / "i.ssp", doc, fmus), extract_to=tmp_path / "x"))
    assert "LinearTransformation" in str(err) and "Integer -> Real" in err.allowed


def test_annotations_and_geometry_change_nothing(fmus, tmp_path):
    """SSP 1.0: graphical information and tool annotations do not change what is simulated."""
    notes = \
        '<ssd:Annotations><ssc:Annotation type="org.example.tool"><anything/></ssc:Annotation></ssd:Annotations>'
    f = ssp(tmp_path / "a.ssp", pair(annotations=notes), {"integrator": fmus["integrator"]})
    assert slope(f, tmp_path) == pytest.approx(Y0, rel=1e-14)


def test_a_connector_unit_other_than_the_fmus_is_refused(built_fmus, tmp_path):  # noqa: F811
    """SSP 1.0: a component's connector has its FMU variable's unit (conversion belongs on the connection)."""
    doc = f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription {NS} version="1.0" name="c">
  <ssd:System name="c"><ssd:Elements>
    <ssd:Component name="plant" source="resources/p.fmu"><ssd:Connectors>{connector("psi", "output", "deg")}</ssd:Connectors></ssd:Component>
  </ssd:Elements></ssd:System>
  <ssd:Units><ssc:Unit name="deg"><ssc:BaseUnit rad="1" factor="0.017453292519943295"/></ssc:Unit></ssd:Units>
</ssd:SystemStructureDescription>"""
    err = refusal(lambda: read_ssp(ssp(tmp_path / "c.ssp", doc, {"p": built_fmus["AcrobatPlant"]}),
                                   extract_to=tmp_path / "x"))
    assert "connector plant.psi unit 'deg'" in str(err) and "the FMU variable's unit is 'rad'" in err.allowed


def test_fmu_units_convert_across_a_connection_between_fmus(built_fmus, tmp_path):  # noqa: F811
    """No connector units declared: each side has its FMU's unit, equal here (rad -> rad): factor 1."""
    from cosim import Component, Connection, System, write_ssp

    system = System([Component("plant", built_fmus["AcrobatPlant"]), Component("controller", built_fmus["AcrobatController"])],
                    [Connection("plant", "psi", "controller", "psi")])
    back = read_ssp(write_ssp(system, tmp_path / "s.ssp"), extract_to=tmp_path / "x")
    assert (back.connections[0].factor, back.connections[0].offset) == (1.0, 0.0)


def test_an_xml_document_that_would_decompress_beyond_the_limit_is_refused_unread(fmus, tmp_path, monkeypatch):
    import cosim.archive

    monkeypatch.setattr(cosim.archive, "MAX_XML_BYTES", 1000)  # the real limit is 64 MiB; the document is ~2 kB
    f = ssp(tmp_path / "big.ssp", pair(), {"integrator": fmus["integrator"]})
    err = refusal(lambda: read_ssp(f, extract_to=tmp_path / "x"))
    assert "'SystemStructure.ssd'" in err.allowed and "at most 1000 are read" in err.allowed


def test_signal_dictionaries_are_refused_naming_them(fmus, tmp_path):
    doc = pair().replace("</ssd:Connections>", '</ssd:Connections><ssd:SignalDictionaries>'
                         '<ssd:SignalDictionary name="d" source="resources/d.ssb"/></ssd:SignalDictionaries>', 1)
    ssb = ('<?xml version="1.0" encoding="UTF-8"?><ssb:SignalDictionary '
           'xmlns:ssb="http://ssp-standard.org/SSP1/SystemStructureSignalDictionary" '
           'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" version="1.0">'
           '<ssb:DictionaryEntry name="x"><ssc:Real/></ssb:DictionaryEntry></ssb:SignalDictionary>')
    f = ssp(tmp_path / "d.ssp", doc, {"integrator": fmus["integrator"]}, {"resources/d.ssb": ssb})
    err = refusal(lambda: read_ssp(f, extract_to=tmp_path / "x"))
    assert "ssd:SignalDictionaries" in str(err) and "not implemented" in err.allowed
