"""Exceptions of the co-simulation master.

``ConfigurationError`` (a ``ValueError``) is raised before any FMU runs: a bad system, option or
file (``UsageError``: a command-line value). ``MasterError`` (a ``RuntimeError``) is raised while running: it names the FMU, the FMI
function, the simulation time and the FMU's recent log lines, and carries the partial result.
"""
from __future__ import annotations

import json
from typing import Any, Sequence


class ConfigurationError(ValueError):
    """A system description or option the master cannot use: ``field`` names it, ``value`` and
    ``allowed`` say why (message "`field` = value: allowed")."""

    def __init__(self, field: str, value: object, allowed: str):
        allowed = " ".join(str(allowed).split())  # one line, also when it quotes a multi-line message (fmpy's)
        self.field, self.value, self.allowed = field, value, allowed
        super().__init__(f"`{field}` = {value!r}: {allowed}")


class UsageError(ConfigurationError):
    """A command-line value that cannot be used (``python -m cosim``: exit status 2). As
    :class:`ConfigurationError`, with the value spelled as it is typed: a string in double quotes
    (``"results"``), a boolean ``true``/``false``, a number as Python writes it."""

    def __init__(self, field: str, value: object, allowed: str):
        super().__init__(field, value, allowed)
        self.args = (f"`{self.field}` = {_spelled(value)}: {self.allowed}",)


def _spelled(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if type(value) is str:
        return json.dumps(value)
    return repr(value)


class AlgebraicLoopError(ConfigurationError):
    """A cycle of direct-feedthrough links; ``loop`` lists it as ``comp.var`` names, in order."""

    def __init__(self, loop: Sequence[str]):
        self.loop = tuple(loop)
        super().__init__("connections", " -> ".join(self.loop + self.loop[:1]),
                         "algebraic loop (every link is direct feedthrough); break it with a component "
                         "whose output does not depend on its input")


class MasterError(RuntimeError):
    """A simulation that stopped early.

    Attributes: ``status`` ('discard', 'error', 'fatal', 'terminated', 'timeout', 'event',
    'non-finite': a NaN or infinite output, 'interrupted': Ctrl-C (KeyboardInterrupt) or a
    ``stop`` request, 'output-error': the sink could not write (the message names the file and the
    errno), 'exception': any other exception while running, e.g. from the progress
    callback (it is the ``__cause__``); with :func:`cosim.simulate_isolated` also 'crash': the
    child process died),
    ``component`` (instance name or None), ``function`` (FMI function or None), ``time``
    (communication point where it happened), ``log`` (the FMU's last log lines), ``result``
    (a :class:`cosim.Result` with everything computed before the failure, or None).
    """

    def __init__(self, message: str, *, status: str, component: str | None = None,
                 function: str | None = None, time: float | None = None,
                 log: Sequence[str] = (), result: Any = None):
        self.status, self.component, self.function, self.time = status, component, function, time
        self.log = tuple(log)
        self.result = result
        self.message = message  # without the FMU's words added below
        text = message
        if self.log:
            # one line: an FMU message may hold newlines (pythonfmu's "... PyObject_CallMethod\nunknown error")
            lines = [" ".join(line.split()) for line in self.log]
            said = next((line for line in reversed(lines) if line.startswith(_DIAGNOSTIC)), None)
            if said is not None:  # the FMU's own diagnostic is the message
                text += ": the FMU says: " + (said.split("] ", 1)[1] if "] " in said else said)
            rest = [line for line in lines[-3:] if line != said]
            if rest:
                text += " | last FMU log: " + " / ".join(rest)
        super().__init__(text)


#: log lines (cosim.fmu: "[Status][category] text") that explain a failure, latest first
_DIAGNOSTIC = ("[Fatal]", "[Error]", "[Discard]", "[Warning]")
