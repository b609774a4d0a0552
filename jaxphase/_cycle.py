"""Limit cycles by Newton shooting."""

from __future__ import annotations

import abc

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np
import optimistix as optx
from jaxtyping import Array, ArrayLike, Float, Int, PyTree

from ._integrate import solve
from ._interp import TWO_PI, hermite, periodic_slopes
from ._models.base import AbstractOscillator
from ._status import CYCLE_MESSAGES, CycleStatus


class AbstractPhaseCondition(eqx.Module):
    """Where phase zero is on a cycle.

    A phase condition is a scalar function ``g(y)`` of the state whose upward zero crossing
    along the cycle marks phase zero. Newton shooting appends ``g(y0) = 0`` to the periodicity
    equations; the transient is scanned for upward crossings of ``g`` to guess period and ``y0``.
    """

    @abc.abstractmethod
    def g(self, model: AbstractOscillator, y: Float[Array, " n"], args: PyTree) -> Float[Array, ""]:
        """The scalar whose upward zero crossing is phase zero."""

    def height(self, model, y, args) -> Float[Array, ""]:
        """Among several crossings per cycle, the one with the largest height is phase zero."""
        return jnp.zeros(())


class MaximumOf(AbstractPhaseCondition):
    """Phase zero at the (largest) maximum of state component ``index`` on the cycle: the default.

    This is the "peak" convention of XPPAUT's PRC tools and of the paper (Sec. 3.1).
    """

    index: int = eqx.field(static=True, default=0)

    def g(self, model, y, args):
        return -model.vector_field(0.0, y, args)[self.index]

    def height(self, model, y, args):
        return y[self.index]


class Section(AbstractPhaseCondition):
    """Phase zero where the cycle crosses the plane ``normal . y = offset`` with ``normal . F > 0``."""

    normal: Float[Array, " n"] = eqx.field(converter=lambda x: jnp.asarray(x, dtype=float))
    offset: Float[Array, ""] = eqx.field(
        converter=lambda x: jnp.asarray(x, dtype=float), default=0.0
    )

    def g(self, model, y, args):
        return jnp.dot(self.normal, y) - self.offset


class LimitCycle(eqx.Module):
    """A stable limit cycle, sampled on a uniform phase grid.

    Phase ``theta`` is in radians in [0, 2 pi): ``theta = omega t`` along the cycle, with
    ``theta = 0`` at ``y0`` (the point chosen by the phase condition, by default the maximum of
    the first state component).

    Attributes:
        period: ``T``, in the model's time units.
        omega: ``2 pi / T`` (rad per time unit).
        y0: the state at phase zero, shape ``(n,)``.
        theta: the phase grid ``2 pi j / M``, ``j = 0..M-1`` (M = ``num_points``, default 8192).
        states: the cycle at ``theta``, shape ``(M, n)``.
        velocities: the vector field ``F`` at ``states`` (``d state / dt``), shape ``(M, n)``.
        Z: the infinitesimal PRC (gradient of the asymptotic phase) at ``theta``, shape ``(M, n)``,
            in rad per unit state, from the adjoint equation, normalised so ``Z . F = omega``.
        floquet_multipliers: all ``n`` multipliers, sorted by decreasing modulus (the first is the
            trivial one, ~1); not differentiable.
        monodromy: the monodromy matrix ``d phi_T / d y0``.
        status: a `CycleStatus` code (0 = success).
        closure_error: ``|phi_T(y0) - y0|`` after shooting.
        normalisation_error: ``max |Z . F - omega| / omega`` of the adjoint solution before the
            pointwise renormalisation.
    """

    period: Float[Array, ""]
    y0: Float[Array, " n"]
    states: Float[Array, "M n"]
    velocities: Float[Array, "M n"]
    Z: Float[Array, "M n"]
    floquet_multipliers: Array
    monodromy: Float[Array, "n n"]
    status: Int[Array, ""]
    closure_error: Float[Array, ""]
    normalisation_error: Float[Array, ""]

    @property
    def omega(self) -> Float[Array, ""]:
        return TWO_PI / self.period

    @property
    def num_points(self) -> int:
        return self.states.shape[0]

    @property
    def theta(self) -> Float[Array, " M"]:
        return jnp.arange(self.num_points) * (TWO_PI / self.num_points)

    @property
    def floquet_exponents(self) -> Array:
        """``log(multiplier) / T`` (per time unit); the first is ~0."""
        return jnp.log(self.floquet_multipliers.astype(complex)) / self.period

    def state(self, theta: Float[ArrayLike, " *batch"]) -> Float[Array, "*batch n"]:
        """The cycle state at phase ``theta`` (radians, any real value, taken mod 2 pi).

        Fourth-order Hermite interpolation of the samples with exact slopes F / omega: error
        ~1e-14 with the default 8192 samples.
        """
        theta = jnp.asarray(theta, dtype=float)
        return hermite(self.states, self.velocities / self.omega, theta)

    def prc(self, theta: Float[ArrayLike, " *batch"]) -> Float[Array, "*batch n"]:
        """The infinitesimal PRC ``Z(theta)`` (rad per unit state), by periodic cubic Hermite
        interpolation of the adjoint samples with fourth-order difference slopes (error
        O(h^4), h = 2 pi / num_points: ~1e-13 relative on 8192 smooth samples)."""
        return hermite(self.Z, periodic_slopes(self.Z), jnp.asarray(theta, dtype=float))

    def shift(self, dtheta: float) -> LimitCycle:
        """The same cycle with phase zero moved to the current phase ``dtheta``."""
        theta = self.theta + dtheta
        states, vel = hermite(self.states, self.velocities / self.omega, theta, derivatives=1)
        return eqx.tree_at(
            lambda c: (c.y0, c.states, c.velocities, c.Z),
            self,
            (states[0], states, vel * self.omega, self.prc(theta)),
        )

    def __check_init__(self):
        if self.states.ndim != 2:
            raise ValueError(f"states must be (M, n), got shape {self.states.shape}")


