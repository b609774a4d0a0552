"""Memory estimates made before a computation starts, so that work that cannot fit is refused
in one line (saying how much it would need) instead of failing after minutes or trying to
allocate petabytes. No numpy, no JAX."""

from __future__ import annotations

import os


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation: ``MemAvailable`` of /proc/meminfo, else
    the free physical pages (``os.sysconf``); ``None`` if neither can be read.
    ``JAXPHASE_AVAILABLE_MEMORY`` (bytes) overrides both (for tests and for a share of a
    bigger machine)."""
    env = os.environ.get("JAXPHASE_AVAILABLE_MEMORY")
    if env:
        try:
            return int(float(env))
        except ValueError:
            pass
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def size(n: float) -> str:
    """``1.5 GiB``, ``9.1 PiB``, ``3.2e+24 bytes``."""
    n = float(n)
    for unit in ("bytes", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"):
        if n < 1024 or unit == "EiB":
            break
        n /= 1024
    if unit == "EiB" and n >= 1024:
        return f"{n * 1024.0**6:.2g} bytes"
    return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"


def check_fits(what: str, need: float, hint: str) -> None:
    """Refuse (`CLIError`) when ``need`` bytes exceed the available memory."""
    from . import CLIError

    have = available_memory()
    if have is not None and need > have:
        raise CLIError(
            f"{what} would need at least {size(need)} of memory; {size(have)} is available. {hint}"
        )


def direct_prc_bytes(n: int, num_points: int, cycles: int, samples_per_period: int = 512) -> int:
    """A lower bound of `DirectPRC`'s memory: it saves ``samples_per_period * (cycles + 1.5)``
    samples of ``(2 n + 1) * num_points`` trajectories (the cycle point and the +A and -A kicks
    along each axis), each an ``n``-state, plus the event function, height and distance of each
    sample (float64)."""
    samples = int(round(samples_per_period * (cycles + 1.5))) + 1
    trajectories = (2 * n + 1) * num_points
    return samples * trajectories * 8 * (n + 3)


def phase_map_bytes(grid: int) -> int:
    """A lower bound of an N x N phase map's host memory: the phase and status of each point
    and its two coordinates (float64 / int64)."""
    return grid * grid * 8 * 4
