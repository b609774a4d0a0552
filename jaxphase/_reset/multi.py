"""The limit cycle of a model with several reset events (event.py): a sequence of segments.

Phase zero is the state just after a reset of **event 0** (the first of ``model.events()``,
the first ``global`` line of an .ode file). The cycle is the sequence of smooth segments
between consecutive resets, ``y+_0 -> y-_1 -> y+_1 -> ... -> y-_m`` with the last reset
(``R(y-_m) = y+_0``) one of event 0; the events in between may be any, event 0 included only
at the end (the period is the time between two resets of event 0; a cycle on which event 0
fires twice is found as the map's fixed point only if the second returns to ``y+_0``, else it
is NOT_PERIODIC over the first return -- choose event 0 as one that fires once per period).

``y+_0`` is the fixed point of the composite return map ``P`` (the segments and resets from
one reset of event 0 to the next), found as for one event (cycle.py): a few iterations of
``P``, then Newton with ``DP = prod_i DR_i (I - f-_i grad_i^T / (grad_i . f-_i)) Phi_i``. The
monodromy is ``prod_i S_i Phi_i`` (``S_i`` each reset's saltation matrix). The iPRC: ``Z(0+)``
the left eigenvector of the monodromy for 1, normalised to ``Z . f = omega``; backward through
the segments, ``Z(t_i-) = S_i^T Z(t_i+)`` at each reset and the adjoint equation in between
(``Z(start_i+) = Phi_i^T Z(end_i-)``): ``Z`` jumps at every reset (`ResetCycle.jumps`).

SUCCESS as for one event: closure, the trivial multiplier, stability, the normalisation; and
no reset on the cycle at which two events cross at the same instant (the return map is not
differentiable there: SOLVER_FAILED with that reason). Cascades (a reset that pushes the state
across another event's surface, event.py) are smooth where the reset lands strictly past the
surface and are allowed.
"""

from __future__ import annotations

import diffrax as dfx
import jax
import jax.numpy as jnp
import numpy as np

from .._aot import exported_jit
from .._hostchecks import no_host_checks
from .._interp import PhaseJumps
from .._status import CycleStatus
from .cycle import (
    _FIXED_POINT_ITERATIONS,
    ResetCycle,
    _adjoint_start,
    _conclude,
    _converge,
    _failed,
    _host,
    _inputs,
    _multipliers,
    _normalisation_error,
    _scale,
    _segment_failure,
    _verdict,
    sample_arc,
)
from .event import event_values, instant, instant_map, simultaneous
from .saltation import reset_saltation_matrix
from .segment import segment_multi

_TWO_PI = 2 * np.pi
#: Resets per period at most (a cycle with more is reported NO_OSCILLATION: event 0 did not
#: come back).
MAX_RESETS_PER_PERIOD = 64


@exported_jit
@no_host_checks
def _step_multi(model, y, t1, rtol, atol, max_steps):
    """One segment and the reset instant that ends it, with the Jacobians."""
    seg = segment_multi(model, y, t1, rtol=rtol, atol=atol, max_steps=max_steps, variational=True)
    ym = seg.y_minus
    k = jnp.maximum(seg.index, 0)
    first = simultaneous(model, ym, k, seg.tau)
    yp, applied, rounds = instant(model, ym, first)
    f = lambda z: jnp.asarray(model.vector_field(0.0, z, None), dtype=z.dtype)
    f_minus, f_plus = f(ym), f(yp)
    grad_g = jax.grad(lambda z: event_values(model, z)[k])(ym)
    DR = jax.jacfwd(lambda z: instant_map(model, z, rounds))(ym)
    n = y.shape[0]
    dg = jnp.dot(grad_g, f_minus)
    proj = jnp.eye(n) - jnp.outer(f_minus, grad_g) / dg
    return dict(
        P=yp,
        DP=DR @ proj @ seg.phi,
        S=reset_saltation_matrix(f_minus, f_plus, DR, grad_g),
        phi=seg.phi,
        tau=seg.tau,
        y_minus=ym,
        f_minus=f_minus,
        f_plus=f_plus,
        dg=dg,
        index=seg.index,
        applied=applied,
        simultaneous=jnp.sum(first) > 1,
        hit=seg.hit,
        ok=seg.ok,
        max_steps=seg.max_steps,
    )