def _flow(model, y0, T, args, solver, rtol, atol, max_steps, adjoint):
    return solve(
        model,
        y0,
        0.0,
        T,
        args=args,
        solver=solver,
        rtol=rtol,
        atol=atol,
        adjoint=adjoint,
        max_steps=max_steps,
    ).ys[-1]


def _upward_crossings(ts, gs):
    """Interpolated times of upward zero crossings of the samples ``gs``; NaN elsewhere."""
    g0, g1 = gs[:-1], gs[1:]
    hit = (g0 < 0) & (g1 >= 0)
    frac = jnp.where(hit, -g0 / jnp.where(hit, g1 - g0, 1.0), 0.0)
    return hit, frac


def _initial_guess(model, y0, T_hint, phase_condition, args, solver, max_steps, transient_periods):
    """Run off the transient, then estimate period and phase-zero state from crossings of g."""
    model = jax.lax.stop_gradient(model)
    y = solve(
        model,
        y0,
        0.0,
        transient_periods * T_hint,
        args=args,
        solver=solver,
        rtol=1e-8,
        atol=1e-8,
        max_steps=max_steps,
    ).ys[-1]
    k = 4096
    ts = jnp.linspace(0.0, 4 * T_hint, k)
    ys = solve(
        model,
        y,
        0.0,
        4 * T_hint,
        args=args,
        solver=solver,
        rtol=1e-9,
        atol=1e-9,
        saveat=dfx.SaveAt(ts=ts),
        max_steps=max_steps,
    ).ys
    gs = jax.vmap(lambda yy: phase_condition.g(model, yy, args))(ys)
    hit, frac = _upward_crossings(ts, gs)
    tc = ts[:-1] + frac * (ts[1] - ts[0])
    yc = ys[:-1] + frac[:, None] * (ys[1:] - ys[:-1])
    hc = jax.vmap(lambda yy: phase_condition.height(model, yy, args))(yc)
    scale = jnp.max(jnp.ptp(ys, axis=0))
    # Period: from the last crossing back to the latest earlier crossing closest in state.
    last = jnp.max(jnp.where(hit, jnp.arange(k - 1), -1))
    dist = jnp.where(
        hit & (jnp.arange(k - 1) < last), jnp.linalg.norm(yc - yc[last], axis=1), jnp.inf
    )
    dmin = jnp.min(dist)
    prev = jnp.max(jnp.where(dist <= dmin + 1e-3 * scale, jnp.arange(k - 1), -1))
    period = tc[last] - tc[prev]
    # Phase zero: the highest crossing within the last period.
    in_last = hit & (tc > tc[last] - period + 1e-9 * period)
    best = jnp.argmax(jnp.where(in_last, hc, -jnp.inf))
    oscillating = (prev >= 0) & (last >= 0) & jnp.isfinite(dmin) & (scale > 1e-6) & (period > 0)
    return yc[best], jnp.where(oscillating, period, T_hint), oscillating


