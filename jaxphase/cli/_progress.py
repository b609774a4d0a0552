"""What the command line says while it works: one status line per stage on stderr (what it is
computing, and that a first run compiles), and for long runs an estimate of the time left.

Shown only when stderr is a terminal and ``--no-progress`` is not given, so pipes, logs and
tests see only results and errors.
"""

from __future__ import annotations

import sys
import threading
import time

from ._args import stderr_is_terminal

#: Appended to the status line of a stage that compiles on a first run. Whether a program is
#: already stored cannot be known beforehand, so the line says what usually happens.
COMPILES = "the first run compiles; later runs reuse the stored programs where they can"

_state = {"enabled": False, "command": "", "ticker": None}


def configure(args) -> None:
    _state["enabled"] = not getattr(args, "no_progress", False) and stderr_is_terminal()
    _state["command"] = getattr(args, "command", "") or ""


def enabled() -> bool:
    return bool(_state["enabled"])


def say(message: str) -> None:
    """One status line on stderr: ``jaxphase COMMAND: message``."""
    if not _state["enabled"]:
        return
    clear()
    print(f"jaxphase {_state['command']}: {message}", file=sys.stderr, flush=True)


def clear() -> None:
    """Stop a running time-left line and erase it."""
    t = _state["ticker"]
    if t is not None:
        _state["ticker"] = None
        t.stop()


def duration(seconds: float) -> str:
    """``45 s``, ``12 min``, ``3.5 h``, ``2.1 days``."""
    s = float(seconds)
    if s < 90:
        return f"{s:.0f} s"
    if s < 90 * 60:
        return f"{s / 60:.0f} min"
    if s < 48 * 3600:
        return f"{s / 3600:.1f} h"
    if s < 730 * 86400:
        return f"{s / 86400:.1f} days"
    return f"{s / (365.25 * 86400):.3g} years"


class _Ticker:
    """A line rewritten in place every second: ``label: ~40% (estimated), about 2 min left``,
    from an estimate of the whole run's seconds (measured on the work of a calibration run)."""

    def __init__(self, label: str, estimate_s: float):
        self.label, self.estimate = label, max(float(estimate_s), 1e-9)
        self.t0 = time.perf_counter()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _line(self) -> str:
        el = time.perf_counter() - self.t0
        frac = min(el / self.estimate, 0.99)
        left = max(self.estimate - el, 0.0)
        left_s = f"about {duration(left)} left" if left > 0 else "taking longer than estimated"
        return (
            f"jaxphase {_state['command']}: {self.label}: ~{100 * frac:.0f}% (estimated), {left_s}"
        )

    def _run(self):
        while not self._stop.wait(1.0):
            sys.stderr.write("\r\033[K" + self._line())
            sys.stderr.flush()

    def start(self):
        sys.stderr.write(self._line())
        sys.stderr.flush()
        self._thread.start()
        return self

    def stop(self):
        self._stop.set()
        self._thread.join(timeout=2.0)
        sys.stderr.write("\r\033[K")
        sys.stderr.flush()


def time_left(label: str, estimate_s: float):
    """Show a time-left line until `clear` (or the end of the ``with`` block)."""
    clear()
    if not _state["enabled"]:
        return _Null()
    t = _Ticker(label, estimate_s).start()
    _state["ticker"] = t
    return _Ctx()


class _Ctx:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        clear()
        return False


class _Null(_Ctx):
    pass
