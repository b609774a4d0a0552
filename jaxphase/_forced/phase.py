"""Phase of forced responses relative to the forcing."""

from __future__ import annotations

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int, PyTree

from .._aot import exported_jit
from .._cycle.result import LimitCycle
from .._hostchecks import no_host_checks
from .._interp import TWO_PI, hermite
from .._phase import AsymptoticPhase
from .._sharding import DevicesLike, put_batch, resolve_devices
from .._status import PhaseStatus
from .integrate import OK, piecewise_solve
from .orbit import ForcedPeriodicOrbit

_RUNNING = -1
#: Consecutive forcing periods a trajectory must stay within the capture radius of one copy.
_CAPTURE_ROUNDS = 3
#: The largest period multiple handled (find_periodic_orbit's default max_multiple).
_MAX_COPIES = 8


def _multiple(model, cycle) -> int:
    m = float(cycle.period) / float(model.forcing_period)
    k = int(round(m))
    if k < 1 or abs(m - k) > 1e-9 * max(1.0, m):
        raise ValueError(
            f"cycle.period ({float(cycle.period)}) is not a multiple of the forcing period "
            f"({float(model.forcing_period)}): this cycle is not a response of this model"
        )
    return k


@eqx.filter_jit
@no_host_checks
def _rounds(model, cycle, y, status, t0, m, max_rounds, capture, escape_radius, settings):
    T_f = model.forcing_period
    # m is traced (one compile for every period multiple): pad the copies to _MAX_COPIES and
    # push the unused ones out of reach.
    idx = jnp.arange(_MAX_COPIES)
    copies = idx * (TWO_PI / m)
    unused = idx >= m
    n_pts = y.shape[0]

    def cond(c):
        return jnp.any(c["status"] == _RUNNING) & (c["k"] < max_rounds)

    def body(c):
        active = c["status"] == _RUNNING
        ts = t0 + c["k"] * T_f
        sol = jax.vmap(lambda yy: piecewise_solve(model, yy, ts, ts + T_f, **settings))(c["y"])
        failed = active & (sol.status != OK)
        y = jnp.where((active & ~failed)[:, None], sol.y, c["y"])
        finite = jnp.all(jnp.isfinite(y), axis=1)
        y = jnp.where(finite[:, None], y, c["y"])
        t = ts + T_f
        ref = cycle.state(cycle.omega * (t - t0) + copies)  # (m, n): the m copies at time t
        d = jnp.where(unused[None, :], jnp.inf, jnp.linalg.norm(y[:, None, :] - ref[None], axis=2))
        j = jnp.argmin(d, axis=1)
        dmin = jnp.min(d, axis=1)
        inside = dmin < capture
        count = jnp.where(inside & (j == c["j"]), c["count"] + 1, jnp.where(inside, 1, 0))
        conv = active & (count >= _CAPTURE_ROUNDS)
        escaped = active & (~finite | (jnp.sum(y**2, 1) >= escape_radius**2))
        st = c["status"]
        st = jnp.where(conv, PhaseStatus.CONVERGED, st)
        st = jnp.where(escaped & (st == _RUNNING), PhaseStatus.DIVERGED, st)
        st = jnp.where(failed & (st == _RUNNING), PhaseStatus.SOLVER_FAILED, st)
        done = active & (st != _RUNNING)
        return dict(
            y=y,
            k=c["k"] + 1,
            status=st,
            j=jnp.where(active, j, c["j"]),
            count=jnp.where(active, count, c["count"]),
            dist=jnp.where(active, dmin, c["dist"]),
            tconv=jnp.where(done, t - t0, c["tconv"]),
        )

    c0 = dict(
        y=y,
        k=jnp.zeros((), dtype=int),
        status=status,
        j=jnp.zeros(n_pts, dtype=int),
        count=jnp.zeros(n_pts, dtype=int),
        dist=jnp.full(n_pts, jnp.nan),
        tconv=jnp.zeros(n_pts),
    )
    return jax.lax.while_loop(cond, body, c0)


