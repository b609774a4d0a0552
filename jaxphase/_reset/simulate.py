"""`jp.simulate` of a reset model: trajectories through every reset, sampled at output times.

A trajectory is a chain of smooth segments, each from a post-reset state to the next event:
the same segments as the cycle's (segment.py: ``segment`` for one event, ``segment_multi``
for several, the event time located by Newton's method on the dense output and polished on a
step end), closed by the same reset instant (event.py: simultaneous events in the events'
order, then cascades). So a simulated trajectory and the cycle agree on which event fires
and where.

The output times inside a segment are reached by a chain of plain solves (no event armed)
from the segment's start, each ending on a step at its output time: the samples are step-end
values (the solver's accuracy), not the dense output's, and the segment's event search is not
restarted at the output times (a restart just below a surface would read as "on the surface"
and miss the event, event.py rule 3).

**Which side at a reset.** The trajectory is right-continuous: an output time at a reset
(``t_k <= t``) gets the state just *after* it, ``y+``; the state just before it is never
sampled. An output time within the event time's error (~``rtol * t``) of a reset is on either
side, as the reset time itself is.

**Failures** (``ok`` False; the samples from the failing segment's start on are NaN, the
earlier ones are kept): a solver failure (``max_steps``, step-size underflow, non-finite
arithmetic), an event that fired but was not located (``|v(y-)|`` above ``LOCATE_TOL``
times the state's error scale), more than ``max_events`` resets in ``[t0, t1]`` (a Zeno or
runaway trajectory), and a non-finite initial state.

A state that starts on or past an event's surface does not fire that event until it has come
back below it (segment.py), as after a reset.
"""

from __future__ import annotations

import diffrax as dfx
import jax
import jax.numpy as jnp
import numpy as np

from .._aot import exported_jit
from .._hostchecks import no_host_checks
from .event import event_values, instant, simultaneous
from .segment import event_value, segment, segment_multi

#: Resets per trajectory at most (``ok`` False beyond; simulate the rest from the last good
#: state). A cap, so that an accumulating (Zeno) sequence of events ends.
MAX_EVENTS = 100_000
#: An event counts as located where ``|v(y-)| <= LOCATE_TOL * (atol + rtol * max |y-|) *
#: max(1, |grad v(y-)|)``: a root to the solver's error scale (with room: the polished event
#: values are ~1e-3 of it).
LOCATE_TOL = 1e4


def _field(model):
    return lambda t, y, args: jnp.asarray(model.vector_field(0.0, y, None), dtype=y.dtype)


def _advance(model, y, s0, s1, rtol, atol, max_steps):
    """The smooth flow from local time ``s0`` to ``s1 >= s0`` (no event): ``(y(s1), ok)``."""
    sol = dfx.diffeqsolve(
        dfx.ODETerm(_field(model)),
        dfx.Dopri8(),
        s0,
        s1,
        None,
        y,
        stepsize_controller=dfx.PIDController(rtol=rtol, atol=atol),
        saveat=dfx.SaveAt(t1=True),
        max_steps=max_steps,
        throw=False,
    )
    y1 = sol.ys[-1]
    return y1, (sol.result == dfx.RESULTS.successful) & jnp.all(jnp.isfinite(y1))


@exported_jit
@no_host_checks
def _run(model, y0s, bad, ts, rtol, atol, max_steps, max_events):
    several = model.num_events > 1
    num = ts.shape[0]
    n = y0s.shape[1]
    t_end = ts[-1]

    def next_segment(y, span):
        """The segment from ``y`` (local time 0) to the first event or ``span``, the state
        after its reset, and whether the event (if it fired) is located."""
        if several:
            seg = segment_multi(model, y, span, rtol=rtol, atol=atol, max_steps=max_steps)
            k = jnp.maximum(seg.index, 0)
            first = simultaneous(model, seg.y_minus, k, seg.tau)
            y_plus, _, _ = instant(model, seg.y_minus, first)
            vk = lambda z: event_values(model, z)[k]
        else:
            seg = segment(model, y, span, rtol=rtol, atol=atol, max_steps=max_steps)
            y_plus = jnp.asarray(model.reset(seg.y_minus), dtype=y.dtype)
            vk = lambda z: event_value(model, z)
        ym = seg.y_minus
        v, grad = vk(ym), jax.grad(vk)(ym)
        scale = (atol + rtol * jnp.max(jnp.abs(ym))) * jnp.maximum(1.0, jnp.max(jnp.abs(grad)))
        located = jnp.isfinite(v) & (jnp.abs(v) <= LOCATE_TOL * scale)
        return seg, y_plus, located

    def one(y0, bad):
        def cond(c):
            return c["running"]

        def body(c):
            t, y = c["t"], c["y"]
            seg, y_plus, located = next_segment(y, t_end - t)
            hit = seg.hit
            good = seg.ok & (~hit | located)
            # The output times in this segment: [t, t + tau) where it ends at a reset (the
            # time of the reset itself belongs to the next segment, after the reset), all the
            # remaining ones where it reached t1.
            seg_end = jnp.where(hit, t + seg.tau, jnp.inf)

            def s_cond(d):
                j = d["j"]
                return good & d["ok"] & (j < num) & (ts[jnp.minimum(j, num - 1)] < seg_end)

            def s_body(d):
                j = d["j"]
                # Local time in the segment; clipped: an output time at the reset's time may
                # round to just below the segment's start.
                s = jnp.clip(ts[j] - t, d["s"], jnp.where(hit, seg.tau, t_end - t))
                y_s, ok = _advance(model, d["y"], d["s"], s, rtol, atol, max_steps)
                return dict(
                    j=jnp.where(ok, j + 1, j),
                    s=s,
                    y=y_s,
                    ys=d["ys"].at[j].set(jnp.where(ok, y_s, jnp.nan)),
                    ok=ok,
                )

            d = jax.lax.while_loop(
                s_cond, s_body, dict(j=c["j"], s=jnp.zeros_like(t), y=y, ys=c["ys"], ok=good)
            )
            events = c["events"] + hit
            good = d["ok"] & (events <= max_events)
            return dict(
                t=t + seg.tau,
                y=y_plus,
                j=d["j"],
                ys=d["ys"],
                events=events,
                ok=good,
                running=good & hit,
            )

        c0 = dict(
            t=ts[0],
            y=y0,
            j=jnp.asarray(0),
            ys=jnp.full((num, n), jnp.nan, dtype=y0.dtype),
            events=jnp.asarray(0),
            ok=~bad,
            running=~bad,
        )
        c = jax.lax.while_loop(cond, body, c0)
        # Every output time written, or the trajectory failed (NaN from the failure on).
        ok = c["ok"] & (c["j"] == num)
        return c["ys"], ok, c["events"]

    return jax.vmap(one)(y0s, bad)


