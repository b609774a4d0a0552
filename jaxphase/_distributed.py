"""Several processes (hosts) on one sweep, through `jax.distributed`.

Inside a process, batches are sharded over its own devices (``devices="all"``, see
`jaxphase._sharding`). Between processes the work is split at the chunk level: process ``p`` of
``P`` computes chunks ``p, p + P, ...`` on its local devices, then the finished chunks are
all-gathered so that every process returns the whole result. No cross-host collective runs
inside the integration, so slow hosts or uneven chunks never stall a solver step.
"""

from __future__ import annotations

import jax
import numpy as np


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


def gather_owned(arrays: dict[str, np.ndarray], owned: np.ndarray, count: int) -> dict:
    """Merge per-process results: row ``r`` of the output comes from the process that has
    ``owned[r]`` true. Every process passes arrays of the same shapes; all get the merge."""
    if count == 1:
        return arrays
    from jax.experimental import multihost_utils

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
