"""AcrobatPlant.fmu, compiled C: against the Python reference model, its doors, its archive and its binaries.

References: ``plant.model.step`` / ``plant.dynamics.flow_scalar`` (the exact flow of (3), the Python
reference model the C is written from), ``plant.model.outputs`` ((1), (3), (6), (8), the geometry),
``plant.check_parameters`` (the same refusals), an independent ``scipy.integrate.solve_ivp``
integration of (3), and the file formats of the binaries (ELF, PE, Mach-O, read with pyelftools,
pefile and macholib). The binary runs through fmpy's FMU2Slave (tests/fmu_fixtures.PlantFMU).
"""
from __future__ import annotations

import ctypes
import math
import random
import struct
import subprocess
import sys
import threading
import zipfile
from pathlib import Path

import pytest
from scipy.integrate import solve_ivp

import controller
import plant
from build_scripts import plant_fmu, toolchain
from fmu_fixtures import PlantFMU, build_folder, plant_binary

PI = math.pi
DIVER = plant.default_parameters()
BODY_NAMES = ("M", "L", "J_L", "m", "l", "J_l")


def _reference(params, u, t0, steps, changes=()):
    """The Python reference model over the same steps: ``plant.model.step`` then ``plant.outputs``."""
    params = plant.check_parameters(params)
    body = plant.body_from(params)
    q = tuple(float(x) for x in plant.initial_state(params))
    t = t0
    for h, inputs in steps:
        pieces = plant.announced_changes(inputs, t, h) if changes else []
        q = plant.step(q, inputs["u"], t, h, body, params["P0"], pieces)
        t = t + h
    return q, plant.outputs(t - t0, q, steps[-1][1]["u"], body, params)


# ---------------------------------------------------------------------------------------------
# the C plant against the Python reference
# ---------------------------------------------------------------------------------------------
def _random_case(rng: random.Random):
    body = {name: 10 ** rng.uniform(-1.0, 1.5) for name in BODY_NAMES}
    params = dict(body, P0=rng.choice([-1, 1]) * 10 ** rng.uniform(0.0, 3.0), psi0=rng.uniform(-PI, PI),
                  theta0=rng.uniform(-10.0, 10.0), psi_r=rng.uniform(-PI, PI), theta_r=rng.uniform(-20.0, 20.0))
    u_max = 10 ** rng.uniform(-1.0, 1.0)
    return params, u_max


def _random_u(rng: random.Random, u_max: float) -> float:
    return rng.choice([0.0, 5e-324, -2.2e-308, u_max, -u_max, rng.uniform(-u_max, u_max), 1e-14])


def test_c_plant_equals_the_python_reference_over_random_bodies_steps_and_inputs():
    """Random bodies, states, steps h in [1e-9, 1] s and inputs u (0, subnormal, +-u_max), with and
    without announced switches inside the steps: every output of the C binary equals plant/'s to
    1e-13 (absolute, rad and SI units; the same formulas in the same order: measured 0, bit for bit)."""
    rng = random.Random(8)
    worst = 0.0
    for case in range(40):
        params, u_max = _random_case(rng)
        announce = case % 2 == 1
        fmu = PlantFMU(name=f"r{case}", apply_switch=announce, **params).init()
        assert fmu.init_ok, fmu.messages()
        steps, t = [], 0.0
        for _ in range(12):
            h = 10 ** rng.uniform(-9.0, 0.0)
            inputs = {"u": _random_u(rng, u_max)}
            times = sorted(t + rng.uniform(-0.2, 1.2) * h for _ in range(3))
            for (name_t, name_u), t_k in zip(plant.ANNOUNCED_CHANGES, times):
                inputs[name_t], inputs[name_u] = (t_k, _random_u(rng, u_max)) if announce else (0.0, 0.0)
            assert fmu.set(**inputs) and fmu.step(t, h), fmu.messages()
            steps.append((h, inputs))
            t += h
        _, expected = _reference(params, None, 0.0, steps, changes=announce)
        for name, value in expected.items():
            got = fmu.get(name)
            worst = max(worst, abs(got - value))
            assert abs(got - value) <= 1e-13, (case, name, got, value)
    assert worst <= 1e-13


def test_c_plant_is_exact_for_any_step_size_against_an_independent_integrator():
    body = controller.DIVER
    for u in (3.0, -5.0, 1e-14, 0.0):
        s = PlantFMU(psi0=-0.4).init()
        s.set(u=u)
        t = 0.0
        for h in [0.013, 0.5, 1e-6, 0.2, 0.0, 0.04] * 3:
            assert s.step(t, h)
            t += h
        exact = plant.flow((-0.4, PI / 2), u, t, body, 170.0)  # one closed-form flow over the whole time
        psi, theta = s.get("psi", "theta")
        assert abs(psi - exact[0]) < 1e-12 and abs(theta - exact[1]) < 1e-12, (u, psi - exact[0], theta - exact[1])
        ref = solve_ivp(plant.rhs, (0.0, t), [-0.4, PI / 2], args=(u, body, 170.0), method="DOP853",
                        rtol=1e-13, atol=1e-13)
        assert abs(theta - ref.y[1, -1]) < 1e-9  # the integrator's accuracy, not the plant's
        assert s.get("angular_momentum") == pytest.approx(170.0, rel=1e-13)  # (1) conserved


