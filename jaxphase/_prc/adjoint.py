"""The adjoint (Malkin) method for the infinitesimal PRC."""

from __future__ import annotations

from typing import ClassVar

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp

from .._interp import TWO_PI, hermite
from .base import AbstractPRCMethod, PRCStatus, normalisation_residual


def left_floquet_vector(monodromy, f0, omega):
    """The left eigenvector ``w`` of the monodromy for multiplier 1, normalised ``w . F = omega``.

    Solved as the bordered system ``[[M^T - I, F], [F^T, 0]] [w; s] = [0; omega]``, which is
    nonsingular when the multiplier 1 is simple and, unlike an eigendecomposition, differentiable.
    """
    n = f0.shape[0]
    a = jnp.block([[monodromy.T - jnp.eye(n), f0[:, None]], [f0[None, :], jnp.zeros((1, 1))]])
    rhs = jnp.concatenate([jnp.zeros(n), omega[None]])
    return jnp.linalg.solve(a, rhs)[:n]


def adjoint_prc_samples(
    model,
    monodromy,
    period,
    states,
    velocities,
    *,
    args,
    solver,
    rtol,
    atol,
    max_steps,
    adjoint=None,
):
    """Integrate ``dZ/dt = -J(gamma(t))^T Z`` backward over one period from the left Floquet
    vector, with ``gamma`` interpolated from the cycle samples (the backward flow of the cycle
    itself is unstable, the adjoint's is not). Returns ``Z`` at the sample phases and the
    relative normalisation residual ``max |Z . F - omega| / omega`` before renormalising."""
    m = states.shape[0]
    omega = TWO_PI / period
    theta = jnp.arange(m) * (TWO_PI / m)
    slopes = velocities / omega

    def vf(t, z, args_):
        y = hermite(states, slopes, omega * t)
        _, vjp = jax.vjp(lambda yy: model.vector_field(t, yy, args), y)
        return -vjp(z)[0]

    w = left_floquet_vector(monodromy, velocities[0], omega)
    ts = jnp.concatenate([jnp.array([period]), (theta / omega)[:0:-1]])
    sol = dfx.diffeqsolve(
        dfx.ODETerm(vf),
        solver,
        period,
        0.0,
        None,
        w,
        saveat=dfx.SaveAt(ts=ts),
        stepsize_controller=dfx.PIDController(rtol=rtol, atol=atol),
        adjoint=dfx.RecursiveCheckpointAdjoint() if adjoint is None else adjoint,
        max_steps=max_steps,
        throw=False,
    )
    # ts ran T, theta_{M-1}, ..., theta_1: put back in phase order, Z(0) = Z(T).
    Z = jnp.concatenate([sol.ys[:1], sol.ys[1:][::-1]])
    dots = jnp.sum(Z * velocities, axis=1)
    err = jnp.max(jnp.abs(dots - omega)) / omega
    return Z * (omega / dots)[:, None], err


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
