"""Event-driven (Filippov) integration of the belt-friction oscillator.

A trajectory is a chain of segments. Slip segments are integrated by diffrax on one side of the
switching surface ``u = xd - v = 0`` (the side's smooth field continued across it), ending at a
diffrax ``Event`` on ``side * u`` whose time is located by Newton's method on the solver's dense
output, i.e. exactly to solver tolerance, not to a step. At the event the rule of Eq. 9 picks
the next segment: stick if ``|k (1 - x)| < mu``, otherwise cross to the other side. Stick
segments are exact (``x = x0 + v t``) and end at ``x = x_release``.

The restart of a slip segment sits on the surface (``u ~ 1e-16``), where the event function is
already zero: the condition returns 1 at the segment's own start time (``t == t0``), the guard
from DIFFRAX-NOTES, so the event cannot re-trigger at once.

Everything is one ``lax.while_loop`` over segments for one trajectory; batches are ``vmap`` of
it (each member has its own segment count and status).
"""

from __future__ import annotations

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Float, Int

from .._aot import exported_jit
from .._hostchecks import no_host_checks
from .._sharding import DevicesLike, put_batch, resolve_devices
from .._status import StatusEnum


class HybridStatus(StatusEnum):
    """Per-trajectory status of an event-driven *run* (`hybrid_simulate`, `HybridRun`).

    A run's status, not a phase's: ``OK`` says the run reached ``t1`` (or, with
    ``stop_at_land``, landed on the stick set), not that a phase converged. Every code is
    `PhaseStatus`'s for the same name (``OK`` is code 0, as ``CONVERGED``), so the phase
    kernels hand a run's codes on as `PhaseStatus` unchanged (`HybridPhase`, the event-mode
    `isochron_map`). ``MAX_SEGMENTS`` is 8 (6 before issue 29, where `PhaseStatus` 6 is
    ``OTHER_ATTRACTOR``).

    ====  ================  ======================================================================
    code  name              meaning
    ====  ================  ======================================================================
    0     OK                reached ``t1`` (or, with ``stop_at_land``, landed on the stick set)
    1     MAX_TIME          ``t1`` reached before the required landing on the stick set
    2     DIVERGED          the slip amplitude exceeded ``escape_amplitude``
    3     INVALID_INPUT     the initial state was NaN or inf
    5     SOLVER_FAILED     a slip segment failed (``max_steps``, step-size underflow, non-finite
                            arithmetic, an event not located)
    8     MAX_SEGMENTS      more than ``max_segments`` switching events (chattering)
    ====  ================  ======================================================================
    """

    OK = 0
    MAX_TIME = 1
    DIVERGED = 2
    INVALID_INPUT = 3
    SOLVER_FAILED = 5
    MAX_SEGMENTS = 8
    #: The one spelling of success across status enums (an alias; the printed name stays ``OK``).
    SUCCESS = 0


_RUNNING = -1


class HybridRun(eqx.Module):
    """Result of `hybrid_simulate` (leading batch axes as the input).

    Attributes:
        t, y: final time and state.
        status: a `HybridStatus` code.
        t_land, x_land: time and position of the first landing on the stick set (NaN if none;
            ``t0`` and ``x0`` for a state that starts stuck).
        num_events: number of switching events (slip->stick, stick->slip, crossings).
        ys: the states at the requested output times ``ts`` (NaN after a failure).
    """

    t: Float[Array, "*batch"]
    y: Float[Array, "*batch 2"]
    status: Int[Array, "*batch"]
    t_land: Float[Array, "*batch"]
    x_land: Float[Array, "*batch"]
    num_events: Int[Array, "*batch"]
    ys: Float[Array, "*batch N 2"]


def initial_mode(model, y):
    """``(stuck, side)`` for a state: stuck on the belt, and the slip side otherwise."""
    u = y[1] - model.v
    f = model.spring(y[0])
    stuck = (u == 0) & (jnp.abs(f) < model.mu)
    side = jnp.where(u != 0, jnp.sign(u), jnp.where(f >= 0, 1.0, -1.0))
    return stuck, side