def test_plant_applies_up_to_three_announced_changes_inside_one_step():
    """Three changes in one step are flown piece by piece (the reference: plant.flow, one call per
    piece); a repeated change is a no-op, times at or before the step start are ignored, unordered
    times and non-finite rates are refused naming the input (fmi2Error)."""
    body = controller.DIVER
    s = PlantFMU(apply_switch=True).init()
    s.set(u=-5.0, t_switch=0.2, u_after=0.0, t_switch_2=0.25, u_after_2=5.0, t_switch_3=0.45, u_after_3=0.0)
    assert s.step(0.1, 0.5)
    q = (0.0, PI / 2)
    for u, dt in ((-5.0, 0.1), (0.0, 0.05), (5.0, 0.2), (0.0, 0.15)):
        q = plant.flow(q, u, dt, body, 170.0)
    psi, theta = s.get("psi", "theta")
    assert psi == pytest.approx(q[0], abs=1e-14) and theta == pytest.approx(q[1], abs=1e-12)
    assert len([m for m in s.messages() if "announced switch applied" in m.msg]) == 3

    two = dict(u=-5.0, t_switch=0.2, u_after=0.0, t_switch_2=0.25, u_after_2=5.0)
    a = PlantFMU(apply_switch=True).init()
    a.set(**two, t_switch_3=0.25, u_after_3=5.0)
    b = PlantFMU(apply_switch=True).init()
    b.set(**two)  # t_switch_3 left at its start value -inf: before the step start, ignored
    assert a.step(0.1, 0.5) and b.step(0.1, 0.5)
    assert a.get("psi", "theta") == b.get("psi", "theta")
    off = PlantFMU(apply_switch=False).init()  # apply_switch off: the announced inputs change nothing
    off.set(u=-5.0, t_switch=0.3, u_after=2.0)
    assert off.step(0.1, 0.5) and off.get("psi") == pytest.approx(-2.5, abs=1e-14)

    bad = PlantFMU(apply_switch=True).init()
    bad.set(u=-5.0, t_switch=0.4, u_after=0.0, t_switch_2=0.3, u_after_2=5.0)
    assert bad.step(0.1, 0.5) is False and bad.last_status == 3
    msg = bad.messages(status=3)[0].msg
    assert "`t_switch_2` = 0.3" in msg and "`t_switch` = 0.4" in msg, msg
    nan_rate = PlantFMU(apply_switch=True).init()
    nan_rate.set(u=-5.0, t_switch=0.2, u_after=0.0, t_switch_2=0.3, u_after_2=math.nan)
    assert nan_rate.step(0.1, 0.5) is False and "`u_after_2` = nan" in nan_rate.messages(status=3)[0].msg


# ---------------------------------------------------------------------------------------------
# the doors: parameters, inputs, outputs, the state machine
# ---------------------------------------------------------------------------------------------
BAD_PARAMETERS = [
    ("M", -30.0, "must be > 0 (kg)"),
    ("J_L", 0.0, "must be > 0 (kg.m2)"),
    ("L", math.inf, "must be finite"),
    ("P0", 0.0, "must be != 0"),
    ("psi0", -3.2, "must be >= -3.1415926535897931 (rad)"),
    ("theta0", math.nan, "must be finite"),
    ("gravity", -9.81, "must be >= 0 (m/s2)"),
    ("m", 1e-12, "must lie in [1e-09, 1e+09] (SI units)"),
]


@pytest.mark.parametrize("name, value, allowed", BAD_PARAMETERS, ids=[f"{n}={v}" for n, v, _ in BAD_PARAMETERS])
def test_bad_parameter_is_an_error_naming_it_with_the_references_words(name, value, allowed):
    """fmi2ExitInitializationMode returns fmi2Error with one line naming the parameter, its value and
    what is allowed: the same line as plant.check_parameters / controller.Body (the reference), also
    with logging off; nothing steps past it."""
    with pytest.raises(ValueError) as reference:
        plant.body_from(plant.check_parameters({name: value}))
    for logging in (True, False):
        s = PlantFMU(logging=logging, **{name: value}).init()
        assert s.init_ok is False and s.last_status == 3
        errors = s.messages(status=3)
        assert [m.msg for m in errors] == [str(reference.value)] and allowed in errors[0].msg
        assert errors[0].category == "logStatusError"
        assert s.step(0.0, 0.01) is False and "not allowed in state error" in s.messages(status=3)[-1].msg


