"""One smooth segment of a reset model: from a state to the next event, located exactly.

The smooth field is integrated (Dopri8, PID control) until ``direction * g(y)`` crosses zero
upwards; the crossing time is found by Newton's method (optimistix) on the solver's dense
output, i.e. to the root finder's tolerance, not to a step. The segment starts at local time
0 (the field is autonomous): at large absolute times the float64 spacing of ``t`` would limit
where Newton can put the event (as in the belt's slip segments). A segment that starts on the
surface does not fire at once: diffrax fires an upcrossing when the sign goes from ``<= 0`` to
``> 0`` between steps, and a reset that leaves ``direction * g > 0`` has to come back below zero
first. With ``variational=True`` the flow's Jacobian ``Phi`` is integrated beside the state
(``Phi' = J Phi``, one solve; the step control sees both).

Kernels take the model as an argument and read only its interface (``vector_field``,
``event``, ``reset``, ``event_direction``): they never import the kind's class.
"""

from __future__ import annotations

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx

from .event import ON_SURFACE_TOL, SIMULTANEOUS_TOL, event_values

#: diffrax result codes (``sol.result``) read here.
_OK = (dfx.RESULTS.successful, dfx.RESULTS.event_occurred)


class Segment(eqx.Module):
    """The end of one smooth segment.

    Attributes:
        tau: the segment's duration (the event time if ``hit``, else ``t1``).
        y_minus: the state there (just before the reset if ``hit``).
        phi: the flow's Jacobian ``d y_minus / d y0`` at fixed time ``tau`` (variational runs
            only, else ``None``).
        hit: whether the event fired.
        ok: whether the solver succeeded (``max_steps``, step-size underflow and non-finite
            arithmetic are failures).
        max_steps: whether it stopped at ``max_steps``.
    """

    tau: jax.Array
    y_minus: jax.Array
    phi: jax.Array | None
    hit: jax.Array
    ok: jax.Array
    max_steps: jax.Array


def event_value(model, y):
    """``direction * g(y)``: negative before the event, crossing zero upwards at it."""
    return model.event_direction * jnp.asarray(model.event(y), dtype=y.dtype)


def _flow_field(model, y0, variational):
    """``(field(y), vector_field(t, u, args), u0, state_of)`` of a segment's solve: the state
    alone, or with ``variational`` the state and ``Phi`` (``Phi' = J Phi`` from the identity);
    ``state_of(u)`` is the state part of ``u``."""

    def field(y):
        return jnp.asarray(model.vector_field(0.0, y, None), dtype=y.dtype)

    if variational:

        def vf(t, u, args):
            y, phi = u
            return field(y), jax.jacfwd(field)(y) @ phi

        return field, vf, (y0, jnp.eye(y0.shape[0], dtype=y0.dtype)), lambda u: u[0]
    return field, (lambda t, y, args: field(y)), y0, (lambda u: u)


def segment(model, y0, t1, *, rtol, atol, max_steps, variational=False) -> Segment:
    """Integrate from ``y0`` (local time 0) to the first event or to ``t1``."""
    field, vf, u0, state_of = _flow_field(model, y0, variational)

    def cond(t, y, args, **kwargs):  # (diffrax's root find passes y= by keyword)
        return event_value(model, state_of(y))

    event = dfx.Event(cond, root_finder=optx.Newton(rtol=rtol, atol=atol), direction=True)
    sol = dfx.diffeqsolve(
        dfx.ODETerm(vf),
        dfx.Dopri8(),
        0.0,
        t1,
        None,
        u0,
        stepsize_controller=dfx.PIDController(rtol=rtol, atol=atol),
        saveat=dfx.SaveAt(t1=True),
        event=event,
        max_steps=max_steps,
        throw=False,
    )
    hit = sol.event_mask if sol.event_mask is not None else jnp.zeros((), bool)
    ok = (sol.result == _OK[0]) | (sol.result == _OK[1])
    tau = sol.ts[-1]
    # The polish: the event state above is the dense output's, whose error on a long step
    # (Dopri8 takes 8 steps per period of a LIF neuron at rtol 1e-12) put the event time off
    # by 1.4e-10 relative, while the step-end values are right to 4e-15. So integrate again to
    # the located time, ending on a step, and take one Newton step of the event function in
    # time from there: the error becomes the square of the dense output's.
    again = dfx.diffeqsolve(
        dfx.ODETerm(vf),
        dfx.Dopri8(),
        0.0,
        jnp.where(tau > 0, tau, t1),
        None,
        u0,
        stepsize_controller=dfx.PIDController(rtol=rtol, atol=atol),
        saveat=dfx.SaveAt(t1=True),
        max_steps=max_steps,
        throw=False,
    )
    ok = ok & (again.result == dfx.RESULTS.successful)
    if variational:
        y_end, phi = again.ys[0][-1], again.ys[1][-1]
    else:
        y_end, phi = again.ys[-1], None
    f_end = field(y_end)
    grad_g = jax.grad(lambda z: event_value(model, z))(y_end)
    dt = -event_value(model, y_end) / jnp.dot(grad_g, f_end)
    # Only a small correction is a polish (a grazing event has no Newton step worth taking).
    dt = jnp.where(hit & jnp.isfinite(dt) & (jnp.abs(dt) <= 1e-3 * tau), dt, 0.0)
    tau = tau + dt
    y_end = y_end + f_end * dt
    ok = ok & jnp.all(jnp.isfinite(y_end))
    return Segment(
        tau=tau,
        y_minus=y_end,
        phi=phi,
        hit=hit & ok,
        ok=ok,
        max_steps=sol.result == dfx.RESULTS.max_steps_reached,
    )