def slip_segment(model, y0, t0, t1, side, *, ts, rtol, atol, max_steps, adjoint=None):
    """Integrate slip on ``side`` from ``(t0, y0)`` until ``u`` returns to 0 or ``t1``.

    Returns ``(t_end, y_end, hit, ok, ys)`` with ``ys`` the states at ``ts`` clipped into the
    segment (valid where ``t0 <= ts <= t_end``).
    """

    def cond(t, y, args, *, t0, **kwargs):
        # The guard: a restart sits on the surface (u = 0) and must not re-trigger. Only then:
        # elsewhere the true value is kept, so Newton sees a continuous function.
        u = args * (y[1] - model.v)
        return jnp.where((t == t0) & (jnp.abs(u) < 1e-12), 1.0, u)

    event = dfx.Event(cond, root_finder=optx.Newton(rtol=rtol, atol=atol), direction=False)
    term = dfx.ODETerm(lambda t, y, s: model.slip_field(y, s))
    # Local time from 0: at t ~ 1e2 the float64 spacing of t (3e-14) is too coarse for Newton to
    # put u = 0 to 1e-12 (u changes at ~75 per unit time), and the field is autonomous anyway.
    span = t1 - t0
    subs = [dfx.SubSaveAt(t1=True)]
    if ts is not None:
        subs.append(dfx.SubSaveAt(ts=jnp.clip(ts - t0, 0.0, span)))
    sol = dfx.diffeqsolve(
        term,
        dfx.Dopri8(),
        0.0,
        span,
        None,
        y0,
        args=side,
        stepsize_controller=dfx.PIDController(rtol=rtol, atol=atol),
        saveat=dfx.SaveAt(subs=subs),
        event=event,
        max_steps=max_steps,
        throw=False,
        adjoint=dfx.RecursiveCheckpointAdjoint() if adjoint is None else adjoint,
    )
    hit = sol.event_mask if sol.event_mask is not None else jnp.zeros((), bool)
    ok = (sol.result == dfx.RESULTS.successful) | (sol.result == dfx.RESULTS.event_occurred)
    ys = sol.ys[1] if ts is not None else None
    return t0 + sol.ts[0][-1], sol.ys[0][-1], hit, ok, ys


class _Carry(eqx.Module):
    t: Array
    y: Array
    stuck: Array
    side: Array
    status: Array
    t_land: Array
    x_land: Array
    nev: Array
    nseg: Array
    ys: Array


def _init_one(model, y0, t0, ts, stop_at_land):
    finite = jnp.all(jnp.isfinite(y0))
    y0 = jnp.where(finite, y0, jnp.array([1.0, 0.0]))
    stuck, side = initial_mode(model, y0)
    nts = 0 if ts is None else ts.shape[0]
    ys0 = jnp.full((nts, 2), jnp.nan)
    status0 = jnp.where(finite, _RUNNING, HybridStatus.INVALID_INPUT)
    if stop_at_land:
        status0 = jnp.where(finite & stuck, HybridStatus.OK, status0)
    c0 = _Carry(
        t=jnp.asarray(t0, float),
        y=y0,
        stuck=stuck,
        side=side,
        status=jnp.asarray(status0),
        t_land=jnp.where(stuck, t0, jnp.nan),
        x_land=jnp.where(stuck, y0[0], jnp.nan),
        nev=jnp.zeros((), int),
        nseg=jnp.zeros((), int),
        ys=ys0,
    )
    return c0


