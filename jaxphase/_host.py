"""Host-side arrays that compile nothing.

In a fresh process every eager ``jnp`` operation, even ``jnp.asarray`` of a numpy array,
traces, lowers and compiles a small XLA program for its shapes: 15 to 30 ms each on the 2-core
machine, which added up to a second per CLI command when a host path held a few dozen of them
(benchmarks/results/latency.md). Host-side code on concrete values therefore computes in numpy
and makes jax arrays with `device_array`, which is a ``jax.device_put`` (a copy, no program).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def is_concrete(*xs) -> bool:
    """True where no leaf of ``xs`` is a tracer."""
    return not any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(xs))


def device_array(x, dtype=None) -> jax.Array:
    """``jnp.asarray(x, dtype)``, without compiling a program when ``x`` is concrete.

    Example:
        >>> device_array([2.0, 0.0], float)     # a float64 jax array (x64 on)
    """
    if isinstance(x, jax.core.Tracer):
        return jnp.asarray(x, dtype)
    if dtype is not None:
        dtype = jax.dtypes.canonicalize_dtype(dtype)
    if isinstance(x, jax.Array) and (dtype is None or x.dtype == dtype):
        return x
    return jax.device_put(np.asarray(x, dtype=dtype))
