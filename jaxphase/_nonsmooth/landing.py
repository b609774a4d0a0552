"""First landing on the stick set, per point: the event kernel behind `event_phase`.

The belt-friction oscillator's exact phase needs only where and when each trajectory first
lands on the belt (`phase_of_landing`). This kernel integrates a whole batch of slip
trajectories to that landing in one ``lax.while_loop`` over steps, as the smooth asymptotic-phase
kernel does (`jaxphase._phase._kernel_parts`): every lane has its own adaptive step size, time,
slip side and status, and states are stored component-major ``(2, N)`` so that every operation
is an elementwise pass over the batch. Nothing couples the lanes, so a point's result is the same
alone or in any batch (and on any device of a shard).

Per lane:

- Slip on side ``s = sgn(u)`` (``u = xd - v``) is integrated with Dopri8 (diffrax's tableau,
  `_rk_parts`) on the side's smooth field `BeltFriction.slip_field`, continued across the
  surface, with diffrax's I-controller and RMS error norm (as the diffrax path's
  ``PIDController``).
- The event is ``g = s u``. A step that passes the error test and ends at ``g <= 0`` from
  ``g > 0`` is not accepted: the lane switches to *locating* and retries the step from the same
  start with shorter lengths ``h`` (Newton on ``g(h)``, with ``g'(h) = s f_xd`` the last
  (first-same-as-last) stage, kept inside the bracket of lengths with ``g > 0`` / ``g <= 0``;
  bisection when Newton leaves it), one trial per loop iteration, while the other lanes keep
  stepping. Each trial is a full Dopri8 step, so the located state is the solver's solution at
  the event time, to solver accuracy (not an interpolant's). It stops once ``|g|`` is at
  round-off, the Newton correction is below the time's resolution, or the bracket is.
- At the event the state is put on the surface (``xd = v``) and Eq. 9 decides: it lands if
  ``|k (1 - x)| < mu`` (status OK), otherwise it crosses: the side flips and slip continues.
  The restart sits at ``g = 0`` exactly, and an event needs ``g > 0`` at the step's start, so it
  cannot re-trigger at once (the ``t == t0`` guard of the diffrax path); a first step after a
  restart that ends at ``g <= 0`` is rejected and halved instead.
"""

from __future__ import annotations

import functools
import operator

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from .._aot import exported_jit
from .._phase import _combo, _rk_parts
from .._sharding import Placement, put_batch, shard_batch
from .events import _RUNNING, HybridStatus, _bucket, initial_mode

_EPS = float(np.finfo(np.float64).eps)
#: Trials per event location before the lane is SOLVER_FAILED (Newton needs 2-4; bisection
#: from a full step to round-off ~50).
_MAX_LOCATE = 64


class _Lanes(eqx.Module):
    y: Array  # (2, N) state
    f: Array  # (2, N) slip field at y on the lane's side (first stage of the next step)
    t: Array  # (N,) time
    dt: Array  # (N,) proposed step size
    side: Array  # (N,) +1 / -1
    status: Array  # (N,) HybridStatus code or _RUNNING
    nev: Array  # (N,) switching events so far
    steps: Array  # (N,) trials in the current slip arc
    loc: Array  # (N,) bool: locating an event
    lo: Array  # (N,) longest step length known to end at g > 0 (locating)
    hi: Array  # (N,) shortest step length known to end at g <= 0 (locating)
    h_try: Array  # (N,) next trial length (locating)
    dt_after: Array  # (N,) step size to resume with after the event
    nloc: Array  # (N,) trials of the current location
    t_land: Array  # (N,)
    x_land: Array  # (N,)


