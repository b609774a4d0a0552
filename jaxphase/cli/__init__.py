"""The ``jaxphase`` command line.

Each subcommand lives in its own module of this package, exposing ``add_parser(subparsers)``
(which sets ``func`` on its parser) and is listed in ``COMMANDS``.
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys

#: Subcommand modules, in the order ``--help`` lists them.
COMMANDS = ["models", "cycle", "isochrons"]
OPTIONAL_COMMANDS = ["prc", "sweep", "return_times", "figures"]


class CLIError(Exception):
    """A user error: printed as one line, exit code 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="jaxphase",
        description="Phase analysis of oscillators: limit cycles, isochrons, phase responses.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS + OPTIONAL_COMMANDS:
        try:
            mod = importlib.import_module(f".{name}", __name__)
        except ModuleNotFoundError as e:
            if name in OPTIONAL_COMMANDS and e.name == f"{__name__}.{name}":
                continue
            raise
        mod.add_parser(sub)
    for p in (parser, *sub.choices.values()):
        # argparse takes "-1e-4" for an option, not a value ("expected one argument"): let it
        # read numbers in exponent notation as numbers, so the flag's own check can name them.
        if hasattr(p, "_negative_number_matcher"):
            p._negative_number_matcher = _NEGATIVE_NUMBER
    return parser


# ... and "-inf", "-nan" too: `--xlim -inf inf` is then refused by --xlim's own check.
_NEGATIVE_NUMBER = re.compile(r"^-((\d+\.?\d*|\.\d+)([eE][-+]?\d+)?|inf|infinity|nan)$", re.I)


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


def main(argv: list[str] | None = None) -> int:
    _use_all_cores()
    _one_line_checkpoint_warnings()
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except (CLIError, ValueError) as e:
        print(f"jaxphase {args.command}: error: {e}", file=sys.stderr)
        return 2
    except RuntimeError as e:  # runtime failures with a message of ours (e.g. no limit cycle)
        msg = str(e).strip().splitlines()
        print(f"jaxphase {args.command}: error: {msg[0] if msg else e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"jaxphase {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `jaxphase models | head`: the reader left, nothing to say
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as e:  # unwritable --out, a file where a folder is needed, ...
        where = f": {e.filename}" if getattr(e, "filename", None) else ""
        print(f"jaxphase {args.command}: error: {e.strerror or e}{where}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
