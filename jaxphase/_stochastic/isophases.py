"""Mean-return-time (MRT) isophases of noisy oscillators.

An MRT isophase is a curve from every point of which the mean first return time to the curve
itself, after one global loop, is the same: the mean period ``T_bar`` (Schwabedal & Pikovsky,
PRL 110, 204102 (2013)). Two ways to find one, both on curves written in polar form around a
centre inside the cycle, ``angle = Phi(r)`` (``angle`` measured in the direction of rotation):

- `mrt_isophase`: the Schwabedal–Pikovsky iteration on nodes ``(r_j, Phi_j)``: estimate the
  mean return time ``T_j`` from each node, move nodes that return late forward along the
  rotation by ``kappa * omega_bar * (T_j - T_bar)``, repeat.
- `fit_almost_isophase`: the paper's "almost-isophase": a smooth curve
  ``Phi(r) = phi0 + sum_k a_k P_k(u)`` (Legendre polynomials of order ``1..K`` in the scaled
  radius ``u``) fitted with optax so that the mean return times along it are as uniform as
  possible, with a smoothness penalty; the residual variance against ``K`` is the paper's
  measure of how good an almost-isophase is. Return times are differentiated pathwise (fixed
  noise, crossing times interpolated within the step).
"""

from __future__ import annotations

import math
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, ArrayLike, Float

from .._hostchecks import no_host_checks
from .._models.base import check_param, param
from .._sharding import DevicesLike, resolve_devices
from ._engine import chunk_noise, path_keys, run_engine_on, start_states_jit
from .noise import AbstractNoisyOscillator
from .return_times import _check_dt, _steps
from .schemes import AbstractScheme, SRA1Scheme, check_scheme
from .sections import AbstractSection

_TWO_PI = 2 * math.pi
_DEFAULT_SCHEME = SRA1Scheme()


def _wrap(a):
    return jnp.mod(a + jnp.pi, _TWO_PI) - jnp.pi


class PolarSection(AbstractSection):
    """The curve ``angle = Phi(r)`` around ``centre`` (``Phi`` linear between nodes
    ``(radii, angles)``, constant beyond), crossed in the direction of rotation.

    ``angle = orientation * atan2(y1 - c1, y0 - c0)`` in radians: ``orientation = +1`` for
    counter-clockwise oscillators (Stuart–Landau), ``-1`` for clockwise ones (Van der Pol in the
    ``(x, v)`` plane). ``g`` is the wrapped angle difference in ``[-pi, pi)``; crossings are
    counted by net winding (a new turn of the unwrapped angle), so backward loops near the
    centre are not miscounted as returns.
    """

    winding: ClassVar[bool] = True

    radii: Float[Array, " J"]
    angles: Float[Array, " J"]
    centre: Float[Array, " 2"]
    orientation: float = eqx.field(static=True)
    rearm: Float[Array, ""]
    name: str = eqx.field(static=True)

    def __init__(
        self,
        radii,
        angles,
        *,
        centre=(0.0, 0.0),
        orientation=1.0,
        rearm=math.pi / 2,
        name="isophase",
    ):
        self.radii = param(radii)
        self.angles = jnp.broadcast_to(param(angles), self.radii.shape)
        if self.radii.ndim != 1 or self.radii.shape[0] < 1:
            raise ValueError(f"radii must be a non-empty 1-D array, got shape {self.radii.shape}")
        check_param(
            "radii",
            self.radii,
            lambda v: (v > 0).all() and (np.diff(v) > 0).all(),
            "positive and increasing",
        )
        self.centre = param(centre)
        if orientation not in (1, -1, 1.0, -1.0):
            raise ValueError(f"orientation must be +1 or -1, got {orientation}")
        self.orientation = float(orientation)
        self.rearm = param(rearm)
        self.name = name

    def phi(self, r):
        return jnp.interp(r, self.radii, self.angles)

    def g(self, y):
        d = y[:2] - self.centre
        r = jnp.sqrt(d[0] ** 2 + d[1] ** 2)
        return _wrap(self.orientation * jnp.arctan2(d[1], d[0]) - self.phi(r))

    def is_jump(self, g_old, g_new):
        return jnp.abs(g_new - g_old) > jnp.pi

    def nodes(self) -> Float[Array, "J 2"]:
        """The curve's nodes as states."""
        a = self.orientation * self.angles
        return self.centre + self.radii[:, None] * jnp.stack([jnp.cos(a), jnp.sin(a)], -1)