def _start(model, y0s, t0, dt0):
    """Lanes for the rows of ``y0s`` (N, 2): NaN/inf rows are INVALID_INPUT (swapped for a
    stuck state, which costs nothing), states that start stuck are landed at ``t0``."""
    n = y0s.shape[0]
    finite = jnp.all(jnp.isfinite(y0s), axis=1)
    y = jnp.where(finite[:, None], y0s, jnp.stack([jnp.ones(()), model.v])).T
    stuck, side = initial_mode(model, y)
    status = jnp.where(
        finite, jnp.where(stuck, HybridStatus.OK, _RUNNING), HybridStatus.INVALID_INPUT
    )
    zero = jnp.zeros(n)
    return _Lanes(
        y=y,
        f=model.slip_field(y, side, "analytic"),
        t=jnp.full(n, t0),
        dt=jnp.full(n, dt0),
        side=side,
        status=status.astype(int),
        nev=jnp.zeros(n, int),
        steps=jnp.zeros(n, int),
        loc=jnp.zeros(n, bool),
        lo=zero,
        hi=zero,
        h_try=zero,
        dt_after=zero,
        nloc=jnp.zeros(n, int),
        t_land=jnp.where(finite & stuck, t0, jnp.nan),
        x_land=jnp.where(finite & stuck, y[0], jnp.nan),
    )