def _loop_one(
    model,
    c0,
    t1,
    ts,
    rounds,
    *,
    stop_at_land,
    rtol,
    atol,
    max_steps,
    max_segments,
    escape_amplitude,
    window=None,
):
    """Advance one trajectory by at most ``rounds`` segments (stick or slip arcs).

    ``window``: how many consecutive output times ``ts`` a slip segment (at most ``chunk`` long)
    can hold; each segment's solve then saves only those, from the first ``ts >= t``. ``None``:
    all of ``ts``. Clipped into the segment, every other output time is still saved (at its
    start or end), one interpolation each, at every segment: Fig. 9's three trajectories with
    4001 output times took 25.7 s, against 0.05 s without output times."""
    v, x_rel = model.v, model.x_release
    scale = jnp.sqrt(model.m / model.k)
    chunk = model.period_hint * _SLIP_CHUNK

    limit = c0.nseg + rounds

    def cond(c):
        return (c.status == _RUNNING) & (c.nseg < limit)

    def body(c):
        # Stick: exact, ends at the release point or at t1.
        t_rel = c.t + jnp.maximum(x_rel - c.y[0], 0.0) / v
        t_stick_end = jnp.minimum(t_rel, t1)
        released = t_rel < t1
        y_stick_end = jnp.stack([c.y[0] + v * (t_stick_end - c.t), v])
        y_stick_end = jnp.where(released, jnp.stack([x_rel, v]), y_stick_end)
        # Slip: a trivial interval for stuck members (vmap runs both branches), and at most
        # `chunk` otherwise: under vmap every solve runs as long as its slowest member, so one
        # slow slip arc (near the unstable equilibrium) must not hold the batch for max_steps.
        t_slip1 = jnp.where(c.stuck, c.t, jnp.minimum(t1, c.t + chunk))
        if ts is not None and window is not None:
            i0 = jnp.clip(jnp.searchsorted(ts, c.t), 0, ts.shape[0] - window).astype(int)
            ts_w = jax.lax.dynamic_slice(ts, (i0,), (window,))
        else:
            i0, ts_w = 0, ts
        te, ye, hit, ok, yss = slip_segment(
            model, c.y, c.t, t_slip1, c.side, ts=ts_w, rtol=rtol, atol=atol, max_steps=max_steps
        )
        f_e = model.spring(ye[0])
        lands = hit & (jnp.abs(f_e) < model.mu)
        ye = jnp.where(hit, ye.at[1].set(v), ye)  # put the event state exactly on the surface

        t_new = jnp.where(c.stuck, t_stick_end, te)
        y_new = jnp.where(c.stuck, y_stick_end, ye)
        stuck_new = jnp.where(c.stuck, False, lands)
        side_new = jnp.where(c.stuck, -1.0, jnp.where(hit & ~lands, -c.side, c.side))
        ev = jnp.where(c.stuck, released, hit)

        if ts is not None:
            in_stick = c.stuck & (ts >= c.t) & (ts <= t_stick_end)
            stick_ys = jnp.stack([c.y[0] + v * (ts - c.t), jnp.full_like(ts, v)], axis=1)
            ys = jnp.where(in_stick[:, None], stick_ys, c.ys)
            in_slip = ~c.stuck & (ts_w >= c.t) & (ts_w <= te)
            old_w = jax.lax.dynamic_slice(ys, (i0, 0), (ts_w.shape[0], 2))
            ys = jax.lax.dynamic_update_slice(ys, jnp.where(in_slip[:, None], yss, old_w), (i0, 0))
        else:
            ys = c.ys

        first_land = (~c.stuck & lands) & jnp.isnan(c.t_land)
        t_land = jnp.where(first_land, te, c.t_land)
        x_land = jnp.where(first_land, ye[0], c.x_land)

        amp = jnp.sqrt((y_new[0] - 1.0) ** 2 + (scale * y_new[1]) ** 2)
        status = c.status
        status = jnp.where(~c.stuck & ~ok, HybridStatus.SOLVER_FAILED, status)
        status = jnp.where(
            (status == _RUNNING) & (amp > escape_amplitude), HybridStatus.DIVERGED, status
        )
        if stop_at_land:
            status = jnp.where((status == _RUNNING) & first_land, HybridStatus.OK, status)
            reached = HybridStatus.MAX_TIME
        else:
            reached = HybridStatus.OK
        status = jnp.where((status == _RUNNING) & (t_new >= t1), reached, status)
        nev = c.nev + ev.astype(int)
        status = jnp.where(
            (status == _RUNNING) & (nev >= max_segments), HybridStatus.MAX_SEGMENTS, status
        )
        return _Carry(
            t=t_new,
            y=y_new,
            stuck=stuck_new,
            side=side_new,
            status=status,
            t_land=t_land,
            x_land=x_land,
            nev=nev,
            nseg=c.nseg + 1,
            ys=ys,
        )

    return jax.lax.while_loop(cond, body, c0)


def _finish_one(c):
    failed = (c.status == HybridStatus.SOLVER_FAILED) | (c.status == HybridStatus.INVALID_INPUT)
    ys = jnp.where(failed, jnp.nan, c.ys)
    return HybridRun(
        t=c.t, y=c.y, status=c.status, t_land=c.t_land, x_land=c.x_land, num_events=c.nev, ys=ys
    )


@exported_jit
@no_host_checks
def _init_batch(model, y0s, t0, ts, stop_at_land):
    return jax.vmap(lambda y: _init_one(model, y, t0, ts, stop_at_land))(y0s)


