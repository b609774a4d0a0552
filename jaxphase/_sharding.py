"""Sharding a batch axis across JAX devices: one option, ``devices=``, for every batched sweep.

Two ways are used, depending on whether the batch members interact:

- `put_batch` lays a stacked state out as ``NamedSharding(mesh, P("batch"))`` and lets XLA
  partition the compiled kernel (GSPMD). Used where the batch shares one adaptive step
  (`asymptotic_phase`): the step-size sequence is then the same as on one device, and results
  agree to round-off (XLA may block reductions such as a matmul differently; ~1e-15).
- `shard_batch` runs a per-member function on each device's slice with ``jax.shard_map``, no
  communication at all. Used where the members are independent (vmapped event-driven
  trajectories, noisy ensembles, kicked-cycle PRC batches): results equal the one-device run
  bit for bit when each member is integrated on its own, and to solver tolerance where a
  device's slice shares one adaptive step. (diffrax's event root-find rejects shard_map's
  manual-axis avals, so event-driven batches use `put_batch`.)

``devices="all"`` means every device *this process* can address (`jax.local_devices()`; on one
host that is `jax.devices()`). Across hosts (`jax.distributed`), work is split between processes
at the chunk level instead (`isochron_map`), since a host-side driver can only read back its own
shards; see ``docs/scaling.md``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

DevicesLike = Sequence[jax.Device] | str | None


class Placement:
    """A one-axis device mesh ``("batch",)`` and its two shardings (batch and replicated)."""

    def __init__(self, devices: Sequence[jax.Device]):
        self.devices = tuple(devices)
        self.mesh = Mesh(np.array(self.devices), ("batch",))
        self.batch = NamedSharding(self.mesh, PartitionSpec("batch"))
        self.replicated = NamedSharding(self.mesh, PartitionSpec())
        self.num_devices = len(self.devices)

    def round_up(self, size: int) -> int:
        """The smallest multiple of the device count that is >= ``size``."""
        return -(-size // self.num_devices) * self.num_devices

    def __repr__(self):
        # The devices by platform and id, no memory address: a stored program's key
        # (jaxphase/_aot.py) names the placement it was compiled for.
        return "Placement(" + ",".join(f"{d.platform}:{d.id}" for d in self.devices) + ")"

    # Hashable, so that a placement can be a static argument of a jitted function.
    def __eq__(self, other):
        return isinstance(other, Placement) and other.devices == self.devices

    def __hash__(self):
        return hash(self.devices)


def resolve_devices(devices: DevicesLike) -> Placement | None:
    """Check a ``devices=`` argument; ``None`` where one device is used.

    ``ValueError`` for anything but ``None``, ``"all"`` or a sequence of distinct devices that
    this process can address.
    """
    if devices is None:
        return None
    if isinstance(devices, str):
        if devices != "all":
            raise ValueError(
                f"devices must be 'all', a list of jax devices or None, got {devices!r}"
            )
        devs = list(jax.local_devices())
    else:
        try:
            devs = list(devices)
        except TypeError:
            raise ValueError(
                f"devices must be 'all', a list of jax devices or None, got {devices!r}"
            ) from None
        if not devs or not all(isinstance(d, jax.Device) for d in devs):
            raise ValueError(
                f"devices must be 'all', a list of jax devices or None, got {devices!r}"
            )
        if len(set(devs)) != len(devs):
            raise ValueError(f"devices must be distinct, got {devs}")
        mine = set(jax.local_devices())
        foreign = [d for d in devs if d not in mine]
        if foreign:
            raise ValueError(
                f"devices {foreign} belong to another process; across hosts, give each process "
                "jax.local_devices() and split the work between processes (isochron_map does "
                "this by chunks; see docs/scaling.md)"
            )
    return Placement(devs) if len(devs) > 1 else None


def put_batch(tree, place: Placement | None):
    """Place every array with a leading axis on the batch sharding (scalars replicated)."""
    if place is None:
        return tree
    return jax.tree_util.tree_map(
        lambda x: jax.device_put(x, place.batch if jnp.ndim(x) >= 1 else place.replicated), tree
    )


def _pad(x, size):
    n = x.shape[0]
    if n == size:
        return x
    # Repeat the last member: a valid input, whose result is dropped.
    return jnp.concatenate([x, jnp.broadcast_to(x[-1:], (size - n, *x.shape[1:]))])


def shard_batch(fn: Callable, batched, replicated=None, *, place: Placement | None):
    """``fn(batched, replicated)`` with ``batched`` (a pytree of arrays sharing a leading axis)
    split across ``place``'s devices and ``replicated`` copied to each.

    ``fn`` must return a pytree of arrays with the same leading axis, each row depending only
    on its own rows of ``batched`` (a vmapped per-member computation, or a stacked one whose
    coupling is only through a shared step size). The batch is padded to a multiple of the
    device count by repeating its last member, and the padding is removed from the result.
    With ``place=None`` this is just ``fn(batched, replicated)``.
    """
    if place is None:
        return fn(batched, replicated)
    leaves = jax.tree_util.tree_leaves(batched)
    n = leaves[0].shape[0]
    size = place.round_up(n)
    batched = jax.tree_util.tree_map(lambda x: _pad(jnp.asarray(x), size), batched)
    dyn, static = eqx.partition(replicated, eqx.is_array)
    spec = PartitionSpec("batch")

    def local(b, d):
        return fn(b, eqx.combine(d, static))

    out = jax.shard_map(
        local,
        mesh=place.mesh,
        in_specs=(spec, PartitionSpec()),
        out_specs=spec,
        # The per-member kernels (diffrax while loops) are not annotated for varying-manual-axes
        # checks; nothing in them communicates across the mesh.
        check_vma=False,
    )(batched, dyn)
    return jax.tree_util.tree_map(lambda x: x[:n], out)
