"""Asymptotic phase of whole batches of initial conditions."""

from __future__ import annotations

import math

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, ArrayLike, Float, Int, PyTree

from ._cycle import LimitCycle
from ._interp import TWO_PI, hermite
from ._models.base import AbstractOscillator
from ._sharding import DevicesLike, put_batch, resolve_devices
from ._status import PhaseStatus

_RUNNING = -1


class AsymptoticPhase(eqx.Module):
    """Asymptotic phases of a batch of initial conditions.

    Attributes:
        phase: radians in [0, 2 pi) (phase zero is the cycle's ``y0``; the phase of the cycle
            point reached at time ``t`` from phase zero is ``omega t``); NaN where ``status`` is
            not ``CONVERGED``.
        status: a `PhaseStatus` code per point.
        error: the estimated phase error (rad) of converged points.
        time: integration time each point needed (model time units).
        distance: distance to the cycle at that time.
    """

    phase: Float[Array, " *batch"]
    status: Int[Array, " *batch"]
    error: Float[Array, " *batch"]
    time: Float[Array, " *batch"]
    distance: Float[Array, " *batch"]

    @property
    def converged(self) -> Array:
        return self.status == PhaseStatus.CONVERGED

    def summary(self) -> dict[str, int]:
        return PhaseStatus.summary(self.status)


