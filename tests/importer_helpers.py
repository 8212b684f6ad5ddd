"""Drive FMUs through importers other than our own master: libcosim, ecos and a native C host.

Each runner takes the same description of a system (FMU paths by instance name, connections
``(from_instance, output, to_instance, input)``, start values by instance and variable name, a
fixed communication step and a number of steps) and returns a :class:`Trajectory` with one row per
communication point ``t_k = k h`` (``k = 0..n_steps``), labelled with the tool that produced it.

The importers know nothing of this project: value references and types come from each FMU's
``modelDescription.xml`` (read here with the standard library, not with fmpy, so that a fault in
fmpy's reader cannot hide a fault in the FMU).

Measured conventions (libcosimpy 0.0.6, ecospy 0.7.2, docs/fmi-findings.md): both masters are
fixed-step Jacobi schemes. Every instance steps ``[t_k, t_k + h]`` with the inputs it got at
``t_k``; outputs are transferred to the connected inputs only after all instances stepped. So
every link carries one step of delay and the input is a zero-order hold of the sender's output
at the step start.
"""
from __future__ import annotations

import ctypes
import json
import os
import signal
import shutil
import subprocess
import sys
import sysconfig
import time
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from xml.etree import ElementTree

import numpy as np

from build_scripts.controller_doc import CONNECTIONS as _SSP_CONNECTIONS

__all__ = [
    "ModelVariable",
    "FmuInfo",
    "fmu_info",
    "Trajectory",
    "run_libcosim",
    "run_libcosim_ssp",
    "run_ecos",
    "run_ecos_ssp",
    "run_fmpy_ssp",
    "run_gauss_seidel",
    "ssp_parameter_set_names",
    "NATIVE_HOST_SOURCE",
    "compile_native_host",
    "native_host_environment",
    "extract_fmu",
    "run_native_host",
    "run_isolated",
    "STOCK_VENV",
    "stock_python",
    "run_stock_host",
    "DIVER_PROBLEM",
    "PAIR_CONNECTIONS",
    "ANNOUNCED_CONNECTIONS",
    "PAIR_OBSERVED",
    "diver_solution",
    "pair_models",
    "pair_start_values",
    "jacobi_schedule",
    "jacobi_feedback",
    "late_switch_bound",
]

Connection = tuple[str, str, str, str]  # (from_instance, output name, to_instance, input name)
StartValues = Mapping[str, Mapping[str, float | bool | int]]  # instance -> variable name -> value

NATIVE_HOST_SOURCE = Path(__file__).resolve().parent / "native_host" / "fmi2_host.c"
SYSTEM_HOST_SOURCE = Path(__file__).resolve().parent / "native_host" / "fmi2_system_host.c"


# --------------------------------------------------------------------------------------------- FMU


@dataclass(frozen=True)
class ModelVariable:
    """One ScalarVariable of a modelDescription.xml (FMI 2.0 section 2.2.7)."""

    name: str
    value_reference: int
    type: str  # Real | Integer | Boolean | String | Enumeration
    causality: str
    variability: str
    start: str | None


@dataclass(frozen=True)
class FmuInfo:
    """What an importer needs from an FMU's modelDescription.xml."""

    path: Path
    model_identifier: str
    guid: str
    variables: dict[str, ModelVariable]

    def variable(self, name: str) -> ModelVariable:
        """The variable ``name``; a KeyError naming the FMU and the variables it has otherwise."""
        try:
            return self.variables[name]
        except KeyError:
            raise KeyError(
                f"`{name}`: not a variable of {self.path.name}; it has {', '.join(self.variables)}"
            ) from None

    def names(self, causality: str) -> list[str]:
        """Names of the variables with this causality, in modelDescription order."""
        return [v.name for v in self.variables.values() if v.causality == causality]


def fmu_info(fmu: str | os.PathLike) -> FmuInfo:
    """Read ``modelDescription.xml`` of an FMI 2.0 co-simulation FMU (zip file or extracted folder)."""
    path = Path(fmu)
    if path.is_dir():
        xml = (path / "modelDescription.xml").read_bytes()
    else:
        with zipfile.ZipFile(path) as archive:
            xml = archive.read("modelDescription.xml")
    root = ElementTree.fromstring(xml)
    if root.get("fmiVersion") != "2.0":
        raise ValueError(f"`fmiVersion` = {root.get('fmiVersion')!r} in {path.name}: allowed '2.0'")
    cosim = root.find("CoSimulation")
    if cosim is None:
        raise ValueError(f"{path.name}: no <CoSimulation> element; allowed: FMI 2.0 co-simulation FMUs")
    variables = {}
    for sv in root.find("ModelVariables"):
        typed = next(child for child in sv if child.tag in ("Real", "Integer", "Boolean", "String", "Enumeration"))
        variables[sv.get("name")] = ModelVariable(
            name=sv.get("name"),
            value_reference=int(sv.get("valueReference")),
            type=typed.tag,
            causality=sv.get("causality", "local"),
            variability=sv.get("variability", "continuous"),
            start=typed.get("start"),
        )
    return FmuInfo(path, cosim.get("modelIdentifier"), root.get("guid"), variables)


def extract_fmu(fmu: str | os.PathLike, directory: str | os.PathLike) -> Path:
    """Unzip ``fmu`` into ``directory`` (created) and return it (absolute)."""
    target = Path(directory).resolve()
    target.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(target)
    return target


# ---------------------------------------------------------------------------------------- results