def _landing_parts(model, settings):
    """The kernel's ``step``: one trial of every lane (a Dopri8 step, or an event-location
    trial), elementwise over the lanes; finished lanes are left as they are."""
    t_max, rtol, atol, max_steps, max_segments, escape_amplitude = settings
    a_rows, cs, b_sol, b_err, fsal, step_factor = _rk_parts(dfx.Dopri8())
    v, mu = model.v, model.mu
    scale = jnp.sqrt(model.m / model.k)
    dt_min = 1e-12 * model.period_hint
    rsum = lambda x: functools.reduce(operator.add, [x[i] for i in range(x.shape[0])])

    def step(c: _Lanes) -> _Lanes:
        running = c.status == _RUNNING
        field = lambda y: model.slip_field(y, c.side, "analytic")
        h_free = jnp.minimum(c.dt, t_max - c.t)
        h = jnp.where(running, jnp.where(c.loc, c.h_try, h_free), 0.0)
        clipped = ~c.loc & (h < c.dt)  # the last step, to t_max
        ks = [c.f]
        for a in a_rows:
            ks.append(field(c.y + h * _combo(a, ks)))
        y1 = c.y + h * _combo(b_sol, ks)
        err = h * _combo(b_err, ks)
        f1 = ks[-1] if fsal else field(y1)
        # diffrax's RMS norm and I-controller (the diffrax path's PIDController defaults).
        w = atol + rtol * jnp.maximum(jnp.abs(c.y), jnp.abs(y1))
        errn = jnp.sqrt(rsum((err / w) ** 2) / 2.0)
        finite = jnp.all(jnp.isfinite(y1) & jnp.isfinite(f1), axis=0) & jnp.isfinite(errn)
        errn = jnp.where(finite, errn, jnp.inf)
        passed = running & (errn <= 1.0)
        dt_ctrl = h * step_factor(errn)

        g0 = c.side * (c.y[1] - v)
        g1 = c.side * (y1[1] - v)
        gp = c.side * f1[1]  # dg/dh at the trial's end
        ends_beyond = passed & (g1 <= 0)
        # Enter locating from a normal step that reached the surface from g > 0. From g <= 0 (the
        # first step after a restart on the surface, which came straight back): reject, halve.
        enter = ~c.loc & ends_beyond & (g0 > 0)
        back = ~c.loc & ends_beyond & ~(g0 > 0)
        plain = ~c.loc & passed & (g1 > 0)
        # Located: |g| at round-off of xd, or the Newton correction or the bracket below the
        # resolution of t.
        newton = h - g1 / jnp.where(gp != 0, gp, jnp.inf)
        t_res = 4 * _EPS * (jnp.abs(c.t) + h)
        at_root = (jnp.abs(g1) <= 32 * _EPS * (jnp.abs(c.y[1]) + v)) | (
            jnp.abs(newton - h) <= t_res
        )
        lo = jnp.where(enter, 0.0, jnp.where(c.loc & passed & (g1 > 0), h, c.lo))
        hi = jnp.where(enter | (c.loc & ends_beyond), h, c.hi)
        event = (enter | c.loc) & passed & (at_root | ((hi - lo) <= t_res))
        # Next trial: Newton inside the bracket, else bisection.
        inside = (newton > lo) & (newton < hi)
        h_next = jnp.where(inside, newton, 0.5 * (lo + hi))
        # A locating trial that fails the error test (rare: it is shorter than a step that
        # passed) gives up locating; normal stepping finds the event again.
        lost = c.loc & running & ~passed

        # The event: on the surface, Eq. 9's rule.
        y_e = y1.at[1].set(jnp.broadcast_to(v, y1[1].shape))
        lands = event & (jnp.abs(model.spring(y_e[0])) < mu)
        crosses = event & ~lands

        moved = plain | event
        y = jnp.where(moved, jnp.where(event, y_e, y1), c.y)
        t = jnp.where(moved, jnp.where(plain & clipped, t_max, c.t + h), c.t)
        side = jnp.where(crosses, -c.side, c.side)
        loc = jnp.where(enter | c.loc, ~event & ~lost, False)
        loc = jnp.where(running, loc, c.loc)
        dt_after = jnp.where(enter, dt_ctrl, c.dt_after)
        dt = jnp.where(plain & clipped, c.dt, dt_ctrl)
        dt = jnp.where(back, 0.5 * h, dt)
        dt = jnp.where(event, dt_after, jnp.where(c.loc & ~lost, c.dt, dt))
        dt = jnp.where(running, dt, c.dt)
        # The next step's first stage: FSAL after a plain step, the new side's field after a
        # crossing (its value differs on the surface).
        f_cross = model.slip_field(y, side, "analytic")
        f = jnp.where(crosses, f_cross, jnp.where(moved, f1, c.f))
        nev = c.nev + event
        nloc = jnp.where(c.loc | enter, c.nloc + 1, 0)
        steps = jnp.where(event, 0, c.steps + running)

        amp = jnp.sqrt((y[0] - 1.0) ** 2 + (scale * y[1]) ** 2)
        status = c.status
        status = jnp.where(
            running & moved & (amp > escape_amplitude), HybridStatus.DIVERGED, status
        )
        first = running & (status == _RUNNING)
        status = jnp.where(first & lands, HybridStatus.OK, status)
        running = status == _RUNNING
        status = jnp.where(running & plain & clipped, HybridStatus.MAX_TIME, status)
        running = status == _RUNNING
        status = jnp.where(running & (nev >= max_segments), HybridStatus.MAX_SEGMENTS, status)
        running = status == _RUNNING
        failed = (steps >= max_steps) | (~loc & (dt < dt_min)) | (nloc >= _MAX_LOCATE)
        status = jnp.where(running & failed, HybridStatus.SOLVER_FAILED, status)
        t_land = jnp.where(first & lands, t, c.t_land)
        x_land = jnp.where(first & lands, y[0], c.x_land)
        return _Lanes(
            y=y,
            f=f,
            t=t,
            dt=dt,
            side=side,
            status=status,
            nev=nev,
            steps=steps,
            loc=loc,
            lo=jnp.where(loc, lo, 0.0),
            hi=jnp.where(loc, hi, 0.0),
            h_try=jnp.where(loc, h_next, 0.0),
            dt_after=dt_after,
            nloc=nloc,
            t_land=t_land,
            x_land=x_land,
        )

    return step


def _lane_count(n: int) -> int:
    """Lanes for a batch of ``n`` points (per device): at most 1024, refilled from the queue of
    points as lanes land. Narrow is faster on CPU (the 14 stage arrays stay in cache): the
    200 x 200 map took 1.2 s with 1024 lanes, 1.2 s with 2048, 1.8 s with 4096, 1.35 s with 640
    (2-core machine, one run each)."""
    return min(n, 1024)


