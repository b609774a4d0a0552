"""Argument types that validate, and a parser whose errors are one line.

Everything here runs before JAX is imported (see `jaxphase.cli._gate`): no numpy, no JAX.
"""

from __future__ import annotations

import argparse
import math
import re
import sys

from ._spec import closest


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line on stderr (exit status 2), naming the
    argument and, for a misspelt choice, subcommand or option, the closest valid one."""

    def error(self, message):
        # "argument --grid: must be ..." -> "--grid must be ..." (as the commands' own checks)
        message = re.sub(r"^argument (-[-\w]+(?:/-[-\w]+)?): must ", r"\1 must ", message)
        message = _with_suggestion(self, message)
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


_CHOICE = re.compile(r"invalid choice: '(?P<got>[^']*)' \(choose from (?P<choices>.*)\)")
_UNRECOGNIZED = re.compile(r"unrecognized arguments: (?P<args>.*)")


def _with_suggestion(parser, message: str) -> str:
    m = _CHOICE.search(message)
    if m:
        choices = re.findall(r"'([^']*)'", m["choices"])
        return message + closest(m["got"], choices).replace(" (", "; ", 1).rstrip(")")
    m = _UNRECOGNIZED.search(message)
    if m:
        options = [s for a in parser._actions for s in a.option_strings if s.startswith("--")]
        for word in m["args"].split():
            if word.startswith("--"):
                hint = closest(word.split("=", 1)[0], options)
                if hint:
                    return message + hint.replace(" (", "; ", 1).rstrip(")")
    return message


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None


def finite_float(text: str) -> float:
    """A finite number (``inf`` and ``nan`` refused)."""
    v = _number(text)
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return v


def positive_float(text: str) -> float:
    """A finite number ``> 0``."""
    v = _number(text)
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number (finite, > 0), got {text!r}")
    return v


def fraction(text: str) -> float:
    """A number in the open interval (0, 1), e.g. a tolerance."""
    v = _number(text)
    if not (math.isfinite(v) and 0 < v < 1):
        raise argparse.ArgumentTypeError(f"must be in (0, 1), got {text!r}")
    return v


def int_in(lo: int | None = None, hi: int | None = None, want: str | None = None):
    """An argparse type: an integer in ``[lo, hi]`` (either end open when ``None``); ``want``
    replaces the generated description in its message."""
    if want is not None:
        pass
    elif lo is not None and hi is not None:
        want = f"an integer in [{lo}, {hi}]"
    elif lo is not None:
        want = f"an integer >= {lo}"
    elif hi is not None:
        want = f"an integer <= {hi}"
    else:
        want = "an integer"

    def parse(text: str) -> int:
        try:
            v = int(text.strip().replace("_", ""), 10)
        except ValueError:
            # 1e3 and 100.0 are integers written as floats: accept them when exact.
            try:
                f = float(text)
            except ValueError:
                f = math.nan
            if not (math.isfinite(f) and f == int(f)):
                raise argparse.ArgumentTypeError(f"must be {want}, got {text!r}") from None
            v = int(f)
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"must be {want}, got {text}")
        return v

    parse.__name__ = want  # argparse names the type in some messages
    return parse


#: An integer seed: the range of a 64-bit signed integer.
seed_int = int_in(-(2**63), 2**63 - 1, "an integer in [-2**63, 2**63)")


def add_common_flags(parser, top: bool = False) -> None:
    """``--debug`` (every parser) and ``--no-progress`` (every subcommand)."""
    # SUPPRESS on subcommands: the top-level value survives when the subcommand omits it.
    default = False if top else argparse.SUPPRESS
    parser.add_argument(
        "--debug",
        action="store_true",
        default=default,
        help="show the Python traceback of an error (default: one line)",
    )
    if not top:
        parser.add_argument(
            "--no-progress",
            action="store_true",
            help="no status lines or progress bars on stderr (they are shown only when stderr "
            "is a terminal)",
        )


def stderr_is_terminal() -> bool:
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False
