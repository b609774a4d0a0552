"""Asymptotic phase of whole batches of initial conditions."""

from __future__ import annotations

import functools
import math
import operator

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int, PyTree

from ._aot import exported_jit
from ._cycle.result import LimitCycle
from ._host import device_array
from ._interp import TWO_PI, hermite, on_host, periodic_slopes
from ._models.base import AbstractOscillator
from ._results import AbstractPhaseResult
from ._sharding import DevicesLike, put_batch, resolve_devices, shard_batch
from ._status import PhaseStatus

_RUNNING = -1


class AsymptoticPhase(AbstractPhaseResult):
    """Asymptotic phases of a batch of initial conditions.

    Attributes:
        phase: radians in [0, 2 pi) (phase zero is the cycle's ``y0``; the phase of the cycle
            point reached at time ``t`` from phase zero is ``omega t``); NaN where ``status`` is
            neither ``CONVERGED`` nor ``ILL_CONDITIONED`` (there: the best estimate).
        status: a `PhaseStatus` code per point.
        error: the estimated phase error (rad) of converged and ill-conditioned points: the
            convergence tail plus the (calibrated) integration error and its amplification by
            repelling sets (docs/isochrons.md).
        time: integration time each point needed (model time units).
        distance: distance to the cycle at that time, in units of the cycle's extent per
            component (`cycle_scales`).
    """

    phase: Float[Array, " *batch"]
    status: Int[Array, " *batch"]
    error: Float[Array, " *batch"]
    time: Float[Array, " *batch"]
    distance: Float[Array, " *batch"]
    status_enum = PhaseStatus  # (a class variable: prints ``status={CONVERGED: ...}``)

    @property
    def converged(self) -> Array:
        return self.status == PhaseStatus.CONVERGED

    def summary(self) -> dict[str, int]:
        return PhaseStatus.summary(self.status)


def cycle_scales(cycle: LimitCycle) -> tuple[Float[Array, " n"], Float[Array, " n"]]:
    """Centre and per-component extent of the cycle: the units in which jaxphase measures
    distances, so that phases and statuses do not depend on the model's units.

    ``scale[i]`` is the range (max - min) of component ``i`` on the cycle. A component that is
    constant on the cycle has no natural unit; it is measured in the largest range of the others.
    """
    st = cycle.states
    lo, hi = jnp.min(st, axis=0), jnp.max(st, axis=0)
    ptp = hi - lo
    big = jnp.max(ptp)
    return 0.5 * (lo + hi), jnp.where(ptp > 1e-9 * big, ptp, big)


def _hermite_rows(values, slopes, theta, derivatives=0):
    """`hermite` for component-major samples ``values``, ``slopes`` (n, M) at ``theta`` (N,):
    returns (n, N) arrays (the same arithmetic, one row per component)."""
    return hermite(values, slopes, theta, derivatives=derivatives, rows=True)


def _project(cycle, center, scale, y, coarse=512, newton_steps=4):
    """Nearest cycle phase of each ``y`` (N, n) in scaled coordinates ``(y - center) / scale``;
    `_project_rows` on the transposed batch. Returns ``(theta, gamma(theta) (N, n), scaled
    distance)``."""
    theta, g, d = _project_rows(cycle, center, scale, y.T, coarse, newton_steps)
    return theta, g.T, d


