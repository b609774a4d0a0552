"""The first guess of the shooting: the transient, then the period and the phase-zero state from
upward crossings of the phase condition, located exactly."""

from __future__ import annotations

import diffrax as dfx
import jax
import jax.numpy as jnp

from .._aot import exported_jit, small_model
from .._hostchecks import no_host_checks
from .._integrate import solve
from .._rk import SUCCESSFUL, rk_solve
from .._status import CycleStatus
from .flow import _as_result, _lean, _solve_code


def _upward_crossings(ts, gs):
    """Interpolated times of upward zero crossings of the samples ``gs``; NaN elsewhere."""
    g0, g1 = gs[:-1], gs[1:]
    hit = (g0 < 0) & (g1 >= 0)
    frac = jnp.where(hit, -g0 / jnp.where(hit, g1 - g0, 1.0), 0.0)
    return hit, frac


#: Samples per window of the crossing scan, and how often the window may double.
_SAMPLES = 4096
_DOUBLINGS = 8


def _analyse_window(model, ys, W, phase_condition, args):
    """Upward crossings of ``g`` on the samples of one window ``[0, W]``: the last one, the
    latest earlier one closest to it in state (one period before), and whether they are a
    usable pair (two crossings, comparable states, the trajectory still moving)."""
    k = ys.shape[0]
    dt = W / (k - 1)
    idx = jnp.arange(k - 1)
    gs = jax.vmap(lambda yy: phase_condition.g(model, yy, args))(ys)
    hit, frac = _upward_crossings(None, gs)
    yc = ys[:-1] + frac[:, None] * (ys[1:] - ys[:-1])
    scale = jnp.max(jnp.ptp(ys, axis=0))
    moving = jnp.isfinite(scale) & (scale > 1e-6 * (1 + jnp.max(jnp.abs(ys))))
    last = jnp.max(jnp.where(hit, idx, -1))
    dist = jnp.where(hit & (idx < last), jnp.linalg.norm(yc - yc[last], axis=1), jnp.inf)
    dmin = jnp.min(dist)
    prev = jnp.max(jnp.where(dist <= dmin + 1e-3 * scale, idx, -1))
    # "Comparable": within 5 % of the orbit's size. A slowly converging transient (a weakly
    # attracting cycle) fails this at first; the next, longer window runs on from where this one
    # ended, so the transient goes on too.
    ok = (last >= 0) & (prev >= 0) & (dmin <= 0.05 * scale) & moving
    # A uniform drift: no crossing and the same velocity (to 1e-4 relative) across the whole
    # window, so the motion is a straight line that no longer window will close (XPPAUT's
    # kuramot100.ode: 100 phases locked into one rotation, unbounded, the velocities within
    # 7e-6 of each other after the transient; the windows doubled to 2^9 times the hint, an
    # hour at 10^4 sines per evaluation). The guess then stops: no oscillation. (A smooth
    # field is constant along a window's path only on such a drift; a piecewise-constant
    # field's straight segments are the non-smooth kinds'.)
    vs = jax.vmap(lambda yy: model.vector_field(0.0, yy, args))(
        ys[jnp.linspace(0, k - 1, 16).astype(int)]
    )
    speed = jnp.max(jnp.abs(vs[0]))
    drift = ~jnp.any(hit) & jnp.all(jnp.isfinite(vs)) & (speed > 0)
    drift = drift & (jnp.max(jnp.abs(vs - vs[0])) <= 1e-4 * speed)
    return dict(
        hit=hit, frac=frac, yc=yc, dt=dt, last=last, prev=prev, ok=ok, moving=moving, drift=drift
    )


#: The divisors m of the matched lag that `_lag_divisor` tries.
_DIVISORS = 16