def _bucket(n: int) -> int:
    return max(8, 1 << (max(n, 1) - 1).bit_length())


def reset_simulate(model, y0s, ts, *, rtol, atol, max_steps, max_events=MAX_EVENTS):
    """The kernel behind `jp.simulate` for reset models (see the module docstring).

    Arguments:
        model: an `AbstractResetOscillator`.
        y0s: initial states, ``(m, n)``.
        ts: output times, increasing, ``ts[0]`` the start.
        rtol, atol, max_steps: each segment's and each sampling solve's (Dopri8, PID).
        max_events: the most resets per trajectory (``ok`` False beyond).

    Returns ``(ys, ok, num_events)``: ``ys`` ``(m, T, n)``, ``ok`` and ``num_events`` (the
    resets applied in ``[t0, t1]``) ``(m,)``.
    """
    ts = jnp.asarray(ts, dtype=float)
    if not isinstance(ts, jax.core.Tracer):
        t_np = np.asarray(ts)
        if t_np.ndim != 1 or t_np.size < 2 or not np.all(np.diff(t_np) > 0):
            raise ValueError(
                f"{type(model).__name__} (a reset model) integrates forward only: the output "
                "times must increase"
            )
    for name, v in (("rtol", rtol), ("atol", atol)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive number, got {v}")
    if not (int(max_events) == max_events and max_events >= 0):
        raise ValueError(f"max_events must be an integer >= 0, got {max_events}")
    args = (jnp.asarray(float(rtol)), jnp.asarray(float(atol)), int(max_steps))
    cap = jnp.asarray(int(max_events))
    if any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves((model, y0s))):
        # Under jit / vmap (of the states or of the model's parameters): the same kernel,
        # traced, without the host's padding.
        y0s = jnp.asarray(y0s, dtype=float)
        bad = ~jnp.all(jnp.isfinite(y0s), axis=1)
        safe = jnp.where(bad[:, None], jnp.asarray(model.default_y0, dtype=float), y0s)
        return _run(model, safe, bad, ts, *args, cap)
    y0s = np.asarray(y0s, dtype=float)
    m, n = y0s.shape
    bad = ~np.all(np.isfinite(y0s), axis=1)
    # Padded to a bucket size (similar batch sizes share one compilation); non-finite rows are
    # swapped for a harmless state and not run (a NaN lane would run its max_steps).
    size = _bucket(m)
    safe = np.where(bad[:, None], np.asarray(model.default_y0, dtype=float)[None], y0s)
    pad = np.broadcast_to(np.asarray(model.default_y0, dtype=float), (size - m, n))
    ys, ok, events = _run(
        model,
        jnp.asarray(np.concatenate([safe, pad])),
        jnp.asarray(np.concatenate([bad, np.ones(size - m, bool)])),
        ts,
        *args,
        cap,
    )
    return ys[:m], ok[:m], events[:m]


def simulate_hook(model, y0s, ts, *, args, solver, rtol, atol, max_steps):
    """`AbstractResetOscillator._simulate`: `jp.simulate`'s arguments -> `reset_simulate`'s,
    ``(ys, ok)``."""
    if args is not None:
        raise ValueError(
            f"args does not apply to {type(model).__name__} (the model's fields are its parameters)"
        )
    if solver is not None and type(solver) is not dfx.Dopri8:
        raise ValueError(
            f"solver does not apply to {type(model).__name__} (a reset model): its segments are "
            "integrated with Dopri8 and their events located by Newton's method (pass rtol/atol)"
        )
    if model.num_events > 1:
        from .event import check_events

        check_events(model)
    elif model.event_direction not in (1, -1):
        raise ValueError(
            f"{type(model).__name__}.event_direction must be +1 or -1, got "
            f"{model.event_direction!r}"
        )
    ys, ok, _ = reset_simulate(model, y0s, ts, rtol=rtol, atol=atol, max_steps=max_steps)
    return ys, ok
