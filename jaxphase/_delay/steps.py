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


def _split(taus, h):
    """Each delay in grid units, ``tau / h = q + rho`` (``q`` an integer, ``rho`` in [0, 1)),
    computed once outside the loop."""
    x = jnp.asarray(taus) / h
    # a delay that is a multiple of h up to rounding is one exactly (tau = k h by `default_step`)
    near = jnp.round(x)
    x = jnp.where(jnp.abs(x - near) <= 1e-9 * jnp.maximum(near, 1.0), near, x)
    q = jnp.floor(x)
    return q.astype(jnp.int32), x - q


def _value(ring_y, ring_f, n_stored, base, frac, t0, h, history):
    """``y`` at grid position ``base + frac`` (``base`` an integer, ``frac`` in (-1, 1]), for
    points ``0 .. n_stored - 1`` stored; the history before ``t0``.

    The cell and the position in it come from ``frac``, which does not change from step to
    step, and an integer: never from a float ``(s - t0) / h`` near a grid point. Taking both
    from that float gave the neighbouring cell's value in the compiled loop (measured, jax
    0.10 on CPU: an error of 4e-4 on Hutchinson's equation; most likely the quotient was
    evaluated twice with different rounding, docs/delays.md)."""
    m = ring_y.shape[0]
    up = frac > 0
    k = jnp.where(up, base, base - 1)
    theta = jnp.where(up, frac, 1.0 + frac)
    before = (base < 0) | ((base == 0) & (frac < 0))
    k = jnp.clip(k, 0, jnp.maximum(n_stored - 2, 0))
    a, b = k % m, (k + 1) % m
    y = hermite(ring_y[a], ring_y[b], ring_f[a], ring_f[b], h, theta)
    s = t0 + (base.astype(frac.dtype) + frac) * h
    return jnp.where(before, history(jnp.minimum(s, t0)), y)


def make_stepper(field, history, taus, t0, h, m):
    """``step(carry) -> (carry, (y_n, F_n))`` of RK4 with the delayed terms from the ring.

    ``field(t, y, y_lagged)`` with ``y_lagged`` of shape ``(d, n)``; ``history(s) -> (n,)`` for
    ``s < t0``; carry ``(n, y_n, ring_y, ring_f, lag_n)`` (the ring holds points ``n - M + 1 ..
    n - 1`` on entry; ``lag_n`` the delayed states at ``t_n - tau``, which the previous step's
    last stage looked up: reusing them means the ring is written before it is read in a step,
    which lets XLA update it in place; reading first made it copy the whole ring per step)."""
    taus = jnp.asarray(taus)
    zero = taus == 0
    q, rho = _split(taus, h)

    def lookup(n, c, ring_y, ring_f, n_stored):
        # the stage time t_n + c h, delayed: grid position n + c - q - rho
        # one lookup per delay, unrolled (d is small): vmapped, the batched gathers made XLA
        # copy the ring every step (80 us against 3 us per step with two delays, measured)
        return jnp.stack(
            [
                _value(ring_y, ring_f, n_stored, n - q[i], c - rho[i], t0, h, history)
                for i in range(q.shape[0])
            ]
        )

    def lagged(raw, y):
        return jnp.where(zero[:, None], y[None], raw)

    def step(carry, _):
        n, y, ring_y, ring_f, lag = carry
        t = t0 + n * h
        f1 = field(t, y, lagged(lag, y))
        slot = n % m
        ring_y = ring_y.at[slot].set(y)
        ring_f = ring_f.at[slot].set(f1)
        s = n + 1  # points 0 .. n stored
        half = lookup(n, 0.5, ring_y, ring_f, s)
        y2 = y + 0.5 * h * f1
        f2 = field(t + 0.5 * h, y2, lagged(half, y2))
        y3 = y + 0.5 * h * f2
        f3 = field(t + 0.5 * h, y3, lagged(half, y3))
        end = lookup(n, 1.0, ring_y, ring_f, s)
        y4 = y + h * f3
        f4 = field(t + h, y4, lagged(end, y4))
        y_next = y + (h / 6) * (f1 + 2 * f2 + 2 * f3 + f4)
        return (n + 1, y_next, ring_y, ring_f, end), (y, f1)

    return step


def initial_carry(y0, m, history, taus, t0):
    """The carry at ``t0``: an empty ring and the history at ``t0 - tau``."""
    n = y0.shape[0]
    taus = jnp.asarray(taus)
    lag = jax.vmap(lambda tau: history(jnp.minimum(t0 - tau, t0)))(taus)
    lag = jnp.broadcast_to(jnp.asarray(lag, dtype=y0.dtype), (taus.shape[0], n))
    # two distinct buffers (one array twice in a loop carry is a hazard for in-place updates)
    ring_y = jnp.zeros((m, n), dtype=y0.dtype)
    ring_f = jnp.full((m, n), 0.0, dtype=y0.dtype)
    return (jnp.asarray(0, dtype=jnp.int32), y0, ring_y, ring_f, lag)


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
    carry = (carry[0],) + tuple(c * nan for c in carry[1:])
    if store:
        ys, fs = ys * nan, fs * nan
    return carry, ys, fs


def sample(ts_grid_t0, h, ys, fs, t):
    """The Hermite interpolant of a stored grid (``ys``, ``fs`` at ``t0 + k h``) at times
    ``t`` inside it."""
    u = (t - ts_grid_t0) / h
    # one cell index, materialised (the barrier), and the position from it: the cell and the
    # position must come from the same rounding of u (see `_value`)
    k = lax.optimization_barrier(jnp.clip(jnp.floor(u), 0, ys.shape[0] - 2).astype(jnp.int32))
    theta = jnp.clip((t - ts_grid_t0 - k * h) / h, 0.0, 1.0)[..., None]
    return hermite(ys[k], ys[k + 1], fs[k], fs[k + 1], h, theta)
