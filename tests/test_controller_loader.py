"""AcrobatController.fmu in hosts that are not Python processes: its linux64 loader finds a CPython itself.

No LD_PRELOAD, PYTHONHOME or PYTHONPATH anywhere here: the hosts run with an environment of PATH
alone (``/usr/bin:/bin``, whose ``python3`` is the machine's CPython 3.11 with its shared library),
or with no ``python3`` at all. Hosts: tests/native_host/fmi2_host.c (one FMU), fmi2_system_host.c
(the pair, a fixed-step Jacobi master like libcosim's) and ecos's own command line (C++).
References: the closed form of the diver (controller.solve, section III: T = 1.1877640750 s), and
after arrival theta turning at P0/(M1 + A1) (3) with psi = 0.
"""
from __future__ import annotations

import csv
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import controller
from importer_helpers import SYSTEM_HOST_SOURCE, compile_native_host, extract_fmu, fmu_info, run_native_host
from fmu_fixtures import build_folder, built_fmus  # noqa: F401  (fixture)

PI = math.pi
BARE = {"PATH": "/usr/bin:/bin"}  # what a C program started from a desktop or a service has, at most
DIVER = controller.solve(controller.DIVER, 170.0, 5.0, (0.0, PI / 2), (0.0, 3.5 * PI))
INERTIA = controller.DIVER.inertia


def _theta_after(t: float) -> float:
    """theta of the exact optimum at t > T: psi = 0 held, theta turning at P0/(M1 + A1) (3)."""
    return 3.5 * PI + 170.0 / (INERTIA.M1 + INERTIA.A1) * (t - DIVER.T)


@pytest.fixture(scope="module")
def fmus(built_fmus):  # noqa: F811
    """The FMUs and acrobat.ssp as `acrobat build` writes them (once per run: tests/fmu_fixtures.py)."""
    return {**built_fmus, "acrobat (SSP system)": build_folder() / "acrobat.ssp"}


@pytest.fixture(scope="module")
def extracted(fmus, tmp_path_factory):
    root = tmp_path_factory.mktemp("x")
    return {name: extract_fmu(fmus[name], root / name) for name in ("AcrobatController", "AcrobatPlant")}


def test_the_linux64_binary_is_the_loader_with_pythonfmus_runtime_behind_it(extracted):
    from elftools.elf.elffile import ELFFile

    binaries = Path(extracted["AcrobatController"]) / "binaries" / "linux64"
    assert (binaries / "pythonfmu" / "libpythonfmu-export.so").is_file()
    with open(binaries / "AcrobatController.so", "rb") as f:
        elf = ELFFile(f)
        dynsym = elf.get_section_by_name(".dynsym")
        undefined = {s.name for s in dynsym.iter_symbols() if s["st_shndx"] == "SHN_UNDEF" and s.name}
        needed = {t.needed for t in elf.get_section_by_name(".dynamic").iter_tags() if t.entry.d_tag == "DT_NEEDED"}
    assert not [u for u in undefined if u.startswith(("Py", "_Py"))]  # loads anywhere: no Python symbol needed
    assert needed <= {"libc.so.6", "libdl.so.2"}, needed


def test_native_c_host_runs_the_controller_alone_with_no_environment(extracted, tmp_path):
    """The controller alone in fmi2_host.c: its schedule from the posture (0, pi/2) held at the input,
    u = -5 until the switch of the closed form, then +5, then 0 after T."""
    host = compile_native_host(tmp_path)
    trajectory, log = run_native_host(host, extracted["AcrobatController"], 0.01, 150,
                                      inputs={"psi": 0.0, "theta": PI / 2}, outputs=["u", "t_arrival"],
                                      instance="controller", env=BARE)
    assert trajectory["controller.t_arrival"][0] == pytest.approx(DIVER.T, abs=1e-12)
    u = trajectory["controller.u"]
    t = trajectory.time
    assert np.all(u[t < 0.59] == -5.0) and np.all(u[(t > 0.6) & (t < 1.18)] == 5.0) and np.all(u[t > 1.19] == 0.0)


def _system_host_arguments(extracted, h, n):
    plant, ctrl = fmu_info(extracted["AcrobatPlant"]), fmu_info(extracted["AcrobatController"])
    args = [repr(h), str(n),
            "--fmu", "plant", str(extracted["AcrobatPlant"]), plant.model_identifier, plant.guid,
            "--fmu", "controller", str(extracted["AcrobatController"]), ctrl.model_identifier, ctrl.guid]
    from build_scripts.controller_doc import CONNECTIONS  # acrobat.ssp's wiring, announced switches and valid

    info = {"plant": plant, "controller": ctrl}
    for a, out, b, inp in CONNECTIONS:
        if info[a].variable(out).type != "Real":  # the C host carries Reals; measurement_valid starts true
            continue
        args += ["-c", f"{a}:{info[a].variable(out).value_reference}={b}:{info[b].variable(inp).value_reference}"]
    args += ["-o", f"psi=plant:{plant.variable('psi').value_reference}",
             "-o", f"theta=plant:{plant.variable('theta').value_reference}",
             "-o", f"phase_u=controller:{ctrl.variable('u').value_reference}"]
    return args