class MultiSegment(eqx.Module):
    """The end of one smooth segment of a model with several events (`segment_multi`).

    Attributes as `Segment`, and ``index``: the event that fired first (-1 if none).
    """

    tau: jax.Array
    y_minus: jax.Array
    phi: jax.Array | None
    hit: jax.Array
    ok: jax.Array
    max_steps: jax.Array
    index: jax.Array


def segment_multi(model, y0, t1, *, rtol, atol, max_steps, variational=False) -> MultiSegment:
    """`segment` for several events (event.py): integrate from ``y0`` (local time 0) to the
    first crossing of any event or to ``t1``.

    diffrax's `Event` with several conditions stops at the first step in which any of them
    changes sign, but root-finds the first *in list order* of those that did, which need not
    be the earliest (an open upstream issue, /work/shared/DIFFRAX-NOTES.md). So the located
    time ``tau`` of event ``k`` is checked: the segment is integrated again to ``tau`` with the
    other events armed (``k``'s disarmed); if one fires before ``tau`` it becomes the candidate
    and the check repeats (at most ``K`` times). The check's solve ends on a step at ``tau``
    and is the one polished (as `segment`), so it costs nothing where no event came earlier."""
    K = len(model.events())
    field, vf, u0, state_of = _flow_field(model, y0, variational)

    # An event whose surface the segment starts on (a reset that leaves the state there, or the
    # state just after a simultaneous instant) reads as positive at t0: it cannot fire as the
    # state leaves the surface, only after it has come back below (as `segment`'s one event).
    on = event_values(model, y0) >= -ON_SURFACE_TOL * (1.0 + jnp.max(jnp.abs(y0)))

    def conds(skip):
        def make(i):
            def cond(t, y, args, *, t0, **kwargs):
                v = event_values(model, state_of(y))[i]
                v = jnp.where(on[i] & (t == t0), 1.0, v)
                return jnp.where(skip == i, -1.0, v)

            return cond

        return tuple(make(i) for i in range(K))

    def solve(t_end, skip):
        return dfx.diffeqsolve(
            dfx.ODETerm(vf),
            dfx.Dopri8(),
            0.0,
            t_end,
            None,
            u0,
            stepsize_controller=dfx.PIDController(rtol=rtol, atol=atol),
            saveat=dfx.SaveAt(t1=True),
            event=dfx.Event(
                conds(skip), root_finder=optx.Newton(rtol=rtol, atol=atol), direction=True
            ),
            max_steps=max_steps,
            throw=False,
        )

    def which(sol):
        mask = jnp.stack([jnp.asarray(m) for m in sol.event_mask])
        return jnp.any(mask), jnp.argmax(mask)

    # One solve in a loop (one compiled solve, not two): the first run from 0 to t1 with every
    # event armed; each later run to the candidate's time with the candidate disarmed.
    def cond_fn(c):
        return c["again"] & (c["iters"] <= K + 1)

    def body(c):
        first = c["iters"] == 0
        s = solve(jnp.where(first, t1, c["tau"]), jnp.where(first, -1, c["k"]))
        fired, j = which(s)
        # A crossing within SIMULTANEOUS_TOL of tau is the same instant (event.py), not an
        # earlier event: it is applied with k's reset, and the candidate stays k.
        tol = SIMULTANEOUS_TOL * jnp.maximum(c["tau"], 1.0)
        earlier = ~first & fired & (s.ts[-1] < c["tau"] - tol)
        new = (first & fired) | earlier
        good = (s.result == _OK[0]) | (s.result == _OK[1])
        return dict(
            k=jnp.where(new, j, c["k"]),
            tau=jnp.where(new, s.ts[-1], c["tau"]),
            again=new & good,
            iters=c["iters"] + 1,
            ok=c["ok"] & good,
            u=jax.tree_util.tree_map(lambda a: a[-1], s.ys),
            hit=c["hit"] | (first & fired),
            max_steps=c["max_steps"] | (s.result == dfx.RESULTS.max_steps_reached),
        )

    c0 = dict(
        k=jnp.asarray(-1),
        tau=jnp.asarray(t1, dtype=y0.dtype),
        again=jnp.asarray(True),
        iters=jnp.asarray(0),
        ok=jnp.asarray(True),
        u=u0,
        hit=jnp.asarray(False),
        max_steps=jnp.asarray(False),
    )
    c = jax.lax.while_loop(cond_fn, body, c0)
    hit = c["hit"]
    k, tau, ok = c["k"], c["tau"], c["ok"] & ~c["again"]
    y_end = state_of(c["u"])
    phi = c["u"][1] if variational else None
    f_end = field(y_end)
    safe_k = jnp.maximum(k, 0)
    vk = lambda z: event_values(model, z)[safe_k]
    grad_g = jax.grad(vk)(y_end)
    dt = -vk(y_end) / jnp.dot(grad_g, f_end)
    dt = jnp.where(hit & jnp.isfinite(dt) & (jnp.abs(dt) <= 1e-3 * tau), dt, 0.0)
    tau = tau + dt
    y_end = y_end + f_end * dt
    ok = ok & jnp.all(jnp.isfinite(y_end))
    return MultiSegment(
        tau=tau,
        y_minus=y_end,
        phi=phi,
        hit=hit & ok,
        ok=ok,
        max_steps=c["max_steps"],
        index=k,
    )