@dataclass
class Trajectory:
    """Values at the communication points ``time[k] = k h`` of one run of one importer.

    ``values`` maps ``"instance.variable"`` to an array as long as ``time``. ``tool`` names the
    importer and its version, ``steps_per_second`` the master's stepping rate in that run (wall
    clock of the stepping alone, recording included).
    """

    tool: str
    time: np.ndarray
    values: dict[str, np.ndarray] = field(default_factory=dict)
    steps_per_second: float = float("nan")

    def __getitem__(self, key: str) -> np.ndarray:
        try:
            return self.values[key]
        except KeyError:
            raise KeyError(f"`{key}`: not recorded by {self.tool}; recorded: {', '.join(self.values)}") from None


def _version(distribution: str) -> str:
    return metadata.version(distribution)


def _infos(models: Mapping[str, str | os.PathLike]) -> dict[str, FmuInfo]:
    return {instance: fmu_info(path) for instance, path in models.items()}


def _check_connections(infos: Mapping[str, FmuInfo], connections: Sequence[Connection]) -> None:
    for source, output, sink, input_ in connections:
        out_var, in_var = infos[source].variable(output), infos[sink].variable(input_)
        if out_var.causality != "output" or in_var.causality != "input":
            raise ValueError(
                f"connection `{source}.{output}` -> `{sink}.{input_}`: causalities are "
                f"{out_var.causality} -> {in_var.causality}; allowed output -> input"
            )
        if out_var.type != in_var.type:
            raise ValueError(
                f"connection `{source}.{output}` -> `{sink}.{input_}`: types {out_var.type} -> {in_var.type}; must match"
            )


# --------------------------------------------------------------------------------------- libcosim