def project_to_cycle(
    cycle: LimitCycle, y: Float[Array, "N n"], coarse: int = 512, newton_steps: int = 4
):
    """Nearest cycle phase of each ``y`` (brute force on ``coarse`` samples, then Newton on the
    Hermite interpolant). Returns ``(theta, distance)``."""
    m = cycle.num_points
    stride = max(1, m // coarse)
    sub = cycle.states[::stride]
    d2 = jnp.sum(y**2, 1)[:, None] - 2 * y @ sub.T + jnp.sum(sub**2, 1)[None, :]
    theta = jnp.argmin(d2, axis=1) * (stride * TWO_PI / m)
    slopes = cycle.velocities / cycle.omega
    h = stride * TWO_PI / m

    def newton(theta, _):
        g, g1, g2 = hermite(cycle.states, slopes, theta, derivatives=2)
        r = g - y
        f = jnp.sum(r * g1, 1)
        fp = jnp.sum(g1 * g1, 1) + jnp.sum(r * g2, 1)
        step = jnp.where(fp > 0, f / jnp.where(fp > 0, fp, 1.0), 0.0)
        return theta - jnp.clip(step, -h, h), None

    theta, _ = jax.lax.scan(newton, theta, None, length=newton_steps)
    g = hermite(cycle.states, slopes, theta)
    return jnp.mod(theta, TWO_PI), jnp.linalg.norm(y - g, axis=1)


def phase_estimate(cycle: LimitCycle, y: Float[Array, "N n"]):
    """Phase of states near the cycle by the linear isochron: ``theta* + Z(theta*) . (y -
    gamma(theta*))`` at the nearest cycle point ``theta*``. Error O(distance^2)."""
    theta, dist = project_to_cycle(cycle, y)
    g = hermite(cycle.states, cycle.velocities / cycle.omega, theta)
    z = cycle.prc(theta)
    return theta + jnp.sum(z * (y - g), 1), dist


class _Carry(eqx.Module):
    y: Array
    t: Array
    est: Array
    dist: Array
    status: Array
    phase: Array
    error: Array
    tconv: Array
    rounds: Array


def _wrap(x):
    return jnp.mod(x + jnp.pi, TWO_PI) - jnp.pi


@eqx.filter_jit
def _advance(
    model,
    cycle,
    carry: _Carry,
    args,
    solver,
    rtol,
    atol,
    max_steps,
    phase_tol,
    max_rounds,
    escape_radius,
    stop_fraction,
):
    """Integrate the whole batch as one stacked state, one period per round, until every point
    has a status or ``max_rounds`` rounds are done (or only ``stop_fraction`` still runs)."""
    T, omega = cycle.period, cycle.omega
    scale = jnp.max(jnp.abs(cycle.states))
    # A trajectory this much faster than anything on the cycle is running away (possibly to a
    # finite-time blow-up that would stall the shared step size for the whole batch).
    escape_speed = 1e3 * jnp.max(jnp.linalg.norm(cycle.velocities, axis=1))
    n_total = carry.y.shape[0]
    fields = lambda t, y: jax.vmap(model.vector_field, in_axes=(None, 0, None))(t, y, args)

    def escaping(y, f):
        return (jnp.sum(y**2, 1) >= escape_radius**2) | (jnp.sum(f**2, 1) >= escape_speed**2)

    def vf(t, y, active):
        # Frozen points (done, or escaping) get a zero vector field: they stop constraining the
        # shared step size and cannot overflow.
        f = fields(t, y)
        return jnp.where((active & ~escaping(y, f))[:, None], f, 0.0)

    term = dfx.ODETerm(vf)
    controller = dfx.PIDController(rtol=rtol, atol=atol, norm=optx.max_norm)

    def cond(c: _Carry):
        running = jnp.sum(c.status == _RUNNING)
        return (running > stop_fraction * n_total) & (running > 0) & (c.rounds < max_rounds)

    def body(c: _Carry):
        active = c.status == _RUNNING
        sol = dfx.diffeqsolve(
            term,
            solver,
            c.t,
            c.t + T,
            T / 64,
            c.y,
            args=active,
            stepsize_controller=controller,
            max_steps=max_steps,
            throw=False,
        )
        failed = sol.result != dfx.RESULTS.successful
        y = jnp.where(failed, c.y, sol.ys[-1])
        t = c.t + T
        finite = jnp.all(jnp.isfinite(y), axis=1)
        y = jnp.where(finite[:, None], y, c.y)
        theta, dist = phase_estimate(cycle, y)
        est = jnp.mod(theta - omega * t, TWO_PI)
        diff = jnp.abs(_wrap(est - c.est))
        ratio = jnp.where(c.dist > 0, (dist / jnp.where(c.dist > 0, c.dist, 1.0)) ** 2, 0.0)
        ratio = jnp.clip(ratio, 0.0, 0.99)
        err = diff * ratio / (1 - ratio)
        # The error model err_k ~ C d_k^2 is only trusted once successive estimates agree well.
        # On the cycle to solver accuracy (distance no longer shrinks), the linear estimate is
        # exact to O(d^2) ~ 1e-16 and only integration noise is left.
        on_cycle = dist < 1e-8 * scale
        conv = active & ((err < phase_tol) | on_cycle) & (diff < 1e-3) & (c.rounds >= 1)
        escaped = active & (~finite | escaping(y, fields(t, y)))
        # A point that did not move over a whole period, away from the cycle, sits on an
        # equilibrium (near an unstable one it would have moved by a factor ~exp(lambda T)).
        moved = jnp.max(jnp.abs(y - c.y), axis=1)
        at_rest = active & (moved <= 1e-13 * scale) & (dist > 1e-3 * scale) & ~failed
        status = c.status
        status = jnp.where(conv, PhaseStatus.CONVERGED, status)
        status = jnp.where(escaped, PhaseStatus.DIVERGED, status)
        status = jnp.where(at_rest & (status == _RUNNING), PhaseStatus.EQUILIBRIUM, status)
        status = jnp.where(failed & (status == _RUNNING), PhaseStatus.SOLVER_FAILED, status)
        done_now = active & (status != _RUNNING)
        return _Carry(
            y=y,
            t=t,
            est=jnp.where(active, est, c.est),
            dist=jnp.where(active, dist, c.dist),
            status=status,
            phase=jnp.where(conv, est, c.phase),
            error=jnp.where(conv, err, c.error),
            tconv=jnp.where(done_now, t, c.tconv),
            rounds=c.rounds + 1,
        )

    return jax.lax.while_loop(cond, body, carry)


def _next_bucket(k: int) -> int:
    return max(64, 1 << math.ceil(math.log2(max(k, 1))))


def asymptotic_phase(
    model: AbstractOscillator,
    cycle: LimitCycle,
    y0s: Float[ArrayLike, "*batch n"],
    *,
    args: PyTree = None,
    solver: dfx.AbstractSolver = dfx.Dopri8(),
    rtol: float = 1e-9,
    atol: float = 1e-9,
    phase_tol: float = 1e-9,
    max_periods: int = 60,
    escape_radius: float | None = None,
    max_steps: int = 100_000,
    devices: DevicesLike = None,
) -> AsymptoticPhase:
    """The asymptotic phase of every initial condition in ``y0s``.

    ``theta(y0)`` is the phase of the cycle point whose trajectory the trajectory from ``y0``
    approaches: ``|phi_t(y0) - gamma((theta(y0) + omega t) / omega)| -> 0``. Phase is in radians
    in [0, 2 pi), zero at ``cycle.y0``.

    Method: the whole batch is integrated as one stacked state with a shared adaptive step
    (diffrax, max-norm error control), one period per round. After each round the state is
    projected onto the cycle (nearest point, refined by Newton on the cycle interpolant) and its
    phase is corrected along the linear isochron, ``theta* + Z(theta*) . (y - gamma(theta*))``,
    whose error is O(distance^2) and so falls by the squared Floquet multiplier every period.
    A point converges when successive estimates agree and the geometric tail of their
    differences is below ``phase_tol``. Stragglers (e.g. near the phaseless equilibrium) are
    moved to a smaller batch so they do not hold up the rest.

    Accuracy: with the defaults (Dopri8, rtol = atol = 1e-9, phase_tol = 1e-9) phases agree
    with the Stuart–Landau closed form to ~2e-10 rad and with a 1e-12 reference to ~2e-9 rad
    on Van der Pol (tests/test_phase.py states the test tolerances).

    Arguments:
        model, cycle: the oscillator and its `LimitCycle`.
        y0s: initial conditions, shape ``(..., n)``; NaN/inf rows get status ``INVALID_INPUT``.
        phase_tol: target phase error (rad).
        max_periods: time limit, in periods; later points get ``MAX_TIME``.
        escape_radius: trajectories leaving this ball are ``DIVERGED`` (default 1e3 times the
            cycle's size), as are those moving 1e3 times faster than the fastest cycle point.
        solver, rtol, atol, max_steps: integration settings (per round of one period).
        devices: ``"all"`` (every device of this process, `jax.local_devices()`) or a list of
            devices to shard the batch across (``jax.sharding``: each device integrates its
            slice; the shared step size and the stopping test are reduced across devices, so
            the step sequence is that of one device and results agree to round-off, ~1e-15).
            ``None`` (default): one device. Across hosts, see `isochron_map`'s ``processes``
            and ``docs/scaling.md``.

    Returns:
        An `AsymptoticPhase` with the batch shape of ``y0s``.

    Example:
        >>> model = jp.VanDerPol(); cycle = jp.find_limit_cycle(model)
        >>> res = jp.asymptotic_phase(model, cycle, jnp.array([[0.0, 0.5], [1.0, 0.75]]))
        >>> res.phase, res.status   # radians, PhaseStatus codes
    """
    from ._forced.base import AbstractForcedOscillator  # lazy: _forced imports this module

    if isinstance(model, AbstractForcedOscillator):  # phase relative to the forcing
        from ._forced.phase import forced_asymptotic_phase

        return forced_asymptotic_phase(
            model,
            cycle,
            y0s,
            args=args,
            solver=solver,
            rtol=rtol,
            atol=atol,
            max_periods=max_periods,
            escape_radius=escape_radius,
            max_steps=max_steps,
            devices=devices,
        )
    y0s = np.asarray(y0s, dtype=float)
    if y0s.ndim == 0 or y0s.shape[-1] != model.n:
        raise ValueError(
            f"y0s must have shape (..., {model.n}) for {type(model).__name__}, got {y0s.shape}"
        )
    if cycle.states.shape[1] != model.n:
        raise ValueError(f"cycle has {cycle.states.shape[1]} states but the model has {model.n}")
    if int(cycle.status) != 0:
        raise ValueError(
            f"cycle.status is {int(cycle.status)} (not SUCCESS): no stable cycle to phase against"
        )
    for name, v in (("rtol", rtol), ("atol", atol), ("phase_tol", phase_tol)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive number, got {v}")
    if not (int(max_periods) == max_periods and max_periods >= 2):
        raise ValueError(f"max_periods must be an integer >= 2, got {max_periods}")
    batch = y0s.shape[:-1]
    flat = y0s.reshape(-1, model.n)
    n = flat.shape[0]
    scale = float(np.max(np.abs(np.asarray(cycle.states))))
    if escape_radius is None:
        escape_radius = 1e3 * (1.0 + scale)
    elif not (escape_radius > 0):
        raise ValueError(f"escape_radius must be > 0, got {escape_radius}")
    if n == 0:
        z = np.zeros(batch)
        return AsymptoticPhase(
            jnp.asarray(z),
            jnp.asarray(z, dtype=int),
            jnp.asarray(z),
            jnp.asarray(z),
            jnp.asarray(z),
        )
    bad = ~np.all(np.isfinite(flat), axis=1)
    # A NaN row would make the shared step size collapse for everyone: swap in a harmless state.
    flat = np.where(bad[:, None], np.asarray(cycle.y0), flat)
    # Pad to a bucket size (with on-cycle states, which converge at once) so that batches of
    # nearby sizes share one compilation.
    # (powers of two up to 4096, then multiples of 1024: at most 2.5 % padding for big batches).
    size = -(-n // 1024) * 1024 if n > 4096 else _next_bucket(n)
    place = resolve_devices(devices)
    if place is not None:
        size = place.round_up(size)
    flat = np.concatenate([flat, np.broadcast_to(np.asarray(cycle.y0), (size - n, model.n))])
    bad = np.concatenate([bad, np.zeros(size - n, bool)])
    settings = dict(
        args=args,
        solver=solver,
        rtol=rtol,
        atol=atol,
        max_steps=max_steps,
        # Traced, not static: a new radius (it depends on the cycle) must not recompile.
        phase_tol=jnp.asarray(phase_tol, dtype=float),
        escape_radius=jnp.asarray(escape_radius, dtype=float),
    )

    def start(y, status):
        m = y.shape[0]
        nan = jnp.full(m, jnp.nan)
        return put_batch(
            _Carry(
                y=jnp.asarray(y),
                t=jnp.zeros(()),
                est=nan,
                dist=nan,
                status=jnp.asarray(status),
                phase=nan,
                error=nan,
                tconv=jnp.zeros(m),
                rounds=jnp.zeros((), dtype=int),
            ),
            place,
        )

    status0 = np.where(bad, int(PhaseStatus.INVALID_INPUT), _RUNNING)
    carry = _advance(
        model,
        cycle,
        start(flat, status0),
        max_rounds=int(max_periods),
        stop_fraction=0.01 if size >= 1024 else 0.0,
        **settings,
    )
    out = {k: np.array(getattr(carry, k)) for k in ("status", "phase", "error", "tconv", "dist")}
    rounds = int(carry.rounds)
    idx = np.nonzero(out["status"] == _RUNNING)[0]
    if idx.size and rounds < max_periods:
        # Stragglers: continue from where they are, in a batch padded to a power of two.
        m = _next_bucket(idx.size)
        if place is not None:
            m = place.round_up(m)
        pad = np.concatenate([idx, np.full(m - idx.size, idx[0])])
        st = np.where(np.arange(m) < idx.size, _RUNNING, int(PhaseStatus.CONVERGED))
        sub = _Carry(
            y=carry.y[pad],
            t=carry.t,
            est=carry.est[pad],
            dist=carry.dist[pad],
            status=jnp.asarray(st),
            phase=carry.phase[pad],
            error=carry.error[pad],
            tconv=carry.tconv[pad],
            rounds=carry.rounds,
        )
        sub = put_batch(sub, place)
        sub = _advance(
            model, cycle, sub, max_rounds=int(max_periods), stop_fraction=0.0, **settings
        )
        for k in out:
            out[k][idx] = np.asarray(getattr(sub, k))[: idx.size]
    out = {k: v[:n] for k, v in out.items()}
    still = out["status"] == _RUNNING
    out["status"][still] = int(PhaseStatus.MAX_TIME)
    out["tconv"][still] = max_periods * float(cycle.period)
    ok = out["status"] == PhaseStatus.CONVERGED
    phase = np.where(ok, out["phase"], np.nan)
    # mod can round 2 pi - tiny up to exactly 2 pi.
    phase = np.where(phase >= 2 * np.pi, 0.0, phase)
    return AsymptoticPhase(
        phase=jnp.asarray(phase.reshape(batch)),
        status=jnp.asarray(out["status"].reshape(batch)),
        error=jnp.asarray(np.where(ok, out["error"], np.nan).reshape(batch)),
        time=jnp.asarray(out["tconv"].reshape(batch)),
        distance=jnp.asarray(out["dist"].reshape(batch)),
    )