def _project_rows(cycle, center, scale, y, coarse=512, newton_steps=4):
    """Nearest cycle phase of each column of ``y`` (n, N) in scaled coordinates ``(y - center)
    / scale``: brute force on ``coarse`` samples, then on every sample within one coarse spacing
    of the best (fast segments, such as spikes and relaxation jumps, fall between coarse
    samples), then Newton on the Hermite interpolant. Returns ``(theta, gamma(theta) (n, N),
    scaled distance)``.

    The searches keep a running minimum over the samples (elementwise passes over the batch,
    the first sample of least distance wins, as with argmin): on XLA-CPU an argmin over a
    (batch, samples) matrix cost 18x more (measured: 136 -> 7.4 ms for 20 480 points).
    """
    m = cycle.num_points
    n = y.shape[0]
    stride = max(1, m // coarse)
    c_col, s_col = center[:, None], scale[:, None]
    states = ((cycle.states - center) / scale).T  # (n, M)
    u = (y - c_col) / s_col
    dist2 = lambda col: functools.reduce(operator.add, [(col[i] - u[i]) ** 2 for i in range(n)])

    def search(js, j0):
        # First index of least distance among samples js(k), k = 0..len-1.
        def body(k, best):
            d_best, j_best = best
            j = js(k)
            d2 = dist2(states[:, j] if j.ndim else states[:, j][:, None])
            better = d2 < d_best
            return jnp.where(better, d2, d_best), jnp.where(better, j, j_best)

        return body, (jnp.full(u.shape[1], jnp.inf), j0)

    n_coarse = -(-m // stride)
    body, init = search(lambda k: k * stride, jnp.zeros(u.shape[1], dtype=int))
    _, j = jax.lax.fori_loop(0, n_coarse, body, init, unroll=8)
    if stride > 1:
        j_c = j
        body, init = search(lambda k: jnp.mod(j_c + (k - stride), m), j_c)
        _, j = jax.lax.fori_loop(0, 2 * stride + 1, body, init, unroll=True)
    h = TWO_PI / m
    theta = j * h
    values = cycle.states.T
    slopes = (cycle.velocities / cycle.omega).T
    w = (1.0 / scale**2)[:, None]
    rsum = lambda x: functools.reduce(operator.add, [x[i] for i in range(n)])

    def newton(theta, _):
        g, g1, g2 = _hermite_rows(values, slopes, theta, derivatives=2)
        r = g - y
        f = rsum(w * r * g1)
        gg = rsum(w * g1 * g1)
        fp = gg + rsum(w * r * g2)
        # Where the full Newton derivative is not positive (strong curvature), Gauss-Newton.
        fp = jnp.where(fp > 0, fp, gg)
        step = jnp.where(fp > 0, f / jnp.where(fp > 0, fp, 1.0), 0.0)
        return theta - jnp.clip(step, -h, h), None

    theta, _ = jax.lax.scan(newton, theta, None, length=newton_steps)
    theta = jnp.mod(theta, TWO_PI)
    g = _hermite_rows(values, slopes, theta)
    return theta, g, jnp.sqrt(rsum(((y - g) / s_col) ** 2))


def project_to_cycle(cycle: LimitCycle, y: Float[Array, "N n"]):
    """Nearest cycle phase of each ``y``, nearest in units of the cycle's extent per component
    (`cycle_scales`), so the choice does not depend on the model's units. Returns ``(theta,
    distance)``, the distance Euclidean in the model's units."""
    center, scale = cycle_scales(cycle)
    theta, g, _ = _project(cycle, center, scale, y)
    return theta, jnp.linalg.norm(y - g, axis=1)


def phase_estimate(cycle: LimitCycle, y: Float[Array, "N n"]):
    """Phase of states near the cycle by the linear isochron: ``theta* + Z(theta*) . (y -
    gamma(theta*))`` at the nearest cycle point ``theta*`` (`project_to_cycle`), in radians in
    [0, 2 pi). Error O(distance^2); far from the cycle it is only a guess. Returns ``(phase,
    distance)``."""
    center, scale = cycle_scales(cycle)
    theta, g, _ = _project(cycle, center, scale, y)
    z = cycle.prc(theta)
    phase = jnp.mod(theta + jnp.sum(z * (y - g), 1), TWO_PI)
    # mod can round 2 pi - tiny up to exactly 2 pi.
    return jnp.where(phase >= TWO_PI, 0.0, phase), jnp.linalg.norm(y - g, axis=1)


# Internal status of points whose state stopped moving (or converges geometrically) away from the
# cycle; the driver classifies them as EQUILIBRIUM or OTHER_ATTRACTOR.
_AT_REST = -2
# Scaled distance to the cycle below which the reported cycle point is certainly the right one
# (the linear isochron is then valid; see docs/isochrons.md).
_D_VALID = 1e-3
# Calibration lanes per batch.
_CALIB = 16
# Periods without progress toward the cycle, far from it and moving, after which a trajectory is
# taken to be on another attractor (OTHER_ATTRACTOR).
_STALL = 10
# Step (in cycle units) of the forward difference for J u in the amplification estimate.
_FD_EPS = 1e-7
# The tightest tolerance of the second solve of ill-conditioned points (Dopri8 in float64).
_TOL_FLOOR = 1e-13
# Non-empty while `asymptotic_phase` runs such a second solve (which is not refined again).
_REFINING: list = []


class _Carry(eqx.Module):
    y: Array  # (N, n) state
    f: Array  # (N, n) vector field at y (first stage of the next step)
    t: Array  # (N,) time
    dt: Array  # (N,) proposed step size
    k: Array  # (N,) checkpoints passed (one per period)
    steps: Array  # (N,) steps taken in the current period
    y_prev: Array  # (N, n) state at the last checkpoint
    est: Array  # (N,) last phase estimate
    dist: Array  # (N,) scaled distance to the cycle at the last checkpoint
    moved: Array  # (N,) scaled motion over the last period
    q: Array  # (N,) ratio of the last two motions
    status: Array
    phase: Array
    error: Array
    eint: Array  # (N,) integration-error bound, rad
    eint_prev: Array  # (N,) eint at the last checkpoint (the period's own integration noise)
    u: Array  # (N, n) unit tangent transverse to the flow, in cycle units (error amplification)
    amp: Array  # (N,) local errors propagated with the transverse growth along u, rad
    eamp: Array  # (N,) largest amp so far: the amplified integration-error bound, rad
    ezs: Array  # (N,) the same local errors summed without the growth (amp's unstretched part)
    dmin: Array  # (N,) least scaled distance to the cycle at a checkpoint so far
    since: Array  # (N,) checkpoints since dmin last fell by 1 %
    tconv: Array
    limit: Array  # (N,) period limit
    calib: Array  # (N,) bool: an on-cycle lane that measures the integration error


def _wrap(x, xp=jnp):
    return xp.mod(x + np.pi, TWO_PI) - np.pi


def _tableau(solver):
    tab = getattr(solver, "tableau", None)
    if tab is None or not isinstance(solver, dfx.AbstractERK) or tab.b_error is None:
        raise ValueError(
            "asymptotic_phase integrates every point with its own adaptive step and takes an "
            "explicit Runge-Kutta solver with an error estimate (diffrax.Dopri8, Dopri5, Tsit5, "
            f"Bosh3), got {type(solver).__name__}"
        )
    return tab


def _rk_parts(solver):
    """An explicit Runge-Kutta solver's tableau as numpy rows ``(a_rows, c, b_sol, b_error,
    fsal)`` and the step-size controller's factor ``factor(errn)`` (diffrax's I-controller
    constants); shared by `_kernel` and `phase_function`'s derivative flow."""
    tab = _tableau(solver)
    order = float(solver.error_order(None))
    a_rows = [np.asarray(a, dtype=float) for a in tab.a_lower]
    cs = np.asarray(tab.c, dtype=float)
    b_sol, b_err = np.asarray(tab.b_sol, dtype=float), np.asarray(tab.b_error, dtype=float)
    fsal = bool(tab.fsal) and float(cs[-1]) == 1.0 and np.allclose(a_rows[-1], b_sol[:-1])
    # errn^(-1/order) of the controller; for order 8 (Dopri8) by three square roots, cheaper
    # than pow on XLA-CPU (measured 5-7 % of the whole kernel).
    if order == 8.0:
        root = lambda x: 1.0 / jnp.sqrt(jnp.sqrt(jnp.sqrt(x)))
    else:
        root = lambda x: x ** (-1.0 / order)

    def factor(errn):
        f = 0.9 * root(jnp.where(errn > 0, errn, 1e-300))
        return jnp.where(errn <= 1.0, jnp.clip(f, 1.0, 10.0), jnp.clip(f, 0.2, 0.9))

    return a_rows, cs, b_sol, b_err, fsal, factor


def _combo(coefs, ks):
    """``sum_j coefs[j] ks[j]`` over the non-zero coefficients (a Runge-Kutta stage sum)."""
    terms = [float(a) * k for a, k in zip(coefs, ks) if a != 0.0]
    return sum(terms[1:], terms[0])


def _check_settings(rtol, atol, phase_tol, max_periods, max_steps, escape_radius) -> float:
    """`ValueError` naming a bad setting of `asymptotic_phase` / `phase_function` (traced values
    pass unchecked); returns the escape radius (default 1e3)."""
    radius = 1e3 if escape_radius is None else escape_radius
    checks = (("rtol", rtol), ("atol", atol), ("phase_tol", phase_tol), ("escape_radius", radius))
    for name, v in checks:
        if not isinstance(v, jax.core.Tracer) and not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive number, got {v}")
    if not (int(max_periods) == max_periods and max_periods >= 2):
        raise ValueError(f"max_periods must be an integer >= 2, got {max_periods}")
    if not (int(max_steps) == max_steps and max_steps >= 1):
        raise ValueError(f"max_steps must be an integer >= 1, got {max_steps}")
    return radius


def _kernel(model, cycle, c: _Carry, args, solver, tol, max_steps, stop_fraction):
    """Advance the batch period by period until all but ``stop_fraction`` of it has a status.

    Every point has its own step size, time and period count: its arithmetic does not depend on
    the other points of the batch, so a point's result is the same alone or in any batch.
    Periods end at exact multiples of the cycle's period, where all points that reached theirs
    are projected onto the cycle together (one projection per period for the whole batch).
    """
    parts = _kernel_parts(model, cycle, args, solver, tol, max_steps, stop_fraction, c.y.shape[0])
    c = parts["prepare"](c)
    c = jax.lax.while_loop(parts["running"], parts["period"], c)
    return parts["finish"](c)


def _kernel_parts(model, cycle, args, solver, tol, max_steps, stop_fraction, n_local):
    """The pieces of `_kernel` (one step of every point, the period checkpoint, ...), apart so
    that they can be timed one by one (benchmarks/profile_kernel.py).

    Inside, states are stored component-major, ``(n, N)``: per-component rows are contiguous, so
    the vector field, the error norm and the escape tests (maxima over the few components) are
    plain elementwise passes over the batch; with ``(N, n)`` rows XLA-CPU runs those as slow
    reductions over a minor axis of length n (measured: 3.5 -> 1.9 ms per Dopri8 step on 20 480
    points).
    """
    rtol, atol, phase_tol, escape_radius = tol
    a_rows, cs, b_sol, b_err, fsal, step_factor = _rk_parts(solver)
    T, omega = cycle.period, cycle.omega
    center, scale = cycle_scales(cycle)
    center_c, scale_c = center[:, None], scale[:, None]
    speed_cycle = jnp.max(jnp.abs(cycle.velocities) / scale, axis=1)
    # Speeds beyond this are a run-away (possibly a finite-time blow-up).
    escape_speed = 1e3 * jnp.max(speed_cycle)
    # rad per unit of scaled displacement: bounds the phase error of a local integration error.
    zs_cycle = jnp.sum(jnp.abs(cycle.Z) * scale, axis=1)
    zs = jnp.max(zs_cycle)
    # Off the cycle the phase gradient is at least omega / speed along the flow (Z . F = omega);
    # kappa >= 1 is how much larger than that bound it gets on the cycle.
    kappa = jnp.max(zs_cycle * speed_cycle) / omega
    mults = jnp.abs(cycle.floquet_multipliers[1:])
    rho2 = jnp.max(mults) ** 2 if mults.size else jnp.zeros(())
    d_floor = jnp.maximum(1e-2 * jnp.sqrt(phase_tol), 10 * jnp.maximum(rtol, atol))
    stop_count = jnp.floor(stop_fraction * n_local)
    n = cycle.states.shape[1]
    # `cycle.prc`, component-major.
    z_rows, z_slopes = cycle.Z.T, periodic_slopes(cycle.Z).T
    vf = jax.vmap(model.vector_field, in_axes=(0, 1, None), out_axes=1)
    fields = lambda t, y: vf(t, y, args)
    # Maximum over the components (rows), written as elementwise maxima of the rows.
    cmax = lambda x: functools.reduce(jnp.maximum, [x[i] for i in range(x.shape[0])])
    call = lambda x: functools.reduce(jnp.logical_and, [x[i] for i in range(x.shape[0])])

    combo = _combo

    def step(c: _Carry) -> _Carry:
        running = c.status == _RUNNING
        t_end = (c.k + 1) * T
        short = running & (c.t < t_end)
        h = jnp.where(short, jnp.minimum(c.dt, t_end - c.t), 0.0)
        clipped = h < c.dt
        ks = [c.f]
        for j, a in enumerate(a_rows):
            ks.append(fields(c.t + cs[j] * h, c.y + h * combo(a, ks)))
        y1 = c.y + h * combo(b_sol, ks)
        err = h * combo(b_err, ks)
        f1 = ks[-1] if fsal else fields(c.t + h, y1)
        w = atol * scale_c + rtol * jnp.maximum(jnp.abs(c.y), jnp.abs(y1))
        errn = cmax(jnp.abs(err) / w)
        finite = call(jnp.isfinite(y1) & jnp.isfinite(f1)) & jnp.isfinite(errn)
        errn = jnp.where(finite, errn, jnp.inf)
        accept = short & (errn <= 1.0)
        dt = jnp.where(accept & clipped, c.dt, h * step_factor(errn))
        dt = jnp.where(short, dt, c.dt)
        t = jnp.where(accept, jnp.where(clipped, t_end, c.t + h), c.t)
        y = jnp.where(accept, y1, c.y)
        f = jnp.where(accept, f1, c.f)
        # Phase error bound of this step: its local error (scaled) times the phase's sensitivity,
        # at least that of the cycle, more where the flow is slower than anywhere on the cycle
        # (near an equilibrium, where the phase is ill-conditioned).
        local = cmax(jnp.abs(err) / scale_c)
        speed = cmax(jnp.abs(c.f) / scale_c)
        sens = jnp.maximum(zs, 3.0 * kappa * omega / jnp.maximum(speed, 1e-300))
        eint = c.eint + jnp.where(accept, local * sens, 0.0)
        # Amplification (issue 25): near a repelling set (an unstable cycle, a saddle's stable
        # manifold) the flow is not slow, yet an error made there is stretched transversally
        # before the trajectory reaches the cycle, and |grad phase| ~ that stretch. `u` is a unit
        # tangent transverse to the flow (in cycle units); its Rayleigh quotient u . J u is the
        # growth rate of transverse perturbations along it (exact in the plane, where the
        # transverse direction is unique; elsewhere u follows the fastest-growing direction as in
        # a power iteration). `amp` carries the step errors forward with that growth (plus a
        # round-off floor of the state), `eamp` is its largest value: the bound of errors made
        # before the stretch, measured at its end.
        # J u by a forward difference from the step's first stage (one more evaluation of the
        # field per step; jax.jvp cost twice that, 35 % of the kernel): an indicator needs no
        # more than a few digits.
        ju = (fields(c.t, c.y + _FD_EPS * c.u * scale_c) - c.f) / (_FD_EPS * scale_c)
        lam = functools.reduce(operator.add, [c.u[i] * ju[i] for i in range(n)])
        lam = jnp.where(jnp.isfinite(lam), lam, 0.0)
        grow = jnp.exp(jnp.clip(h * lam, -50.0, 50.0))
        ulp = 64 * np.finfo(float).eps * cmax(jnp.abs(c.y) / scale_c)
        # The cycle's sensitivity, not `sens`: near an equilibrium the stretch that follows is
        # what makes |grad phase| ~ 1 / speed, and counting both squared it (VdP's focus).
        amp = jnp.where(accept, c.amp * grow + (local + ulp) * zs, c.amp)
        eamp = jnp.maximum(c.eamp, amp)
        ezs = c.ezs + jnp.where(accept, (local + ulp) * zs, 0.0)
        u1 = c.u + h * ju
        fs = f1 / scale_c
        fn2 = functools.reduce(operator.add, [fs[i] ** 2 for i in range(n)])
        dot = functools.reduce(operator.add, [fs[i] * u1[i] for i in range(n)])
        u1 = u1 - fs * (dot / jnp.where(fn2 > 0, fn2, 1.0))
        un = jnp.sqrt(functools.reduce(operator.add, [u1[i] ** 2 for i in range(n)]))
        good_u = accept & (un > 0) & jnp.isfinite(un)
        u = jnp.where(good_u, u1 / jnp.where(good_u, un, 1.0), c.u)
        steps = c.steps + short
        away = cmax(jnp.abs(y - center_c) / scale_c) > escape_radius
        fast = cmax(jnp.abs(f) / scale_c) > escape_speed
        status = jnp.where(accept & (away | fast), PhaseStatus.DIVERGED, c.status)
        stuck = short & ((steps >= max_steps) | (dt < 1e-12 * T)) & (status == _RUNNING)
        status = jnp.where(stuck, PhaseStatus.SOLVER_FAILED, status)
        done = running & (status != _RUNNING)
        return eqx.tree_at(
            lambda c: (
                (c.y, c.f, c.t, c.dt, c.steps, c.eint, c.u, c.amp, c.eamp, c.ezs)
                + (c.status, c.tconv)
            ),
            c,
            (y, f, t, dt, steps, eint, u, amp, eamp, ezs, status, jnp.where(done, t, c.tconv)),
        )

    def checkpoint(c: _Carry) -> _Carry:
        landed = (c.status == _RUNNING) & (c.t >= (c.k + 1) * T)
        theta, g, d = _project_rows(cycle, center, scale, c.y)
        z = _hermite_rows(z_rows, z_slopes, theta)
        lin = functools.reduce(operator.add, [z[i] * (c.y[i] - g[i]) for i in range(n)])
        est = jnp.mod(theta + lin - omega * c.t, TWO_PI)
        diff = jnp.abs(_wrap(est - c.est))
        obs = (d / jnp.where(c.dist > 0, c.dist, 1.0)) ** 2
        # The linear isochron's error falls like distance^2, i.e. by the squared slowest Floquet
        # multiplier per period (or slower, while far away); at the integration noise floor only
        # the multiplier is meaningful.
        r = jnp.where(d <= d_floor, rho2, jnp.maximum(rho2, obs))
        # At the noise floor (this and the last reading): the readings' difference is the
        # integration noise of the period (its error bound, `eint`'s growth over it), not a
        # geometric tail, whose remaining part there is O(d_floor^2) << phase_tol. Counting
        # that noise as a tail with ratio rho^2 kept points *on* a weakly attracting cycle
        # (rho^2 0.88) from ever converging (issue 25); the noise is reported in `error`.
        floor = (d <= d_floor) & (c.dist <= d_floor)
        diff_t = jnp.where(floor, jnp.maximum(diff - (c.eint - c.eint_prev), 0.0), diff)
        tail = jnp.where(r < 0.999, diff_t * r / (1.0 - r), jnp.inf)
        tail = jnp.where(diff_t == 0.0, 0.0, tail)
        conv = landed & (c.k >= 1) & (d <= _D_VALID) & (diff < 1e-3) & (tail <= phase_tol)
        conv = conv & ~c.calib
        moved = cmax(jnp.abs(c.y - c.y_prev) / scale_c)
        q = moved / jnp.where(c.moved > 0, c.moved, jnp.inf)
        geometric = (c.k >= 2) & (q < 0.9) & (c.q < 0.9)
        remaining = moved * q / (1.0 - jnp.minimum(q, 0.9))
        # Standing still, or converging geometrically to a point far from the cycle: an
        # equilibrium (classified on the host), never a phase.
        at_rest = (
            landed
            & ~conv
            & (d > 10 * _D_VALID)
            & ((moved <= 1e-10) | (geometric & (remaining <= 1e-3 * d)))
        )
        # Another attractor that is not at rest (another cycle, issue 25): the distance to this
        # cycle has not fallen by a fraction of its slowest contraction for _STALL periods
        # while the state keeps moving and stays far. A trajectory that lingers near a
        # repelling set moves little (a saddle) or for fewer periods (a repelling cycle).
        fell = d < c.dmin * (1.0 - 0.1 * (1.0 - jnp.sqrt(rho2)))
        since = jnp.where(landed, jnp.where(fell, 0, c.since + 1), c.since)
        dmin = jnp.where(landed, jnp.minimum(c.dmin, d), c.dmin)
        elsewhere = (
            landed & ~conv & ~at_rest & (since >= _STALL) & (d > 10 * _D_VALID) & (moved > 1e-3)
        )
        status = c.status
        status = jnp.where(conv, PhaseStatus.CONVERGED, status)
        status = jnp.where(at_rest, _AT_REST, status)
        status = jnp.where(elsewhere & ~c.calib, PhaseStatus.OTHER_ATTRACTOR, status)
        out_of_time = landed & (status == _RUNNING) & (c.k + 1 >= c.limit)
        status = jnp.where(out_of_time, PhaseStatus.MAX_TIME, status)
        done = landed & (status != _RUNNING)
        y_limit = c.y + (c.y - c.y_prev) * (q / (1.0 - jnp.minimum(q, 0.9)))
        return eqx.tree_at(
            lambda c: (
                (c.y, c.k, c.steps, c.y_prev, c.est, c.dist, c.moved, c.q)
                + (c.status, c.phase, c.error, c.tconv, c.eint_prev, c.dmin, c.since)
            ),
            c,
            (
                jnp.where(at_rest & geometric, y_limit, c.y),
                c.k + landed,
                jnp.where(landed, 0, c.steps),
                jnp.where(landed, c.y, c.y_prev),
                jnp.where(landed, est, c.est),
                jnp.where(landed, d, c.dist),
                jnp.where(landed, moved, c.moved),
                jnp.where(landed, q, c.q),
                status,
                jnp.where(conv, est, c.phase),
                jnp.where(conv, tail, c.error),
                jnp.where(done, c.t, c.tconv),
                jnp.where(landed, c.eint, c.eint_prev),
                dmin,
                since,
            ),
        )

    def n_short(c):
        return jnp.sum((c.status == _RUNNING) & (c.t < (c.k + 1) * T))

    def period(c):
        c = jax.lax.while_loop(lambda c: n_short(c) > stop_count, step, c)
        return checkpoint(c)

    def prepare(c: _Carry) -> _Carry:
        # Component-major states, and the first stage of the next step (recomputed here rather
        # than carried in from outside the compiled call; a non-finite field is rejected by
        # the first step).
        y = c.y.T
        f0 = fields(c.t, y)
        f0 = jnp.where(jnp.isfinite(f0), f0, 0.0)
        # A unit tangent transverse to the flow (in cycle units), unless carried in (a continued batch).
        fs = f0 / scale_c
        fn = jnp.sqrt(functools.reduce(operator.add, [fs[i] ** 2 for i in range(n)]))
        fs = fs / jnp.where(fn > 0, fn, 1.0)
        # The unit vector least aligned with the flow, made orthogonal to it.
        j = jnp.argmin(jnp.abs(fs), axis=0)
        e = (jnp.arange(n)[:, None] == j[None, :]).astype(fs.dtype)
        u0 = e - fs * jnp.sum(fs * e, axis=0)
        u0 = u0 / jnp.sqrt(jnp.sum(u0 * u0, axis=0))
        u = jnp.where(jnp.all(c.u == 0, axis=1)[None, :], u0, c.u.T)
        return eqx.tree_at(lambda c: (c.y, c.f, c.y_prev, c.u), c, (y, f0, c.y_prev.T, u))

    def finish(c: _Carry) -> _Carry:
        return eqx.tree_at(
            lambda c: (c.y, c.f, c.y_prev, c.u), c, (c.y.T, c.f.T, c.y_prev.T, c.u.T)
        )

    return dict(
        fields=fields,
        step=step,
        checkpoint=checkpoint,
        n_short=n_short,
        period=period,
        running=lambda c: jnp.sum(c.status == _RUNNING) > stop_count,
        prepare=prepare,
        finish=finish,
        stop_count=stop_count,
    )


@exported_jit
def _advance(model, cycle, carry, args, solver, tol, max_steps, stop_fraction, place):
    kernel = lambda c, rep: _kernel(*rep[:2], c, rep[2], solver, *rep[3:])
    rep = (model, cycle, args, tol, max_steps, stop_fraction)
    return shard_batch(kernel, carry, rep, place=place)


def _advance_inputs(model, cycle, flat, bad, settings, shapes_only=False):
    """``((cycle-free positional inputs), keywords), calib, theta_pad`` of `_advance` for the
    ``(n, model.n)`` states ``flat`` (``bad``: the rows reported INVALID_INPUT): the batch
    padded with calibration lanes and laid out on the devices. ``settings``: `asymptotic_phase`'s
    ``(args, solver, rtol, atol, phase_tol, escape_radius, max_periods, max_steps, devices)``,
    checked. Shared by `asymptotic_phase` and `prefetch_phase_kernel`, so that a prefetched
    program has the call's own key."""
    args, solver, rtol, atol, phase_tol, escape_radius, max_periods, max_steps, devices = settings
    n = flat.shape[0]
    # The batch is padded to a bucket size (so batches of nearby sizes share one compilation:
    # powers of two up to 4096, then multiples of 1024) with on-cycle lanes at evenly spaced
    # phases, run for two periods: their phase drift is the integration error of a trajectory on
    # the cycle at these settings, which calibrates every point's error bound.
    size = -(-(n + _CALIB) // 1024) * 1024 if n + _CALIB > 4096 else _next_bucket(n + _CALIB)
    place = resolve_devices(devices)
    if place is not None:
        size = place.round_up(size)
    theta_pad = TWO_PI * (np.arange(size - n) % _CALIB) / _CALIB
    # (The prefetch's cycle has the real one's shapes only: its lanes are zeros, not states.)
    lanes = np.zeros((size - n, flat.shape[1])) if shapes_only else cycle.state(theta_pad)
    flat = np.concatenate([flat, np.asarray(lanes)])
    calib = np.arange(size) >= n
    status0 = np.where(
        np.concatenate([bad, np.zeros(size - n, bool)]), int(PhaseStatus.INVALID_INPUT), _RUNNING
    )
    limit = np.where(calib, 2, int(max_periods))
    dt0 = 1.0 if shapes_only else float(cycle.period) / 64
    keywords = dict(
        args=args,
        solver=solver,
        # Traced, not static: new tolerances or limits do not recompile.
        tol=tuple(device_array(v, float) for v in (rtol, atol, phase_tol, escape_radius)),
        max_steps=device_array(int(max_steps)),
        place=place,
        stop_fraction=device_array(0.0),
    )
    carry = _start(flat, status0, dt0, limit, calib)
    return ((put_batch(carry, place),), keywords), calib, theta_pad


def prefetch_phase_kernel(
    model,
    batch: int,
    *,
    num_points: int = 8192,
    **settings,
):
    """Trace, store and compile `asymptotic_phase`'s kernel for ``batch`` states of a smooth
    ``model`` and a cycle of ``num_points`` samples (`find_limit_cycle`'s default), in a
    background thread (`jaxphase._aot` prefetch), before the cycle is known: the kernel needs
    only its shapes. ``jaxphase isochrons`` starts it while it finds the cycle. ``settings``:
    `asymptotic_phase`'s keywords, with its defaults (a call with others simply compiles its
    own). Returns the thread, or None where there is nothing to do (another model kind, no
    store, under a trace)."""
    import inspect

    from ._cycle.shooting import _cycle_shapes

    if model.kind != "smooth" or not hasattr(_advance, "prefetch"):
        return None
    defaults = {
        p.name: p.default
        for p in inspect.signature(asymptotic_phase).parameters.values()
        if p.kind is inspect.Parameter.KEYWORD_ONLY
    }
    unknown = sorted(set(settings) - set(defaults))
    if unknown:
        raise TypeError(f"prefetch_phase_kernel() got unexpected keyword arguments {unknown}")
    s = {**defaults, **settings}
    keys = "args solver rtol atol phase_tol max_periods escape_radius max_steps devices"
    args, solver, rtol, atol, phase_tol, max_periods, escape_radius, max_steps, devices = (
        s[k] for k in keys.split()
    )
    leaves = jax.tree_util.tree_leaves((model, args))
    if any(isinstance(x, jax.core.Tracer) for x in leaves):
        return None
    escape_radius = _check_settings(rtol, atol, phase_tol, max_periods, max_steps, escape_radius)
    # A cycle of the real one's structure, shapes and dtypes (its values are not used), put on
    # the device from numpy: no small XLA program is compiled for it.
    shapes = _cycle_shapes(model.n, num_points)
    cycle = jax.tree_util.tree_map(lambda x: jax.device_put(np.zeros(x.shape, x.dtype)), shapes)
    flat = np.zeros((batch, model.n))
    settings = (args, solver, rtol, atol, phase_tol, escape_radius, max_periods, max_steps, devices)
    inputs, _, _ = _advance_inputs(
        model, cycle, flat, np.zeros(batch, bool), settings, shapes_only=True
    )
    return _advance.prefetch(model, cycle, *inputs[0], **inputs[1])


def _start(y, status, dt0, limit, calib):
    # Built in numpy where the inputs are concrete: the kernel's first call moves it to the
    # device(s) at once (no dozen small XLA dispatches on the host). Traced by phase_function.
    xp = np if on_host(y, status, dt0, limit, calib) else jnp
    y = xp.asarray(y, dtype=float)
    m = y.shape[0]
    nan = xp.full(m, np.nan)
    return _Carry(
        y=y,
        f=xp.zeros_like(y),
        t=xp.zeros(m),
        dt=xp.full(m, dt0),
        k=xp.zeros(m, dtype=int),
        steps=xp.zeros(m, dtype=int),
        y_prev=y,
        est=nan,
        dist=nan,
        moved=nan,
        q=nan,
        status=xp.asarray(status),
        phase=nan,
        error=nan,
        eint=xp.zeros(m),
        eint_prev=xp.zeros(m),
        u=xp.zeros_like(y),
        amp=xp.zeros(m),
        eamp=xp.zeros(m),
        ezs=xp.zeros(m),
        dmin=xp.full(m, np.inf),
        since=xp.zeros(m, dtype=int),
        tconv=xp.zeros(m),
        limit=xp.broadcast_to(xp.asarray(limit, dtype=int), (m,)),
        calib=xp.broadcast_to(xp.asarray(calib, dtype=bool), (m,)),
    )


def _next_bucket(k: int) -> int:
    return max(64, 1 << math.ceil(math.log2(max(k, 1))))


@exported_jit
def _classify_rest(model, y, args):
    """For states where a trajectory came to rest: refine the equilibrium (Newton on F = 0) and
    tell a stable one (another attractor) from an unstable one (a phaseless set)."""
    f = lambda y: model.vector_field(0.0, y, args)

    def one(y):
        def newton(y, _):
            J = jax.jacfwd(f)(y)
            dy = jnp.linalg.solve(J, f(y))
            return jnp.where(jnp.all(jnp.isfinite(dy)), y - dy, y), None

        y, _ = jax.lax.scan(newton, y, None, length=8)
        lam = jnp.linalg.eigvals(jax.jacfwd(f)(y))
        return jnp.max(lam.real)

    return jax.vmap(one)(y)


def _calibration(est, theta, eint, xp=jnp):
    """``(factor, bound_cycle)`` from the on-cycle calibration lanes (phases ``theta``, run two
    periods): how pessimistic the accumulated error bound ``eint`` is against the lanes' actual
    phase drift, and the bound of a trajectory on the cycle over two periods. ``xp=np`` on the
    host (concrete kernel results: no eager XLA ops), ``jnp`` inside traces."""
    drift = xp.max(xp.abs(_wrap(xp.asarray(est) - xp.asarray(theta), xp)))
    bound = xp.max(xp.asarray(eint))
    return xp.where(bound > 0, drift / xp.where(bound > 0, bound, 1.0), 1.0), bound


def _finish(
    status, phase, error, eint, eamp, ezs, k, factor, bound_cycle, growth, phase_tol, xp=jnp
):
    """Final ``(phase, status, error, amplification)`` of kernel results: the integration error
    added to the error, ILL_CONDITIONED and the rest classification applied, NaN where neither
    CONVERGED nor ILL_CONDITIONED. Shared by `asymptotic_phase` (``xp=np``, on concrete
    results) and `phase_function` (``jnp``, traced): one implementation of the phase logic.
    ``amplification`` is each point's integration-error bound over that of a trajectory on the
    cycle for the same time (1 for a well-conditioned point)."""
    status, eint, eamp, ezs, k = (xp.asarray(v) for v in (status, eint, eamp, ezs, k))
    # Integration error: each point's accumulated bound (local error estimates times the phase's
    # sensitivity) scaled by how pessimistic that bound is on the cycle lanes, times 20 for
    # safety. Measured on the 200 x 200 Van der Pol map against a 1e-12 reference: the reported
    # error is 1.5-40 x the actual one, and >= 1.5 x for the points near the unstable focus
    # (at 10 x, 4 of 40 000 were under-reported by up to 1.4 x). `eamp` is the same bound with
    # each error carried forward by the transverse stretch that follows it (repelling sets).
    # The amplified excess is not calibrated: the cycle lanes measure how pessimistic the bound
    # is for errors on the cycle (where much of it cancels over a period: factor ~ 5e-3 at the
    # defaults), while a stretched error does not cancel. Uncalibrated it covered the actual
    # error of every point of the two-cycle model next to its repelling cycle, by 3-30 x
    # (tests/test_phase_trust.py). The excess is over `ezs`, the same errors unstretched, not
    # over `eint`: near an unstable focus `eint`'s slow-flow sensitivity (~ 1 / speed) makes it
    # larger than `eamp`, and calibrated by the cycle lanes it under-reported there once the
    # calibration factor fell at tight tolerances (Van der Pol from (1e-4, 0) at rtol = atol =
    # 1e-12: 6.3e-10 reported, 2.1e-9 actual against DOP853 at 1e-13; `eamp` 9.4e-8).
    bound = xp.maximum(eint, eamp)
    excess = xp.maximum(eamp - ezs, 0.0)
    integration = 20.0 * factor * eint + xp.maximum(20.0 * factor, 1.0) * excess + 1e-14 * k
    amplification = bound / xp.maximum((bound_cycle / 2) * xp.maximum(k, 1), 1e-300)
    conv = status == PhaseStatus.CONVERGED
    total = error + integration
    # A point whose bound is 1e3 times that of a cycle trajectory over the same time passed so
    # near a repelling set (an equilibrium, an unstable cycle, a saddle's stable manifold) that
    # its phase is ill-conditioned at these tolerances: where that also puts its error above
    # phase_tol, ILL_CONDITIONED, with the estimate and its (honest) error.
    ill = conv & (amplification > 1e3) & (total > phase_tol)
    status = xp.where(ill, PhaseStatus.ILL_CONDITIONED, status)
    # A state at rest on a stable equilibrium (growth < 0) belongs to another attractor.
    settled = xp.where(growth < 0, PhaseStatus.OTHER_ATTRACTOR, PhaseStatus.EQUILIBRIUM)
    status = xp.where(status == _AT_REST, settled, status)
    ok = (status == PhaseStatus.CONVERGED) | ill
    phase = xp.where(ok, phase, xp.nan)
    # mod can round 2 pi - tiny up to exactly 2 pi.
    phase = xp.where(phase >= TWO_PI, 0.0, phase)
    return phase, status, xp.where(ok, total, xp.nan), amplification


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
    **options,
) -> AsymptoticPhase:
    """The asymptotic phase of every initial condition in ``y0s``.

    ``theta(y0)`` is the phase of the cycle point whose trajectory the trajectory from ``y0``
    approaches: ``|phi_t(y0) - gamma((theta(y0) + omega t) / omega)| -> 0``. Phase is in radians
    in [0, 2 pi), zero at ``cycle.y0``.

    Method (docs/isochrons.md): every point is integrated with its own adaptive step (an
    explicit Runge-Kutta tableau, Dopri8 by default, vectorised over the batch), so its result
    does not depend on the other points of the batch. After each period the state is projected
    onto the cycle (nearest point in units of the cycle's extent per component, `cycle_scales`,
    refined by Newton on the cycle interpolant) and its phase is corrected along the linear
    isochron, ``theta* + Z(theta*) . (y - gamma(theta*))``, whose error is O(distance^2). A point
    is ``CONVERGED`` only when the final state is within 1e-3 (scaled) of the reported cycle point
    and the geometric tail of successive estimates is below ``phase_tol``; ``error`` adds the
    integration error, from local error estimates calibrated against on-cycle lanes run beside the
    batch. Stragglers continue from where they are in a smaller batch.

    Accuracy: with the defaults (Dopri8, rtol = atol = 1e-9, phase_tol = 1e-9) phases agree
    with the Stuart–Landau closed form to ~2e-10 rad, with a 1e-12 scipy reference to ~1e-9 rad
    on Van der Pol, and on the model zoo (Hodgkin-Huxley, Morris-Lecar, relaxation Van der Pol,
    FitzHugh-Nagumo, a 3-D repressilator) on-cycle states return their phase to < 1e-8 (4e-8 on
    type I Morris-Lecar); tests/test_phase.py and tests/test_zoo.py state the tolerances.

    Arguments:
        model, cycle: the oscillator and its `LimitCycle`.
        y0s: initial conditions, shape ``(..., n)``; NaN/inf rows get status ``INVALID_INPUT``.
        phase_tol: target phase error (rad).
        max_periods: time limit, in periods; later points get ``MAX_TIME``.
        escape_radius: trajectories farther than this many cycle extents from the cycle's
            centre (in every component's own units, `cycle_scales`; default 1e3) are
            ``DIVERGED``, as are those moving 1e3 times faster than the fastest cycle point.
        solver: an explicit Runge-Kutta solver with an error estimate (``diffrax.Dopri8()``,
            ``Dopri5()``, ``Tsit5()``, ``Bosh3()``); its tableau is used, one step size per point.
        rtol, atol: the step-size controller's tolerances; ``atol`` is relative to each
            component's range on the cycle, so the control does not depend on units.
        max_steps: steps per point per period before ``SOLVER_FAILED``.
        devices: ``"all"`` (every device of this process, `jax.local_devices()`) or a list of
            devices to shard the batch across (each device integrates its slice on its own;
            since every point has its own step size, results equal one device's).
            ``None`` (default): one device. Across hosts, see `isochron_map`'s ``processes``
            and ``docs/scaling.md``.
        options: the model kind's own settings, for the kinds that have them (a smooth model
            has none: ``TypeError``). `BeltFriction` in event mode: ``method`` (``"kernel"``
            or ``"diffrax"``), ``t_max`` (overrides ``max_periods``), ``max_segments``,
            ``escape_amplitude``; a forced model (`SoftImpactOscillator`): ``t0``,
            ``capture_radius``, ``max_crossings`` (docs/api.md).

    Returns:
        An `AsymptoticPhase` with the batch shape of ``y0s``.

    Example:
        >>> model = jp.VanDerPol(); cycle = jp.find_limit_cycle(model)
        >>> res = jp.asymptotic_phase(model, cycle, jnp.array([[0.0, 0.5], [1.0, 0.75]]))
        >>> res.phase, res.status   # radians, PhaseStatus codes
    """
    # The model kind's own kernel (forced, hybrid: see AbstractOscillator._asymptotic_phase);
    # NotImplemented for a smooth autonomous ODE, which the kernel below handles.
    own = model._asymptotic_phase(
        cycle,
        y0s,
        args=args,
        solver=solver,
        rtol=rtol,
        atol=atol,
        phase_tol=phase_tol,
        max_periods=max_periods,
        escape_radius=escape_radius,
        max_steps=max_steps,
        devices=devices,
        **options,
    )
    if own is not NotImplemented:
        return own
    if options:
        raise TypeError(
            f"asymptotic_phase got options {sorted(options)} that {type(model).__name__} (a "
            f"{model.kind} model) does not take: they are the settings of the hybrid belt "
            "(method, t_max, max_segments, escape_amplitude) or of forced models (t0, "
            "capture_radius, max_crossings)"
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
    _tableau(solver)
    escape_radius = _check_settings(rtol, atol, phase_tol, max_periods, max_steps, escape_radius)
    batch = y0s.shape[:-1]
    flat = y0s.reshape(-1, model.n)
    n = flat.shape[0]
    if n == 0:
        z = np.zeros(batch)
        return AsymptoticPhase(*(jnp.asarray(z) for z in (z, z.astype(int), z, z, z)))
    bad = ~np.all(np.isfinite(flat), axis=1)
    # A NaN row is replaced by a harmless state and reported INVALID_INPUT.
    flat = np.where(bad[:, None], np.asarray(cycle.y0), flat)
    settings = (args, solver, rtol, atol, phase_tol, escape_radius, max_periods, max_steps, devices)
    inputs, calib, theta_pad = _advance_inputs(model, cycle, flat, bad, settings)
    # One pass to the end: every point runs until it has a status. (A second, small batch for
    # the last 1 % of a large batch, from where they were, lost on every map measured: 200 x 200
    # maps of Van der Pol, Morris-Lecar I and II and FitzHugh-Nagumo spent 1.1-2.2 times as
    # long in the map warm and 1.3-2.2 times cold, its program being one more compilation, and
    # on two devices one more trace in every process. Each point's arithmetic is its own either
    # way: the phases and statuses were bit for bit the same.)
    carry = _advance(model, cycle, *inputs[0], **inputs[1])
    keys = ("status", "phase", "error", "tconv", "dist", "est", "eint", "eamp", "ezs", "k", "y")
    out = {k: np.array(getattr(carry, k)) for k in keys}
    factor, bound_cycle = _calibration(out["est"][calib], theta_pad, out["eint"][calib], np)
    out = {k: v[:n] for k, v in out.items()}
    rest = np.nonzero(out["status"] == _AT_REST)[0]
    growth = np.full(n, np.nan)
    if rest.size:
        m = _next_bucket(rest.size)
        pts = np.concatenate(
            [out["y"][rest], np.broadcast_to(out["y"][rest[:1]], (m - rest.size, model.n))]
        )
        growth[rest] = np.asarray(_classify_rest(model, device_array(pts), args))[: rest.size]
    phase, status, error, amplification = _finish(
        out["status"],
        out["phase"],
        out["error"],
        out["eint"],
        out["eamp"],
        out["ezs"],
        out["k"],
        factor,
        bound_cycle,
        growth,
        phase_tol,
        xp=np,
    )
    # Ill-conditioned points (integration errors amplified 10 times beyond a cycle trajectory's,
    # and an error above phase_tol) are solved again at 1e-3 times the tolerances: the second
    # solve is the better estimate, and its difference from the first checks the first's bound.
    # Where that bound was too small by some factor, the second's is scaled by that factor.
    suspect = ((status == PhaseStatus.CONVERGED) & (amplification > 10) & (error > phase_tol)) | (
        status == PhaseStatus.ILL_CONDITIONED
    )
    tight = (max(rtol * 1e-3, _TOL_FLOOR), max(atol * 1e-3, _TOL_FLOOR))
    if (
        suspect.any()
        and not _REFINING
        and (tight[0] < rtol / 2 or tight[1] < atol / 2)
        and not isinstance(rtol, jax.core.Tracer)
    ):
        idx = np.nonzero(suspect)[0]
        _REFINING.append(True)
        try:
            again = asymptotic_phase(
                model,
                cycle,
                flat[idx],
                args=args,
                solver=solver,
                rtol=tight[0],
                atol=tight[1],
                phase_tol=phase_tol,
                max_periods=max_periods,
                escape_radius=escape_radius,
                max_steps=max_steps,
                devices=devices,
            )
        finally:
            _REFINING.pop()
        p2, s2, e2 = (np.asarray(v) for v in (again.phase, again.status, again.error))
        done = (s2 == PhaseStatus.CONVERGED) | (s2 == PhaseStatus.ILL_CONDITIONED)
        # The tighter solve also decides where the trajectory goes (next to a repelling set the
        # first may have crossed it): its classification replaces the first's; its failures
        # (more steps per period, MAX_TIME) do not.
        miss = np.abs(_wrap(p2 - phase[idx], np)) / np.where(error[idx] > 0, error[idx], 1e-300)
        e2 = e2 * np.maximum(1.0, np.where(done, miss, 1.0))
        # A second bound that had to be scaled up and still exceeds phase_tol: ill-conditioned.
        s2 = np.where(done & (miss > 1) & (e2 > phase_tol), PhaseStatus.ILL_CONDITIONED, s2)
        keep = done | (s2 == PhaseStatus.OTHER_ATTRACTOR) | (s2 == PhaseStatus.EQUILIBRIUM)
        ii = idx[keep]
        phase[ii], status[ii], error[ii] = p2[keep], s2[keep], e2[keep]
        out["tconv"][ii] = np.asarray(again.time)[keep]
        out["dist"][ii] = np.asarray(again.distance)[keep]
    return AsymptoticPhase(
        phase=device_array(phase.reshape(batch)),
        status=device_array(status.reshape(batch)),
        error=device_array(error.reshape(batch)),
        time=device_array(out["tconv"].reshape(batch)),
        distance=device_array(out["dist"].reshape(batch)),
    )