def _libcosim_samples(observer, slave: int, vr: int, variable_type: str, count: int):
    """All ``count`` time-series samples of one variable, from step 0.

    Calls libcosimc directly: libcosimpy 0.0.6's ``time_series_real_samples`` trims its result by
    the number of zero step numbers, so it always drops one sample when step 0 is included.
    """
    from libcosimpy._internal import libcosimc, wrap_function
    from libcosimpy.CosimObserver import CosimObserver

    c_type = {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Boolean": ctypes.c_int}[variable_type]
    kind = "real" if variable_type == "Real" else "integer"
    funcname = f"cosim_observer_slave_get_{kind}_samples"
    get_samples = wrap_function(
        lib=libcosimc(),
        funcname=funcname,
        argtypes=[
            ctypes.POINTER(CosimObserver), ctypes.c_int, ctypes.c_uint32, ctypes.c_int64, ctypes.c_size_t,
            c_type * count, ctypes.c_int64 * count, ctypes.c_int64 * count,
        ],
        restype=ctypes.c_int64,
    )
    values, steps, times = (c_type * count)(), (ctypes.c_int64 * count)(), (ctypes.c_int64 * count)()
    got = get_samples(observer.ptr(), slave, vr, 0, count, values, steps, times)
    if got != count:
        raise RuntimeError(f"libcosim returned {got} samples of value reference {vr} of slave {slave}; expected {count}")
    return np.array(times[:], dtype=np.int64), np.array(steps[:], dtype=np.int64), np.array(values[:], dtype=float)


def _libcosim_error(what: str) -> RuntimeError:
    from libcosimpy._internal import get_last_error_message

    return RuntimeError(f"libcosim: {what} failed: {get_last_error_message()}")


def _libcosim_set_start(execution, slave: int, var: ModelVariable, value) -> None:
    setters = {
        "Real": lambda: execution.real_initial_value(slave, var.value_reference, float(value)),
        "Integer": lambda: execution.integer_initial_value(slave, var.value_reference, int(value)),
        "Boolean": lambda: execution.boolean_initial_value(slave, var.value_reference, bool(value)),
    }
    if var.type not in setters:
        raise ValueError(f"`{var.name}` of type {var.type}: allowed start values of Real, Integer, Boolean")
    if not setters[var.type]():
        raise _libcosim_error(f"setting the start value {var.name} = {value!r}")


def _libcosim_record(execution, observer, slaves, infos, observe, n_steps, step_ns, tool, seconds) -> Trajectory:
    count = n_steps + 1
    values = {}
    times = None
    for instance, names in observe.items():
        for name in names:
            var = infos[instance].variable(name)
            t_ns, steps, samples = _libcosim_samples(observer, slaves[instance], var.value_reference, var.type, count)
            if not np.array_equal(steps, np.arange(count)):
                raise RuntimeError(f"libcosim: samples of {instance}.{name} at steps {steps}; expected 0..{n_steps}")
            times = t_ns
            values[f"{instance}.{name}"] = samples
    if times is None:
        times = np.arange(count, dtype=np.int64) * step_ns
    return Trajectory(tool, times * 1e-9, values, n_steps / seconds if seconds > 0 else float("inf"))


def run_libcosim(
    models: Mapping[str, str | os.PathLike],
    connections: Sequence[Connection],
    start_values: StartValues,
    step: float,
    n_steps: int,
    observe: Mapping[str, Sequence[str]],
) -> Trajectory:
    """Run the system in Open Simulation Platform's libcosim (its fixed-step algorithm, step ``step`` s).

    Time in libcosim is an integer number of nanoseconds: ``step`` must be a whole number of ns.
    """
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    step_ns = round(step * 1e9)
    if abs(step_ns * 1e-9 - step) > 1e-15 * max(1.0, step) or step_ns <= 0:
        raise ValueError(f"`step` = {step!r}: must be a positive whole number of nanoseconds for libcosim")
    infos = _infos(models)
    _check_connections(infos, connections)
    log_output_level(CosimLogLevel.WARNING)
    execution = CosimExecution.from_step_size(step_ns)
    slaves = {}
    keep_alive = []  # the local slave objects must outlive the execution's use of them
    for instance, path in models.items():
        local = CosimLocalSlave(os.fspath(Path(path).resolve()), instance)
        keep_alive.append(local)
        index = execution.add_local_slave(local)
        if index < 0:
            raise _libcosim_error(f"loading {instance} from {path}")
        slaves[instance] = index
    for instance, values in start_values.items():
        for name, value in values.items():
            _libcosim_set_start(execution, slaves[instance], infos[instance].variable(name), value)
    connect = {"Real": execution.connect_real_variables, "Integer": execution.connect_integer_variables,
               "Boolean": execution.connect_boolean_variables}
    for source, output, sink, input_ in connections:
        out_var, in_var = infos[source].variable(output), infos[sink].variable(input_)
        if connect[out_var.type](slaves[source], out_var.value_reference, slaves[sink], in_var.value_reference) != 0:
            raise _libcosim_error(f"connecting {source}.{output} -> {sink}.{input_}")
    observer = CosimObserver.create_time_series(buffer_size=n_steps + 1)  # default buffer: 10000 samples
    if not execution.add_observer(observer):
        raise _libcosim_error("adding the time-series observer")
    cosim_type = {"Real": CosimVariableType.REAL, "Integer": CosimVariableType.INTEGER, "Boolean": CosimVariableType.BOOLEAN}
    for instance, names in observe.items():
        for name in names:
            var = infos[instance].variable(name)
            if not observer.start_time_series(slaves[instance], var.value_reference, cosim_type[var.type]):
                raise _libcosim_error(f"observing {instance}.{name}")
    started = time.perf_counter()
    ok = execution.step(n_steps)
    seconds = time.perf_counter() - started
    if not ok:
        raise _libcosim_error(f"stepping {n_steps} steps of {step} s (status: {execution.status()})")
    tool = f"libcosim (libcosimpy {_version('libcosimpy')}, fixed-step algorithm, h = {step:g} s)"
    trajectory = _libcosim_record(execution, observer, slaves, infos, observe, n_steps, step_ns, tool, seconds)
    del keep_alive
    return trajectory


def run_libcosim_ssp(
    ssp: str | os.PathLike,
    step: float,
    n_steps: int,
    observe: Mapping[str, Sequence[str]],
    fmus: Mapping[str, str | os.PathLike],
) -> Trajectory:
    """Run an SSP system file in libcosim with its fixed step ``step`` s.

    ``fmus`` maps instance names of the SSP to FMU files, only to read their value references.
    """
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    step_ns = round(step * 1e9)
    log_output_level(CosimLogLevel.WARNING)
    try:
        execution = CosimExecution.from_ssp_file(os.fspath(Path(ssp).resolve()), step_ns)
    except AssertionError as error:
        raise _libcosim_error(f"loading the SSP {ssp} ({error})") from None
    infos = _infos(fmus)
    slaves = {instance: execution.slave_index_from_instance_name(instance) for instance in fmus}
    missing = [instance for instance, index in slaves.items() if index is None]
    if missing:
        names = [info.name.decode() for info in execution.slave_infos()]
        raise ValueError(f"instances {missing}: not in the SSP {Path(ssp).name}; it has {names}")
    observer = CosimObserver.create_time_series(buffer_size=n_steps + 1)
    if not execution.add_observer(observer):
        raise _libcosim_error("adding the time-series observer")
    cosim_type = {"Real": CosimVariableType.REAL, "Integer": CosimVariableType.INTEGER, "Boolean": CosimVariableType.BOOLEAN}
    for instance, names in observe.items():
        for name in names:
            var = infos[instance].variable(name)
            observer.start_time_series(slaves[instance], var.value_reference, cosim_type[var.type])
    started = time.perf_counter()
    ok = execution.step(n_steps)
    seconds = time.perf_counter() - started
    if not ok:
        raise _libcosim_error(f"stepping the SSP {n_steps} steps of {step} s")
    tool = f"libcosim (libcosimpy {_version('libcosimpy')}, SSP {Path(ssp).name}, h = {step:g} s)"
    return _libcosim_record(execution, observer, slaves, infos, observe, n_steps, step_ns, tool, seconds)


# ------------------------------------------------------------------------------------------- ecos


def _ecos_error(what: str) -> RuntimeError:
    from ecospy.lib import EcosLib

    return RuntimeError(f"ecos: {what} failed: {EcosLib.get_last_error()}")


def _import_ecospy() -> None:
    """Import ecospy, turning a missing system library into one actionable line."""
    try:
        import ecospy.lib  # noqa: F401  (loads libecosc.so, which links libtbb.so.12)
    except OSError as error:
        raise RuntimeError(f"ecospy cannot load its library ({error}); on Debian: apt-get install -y libtbb12") from None


def run_ecos(
    models: Mapping[str, str | os.PathLike],
    connections: Sequence[Connection],
    start_values: StartValues,
    step: float,
    n_steps: int,
    observe: Mapping[str, Sequence[str]],
    *,
    record: bool = True,
) -> Trajectory:
    """Run the system in ecos (ecospy's fixed-step algorithm, step ``step`` s).

    ``record=False`` reads the observed variables only at the end (``time`` then holds the last
    point only): the stepping rate is then ecos's own, without a Python callback per step.
    Needs Debian's ``libtbb12`` (ecospy's library links it).
    """
    _import_ecospy()
    from ecospy.EcosSimulation import EcosSimulation, SimulationListener
    from ecospy.EcosSimulationStructure import EcosSimulationStructure
    from ecospy.lib import EcosLib

    infos = _infos(models)
    _check_connections(infos, connections)
    EcosLib.set_log_level("warn")
    parameters = {}
    for instance, values in start_values.items():
        for name, value in values.items():
            kind = infos[instance].variable(name).type
            cast = {"Real": float, "Integer": int, "Boolean": bool}[kind]
            parameters[f"{instance}::{name}"] = cast(value)
    identifiers = [(f"{instance}::{name}", f"{instance}.{name}", infos[instance].variable(name).type)
                   for instance, names in observe.items() for name in names]
    getters = {"Real": "get_real", "Integer": "get_integer", "Boolean": "get_bool"}

    with EcosSimulationStructure() as structure:
        for instance, path in models.items():
            structure.add_model(instance, os.fspath(Path(path).resolve()))
        make = {"Real": structure.make_real_connection, "Integer": structure.make_int_connection,
                "Boolean": structure.make_bool_connection}
        for source, output, sink, input_ in connections:
            make[infos[source].variable(output).type](f"{source}::{output}", f"{sink}::{input_}")
        if parameters and not structure.add_parameter_set("start", parameters):
            raise _ecos_error("adding the start values")
        with EcosSimulation(structure=structure, step_size=step) as sim:
            rows: list[list[float]] = []

            def read() -> list[float]:
                return [float(getattr(sim, getters[kind])(ident)) for ident, _, kind in identifiers]

            class Recorder(SimulationListener):
                def post(self, info):
                    rows.append(read())

            if not sim.init(parameter_set="start" if parameters else None):
                raise _ecos_error("initialization")
            if record:
                rows.append(read())
                sim.add_listener("recorder", Recorder())
            started = time.perf_counter()
            sim.step(n_steps)
            seconds = time.perf_counter() - started
            t_end = sim.get_time()
            if not record:
                rows.append(read())
            sim.terminate()
    expected = n_steps * step
    if abs(t_end - expected) > 1e-9 * max(1.0, expected):
        raise RuntimeError(f"ecos stopped at t = {t_end!r} s after {n_steps} steps of {step} s; expected {expected!r}")
    data = np.array(rows, dtype=float).reshape(len(rows), len(identifiers))
    times = np.arange(n_steps + 1) * step if record else np.array([n_steps * step])
    if len(times) != len(data):
        raise RuntimeError(f"ecos recorded {len(data)} rows for {n_steps} steps; expected {len(times)}")
    tool = f"ecos (ecospy {_version('ecospy')}, fixed-step algorithm, h = {step:g} s)"
    values = {key: data[:, k] for k, (_, key, _) in enumerate(identifiers)}
    return Trajectory(tool, times, values, n_steps / seconds if seconds > 0 else float("inf"))


def run_ecos_ssp(
    ssp: str | os.PathLike,
    step: float,
    n_steps: int,
    observe: Mapping[str, Sequence[str]],
    parameter_set: str | None = None,
) -> Trajectory:
    """Run an SSP system file in ecos (fixed step ``step`` s), applying the named ``parameter_set`` at init.

    ecos collects the SSP's ParameterBindings into parameter sets by their ``ssv:ParameterSet``
    name and applies exactly one named set at ``init`` (none when ``parameter_set`` is None).
    Values are read after each step through a listener; time is ``k h``.
    """
    _import_ecospy()
    from ecospy.EcosSimulation import EcosSimulation, SimulationListener
    from ecospy.lib import EcosLib

    EcosLib.set_log_level("warn")
    identifiers = [(f"{instance}::{name}", f"{instance}.{name}") for instance, names in observe.items() for name in names]
    rows: list[list[float]] = []
    with EcosSimulation(ssp_path=os.fspath(Path(ssp).resolve()), step_size=step) as sim:

        def read() -> list[float]:
            return [float(sim.get_real(ident)) for ident, _ in identifiers]

        class Recorder(SimulationListener):
            def post(self, info):
                rows.append(read())

        if not sim.init(parameter_set=parameter_set):
            raise _ecos_error(f"initialization with the parameter set {parameter_set!r} of {Path(ssp).name}")
        rows.append(read())
        sim.add_listener("recorder", Recorder())
        started = time.perf_counter()
        sim.step(n_steps)
        seconds = time.perf_counter() - started
        sim.terminate()
    data = np.array(rows, dtype=float).reshape(len(rows), len(identifiers))
    if len(data) != n_steps + 1:
        raise RuntimeError(f"ecos recorded {len(data)} rows for {n_steps} steps; expected {n_steps + 1}")
    tool = f"ecos (ecospy {_version('ecospy')}, SSP {Path(ssp).name}, parameter set {parameter_set!r}, h = {step:g} s)"
    return Trajectory(tool, np.arange(n_steps + 1) * step, {key: data[:, k] for k, (_, key) in enumerate(identifiers)},
                      n_steps / seconds if seconds > 0 else float("inf"))


def ssp_parameter_set_names(ssp: str | os.PathLike) -> list[str]:
    """The distinct ``ssv:ParameterSet`` names of an SSP archive's SystemStructure.ssd, in order."""
    with zipfile.ZipFile(ssp) as archive:
        root = ElementTree.fromstring(archive.read("SystemStructure.ssd"))
    ssv = "{http://ssp-standard.org/SSP1/SystemStructureParameterValues}"
    names = [e.get("name") for e in root.iter(f"{ssv}ParameterSet")]
    return list(dict.fromkeys(names))


# -------------------------------------------------------------------------------------- fmpy.ssp


def run_fmpy_ssp(
    ssp: str | os.PathLike,
    step: float,
    stop_time: float,
    observe: Mapping[str, Sequence[str]],
) -> Trajectory:
    """Run an SSP system file through ``fmpy.ssp.simulate_ssp`` as a user would: no
    ``parameter_set`` (fmpy then ignores the SSP's ParameterBindings: the FMUs' defaults hold).

    fmpy's master (read in ``fmpy/ssp/simulation.py``): every connector starts at 0 (False), the
    FMUs are stepped one after the other with the inputs set from the connector values before the
    step, and the connections are applied only after all FMUs stepped (Jacobi, no start-up
    exchange); its time is a running sum ``time += step_size``, and each row holds the values
    after the step stamped with the step's start. Here the rows are restamped with their end,
    ``k h`` (k = 1..n), so that ``time[k]`` is the time the values belong to.
    """
    from fmpy.ssp.simulation import simulate_ssp

    started = time.perf_counter()
    rows = simulate_ssp(os.fspath(ssp), stop_time=stop_time, step_size=step)
    seconds = time.perf_counter() - started
    n = len(rows)
    values = {f"{instance}.{name}": np.asarray(rows[f"{instance}.{name}"], dtype=float)
              for instance, names in observe.items() for name in names}
    tool = f"fmpy.ssp.simulate_ssp (fmpy {_version('fmpy')}, SSP {Path(ssp).name}, no parameter_set, h = {step:g} s)"
    return Trajectory(tool, np.arange(1, n + 1) * step, values, n / seconds if seconds > 0 else float("inf"))


# ------------------------------------------------------------------- a Gauss-Seidel master


def run_gauss_seidel(
    models: Mapping[str, str | os.PathLike],
    connections: Sequence[Connection],
    order: Sequence[str],
    step: float,
    n_steps: int,
    observe: Mapping[str, Sequence[str]],
) -> Trajectory:
    """A fixed-step Gauss-Seidel master over fmpy's ``FMU2Slave`` (the FMUs' own binaries, their
    default start values). None of the installable importers steps that way, so this loop is ours:
    in initialization mode the connections are propagated once in ``order`` (each instance's outputs
    read and written to the inputs they feed); then each step ``[k h, (k+1) h]`` steps the instances
    one after the other in ``order``, each one's outputs passed on right after its own step, so a
    later instance steps with the earlier ones' outputs at the step's end."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    units, refs = {}, {}
    for instance, path in models.items():
        md = read_model_description(os.fspath(path))
        unit = FMU2Slave(guid=md.guid, unzipDirectory=extract(os.fspath(path)),
                         modelIdentifier=md.coSimulation.modelIdentifier, instanceName=instance)
        unit.instantiate()
        unit.setupExperiment(startTime=0.0)
        unit.enterInitializationMode()
        units[instance] = unit
        refs[instance] = {v.name: (v.valueReference, v.type) for v in md.modelVariables}

    def get(instance, name):
        vr, kind = refs[instance][name]
        return {"Real": units[instance].getReal, "Integer": units[instance].getInteger,
                "Boolean": units[instance].getBoolean}[kind]([vr])[0]

    def pass_on(source):
        for src, output, sink, input_ in connections:
            if src == source:
                vr, kind = refs[sink][input_]
                {"Real": units[sink].setReal, "Integer": units[sink].setInteger,
                 "Boolean": units[sink].setBoolean}[kind]([vr], [get(source, output)])

    for instance in order:
        pass_on(instance)
    for unit in units.values():
        unit.exitInitializationMode()
    rows = []
    started = time.perf_counter()
    for k in range(n_steps):
        for instance in order:
            units[instance].doStep(currentCommunicationPoint=k * step, communicationStepSize=step)
            pass_on(instance)
        rows.append([float(get(i, n)) for i, names in observe.items() for n in names])
    seconds = time.perf_counter() - started
    for unit in units.values():
        unit.terminate()
        unit.freeInstance()
    data = np.array(rows, dtype=float)
    keys = [f"{i}.{n}" for i, names in observe.items() for n in names]
    tool = f"Gauss-Seidel over fmpy {_version('fmpy')} FMU2Slave, order {' -> '.join(order)}, h = {step:g} s"
    return Trajectory(tool, np.arange(1, n_steps + 1) * step, {key: data[:, j] for j, key in enumerate(keys)},
                      n_steps / seconds if seconds > 0 else float("inf"))


# ------------------------------------------------------------------------------------ native host


def compile_native_host(out_dir: str | os.PathLike, source: Path = NATIVE_HOST_SOURCE) -> Path:
    """Compile ``native_host/fmi2_host.c`` (or another host ``source``) with gcc into ``out_dir`` and
    return its path.

    Fails (RuntimeError with gcc's message) when gcc is missing or the compilation fails.
    """
    gcc = shutil.which("gcc")
    if gcc is None:
        raise RuntimeError("gcc: not found on PATH; the native-host test needs a C compiler (apt-get install gcc)")
    binary = Path(out_dir).resolve() / source.stem
    command = [gcc, "-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", "-o", str(binary), str(source), "-ldl"]
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"gcc failed ({done.returncode}): {' '.join(command)}\n{done.stderr}")
    return binary


def native_host_environment() -> dict[str, str]:
    """The environment a non-Python host needs to run a pythonfmu FMU (docs/fmi-findings.md).

    Only these variables (plus a minimal PATH without python): ``LD_PRELOAD`` = the base
    interpreter's shared libpython (``sysconfig`` LIBDIR/INSTSONAME; the FMU binary does not link
    it), ``PYTHONHOME`` = ``sys.base_prefix`` (the standard library) and ``PYTHONPATH`` = this
    venv's site-packages (numpy, scipy for the FMU's code).
    """
    libdir, soname = sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("INSTSONAME")
    if not libdir or not soname:
        raise RuntimeError(f"sysconfig LIBDIR = {libdir!r}, INSTSONAME = {soname!r}: this Python has no shared libpython")
    libpython = Path(libdir) / soname
    if not libpython.is_file() or soname.endswith(".a"):
        raise RuntimeError(f"`libpython` = {libpython}: no such shared library (build Python with --enable-shared)")
    return {
        "PATH": "/usr/bin:/bin",
        "LD_PRELOAD": str(libpython),
        "PYTHONHOME": sys.base_prefix,
        "PYTHONPATH": sysconfig.get_paths()["purelib"],
    }


def run_native_host(
    host: str | os.PathLike,
    extracted: str | os.PathLike,
    step: float,
    n_steps: int,
    *,
    start_values: Mapping[str, float] = {},
    inputs: Mapping[str, float] = {},
    outputs: Sequence[str],
    instance: str = "fmu",
    env: Mapping[str, str] | None = None,
    timeout: float = 60.0,
) -> tuple[Trajectory, str]:
    """Run the compiled C host on an extracted FMU; returns the trajectory and the host's stderr.

    Value references are looked up here by name in the FMU's modelDescription.xml and passed to
    the host on its command line. ``inputs`` are Real inputs held constant. Values are keyed
    ``"{instance}.{name}"`` like the other runners'. Raises RuntimeError
    with the host's stderr when it exits non-zero.
    """
    info = fmu_info(extracted)
    command = [os.fspath(host), os.fspath(Path(extracted).resolve()), info.model_identifier, info.guid,
               repr(float(step)), str(n_steps)]
    for name, value in start_values.items():
        command += ["-s", f"{info.variable(name).value_reference}={float(value)!r}"]
    for name, value in inputs.items():
        command += ["-i", f"{info.variable(name).value_reference}={float(value)!r}"]
    for name in outputs:
        command += ["-o", f"{name}={info.variable(name).value_reference}"]
    environment = native_host_environment() if env is None else dict(env)
    done = subprocess.run(command, capture_output=True, text=True, env=environment, timeout=timeout)
    if done.returncode != 0:
        raise RuntimeError(f"fmi2_host exited with {done.returncode}: {' '.join(command)}\n{done.stderr}")
    lines = done.stdout.strip().splitlines()
    header = lines[0].split(",")
    data = np.array([[float(x) for x in line.split(",")] for line in lines[1:]], dtype=float)
    rate = float("nan")
    for line in done.stderr.splitlines():
        if line.startswith("fmi2_host:") and "steps/s" in line:
            rate = float(line.rsplit("(", 1)[1].split()[0])
    values = {f"{instance}.{name}": data[:, k + 1] for k, name in enumerate(header[1:])}
    tool = f"native C host (tests/native_host/fmi2_host.c, dlopen, h = {step:g} s)"
    return Trajectory(tool, data[:, 0], values, rate), done.stderr


# ------------------------------------------------------------------------ a stock CPython host

#: the second venv: a stock CPython (this interpreter's base) with only libcosimpy and ecospy
STOCK_VENV = Path(__file__).resolve().parents[1] / ".venv-stock"
STOCK_HOST = Path(__file__).resolve().parent / "stock_host.py"
STOCK_PACKAGES = ("libcosimpy", "ecospy")


def stock_python() -> Path:
    """The interpreter of :data:`STOCK_VENV`, created on first use: ``python -m venv`` from this
    interpreter's base installation (no site-packages of ours) and ``pip install`` of libcosimpy and
    ecospy at the versions installed here, as a user installs them (they pull no numpy). Raises
    RuntimeError with pip's message when that fails (no index reachable); a test then fails."""
    pins = [f"{name}=={_version(name)}" for name in STOCK_PACKAGES]
    python = STOCK_VENV / "bin" / "python"
    stamp = STOCK_VENV / ".installed"
    if python.exists() and stamp.exists() and stamp.read_text() == " ".join(pins):
        return python
    base = Path(sys.base_prefix) / "bin" / f"python{sys.version_info.major}.{sys.version_info.minor}"
    for command in ([str(base), "-m", "venv", "--clear", str(STOCK_VENV)],
                    [str(python), "-m", "pip", "install", "-q", "--disable-pip-version-check", *pins]):
        done = subprocess.run(command, capture_output=True, text=True, timeout=600)
        if done.returncode != 0:
            raise RuntimeError(f"`{' '.join(command)}` failed ({done.returncode}): {done.stderr.strip()[-2000:]}")
    stamp.write_text(" ".join(pins))
    return python


