"""The limit cycle of a delay model: the stored solution, its period and its verification.

The trajectory from the history is run chunk by chunk (`solve.Chunks`) until it repeats: the
period is the time between the last upward crossings of component ``k``'s mid-level (roots of
the Hermite interpolant), and the *recurrence* ``max_t |y(t) - y(t - T)|_i / range_i`` over the
last whole period of the stored solution, and its decay, must put the distance to the
cycle below ``tol`` (`DelayCycle.closure_error`). The whole search is done
twice, at steps ``h`` and ``h / 2``; SUCCESS needs the recurrence of the fine run below ``tol``
and the two runs' periods (relative) and states over a period (in units of each component's
range, aligned at phase zero) to agree to ``tol``. RK4 is of order 4, so the difference is ~15
times the fine run's error: the reported ``period_error`` and ``state_error`` (the differences)
are conservative bounds for it.
"""

from __future__ import annotations

import math
import warnings

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from .._results import _TWO_PI, AbstractCycle
from .._status import CycleStatus
from .solve import Chunks, check_y0
from .steps import default_step

#: The loosest accuracy a delay cycle is verified to (RK4 steps: tighter costs ``tol^(-1/4)``
#: more steps, and 1e-9 is ~1e4 steps per unit of ``1 / rate``).
TOL_FLOOR = 1e-9

#: The largest number of stored grid points kept for the analysis windows, per component.
_MAX_WINDOW_POINTS = 2_000_000


