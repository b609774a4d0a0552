"""The adjoint (Malkin) method for the infinitesimal PRC."""

from __future__ import annotations

from typing import ClassVar

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp

from .._adjoint_samples import adjoint_prc_samples as adjoint_prc_samples
from .._adjoint_samples import left_floquet_vector as left_floquet_vector
from .._interp import TWO_PI
from .base import AbstractPRCMethod, PRCStatus, normalisation_residual


class AdjointPRC(AbstractPRCMethod):
    """The adjoint (Malkin) method: ``dZ/dt = -J(gamma(t))^T Z`` integrated backward over one
    period from the left Floquet vector of ``cycle.monodromy`` (normalised ``Z . F = omega``),
    with ``gamma`` the cycle's Hermite interpolant (its own backward flow is unstable, the
    adjoint's is not: non-trivial modes decay backward like the Floquet multipliers).

    ``Z`` is saved at the requested phases, its residual ``|Z . F - omega| / omega`` is reported
    (``PRC.normalisation_error``), and it is then renormalised pointwise to remove the remaining
    integration error. Phases where the residual exceeds ``norm_tol`` get ``NOT_NORMALISED``.

    ``reuse_cycle=True`` (default): `find_limit_cycle` has already integrated this adjoint
    equation along the cycle, at the cycle's own tolerances (``rtol = atol = 1e-12`` by
    default), and keeps ``Z`` at its ``num_points`` samples (`LimitCycle.Z`). Where the PRC's
    phases are among them (the cycle's ``num_points`` a multiple of the PRC's: 8192 and 256 by
    default) those samples are the PRC: no second integration, none of its compilation (a cold
    ``jaxphase prc`` on XPPAUT's ml1.ode: about 3 s). ``rtol``, ``atol``, ``max_steps`` and
    ``solver`` then do not apply. The check is one for all phases: the larger of
    ``max |Z . F - omega| / omega`` with this call's ``model`` and ``args`` and the cycle's own
    ``normalisation_error`` (the residual of its adjoint before renormalisation); above
    ``norm_tol`` every phase is NOT_NORMALISED, so a cycle of another model or other ``args``
    is not served as this one's PRC. ``reuse_cycle=False``, ``renormalise=False`` or phases off the
    cycle's grid integrate again at this method's settings.

    Reference: Ermentrout, Neural Comput. 8 (1996); Brown, Moehlis & Holmes, Neural Comput. 16
    (2004), Sec. 3.3; the same computation as XPPAUT's "adjoint" and MatCont's PRC.

    Example:
        >>> prc = jp.phase_response(model, cycle)  # the cycle's own adjoint samples
        >>> again = jp.phase_response(
        ...     model, cycle, method=jp.AdjointPRC(rtol=1e-10, atol=1e-10, reuse_cycle=False)
        ... )
    """

    solver: dfx.AbstractSolver = dfx.Dopri8()
    rtol: float = eqx.field(static=True, default=1e-11)
    atol: float = eqx.field(static=True, default=1e-11)
    max_steps: int = eqx.field(static=True, default=100_000)
    norm_tol: float = eqx.field(static=True, default=1e-6)
    renormalise: bool = eqx.field(static=True, default=True)
    reuse_cycle: bool = eqx.field(static=True, default=True)
    brief: ClassVar[bool] = True  # one backward trajectory (or the cycle's samples)
    phase_parallel: ClassVar[bool] = False

    def samples(self, model, cycle, theta, args):
        m, num = theta.shape[0], cycle.states.shape[0]
        if self.reuse_cycle and self.renormalise and num % m == 0:
            return self._cycle_samples(model, cycle, theta, args)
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

    def _cycle_samples(self, model, cycle, theta, args):
        """``(Z, status, residual)`` from the cycle's own adjoint samples (``reuse_cycle``)."""
        num = cycle.states.shape[0]
        omega = cycle.omega
        pos = theta * (num / TWO_PI)
        idx = jnp.round(pos).astype(int)
        # Only a phase on the cycle's grid is served (an exact multiple: 2 pi j / m with m
        # dividing num, to rounding); any other would need the interpolant, not the samples.
        on_grid = jnp.abs(pos - idx) <= 1e-6
        idx = idx % num
        Z = cycle.Z[idx]
        F = jax.vmap(lambda y: model.vector_field(0.0, y, args))(cycle.states[idx])
        dots = jnp.sum(Z * F, axis=1)
        ok = on_grid & jnp.all(jnp.isfinite(Z), axis=1)
        # One verdict for all phases: the samples are one solution of the adjoint, so where
        # Z . F misses omega at any phase they are not this model's PRC anywhere (the cycle of
        # Van der Pol at mu = 1 read as mu = 1.5's missed by up to 0.65, yet matched omega at 2
        # of 64 phases, where the two curves cross).
        own = jnp.max(jnp.where(ok, jnp.abs(dots - omega) / omega, 0.0))
        residual = jnp.where(jnp.any(ok), jnp.maximum(own, cycle.normalisation_error), jnp.nan)
        # `~(r <= tol)`, not `r > tol`: a NaN residual is not a pass.
        status = jnp.where(
            ~ok,
            PRCStatus.SOLVER_FAILED,
            jnp.where(~(residual <= self.norm_tol), PRCStatus.NOT_NORMALISED, PRCStatus.SUCCESS),
        )
        return Z, status, residual
