"""The method of steps for delay equations: fixed-step RK4 with a cubic Hermite history.

``y'(t) = F(t, y(t), y(t - tau_1), ..., y(t - tau_d))`` with constant delays ``tau_i`` (``0`` or
``>= h``) and a history ``y(t) = phi(t)`` for ``t < t0``. The solution is stored on the grid
``t_k = t0 + k h`` as values and derivatives ``(y_k, F_k)`` in a ring buffer of ``M =
ceil(tau_max / h) + 3`` slots (fixed shape: jit- and vmap-able), and a delayed value at
``s >= t0`` is the cubic Hermite interpolant of the cell holding ``s`` (error ``O(h^4)``, the
order of RK4); at ``s < t0`` it is the history itself (exact). Because every ``tau_i >= h``,
every RK4 stage reads only the stored past (``s <= t_n``), so a step is explicit.

Accuracy: global error ``O(h^4)`` where each delay is an integer multiple of ``h`` (the
derivative jumps that a history inconsistent at ``t0`` propagates to ``t0 + k tau`` then fall on
grid points); `default_step` picks ``h = tau_min / k``. With incommensurate delays the first
breaking points cost order (2 at a kink inside a cell); the cycle finder's two-step check
measures what is reached. A delay outside ``{0} u [h, max_delay]`` (traced parameters can move
it) makes the whole result NaN and ``ok`` False, as XPPAUT stops ("Delay negative or too
large").
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax


#: Steps per iteration of the compiled loop.
UNROLL = 1


def hermite(y0, y1, f0, f1, h, s):
    """Cubic Hermite interpolant on a cell of width ``h`` at ``s`` in [0, 1] (broadcasting)."""
    s2 = s * s
    s3 = s2 * s
    return (
        (2 * s3 - 3 * s2 + 1) * y0
        + (s3 - 2 * s2 + s) * h * f0
        + (3 * s2 - 2 * s3) * y1
        + (s3 - s2) * h * f1
    )


def hermite_slope(y0, y1, f0, f1, h, s):
    """The derivative ``d/dt`` of `hermite` (per unit time)."""
    s2 = s * s
    return (
        (6 * s2 - 6 * s) * y0
        + (3 * s2 - 4 * s + 1) * h * f0
        + (6 * s - 6 * s2) * y1
        + (3 * s2 - 2 * s) * h * f1
    ) / h


def ring_size(max_delay: float, h: float) -> int:
    """Slots of the ring buffer: the cells reaching back ``max_delay`` plus the current ones."""
    return int(math.ceil(max_delay / h * (1 + 1e-12))) + 3


def default_step(delays, rate: float, tol: float) -> float:
    """A step ``h = tau_min / k`` (an integer ``k >= 1``: breaking points on the grid) with
    ``h * rate`` at most ``clip(tol^(1/4), 2e-3, 0.05)`` (RK4's error ~ ``(h rate)^4``).

    ``rate`` is a rate of the field (1 / time unit, e.g. the largest absolute row sum of its
    Jacobians); ``delays`` concrete."""
    hr = float(np.clip(max(tol, 1e-16) ** 0.25, 2e-3, 0.05))
    target = hr / max(rate, 1e-12)
    pos = [float(d) for d in np.ravel(delays) if float(d) > 0]
    if not pos:
        return target
    tmin = min(pos)
    return tmin / math.ceil(tmin / target)


def delays_ok(taus, h, max_delay):
    """Whether every delay is 0 or in ``[h, max_delay]`` (finite)."""
    taus = jnp.asarray(taus)
    good = jnp.isfinite(taus) & (taus <= max_delay * (1 + 1e-12))
    good = good & ((taus == 0) | (taus >= h * (1 - 1e-9)))
    return jnp.all(good)


class _Ring:
    """Lookups into the stored solution (a namespace of pure functions on the ring arrays)."""

    @staticmethod
    def value(ring_y, ring_f, n_stored, s, t0, h, history):
        """``y(s)`` for ``s <= t0 + (n_stored - 1) h`` (points ``0 .. n_stored - 1`` stored)."""
        m = ring_y.shape[0]
        u = (s - t0) / h
        k = jnp.clip(jnp.ceil(u) - 1, 0, jnp.maximum(n_stored - 2, 0)).astype(jnp.int32)
        theta = jnp.clip(u - k, 0.0, 1.0)
        a, b = k % m, (k + 1) % m
        y = hermite(ring_y[a], ring_y[b], ring_f[a], ring_f[b], h, theta)
        return jnp.where(u < 0, history(jnp.minimum(s, t0)), y)


def make_stepper(field, history, taus, t0, h, m):
    """``step(carry) -> (carry, (y_n, F_n))`` of RK4 with the delayed terms from the ring.

    ``field(t, y, y_lagged)`` with ``y_lagged`` of shape ``(d, n)``; ``history(s) -> (n,)`` for
    ``s < t0``; carry ``(n, y_n, ring_y, ring_f)`` (the ring holds points ``n - M + 1 .. n - 1``
    on entry)."""
    taus = jnp.asarray(taus)

    def lagged(t, y, ring_y, ring_f, n_stored):
        def one(tau):
            v = _Ring.value(ring_y, ring_f, n_stored, t - tau, t0, h, history)
            return jnp.where(tau == 0, y, v)

        return jax.vmap(one)(taus)

    def step(carry, _):
        n, y, ring_y, ring_f = carry
        t = t0 + n * h
        f1 = field(t, y, lagged(t, y, ring_y, ring_f, n))  # reads points <= n - 1
        slot = n % m
        ring_y = ring_y.at[slot].set(y)
        ring_f = ring_f.at[slot].set(f1)
        s = n + 1  # points 0 .. n stored
        y2 = y + 0.5 * h * f1
        f2 = field(t + 0.5 * h, y2, lagged(t + 0.5 * h, y2, ring_y, ring_f, s))
        y3 = y + 0.5 * h * f2
        f3 = field(t + 0.5 * h, y3, lagged(t + 0.5 * h, y3, ring_y, ring_f, s))
        y4 = y + h * f3
        f4 = field(t + h, y4, lagged(t + h, y4, ring_y, ring_f, s))
        y_next = y + (h / 6) * (f1 + 2 * f2 + 2 * f3 + f4)
        return (n + 1, y_next, ring_y, ring_f), (y, f1)

    return step


def initial_carry(y0, m):
    n = y0.shape[0]
    z = jnp.zeros((m, n), dtype=y0.dtype)
    return (jnp.asarray(0, dtype=jnp.int32), y0, z, z)


def run(field, history, taus, t0, h, max_delay, carry, num_steps, *, store=True, unroll=None):
    """``num_steps`` RK4 steps from ``carry``: ``(carry, ys, fs)`` with the grid values and
    derivatives at the steps' starts (``(num_steps, n)`` each; ``None`` when not ``store``).
    A delay out of range makes everything NaN."""
    unroll = UNROLL if unroll is None else unroll
    m = carry[2].shape[0]
    ok = delays_ok(taus, h, max_delay)
    safe = jnp.where(ok, jnp.asarray(taus), h)  # keep the lookups in range; NaN below
    step = make_stepper(field, history, safe, t0, h, m)
    if store:
        carry, (ys, fs) = lax.scan(step, carry, None, length=num_steps, unroll=unroll)
    else:
        carry, _ = lax.scan(
            lambda c, x: (step(c, x)[0], None), carry, None, length=num_steps, unroll=unroll
        )
        ys = fs = None
    nan = jnp.where(ok, 1.0, jnp.nan)
    carry = (carry[0], carry[1] * nan, carry[2] * nan, carry[3] * nan)
    if store:
        ys, fs = ys * nan, fs * nan
    return carry, ys, fs


def sample(ts_grid_t0, h, ys, fs, t):
    """The Hermite interpolant of a stored grid (``ys``, ``fs`` at ``t0 + k h``) at times
    ``t`` inside it."""
    u = (t - ts_grid_t0) / h
    k = jnp.clip(jnp.floor(u), 0, ys.shape[0] - 2).astype(jnp.int32)
    theta = jnp.clip(u - k, 0.0, 1.0)[..., None]
    return hermite(ys[k], ys[k + 1], fs[k], fs[k + 1], h, theta)
