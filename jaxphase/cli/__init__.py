"""The ``jaxphase`` command line.

Each subcommand lives in its own module of this package, exposing ``add_parser(subparsers)``
(which sets ``func``, and ``check`` for the checks that need no computation, on its parser) and
is listed in ``COMMANDS``. Parsing and ``check`` import neither numpy nor JAX: the arguments are
checked before JAX starts (see `jaxphase.cli._gate`), so a typo costs a fraction of a second.

Every error is one line on stderr and a non-zero exit status (2: a bad argument or input file;
1: a computation that failed; 130: interrupted); ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys

#: Subcommand modules, in the order ``--help`` lists them.
COMMANDS = ["models", "cycle", "isochrons", "prc", "sweep", "return_times", "figures"]


class CLIError(Exception):
    """A user error: printed as one line, exit code 2."""


def _version() -> str | None:
    """jaxphase's version without importing JAX: the installed distribution's metadata (which
    ``jaxphase.__version__`` is read from), or ``jaxphase.__version__`` if it is loaded."""
    mod = sys.modules.get("jaxphase")
    v = getattr(mod, "__version__", None)
    if v is not None:
        return str(v)
    try:
        from importlib.metadata import PackageNotFoundError, version

        try:
            return version("jaxphase")
        except PackageNotFoundError:
            return None
    except ImportError:  # pragma: no cover
        return None


class _VersionAction(argparse.Action):
    def __init__(
        self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None
    ):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        v = _version()
        if v is None:  # no metadata (a source tree on sys.path): the package knows
            import jaxphase

            v = jaxphase.__version__
        print(f"jaxphase {v}")
        parser.exit(0)


def build_parser() -> argparse.ArgumentParser:
    from ._args import OneLineParser, add_common_flags

    parser = OneLineParser(
        prog="jaxphase",
        description="Phase analysis of oscillators: limit cycles, isochrons, phase responses.",
    )
    parser.add_argument("--version", action=_VersionAction, help="print the version and exit")
    add_common_flags(parser, top=True)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        mod = importlib.import_module(f".{name}", __name__)
        p = mod.add_parser(sub)
        if p is not None:
            add_common_flags(p)
    for p in (parser, *sub.choices.values()):
        # argparse takes "-1e-4" for an option, not a value ("expected one argument"): let it
        # read numbers in exponent notation as numbers, so the flag's own check can name them.
        if hasattr(p, "_negative_number_matcher"):
            p._negative_number_matcher = _NEGATIVE_NUMBER
    return parser


# ... and "-inf", "-nan" too: `--xlim -inf inf` is then refused by --xlim's own check.
_NEGATIVE_NUMBER = re.compile(r"^-((\d+\.?\d*|\.\d+)([eE][-+]?\d+)?|inf|infinity|nan)$", re.I)


def _parse(argv):
    """``(args, None)``, or ``(None, exit_code)`` when argparse printed help, the version or an
    error, or when a command's ``check`` refused the arguments (printed as one line)."""
    from ._spec import SpecError

    parser = build_parser()
    try:
        args, extra = parser.parse_known_args(argv)
        if extra:  # said by the subcommand's parser, which knows (and suggests) its options
            sub = parser._subparsers._group_actions[0].choices.get(getattr(args, "command", None))
            (sub or parser).error(f"unrecognized arguments: {' '.join(extra)}")
    except SystemExit as e:
        return None, (e.code if isinstance(e.code, int) else 0 if e.code is None else 2)
    if not getattr(args, "func", None):
        parser.print_help()
        return None, 0
    check = getattr(args, "check", None)
    if check is not None:
        try:
            check(args)
        except (CLIError, SpecError) as e:
            print(f"jaxphase {args.command}: error: {e}", file=sys.stderr)
            return None, 2
    return args, None


def check_arguments(argv) -> int | None:
    """Parse and check ``argv`` without computing anything (and without importing JAX): the
    exit code when the process should end now (help, version, a bad argument), else ``None``."""
    return _parse(argv)[1]


def _use_all_cores() -> None:
    """On CPU, expose every core as a JAX device so sweeps can shard across them (set before
    the backend starts; an explicit XLA_FLAGS device count or JAXPHASE_CLI_DEVICES wins)."""
    import os

    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" in flags:
        return
    n = os.environ.get("JAXPHASE_CLI_DEVICES") or str(os.cpu_count() or 1)
    os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()