def _shoot(
    model,
    z0,
    oscillating,
    phase_condition,
    args,
    solver,
    rtol,
    atol,
    num_points,
    max_steps,
    newton_tol,
):
    """Newton shooting from ``z0 = (y, T)``, then sampling, Floquet multipliers and the iPRC."""
    n = model.n

    def residual(z, model):
        y, T = z[:n], z[n]
        yT = _flow(model, y, T, args, solver, rtol, atol, max_steps, dfx.DirectAdjoint())
        return jnp.concatenate([yT - y, phase_condition.g(model, y, args)[None]])

    sol = optx.root_find(
        residual,
        optx.Newton(rtol=newton_tol, atol=newton_tol, linear_solver=lx.LU()),
        z0,
        args=model,
        max_steps=40,
        throw=False,
    )
    newton_ok = sol.result == optx.RESULTS.successful
    y_star, T = sol.value[:n], sol.value[n]

    flow_y = lambda y: _flow(model, y, T, args, solver, rtol, atol, max_steps, dfx.DirectAdjoint())
    monodromy = jax.jacfwd(flow_y)(y_star)
    closure = jnp.linalg.norm(flow_y(y_star) - y_star)
    mults = jnp.linalg.eigvals(jax.lax.stop_gradient(monodromy))
    mults = mults[jnp.argsort(-jnp.abs(mults))]
    trivial = jnp.argmin(jnp.abs(mults - 1.0))
    others = jnp.where(jnp.arange(n) == trivial, 0.0, jnp.abs(mults))
    stable = jnp.max(others) < 1.0 - 1e-10
    mults = jnp.concatenate(
        [mults[trivial][None], jnp.delete(mults, trivial, assume_unique_indices=True)]
    )
    f0 = model.vector_field(0.0, y_star, args)
    moving = jnp.linalg.norm(f0) > 1e-8 * (1 + jnp.linalg.norm(y_star))

    omega = TWO_PI / T
    theta = jnp.arange(num_points) * (TWO_PI / num_points)
    states = solve(
        model,
        y_star,
        0.0,
        T,
        args=args,
        solver=solver,
        rtol=rtol,
        atol=atol,
        saveat=dfx.SaveAt(ts=theta / omega),
        max_steps=max_steps,
    ).ys
    velocities = jax.vmap(lambda y: model.vector_field(0.0, y, args))(states)

    from ._prc.adjoint import adjoint_prc_samples

    Z, norm_err = adjoint_prc_samples(
        model,
        monodromy,
        T,
        states,
        velocities,
        args=args,
        solver=solver,
        rtol=rtol,
        atol=atol,
        max_steps=max_steps,
    )

    status = jnp.where(
        ~(oscillating & moving),
        CycleStatus.NO_OSCILLATION,
        jnp.where(
            ~newton_ok | ~jnp.isfinite(T) | (T <= 0),
            CycleStatus.NEWTON_FAILED,
            jnp.where(stable, CycleStatus.SUCCESS, CycleStatus.UNSTABLE),
        ),
    )
    return LimitCycle(
        period=T,
        y0=y_star,
        states=states,
        velocities=velocities,
        Z=Z,
        floquet_multipliers=mults,
        monodromy=monodromy,
        status=status,
        closure_error=closure,
        normalisation_error=norm_err,
    )


@eqx.filter_jit
def _find(
    model,
    y0,
    T_hint,
    phase_condition,
    args,
    solver,
    rtol,
    atol,
    num_points,
    max_steps,
    transient_periods,
    newton_tol,
):
    y_guess, T_guess, oscillating = _initial_guess(
        model, y0, T_hint, phase_condition, args, solver, max_steps, transient_periods
    )
    z0 = jnp.concatenate([y_guess, T_guess[None]])
    return _shoot(
        model,
        z0,
        oscillating,
        phase_condition,
        args,
        solver,
        rtol,
        atol,
        num_points,
        max_steps,
        newton_tol,
    )


