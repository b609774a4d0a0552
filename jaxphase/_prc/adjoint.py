"""The adjoint (Malkin) method for the infinitesimal PRC."""

from __future__ import annotations

from typing import ClassVar

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp

from .._adjoint_samples import adjoint_prc_samples as adjoint_prc_samples
from .._adjoint_samples import left_floquet_vector as left_floquet_vector
from .base import AbstractPRCMethod, PRCStatus, normalisation_residual


class AdjointPRC(AbstractPRCMethod):
    """The adjoint (Malkin) method: ``dZ/dt = -J(gamma(t))^T Z`` integrated backward over one
    period from the left Floquet vector of ``cycle.monodromy`` (normalised ``Z . F = omega``),
    with ``gamma`` the cycle's Hermite interpolant (its own backward flow is unstable, the
    adjoint's is not: non-trivial modes decay backward like the Floquet multipliers).

    ``Z`` is saved at the requested phases, its residual ``|Z . F - omega| / omega`` is reported
    (``PRC.normalisation_error``), and it is then renormalised pointwise to remove the remaining
    integration error. Phases where the residual exceeds ``norm_tol`` get ``NOT_NORMALISED``.

    Reference: Ermentrout, Neural Comput. 8 (1996); Brown, Moehlis & Holmes, Neural Comput. 16
    (2004), Sec. 3.3; the same computation as XPPAUT's "adjoint" and MatCont's PRC.

    Example:
        >>> prc = jp.phase_response(model, cycle, method=jp.AdjointPRC(rtol=1e-10, atol=1e-10))
    """

    solver: dfx.AbstractSolver = dfx.Dopri8()
    rtol: float = eqx.field(static=True, default=1e-11)
    atol: float = eqx.field(static=True, default=1e-11)
    max_steps: int = eqx.field(static=True, default=100_000)
    norm_tol: float = eqx.field(static=True, default=1e-6)
    renormalise: bool = eqx.field(static=True, default=True)
    phase_parallel: ClassVar[bool] = False

    def samples(self, model, cycle, theta, args):
        omega, period = cycle.omega, cycle.period

        def vf(t, z, _):
            y = cycle.state(omega * t)
            _, vjp = jax.vjp(lambda yy: model.vector_field(t, yy, args), y)
            return -vjp(z)[0]

        w = left_floquet_vector(cycle.monodromy, cycle.velocities[0], omega)
        # Backward from T to 0: theta_j > 0 is saved on the way at t = theta_j / omega, and
        # theta_0 = 0 at the end point t = 0, after one full period (not the initial value), so
        # its residual measures the whole integration.
        ts = (theta / omega)[::-1]
        sol = dfx.diffeqsolve(
            dfx.ODETerm(vf),
            self.solver,
            period,
            0.0,
            None,
            w,
            saveat=dfx.SaveAt(ts=ts),
            stepsize_controller=dfx.PIDController(rtol=self.rtol, atol=self.atol),
            max_steps=self.max_steps,
            throw=False,
        )
        ok = sol.result == dfx.RESULTS.successful
        Z = sol.ys[::-1]
        residual, dots = normalisation_residual(
            model, cycle, theta, Z, jnp.full(theta.shape, ok), args
        )
        bad_norm = jnp.abs(dots - omega) / omega > self.norm_tol
        if self.renormalise:
            Z = Z * (omega / dots)[:, None]
        status = jnp.where(
            ~ok,
            PRCStatus.SOLVER_FAILED,
            jnp.where(bad_norm, PRCStatus.NOT_NORMALISED, PRCStatus.SUCCESS),
        )
        return Z, status, residual
