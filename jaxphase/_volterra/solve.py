"""The implicit product-trapezoid scheme of XPPAUT's Volterra solver, in one `lax.scan`.

On the grid ``t_k = t0 + k h`` (``k = 0..N``) each integral

    I(t) = int_t0^t (t - s)^-q K(t - s) g(t, s, y(s)) ds

is the weighted sum ``I_n = sum_j w_{n,j} K((n-j) h) g(t_n, t_j, y_j)`` with XPPAUT's weights
(volterra2.c: ``alpha1n``, ``alpbetjn``, ``betnn``): the trapezoid rule for ``q = 0`` (``h/2``
at both ends, ``h`` inside), and for ``0 < q < 1`` each cell's exact integral of ``(t - s)^-q``
split equally between its two ends (the weights at lag ``l`` are ``((l+1)^(1-q) - (l-1)^(1-q))
h^(1-q) / (2 (1-q))``). The order is 2 for ``q = 0`` and ``2 - q`` otherwise; the weights sum to
the exact ``int_t0^t (t-s)^-q ds`` at every step. ``quadrature="product-trapezoid"`` uses the
product trapezoid rule instead (the exact integral of ``(t - s)^-q`` times the linear
interpolant of the rest on each cell: order 2 for every ``q``, exact for a linear integrand).

The new point ``y_n`` is implicit: an integral equation ``u = F(t_n, y_n, I_n(y_n))``, and an ODE
by the trapezoid rule ``y_n = y_{n-1} + h/2 (F(t_{n-1}, y_{n-1}, I_{n-1}) + F(t_n, y_n,
I_n(y_n)))``; only the last term of ``I_n`` depends on ``y_n``. It is solved by Newton's method
with the exact Jacobian (``jax.jacfwd``), from ``y_{n-1}``, until the step is below
``tol (1 + |y|)`` (at most ``max_iter`` iterations); a point where that fails is NaN from there
on and the run's ``ok`` is False. The history of the state is preallocated, ``(N + 1, n)``, and
each step evaluates the integrands on all of it (masked beyond the current point): ``O(N^2)``
work, as XPPAUT.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

#: The quadratures: XPPAUT's (order 2 - q) and the piecewise-linear product rule (order 2).
QUADRATURES = ("xppaut", "product-trapezoid")


def weights(mu: float, h: float, num_steps: int, quadrature: str = "xppaut"):
    """The weights for ``(t - s)^-mu`` at step ``h``: ``(first, mid, end)``, ``first[n]`` the
    weight of the point ``t0`` at step ``n``, ``mid[l]`` that of an inner point at lag ``l``,
    ``end`` that of the current point (numpy, ``(N + 1,)``, ``(N + 1,)``, scalar).

    ``"xppaut"``: each cell's exact integral of ``(t - s)^-mu`` split equally between its ends
    (volterra2.c). ``"product-trapezoid"``: the exact integral of ``(t - s)^-mu`` times the
    linear interpolant of the rest on each cell (Linz's product trapezoid rule). Both are the
    trapezoid rule for ``mu = 0``."""
    lag = np.arange(num_steps + 1, dtype=float)
    if mu == 0.0:
        return np.full(num_steps + 1, 0.5 * h), np.full(num_steps + 1, h), 0.5 * h
    a, b = 1.0 - mu, 2.0 - mu
    if quadrature == "xppaut":
        mid = 0.5 * (((lag + 1) * h) ** a - np.abs((lag - 1) * h) ** a) / a
        first = 0.5 * ((lag * h) ** a - np.abs((lag - 1) * h) ** a) / a
        return first, mid, 0.5 * h**a / a

    # the cell at lags [(k-1) h, k h] (k >= 1): w_far to its point at lag k, w_near to lag k-1
    def cell(k):
        lo, hi = np.maximum(k - 1, 0) * h, k * h
        p = (hi**a - lo**a) / a  # int u^-mu du
        q = (hi**b - lo**b) / b  # int u^(1-mu) du
        return (q - lo * p) / h, (hi * p - q) / h

    far, _ = cell(np.maximum(lag, 1))
    _, near_next = cell(lag + 1)
    return far, far + near_next, cell(np.asarray(1.0))[1]


def _newton(resid, y, tol, max_iter):
    """``(y, converged, iterations)`` of Newton's method on ``resid(y) = 0`` from ``y``."""
    jac = jax.jacfwd(resid)

    def cond(c):
        _, it, done = c
        return (~done) & (it < max_iter)

    def body(c):
        y, it, _ = c
        dy = jnp.linalg.solve(jac(y), resid(y))
        y = y - dy
        small = jnp.max(jnp.abs(dy)) <= tol * (1.0 + jnp.max(jnp.abs(y)))
        return y, it + 1, small | ~jnp.all(jnp.isfinite(y))

    y, it, done = lax.while_loop(cond, body, (y, jnp.asarray(0), jnp.asarray(False)))
    return y, done & jnp.all(jnp.isfinite(y)) & jnp.all(jnp.isfinite(resid(y))), it


@eqx.filter_jit
def solve(model, y0, t0, h, num_steps, args, tol, max_iter, quadrature="xppaut"):
    """``(ys (N+1, n), integrals (N+1, m), ok, iterations (N,))`` from ``y0`` at ``t0``.

    ``h``, ``num_steps``, ``tol``, ``max_iter``, ``quadrature`` are static (Python numbers); the integral-equation
    components of ``y0`` are replaced by the solution of ``u = F(t0, y, 0)`` (XPPAUT's start)."""
    h, num_steps = float(h), int(num_steps)
    y0 = jnp.asarray(y0, dtype=float)
    t0 = jnp.asarray(t0, dtype=float)
    is_int = jnp.asarray(model.integral_equations, dtype=bool)
    mus = tuple(float(q) for q in model.singular_exponents)
    m = len(mus)
    w = [weights(q, h, num_steps, quadrature) for q in mus]
    first = jnp.asarray(np.stack([a for a, _, _ in w], axis=1))  # (N+1, m)
    mid = jnp.asarray(np.stack([b for _, b, _ in w], axis=1))  # (N+1, m)
    end = jnp.asarray([c for _, _, c in w])  # (m,)
    lags = h * jnp.arange(num_steps + 1, dtype=float)
    ts = t0 + lags
    factor = jax.vmap(lambda s: jnp.asarray(model.kernel_factor(s, args), dtype=float))(lags)
    factor = jnp.broadcast_to(factor, (num_steps + 1, m))

    def field(t, y, integrals):
        return jnp.asarray(model.volterra_field(t, y, integrals, args), dtype=float)

    def integrand(t, s, ys):
        return jnp.broadcast_to(jnp.asarray(model.integrand(t, s, ys, args), dtype=float), (m,))

    zero = jnp.zeros((m,))
    y_start, ok0, _ = _newton(
        lambda y: jnp.where(is_int, y - field(t0, y, zero), y - y0), y0, tol, max_iter
    )
    y_start = jnp.where(ok0, y_start, jnp.nan)
    hist = jnp.broadcast_to(y_start, (num_steps + 1, y0.shape[0]))
    index = jnp.arange(num_steps + 1)

    def step(carry, n):
        hist, y_prev, k_prev, ok = carry
        t = ts[n]
        g = jax.vmap(integrand, (None, 0, 0))(t, ts, hist)  # (N+1, m)
        lag = jnp.clip(n - index, 0, num_steps)
        wj = jnp.where((index == 0)[:, None], first[n][None, :], mid[lag])
        terms = jnp.where((index < n)[:, None], wj * factor[lag] * g, 0.0)
        partial = jnp.sum(terms, axis=0)

        def integrals(y):
            return partial + end * factor[0] * integrand(t, t, y)

        f_prev = field(ts[n - 1], y_prev, k_prev)

        def resid(y):
            f = field(t, y, integrals(y))
            return jnp.where(is_int, y - f, y - y_prev - 0.5 * h * (f_prev + f))

        y, conv, it = _newton(resid, y_prev, tol, max_iter)
        ok = ok & conv
        y = jnp.where(ok, y, jnp.nan)
        k = integrals(y)
        return (hist.at[n].set(y), y, k, ok), (y, k, it)

    carry = (hist, y_start, zero, ok0)
    (_, _, _, ok), (ys, ks, its) = lax.scan(step, carry, jnp.arange(1, num_steps + 1))
    ys = jnp.concatenate([y_start[None], ys])
    ks = jnp.concatenate([zero[None], ks])
    return ys, ks, ok, its