def find_limit_cycle(
    model: AbstractOscillator,
    y0: Float[ArrayLike, " n"] | None = None,
    *,
    period_guess: float | None = None,
    phase_condition: AbstractPhaseCondition = MaximumOf(0),
    args: PyTree = None,
    solver: dfx.AbstractSolver = dfx.Dopri8(),
    rtol: float = 1e-12,
    atol: float = 1e-12,
    num_points: int = 8192,
    max_steps: int = 200_000,
    transient_periods: float = 20.0,
    newton_tol: float = 1e-10,
    throw: bool = True,
) -> LimitCycle:
    """Find the stable limit cycle of ``model`` by Newton shooting.

    The trajectory from ``y0`` is run for ``transient_periods`` periods (of ``period_guess`` or
    ``model.period_hint``); upward crossings of the phase condition over the next four periods
    give a first period and phase-zero state. Newton's method (optimistix) then solves
    ``phi_T(y) - y = 0, g(y) = 0`` for ``(y, T)``, with the flow's Jacobian by forward-mode
    autodiff through diffrax. The cycle is sampled on a uniform phase grid of ``num_points``
    points, and its Floquet multipliers (eigenvalues of the monodromy matrix) and its
    infinitesimal PRC (adjoint equation) are computed.

    The period, ``y0`` and the samples are differentiable with respect to the model's parameters
    (implicit function theorem through the Newton solve): ``jax.grad(lambda mu:
    find_limit_cycle(VanDerPol(mu)).period)(1.0)`` works.

    Arguments:
        model: the oscillator.
        y0: a state in the cycle's basin (default ``model.default_y0``).
        period_guess: a rough period (default ``model.period_hint``).
        phase_condition: where phase zero is (default `MaximumOf(0)`: the maximum of the first
            state component). `Section` gives a crossing of a plane.
        solver, rtol, atol, max_steps: integration settings (diffrax names) for shooting and
            sampling.
        num_points: number of phase samples of the cycle (>= 16; default 8192).
        newton_tol: Newton's rtol/atol on ``(y, T)``.
        throw: raise on failure (an error naming the cause). With ``throw=False`` inspect
            ``cycle.status`` (a `CycleStatus`).

    Returns:
        A `LimitCycle`.

    Example:
        >>> cycle = jp.find_limit_cycle(jp.VanDerPol(mu=1.0))
        >>> float(cycle.period), abs(complex(cycle.floquet_multipliers[1]))
        (6.663286859323..., 0.000859...)
    """
    from ._forced.base import AbstractForcedOscillator  # lazy: _forced imports this module

    if isinstance(model, AbstractForcedOscillator):  # periodic response to the forcing
        from ._forced.orbit import find_limit_cycle_forced

        return find_limit_cycle_forced(
            model,
            y0,
            period_guess=period_guess,
            args=args,
            solver=solver,
            rtol=rtol,
            atol=atol,
            num_points=num_points,
            max_steps=max_steps,
            transient_periods=transient_periods,
            newton_tol=newton_tol,
            throw=throw,
        )
    if not isinstance(model, AbstractOscillator):
        raise ValueError(
            f"model must be a jaxphase oscillator (AbstractOscillator), got {type(model).__name__}"
        )
    y0 = model.default_y0 if y0 is None else jnp.asarray(y0, dtype=float)
    if y0.shape != (model.n,):
        raise ValueError(
            f"y0 must have shape ({model.n},) for {type(model).__name__}, got {y0.shape}"
        )
    if not isinstance(y0, jax.core.Tracer) and not np.all(np.isfinite(np.asarray(y0))):
        raise ValueError(f"y0 must be finite, got {np.asarray(y0).tolist()}")
    if period_guess is not None and not isinstance(period_guess, jax.core.Tracer):
        if not (np.isfinite(period_guess) and period_guess > 0):
            raise ValueError(f"period_guess must be a positive finite number, got {period_guess}")
    if num_points < 16:
        raise ValueError(f"num_points must be >= 16, got {num_points}")
    if transient_periods < 0:
        raise ValueError(f"transient_periods must be >= 0, got {transient_periods}")
    T_hint = jnp.asarray(model.period_hint if period_guess is None else period_guess, dtype=float)
    cycle = _find(
        model,
        y0,
        T_hint,
        phase_condition,
        args,
        solver,
        rtol,
        atol,
        num_points,
        max_steps,
        transient_periods,
        newton_tol,
    )
    if throw:
        status = cycle.status
        if not isinstance(status, jax.core.Tracer):
            code = int(status)
            if code != CycleStatus.SUCCESS:
                raise RuntimeError(CYCLE_MESSAGES[CycleStatus(code)] + f" (model: {model})")
        else:
            msgs = [""] + [CYCLE_MESSAGES[CycleStatus(i)] for i in (1, 2, 3)]
            cycle = eqx.tree_at(
                lambda c: c.period,
                cycle,
                eqx.branched_error_if(cycle.period, status != 0, status, msgs),
            )
    return cycle
