"""`phase_response` of a reset model: the cycle's adjoint iPRC (with the reset's saltation
matrix) at the requested phases, as a `PRC`.

The samples come from the cycle's own (``cycle.Z``, `ResetCycle.prc`: cubic Hermite with the
adjoint equation's slopes, one-sided at the reset, exact at the cycle's own phases), so the
default ``num_points`` (256) divides the cycle's 8192 and returns its samples unchanged.

The `PRC` carries ``Z_end = cycle.Z_minus`` (Z just before the reset), so `PRC.evaluate` is
one-sided at the jump, as `ResetCycle.prc` is. For a model with several events it also carries
the cycle's `PhaseJumps` (``cycle.jumps``: ``Z`` jumps at every reset), and `PRC.evaluate` is
piecewise between the resets (`jaxphase._interp.hermite_jumps`, as the belt's).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .._prc.base import PRC
from .._prc.from_samples import check_num_points, prc_from_adjoint_samples

_TWO_PI = 2 * np.pi
#: Per-phase ``|Z . F - omega| / omega`` allowed for SUCCESS (the cycle's own bound).
NORM_TOL = 1e-6


def reset_phase_response(model, cycle, num_points) -> PRC:
    """The kernel behind `phase_response` for reset models."""
    m = check_num_points(num_points)
    theta = jnp.arange(m) * (_TWO_PI / m)
    M = cycle.num_points
    f = lambda y: jnp.asarray(model.vector_field(0.0, y, None), dtype=y.dtype)
    if M % m == 0:
        Z = cycle.Z[:: M // m]
        dZ = cycle.Z_slopes[:: M // m]
        states = cycle.states[:: M // m]
    else:
        Z = cycle.prc(theta)
        states = cycle.state(theta)
        dZ = jax.vmap(lambda y, z: -jax.vjp(f, y)[1](z)[0])(states, Z) / cycle.omega
    return prc_from_adjoint_samples(
        cycle,
        theta,
        Z,
        dZ,
        jax.vmap(f)(states),
        norm_tol=NORM_TOL,
        method="reset-adjoint",
        Z_end=cycle.Z_minus,
        dZ_end=cycle.Z_minus_slope,
        jumps=cycle.jumps,
    )
