"""A `PRC` from a cycle's own adjoint samples: the part the hybrid belt's and the reset
models' `phase_response` share (jaxphase/_nonsmooth/prc.py, jaxphase/_reset/prc.py).

Both kinds compute the iPRC ``Z`` with the cycle (the adjoint equation with saltation matrices
at the events), so `phase_response` only samples it; the status per phase and the
normalisation error are then the same check for both: ``Z . F = omega`` (the adjoint preserves
``Z . F`` along each smooth arc and the saltation matrices across the events, so a residual
above ``norm_tol`` means a wrong ``Z``, never a loss of accuracy to accept).
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from .base import PRC, PRCStatus


def check_num_points(num_points) -> int:
    """``num_points`` as an ``int``, or a `ValueError` unless it is an integer >= 4."""
    if int(num_points) != num_points or num_points < 4:
        raise ValueError(f"num_points must be an integer >= 4, got {num_points}")
    return int(num_points)


def prc_from_adjoint_samples(
    cycle,
    theta: Float[Array, " M"],
    Z: Float[Array, "M n"],
    dZ: Float[Array, "M n"],
    F: Float[Array, "M n"],
    *,
    norm_tol: float,
    method: str,
    **fields,
) -> PRC:
    """The `PRC` of ``cycle``'s samples ``Z`` (slopes ``dZ``) at the phases ``theta``, where the
    cycle's field is ``F``.

    Status per phase: ``SOLVER_FAILED`` where ``Z`` is not finite (the cycle's adjoint failed
    there), ``NOT_NORMALISED`` where ``|Z . F - omega| / omega > norm_tol``, else ``SUCCESS``;
    ``normalisation_error`` is the largest residual over the finite samples. ``fields`` are the
    `PRC`'s optional fields (``jumps``, ``Z_end``, ``dZ_end``).
    """
    # (cycle.omega is evaluated where it is used, as the kinds' code did: one shared value
    # compiles to other fusions, and the normalisation error moved by 1 ulp.)
    resid = jnp.abs(jnp.sum(Z * F, axis=1) - cycle.omega) / cycle.omega
    finite = jnp.all(jnp.isfinite(Z), axis=1)
    status = jnp.where(
        ~finite,
        PRCStatus.SOLVER_FAILED,
        jnp.where(resid > norm_tol, PRCStatus.NOT_NORMALISED, PRCStatus.SUCCESS),
    )
    return PRC(
        theta=theta,
        Z=Z,
        dZ=dZ,
        omega=cycle.omega,
        status=status,
        normalisation_error=jnp.max(jnp.where(finite, resid, 0.0)),
        method=method,
        **fields,
    )