@exported_jit
@no_host_checks
def _loop_batch(
    model,
    carry,
    t1,
    ts,
    rounds,
    stop_at_land,
    rtol,
    atol,
    max_steps,
    max_segments,
    escape_amplitude,
    window=None,
):
    fn = lambda c: _loop_one(
        model,
        c,
        t1,
        ts,
        rounds,
        stop_at_land=stop_at_land,
        rtol=rtol,
        atol=atol,
        max_steps=max_steps,
        max_segments=max_segments,
        escape_amplitude=escape_amplitude,
        window=window,
    )
    return jax.vmap(fn)(carry)


@exported_jit
@no_host_checks
def _finish_batch(carry):
    return jax.vmap(_finish_one)(carry)


def _drive(model, flat, t0, t1, ts, stop_at_land, place, **settings):
    """The whole batch for a few segments, then only the trajectories still running, moved to
    smaller (power-of-two) batches: under vmap every lane of a while loop runs until the slowest
    ends, so without compaction each point would pay for the most eventful trajectory."""
    run = lambda carry, rounds: _loop_batch(
        model, carry, t1, ts, jnp.asarray(rounds), stop_at_land, **settings
    )
    carry = _init_batch(model, put_batch(flat, place), t0, ts, stop_at_land)
    n = flat.shape[0]
    if isinstance(flat, jax.core.Tracer) or n <= _COMPACT_MIN:
        return _finish_batch(run(carry, _NO_LIMIT))
    carry = run(carry, _FIRST_ROUNDS)
    status = np.array(carry.status)
    while True:
        idx = np.nonzero(status == _RUNNING)[0]
        if idx.size == 0:
            break
        m = max(_COMPACT_MIN, 1 << (int(idx.size) - 1).bit_length())
        if place is not None:
            m = place.round_up(m)
        if m >= n:  # not worth a new compile: keep going on the same batch
            carry = run(carry, _NO_LIMIT)
            status = np.array(carry.status)
            continue
        # Pad with a finished trajectory (its loop exits at once).
        done_row = int(np.nonzero(status != _RUNNING)[0][0])
        pad = np.concatenate([idx, np.full(m - idx.size, done_row)])
        # Gathered and scattered back in numpy: eager jnp indexing with these changing sizes
        # would compile new small XLA programs at every round (kept for the process's life).
        sub = jax.tree_util.tree_map(lambda x, p=pad: np.asarray(x)[p], carry)
        last = m <= _COMPACT_MIN
        sub = run(put_batch(sub, place), _NO_LIMIT if last else _NEXT_ROUNDS)

        def scatter(x, y, i=idx):
            x = np.array(x)
            x[i] = np.asarray(y)[: i.size]
            return x

        carry = put_batch(jax.tree_util.tree_map(scatter, carry, sub), place)
        status = np.array(carry.status)
    return _finish_batch(carry)


#: Longest slip arc integrated in one segment, in periods: under vmap every lane steps until
#: the longest arc in the batch ends, so long arcs (far from the cycle) are cut into pieces
#: that the compaction below moves to small batches.
_SLIP_CHUNK = 0.125

#: Compaction schedule: segments for the whole batch, then for each smaller batch; batches of
#: at most _COMPACT_MIN trajectories run to the end.
_FIRST_ROUNDS, _NEXT_ROUNDS, _COMPACT_MIN, _NO_LIMIT = 5, 4, 512, 2**30


