"""A generic, event-exact co-simulation master for FMI 2.0 and FMI 3.0 co-simulation FMUs, on fmpy.

It knows FMI and nothing of the models it runs::

    from cosim import System, Component, Connection, simulate
    system = System([Component("plant", "plant.fmu", {"y0": 0.0}), Component("controller", "ctrl.fmu")],
                    [Connection("plant", "y", "controller", "y"), Connection("controller", "u", "plant", "u")])
    result = simulate(system, stop_time=2.0, step_size=1e-3,
                      state_event_outputs={"controller": ["switching_function"]})
    result.samples["plant.y"], result.events, result.write_csv("out.csv")

``simulate_isolated`` runs the same in a child process (a hung or crashing FMU is killed or
reported, the rows so far kept). ``simulate(sink=CsvSink(path, columns), keep_samples=False)``
streams the rows to disk as they are made (bounded memory); ``stop=StopRequest()`` ends a run at
the next step boundary (from a signal handler); ``reuse_instances()`` keeps FMU instances
between runs (fmi2Reset) for sweeps of many short runs. Systems can also be read from and written to SSP files (:func:`read_ssp`, :func:`write_ssp`).
"""
import importlib

from .errors import AlgebraicLoopError, ConfigurationError, MasterError

#: public name -> the module that defines it, imported on first use (PEP 562): ``cosim.errors``
#: and ``cosim.output`` load without fmpy (an application's command line that does not run FMUs
#: stays quick to start)
_LAZY = {"Master": "master", "StopRequest": "master", "simulate": "master", "simulate_isolated": "isolated",
         "CsvSink": "result", "Event": "result", "OutputError": "result", "Result": "result",
         "read_ssp": "ssp", "write_ssp": "ssp", "reuse_instances": "fmu", "Component": "system",
         "Connection": "system", "System": "system"}

__all__ = ["AlgebraicLoopError", "ConfigurationError", "MasterError", "Master", "StopRequest", "simulate",
           "simulate_isolated", "CsvSink", "Event", "OutputError", "Result",
           "read_ssp", "write_ssp", "reuse_instances", "Component", "Connection", "System"]


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'cosim' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