def _recurrence(ys, dt, lag):
    """The upper quartile over the window's samples of the distance between the state and the
    state ``lag`` later (linearly interpolated between samples), per component in units of the
    component's range on the window: small where ``lag`` is a period of the samples. A quantile,
    not the mean: a sample inside a spike the samples do not resolve misses by the spike's size
    even at the period; the upper quartile, not the median: a cycle that rests near a ghost for
    most of its period (a SNIC) would recur after half its period on most samples."""
    k, n = ys.shape
    span = jnp.ptp(ys, axis=0)
    unit = jnp.where(span > 0, span, 1.0)
    shift = lag / dt
    i0 = jnp.floor(shift).astype(int)
    f = shift - i0
    idx = jnp.arange(k)
    j = jnp.clip(idx + i0, 0, k - 2)
    later = (1 - f) * ys[j] + f * ys[j + 1]
    d = jnp.max(jnp.abs(later - ys) / unit, axis=1)
    return jnp.nanquantile(jnp.where(idx + i0 + 1 < k, d, jnp.nan), 0.75)


def _lag_divisor(ys, dt, lag):
    """``m >= 1`` such that ``lag / m`` is the period, where the best-matching crossings
    (``lag`` apart) are a multiple of it.

    Where one sample spans a fast spike (XPPAUT's fieldnoy.ode: x up to 1e5 within 0.15 time
    units, samples 1 time unit apart, and the stiff slow phase adds spurious crossings of the
    maximum of x) the interpolated crossing states err by the size of the spike, and the
    closest match was 9 T (which Kvaerno5 could not integrate at 1e-12 within max_steps). The
    whole window tells: the largest m <= 16 at which the samples recur after ``lag / m`` as
    well as after ``lag`` (`_recurrence` within twice it, and below 1e-2) divides the lag. A distinct
    loop of a period-doubled orbit recurs worse after half its period than after the whole,
    and the lag stands; a wrong divisor would only start Newton at a shorter period, which the
    SUCCESS checks (closure, the trivial multiplier) then judge."""
    whole = _recurrence(ys, dt, lag)
    ms = jnp.arange(1, _DIVISORS + 1)
    parts = jax.vmap(lambda m: _recurrence(ys, dt, lag / m))(ms)
    good = (parts <= 2 * whole + 1e-12) & (parts <= 1e-2) & (lag / ms > 2 * dt)
    return jnp.where(jnp.isfinite(whole) & (lag > 0), jnp.max(jnp.where(good, ms, 1)), 1)


#: The most Newton-bisection iterations of `_refine_crossing` (bisection alone: 2^-48 of dt).
_REFINE_ITERATIONS = 48


def _refine_crossing(
    model, y_start, dt, t_guess, phase_condition, args, solver, max_steps, go=True
):
    """``(t, y, found)``: the exact crossing of ``g`` after the sample ``y_start`` (``g < 0``),
    which the samples put in ``(0, dt]`` near ``t_guess``; not tried where ``go`` is False (the
    samples' own integration failed). Sampled crossings are only good to the sample spacing,
    which for relaxation cycles is longer than the fast jumps (Van der Pol mu = 30: period guess
    off by 0.02, outside Newton shooting's basin of ~1 / mu).

    Safeguarded Newton in time on the flow itself, ``t <- t - g / (dg/dt)``, each iterate a
    short integration from ``y_start``, inside a bracket where ``g`` changes sign (bisection
    where Newton leaves it); the bracket's upper end is ``dt`` (or ``2 dt``, where the
    re-integration at 1e-11 puts the crossing just past the sample). One plain solve in a loop:
    a diffrax event (the earlier form) was half of the first guess's compilation."""

    def flow(t):
        if _lean(solver):
            field = lambda tt, yy: model.vector_field(tt, yy, args)
            kw = dict(solver=solver, rtol=1e-11, atol=1e-11, max_steps=max_steps)
            y, _, code, _ = rk_solve(field, y_start, 0.0, t, **kw)
            return y, code == SUCCESSFUL
        s = solve(
            model,
            y_start,
            0.0,
            t,
            args=args,
            solver=solver,
            rtol=1e-11,
            atol=1e-11,
            max_steps=max_steps,
        )
        return s.ys[-1], s.result == dfx.RESULTS.successful

    def at(t):
        y, solved = flow(t)
        gy, dg = jax.jvp(
            lambda yy: phase_condition.g(model, yy, args),
            (y,),
            (model.vector_field(t, y, args),),
        )
        ok = solved & jnp.isfinite(gy) & jnp.all(jnp.isfinite(y))
        return y, gy, dg, ok

    def body(c):
        i, lo, hi, bracketed, t, _, _, _, _ = c
        y, gy, dg, ok = at(t)
        up = ok & (gy >= 0)
        lo = jnp.where(ok & ~up, t, lo)
        hi = jnp.where(up, t, hi)
        bracketed = bracketed | up
        newton = t - gy / dg
        inside = ok & jnp.isfinite(newton) & (newton > lo) & (newton <= hi)
        # The first iterate is the sample's end dt (it sets the bracket), the second the
        # samples' linear interpolation, later ones Newton's.
        guess_ok = (i == 0) & (t_guess > lo) & (t_guess < hi)
        nxt = jnp.where(guess_ok, t_guess, jnp.where(inside, newton, 0.5 * (lo + hi)))
        # Integrations at 1e-11 move the steps with t: g is known to ~1e-11, so is the root.
        converged = bracketed & ok & (jnp.abs(nxt - t) <= 1e-9 * dt) & ~guess_ok
        return i + 1, lo, hi, bracketed, nxt, t, y, ok, converged

    def cond(c):
        # A failed integration (max_steps on a stiff cycle) would fail again at the next
        # iterate: stop there (not found) rather than pay for up to _REFINE_ITERATIONS of them.
        i, ok, converged = c[0], c[-2], c[-1]
        return (i < _REFINE_ITERATIONS) & ok & ~converged

    false = jnp.asarray(False)
    init = (jnp.asarray(0), jnp.zeros_like(dt), 2 * dt, false, dt, dt, y_start, go, false)
    _, _, _, _, _, t, y, _, found = jax.lax.while_loop(cond, body, init)
    return t, y, found