def _kernel(pts, rep):
    """Outputs ``(status, t_land, x_land, num_events)`` for the points ``pts`` (N, 2).

    A work queue: ``W = _lane_count(N)`` lanes step together; every ``_REFILL`` steps the lanes
    that have finished write their point's result and take the next points of the queue. Lane
    work varies ~3x across a map (events, distance), so a fixed batch would idle most lanes
    while the slowest finish (measured 41 % busy on the 200 x 200 map); with the queue only the
    last W points share a tail (96 % of the lane-steps busy with 1024 lanes: the queue empties
    after 11 572 of 12 240 steps). A point's arithmetic does not depend on its lane or batch.
    """
    model, settings, t0 = rep
    n = pts.shape[0]
    width = _lane_count(n)
    step = _landing_parts(model, settings)
    dt0 = model.period_hint / 256
    nan = jnp.full(n, jnp.nan)
    out0 = (jnp.full(n, _RUNNING), nan, nan, jnp.zeros(n, int))

    def refill(carry):
        lanes, idx, nxt, out = carry
        fin = (lanes.status != _RUNNING) & (idx < n)
        at = jnp.where(fin, idx, n)  # n: dropped
        vals = (lanes.status, lanes.t_land, lanes.x_land, lanes.nev)
        out = tuple(o.at[at].set(v, mode="drop") for o, v in zip(out, vals))
        new = nxt + jnp.cumsum(fin) - 1
        take = fin & (new < n)
        fresh = _start(model, pts[jnp.where(take, new, 0)], t0, dt0)
        lanes = jax.tree_util.tree_map(
            lambda a, b: jnp.where(take.reshape((1,) * (a.ndim - 1) + (-1,)), b, a), lanes, fresh
        )
        idx = jnp.where(fin, jnp.where(take, new, n), idx)
        return lanes, idx, jnp.minimum(nxt + jnp.sum(fin), n), out

    def body(carry):
        lanes = jax.lax.fori_loop(0, _REFILL, lambda _, c: step(c), carry[0])
        return refill((lanes,) + carry[1:])

    lanes = _start(model, pts[:width], t0, dt0)
    carry = (lanes, jnp.arange(width), jnp.asarray(width), out0)
    carry = refill(carry)  # the points that start stuck or invalid
    carry = jax.lax.while_loop(lambda c: jnp.any(c[1] < n), body, carry)
    return carry[3]


#: Steps between refills of the lanes (a finished lane idles at most this many steps).
_REFILL = 4


@exported_jit
def _run(model, pts, settings, t0, place: Placement | None):
    return shard_batch(_kernel, pts, (model, settings, t0), place=place)


def first_landing(
    model,
    y0s,
    t_max,
    *,
    t0=0.0,
    rtol=1e-11,
    atol=1e-11,
    max_steps=16_384,
    max_segments=4096,
    escape_amplitude=10.0,
    place: Placement | None = None,
):
    """``(status, t_land, x_land, num_events)`` of the rows of ``y0s`` (N, 2), as arrays.

    The batch is padded to a bucket size (as `hybrid_simulate`), so batches of similar sizes
    share one compilation; settings are traced (new values do not recompile).
    """
    y0s = jnp.asarray(y0s, dtype=float).reshape(-1, 2)
    n = y0s.shape[0]
    size = _bucket(n) if place is None else place.round_up(_bucket(n))
    if place is not None and size // place.num_devices > 4096:
        # Keep each device's slice a multiple of 4096 (lane counts shared between sizes).
        size = place.round_up(-(-size // (4096 * place.num_devices)) * 4096 * place.num_devices)
    stuck_row = jnp.stack([jnp.ones(()), jnp.asarray(model.v, float)])
    flat = jnp.concatenate([y0s, jnp.broadcast_to(stuck_row, (size - n, 2))])
    settings = (
        jnp.asarray(t_max, float),
        jnp.asarray(rtol, float),
        jnp.asarray(atol, float),
        jnp.asarray(max_steps),
        jnp.asarray(max_segments),
        jnp.asarray(escape_amplitude, float),
    )
    out = _run(model, put_batch(flat, place), settings, jnp.asarray(t0, float), place)
    return tuple(a[:n] for a in out)
