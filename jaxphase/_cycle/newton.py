"""The shooting core: Newton's method on the period map, with the period free (an autonomous
cycle: the unknown is ``(y, T)`` and a phase condition fixes where on the orbit ``y`` is) or fixed
(a forced orbit: ``T`` is a multiple of the forcing period and the forcing fixes the phase).

Used by `find_limit_cycle` and `cycle_sweep` (through `jaxphase._cycle.shooting`, period free)
and by `find_periodic_orbit` (`jaxphase._forced.orbit`, period fixed). A leaf module: it knows
nothing of models, only the period map it is given.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Literal

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int


def period_newton(
    period_map: Callable,
    z0: Float[Array, " m"],
    *,
    period: Literal["free", "fixed"],
    tol: float,
    max_steps: int = 40,
    phase: Callable | None = None,
    scale: Float[Array, ""] | float = 1.0,
    args: Any = None,
) -> tuple[Float[Array, " m"], Bool[Array, ""], Int[Array, ""], Any]:
    """Solve the shooting equations ``P(y) = y`` by Newton's method: ``(z, converged, steps,
    aux)``, ``aux`` the period map's at ``z``.

    ``period="free"``: ``z0 = (y, T)``, ``period_map(y, T, args) -> (phi_T(y), aux)``, and
    ``phase(y, args)`` the phase condition's scalar ``g(y)``; the residual is
    ``(phi_T(y) - y, g(y)) / scale`` (``scale``: the units in which it is measured, see
    `jaxphase._cycle.shooting._newton`). Newton's method as optimistix's (``rtol = atol = tol``,
    LU, Cauchy termination: the same iterates), with the residual and its Jacobian from one
    forward-mode pass through ``period_map``; an iterate that is
    not finite or has ``T <= 0`` is not integrated (the map runs at ``z0`` and the residual is
    NaN, so Newton reports failure rather than integrating backward or a NaN state). ``z`` is
    Newton's last iterate.

    ``period="fixed"``: ``z0 = y``, ``period_map(y, args) -> (P(y), dP/dy, ok, aux)`` (the map
    over the fixed period with its own Jacobian: for a forced impact oscillator the variational
    equation with saltation matrices, since autodiff through events is not reliable); the step
    ``dy = -(dP/dy - I)^-1 (P(y) - y)`` until ``|dy| <= tol (1 + |y + dy|)`` or a step is not
    finite or not ``ok``. ``z`` is the last point where the map was evaluated (its step was
    below ``tol``), so ``aux`` (the map's closure, Jacobian, crossings) is that point's with no
    further solve; ``phase`` and ``scale`` do not apply.
    """
    if period == "free":
        if phase is None:
            raise ValueError("period='free' needs a phase condition (phase)")
        return _free(period_map, z0, phase, scale, tol, max_steps, args)
    if period == "fixed":
        return _fixed(period_map, z0, tol, max_steps, args)
    raise ValueError(f"period must be 'free' or 'fixed', got {period!r}")


def _free(period_map, z0, phase, scale, tol, max_steps, args):
    n = z0.shape[0] - 1
    y_g, T_g = z0[:n], z0[n]

    def residual(z, args):
        y, T = z[:n], z[n]
        # Non-finite or non-positive iterates are not integrated (a NaN state inside an
        # implicit solver's linear solve raises; a negative T integrates a contracting cycle
        # backward, where it blows up): the residual is NaN and Newton reports failure.
        bad = ~(jnp.all(jnp.isfinite(z)) & (T > 0))
        yT, aux = period_map(jnp.where(bad, y_g, y), jnp.where(bad, T_g, T), args)
        r = jnp.concatenate([yT - y, phase(y, args)[None]]) / scale
        return jnp.where(bad, jnp.nan, r), aux

    def linearized(z):
        # The residual, its Jacobian and the map's aux from one forward-mode pass: the flow's
        # loop appears once in the program. (optimistix's Newton linearizes, then lineax
        # materializes the Jacobian by a vmapped jvp: two copies of the flow and its tangent,
        # ~1 s of a cold shooting kernel's XLA compilation on XPPAUT's ml1.ode.)
        def both(zz):
            r, aux = residual(zz, args)
            return r, (r, aux)

        jac, (r, aux) = jax.jacfwd(both, has_aux=True)(z)
        return r, jac, aux

    # optimistix.Newton(rtol=tol, atol=tol, linear_solver=lineax.LU()) with its Cauchy
    # termination, step for step (the same iterates): after a step from ``z`` with residual
    # ``r`` and step ``d``, stop when ``max |d| / (tol + tol |z|) < 1`` and ``max |r| / tol < 1``
    # (``z`` the iterate the step started from, as optimistix measures it); a non-finite
    # iterate ends it as a failure.
    def cond(c):
        _, steps, terminate, finite, _ = c
        return ~terminate & finite & (steps < max_steps)

    def body(c):
        z, steps, _, _, _ = c
        r, jac, aux = linearized(z)
        d = jax.scipy.linalg.lu_solve(jax.scipy.linalg.lu_factor(jac), r)
        small_d = jnp.max(jnp.abs(d) / (tol + tol * jnp.abs(z))) < 1
        small_r = jnp.max(jnp.abs(r) / tol) < 1
        return z - d, steps + 1, small_d & small_r, jnp.all(jnp.isfinite(z)), aux

    z_start = jax.lax.stop_gradient(z0)
    aux0 = jax.eval_shape(lambda: residual(z_start, args)[1])
    aux0 = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), aux0)
    start = (z_start, jnp.array(0), jnp.array(False), jnp.all(jnp.isfinite(z_start)), aux0)
    z, steps, terminate, finite, aux = jax.lax.while_loop(cond, body, start)
    return z, terminate & finite, steps, aux


def _fixed(period_map, y0, tol, max_steps, args):
    n = y0.shape[0]

    def step(c):
        y, it, _, _, _, _ = c
        y_P, jac, ok, aux = period_map(y, args)
        dy = jnp.linalg.solve(jac - jnp.eye(n), -(y_P - y))
        good = jnp.all(jnp.isfinite(dy)) & ok
        y_new = jnp.where(good, y + dy, y)
        return y_new, it + 1, jnp.where(good, jnp.linalg.norm(dy), jnp.inf), good, y, aux

    def cond(c):
        _, it, err, good, _, _ = c
        return good & (it < max_steps) & (err > tol * (1 + jnp.linalg.norm(c[0])))

    # The result is the last point where the map was evaluated (its Newton step was below tol),
    # with its aux (Jacobian and closure), so no extra solve (and no extra compile) is needed.
    aux0 = jax.eval_shape(lambda: period_map(y0, args)[3])
    aux0 = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), aux0)
    c = jax.lax.while_loop(cond, step, (y0, 0, jnp.inf, jnp.asarray(True), y0, aux0))
    _, it, err, good, y_last, aux = c
    converged = good & (err <= tol * (1 + jnp.linalg.norm(y_last)))
    return y_last, converged, it, aux
