"""The direct ("experimental", XPPAUT-style) PRC: kick, then time the following peaks."""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Float

from .._cycle.phase_condition import AbstractPhaseCondition, MaximumOf
from .._interp import TWO_PI
from .base import AbstractPRCMethod, PRCStatus, normalisation_residual

#: Half-width of the dead band around ``g = 0``, relative to ``max |g|`` on the cycle.
_G_BAND = 1e-12


def _at_or_above(g, band):
    """``g >= -band``: the sign test of the crossing scans. A sample where the event function
    is zero to round-off (the cycle's ``y0`` when the event is its phase condition: the
    default) must read as one sign wherever it is used. With the bare ``g < 0`` / ``g >= 0``,
    XLA may evaluate such a sample in two fusions with different rounding (``-1e-18`` as one
    neighbour's ``g1``, ``+1e-18`` as its own ``g``), and the crossing vanished: ``DirectPRC``
    under ``jit`` reported ``NO_EVENT`` at every phase of a cycle whose shooting happened to
    land ``y0`` exactly on the maximum, while eagerly it succeeded."""
    return g >= -band


def _event_band(model, cycle, event, args):
    g = jax.vmap(lambda y: event.g(model, y, args))(cycle.states)
    return _G_BAND * jnp.max(jnp.abs(g))


def _event_phase(model, cycle, event, args):
    """Cycle phase of the event (the upward crossing of ``event.g`` with the largest height),
    and the height threshold that separates it from other crossings (midpoint of the range)."""
    g = jax.vmap(lambda y: event.g(model, y, args))(cycle.states)
    h = jax.vmap(lambda y: event.height(model, y, args))(cycle.states)
    g1 = jnp.roll(g, -1)
    up = _at_or_above(g, _event_band(model, cycle, event, args))
    hit = ~up & jnp.roll(up, -1)
    frac = jnp.where(hit, -g / jnp.where(hit, g1 - g, 1.0), 0.0)
    j = jnp.argmax(jnp.where(hit, h, -jnp.inf))
    theta_e = (j + frac[j]) * (TWO_PI / cycle.num_points)
    thr = 0.5 * (jnp.max(h) + jnp.min(h))
    return theta_e, thr, jnp.any(hit)


def _hermite_t(y0, y1, f0, f1, dt, s):
    """Cubic Hermite interpolant in time on one output interval (s in [0, 1])."""
    s2, s3 = s * s, s * s * s
    return (
        (2 * s3 - 3 * s2 + 1) * y0
        + (s3 - 2 * s2 + s) * dt * f0
        + (-2 * s3 + 3 * s2) * y1
        + (s3 - s2) * dt * f1
    )