class MeanReturnTimes(eqx.Module):
    """Mean first return times from points of a section back to it (time units)."""

    mean: Array  # (J,)
    stderr: Array  # (J,)
    returned: Array  # (J,) fraction of paths that returned within t_max


def mean_first_return_times(
    model: AbstractNoisyOscillator,
    section: AbstractSection,
    starts: Float[ArrayLike, "J dim"],
    *,
    key,
    paths_per_point: int = 128,
    dt: float = 0.01,
    t_max: float | None = None,
    scheme: AbstractScheme = _DEFAULT_SCHEME,
    devices: DevicesLike = None,
) -> MeanReturnTimes:
    """Mean time from each start point until the first counted crossing of ``section`` (one
    global loop), over ``paths_per_point`` noisy paths each; paths not back by ``t_max``
    (default 3 periods) are left out and counted in ``returned``; a point with none is NaN.
    ``devices="all"`` shards the paths (bit-for-bit the one-device result)."""
    _check_dt(model, dt)
    check_scheme(model, scheme)
    starts = jnp.asarray(starts, dtype=float)
    J, K = starts.shape[0], int(paths_per_point)
    t_max = 3 * float(model.period_hint) if t_max is None else float(t_max)
    place = resolve_devices(devices)
    total = J * K if place is None else place.round_up(J * K)
    y0 = jnp.repeat(starts, K, axis=0)
    # Padding paths (dropped below) restart from the last point.
    y0 = jnp.concatenate([y0, jnp.broadcast_to(y0[-1], (total - J * K, y0.shape[1]))])
    keys, y = start_states_jit(model, key, y0)
    nc, L = _steps(t_max, dt)
    out = run_engine_on(
        place,
        model,
        (section,),
        scheme,
        y,
        keys,
        jnp.asarray(dt),
        jnp.asarray(0.0),
        jnp.asarray(0.0),
        jnp.asarray(1.0),
        None,
        jnp.asarray(nc),
        L,
        1,
        0,
    )
    first = np.asarray(out.first[: J * K, 0]).reshape(J, K)
    ok = np.isfinite(first) & np.asarray(out.alive[: J * K]).reshape(J, K)
    n = ok.sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(n > 0, np.nansum(np.where(ok, first, 0.0), 1) / n, np.nan)
        var = np.nansum(np.where(ok, (first - mean[:, None]) ** 2, 0.0), 1) / np.maximum(n - 1, 1)
        se = np.where(n > 1, np.sqrt(var / n), np.nan)
    return MeanReturnTimes(
        mean=jnp.asarray(mean), stderr=jnp.asarray(se), returned=jnp.asarray(n / K)
    )


class MRTIsophase(eqx.Module):
    """An MRT isophase ``angle = angles(radii)`` (radians, in the direction of rotation) with
    the mean period ``mean_period`` and the per-node mean return times of the last iteration;
    ``spread`` is the standard deviation of the node means at each iteration."""

    section: PolarSection
    mean_period: Array
    node_times: Array
    node_stderr: Array
    spread: Array


