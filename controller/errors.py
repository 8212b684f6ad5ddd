"""The one shape of a refused input: ``field``, ``value``, what is allowed.

:class:`FieldError` (a ``ValueError``) is the base of every door's refusal of an input:
``controller.ParameterError`` (a model parameter), ``acrobat.ProblemError`` (a problem file or a
command-line option) and ``acrobat.compare.CompareError`` (a result or reference file). Each door
subclasses it and may spell its one line its own way (:meth:`FieldError.message`); the command line
prints ``str(err)`` as it is.

It lives here, in the lowest layer, so that every layer above (``plant``, ``fmu_src``,
``build_scripts``, ``acrobat``) can import it. ``cosim`` stands beside these layers and knows no
acrobat: its ``ConfigurationError`` subclasses ``ValueError`` directly with the same three
attributes and the same message, and the command line recognises both by those attributes.
"""
from __future__ import annotations

__all__ = ["FieldError"]


class FieldError(ValueError):
    """An input that cannot be used: ``field`` names it, ``value`` is what was given, ``allowed``
    says what would be accepted. ``str(err)`` is ``"`field` = value: allowed"`` unless the subclass
    spells it otherwise."""

    def __init__(self, field: str, value: object, allowed: str):
        self.field, self.value, self.allowed = field, value, allowed
        super().__init__(self.message())

    def message(self) -> str:
        """The one line a person reads (``str(err)``)."""
        return f"`{self.field}` = {self.value!r}: {self.allowed}"