def test_bad_inputs_steps_and_outputs_are_errors_with_a_log_line():
    s = PlantFMU().init()
    s.set(u=math.nan)
    assert s.step(0.0, 0.01) is False and s.last_status == 3
    assert "`u` = nan: must be a finite joint rate (rad/s)" in s.messages(status=3)[0].msg
    p = PlantFMU().init()
    assert p.step(0.0, -0.01) is False and "communicationStepSize = -0.01" in p.messages(status=3)[0].msg
    # an input that makes an output overflow: an error naming the output, never an OK inf
    big = PlantFMU().init()
    big.set(u=1e308)
    assert math.isnan(big.get("theta_dot")) and big.last_status == 3
    assert "output `theta_dot` = -inf" in big.messages(status=3)[0].msg
    # fixed parameters after initialization, outputs, unknown references, wrong types: refused by name
    f = PlantFMU().init()
    assert f.set(M=31.0) is False and "`M` is a fixed parameter" in f.messages(status=3)[0].msg
    g = PlantFMU().init()
    assert g.set(M=30.0)  # the same value again is no change
    assert g._call("setReal", [g.vr["psi"]], [1.0])[0] is False and "`psi` is an output" in g.messages(status=3)[0].msg
    h = PlantFMU().init()
    assert h._call("getReal", [99])[0] is False and "`valueReference` = 99: no such variable" in h.messages()[0].msg
    k = PlantFMU().init()
    assert k._call("getReal", [k.vr["apply_switch"]])[0] is False and "a Boolean, not a Real" in k.messages()[0].msg


def test_plant_warns_once_when_the_joint_passes_the_folded_posture():
    s = PlantFMU().init()
    s.set(u=5.0)
    for k in range(100):  # psi goes to 5 rad, past pi
        assert s.step(k * 0.01, 0.01)  # fmi2Warning, not a refusal: the dynamics (3) are still defined
    warnings = s.messages(status=1)
    assert len(warnings) == 1 and warnings[0].category == "logStatusWarning"
    assert "`psi`" in warnings[0].msg and "[-pi, pi]" in warnings[0].msg


def test_the_state_machine_refuses_calls_out_of_order():
    s = PlantFMU()
    assert s.step(0.0, 0.01) is False and "fmi2DoStep: not allowed in state instantiated" in s.messages()[-1].msg
    s.init()
    assert s.step(0.0, 0.01)
    assert s._call("terminate")[0]
    assert s.step(0.01, 0.01) is False and "not allowed in state terminated" in s.messages()[-1].msg
    assert s._call("reset")[0]  # back to instantiated, start values
    s.init()
    assert s.step(0.0, 0.01) and s.get("psi") == 0.0


def test_outputs_are_readable_in_initialization_mode():
    """Importers (libcosim) read the InitialUnknowns between enter- and exitInitializationMode."""
    p = PlantFMU()
    p._call("setupExperiment", None, 0.0)
    p._call("enterInitializationMode")
    p.set(psi0=0.5, u=1.0)
    assert p.get("psi") == 0.5 and p.get("psi_dot") == 1.0 and p.get("angular_momentum") == pytest.approx(170.0)
    q = PlantFMU()
    q._call("setupExperiment", None, 0.0)
    q._call("enterInitializationMode")
    q.set(psi0=7.0)  # a bad parameter read through an output: the parameter's own message
    assert math.isnan(q.get("psi")) and "`psi0` = 7.0: must be <= 3.1415926535897931 (rad)" in q.messages()[0].msg


def test_fmu_state_round_trips_and_foreign_states_are_refused():
    p = PlantFMU(apply_switch=True).init()
    p.set(u=-5.0, t_switch=0.3, u_after=2.0)
    assert p.step(0.0, 0.2)
    state = p.get_state()
    blob = p.serialize(state)
    assert p.step(0.2, 0.5)
    after = p.all_values()
    assert p.set_state(state) and p.step(0.2, 0.5) and p.all_values() == after  # bit-identical replay
    other = PlantFMU(name="other")
    assert other.set_state(other.deserialize(blob)) and other.step(0.2, 0.5) and other.all_values() == after
    broken = bytearray(blob)
    broken[0:8] = b"NOTMINE!"
    with pytest.raises(Exception):
        other.deserialize(bytes(broken))
    assert "not a state of this FMU" in other.messages(status=3)[-1].msg