def mrt_isophase(
    model: AbstractNoisyOscillator,
    radii: Float[ArrayLike, " J"],
    angle0: float = 0.0,
    *,
    key,
    centre=(0.0, 0.0),
    orientation: float = 1.0,
    num_iterations: int = 6,
    relaxation: float = 0.8,
    paths_per_point: int = 128,
    dt: float = 0.01,
    t_max: float | None = None,
    devices: DevicesLike = None,
) -> MRTIsophase:
    """The Schwabedal–Pikovsky iteration for the MRT isophase through ``angle0`` (radians) at
    the innermost node, starting from the radial line. Common random numbers across iterations
    (the same key), so that the iteration converges instead of chasing Monte-Carlo noise; the
    remaining error per node is the node's standard error times ``omega_bar``.
    ``devices="all"`` shards each iteration's paths across devices (bit-for-bit results).

    Example:
        >>> iso = jp.mrt_isophase(jp.noisy_stuart_landau(2.0, 1.0, 0.15), jnp.linspace(0.7, 1.3, 7),
        ...                       key=jax.random.key(0))
    """
    if num_iterations < 1:
        raise ValueError(f"num_iterations must be >= 1, got {num_iterations}")
    if not 0 < relaxation <= 1.5:
        raise ValueError(f"relaxation must be in (0, 1.5], got {relaxation}")
    radii = param(radii)
    angles = jnp.full(radii.shape, float(angle0))
    spread = []
    for _ in range(num_iterations):
        sec = PolarSection(radii, angles, centre=centre, orientation=orientation)
        mrt = mean_first_return_times(
            model,
            sec,
            sec.nodes(),
            key=key,
            paths_per_point=paths_per_point,
            dt=dt,
            t_max=t_max,
            devices=devices,
        )
        Tj = np.asarray(mrt.mean)
        if not np.all(np.isfinite(Tj)):
            raise RuntimeError(
                "mrt_isophase: some nodes never returned within t_max; use radii inside the "
                "stochastic basin or a longer t_max"
            )
        Tbar = float(Tj.mean())
        spread.append(float(Tj.std()))
        step = relaxation * (_TWO_PI / Tbar) * (Tj - Tbar)
        angles = angles + jnp.asarray(step - step[0])  # keep the curve through angle0 at r_0
    return MRTIsophase(
        section=sec,
        mean_period=jnp.asarray(Tbar),
        node_times=mrt.mean,
        node_stderr=mrt.stderr,
        spread=jnp.asarray(spread),
    )


def legendre_basis(u, order: int):
    """``P_1(u) .. P_order(u)``, shape ``(..., order)``."""
    if order == 0:
        return jnp.zeros((*jnp.shape(u), 0))
    P = [jnp.ones_like(u), u]
    for k in range(1, order):
        P.append(((2 * k + 1) * u * P[k] - k * P[k - 1]) / (k + 1))
    return jnp.stack(P[1 : order + 1], -1)


class AlmostIsophase(eqx.Module):
    """A fitted smooth almost-isophase ``angle = phi0 + sum_k coef_k P_k(u(r))``, with
    ``u = (2 r - r_min - r_max) / (r_max - r_min)``, and its mean-return-time spread."""

    coef: Array
    phi0: Array
    r_min: float = eqx.field(static=True)
    r_max: float = eqx.field(static=True)
    orientation: float = eqx.field(static=True)
    centre: Array
    residual_std: Array  # std of node mean return times, fresh noise (time units)
    residual_se: Array  # its Monte-Carlo floor: rms standard error of the node means
    mean_period: Array
    loss_history: Array
    #: fraction of fresh-noise first returns shorter than half the mean period: large where
    #: the curve runs nearly along the flow (trajectories re-cross it early); the loss has a
    #: cliff there, so check this before trusting a fit.
    early_fraction: Array | float = math.nan

    def angles(self, r):
        u = (2 * jnp.asarray(r) - self.r_min - self.r_max) / (self.r_max - self.r_min)
        return self.phi0 + legendre_basis(u, self.coef.shape[0]) @ self.coef

    def section(self, radii) -> PolarSection:
        return PolarSection(
            radii, self.angles(radii), centre=self.centre, orientation=self.orientation
        )


def _first_return_diff(model, scheme, y0, dW, H, dt, section):
    """Differentiable first return times (pathwise, fixed noise): y0 (P, n_ext)."""
    dim = model.dim
    g0 = jax.vmap(section.g)(y0[:, :dim])

    def step(c, xs):
        y, g, wind, found, tf = c
        i, w, h = xs
        t = i * dt
        y1 = scheme.step(model, t, y, dt, w, h, None)
        g1 = jax.vmap(section.g)(y1[:, :dim])
        smooth = jnp.abs(g1 - g) <= jnp.pi
        up = (g < 0) & (g1 >= 0) & smooth
        wind = wind + up - ((g >= 0) & (g1 < 0) & smooth)
        cross = up & (wind > 0) & ~found  # first passage of one net turn
        s = jnp.where(cross, g / jnp.where(cross, g - g1, 1.0), 0.0)
        tf = jnp.where(cross, t + s * dt, tf)
        return (y1, g1, wind, found | cross, tf), None

    P = y0.shape[0]
    c0 = (y0, g0, jnp.zeros(P, jnp.int32), jnp.zeros(P, bool), jnp.zeros(P))
    (_, _, _, found, tf), _ = jax.lax.scan(step, c0, (jnp.arange(dW.shape[0]), dW, H))
    return tf, found