@exported_jit
@no_host_checks
def _sample_piece(model, y_start, tau, Z_end, ts, rtol, atol):
    """States and Z of one segment at the local times ``ts`` (``(M + 1,)``, non-decreasing in
    [0, tau], the last ``tau``), as cycle.py's ``_sample``: one forward solve; the adjoint
    backward in chunks, each restarted from the forward states (so the backward state does not
    drift along contracting directions)."""
    f = lambda z: jnp.asarray(model.vector_field(0.0, z, None), dtype=z.dtype)
    ctrl = dfx.PIDController(rtol=rtol, atol=atol, dtmax=jnp.maximum(tau, 1e-300) / 64)
    states, Z, z_start, ok = sample_arc(f, y_start, tau, Z_end, ts, ctrl)
    num = ts.shape[0] - 1
    return states[:num], Z, states[num], z_start, ok


def _slope(model, y, z, omega):
    f = lambda q: jnp.asarray(model.vector_field(0.0, q, None), dtype=q.dtype)
    return np.asarray(-jax.vjp(f, jnp.asarray(y))[1](jnp.asarray(z))[0]) / omega


def _period(run, y):
    """The segments from ``y`` (just after a reset of event 0) to the next reset of event 0."""
    steps = []
    for _ in range(MAX_RESETS_PER_PERIOD):
        step = run(y)
        bad = _segment_failure(step)
        if bad is not None:
            return None, bad
        steps.append(step)
        y = step["P"]
        if bool(step["applied"][0]):
            return steps, None
    return None, CycleStatus.NO_OSCILLATION


def _compose(steps):
    DP = np.eye(steps[0]["DP"].shape[0])
    M = np.eye(DP.shape[0])
    for s in steps:
        DP = s["DP"] @ DP
        M = s["S"] @ s["phi"] @ M
    return DP, M