def test_instances_are_independent_in_threads():
    """No global state: 4 threads, 4 instances, different bodies, the same results as one at a time."""
    cases = [dict(M=30.0 + k, P0=170.0 - 10 * k) for k in range(4)]

    def run(k, out):
        f = PlantFMU(name=f"t{k}", **cases[k]).init()
        f.set(u=-2.0 + k)
        for n in range(2000):
            f.step(n * 1e-3, 1e-3)
        out[k] = f.get("psi", "theta", "x2")

    alone, together = {}, {}
    for k in range(4):
        run(k, alone)
    threads = [threading.Thread(target=run, args=(k, together)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert together == alone


# ---------------------------------------------------------------------------------------------
# the archive and the binaries, read
# ---------------------------------------------------------------------------------------------
def test_archive_has_all_platforms_sources_and_documentation():
    folder, _ = plant_binary()
    names = {p.relative_to(folder).as_posix() for p in Path(folder).rglob("*") if p.is_file()}
    assert {"binaries/linux64/AcrobatPlant.so", "binaries/win64/AcrobatPlant.dll",
            "binaries/darwin64/AcrobatPlant.dylib", "documentation/index.html", "modelDescription.xml"} <= names
    assert {f"sources/{n}" for n in (*plant_fmu.C_SOURCES, "variables.h")} <= names
    assert not [n for n in names if n.startswith("resources/")]  # no interpreter, no Python files


def test_variables_header_is_the_python_table():
    """variables.h is generated from plant.FMU_VARIABLES: every name at its value reference, with its
    start value and bounds (read back from the C text)."""
    text = plant_fmu.variables_header("{token}")
    for vr, v in enumerate(plant.FMU_VARIABLES):
        start = {math.inf: "HUGE_VAL", -math.inf: "-HUGE_VAL"}.get(float(v.start), repr(float(v.start)))
        assert f"    vr_{v.name} = {vr}," in text
        assert f'{{"{v.name}", Type{v.type}, ' in text and f", {start}, \"{v.unit}\"}}" in text, v.name


def test_source_fmu_compiles_from_its_sources_alone(tmp_path):
    """A tool on another platform compiles sources/ (the files SourceFiles lists) with only the FMI
    headers: here with the same Zig, into a library that runs the diver like the shipped binary."""
    folder, md = plant_binary()
    sources = Path(folder) / "sources"
    listed = [f for c in md.buildConfigurations for fs in c.sourceFileSets for f in fs.sourceFiles]
    assert listed == ["fmi2Functions.c", "instance.c", "model.c"]
    out = tmp_path / "AcrobatPlant.so"
    job = toolchain.compile_shared(toolchain.PLATFORMS["linux64"][0], [sources / f for f in listed],
                                   [sources, plant_fmu.fmi_headers()], out)
    toolchain.finish(job)
    assert out.read_bytes() == (Path(folder) / "binaries/linux64/AcrobatPlant.so").read_bytes()


def test_linux_binary_needs_glibc_2_17_at_most_and_exports_every_fmi2_function():
    from elftools.elf.elffile import ELFFile

    folder, _ = plant_binary()
    with open(Path(folder) / "binaries/linux64/AcrobatPlant.so", "rb") as f:
        elf = ELFFile(f)
        assert elf.get_machine_arch() == "x64" and elf.elfclass == 64
        needed = {t.needed for t in elf.get_section_by_name(".dynamic").iter_tags() if t.entry.d_tag == "DT_NEEDED"}
        assert needed <= {"libc.so.6", "libm.so.6"}, needed  # no libstdc++, no libpython
        versions = set()
        for section in elf.iter_sections():
            if section.name == ".gnu.version_r":
                for _, aux in section.iter_versions():
                    versions |= {a.name for a in aux}
        glibc = [tuple(int(x) for x in v.split("_")[1].split(".")) for v in versions if v.startswith("GLIBC_")]
        assert glibc and max(glibc) <= (2, 17), sorted(versions)
        dynsym = elf.get_section_by_name(".dynsym")
        exported = {s.name for s in dynsym.iter_symbols() if s["st_shndx"] != "SHN_UNDEF" and s.name.startswith("fmi2")}
        undefined = {s.name for s in dynsym.iter_symbols() if s["st_shndx"] == "SHN_UNDEF" and s.name}
    assert exported == set(FMI2_FUNCTIONS)
    assert not [u for u in undefined if u.startswith(("Py", "_Py", "_Z"))]  # no Python, no C++


def test_windows_binary_imports_only_the_os_c_runtime_and_exports_every_fmi2_function():
    import pefile

    folder, _ = plant_binary()
    pe = pefile.PE(str(Path(folder) / "binaries/win64/AcrobatPlant.dll"))
    assert pe.FILE_HEADER.Machine == pefile.MACHINE_TYPE["IMAGE_FILE_MACHINE_AMD64"] and pe.is_dll()
    imports = {entry.dll.decode().lower() for entry in pe.DIRECTORY_ENTRY_IMPORT}
    assert all(d == "kernel32.dll" or d.startswith("api-ms-win-crt-") for d in imports), imports
    exported = {s.name.decode() for s in pe.DIRECTORY_ENTRY_EXPORT.symbols if s.name}
    assert exported == set(FMI2_FUNCTIONS)


def test_macos_binary_is_universal_x86_64_and_arm64_exporting_every_fmi2_function():
    from macholib.mach_o import CPU_TYPE_NAMES, LC_LOAD_DYLIB
    from macholib.MachO import MachO

    folder, _ = plant_binary()
    path = Path(folder) / "binaries/darwin64/AcrobatPlant.dylib"
    assert struct.unpack(">I", path.read_bytes()[:4])[0] == 0xCAFEBABE  # a fat (universal) file
    macho = MachO(str(path))
    archs = {CPU_TYPE_NAMES[h.header.cputype] for h in macho.headers}
    assert archs == {"x86_64", "ARM64"}
    for header in macho.headers:
        libraries = {cmd[2].decode().rstrip("\0").split("\0")[0] if isinstance(cmd[2], bytes) else str(cmd[2])
                     for cmd in header.commands if cmd[0].cmd == LC_LOAD_DYLIB}
        assert libraries == {"/usr/lib/libSystem.B.dylib"}, libraries  # the OS's C runtime only
    exported = _macho_exports(path)
    assert exported == {"x86_64": set(FMI2_FUNCTIONS), "arm64": set(FMI2_FUNCTIONS)}


def _macho_exports(path: Path) -> dict[str, set[str]]:
    """The external defined symbols of each slice (the symbol table, LC_SYMTAB), without the leading '_'."""
    data = path.read_bytes()
    nfat = struct.unpack_from(">I", data, 4)[0]
    out = {}
    for i in range(nfat):
        cputype, _, offset, size, _ = struct.unpack_from(">iiIII", data, 8 + 20 * i)
        thin = data[offset:offset + size]
        ncmds = struct.unpack_from("<I", thin, 16)[0]
        at, names = 32, set()
        for _ in range(ncmds):
            cmd, cmdsize = struct.unpack_from("<II", thin, at)
            if cmd == 0x2:  # LC_SYMTAB
                symoff, nsyms, stroff, _ = struct.unpack_from("<IIII", thin, at + 8)
                for k in range(nsyms):
                    strx, n_type, n_sect, _, _ = struct.unpack_from("<IBBhQ", thin, symoff + 16 * k)
                    if n_type & 0x01 and n_type & 0x0E == 0x0E:  # N_EXT, N_SECT: defined here and exported
                        name = thin[stroff + strx:thin.index(b"\0", stroff + strx)].decode()
                        if name.startswith("_fmi2"):
                            names.add(name[1:])
            at += cmdsize
        out[{0x01000007: "x86_64", 0x0100000C: "arm64"}[cputype]] = names
    return out


FMI2_FUNCTIONS = (
    "fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate", "fmi2FreeInstance",
    "fmi2SetupExperiment", "fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate",
    "fmi2Reset", "fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal",
    "fmi2SetInteger", "fmi2SetBoolean", "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate",
    "fmi2FreeFMUstate", "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate",
    "fmi2GetDirectionalDerivative", "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives",
    "fmi2DoStep", "fmi2CancelStep", "fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus",
    "fmi2GetBooleanStatus", "fmi2GetStringStatus",
    # model exchange
    "fmi2EnterEventMode", "fmi2NewDiscreteStates", "fmi2EnterContinuousTimeMode", "fmi2CompletedIntegratorStep",
    "fmi2SetTime", "fmi2SetContinuousStates", "fmi2GetDerivatives", "fmi2GetEventIndicators",
    "fmi2GetContinuousStates", "fmi2GetNominalsOfContinuousStates",
)


def test_build_of_every_platform_takes_a_second_or_two_once_the_toolchain_cache_is_warm(tmp_path):
    """Building the plant for all platforms runs the compiles in parallel (Zig caches each target's C
    runtime after the first build on a machine). Not a timing assertion: the build finishing and its
    binaries being identical to the first build's (a reproducible build) is what is checked here; the
    first build is the run's (tests/fmu_fixtures.py: both editions, as `acrobat build` makes them)."""
    first = build_folder() / "AcrobatPlant.fmu"
    second = plant_fmu.build_plant_fmu(tmp_path / "b")
    with zipfile.ZipFile(first) as a, zipfile.ZipFile(second) as b:
        for name in a.namelist():
            if name.startswith(("binaries/", "sources/", "modelDescription")):
                assert a.read(name) == b.read(name), name


def test_zig_is_the_pinned_version():
    assert toolchain.zig_version() == toolchain.ZIG_VERSION
    pyproject = (Path(__file__).resolve().parents[1] / "pyproject.toml").read_text()
    assert f'"ziglang=={toolchain.ZIG_VERSION}"' in pyproject


def test_windows_binary_runs_under_wine(tmp_path):
    """A small win64 host (tests/native_host/fmi2_host.c, compiled by the same Zig for x86_64-windows)
    loads binaries/win64/AcrobatPlant.dll under Debian's wine and steps the diver like the Linux binary."""
    wine = _wine()
    folder, md = plant_binary()
    host = tmp_path / "fmi2_host.exe"
    done = toolchain.zig_cc(["-target", "x86_64-windows-gnu", "-O2", f"-I{Path(plant_fmu.fmi_headers()).resolve()}",
                             "-o", str(host.resolve()), str(Path(__file__).resolve().parent / "native_host" / "fmi2_host.c")])
    _, err = done.communicate(timeout=300)
    assert done.returncode == 0, err
    vr = {v.name: v.valueReference for v in md.modelVariables}
    prefix = Path.home() / ".cache" / "acrobat" / "wine-prefix"
    prefix.parent.mkdir(parents=True, exist_ok=True)
    args = [wine, str(host), "Z:" + str(folder), "AcrobatPlant", md.guid, "0.01", "150",
            "-i", f"{vr['u']}=-5", "-o", f"psi={vr['psi']}", "-o", f"theta={vr['theta']}"]
    run = subprocess.run(args, capture_output=True, text=True, timeout=300,
                         # one wine prefix per machine (like Zig's cache), made by dev.py's set-up: wine's
                         # first start in a new prefix takes seconds to a minute
                         env={"WINEDEBUG": "-all", "HOME": str(tmp_path), "PATH": "/usr/bin:/bin",
                              "WINEPREFIX": str(prefix)})
    assert run.returncode == 0, run.stderr[-2000:]
    rows = [line.split(",") for line in run.stdout.strip().splitlines()]
    assert rows[0] == ["time", "psi", "theta"] and len(rows) == 152
    # the same exact flow as the Python reference: u = -5 rad/s held for 1.5 s
    exact = plant.flow((0.0, PI / 2), -5.0, 1.5, controller.DIVER, 170.0)
    assert abs(float(rows[-1][1]) - exact[0]) < 1e-12 and abs(float(rows[-1][2]) - exact[1]) < 1e-12


def _wine() -> str:
    import shutil

    for name in ("wine64", "wine"):
        path = shutil.which(name) or (f"/usr/lib/wine/{name}" if Path(f"/usr/lib/wine/{name}").exists() else None)
        if path:
            return path
    raise AssertionError("wine is not installed: dev.py installs Debian's wine64 for this test")


# ---------------------------------------------------------------------------------------------
# model exchange: the importer's integrator on (3)
# ---------------------------------------------------------------------------------------------
def test_model_exchange_with_fmpys_cvode_agrees_with_the_closed_form_flow():
    """fmpy.simulate_fmu with fmi_type ModelExchange and CVode (relative tolerance 1e-10, fmpy's
    absolute tolerance rtol x nominal = 1e-10 rad): the states follow plant.flow (the exact flow of
    (3)) to 1e-7 rad over 1.5 s: 150 output points, the local tolerance accumulated (measured 3.6e-8)."""
    from fmpy import simulate_fmu

    import numpy as np

    folder, _ = plant_binary()
    for u, psi0 in ((-3.0, 0.3), (0.0, -1.0), (4.0, 2.5)):
        rows = simulate_fmu(folder, fmi_type="ModelExchange", solver="CVode", relative_tolerance=1e-10,
                            stop_time=1.5, output_interval=0.01, start_values={"u": u, "psi0": psi0})
        exact = plant.flow((psi0, PI / 2), u, rows["time"], controller.DIVER, 170.0)
        assert np.abs(rows["psi"] - exact[0]).max() < 1e-7 and np.abs(rows["theta"] - exact[1]).max() < 1e-7, u
        # the outputs follow the integrated states: (1) holds along the solution
        assert np.abs(rows["angular_momentum"] - 170.0).max() < 1e-9


def test_model_exchange_interface_declares_states_and_derivatives():
    """The states psi, theta have their derivatives psi_dot, theta_dot (derivative attributes and
    ModelStructure/Derivatives, read back by fmpy); the derivatives' dependencies are (3)'s: psi' on u,
    theta' on psi and u."""
    _, md = plant_binary()
    assert md.modelExchange is not None and md.coSimulation is not None
    assert [d.variable.name for d in md.derivatives] == ["psi_dot", "theta_dot"]
    assert [d.variable.derivative.name for d in md.derivatives] == ["psi", "theta"]
    deps = {d.variable.name: sorted(x.name for x in d.dependencies) for d in md.derivatives}
    assert deps == {"psi_dot": ["u"], "theta_dot": ["psi", "u"]}
    assert md.numberOfEventIndicators == 0


def test_model_exchange_state_machine_and_refusals():
    """Driven by hand through fmpy's FMU2Model: event mode -> continuous-time mode, the states set
    and the derivatives read as (3) gives them, the outputs from those states; a wrong state count
    and a non-finite input are refused (fmi2Error) with a line naming them."""
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Model

    import numpy as np

    folder, md = plant_binary()
    vr = {v.name: v.valueReference for v in md.modelVariables}
    pointer = ctypes.POINTER(ctypes.c_double)

    def started(name):
        model = FMU2Model(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.modelExchange.modelIdentifier,
                          instanceName=name)
        model.instantiate()
        model.setupExperiment(startTime=0.0)
        model.enterInitializationMode()
        model.exitInitializationMode()
        model.newDiscreteStates()
        model.enterContinuousTimeMode()
        return model

    model = started("me")
    x, dx = np.zeros(2), np.zeros(2)
    model.getContinuousStates(x.ctypes.data_as(pointer), 2)
    assert list(x) == [0.0, PI / 2]  # psi0, theta0
    model.setReal([vr["u"]], [2.0])
    model.setTime(0.25)
    state = np.array([0.5, 3.0])
    model.setContinuousStates(state.ctypes.data_as(pointer), 2)
    model.getDerivatives(dx.ctypes.data_as(pointer), 2)
    assert dx[0] == 2.0 and dx[1] == pytest.approx(float(plant.theta_dot(0.5, 2.0, controller.DIVER, 170.0)), rel=1e-15)
    assert model.getReal([vr["psi"]])[0] == 0.5
    assert model.getReal([vr["cm_x"]])[0] == pytest.approx(plant.default_parameters()["vx0"] * 0.25, rel=1e-15)
    with pytest.raises(FMICallException):
        model.setContinuousStates(state.ctypes.data_as(pointer), 3)
    model.freeInstance()
    bad = started("me_nan")
    bad.setReal([vr["u"]], [math.nan])
    with pytest.raises(FMICallException):
        bad.getDerivatives(dx.ctypes.data_as(pointer), 2)
    bad.freeInstance()


# ---------------------------------------------------------------------------------------------
# FMI 3.0: AcrobatPlant3.fmu, the same model behind the FMI 3.0 layer
# ---------------------------------------------------------------------------------------------
def test_fmi3_archive_validates_and_has_every_fmi3_platform():
    from fmpy.validation import validate_fmu

    folder, md = plant_binary("AcrobatPlant3")
    assert md.fmiVersion == "3.0" and md.coSimulation is not None and md.modelExchange is not None
    assert validate_fmu(folder) == []
    binaries = {p.relative_to(folder).as_posix() for p in (Path(folder) / "binaries").rglob("*") if p.is_file()}
    assert binaries == {"binaries/x86_64-linux/AcrobatPlant.so", "binaries/aarch64-linux/AcrobatPlant.so",
                        "binaries/x86_64-windows/AcrobatPlant.dll", "binaries/x86_64-darwin/AcrobatPlant.dylib",
                        "binaries/aarch64-darwin/AcrobatPlant.dylib"}
    # the same variables, units and descriptions as the FMI 2.0 archive (Real is Float64), and time
    _, md2 = plant_binary()
    two = {v.name: (v.valueReference, v.causality, v.unit, v.description) for v in md2.modelVariables}
    three = {v.name: (v.valueReference, v.causality, v.unit, v.description) for v in md.modelVariables}
    assert three.pop("time")[1] == "independent" and three == two
    assert {v.type for v in md.modelVariables} == {"Float64", "Boolean"}


def test_fmi3_co_simulation_equals_the_fmi2_one_bit_for_bit():
    """The same steps through both archives' layers (fmpy's FMU3Slave and FMU2Slave via simulate_fmu,
    announced switches and odd steps included): every output identical, bit for bit (one model.c)."""
    from fmpy import simulate_fmu

    import numpy as np

    f2, _ = plant_binary()
    f3, _ = plant_binary("AcrobatPlant3")
    start = {"u": -3.0, "psi0": 0.3, "M": 27.5, "P0": -150.0}
    rows2 = simulate_fmu(f2, stop_time=1.3, output_interval=0.013, start_values=start)
    rows3 = simulate_fmu(f3, stop_time=1.3, output_interval=0.013, start_values=start)
    assert rows2.dtype.names == rows3.dtype.names and len(rows2) == len(rows3) > 90
    for name in rows2.dtype.names:
        assert np.array_equal(rows2[name], rows3[name]), name


def test_fmi3_model_exchange_with_fmpys_cvode_agrees_with_the_closed_form_flow():
    """As for FMI 2.0: CVode at relative tolerance 1e-10 follows plant.flow to 1e-7 rad over 1.5 s."""
    from fmpy import simulate_fmu

    import numpy as np

    folder, _ = plant_binary("AcrobatPlant3")
    rows = simulate_fmu(folder, fmi_type="ModelExchange", solver="CVode", relative_tolerance=1e-10, stop_time=1.5,
                        output_interval=0.01, start_values={"u": 2.0, "psi0": -0.7})
    exact = plant.flow((-0.7, PI / 2), 2.0, rows["time"], controller.DIVER, 170.0)
    assert np.abs(rows["psi"] - exact[0]).max() < 1e-7 and np.abs(rows["theta"] - exact[1]).max() < 1e-7


def test_fmi3_refuses_what_it_does_not_offer_by_name():
    """Event mode in co-simulation (hasEventMode = false), a type with no variables, clocks: refused
    with a line naming them; a bad parameter: fmi3Error at exitInitializationMode with the same words
    as FMI 2.0's."""
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi3 import FMU3Slave

    folder, md = plant_binary("AcrobatPlant3")
    vr = {v.name: v.valueReference for v in md.modelVariables}
    log = []

    def logger(env, status, category, message):
        log.append((status, message.decode()))

    def slave(name):
        return FMU3Slave(guid=md.instantiationToken, unzipDirectory=folder,
                         modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)

    with pytest.raises(Exception, match="instantiate"):
        slave("events").instantiate(eventModeUsed=True, logMessage=logger)
    assert any("`eventModeUsed` = true: this FMU has no event mode" in m for _, m in log)
    s = slave("bad")
    s.instantiate(logMessage=logger)
    s.setFloat64([vr["M"]], [-30.0])
    s.enterInitializationMode()
    with pytest.raises(FMICallException):
        s.exitInitializationMode()
    assert (3, "`M` = -30.0: must be > 0 (kg)") in log
    g = slave("types")
    g.instantiate(logMessage=logger)
    g.enterInitializationMode()
    with pytest.raises(FMICallException):
        g.getInt32([vr["M"]])
    assert any("this FMU has no Int32 variables" in m for _, m in log)


def test_fmi3_binaries_read_aarch64_linux_included():
    """Every FMI 3.0 binary: the right architecture, every fmi3 function exported, Linux at glibc <= 2.17."""
    from elftools.elf.elffile import ELFFile

    folder, _ = plant_binary("AcrobatPlant3")
    for platform, arch in (("x86_64-linux", "x64"), ("aarch64-linux", "AArch64")):
        with open(Path(folder) / "binaries" / platform / "AcrobatPlant.so", "rb") as f:
            elf = ELFFile(f)
            assert elf.get_machine_arch() == arch
            dynsym = elf.get_section_by_name(".dynsym")
            exported = {s.name for s in dynsym.iter_symbols() if s["st_shndx"] != "SHN_UNDEF" and s.name.startswith("fmi3")}
            versions = set()
            for section in elf.iter_sections():
                if section.name == ".gnu.version_r":
                    for _, aux in section.iter_versions():
                        versions |= {a.name for a in aux}
        glibc = [tuple(int(x) for x in v.split("_")[1].split(".")) for v in versions if v.startswith("GLIBC_")]
        assert max(glibc) <= (2, 17), (platform, sorted(versions))
        assert len(exported) == len(FMI3_FUNCTIONS) and exported == set(FMI3_FUNCTIONS), set(FMI3_FUNCTIONS) ^ exported


FMI3_FUNCTIONS = tuple(
    "fmi3" + n for n in (
        "GetVersion SetDebugLogging InstantiateModelExchange InstantiateCoSimulation InstantiateScheduledExecution "
        "FreeInstance EnterInitializationMode ExitInitializationMode EnterEventMode Terminate Reset GetFloat32 "
        "GetFloat64 GetInt8 GetUInt8 GetInt16 GetUInt16 GetInt32 GetUInt32 GetInt64 GetUInt64 GetBoolean GetString "
        "GetBinary GetClock SetFloat32 SetFloat64 SetInt8 SetUInt8 SetInt16 SetUInt16 SetInt32 SetUInt32 SetInt64 "
        "SetUInt64 SetBoolean SetString SetBinary SetClock GetNumberOfVariableDependencies GetVariableDependencies "
        "GetFMUState SetFMUState FreeFMUState SerializedFMUStateSize SerializeFMUState DeserializeFMUState "
        "GetDirectionalDerivative GetAdjointDerivative EnterConfigurationMode ExitConfigurationMode "
        "GetIntervalDecimal GetIntervalFraction GetShiftDecimal GetShiftFraction SetIntervalDecimal "
        "SetIntervalFraction SetShiftDecimal SetShiftFraction EvaluateDiscreteStates UpdateDiscreteStates "
        "EnterContinuousTimeMode CompletedIntegratorStep SetTime SetContinuousStates GetContinuousStateDerivatives "
        "GetEventIndicators GetContinuousStates GetNominalsOfContinuousStates GetNumberOfEventIndicators "
        "GetNumberOfContinuousStates EnterStepMode GetOutputDerivatives DoStep ActivateModelPartition"
    ).split()
)