def fit_almost_isophase(
    model: AbstractNoisyOscillator,
    r_min: float,
    r_max: float,
    *,
    order: int = 2,
    phi0: float = 0.0,
    key,
    centre=(0.0, 0.0),
    orientation: float = 1.0,
    num_points: int = 12,
    paths_per_point: int = 48,
    num_steps: int = 60,
    learning_rate: float = 0.03,
    smoothness: float = 1e-4,
    dt: float = 0.01,
    t_max: float | None = None,
    scheme: AbstractScheme = _DEFAULT_SCHEME,
) -> AlmostIsophase:
    """Fit a smooth almost-isophase of Legendre order ``order`` with optax (Adam).

    Loss: ``Var_j(T_j) (2 pi / T_bar)**2 + smoothness * sum_k (k (k + 1))**2 coef_k**2`` over
    ``num_points`` nodes in ``[r_min, r_max]``, ``T_j`` the mean first return time from node
    ``j`` over ``paths_per_point`` paths (fixed noise during the fit: common random numbers).
    The reported ``residual_std`` is re-measured with fresh noise and 4x the paths, together
    with its Monte-Carlo floor ``residual_se``: an order is good enough when the two are close.

    Example:
        >>> fit = jp.fit_almost_isophase(jp.noisy_stuart_landau(2.0, 1.0, 0.15), 0.7, 1.3,
        ...                              order=2, key=jax.random.key(0))
    """
    if not (isinstance(order, int) and order >= 0):
        raise ValueError(f"order must be an int >= 0, got {order!r}")
    if not 0 < r_min < r_max:
        raise ValueError(f"need 0 < r_min < r_max, got {r_min}, {r_max}")
    _check_dt(model, dt)
    check_scheme(model, scheme)
    t_max = 2.5 * float(model.period_hint) if t_max is None else float(t_max)
    N = int(math.ceil(t_max / dt))
    radii = jnp.linspace(r_min, r_max, num_points)
    J, K = num_points, paths_per_point
    k_fit, k_eval = jax.random.split(key)

    def setup(k, K):
        keys = path_keys(k, J * K)
        dW, H = chunk_noise(keys, 0, N, model.noise_dim, dt)
        init = jax.vmap(lambda kk: jax.random.fold_in(kk, 2**31 - 1))(keys)
        lam_keys = init
        return dW, H, lam_keys

    def node_times(coef, dW, H, lam_keys, K):
        fit = AlmostIsophase(
            coef,
            jnp.asarray(phi0),
            r_min,
            r_max,
            orientation,
            param(centre),
            jnp.nan,
            jnp.nan,
            jnp.nan,
            jnp.zeros(0),
        )
        sec = fit.section(radii)
        starts = jnp.repeat(sec.nodes(), K, axis=0)
        y0 = jax.vmap(model.initial_state)(lam_keys, starts)
        tf, found = _first_return_diff(model, scheme, y0, dW, H, dt, sec)
        tf, found = tf.reshape(J, K), found.reshape(J, K)
        n = jnp.maximum(found.sum(1), 1)
        Tj = jnp.sum(jnp.where(found, tf, 0.0), 1) / n
        var = jnp.sum(jnp.where(found, (tf - Tj[:, None]) ** 2, 0.0), 1) / jnp.maximum(n - 1, 1)
        early = jnp.sum(found & (tf < 0.5 * jnp.mean(Tj))) / jnp.maximum(found.sum(), 1)
        return Tj, jnp.sqrt(var / n), found.mean(), early

    kk = jnp.arange(1, order + 1, dtype=float)
    penalty_w = (kk * (kk + 1)) ** 2

    @eqx.filter_jit
    @no_host_checks
    def loss_fn(coef, dW, H, lam_keys):
        Tj, _, _, _ = node_times(coef, dW, H, lam_keys, K)
        Tbar = Tj.mean()
        # the spread as a phase lag (rad^2), so that ``smoothness`` is in rad^2 too
        return jnp.var(Tj) * (_TWO_PI / Tbar) ** 2 + smoothness * jnp.sum(penalty_w * coef**2)

    opt = optax.adam(learning_rate)
    coef = jnp.zeros(order)
    state = opt.init(coef)
    dW, H, lam_keys = setup(k_fit, K)

    @eqx.filter_jit
    @no_host_checks
    def update(coef, state):
        loss, grad = jax.value_and_grad(loss_fn)(coef, dW, H, lam_keys)
        upd, state = opt.update(grad, state)
        return optax.apply_updates(coef, upd), state, loss

    history = []
    for _ in range(num_steps if order > 0 else 0):
        coef, state, loss = update(coef, state)
        history.append(float(loss))
    dW2, H2, lam2 = setup(k_eval, 4 * K)
    Tj, se, frac, early = eqx.filter_jit(node_times)(coef, dW2, H2, lam2, 4 * K)
    if float(frac) < 0.99:
        raise RuntimeError(
            f"fit_almost_isophase: only {float(frac):.1%} of paths returned within t_max; use a "
            "longer t_max or radii inside the stochastic basin"
        )
    return AlmostIsophase(
        coef,
        jnp.asarray(phi0),
        float(r_min),
        float(r_max),
        float(orientation),
        param(centre),
        jnp.std(Tj),
        jnp.sqrt(jnp.mean(se**2)),
        jnp.mean(Tj),
        jnp.asarray(history),
        early,
    )