class DirectPRC(AbstractPRCMethod):
    """The direct method: a kick of size ``amplitude`` along a state axis at phase ``theta``,
    and the shift of a later peak time, as XPPAUT users (and the paper, Sec. 3.1, Fig. 6b) do.

    For each phase the cycle point ``gamma(theta)`` and the kicked point ``gamma(theta) + A e_i``
    are integrated together (one stacked state, shared adaptive step). The event times (by
    default maxima of state 0, the same "peak" that defines phase zero) are located on the
    saved trajectory by cubic Hermite interpolation and bisection. With ``t_1`` the time of the
    kicked trajectory's ``cycles``-th event after the kick and ``t_0`` the same for the
    unkicked one, the paper's relative period change is ``Delta phi = (T_1 - T_0) / T_0 =
    (t_1 - t_0) / T_0`` and

        ``Z_i(theta) ~ -2 pi Delta phi / A``   (a phase advance shortens the period),

    with an O(A) error from the curvature of the isochrons and a transient error of order
    ``|lambda_2|^cycles`` (the slowest non-trivial Floquet multiplier): ``cycles = 1`` is what
    XPPAUT measures; slow-relaxing oscillators (the paper's Fig. 3) need more.

    The method estimates its own error per phase (``PRC.error_estimate``, rad per unit state):
    the transient left at the counted event, ``max|Z| |lambda_2|^(t/T)`` (``t`` the time from
    the kick to it), plus the O(A) nonlinearity measured from the difference of the +A and -A
    one-sided estimates (a -A kick is always integrated alongside), plus the event-timing error.
    Phases whose estimate exceeds ``prc_rtol * max|Z|`` get `PRCStatus.INACCURATE` (their ``Z``
    is kept). ``cycles="auto"`` picks the fewest cycles that bring the transient below half of
    that from the cycle's multiplier. Measured on the Stuart-Landau cycle
    ``z' = (lambda + i 0.3) z - (1 - 2.5 i)|z|^2 z`` with lambda = 0.02 (multiplier 0.49,
    ``max|Z|`` = 19): ``cycles=3`` is off by up to 4.0 and every phase is INACCURATE (estimates
    2.3-4.5, each above the phase's true error); ``"auto"`` takes 9 cycles, error 0.06.

    Arguments:
        amplitude: the kick size ``A`` (state units; > 0).
        direction: ``None`` (every state axis, so ``Z`` is complete), a state index, or a tuple of
            indices; components not measured are NaN.
        cycles: number of events after the kick to wait (>= 1), or ``"auto"`` (from the
            cycle's slowest non-trivial Floquet multiplier and ``prc_rtol``).
        symmetric: kick by ``+A`` and ``-A`` and take the central difference, which cancels
            the O(A) error (leaving O(A^2)); the default one-sided kick is what XPPAUT does.
        event: the event whose times are measured, an `AbstractPhaseCondition` (default
            ``MaximumOf(0)``, the maxima of the first state, XPPAUT's threshold/peak method).
        samples_per_period: output density on which events are located (Hermite error ~ h^4).
        prc_rtol: the accuracy asked for, relative to ``max |Z|`` over the cycle (default 1e-2):
            phases whose estimated error exceeds it are INACCURATE.

    Example:
        >>> prc = jp.phase_response(model, cycle, method=jp.DirectPRC(amplitude=1e-3, cycles=3))
    """

    amplitude: Float[Array, ""] = eqx.field(
        converter=lambda a: jnp.asarray(a, dtype=float), default=1e-4
    )
    direction: int | tuple[int, ...] | None = eqx.field(static=True, default=None)
    cycles: int | str = eqx.field(static=True, default=1)
    symmetric: bool = eqx.field(static=True, default=False)
    event: AbstractPhaseCondition = MaximumOf(0)
    samples_per_period: int = eqx.field(static=True, default=512)
    solver: dfx.AbstractSolver = dfx.Dopri8()
    rtol: float = eqx.field(static=True, default=1e-11)
    atol: float = eqx.field(static=True, default=1e-11)
    max_steps: int = eqx.field(static=True, default=200_000)
    prc_rtol: float = eqx.field(static=True, default=1e-2)
    exact_slopes: ClassVar[bool] = False

    def __check_init__(self):
        if not isinstance(self.amplitude, jax.core.Tracer):
            a = float(self.amplitude)
            if not (a > 0 and jnp.isfinite(a)):
                raise ValueError(f"amplitude must be a positive number, got {a}")
        if self.cycles != "auto" and not (
            not isinstance(self.cycles, str)
            and int(self.cycles) == self.cycles
            and self.cycles >= 1
        ):
            raise ValueError(f"cycles must be an integer >= 1 or 'auto', got {self.cycles!r}")
        if not (0 < self.prc_rtol < 1):
            raise ValueError(f"prc_rtol must be in (0, 1), got {self.prc_rtol}")
        if self.samples_per_period < 16:
            raise ValueError(f"samples_per_period must be >= 16, got {self.samples_per_period}")

    def resolve(self, model, cycle):
        """``cycles="auto"``: the fewest events after the kick that leave a transient below half
        of ``prc_rtol``: ``|lambda_2|^(k - 3/4) <= prc_rtol / 2`` (the first counted event is at
        least a quarter period after the kick), from the cycle's slowest non-trivial multiplier."""
        if self.cycles != "auto":
            return self
        mults = cycle.floquet_multipliers
        if isinstance(mults, jax.core.Tracer):
            raise ValueError("DirectPRC(cycles='auto') needs a concrete cycle (not under jit)")
        lam = float(np.max(np.abs(np.asarray(mults)[1:])))
        if not lam < 1:
            raise ValueError(f"cycles='auto' needs a stable cycle, got |lambda_2| = {lam:g}")
        k = 1 if lam == 0 else 0.75 + np.log(0.5 * self.prc_rtol) / np.log(lam)
        k = int(min(max(np.ceil(k), 1), 1000))
        return dataclasses.replace(self, cycles=k)

    def _axes(self, n):
        d = self.direction
        axes = tuple(range(n)) if d is None else ((d,) if isinstance(d, int) else tuple(d))
        for i in axes:
            if not (0 <= i < n):
                raise ValueError(f"direction {i} is not a state index (the model has {n} states)")
        if len(set(axes)) != len(axes) or not axes:
            raise ValueError(f"direction must name distinct state indices, got {d}")
        return axes

    def samples(self, model, cycle, theta, args):
        n = model.n
        axes = self._axes(n)
        m = theta.shape[0]
        T, omega = cycle.period, cycle.omega
        base = cycle.state(theta)
        # Three groups of trajectories in one stacked state: the unkicked cycle point, the +A
        # kicks and the -A kicks. The result uses +A (one-sided) or +A and -A (symmetric); the
        # other one-sided difference estimates the O(A) nonlinearity (see `error_estimate`).
        kicks = [base.at[:, i].add(self.amplitude) for i in axes]
        opposite = [base.at[:, i].add(-self.amplitude) for i in axes]
        ys0 = jnp.concatenate([base[None], jnp.stack(kicks), jnp.stack(opposite)]).reshape(-1, n)
        na = len(axes)

        def vf(t, y, _):
            return jax.vmap(model.vector_field, in_axes=(None, 0, None))(t, y, args)

        span = self.cycles + 1.5
        num = int(round(self.samples_per_period * span)) + 1
        ts = jnp.linspace(0.0, span * T, num)
        sol = dfx.diffeqsolve(
            dfx.ODETerm(vf),
            self.solver,
            0.0,
            span * T,
            None,
            ys0,
            saveat=dfx.SaveAt(ts=ts),
            # A max norm, so the shared step is as strict as each member's own would be.
            stepsize_controller=dfx.PIDController(
                rtol=self.rtol, atol=self.atol, norm=optx.max_norm
            ),
            max_steps=self.max_steps,
            throw=False,
        )
        solved = sol.result == dfx.RESULTS.successful
        Y = sol.ys  # (S, B, n)
        g = jax.vmap(jax.vmap(lambda y: self.event.g(model, y, args)))(Y)
        h = jax.vmap(jax.vmap(lambda y: self.event.height(model, y, args)))(Y)
        theta_e, thr, has_event = _event_phase(model, cycle, self.event, args)

        # The event expected `cycles` events after the kick, on the unperturbed cycle.
        t_exp = (jnp.mod(theta_e - theta, TWO_PI) + TWO_PI * (self.cycles - 1)) / omega
        # An event at the kick itself (theta = theta_e) must not be the first one counted.
        t_exp = jnp.where(t_exp < 0.25 * T, t_exp + T, t_exp)
        elapsed = t_exp  # (m,): time from the kick to the counted event
        t_exp = jnp.tile(t_exp, 2 * na + 1)  # (B,)
        dt = ts[1] - ts[0]
        up = _at_or_above(g, _event_band(model, cycle, self.event, args))
        hit = ~up[:-1] & up[1:] & (jnp.maximum(h[:-1], h[1:]) >= thr)  # (S-1, B)
        dist = jnp.abs(ts[:-1, None] - t_exp[None, :])
        dist = jnp.where(hit & (dist < 0.5 * T), dist, jnp.inf)
        j = jnp.argmin(dist, axis=0)  # (B,)
        found = jnp.isfinite(jnp.min(dist, axis=0))
        b = jnp.arange(Y.shape[1])
        y0, y1 = Y[j, b], Y[j + 1, b]
        f0 = jax.vmap(lambda y: model.vector_field(0.0, y, args))(y0)
        f1 = jax.vmap(lambda y: model.vector_field(0.0, y, args))(y1)

        def gs(s):
            y = _hermite_t(y0, y1, f0, f1, dt, s[:, None])
            return jax.vmap(lambda yy: self.event.g(model, yy, args))(y)

        def bisect(bracket, _):
            lo, hi = bracket
            mid = 0.5 * (lo + hi)
            up = gs(mid) >= 0
            return (jnp.where(up, lo, mid), jnp.where(up, mid, hi)), None

        nb = Y.shape[1]
        (lo, hi), _ = jax.lax.scan(bisect, (jnp.zeros(nb), jnp.ones(nb)), None, length=60)
        t_event = ts[j] + 0.5 * (lo + hi) * dt
        t_event = t_event.reshape(2 * na + 1, m)
        found = found.reshape(2 * na + 1, m)
        # The paper's (T1 - T0) / T0 for kicks of +A and -A (a difference of event times).
        z_plus = -TWO_PI * (t_event[1 : na + 1] - t_event[0]) / (T * self.amplitude)
        z_minus = -TWO_PI * (t_event[0] - t_event[na + 1 :]) / (T * self.amplitude)
        zk = 0.5 * (z_plus + z_minus) if self.symmetric else z_plus
        Z = jnp.full((m, n), jnp.nan)
        for r, i in enumerate(axes):
            Z = Z.at[:, i].set(zk[r])
        err = self._error(cycle, elapsed, z_plus, z_minus)
        zmax = jnp.max(jnp.linalg.norm(cycle.Z, axis=1))
        ok_pt = jnp.all(found, axis=0)
        status = jnp.where(
            ~solved,
            PRCStatus.SOLVER_FAILED,
            jnp.where(
                ~(ok_pt & has_event),
                PRCStatus.NO_EVENT,
                jnp.where(err > self.prc_rtol * zmax, PRCStatus.INACCURATE, PRCStatus.SUCCESS),
            ),
        )
        if len(axes) == n:
            residual, _ = normalisation_residual(model, cycle, theta, Z, status == 0, args)
        else:
            residual = jnp.asarray(jnp.nan)
        return Z, status, residual, err

    def _error(self, cycle, elapsed, z_plus, z_minus):
        """The estimated ``max_i |Z_i - Z_i^true|`` per phase (rad per unit state), the sum of

        - the transient: the kick's component off the cycle (~A) decays like
          ``|lambda_2|^(t / T)`` by the counted event, a time ``t`` after the kick, and what is
          left is read as a phase error of up to ``max |Z|`` per unit of it;
        - the nonlinearity: the +A and -A one-sided estimates differ by twice their O(A) term
          (their transient errors are equal to first order and cancel); for ``symmetric=True``
          the O(A^2) term is estimated as that O(A) term squared over ``max |Z|`` (the PRC's
          own scale of variation in state);
        - the timing error: event times to ~``rtol T``, divided by ``A``.
        """
        lam = jnp.max(jnp.abs(cycle.floquet_multipliers[1:]))
        zmax = jnp.max(jnp.linalg.norm(cycle.Z, axis=1))
        transient = zmax * lam ** (elapsed / cycle.period)
        d = 0.5 * jnp.max(jnp.abs(z_plus - z_minus), axis=0)
        nonlinear = d**2 / zmax if self.symmetric else d
        timing = TWO_PI * 10 * self.rtol / self.amplitude
        return transient + nonlinear + timing
