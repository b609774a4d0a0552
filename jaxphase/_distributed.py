"""Several processes (hosts) on one sweep, through `jax.distributed`.

Inside a process, batches are sharded over its own devices (``devices="all"``, see
`jaxphase._sharding`). Between processes the work is split at the chunk level: process ``p`` of
``P`` computes chunks ``p, p + P, ...`` on its local devices, then the finished chunks are
all-gathered so that every process returns the whole result. No cross-host collective runs
inside the integration, so slow hosts or uneven chunks never stall a solver step.

The all-gather itself runs only once every process has finished its chunks: each first waits
at a key-value-store barrier of the coordination service (`GATHER_TIMEOUT`, 24 h by default,
``gather_timeout=`` or the ``JAXPHASE_GATHER_TIMEOUT`` environment variable, in seconds). The
gloo collectives set up their context on first use with a fixed 30 s deadline, so without the
barrier an idle process (no chunks of its own) waiting for a slow one failed with
``Gloo context initialization failed: DEADLINE_EXCEEDED``.
"""

from __future__ import annotations

import itertools
import os

import jax
import numpy as np

#: Seconds a process waits at the barrier before the final all-gather (see the module notes).
GATHER_TIMEOUT = 24 * 3600.0

_barriers = itertools.count()


def initialize(
    coordinator_address: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
) -> tuple[int, int]:
    """Start `jax.distributed` (call it first, before any other JAX work) and return
    ``(process_index, process_count)``.

    With no arguments the cluster environment is read (SLURM, Open MPI, ...), as
    `jax.distributed.initialize` does. On CPU the gloo collectives are switched on, which the
    final all-gather of a split sweep needs.

    Example:
        >>> # on every host: python sweep.py  (or srun python sweep.py under SLURM)
        >>> rank, size = jp.distributed_initialize("host0:12355", 2, rank_from_env)
    """
    if num_processes is not None and not (int(num_processes) == num_processes >= 1):
        raise ValueError(f"num_processes must be a positive integer, got {num_processes}")
    if process_id is not None and num_processes is not None:
        if not (0 <= process_id < num_processes):
            raise ValueError(f"process_id must be in [0, {num_processes}), got {process_id}")
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(
        coordinator_address=coordinator_address,
        num_processes=num_processes,
        process_id=process_id,
    )
    return jax.process_index(), jax.process_count()


def process_split(enabled: bool | None) -> tuple[int, int]:
    """``(index, count)`` of this process for a chunk split; ``(0, 1)`` when not split.

    ``enabled=None`` splits exactly when `jax.distributed` runs several processes.
    """
    count = jax.process_count()
    if enabled is False or (enabled is None and count == 1):
        return 0, 1
    return jax.process_index(), count


def gather_timeout(timeout: float | None = None) -> float:
    """The barrier timeout in seconds: ``timeout``, else ``$JAXPHASE_GATHER_TIMEOUT``, else
    `GATHER_TIMEOUT`."""
    if timeout is None:
        env = os.environ.get("JAXPHASE_GATHER_TIMEOUT")
        try:
            timeout = float(env) if env else GATHER_TIMEOUT
        except ValueError:
            raise ValueError(f"JAXPHASE_GATHER_TIMEOUT must be seconds, got {env!r}") from None
    if not (np.isfinite(timeout) and timeout > 0):
        raise ValueError(f"gather_timeout must be > 0 seconds, got {timeout}")
    # The coordination service takes an int of milliseconds (int32 on some builds: ~24 days).
    return min(float(timeout), 2**31 / 1000 - 1)


def wait_for_all(tag: str, timeout: float | None = None) -> None:
    """Block until every `jax.distributed` process reaches this call (a key-value-store
    barrier: no collective, so its wait is only bounded by ``timeout`` seconds)."""
    from jax._src import distributed

    client = distributed.global_state.client
    if client is None or jax.process_count() == 1:
        return
    client.wait_at_barrier(
        f"jaxphase-gather-{tag}-{next(_barriers)}", int(gather_timeout(timeout) * 1000)
    )


def gather_owned(
    arrays: dict[str, np.ndarray],
    owned: np.ndarray,
    count: int,
    *,
    timeout: float | None = None,
    tag: str = "",
) -> dict:
    """Merge per-process results: row ``r`` of the output comes from the process that has
    ``owned[r]`` true. Every process passes arrays of the same shapes; all get the merge.

    Every process first waits (up to ``timeout`` seconds, see `gather_timeout`) until all have
    arrived, so idle and slow processes both finish."""
    if count == 1:
        return arrays
    from jax.experimental import multihost_utils

    wait_for_all(tag[:32], timeout)

    stacked = multihost_utils.process_allgather(
        {"owned": owned, **arrays}, tiled=False
    )  # each leaf: (count, *shape)
    own = np.asarray(stacked["owned"])
    if not np.all(own.sum(0) == 1):
        raise RuntimeError("distributed sweep: some rows were computed by no process or by two")
    who = np.argmax(own, axis=0)
    return {
        k: np.take_along_axis(
            np.asarray(stacked[k]), who.reshape(1, *who.shape, *([1] * (v.ndim - 1))), 0
        )[0]
        for k, v in arrays.items()
    }
