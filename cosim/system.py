"""A co-simulation system: FMUs (components), their parameter values and connections.

Pure data: nothing here loads an FMU. The master checks the names against the model
descriptions when it sets up.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Mapping

from .errors import ConfigurationError

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")

ParameterValue = float | int | bool | str


@dataclass(frozen=True)
class Component:
    """One FMU instance: ``name`` (an identifier, used as FMI instance name and column prefix),
    ``fmu_path`` (the .fmu file) and ``parameters`` (variable name -> start value)."""

    name: str
    fmu_path: Path
    parameters: Mapping[str, ParameterValue] = field(default_factory=dict)

    def __post_init__(self):
        if not isinstance(self.name, str) or not _NAME.match(self.name):
            raise ConfigurationError("Component.name", self.name, "must be an identifier ([A-Za-z_][A-Za-z0-9_]*)")
        object.__setattr__(self, "fmu_path", Path(self.fmu_path))
        params = dict(self.parameters)
        for key, value in params.items():
            if not isinstance(key, str) or not key:
                raise ConfigurationError(f"{self.name}.parameters", key, "names must be non-empty strings")
            if not isinstance(value, (bool, int, float, str)):
                raise ConfigurationError(f"{self.name}.parameters[{key!r}]", value, "must be a float, int, bool or str")
        object.__setattr__(self, "parameters", MappingProxyType(params))


@dataclass(frozen=True)
class Connection:
    """Output ``src_comp.src_var`` drives input ``dst_comp.dst_var``.

    Real connections may carry a linear map ``input = factor * output + offset`` (an SSP
    ``LinearTransformation`` composed with a unit conversion, see :func:`cosim.read_ssp`); the
    default is the identity. Integer and Boolean connections carry the value unchanged."""

    src_comp: str
    src_var: str
    dst_comp: str
    dst_var: str
    factor: float = 1.0
    offset: float = 0.0

    def __post_init__(self):
        for name in ("factor", "offset"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ConfigurationError(f"Connection.{name}", value, "must be a finite number")
            object.__setattr__(self, name, float(value))

    @property
    def is_identity(self) -> bool:
        return self.factor == 1.0 and self.offset == 0.0

    @property
    def source(self) -> str:
        return f"{self.src_comp}.{self.src_var}"

    @property
    def destination(self) -> str:
        return f"{self.dst_comp}.{self.dst_var}"


@dataclass(frozen=True)
class System:
    """Components and connections. Every input has at most one source; names are unique."""

    components: tuple[Component, ...]
    connections: tuple[Connection, ...] = ()
    name: str = "system"

    def __post_init__(self):
        object.__setattr__(self, "components", tuple(self.components))
        object.__setattr__(self, "connections", tuple(self.connections))
        if not self.components:
            raise ConfigurationError("System.components", (), "needs at least one component")
        names = [c.name for c in self.components]
        for n in names:
            if names.count(n) > 1:
                raise ConfigurationError("System.components", n, "component names must be unique")
        seen: dict[str, str] = {}
        for c in self.connections:
            if not isinstance(c, Connection):
                raise ConfigurationError("System.connections", c, "must be Connection objects")
            for comp in (c.src_comp, c.dst_comp):
                if comp not in names:
                    raise ConfigurationError("Connection", f"{c.source} -> {c.destination}",
                                             f"unknown component {comp!r}; known: {', '.join(names)}")
            if c.destination in seen:
                raise ConfigurationError("Connection", c.destination,
                                         f"input already driven by {seen[c.destination]}; one source per input")
            seen[c.destination] = c.source

    def component(self, name: str) -> Component:
        for c in self.components:
            if c.name == name:
                return c
        raise ConfigurationError("component", name, f"unknown; known: {', '.join(c.name for c in self.components)}")

    def with_parameters(self, name: str, **parameters: ParameterValue) -> "System":
        """A copy with ``parameters`` merged into component ``name``'s parameter values."""
        comps = []
        for c in self.components:
            if c.name == name:
                c = Component(c.name, c.fmu_path, {**c.parameters, **parameters})
            comps.append(c)
        self.component(name)
        return System(tuple(comps), self.connections, self.name)