def run_stock_host(spec: Mapping, *, timeout: float = 120.0) -> dict:
    """Run ``tests/stock_host.py`` with ``spec`` in the stock venv; returns its JSON report.
    A crash of the host (an FMU that imports numpy: exit 139 or an error) is a RuntimeError with its stderr."""
    python = stock_python()
    done = subprocess.run([str(python), str(STOCK_HOST), json.dumps(spec, default=os.fspath)],
                          capture_output=True, text=True, timeout=timeout, env={"PATH": "/usr/bin:/bin"})
    if done.returncode != 0:
        how = (f"was killed by {signal.Signals(-done.returncode).name}" if done.returncode < 0
               else f"exited with {done.returncode}")
        tail = "\n".join(done.stderr.strip().splitlines()[-15:])
        raise RuntimeError(f"the stock host ({python}) {how}; its stderr ends with:\n{tail}")
    return json.loads(done.stdout.strip().splitlines()[-1])


# ------------------------------------------------------------------------ isolated runs


_RUNNERS = {"libcosim": run_libcosim, "libcosim_ssp": run_libcosim_ssp, "ecos": run_ecos, "ecos_ssp": run_ecos_ssp,
            "fmpy_ssp": run_fmpy_ssp, "gauss_seidel": run_gauss_seidel}