class DelayCycle(AbstractCycle):
    """The limit cycle of a delay model (`AbstractDelayOscillator`), from `find_limit_cycle`.

    Phase ``theta = omega t`` in radians in [0, 2 pi), zero at the largest maximum of
    component ``k`` (``phase_condition=MaximumOf(k)``).

    Attributes:
        period: ``T`` (model time units), from the fine run (step ``step``).
        y0: the state at phase zero; ``states``, ``velocities`` on ``theta = 2 pi j / M`` (the
            velocities are the delay field with the delayed states from the stored solution).
        Z, floquet_multipliers, monodromy: NaN. A delay equation's linearisation acts on the
            history segment (infinite-dimensional); its multipliers and PRC need a
            discretisation of that segment, which jaxphase does not do (yet).
        status: a `CycleStatus` code: SUCCESS (verified, see below), NO_OSCILLATION (settles
            on an equilibrium), NOT_PERIODIC (oscillates but does not repeat to ``tolerance``
            within the time budget, or the two step sizes disagree), SOLVER_FAILED (NaN: e.g. a
            delay outside ``{0} u [step, max_delay]``), MAX_STEPS (the budget ran out before
            three crossings).
        closure_error: the fine run's distance to the cycle, estimated from its recurrence
            ``r = max |y(t) - y(t - T)|_i / range_i`` over the last whole period and the
            recurrence's decay ``mu = r / r_prev`` from the period before: ``r / (1 - mu)``
            (the sum of the recurrences still to come, for a geometric approach). Where the
            recurrence has reached its floor (the interpolation and rounding error, below
            ``tolerance / 100``) and no longer decays, ``100 r`` (a cycle approached by less
            than 1 % per period could be further away than that). NaN unless oscillating.
        period_error: ``|T_h - T_{h/2}| / T`` (relative), a conservative bound on the
            period's error.
        state_error: the two runs' states over a period, ``max |y_h - y_{h/2}|_i / range_i``.
        tolerance: what SUCCESS was verified to (``max(rtol, TOL_FLOOR)``).
        step: the fine run's step ``h / 2``.
        delays: the model's delays.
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
    period_error: Float[Array, ""]
    state_error: Float[Array, ""]
    tolerance: float = eqx.field(static=True)
    # An array, not a static field: the step follows the field's rate, so a sweep over a
    # parameter that changes it must still stack its cycles (`cycle_sweep`).
    step: Float[Array, ""]
    delays: Float[Array, " d"]
    status_enum = CycleStatus  # (a class variable: prints ``status=SUCCESS``)

    @property
    def theta(self) -> Float[Array, " M"]:
        return jnp.arange(self.num_points) * (_TWO_PI / self.num_points)

    def state(self, theta) -> np.ndarray:
        """The cycle at phase ``theta`` (periodic cubic Hermite interpolation of the samples
        with their velocities)."""
        m = self.num_points
        u = np.mod(np.asarray(theta, dtype=float), _TWO_PI) / _TWO_PI * m
        k = np.floor(u).astype(int) % m
        s = (u - np.floor(u))[..., None]
        ys, fs = np.asarray(self.states), np.asarray(self.velocities)
        h = float(self.period) / m
        return _herm(ys[k], ys[(k + 1) % m], fs[k], fs[(k + 1) % m], h, s)


# -- host arithmetic on stored grids --------------------------------------------------------------


def _herm(y0, y1, f0, f1, h, s):
    s2, s3 = s * s, s * s * s
    return (
        (2 * s3 - 3 * s2 + 1) * y0
        + (s3 - 2 * s2 + s) * h * f0
        + (3 * s2 - 2 * s3) * y1
        + (s3 - s2) * h * f1
    )


def _herm_slope(y0, y1, f0, f1, h, s):
    s2 = s * s
    return (
        (6 * s2 - 6 * s) * y0
        + (3 * s2 - 4 * s + 1) * h * f0
        + (6 * s - 6 * s2) * y1
        + (3 * s2 - 2 * s) * h * f1
    ) / h


class _Grid:
    """A stored stretch of the solution: ``y``, ``f`` at ``t0 + k h``."""

    def __init__(self, t0, h, ys, fs):
        self.t0, self.h, self.ys, self.fs = t0, h, ys, fs

    @property
    def t_end(self):
        return self.t0 + self.h * (self.ys.shape[0] - 1)

    def at(self, t):
        t = np.asarray(t, dtype=float)
        u = (t - self.t0) / self.h
        k = np.clip(np.floor(u).astype(int), 0, self.ys.shape[0] - 2)
        s = np.clip(u - k, 0.0, 1.0)[..., None]
        return _herm(self.ys[k], self.ys[k + 1], self.fs[k], self.fs[k + 1], self.h, s)

    def _cell(self, i, c):
        return self.ys[i, c], self.ys[i + 1, c], self.fs[i, c], self.fs[i + 1, c]

    def crossings(self, c, level):
        """Times where component ``c`` crosses ``level`` upwards (bisection on the cubic)."""
        y = self.ys[:, c]
        idx = np.nonzero((y[:-1] < level) & (y[1:] >= level))[0]
        if idx.size == 0:
            return idx.astype(float)
        a, b, fa, fb = self._cell(idx, c)
        lo, hi = np.zeros(idx.size), np.ones(idx.size)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            below = _herm(a, b, fa, fb, self.h, mid) < level
            lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
        return self.t0 + self.h * (idx + 0.5 * (lo + hi))

    def maximum(self, c, t_lo, t_hi):
        """The time of the largest maximum of component ``c`` on ``[t_lo, t_hi]``: the root of
        its derivative, the stored field ``f_c`` interpolated by the cubic through four grid
        points (``O(h^4)``, the order of the values; the slope of the values' Hermite
        interpolant would be ``O(h^3)``)."""
        i_lo = max(int(math.ceil((t_lo - self.t0) / self.h)), 2)
        i_hi = min(int(math.floor((t_hi - self.t0) / self.h)), self.ys.shape[0] - 3)
        i = i_lo + int(np.argmax(self.ys[i_lo : i_hi + 1, c]))
        f = self.fs[:, c]
        # the cell where f goes from >= 0 to < 0, next to the largest sample
        cell = i - 1 if f[i] <= 0 else i
        if not (f[cell] >= 0 >= f[cell + 1]):
            return self.t0 + self.h * i
        xs = np.arange(cell - 1, cell + 3, dtype=float)
        fv = f[cell - 1 : cell + 3]

        def lagrange(x):
            out = 0.0
            for j in range(4):
                w = 1.0
                for m in range(4):
                    if m != j:
                        w *= (x - xs[m]) / (xs[j] - xs[m])
                out += w * fv[j]
            return out

        lo, hi = float(cell), float(cell + 1)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if lagrange(mid) > 0:
                lo = mid
            else:
                hi = mid
        return self.t0 + self.h * 0.5 * (lo + hi)


def _concat(chunks):
    t0, h = chunks[0][0][0], chunks[0][3]
    ys = np.concatenate([c[1] for c in chunks])
    fs = np.concatenate([c[2] for c in chunks])
    return _Grid(t0, h, ys, fs)


class _Run:
    """One search at one step: the outcome and the last stored window."""

    status: CycleStatus
    period: float = math.nan
    recurrence: float = math.nan
    grid: _Grid | None = None
    crossings: np.ndarray | None = None
    component: int = 0
    level: float = math.nan
    ranges: np.ndarray | None = None


def _search(model, y0, h, args, tol, component, chunk_time, max_time, max_points):
    """Run chunks at step ``h`` until the last period repeats to ``tol / 10``."""
    tau_max = float(np.max(np.asarray(model.delays()), initial=0.0))
    num_steps = max(int(math.ceil(chunk_time / h)), 8)
    chunks = Chunks(model, y0, h, num_steps, args)
    kept: list = []
    out = _Run()
    out.component = component
    still = 0
    while True:
        t, ys, fs = chunks.advance()
        kept.append((t, ys, fs, h))
        if not (np.all(np.isfinite(ys)) and np.all(np.isfinite(fs))):
            out.status = CycleStatus.SOLVER_FAILED
            return out
        elapsed = chunks.done * h
        # keep enough for three periods and a delay back, within the memory cap
        need = 4 * (out.period if np.isfinite(out.period) else chunk_time) + tau_max
        while len(kept) > 2 and (len(kept) - 1) * chunk_time >= need + chunk_time:
            kept.pop(0)
        while len(kept) > 2 and sum(k[1].size for k in kept) > max_points:
            kept.pop(0)
        grid = _concat(kept)
        last = kept[-1][1]
        ranges = np.ptp(last, axis=0)
        scale = 1.0 + np.max(np.abs(last), axis=0)
        if np.all(ranges <= 1e-9 * scale):
            still += 1
            if still >= 2:
                out.status = CycleStatus.NO_OSCILLATION
                out.grid = grid
                return out
        else:
            still = 0
            level = 0.5 * (last[:, component].max() + last[:, component].min())
            tc = grid.crossings(component, level)
            if tc.size >= 4:
                period = tc[-1] - tc[-2]
                out.period = period
                if tc[-1] - max(3 * period, 2 * period + tau_max) >= grid.t0 + 2 * h:
                    rng = np.maximum(np.ptp(grid.ys[-len(last) :], axis=0), 1e-300)
                    rec1 = _recurrence(grid, tc[-1], period, rng)
                    rec0 = _recurrence(grid, tc[-1] - period, period, rng)
                    # The distance to the cycle from the recurrence and its decay per period
                    # (mu ~ the leading Floquet multiplier): d ~ rec / (1 - mu). Below 1e-12
                    # the recurrence is rounding and its ratio means nothing.
                    mu = rec1 / rec0 if (rec1 > 1e-12 and rec0 > 0) else 0.0
                    if mu < 1:
                        err = rec1 / (1 - mu)
                    elif rec1 <= tol / 100:
                        # the recurrence's floor (interpolation and rounding): its decay is no
                        # longer measurable; assume a contraction of at least 1 % per period
                        err = 100 * rec1
                    else:
                        err = math.inf
                    out.recurrence, out.grid, out.crossings, out.level = err, grid, tc, level
                    out.ranges = rng
                    if err <= tol:
                        out.status = CycleStatus.SUCCESS
                        return out
        if elapsed >= max_time:
            out.grid = grid if out.grid is None else out.grid
            out.status = (
                CycleStatus.NOT_PERIODIC if np.isfinite(out.recurrence) else CycleStatus.MAX_STEPS
            )
            return out


def _recurrence(grid, t_end, period, rng):
    """``max |y(t) - y(t - T)|_i / range_i`` over the grid points of ``[t_end - T, t_end]``."""
    ts = grid.t0 + grid.h * np.arange(grid.ys.shape[0])
    sel = ts[(ts >= t_end - period) & (ts <= t_end)]
    return float(np.max(np.abs(grid.at(sel) - grid.at(sel - period)) / rng))


def _samples(model, run, args, num_points):
    """Phase zero (the largest maximum of the component over the period before last), the
    states and the delay field on the phase grid."""
    g, tc, period, c = run.grid, run.crossings, run.period, run.component
    t_zero = g.maximum(c, tc[-1] - 2 * period, tc[-1] - period)
    ts = t_zero + period * np.arange(num_points) / num_points
    states = g.at(ts)
    taus = np.asarray(model.delays(), dtype=float)
    lagged = np.stack([g.at(ts - tau) for tau in taus], axis=1)  # (M, d, n)
    import jax

    vel = np.asarray(
        jax.vmap(lambda t, y, lag: model.delay_field(t, y, lag, args))(
            jnp.asarray(ts), jnp.asarray(states), jnp.asarray(lagged)
        )
    )
    return states, vel


def delay_cycle(
    model,
    *,
    y0,
    period_guess,
    component,
    args,
    tol,
    num_points,
    max_steps,
    transient_periods,
    throw,
):
    """`find_limit_cycle` for a delay model (see `DelayCycle`)."""
    y0 = check_y0(model, y0)
    n = model.n
    if not 0 <= component < n:
        raise ValueError(f"MaximumOf({component}) is out of range for {n} state components")
    if num_points < 16:
        raise ValueError(f"num_points must be >= 16, got {num_points}")
    if transient_periods < 0:
        raise ValueError(f"transient_periods must be >= 0, got {transient_periods}")
    if period_guess is not None and not (np.isfinite(period_guess) and period_guess > 0):
        raise ValueError(f"period_guess must be a positive finite number, got {period_guess}")
    tol = max(float(tol), TOL_FLOOR)
    taus = np.asarray(model.delays(), dtype=float)
    tau_max = float(np.max(taus, initial=0.0))
    if model.delay_step is not None:
        h = float(model.delay_step)
    else:
        h = default_step(taus, model.field_rate(), tol)
    hint = float(period_guess if period_guess is not None else model.period_hint)
    chunk_time = max(10 * tau_max, period_guess or 0.0, 4 * h * 8)
    if tau_max == 0:
        chunk_time = max(chunk_time, 4 * hint)
    # The time budget: transient_periods of the hint (at least 40 chunks), and max_steps per
    # chunk-size of work at the fine step.
    max_time = max(transient_periods * hint, 40 * chunk_time)
    max_time = min(max_time, max_steps * 50 * h)
    max_points = _MAX_WINDOW_POINTS // max(n, 1)
    runs = [
        _search(model, y0, step, args, tol, component, chunk_time, max_time, max_points)
        for step in (h, h / 2)
    ]
    coarse, fine = runs
    nan = jnp.full((), jnp.nan)
    status = fine.status
    period_error = state_error = math.nan
    states = vel = np.full((num_points, n), np.nan)
    period = math.nan
    if fine.status == CycleStatus.SUCCESS and coarse.status == CycleStatus.SUCCESS:
        states, vel = _samples(model, fine, args, num_points)
        cs, _ = _samples(model, coarse, args, num_points)
        period = float(fine.period)
        period_error = abs(coarse.period - fine.period) / fine.period
        state_error = float(np.max(np.abs(cs - states) / fine.ranges))
        if not (period_error <= tol and state_error <= tol and fine.recurrence <= tol):
            status = CycleStatus.NOT_PERIODIC
    elif fine.status == CycleStatus.SUCCESS:
        status = coarse.status
    if throw and status != CycleStatus.SUCCESS:
        raise RuntimeError(
            f"find_limit_cycle ({type(model).__name__}, a delay model): {status.name} "
            f"(recurrence {fine.recurrence:.3g}, period difference between steps {h:.4g} and "
            f"{h / 2:.4g}: {period_error:.3g}, tolerance {tol:.3g}); pass throw=False to get "
            "the result with its status"
        )
    if status != CycleStatus.SUCCESS and np.isfinite(period):
        warnings.warn(
            f"delay cycle not verified ({status.name}); its numbers are the fine run's",
            RuntimeWarning,
            stacklevel=3,
        )
    return DelayCycle(
        period=jnp.asarray(period),
        y0=jnp.asarray(states[0]),
        states=jnp.asarray(states),
        velocities=jnp.asarray(vel),
        Z=jnp.full((num_points, n), jnp.nan),
        floquet_multipliers=jnp.full((n,), jnp.nan),
        monodromy=jnp.full((n, n), jnp.nan),
        status=jnp.asarray(int(status)),
        closure_error=(
            jnp.asarray(fine.recurrence)
            if np.isfinite(fine.recurrence) and status != CycleStatus.NO_OSCILLATION
            else nan
        ),
        period_error=jnp.asarray(period_error),
        state_error=jnp.asarray(state_error),
        tolerance=tol,
        step=jnp.asarray(h / 2, dtype=float),
        delays=jnp.asarray(taus),
    )