def test_native_c_host_runs_the_coupled_pair_exactly_with_no_environment(extracted, tmp_path):
    """The pair in fmi2_system_host.c (Jacobi, the announced switches connected, the FMUs' defaults:
    the diver): the plant's posture is the closed form's at every point, to 1e-12 rad."""
    host = compile_native_host(tmp_path, SYSTEM_HOST_SOURCE)
    done = subprocess.run([str(host), *_system_host_arguments(extracted, 0.01, 150)], capture_output=True, text=True,
                          env=BARE, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    rows = np.array([[float(x) for x in line.split(",")] for line in done.stdout.strip().splitlines()[1:]])
    t, psi, theta = rows[:, 0], rows[:, 1], rows[:, 2]
    exact = np.asarray(DIVER.state(np.minimum(t, DIVER.T)))
    before = t <= DIVER.T
    assert np.abs(psi[before] - exact[0][before]).max() < 1e-12
    assert np.abs(theta[before] - exact[1][before]).max() < 1e-12
    after = ~before
    assert np.abs(psi[after]).max() < 1e-12
    assert np.abs(theta[after] - np.array([_theta_after(x) for x in t[after]])).max() < 1e-11


def test_ecos_command_line_runs_the_ssp_with_no_environment(fmus, tmp_path):
    """ecos's command line (a C++ program, the controller's interpreter started by the loader) runs
    acrobat.ssp as `acrobat build` writes it, no parameter set named: at 1.49 s (its last row) the
    posture is the exact optimum's to the CSV's 6 decimals (5e-7 rad)."""
    import ecospy

    ecos = Path(ecospy.__file__).parent / "binaries" / "ecos"
    ecos.chmod(ecos.stat().st_mode | 0o111)  # pip does not keep the exec bit of the shipped binary
    ssp = tmp_path / "acrobat.ssp"
    shutil.copy2(fmus["acrobat (SSP system)"], ssp)
    done = subprocess.run([str(ecos), "simulate", "--path", str(ssp), "--stepSize", "0.01", "--stopTime", "1.5"],
                          cwd=tmp_path, capture_output=True, text=True, env=BARE, timeout=300)
    assert done.returncode == 0, (done.stdout + done.stderr)[-3000:]
    with open(tmp_path / "acrobat.csv") as f:
        rows = list(csv.reader(f))
    header = [h.strip() for h in rows[0]]
    last = [float(x) for x in rows[-1]]
    t = last[header.index("time")]
    assert t == pytest.approx(1.49)
    assert abs(last[header.index("plant::psi[REAL]")]) <= 5e-7
    assert last[header.index("plant::theta[REAL]")] == pytest.approx(_theta_after(t), abs=5e-7)


def _instantiate_in_bare_host(extracted, tmp_path, env, unshare_library=None):
    """fmi2_host.c on the controller with ``env``; optionally with the machine's libpython hidden
    (a private mount namespace binds /dev/null over it: root only, as in CI)."""
    host = compile_native_host(tmp_path)
    info = fmu_info(extracted["AcrobatController"])
    command = [str(host), str(extracted["AcrobatController"]), info.model_identifier, info.guid, "0.01", "1"]
    if unshare_library:
        unshare, mount = shutil.which("unshare"), shutil.which("mount")
        assert unshare and mount, "util-linux's unshare and mount are needed (Debian: util-linux, mount)"
        command = [unshare, "-m", "/bin/sh", "-c", f'{mount} --bind /dev/null "$0" && exec "$@"', unshare_library,
                   *command]
    return subprocess.run(command, capture_output=True, text=True, env=env, timeout=60)


def test_no_cpython_anywhere_is_one_line_and_null_not_a_crash(extracted, tmp_path):
    """No python3 on PATH and the machine's libpython hidden: fmi2Instantiate logs one line through
    the host's logger (what is missing, what to install, which variable to set) and returns NULL."""
    libraries = sorted(Path("/usr/lib/x86_64-linux-gnu").glob("libpython3.*.so.1.0"))
    assert libraries, "this machine has no Debian libpython3.X (the test hides it to show the message)"
    assert len(libraries) == 1, libraries
    done = _instantiate_in_bare_host(extracted, tmp_path, {"PATH": "/nonexistent"}, str(libraries[0]))
    assert done.returncode == 2, done.stderr  # fmi2_host: fmi2Instantiate returned NULL
    lines = [line for line in done.stderr.splitlines() if "AcrobatController needs" in line]
    assert len(lines) == 1, done.stderr
    assert "CPython 3.10 or newer shared library" in lines[0] and "ACROBAT_LIBPYTHON" in lines[0]
    assert "apt-get install libpython3" in lines[0]
    assert "Segmentation" not in done.stderr and "Traceback" not in done.stderr


def test_acrobat_libpython_names_the_library_and_a_wrong_one_is_said(extracted, tmp_path):
    real = Path(sys.base_prefix) / "lib" / f"libpython{sys.version_info[0]}.{sys.version_info[1]}.so.1.0"
    ok = _instantiate_in_bare_host(extracted, tmp_path, dict(BARE, ACROBAT_LIBPYTHON=str(real)))
    assert ok.returncode == 0, ok.stderr[-2000:]
    wrong = _instantiate_in_bare_host(extracted, tmp_path, dict(BARE, ACROBAT_LIBPYTHON="/nowhere/libpython3.99.so"))
    assert wrong.returncode == 2
    assert "ACROBAT_LIBPYTHON = /nowhere/libpython3.99.so: no such file" in wrong.stderr


def test_a_python_host_is_used_as_it_is(fmus):
    """In a Python process (fmpy) the loader finds the interpreter already there and changes nothing:
    the same outputs as the closed form, the host's sys.path as it was."""
    from fmpy import simulate_fmu

    before = list(sys.path)
    rows = simulate_fmu(str(fmus["AcrobatController"]), stop_time=1.5, output_interval=0.01,
                        start_values={"psi": 0.0, "theta": PI / 2})
    assert rows["t_arrival"][0] == pytest.approx(DIVER.T, abs=1e-12)
    assert sys.path == before
    assert os.environ.get("PYTHONHOME") is None  # nothing set in the host's environment either