def run_isolated(runner: str, *, timeout: float = 120.0, repeat: int = 1, **kwargs) -> Trajectory:
    """Call ``run_libcosim``, ``run_libcosim_ssp``, ``run_ecos`` or ``run_ecos_ssp`` (by name) in a fresh Python process.

    Each importer loads the FMUs' binaries, and with them pythonfmu's embedded interpreter, into
    the calling process: a crash there (pythonfmu answers some faults with a segfault,
    docs/fmi-findings.md) would take the whole test session down, and FMUs loaded by one run would stay
    in ``sys.modules`` for the next. A child process per run turns a crash into a RuntimeError
    naming the signal, and keeps runs independent. Arguments must be JSON-serializable (paths are
    sent as strings); the child's stderr (FMU and importer logs) is returned in the error.
    ``repeat`` > 1 runs the same system that many times one after the other in the one child (a
    host that simulates twice in one process) and returns the last run.
    """
    if runner not in _RUNNERS:
        raise ValueError(f"`runner` = {runner!r}: allowed {', '.join(_RUNNERS)}")
    import tempfile

    with tempfile.TemporaryDirectory(prefix="importer_run_") as tmp:
        result_file = Path(tmp) / "result.json"
        spec = {"runner": runner, "kwargs": kwargs, "result": str(result_file), "repeat": int(repeat)}
        command = [sys.executable, str(Path(__file__).resolve()), "--child"]
        done = subprocess.run(command, input=json.dumps(spec, default=os.fspath), capture_output=True, text=True,
                              timeout=timeout, cwd=str(Path(__file__).resolve().parents[1]))
        if done.returncode != 0:
            how = (f"was killed by {signal.Signals(-done.returncode).name}" if done.returncode < 0
                   else f"exited with {done.returncode}")
            tail = "\n".join(done.stderr.strip().splitlines()[-15:])
            raise RuntimeError(f"{runner} run in a child process {how}; its stderr ends with:\n{tail}")
        data = json.loads(result_file.read_text())
    return Trajectory(data["tool"], np.array(data["time"], dtype=float),
                      {k: np.array(v, dtype=float) for k, v in data["values"].items()}, data["steps_per_second"])


