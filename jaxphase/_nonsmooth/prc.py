"""`phase_response` of the belt in event mode: the hybrid cycle's adjoint iPRC (the adjoint
equation on the slip arcs, saltation matrices at the events, ``(omega / v, 0)`` on the stick
segment; `HybridCycle.Z`) at the requested phases, as a `PRC` that knows where it jumps.

The iPRC jumps at the events (the release, every slip reversal, the landing), so the `PRC`
carries the cycle's `PhaseJumps` and `PRC.evaluate` interpolates within each smooth arc only
(`jaxphase._interp.hermite_jumps`). The samples are the cycle's own where ``num_points``
divides ``cycle.num_points`` (the defaults: 256 and 8192), else the cycle's samples
interpolated the same piecewise way.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._interp import hermite_jumps
from .._prc.base import PRC
from .._prc.from_samples import check_num_points, prc_from_adjoint_samples

_TWO_PI = 2 * np.pi
#: Per-phase ``|Z . F - omega| / omega`` allowed for SUCCESS. The adjoint preserves ``Z . F``
#: along each slip arc and the saltation matrices preserve it across the events: measured
#: 1.7e-9 on the default belt (the cycle's rtol 1e-12, the samples' Filippov field); 1e-6 is
#: the reset kind's bound, far above that and far below any wrong Z.
NORM_TOL = 1e-6


def _slopes(model, states, Z, omega):
    # dZ/dtheta = -J^T Z / omega with the Filippov field's Jacobian: the slip side's on a slip
    # arc, zero on the stick segment (the field there is the constant (v, 0)).
    def one(y, z):
        _, vjp = jax.vjp(model.filippov_field, y)
        return -vjp(z)[0] / omega

    return jax.vmap(one)(states, Z)


def hybrid_phase_response(model, cycle, num_points) -> PRC:
    """The kernel behind `phase_response` for `BeltFriction` in event mode."""
    m = check_num_points(num_points)
    if int(cycle.status) != 0:
        raise ValueError(
            f"cycle.status is {cycle.status_name} (not SUCCESS): no stable cycle to respond"
        )
    return _samples(model, cycle, m)


@eqx.filter_jit
def _samples(model, cycle, m):
    M = cycle.num_points
    theta = jnp.arange(m) * (_TWO_PI / m)
    if M % m == 0:
        Z, states = cycle.Z[:: M // m], cycle.states[:: M // m]
    else:
        dZ_cycle = _slopes(model, cycle.states, cycle.Z, cycle.omega)
        Z = hermite_jumps(cycle.Z, dZ_cycle, cycle.jumps, theta)
        states = cycle.state(theta)
    dZ = _slopes(model, states, Z, cycle.omega)
    F = jax.vmap(model.filippov_field)(states)
    return prc_from_adjoint_samples(
        cycle, theta, Z, dZ, F, norm_tol=NORM_TOL, method="hybrid-adjoint", jumps=cycle.jumps
    )
