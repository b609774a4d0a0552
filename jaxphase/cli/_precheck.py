"""Check the command line's arguments before JAX is imported.

``jaxphase ...`` and ``python -m jaxphase ...`` import the ``jaxphase`` package first, and that
import starts JAX (about 2 s). ``jaxphase/__init__.py`` therefore imports this module first,
which runs `precheck`: when this process is the command line, the arguments are parsed and
checked here (with the JAX-free tables of `jaxphase.cli._spec`), and a bad argument,
``--help`` or ``--version`` ends the process before JAX is imported, so a typo costs a fraction
of a second. For any other process (a script, a notebook, the tests) `precheck` returns at
once.
"""

from __future__ import annotations

import os
import sys

#: Interpreter options that take a value as the next argument (``python -X importtime -m ...``).
_OPTIONS_WITH_VALUE = {"-W", "-X", "--check-hash-based-pycs"}


def _module_run_by_m(orig_argv) -> str | None:
    """The module named by ``python [options] -m MODULE``, or ``None``."""
    it = iter(orig_argv[1:])
    for a in it:
        if a == "-m":
            return next(it, None)
        if a.startswith("-m") and not a.startswith("--"):
            return a[2:]
        if a in _OPTIONS_WITH_VALUE:
            next(it, None)
            continue
        if a == "-c" or a == "-" or not a.startswith("-"):
            return None  # a command, stdin or a script: not the CLI
    return None


def is_command_line() -> bool:
    """Whether this process is ``jaxphase`` (the console script) or ``python -m jaxphase``
    (or ``python -m jaxphase.cli``)."""
    module = _module_run_by_m(getattr(sys, "orig_argv", None) or [])
    if module in ("jaxphase", "jaxphase.cli"):
        return True
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if not path or os.path.basename(path) not in ("jaxphase", "jaxphase.exe", "jaxphase-script.py"):
        return False
    try:  # the script pip writes for [project.scripts]: `from jaxphase.cli import main`
        with open(path, encoding="utf-8", errors="replace") as f:
            return "from jaxphase.cli import main" in f.read(4096)
    except OSError:
        return False


def precheck() -> None:
    """End the process (one line on stderr, exit status 2) on a bad argument, print ``--help``
    or ``--version`` and exit 0, or return (the arguments are good, or this is no CLI run)."""
    if not is_command_line():
        return
    from . import check_arguments

    code = check_arguments(sys.argv[1:])
    if code is not None:
        sys.stdout.flush()
        sys.exit(code)


precheck()