def _child() -> None:
    """Entry of :func:`run_isolated`'s child: the spec (JSON) on stdin, the result to a JSON file."""
    spec = json.loads(sys.stdin.read())
    for _ in range(spec["repeat"]):
        trajectory = _RUNNERS[spec["runner"]](**spec["kwargs"])
    result = {"tool": trajectory.tool, "time": trajectory.time.tolist(),
              "values": {k: np.asarray(v, dtype=float).tolist() for k, v in trajectory.values.items()},
              "steps_per_second": trajectory.steps_per_second}
    Path(spec["result"]).write_text(json.dumps(result))


# ------------------------------------------------------------------------- the acrobat system


#: The paper's diver example (III-B): body DIVER, P0 = 170 kg m^2/s, u_max = 5 rad/s,
#: q0 = (0, pi/2), q_r = (0, 7 pi/2). Case B, one switch at 0.5939 s, T = 1.1878 s.
DIVER_PROBLEM = {"P0": 170.0, "u_max": 5.0, "q0": (0.0, np.pi / 2), "q_r": (0.0, 3.5 * np.pi)}

#: plant outputs -> controller inputs, controller command -> plant input (the feedback loop)
PAIR_CONNECTIONS: list[Connection] = [
    ("plant", "psi", "controller", "psi"),
    ("plant", "theta", "controller", "theta"),
    ("controller", "u", "plant", "u"),
]
#: the announced switch: the plant applies the controller's next changes of u (up to three: switch,
#: switch, arrival) inside its own step
#: (acrobat.ssp's wiring, build_scripts.controller_doc.CONNECTIONS, without plant valid: its start true holds)
ANNOUNCED_CONNECTIONS: list[Connection] = PAIR_CONNECTIONS + [
    c for c in _SSP_CONNECTIONS if c not in PAIR_CONNECTIONS and c[1] != "valid"]