def protophase(crossing_times: Float[ArrayLike, " K"], t: Float[ArrayLike, " *T"]) -> Array:
    """The protophase of a trajectory from the times of its successive crossings of a section:
    ``2 pi (k + (t - t_k) / (t_{k+1} - t_k))`` for ``t_k <= t < t_{k+1}`` (radians, unwrapped,
    zero at the first crossing; NaN outside ``[t_0, t_K]``). Pass the absolute crossing times,
    e.g. ``ReturnTimes.crossing_times(section, path)``."""
    tc = jnp.asarray(crossing_times, dtype=float)
    tc = tc[jnp.isfinite(tc)] if not isinstance(tc, jax.core.Tracer) else tc
    t = jnp.asarray(t, dtype=float)
    k = jnp.clip(jnp.searchsorted(tc, t, side="right") - 1, 0, tc.shape[0] - 2)
    frac = (t - tc[k]) / (tc[k + 1] - tc[k])
    inside = (t >= tc[0]) & (t <= tc[-1])
    return jnp.where(inside, _TWO_PI * (k + frac), jnp.nan)


def section_phase(
    model: AbstractNoisyOscillator,
    section: AbstractSection,
    y0s: Float[ArrayLike, "J dim"],
    mean_period: float,
    *,
    key,
    paths_per_point: int = 256,
    dt: float = 0.01,
    t_max: float | None = None,
) -> tuple[Array, Array]:
    """The phase of initial conditions relative to an (MRT) isophase ``section``:
    ``Theta(y0) = -2 pi E[tau_1(y0)] / T_bar  (mod 2 pi)``, with ``tau_1`` the first counted
    passage through the section and ``T_bar = mean_period``; phase zero on the section, growing
    with the rotation. This is the paper's "phase from the isophase reached after an elapsed
    time" in expectation: for an MRT isophase, the isophase a trajectory is on advances by
    ``2 pi / T_bar`` per unit time on average. Returns ``(phase, stderr)`` in radians.

    For the isotropic noisy Stuart–Landau oscillator with ``c = 0`` and a radial section this
    is exactly the polar angle (optional stopping of the martingale ``phi - omega t``); the tests
    check that.
    """
    if not (mean_period > 0 and math.isfinite(mean_period)):
        raise ValueError(f"mean_period must be > 0, got {mean_period}")
    mrt = mean_first_return_times(
        model, section, y0s, key=key, paths_per_point=paths_per_point, dt=dt, t_max=t_max
    )
    w = _TWO_PI / mean_period
    return jnp.mod(-w * mrt.mean, _TWO_PI), w * mrt.stderr
