"""Periodic cubic Hermite interpolation on a uniform phase grid.

The cycle is sampled at ``theta_j = 2 pi j / M`` with the exact slopes ``d gamma / d theta =
F(gamma) / omega``, so the interpolant is fourth-order accurate: with M = 8192 samples its error
is ~h^4/384 |gamma''''| ~ 1e-15 for the built-in models, far below solver tolerance.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from ._host import device_array

TWO_PI = 2 * jnp.pi


def hermite(values, slopes, theta, *, derivatives: int = 0, rows: bool = False, xp=jnp):
    """Evaluate at ``theta`` (any shape) the periodic Hermite interpolant of ``values`` (M, n).

    Returns the value (``*theta.shape, n``) and, if ``derivatives`` is 1 or 2, the first (and
    second) derivative with respect to theta as a tuple. With ``rows=True`` the samples are
    component-major, ``values`` and ``slopes`` (n, M), ``theta`` of shape (N,), and the results
    (n, N) (the same arithmetic; the asymptotic-phase kernel's layout). ``xp=numpy`` runs it on
    the host (concrete arrays; one numpy pass instead of a dozen small XLA dispatches).
    """
    m = values.shape[1] if rows else values.shape[0]
    h = TWO_PI / m
    u = xp.mod(theta, TWO_PI) / h
    i = xp.clip(xp.floor(u).astype(int), 0, m - 1)
    s = (u - i) if rows else (u - i)[..., None]
    j = (i + 1) % m
    if rows:
        p0, p1 = values[:, i], values[:, j]
        m0, m1 = slopes[:, i] * h, slopes[:, j] * h
    else:
        p0, p1 = values[i], values[j]
        m0, m1 = slopes[i] * h, slopes[j] * h
    s2, s3 = s * s, s * s * s
    val = (
        (2 * s3 - 3 * s2 + 1) * p0
        + (s3 - 2 * s2 + s) * m0
        + (-2 * s3 + 3 * s2) * p1
        + (s3 - s2) * m1
    )
    if derivatives == 0:
        return val
    d1 = (
        (6 * s2 - 6 * s) * p0
        + (3 * s2 - 4 * s + 1) * m0
        + (-6 * s2 + 6 * s) * p1
        + (3 * s2 - 2 * s) * m1
    ) / h
    if derivatives == 1:
        return val, d1
    d2 = ((12 * s - 6) * p0 + (6 * s - 4) * m0 + (-12 * s + 6) * p1 + (6 * s - 2) * m1) / h**2
    return val, d1, d2


def hermite_open(values, end, slopes, end_slope, theta):
    """Hermite interpolation on [0, 2 pi] of samples at ``2 pi j / M`` (``values``, ``slopes``
    of shape (M, n)) whose last interval ends on ``end`` / ``end_slope`` (n,), the value at
    ``2 pi`` from below, instead of wrapping to the first sample: for curves that jump at
    ``theta = 0`` (the cycle and the iPRC of a model with a reset). ``theta`` is taken mod 2 pi."""
    v = jnp.concatenate([values, end[None]])
    s = jnp.concatenate([slopes, end_slope[None]])
    m = values.shape[0]
    h = TWO_PI / m
    u = jnp.mod(jnp.asarray(theta, float), TWO_PI) / h
    i = jnp.clip(jnp.floor(u).astype(int), 0, m - 1)
    x = (u - i)[..., None]
    p0, p1, m0, m1 = v[i], v[i + 1], s[i] * h, s[i + 1] * h
    x2, x3 = x * x, x * x * x
    return (
        (2 * x3 - 3 * x2 + 1) * p0
        + (x3 - 2 * x2 + x) * m0
        + (-2 * x3 + 3 * x2) * p1
        + (x3 - x2) * m1
    )


def periodic_slopes(values, xp=jnp):
    """d values / d theta at the samples of a periodic function sampled uniformly on [0, 2 pi):
    fourth-order central differences, so `hermite` with these slopes is fourth order too."""
    h = TWO_PI / values.shape[0]
    r = lambda k: xp.roll(values, k, axis=0)
    return (r(2) - 8 * r(1) + 8 * r(-1) - r(-2)) / (12 * h)


def linear(values, theta):
    """Periodic linear interpolation of ``values`` (M, n) at ``theta`` (any shape)."""
    m = values.shape[0]
    u = jnp.mod(theta, TWO_PI) / (TWO_PI / m)
    i = jnp.clip(jnp.floor(u).astype(int), 0, m - 1)
    s = (u - i)[..., None]
    return (1 - s) * values[i] + s * values[(i + 1) % m]


def on_host(*xs) -> bool:
    """True where every argument is concrete (no tracer): small host-side evaluations (a few
    cycle states, a PRC value) then run in numpy, not as a dozen separately compiled XLA ops."""
    return not any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(xs))


def host_hermite(values, slopes, theta, **kwargs):
    """`hermite` in numpy on concrete arrays, returned as a jax array."""
    args = (np.asarray(values), np.asarray(slopes), np.asarray(theta, dtype=float))
    out = hermite(*args, xp=np, **kwargs)
    return jax.tree_util.tree_map(device_array, out)


class PhaseJumps(eqx.Module):
    """Where a periodic curve sampled at ``2 pi j / M`` jumps (the iPRC of a hybrid cycle at its
    events), and its one-sided values there: the pieces between jumps are smooth, so an
    interpolant must stop at each jump instead of smearing it across a grid interval.

    Attributes:
        theta: the jump phases (radians in [0, 2 pi)), shape ``(K,)``; NaN marks an unused slot
            (shapes stay static under ``jit`` for a varying number of events).
        before, after: the values just before and just after each jump, ``(K, n)``.
        slope_before, slope_after: ``d/dtheta`` just before and just after, ``(K, n)``.
    """

    theta: Array
    before: Array
    after: Array
    slope_before: Array
    slope_after: Array


@jax.jit
def hermite_jumps(values, slopes, jumps: PhaseJumps, theta):
    """The periodic cubic Hermite interpolant of ``values``/``slopes`` (M, n) at phases
    ``2 pi j / M``, piecewise between the phases of ``jumps``: on the grid interval around
    ``theta`` the left knot is the later of the grid point and the last jump at or before
    ``theta`` (a jump's ``after`` value), the right knot the earlier of the next grid point and
    the first jump after ``theta`` (its ``before`` value), so no interval spans a jump. At a
    jump phase itself it returns the value just after the jump (right-continuous), as the grid
    samples of a hybrid cycle at an event do. ``theta`` may have any shape; taken mod 2 pi."""
    m = values.shape[0]
    h = TWO_PI / m
    th = jnp.mod(jnp.asarray(theta, float), TWO_PI)
    th = jnp.where(th >= TWO_PI, 0.0, th)
    u = th / h
    i = jnp.clip(jnp.floor(u).astype(int), 0, m - 1)
    j = (i + 1) % m
    a = i * h  # the grid interval [a, a + h] holds th
    b = a + h
    # Jumps on [a, b], compared in the interval's own frame (a jump at 0 is 2 pi for the last).
    jt = jumps.theta
    jt_b = jnp.where((i == m - 1)[..., None] & (jt < h / 2), jt + TWO_PI, jt)
    used = jnp.isfinite(jt)
    thx = th[..., None]
    left = used & (jt_b <= thx) & (jt_b >= a[..., None])
    right = used & (jt_b > thx) & (jt_b <= b[..., None])
    tl = jnp.where(left, jt_b, -jnp.inf)
    tr = jnp.where(right, jt_b, jnp.inf)
    kl, kr = jnp.argmax(tl, axis=-1), jnp.argmin(tr, axis=-1)
    has_l, has_r = jnp.any(left, axis=-1), jnp.any(right, axis=-1)
    x0 = jnp.where(has_l, jnp.take_along_axis(tl, kl[..., None], -1)[..., 0], a)
    x1 = jnp.where(has_r, jnp.take_along_axis(tr, kr[..., None], -1)[..., 0], b)
    p0 = jnp.where(has_l[..., None], jumps.after[kl], values[i])
    m0 = jnp.where(has_l[..., None], jumps.slope_after[kl], slopes[i])
    p1 = jnp.where(has_r[..., None], jumps.before[kr], values[j])
    m1 = jnp.where(has_r[..., None], jumps.slope_before[kr], slopes[j])
    w = jnp.maximum(x1 - x0, 0.0)
    s = jnp.where(w > 0, (th - x0) / jnp.where(w > 0, w, 1.0), 0.0)[..., None]
    w = w[..., None]
    s2, s3 = s * s, s * s * s
    return (
        (2 * s3 - 3 * s2 + 1) * p0
        + (s3 - 2 * s2 + s) * (m0 * w)
        + (-2 * s3 + 3 * s2) * p1
        + (s3 - s2) * (m1 * w)
    )