PAIR_OBSERVED = {"plant": ["psi", "theta", "angular_momentum"],
                 "controller": ["u", "phase", "t_arrival", "t_next_switch", "u_next"]}


def diver_solution(P0: float | None = None):
    """``controller.solve`` of :data:`DIVER_PROBLEM` (the closed form of section III), optionally with another ``P0``."""
    from controller import DIVER, solve

    p = DIVER_PROBLEM
    return solve(DIVER, p["P0"] if P0 is None else float(P0), p["u_max"], p["q0"], p["q_r"])


def pair_models(fmus: Mapping[str, Path]) -> dict[str, Path]:
    """Instance names of the coupled system -> FMU files (from ``build_fmus``)."""
    return {"plant": fmus["AcrobatPlant"], "controller": fmus["AcrobatController"]}


def pair_start_values(*, feedback: bool, announced: bool, P0: float | None = None) -> dict[str, dict[str, object]]:
    """Start values of the diver problem for both instances (the FMUs' defaults are the diver too;
    they are set explicitly so that the test does not depend on them). ``P0`` overrides the
    angular momentum in both (a value the FMUs' defaults do not have)."""
    p = DIVER_PROBLEM
    P0 = p["P0"] if P0 is None else float(P0)
    body = {"M": 30.0, "L": 0.75, "J_L": 5.0, "m": 25.0, "l": 0.8, "J_l": 4.5, "P0": P0}
    plant = dict(body, psi0=p["q0"][0], theta0=p["q0"][1], apply_switch=announced)
    controller = dict(body, u_max=p["u_max"], psi_r=p["q_r"][0], theta_r=p["q_r"][1], feedback=feedback)
    return {"plant": plant, "controller": controller}