def multi_cycle(
    model, *, y0, period_guess, rtol, atol, num_points, max_steps, newton_tol, throw
) -> ResetCycle:
    """The kernel behind `find_limit_cycle` for models with several events (module docstring).

    ``period_guess`` sets each segment's search window (``1000 * period_guess``) as for one
    event."""
    n = model.n
    y, t1, tols = _inputs(model, y0, period_guess, num_points, rtol, atol)
    run = lambda y: _host(_step_multi(model, jnp.asarray(y), t1, *tols, int(max_steps)))
    # The first reset of event 0 from y0 (other events may fire before it), then transients.
    y, steps, bad = _converge(
        lambda y: _period(run, y),
        y,
        1 + _FIXED_POINT_ITERATIONS,
        lambda steps: _compose(steps)[0],
        newton_tol,
    )
    if bad is not None:
        return _failed(n, num_points, bad, throw)
    m = len(steps)
    taus = np.array([float(s["tau"]) for s in steps])
    T = float(np.sum(taus))
    starts = np.concatenate([[0.0], np.cumsum(taus)[:-1]])
    omega = _TWO_PI / T
    _, M = _compose(steps)
    mults = _multipliers(M)
    last = steps[-1]
    Z0 = _adjoint_start(M, last["f_plus"], omega)
    # Backward through the segments: Z just before each reset, Z just after the previous one.
    Z_end = [None] * m
    z = Z0
    for i in reversed(range(m)):
        Z_end[i] = steps[i]["S"].T @ z
        z = steps[i]["phi"].T @ Z_end[i]
    # The samples: the uniform phase grid, each point in its own segment.
    grid = T * np.arange(num_points) / num_points
    seg_of = np.clip(np.searchsorted(starts, grid, side="right") - 1, 0, m - 1)
    states = np.zeros((num_points, n))
    Z = np.zeros((num_points, n))
    y_start = y
    closure, ok = 0.0, True
    starts_y = [y] + [s["P"] for s in steps[:-1]]
    for i, s in enumerate(steps):
        sel = np.nonzero(seg_of == i)[0]
        local = np.full(num_points + 1, taus[i])
        local[: sel.size] = np.clip(grid[sel] - starts[i], 0.0, taus[i])
        st, zz, y_end, _, good = _sample_piece(
            model,
            jnp.asarray(starts_y[i]),
            jnp.asarray(taus[i]),
            jnp.asarray(Z_end[i]),
            jnp.asarray(local),
            *tols,
        )
        ok = ok and bool(good)
        states[sel] = np.asarray(st)[: sel.size]
        Z[sel] = np.asarray(zz)[: sel.size]
        # Closure, segment by segment: the sampled segment's end, through the same resets.
        y_next = np.asarray(instant_map(model, jnp.asarray(y_end), _rounds(model, s["y_minus"], s)))
        target = y_start if i == m - 1 else steps[i]["P"]
        closure = max(closure, float(np.max(np.abs(y_next - target) / _scale(target, y_end))))
    f = lambda q: np.asarray(model.vector_field(0.0, jnp.asarray(q), None))
    vel = np.asarray(
        jax.vmap(lambda q: jnp.asarray(model.vector_field(0.0, q, None)))(jnp.asarray(states))
    )
    fwd = jax.vmap(lambda q, w: -jax.vjp(lambda p: model.vector_field(0.0, p, None), q)[1](w)[0])
    dZ = np.asarray(fwd(jnp.asarray(states), jnp.asarray(Z))) / omega
    norm_err = _normalisation_error(Z, vel, omega)
    # The jumps: each reset's phase (the phase-zero reset listed at 0) and one-sided values.
    ends = starts + taus
    theta_j = np.concatenate([[0.0], omega * ends[:-1]])
    order = [m - 1] + list(range(m - 1))  # reset i ends segment i; the last is at phase 0
    # Z just after reset i is Z at the start of segment i + 1 (the last reset's is Z(0+)).
    z_after = {m - 1: Z0}
    for i in range(m - 1):
        z_after[i] = steps[i + 1]["phi"].T @ Z_end[i + 1]
    yb = [steps[i]["y_minus"] for i in order]
    ya = [steps[i]["P"] for i in order]
    zb = [Z_end[i] for i in order]
    za = [z_after[i] for i in order]
    jumps = PhaseJumps(
        theta=jnp.asarray(theta_j),
        before=jnp.asarray(np.stack(zb)),
        after=jnp.asarray(np.stack(za)),
        slope_before=jnp.asarray(np.stack([_slope(model, p, q, omega) for p, q in zip(yb, zb)])),
        slope_after=jnp.asarray(np.stack([_slope(model, p, q, omega) for p, q in zip(ya, za)])),
    )
    state_jumps = PhaseJumps(
        theta=jnp.asarray(theta_j),
        before=jnp.asarray(np.stack(yb)),
        after=jnp.asarray(np.stack(ya)),
        slope_before=jnp.asarray(np.stack([f(p) for p in yb]) / omega),
        slope_after=jnp.asarray(np.stack([f(p) for p in ya]) / omega),
    )
    verdict = _verdict(
        bool(ok) and np.all(np.isfinite(Z)) and np.isfinite(closure),
        all(float(s["dg"]) > 0 for s in steps),
        mults,
        closure,
        norm_err,
        simultaneous=any(bool(s["simultaneous"]) for s in steps),
    )
    return _conclude(
        verdict,
        n,
        num_points,
        throw,
        dict(
            period=T,
            y0=y,
            states=states,
            velocities=vel,
            Z=Z,
            floquet_multipliers=mults,
            monodromy=M,
            closure_error=closure,
            normalisation_error=norm_err,
            y_minus=last["y_minus"],
            velocity_minus=last["f_minus"],
            Z_minus=Z_end[m - 1],
            saltation=last["S"],
            Z_slopes=dZ,
            Z_minus_slope=_slope(model, last["y_minus"], Z_end[m - 1], omega),
            event_index=np.array([int(s["index"]) for s in steps]),
            saltations=np.stack([s["S"] for s in steps]),
        ),
        jumps=jumps,
        state_jumps=state_jumps,
    )


def _rounds(model, y_minus, step):
    """The cascade rounds of a step's instant, recomputed from its pre-reset state."""
    k = jnp.maximum(jnp.asarray(int(step["index"])), 0)
    tau = jnp.asarray(float(step["tau"]))
    first = simultaneous(model, jnp.asarray(y_minus), k, tau)
    return instant(model, jnp.asarray(y_minus), first)[2]