def _initial_guess(model, y0, T_hint, phase_condition, args, solver, max_steps, transient_periods):
    """Run off the transient, then estimate period and phase-zero state from crossings of g.

    The crossings are scanned on a window of ``4 T_hint`` after the transient; while it holds no
    usable pair of crossings (the period is longer than the hint thought, or the transient is
    still converging) the integration runs on over a window twice as long, up to ``2^8`` times.
    The chosen crossings are then located exactly (`_refine_crossing`).

    Returns ``(y_guess, T_guess, oscillating, code, steps)`` with ``code`` a `CycleStatus` of
    the integrations (SUCCESS, MAX_STEPS or SOLVER_FAILED) and ``steps`` the number of steps the
    solver took over all windows (transient included): run with an explicit and an implicit
    solver from the same start, the two counts tell whether the model is stiff
    (`find_limit_cycle`'s stiff fallback).
    """
    # A guess only: nothing here is differentiated (the period's gradient comes from the
    # implicit function theorem at the Newton solution), and the window loop cannot be.
    if T_hint is None:
        T_hint = jnp.asarray(model.period_hint, dtype=float)
    model, y0, T_hint = jax.lax.stop_gradient((model, y0, T_hint))
    k = _SAMPLES

    def window(y, W, tol):
        if _lean(solver):
            # The lean loop (jaxphase/_rk.py): the same steps and samples as diffeqsolve.
            field = lambda t, yy: model.vector_field(t, yy, args)
            ts = jnp.linspace(0.0, W, k)
            kw = dict(solver=solver, rtol=tol, atol=tol, max_steps=max_steps, ts=ts)
            _, ys, code, steps = rk_solve(field, y, 0.0, W, **kw)
            return ys, _solve_code(_as_result(code)), steps
        s = solve(
            model,
            y,
            0.0,
            W,
            args=args,
            solver=solver,
            rtol=tol,
            atol=tol,
            saveat=dfx.SaveAt(ts=jnp.linspace(0.0, W, k)),
            max_steps=max_steps,
        )
        return s.ys, _solve_code(s.result), s.stats["num_steps"]

    # Iteration 0 is the transient (at 1e-8; its samples are not analysed), then windows at
    # 1e-9: one solve in the loop, where a separate transient solve was one more to compile.
    def body(c):
        it, y, W, _, _, _, _, _, steps = c
        ys, code, n = window(y, W, jnp.where(it == 0, 1e-8, 1e-9))
        info = _analyse_window(model, ys, W, phase_condition, args)
        W_next = jnp.where(it == 0, W0, 2 * W)
        ok = info["ok"] & (it > 0)
        moving = info["moving"] & ~(info["drift"] & (it > 0))
        return it + 1, ys[-1], W_next, ys, W, code, ok, moving, steps + n

    def cond(c):
        it, _, _, _, _, code, ok, moving, _ = c
        again = ~ok & moving & (it <= _DOUBLINGS + 1)
        return (code == CycleStatus.SUCCESS) & ((it <= 1) | again)

    W0 = 4 * T_hint
    false = jnp.asarray(False)
    ys0 = jnp.zeros((k, model.n))
    code0 = jnp.asarray(CycleStatus.SUCCESS)
    steps0 = jnp.asarray(0, dtype=int)
    init = (jnp.asarray(0), y0, transient_periods * T_hint, ys0, W0, code0, false, false, steps0)
    _, _, _, ys, W, code, _, _, steps = jax.lax.while_loop(cond, body, init)
    info = _analyse_window(model, ys, W, phase_condition, args)
    hit, frac, yc, dt = info["hit"], info["frac"], info["yc"], info["dt"]
    last, prev = info["last"], info["prev"]
    idx = jnp.arange(k - 1)
    tc = (idx + frac) * dt
    hc = jax.vmap(lambda yy: phase_condition.height(model, yy, args))(yc)
    period_s = tc[last] - tc[prev]
    divisor = _lag_divisor(ys, dt, period_s)
    period_s = period_s / divisor
    # Phase zero: the highest crossing within the last period.
    in_last = hit & (tc > tc[last] - period_s + 1e-9 * period_s)
    best = jnp.argmax(jnp.where(in_last, hc, -jnp.inf))
    # Where the matched crossings were a multiple of the period apart, they are not reliable
    # (spurious crossings in a stiff slow phase, a spike between two samples): the period is
    # then measured between phase zero and the highest crossing one period before it, both the
    # same feature of the orbit. fieldnoy.ode: the matched pair gave 303.0037 (5e-4 off),
    # from which Newton at 1e-11 fails (a spike of width 0.15 is then missed by 0.15); the
    # phase-zero pair gives 302.858 and Newton converges.
    in_prev = hit & (jnp.abs(tc[best] - tc - period_s) <= 0.5 * period_s)
    before = jnp.argmax(jnp.where(in_prev, hc, -jnp.inf))
    # Exact crossings from the samples just before them (last, prev: the period; best: y;
    # before: the period where the lag was divided).
    js = jnp.stack([jnp.maximum(last, 0), jnp.maximum(prev, 0), best, before])
    go = code == CycleStatus.SUCCESS
    # One after the other (lax.map), not vmapped: a batched while loop runs both sides of every
    # branch of the integration loop, whose program was 1.8 s of XLA compilation on ml1.ode
    # against 1.1 s for one crossing; the four short integrations take milliseconds.
    t_ev, y_ev, found = jax.lax.map(
        lambda a: _refine_crossing(
            model, a[0], dt, a[1], phase_condition, args, solver, max_steps, go
        ),
        (ys[js], frac[js] * dt),
    )
    t_c = js * dt + jnp.where(found, t_ev, frac[js] * dt)
    lagged = t_c[2] - t_c[3]
    divided = (divisor > 1) & found[2] & found[3] & jnp.any(in_prev)
    divided = divided & (jnp.abs(lagged - period_s) <= 2 * dt)
    period = jnp.where(
        divided, lagged, jnp.where(found[0] & found[1] & (divisor == 1), t_c[0] - t_c[1], period_s)
    )
    y_best = jnp.where(found[2], y_ev[2], yc[best])
    oscillating = info["ok"] & (period > 0) & jnp.isfinite(period)
    safe = oscillating & jnp.all(jnp.isfinite(y_best))
    return (
        jnp.where(safe, y_best, jnp.nan_to_num(ys[-1])),
        jnp.where(safe, period, T_hint),
        oscillating,
        code,
        steps,
    )


# Exported as well as jitted: a later process reuses the traced kernels (jaxphase/_aot.py).
_guess_jit = exported_jit(no_host_checks(_initial_guess), "cycle.initial_guess", quick=small_model)
