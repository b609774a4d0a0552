"""The one error an .ode file can raise."""

from __future__ import annotations


class ODEFileError(ValueError):
    """A bad or unsupported .ode file: one line, ``file:line: what``.

    A subclass of ``ValueError`` (bad input, known before tracing). ``file``, ``line`` and
    ``construct`` are kept as attributes for programs that want them.
    """

    def __init__(self, file: str, line: int | None, message: str, construct: str | None = None):
        self.file = file
        self.line = line
        self.construct = construct
        where = f"{file}:{line}" if line is not None else file
        super().__init__(f"{where}: {message}")