def jacobi_schedule(h: float, n_steps: int, *, announced: bool, P0: float | None = None) -> np.ndarray:
    """Our own model of a fixed-step Jacobi master running the pair in schedule mode: ``q_k``, shape (2, n+1).

    Step ``[t_k, t_k + h]`` (``t_k = k h``): the plant flows exactly (``plant.flow``) with the
    command the controller output at ``t_k``, ``u_k = Solution.control(t_k)`` (the controller's
    schedule is solved from the exact ``q0``, which reaches it in initialization). With
    ``announced``, the plant also gets the remaining arc ends of the schedule after ``t_k`` (with the
    next arc's ``u``; at most three: switch, switch, arrival) and changes ``u`` at each one inside
    the step, like the plant FMU, which makes the scheme exact on any grid, also when two changes
    fall into one step (a singular arc shorter than ``h``). ``P0`` as in :func:`diver_solution`.
    """
    from controller import DIVER
    from plant import flow

    sol = diver_solution(P0)
    P0 = DIVER_PROBLEM["P0"] if P0 is None else float(P0)
    q = np.empty((2, n_steps + 1))
    q[:, 0] = DIVER_PROBLEM["q0"]
    for k in range(n_steps):
        t = k * h
        u = sol.control(t)
        i = sol.arc_index(t)
        ends = [(a.t_end, sol.arcs[j + 1].u if j + 1 < len(sol.arcs) else 0.0)
                for j, a in enumerate(sol.arcs) if j >= i]
        inside = [(ts, ua) for ts, ua in ends if t < ts < t + h] if announced else []
        if inside:
            mid, t_piece = q[:, k], t
            for ts, ua in inside:
                mid, t_piece, u = flow(mid, u, ts - t_piece, DIVER, P0), ts, ua
            q[:, k + 1] = flow(mid, u, (t + h) - t_piece, DIVER, P0)
        else:
            q[:, k + 1] = flow(q[:, k], u, h, DIVER, P0)
    return q


def jacobi_feedback(h: float, n_steps: int) -> np.ndarray:
    """Our own model of a fixed-step Jacobi master running the pair in feedback mode: ``q_k``, shape (2, n+1).

    The controller's outputs are read right after its own step, before the plant's new state has
    reached its inputs, so the command for ``[t_k, t_k + h]`` is the feedback law's decision
    (``controller.FeedbackLaw.decide``, with the law's memory committed at every step) on the
    state of the step before: ``u_0 = u_1 = decide(q_0)``, ``u_{k+1} = decide(q_k)`` (one step of
    measurement delay). The plant flows exactly (``plant.flow``). (ecos's own ``get_real`` of the
    command after a step shows the decision on the newer state: it re-evaluates the feedthrough
    after the transfer; the trajectory is the same.)
    """
    from controller import DIVER, FeedbackLaw, Phase
    from plant import flow

    sol = diver_solution()
    law = FeedbackLaw.for_solution(sol)
    P0 = DIVER_PROBLEM["P0"]
    q = np.empty((2, n_steps + 1))
    q[:, 0] = DIVER_PROBLEM["q0"]
    decision = law.decide(q[:, 0], Phase.FIRST_ARC, 0)
    memory = (decision.phase, decision.direction)
    commands = [decision.u, decision.u]
    for k in range(n_steps):
        q[:, k + 1] = flow(q[:, k], commands[k], h, DIVER, P0)
        decision = law.decide(q[:, k + 1], *memory)  # read after step k + 1: the command for step k + 2
        memory = (decision.phase, decision.direction)
        commands.append(decision.u)
    return q


def late_switch_bound(h: float, t_end: float, samples: int = 41) -> tuple[float, float]:
    """Worst terminal error ``(|d psi|, |d theta|)`` at ``t_end`` of the optimum played back on a grid of step ``h``.

    A fixed-step master holds each command for a whole step, so the switch at ``t_s`` and the stop
    at ``T`` take effect at the next grid point: late by some ``d_s, d_T`` in ``[0, h)``. The
    trajectory with such late changes is the closed-form flow (3) of three constant-rate pieces
    (``-u_max`` until ``t_s + d_s``, ``+u_max`` until ``T + d_T``, 0 after); this returns the largest
    deviation of its end point from the optimum's over ``d_s, d_T`` on a ``samples x samples``
    grid of ``[0, h]^2`` (the deviation is smooth and monotone in both: the corners dominate).
    Any fixed-step playback at step ``h`` must stay within it.
    """
    from controller import DIVER
    from plant import flow

    sol = diver_solution()
    P0 = DIVER_PROBLEM["P0"]
    (t_s,), T = sol.switch_times, sol.T
    u1, u2 = sol.arcs[0].u, sol.arcs[1].u
    d = np.linspace(0.0, h, samples)
    d_s, d_T = (a.ravel() for a in np.meshgrid(d, d))
    q0 = np.broadcast_to(np.asarray(DIVER_PROBLEM["q0"], dtype=float)[:, None], (2, d_s.size))
    q1 = flow(q0, u1, t_s + d_s, DIVER, P0)
    q2 = flow(q1, u2, (T + d_T) - (t_s + d_s), DIVER, P0)
    q3 = flow(q2, 0.0, t_end - (T + d_T), DIVER, P0)
    exact = np.asarray(sol.state(t_end), dtype=float)
    return float(np.abs(q3[0] - exact[0]).max()), float(np.abs(q3[1] - exact[1]).max())


if __name__ == "__main__" and sys.argv[1:] == ["--child"]:
    _child()
elif __name__ == "__main__":  # python tests/importer_helpers.py: the second venv made (dev.py's set-up)
    try:
        print(stock_python())
    except RuntimeError as err:
        sys.exit(f"tests/importer_helpers.py: the tests' second venv: {err}")
