"""Periodic cubic Hermite interpolation on a uniform phase grid.

The cycle is sampled at ``theta_j = 2 pi j / M`` with the exact slopes ``d gamma / d theta =
F(gamma) / omega``, so the interpolant is fourth-order accurate: with M = 8192 samples its error
is ~h^4/384 |gamma''''| ~ 1e-15 for the built-in models, far below solver tolerance.
"""

import jax
import jax.numpy as jnp
import numpy as np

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
