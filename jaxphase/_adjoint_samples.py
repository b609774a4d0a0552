"""The adjoint-equation kernel shared by the cycle (`find_limit_cycle`'s ``Z`` samples) and the
PRC method `AdjointPRC`: a leaf module, so that ``_cycle`` does not import the ``_prc`` package
(whose modules import ``_cycle``)."""

from __future__ import annotations

import diffrax as dfx
import jax
import jax.numpy as jnp

from ._interp import TWO_PI, hermite
from ._rk import is_lean, rk_solve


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
    if is_lean(solver) and isinstance(adjoint, dfx.ForwardMode):
        # The lean loop (jaxphase/_rk.py): diffrax's steps, a smaller program.
        _, ys, _, _ = rk_solve(
            lambda t, z: vf(t, z, None),
            w,
            period,
            jnp.zeros_like(period),
            solver=solver,
            rtol=rtol,
            atol=atol,
            max_steps=max_steps,
            ts=ts,
        )
        Z = jnp.concatenate([ys[:1], ys[1:][::-1]])
        dots = jnp.sum(Z * velocities, axis=1)
        err = jnp.max(jnp.abs(dots - omega)) / omega
        return Z * (omega / dots)[:, None], err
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