def forced_phase(
    model,  # an AbstractForcedOscillator
    cycle: LimitCycle | ForcedPeriodicOrbit,
    y0s: Float[ArrayLike, "*batch n"],
    *,
    t0: float = 0.0,
    args: PyTree = None,
    solver: dfx.AbstractSolver = dfx.Dopri8(),
    rtol: float = 1e-9,
    atol: float = 1e-9,
    max_periods: int = 60,
    escape_radius: float | None = None,
    capture_radius: float | None = None,
    max_steps: int = 100_000,
    max_crossings: int = 64,
    devices: DevicesLike = None,
) -> AsymptoticPhase:
    """Asymptotic phase, relative to the forcing, of states given at time ``t0``.

    A stable response of period ``T = m T_f`` is locked to the forcing, so the trajectory from
    ``y0`` (at time ``t0``, the cycle's phase zero) approaches one of the ``m`` time-shifted copies
    ``gamma(t - t0 + j T_f)`` of the response; its asymptotic phase is that copy's phase
    ``theta = 2 pi j / m`` (radians in [0, 2 pi)): always 0 for a period-1 response (every state
    of the basin is entrained in phase with the forcing), one of ``0, pi`` for period 2, and so on.
    It is exact once the copy is identified, so ``error`` is 0 for converged points.

    Method: every point is integrated one forcing period per round (event-driven, vmapped) and
    its stroboscopic state compared with the ``m`` copies; it has converged when it stays within
    ``capture_radius`` (default 1 % of the response's size) of the same copy for 3 consecutive
    forcing periods. This is what ``jp.asymptotic_phase`` does for forced models (its
    ``phase_tol`` does not apply; ``t0``, ``capture_radius`` and ``max_crossings`` are its
    options for this kind; the deprecated ``jp.forced_asymptotic_phase`` forwards to it).

    Arguments:
        model: the forced oscillator; cycle: its response (``jp.find_limit_cycle(model)``) or a
            `ForcedPeriodicOrbit`.
        y0s: states at time ``t0``, shape ``(..., n)``; NaN/inf rows get ``INVALID_INPUT``.
        t0: the initial time (default 0, the phase zero of ``jp.find_limit_cycle``'s cycle).
        max_periods: time limit in response periods (``m max_periods`` forcing periods, but at
            least the time in which the slowest Floquet mode shrinks 1000-fold); points not
            captured by then get ``MAX_TIME`` (e.g. those on another attractor).
        escape_radius: ``DIVERGED`` beyond this radius (default 1e3 times the response's size).
        solver, rtol, atol, max_steps, max_crossings: integration per forcing period; a solve
            that fails (e.g. more than ``max_crossings`` switchings) gives ``SOLVER_FAILED``.
        devices: ``"all"`` or a list of devices to shard the batch across; every point is
            integrated on its own, so results equal those of one device to round-off.

    Returns:
        An `AsymptoticPhase`: ``phase``, ``status`` (`PhaseStatus`), ``error`` (0), ``time`` (time
        to capture, from ``t0``), ``distance`` (last stroboscopic distance to the copy).

    Example:
        >>> model = jp.SoftImpactOscillator(); cycle = jp.find_limit_cycle(model)
        >>> jp.asymptotic_phase(model, cycle, jnp.array([[0.0, 0.0], [0.5, -1.0]])).phase  # [0, 0]
    """
    if isinstance(cycle, ForcedPeriodicOrbit):
        t0 = float(cycle.t0)
        cycle = cycle.cycle
    if getattr(model, "kind", None) != "forced":
        raise ValueError(f"model must be a forced oscillator, got {type(model).__name__}")
    y0s = np.asarray(y0s, dtype=float)
    if y0s.ndim == 0 or y0s.shape[-1] != model.n:
        raise ValueError(
            f"y0s must have shape (..., {model.n}) for {type(model).__name__}, got {y0s.shape}"
        )
    if int(cycle.status) != 0:
        raise ValueError(
            f"cycle.status is {int(cycle.status)} (not SUCCESS): no stable response to "
            "phase against"
        )
    m = _multiple(model, cycle)
    if m > _MAX_COPIES:
        raise ValueError(f"the response has period {m} T_f; at most {_MAX_COPIES} T_f is supported")
    if not (int(max_periods) == max_periods and max_periods >= 1):
        raise ValueError(f"max_periods must be a positive integer, got {max_periods}")
    for name, v in (("rtol", rtol), ("atol", atol)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive number, got {v}")
    scale = float(np.max(np.abs(np.asarray(cycle.states))))
    escape_radius = 1e3 * (1.0 + scale) if escape_radius is None else float(escape_radius)
    capture = 1e-2 * (1.0 + scale) if capture_radius is None else float(capture_radius)
    if not (escape_radius > 0 and capture > 0):
        raise ValueError(
            f"escape_radius and capture_radius must be > 0, got {escape_radius}, {capture}"
        )
    batch = y0s.shape[:-1]
    flat = y0s.reshape(-1, model.n)
    if flat.shape[0] == 0:
        z = jnp.zeros(batch)
        return AsymptoticPhase(z, jnp.zeros(batch, dtype=int), z, z, z)
    bad = ~np.all(np.isfinite(flat), axis=1)
    # A NaN row would make its solve run to max_steps: swap in a harmless state, mask after.
    flat = np.where(bad[:, None], np.asarray(cycle.y0), flat)
    status0 = np.where(bad, int(PhaseStatus.INVALID_INPUT), _RUNNING)
    # Pad the batch to a power of two (>= 16) so that batches of similar size share one compile;
    # padding rows start on the response and are marked done.
    n_pts = flat.shape[0]
    size = max(16, 1 << (n_pts - 1).bit_length())
    place = resolve_devices(devices)
    if place is not None:
        size = place.round_up(size)
    flat = np.concatenate([flat, np.broadcast_to(np.asarray(cycle.y0), (size - n_pts, model.n))])
    status0 = np.concatenate([status0, np.full(size - n_pts, int(PhaseStatus.CONVERGED))])
    settings = dict(
        args=args,
        solver=solver,
        rtol=rtol,
        atol=atol,
        max_steps=max_steps,
        max_crossings=int(max_crossings),
    )
    # Lightly damped responses need long captures (zeta = 0.01 loses 7.5 % per forcing period):
    # allow at least the time in which the slowest Floquet mode shrinks 1000-fold.
    rho = float(np.max(np.abs(np.asarray(cycle.floquet_multipliers)[1:]))) ** (1.0 / m)
    rounds = int(max_periods) * m
    if 0 < rho < 1:
        rounds = max(rounds, int(np.ceil(np.log(1e-3) / np.log(rho))) + _CAPTURE_ROUNDS)
    c = _rounds(
        model,
        cycle,
        *put_batch((jnp.asarray(flat), jnp.asarray(status0)), place),
        jnp.asarray(float(t0)),
        jnp.asarray(m),
        jnp.asarray(rounds),
        jnp.asarray(capture),
        jnp.asarray(escape_radius),
        settings,
    )
    c = {k: np.asarray(v)[:n_pts] if np.ndim(v) else v for k, v in c.items()}
    status = np.array(c["status"])
    status[status == _RUNNING] = int(PhaseStatus.MAX_TIME)
    ok = status == PhaseStatus.CONVERGED
    phase = np.where(ok, np.asarray(c["j"]) * (2 * np.pi / m), np.nan)
    tconv = np.where(
        status == PhaseStatus.MAX_TIME,
        rounds * float(model.forcing_period),
        np.asarray(c["tconv"]),
    )
    return AsymptoticPhase(
        phase=jnp.asarray(phase.reshape(batch)),
        status=jnp.asarray(status.reshape(batch)),
        error=jnp.asarray(np.where(ok, 0.0, np.nan).reshape(batch)),
        time=jnp.asarray(tconv.reshape(batch)),
        distance=jnp.asarray(np.asarray(c["dist"]).reshape(batch)),
    )


@eqx.filter_jit
@no_host_checks
def response_phase(
    cycle: LimitCycle,
    ts: Float[ArrayLike, " K"],
    ys: Float[ArrayLike, "K n"],
    *,
    t0: float | Float[Array, ""] = 0.0,
    window: float = np.pi / 2,
) -> Float[Array, " K"]:
    """Phase lag of a forced response relative to its entrained position, at each ``(t, y)``.

    ``delta`` (radians, in ``[-window, window]``) is the shift that puts ``y`` nearest to the
    response: ``|y - gamma(omega (t - t0) + delta)|`` is minimal (a grid of 257 shifts, then
    Newton on the Hermite interpolant). ``delta > 0``: the response is ahead of the forcing-locked
    orbit. It tends to 0 as a perturbed trajectory re-locks (to a multiple of ``2 pi / m`` for a
    period-``m`` response). Defined for states near the response; far away it is only the phase of
    the nearest point.

    Example:
        >>> lag = jp.response_phase(cycle, sim_ts, sim_ys)   # radians
    """
    ts = jnp.asarray(ts, dtype=float)
    ys = jnp.asarray(ys, dtype=float)
    t0 = jnp.asarray(t0, dtype=float)
    base = cycle.omega * (ts - t0)
    grid = jnp.linspace(-window, window, 257)
    pts = cycle.state(base[:, None] + grid[None, :])  # (K, G, n)
    d2 = jnp.sum((pts - ys[:, None, :]) ** 2, axis=2)
    delta = grid[jnp.argmin(d2, axis=1)]
    slopes = cycle.velocities / cycle.omega
    h = grid[1] - grid[0]

    def newton(delta, _):
        g, g1, g2 = hermite(cycle.states, slopes, base + delta, derivatives=2)
        r = g - ys
        f = jnp.sum(r * g1, 1)
        fp = jnp.sum(g1 * g1, 1) + jnp.sum(r * g2, 1)
        step = jnp.where(fp > 0, f / jnp.where(fp > 0, fp, 1.0), 0.0)
        return jnp.clip(delta - jnp.clip(step, -h, h), -window, window), None

    delta, _ = jax.lax.scan(newton, delta, None, length=4)
    return delta


class ResetResponse(eqx.Module):
    """The response to a reset ``y_i(t_reset) -> factor * y_i(t_reset)`` of the periodic response.

    Attributes:
        ts, ys: the perturbed trajectory, sampled uniformly from ``t_reset``.
        ys_ref: the unperturbed response at ``ts``.
        strobe_times: ``t_reset + k T_f``, ``k = 0..num_cycles``.
        deviation: ``|y(t_k) - gamma(t_k)|`` at those times (state units).
        phase_lag: `response_phase` at those times (radians).
        contraction: the orbit's spectral radius per forcing period (linear prediction).
        status: 0 if the event-driven solve succeeded.
    """

    t_reset: Float[Array, ""]
    factor: Float[Array, ""]
    ts: Float[Array, " K"]
    ys: Float[Array, "K n"]
    ys_ref: Float[Array, "K n"]
    strobe_times: Float[Array, " C"]
    deviation: Float[Array, " C"]
    phase_lag: Float[Array, " C"]
    contraction: Float[Array, ""]
    status: Int[Array, ""]

    def cycles_to_recover(self, fraction: float = 0.01) -> int | None:
        """Forcing cycles after the reset until the deviation falls below ``fraction`` of its
        initial value for good (``None`` if not within the simulated cycles)."""
        d = np.asarray(self.deviation)
        above = np.nonzero(d > fraction * d[0])[0]
        k = int(above[-1]) + 1 if above.size else 0
        return k if k < d.size else None

    def predicted_cycles(self, fraction: float = 0.01) -> float:
        """The linear (Floquet) prediction ``ln(fraction) / ln(contraction)`` of the same count."""
        return float(np.log(fraction) / np.log(float(self.contraction)))


def reset_response(
    model,  # an AbstractForcedOscillator
    orbit: ForcedPeriodicOrbit,
    *,
    t_reset: float = 5.0,
    factor: float = 0.9,
    component: int = 0,
    num_cycles: int = 60,
    samples_per_cycle: int = 64,
    args: PyTree = None,
    solver: dfx.AbstractSolver = dfx.Dopri8(),
    rtol: float = 1e-10,
    atol: float = 1e-10,
    max_steps: int = 100_000,
) -> ResetResponse:
    """Reset component ``component`` of the response at ``t_reset`` by ``factor`` and follow the
    recovery for ``num_cycles`` forcing periods (paper Fig. 3: ``x(5) -> 0.9 x(5)``).

    The reference is the periodic response itself (the state at ``t`` is
    ``orbit.cycle.state(omega (t - t0))``), so the deviation measures exactly how the reset dies
    out; ``cycles_to_recover(fraction)`` counts the forcing periods until it stays below
    ``fraction`` of its initial size, and ``predicted_cycles`` gives the Floquet estimate.

    Example:
        >>> orbit = jp.find_periodic_orbit(model)
        >>> resp = jp.reset_response(model, orbit)          # x(5) -> 0.9 x(5)
        >>> resp.cycles_to_recover(0.01), resp.predicted_cycles(0.01)
    """
    if not isinstance(orbit, ForcedPeriodicOrbit):
        raise ValueError(
            f"orbit must be a ForcedPeriodicOrbit (jp.find_periodic_orbit), got "
            f"{type(orbit).__name__}"
        )
    if not (0 <= component < model.n):
        raise ValueError(f"component must be in [0, {model.n}), got {component}")
    for name, v in (("t_reset", t_reset), ("factor", factor)):
        if not np.isfinite(v):
            raise ValueError(f"{name} must be finite, got {v}")
    if not (int(num_cycles) == num_cycles and num_cycles >= 1):
        raise ValueError(f"num_cycles must be a positive integer, got {num_cycles}")
    if not (int(samples_per_cycle) == samples_per_cycle and samples_per_cycle >= 1):
        raise ValueError(f"samples_per_cycle must be a positive integer, got {samples_per_cycle}")
    out = _reset(
        model,
        orbit,
        jnp.asarray(float(t_reset)),
        jnp.asarray(float(factor)),
        int(component),
        int(num_cycles),
        int(samples_per_cycle),
        dict(
            args=args,
            solver=solver,
            rtol=rtol,
            atol=atol,
            max_steps=max_steps,
            max_crossings=64 * int(num_cycles),
        ),
    )
    return out


@exported_jit
@no_host_checks
def _reset(model, orbit, t_reset, factor, component, num_cycles, per_cycle, settings):
    cycle = orbit.cycle
    T_f = model.forcing_period
    ref = lambda t: cycle.state(cycle.omega * (t - orbit.t0))  # noqa: E731
    y0 = ref(t_reset)
    y0 = y0.at[component].multiply(factor)
    ts = t_reset + jnp.arange(num_cycles * per_cycle + 1) * (T_f / per_cycle)
    sol, ys = piecewise_solve(model, y0, t_reset, ts[-1], saveat_ts=ts, **settings)
    ys_ref = ref(ts)
    strobe = ts[::per_cycle]
    dev = jnp.linalg.norm(ys[::per_cycle] - ys_ref[::per_cycle], axis=1)
    lag = response_phase(cycle, strobe, ys[::per_cycle], t0=orbit.t0)
    return ResetResponse(
        t_reset=t_reset,
        factor=factor,
        ts=ts,
        ys=ys,
        ys_ref=ys_ref,
        strobe_times=strobe,
        deviation=dev,
        phase_lag=lag,
        contraction=orbit.contraction,
        status=sol.status,
    )