def hybrid_simulate(
    model,
    y0s: Float[Array, "*batch 2"],
    t1: float,
    *,
    t0: float = 0.0,
    ts: Float[Array, " N"] | None = None,
    stop_at_land: bool = False,
    rtol: float = 1e-11,
    atol: float = 1e-11,
    max_steps: int = 16_384,
    max_segments: int = 4096,
    escape_amplitude: float = 10.0,
    devices: DevicesLike = None,
) -> HybridRun:
    """Event-driven trajectories of a `BeltFriction` model from a batch of initial states.

    One compiled call for the whole batch (``vmap`` of a while loop over segments); each
    trajectory gets its own `HybridStatus`. NaN/inf rows are ``INVALID_INPUT`` and do not slow
    the others down (they are swapped for a stuck state before the solve).

    Arguments:
        model: a `BeltFriction` (its ``mode`` is ignored: this is the event model).
        y0s: initial states ``(x, xd)``, shape ``(..., 2)``.
        t1: final time (``t0 < t1``).
        ts: optional output times in ``[t0, t1]`` (sorted), shape ``(N,)``.
        stop_at_land: stop each trajectory at its first landing on the stick set (status OK),
            ``MAX_TIME`` if it has not landed by ``t1``.
        rtol, atol, max_steps: diffrax settings of each slip segment (Dopri8, PID).
        max_segments: cap on the number of switching events per trajectory (``MAX_SEGMENTS``).
        escape_amplitude: ``DIVERGED`` once ``sqrt((x - 1)^2 + (m / k) xd^2)`` exceeds it (the
            default model has an unstable large oscillation of amplitude ~3.4 beyond which the
            anti-damping wins).
        devices: ``"all"`` or a list of devices to shard the batch across (``None``: one
            device); every trajectory is integrated on its own, so the results equal those of
            one device to round-off (XLA may block a reduction differently).

    Example:
        >>> run = jp.hybrid_simulate(jp.BeltFriction(), jnp.array([[1.0, 1.0]]), 20.0,
        ...                          ts=jnp.linspace(0, 20, 2001))
        >>> run.ys.shape, run.status      # (1, 2001, 2), [0]
    """
    y0s = jnp.asarray(y0s, dtype=float)
    if y0s.ndim == 0 or y0s.shape[-1] != 2:
        raise ValueError(f"y0s must have shape (..., 2), got {y0s.shape}")
    if _concrete(t1) and _concrete(t0) and not (float(t1) > float(t0)):
        raise ValueError(f"t1 must be > t0 = {t0}, got {t1}")
    if max_segments < 1:
        raise ValueError(f"max_segments must be >= 1, got {max_segments}")
    if ts is not None:
        ts = jnp.asarray(ts, dtype=float)
        if ts.ndim != 1:
            raise ValueError(f"ts must be 1-D, got shape {ts.shape}")
        if _concrete(ts) and not np.all(np.diff(np.asarray(ts)) >= 0):
            raise ValueError("ts must be sorted (non-decreasing)")
    batch = y0s.shape[:-1]
    flat = y0s.reshape(-1, 2)
    n = flat.shape[0]
    place = resolve_devices(devices)
    if not isinstance(flat, jax.core.Tracer):
        # Pad to a bucket size so that batches of similar sizes share one compilation.
        m = _bucket(n) if place is None else place.round_up(_bucket(n))
        flat = jnp.concatenate([flat, jnp.broadcast_to(jnp.array([1.0, 0.1]), (m - n, 2))])
    # Tolerances and caps as arrays: new values do not recompile.
    # Sharded by layout (GSPMD), not shard_map: diffrax's event root-find closure-converts its
    # function, which rejects shard_map's manual-axis avals. Every trajectory is integrated on
    # its own, so sharded results equal the one-device ones to round-off.
    out = _drive(
        model,
        flat,
        jnp.asarray(t0, float),
        jnp.asarray(t1, float),
        ts,
        stop_at_land,
        place,
        rtol=jnp.asarray(rtol, float),
        atol=jnp.asarray(atol, float),
        max_steps=max_steps,
        max_segments=jnp.asarray(max_segments),
        escape_amplitude=jnp.asarray(escape_amplitude, float),
        window=_output_window(model, ts),
    )
    return jax.tree_util.tree_map(lambda a: a[:n].reshape(*batch, *a.shape[1:]), out)


def _output_window(model, ts) -> int | None:
    """The most output times a slip segment can hold (it is at most ``period_hint *
    _SLIP_CHUNK`` long): one more than the most ``ts`` in any interval of that length, so that
    each segment's solve saves only those (`_loop_one`). ``None`` (save all) where ``ts`` or the
    hint is not concrete, or the window would hold them all anyway."""
    if ts is None or not _concrete(ts):
        return None
    try:
        chunk = float(model.period_hint) * _SLIP_CHUNK
    except (TypeError, jax.errors.ConcretizationTypeError):
        return None
    t = np.asarray(ts)
    if t.size == 0 or not np.isfinite(chunk):
        return None
    k = int(np.max(np.searchsorted(t, t + chunk, side="right") - np.arange(t.size))) + 1
    return k if k < t.size else None


def _bucket(n: int) -> int:
    if n <= 4096:
        return max(64, 1 << (max(n, 1) - 1).bit_length())
    return -(-n // 4096) * 4096


def _concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)
