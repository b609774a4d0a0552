"""Asymptotic phase of a reset model, from the times of a trajectory's resets.

A trajectory from ``y`` reaches its k-th reset at time ``t_k``, at the post-reset state
``y_k``. Near phase zero the phase is linear in the distance to ``y+`` (the cycle's phase-zero
state): ``theta(y_k) = Z(0+) . (y_k - y+) + O(|y_k - y+|^2)``, and the phase advances by
``omega t`` along trajectories, so

    theta(y) = Z(0+) . (y_k - y+) - omega t_k   (mod 2 pi),

an estimate whose error falls like the square of the distance, i.e. like ``|mu|^(2k)`` with
``mu`` the largest non-trivial multiplier. For a reset to a fixed state (an integrate-and-fire
neuron) ``y_k = y+`` from the first reset on, and the phase is ``-omega t_1`` exactly: the time
to threshold gives the phase. A point is CONVERGED after at least two resets, once the post-
reset state is within 1e-3 of ``y+`` (per component scale, as the cycle's closure) and the
estimate's change times a geometric tail factor ``r / (1 - r)`` (``r`` the larger of the
observed ratio of changes and ``mu^2``) is below ``phase_tol``; ``error`` is that bound (the integration error of the event times, ~``rtol * t_k``, is not added: keep ``rtol``
well below ``phase_tol / (omega * max_periods * T)``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .._aot import exported_jit
from .._hostchecks import no_host_checks
from .._phase import AsymptoticPhase
from .._status import PhaseStatus
from .event import instant, simultaneous
from .segment import segment, segment_multi

_TWO_PI = 2 * np.pi
_RUNNING = -1
#: A converged point's post-reset state is this close to ``y+`` (per component scale).
CAPTURE = 1e-3


@exported_jit
@no_host_checks
def _phases(model, y0s, bad, y_star, Z0, omega, mu2, scale, t_max, tols, max_steps, max_resets):
    rtol, atol, phase_tol = tols
    several = model.num_events > 1

    def one(y0, bad):
        def cond(c):
            return c["status"] == _RUNNING

        def body(c):
            if several:
                # Several events (event.py): the phase is read at the resets of event 0 only;
                # the other resets just carry the state on.
                seg = segment_multi(
                    model, c["y"], t_max - c["t"], rtol=rtol, atol=atol, max_steps=max_steps
                )
                ev = jnp.maximum(seg.index, 0)
                first = simultaneous(model, seg.y_minus, ev, seg.tau)
                y, applied, _ = instant(model, seg.y_minus, first)
                is0 = applied[0]
            else:
                seg = segment(
                    model,
                    c["y"],
                    t_max - c["t"],
                    rtol=rtol,
                    atol=atol,
                    max_steps=max_steps,
                )
                y = jnp.asarray(model.reset(seg.y_minus), dtype=y0.dtype)
                is0 = jnp.asarray(True)
            t = c["t"] + seg.tau
            k = c["k"] + is0
            n_seg = c["n_seg"] + 1
            theta = jnp.mod(jnp.dot(Z0, y - y_star) - omega * t, _TWO_PI)
            dist = jnp.max(jnp.abs(y - y_star) / scale)
            dth = jnp.abs(jnp.mod(theta - c["theta"] + jnp.pi, _TWO_PI) - jnp.pi)
            # The tail of the geometric sequence of changes: its ratio is at least the cycle's
            # mu^2 (the estimate's error is quadratic in the distance, which contracts by the
            # largest non-trivial multiplier per period) and the observed one; capped at 0.999
            # so that changes at round-off (a LIF's are ~1e-13 after the first reset) end.
            ratio = dth / c["dth"]
            r = jnp.where(jnp.isfinite(ratio), jnp.maximum(ratio, mu2), mu2)
            r = jnp.clip(r, 0.0, 0.999)
            err = dth * jnp.maximum(r / (1 - r), 1.0)
            done = is0 & (k >= 2) & (dist <= CAPTURE) & (err <= phase_tol)
            status = jnp.where(
                ~seg.ok,
                PhaseStatus.SOLVER_FAILED,
                jnp.where(
                    ~seg.hit,
                    PhaseStatus.MAX_TIME,
                    jnp.where(
                        done,
                        PhaseStatus.CONVERGED,
                        jnp.where(n_seg >= max_resets, PhaseStatus.MAX_TIME, _RUNNING),
                    ),
                ),
            )
            # A converged point keeps its estimate; a failed one keeps the last good values.
            live = seg.ok & seg.hit
            read = live & is0  # a new phase estimate (a reset of event 0)
            return dict(
                y=jnp.where(live, y, c["y"]),
                t=jnp.where(live, t, c["t"]),
                k=k,
                n_seg=n_seg,
                theta=jnp.where(read, theta, c["theta"]),
                dth=jnp.where(read, dth, c["dth"]),
                err=jnp.where(read, err, c["err"]),
                dist=jnp.where(read, dist, c["dist"]),
                status=status,
            )

        c0 = dict(
            y=jnp.where(bad, y_star, y0),
            t=jnp.zeros(()),
            k=jnp.zeros((), int),
            n_seg=jnp.zeros((), int),
            theta=jnp.full((), jnp.nan),
            dth=jnp.full((), jnp.nan),
            err=jnp.full((), jnp.nan),
            dist=jnp.full((), jnp.nan),
            status=jnp.where(bad, PhaseStatus.INVALID_INPUT, _RUNNING),
        )
        c = jax.lax.while_loop(cond, body, c0)
        ok = c["status"] == PhaseStatus.CONVERGED
        return (
            jnp.where(ok, c["theta"], jnp.nan),
            c["status"],
            jnp.where(ok, c["err"], jnp.nan),
            c["t"],
            c["dist"],
        )

    return jax.vmap(one)(y0s, bad)


def _bucket(n: int) -> int:
    return max(8, 1 << (n - 1).bit_length())


def reset_phase(model, cycle, y0s, *, rtol, atol, phase_tol, max_periods, max_steps):
    """The kernel behind `asymptotic_phase` for reset models (see the module docstring).

    Returns an `AsymptoticPhase` (``time``: the time of the last reset used; ``distance``: the
    post-reset state's distance to ``y+`` there). Statuses: CONVERGED; MAX_TIME (no converged
    estimate within ``max_periods`` periods, including trajectories that never reach the event
    again, e.g. that settle on an equilibrium below threshold); SOLVER_FAILED; INVALID_INPUT
    (NaN or inf)."""
    y0s = np.asarray(y0s, dtype=float)
    n = model.n
    if y0s.ndim == 0 or y0s.shape[-1] != n:
        raise ValueError(
            f"y0s must have shape (..., {n}) for {type(model).__name__}, got {y0s.shape}"
        )
    for name, v in (("rtol", rtol), ("atol", atol), ("phase_tol", phase_tol)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive number, got {v}")
    if not (np.isfinite(max_periods) and max_periods > 0):
        raise ValueError(f"max_periods must be a positive number, got {max_periods}")
    batch = y0s.shape[:-1]
    flat = y0s.reshape(-1, n)
    m = flat.shape[0]
    size = _bucket(max(m, 1))
    bad = ~np.all(np.isfinite(flat), axis=1)
    pad = np.broadcast_to(np.asarray(cycle.y0), (size - m, n))
    flat = np.concatenate([np.where(bad[:, None], 0.0, flat), pad])
    bad = np.concatenate([bad, np.zeros(size - m, bool)])
    y_star = np.asarray(cycle.y0)
    scale = np.maximum(
        np.maximum(np.abs(y_star), np.abs(cycle.y_minus)), np.abs(y_star - cycle.y_minus)
    )
    scale = np.where(scale > 0, scale, 1.0)
    T = float(cycle.period)
    mults = np.asarray(cycle.floquet_multipliers)
    out = _phases(
        model,
        jnp.asarray(flat),
        jnp.asarray(bad),
        jnp.asarray(y_star),
        jnp.asarray(cycle.Z[0]),
        jnp.asarray(_TWO_PI / T),
        jnp.asarray(float(np.max(np.abs(mults[1:]), initial=0.0)) ** 2),
        jnp.asarray(scale),
        jnp.asarray(float(max_periods) * T),
        tuple(jnp.asarray(float(v)) for v in (rtol, atol, phase_tol)),
        int(max_steps),
        # Resets allowed: per period, those of the cycle (several events: its segments).
        jnp.asarray(
            (int(np.ceil(max_periods)) + 2)
            * (1 if cycle.event_index is None else int(cycle.event_index.shape[0]))
        ),
    )
    phase, status, err, t, dist = (np.asarray(a)[:m].reshape(batch) for a in out)
    return AsymptoticPhase(
        phase=jnp.asarray(phase),
        status=jnp.asarray(status),
        error=jnp.asarray(err),
        time=jnp.asarray(t),
        distance=jnp.asarray(dist),
    )