def _one_line_checkpoint_warnings() -> None:
    """A rejected checkpoint is reported as one line (``jaxphase: warning: ...``), not the
    two-line default format of `warnings`."""
    import warnings

    from .._checkpoint import CheckpointWarning

    default = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, CheckpointWarning):
            print(f"jaxphase: warning: {message}", file=file or sys.stderr)
        else:
            default(message, category, filename, lineno, file, line)

    warnings.showwarning = show


def _quiet_callback_logs() -> None:
    """A failed runtime check (``eqx.error_if``) is logged by JAX with a traceback before it is
    raised; the CLI prints the raised error as one line instead."""
    import logging

    logging.getLogger("jax._src.callback").setLevel(logging.CRITICAL)


_EQX_MESSAGE = re.compile(r"EquinoxRuntimeError: (?P<msg>.*?)(?:\n\s*\n|\n-{5,}|$)", re.S)


def one_line(e: BaseException) -> str:
    """An exception's message as one line: an ``eqx.error_if`` message without JAX's wrapping,
    an XLA error without its status prefix, else the first non-empty line."""
    text = str(e)
    m = _EQX_MESSAGE.search(text)
    if m and m["msg"].strip():
        text = m["msg"]
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    first = lines[0] if lines else type(e).__name__
    if first.startswith("RESOURCE_EXHAUSTED:"):
        return "out of memory: " + first.split(":", 1)[1].strip()
    for prefix in ("INTERNAL: ", "INVALID_ARGUMENT: ", "FAILED_PRECONDITION: "):
        first = first.removeprefix(prefix)
    return first


#: The commands that write figures: their plotting library is imported in the background.
_DRAWS = frozenset({"isochrons", "prc", "sweep"})


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status (0 success, 1 a failed computation, 2 a
    bad argument or input, 130 interrupted)."""
    raw = sys.argv[1:] if argv is None else list(argv)
    args, code = _parse(raw)
    if args is None:
        return code
    debug = bool(getattr(args, "debug", False))
    from . import _progress

    _progress.configure(args)
    _use_all_cores()
    from .. import _config

    # The command line only writes figures: drawn without pyplot (its import, 0.35 s, is a
    # tenth of a warm `jaxphase prc`).
    _config.headless_figures = True
    _config.announce_compiles = False  # the commands say what they compile themselves
    if args.command in _DRAWS:  # matplotlib imported while the command computes (_preload)
        from . import _preload

        _preload.start()
    try:
        _one_line_checkpoint_warnings()
        if not debug:
            _quiet_callback_logs()
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        _progress.clear()
        print(f"jaxphase {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `jaxphase models | head`: the reader left, nothing to say
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as e:
        _progress.clear()
        if debug:
            raise
        code, msg = _classify(e)
        print(f"jaxphase {args.command}: error: {msg}", file=sys.stderr)
        return code
    finally:
        _progress.clear()


def entry() -> None:
    """The ``jaxphase`` command (`main` on ``sys.argv``), ended without the interpreter's
    teardown: after a figure command that takes 0.5 s on the 2-core machine (freeing XLA's
    compiled programs, runtime and thread pools, and every module), a tenth of a warm
    ``jaxphase isochrons``. The exit handlers run first (a program still compiling in the
    background is waited for, logs are flushed), then stdout and stderr are flushed; every
    file the command wrote is already closed (written atomically, `jaxphase._files`)."""
    end_now(main())


def end_now(code: int) -> None:
    """End the process with exit status ``code`` now: the exit handlers, a flush of stdout and
    stderr, then ``os._exit`` (`entry`)."""
    import atexit
    import os

    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:  # a closed pipe: nothing more can be said on it
            pass
    os._exit(code)


def _classify(e: Exception) -> tuple[int, str]:
    """Exit status and one-line message for an exception raised while running a command."""
    from ._spec import SpecError

    if isinstance(e, (CLIError, SpecError, ValueError)):  # ODEFileError is a ValueError
        return 2, one_line(e)
    if isinstance(e, MemoryError):
        return 1, "out of memory" + (f": {e}" if str(e) else "")
    if isinstance(e, OSError):  # unwritable --out, a file where a folder is needed, ...
        where = f": {e.filename}" if getattr(e, "filename", None) else ""
        return 2, f"{e.strerror or one_line(e)}{where}"
    if isinstance(e, RuntimeError):  # no limit cycle, a failed runtime check, XLA errors
        return 1, one_line(e)
    return (
        1,
        f"internal error: {type(e).__name__}: {one_line(e)} (run with --debug for the traceback)",
    )


if __name__ == "__main__":
    sys.exit(main())
