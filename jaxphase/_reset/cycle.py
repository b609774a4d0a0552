"""The limit cycle of a reset model: the fixed point of the reset-to-reset map.

Phase zero is the state just after the reset, ``y0 = y+``. The cycle is the smooth segment
from ``y+`` to the next event ``g(y-) = 0`` (crossed in the model's ``event_direction``), of
duration ``T``, closed by the reset ``R(y-) = y+``. One reset per period.

``y+`` is the fixed point of the reset-to-reset (Poincare) map ``P(y) = R(phi_tau(y)(y))``,
``tau(y)`` the time to the event: a few iterations of ``P`` from the first guess, then Newton's
method with ``DP = DR (I - f- grad_g^T / (grad_g . f-)) Phi`` (``Phi`` the flow's Jacobian
from the variational equation integrated beside the segment, the bracket the event time's
dependence on the start). For a reset to a fixed value (a leaky integrate-and-fire neuron)
``P`` is constant and the first iteration is exact.

The monodromy is ``M = S Phi`` with ``S`` the reset's saltation matrix (saltation.py): it maps
``f+`` to itself (the trivial multiplier 1) and shares its other eigenvalues with ``DP``. The
infinitesimal PRC is the adjoint ``dZ/dt = -J^T Z`` integrated backward along the segment from
``Z(T-) = S^T Z(0+)``, with ``Z(0+)`` the left eigenvector of ``M`` for the multiplier 1,
normalised to ``Z . f = omega`` (conserved along the segment: its drift is the
``normalisation_error``). ``Z`` jumps at the reset: ``Z(0+) != Z(T-)`` in general.

The search runs on the host (a Newton loop around one compiled segment kernel): a reset cycle
is not differentiable with respect to parameters, and not for ``jax.jit`` of the whole call.
"""

from __future__ import annotations

import diffrax as dfx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from .._aot import exported_jit
from .._hostchecks import no_host_checks
from .._interp import PhaseJumps, hermite_jumps, hermite_open
from .._results import AbstractCycle
from .._status import CYCLE_MESSAGES, CycleStatus
from .saltation import reset_saltation_matrix
from .segment import event_value, segment

_TWO_PI = 2 * np.pi
#: The trivial multiplier must be within this of 1 (as `find_limit_cycle`'s TRIVIAL_TOL).
TRIVIAL_TOL = 1e-4
#: Non-trivial multipliers must be below ``1 - STABILITY_MARGIN`` in modulus for SUCCESS.
STABILITY_MARGIN = 1e-6
#: ``max |Z . f - omega| / omega`` allowed for SUCCESS (the core's PRC_NORM_TOL).
NORM_TOL = 1e-6
#: The closure ``|R(y(T)) - y+|`` allowed for SUCCESS, per component scale.
CLOSURE_TOL = 1e-6
#: Steps of the sampling solves (one period; an integrate-and-fire period takes ~10^2).
_SAMPLE_STEPS = 4096
_FIXED_POINT_ITERATIONS = 3
_NEWTON_ITERATIONS = 30


class ResetCycle(AbstractCycle):
    """The limit cycle of a reset model (`AbstractResetOscillator`), from `find_limit_cycle`.

    Phase ``theta = omega t`` in radians in [0, 2 pi), **zero just after the reset**: ``y0`` is
    the post-reset state ``y+`` and ``t`` the time since the reset.

    Attributes:
        period: ``T`` (model time units), the time from a reset to the next event.
        y0: the post-reset state ``y+`` (phase zero).
        states, velocities: the cycle and the smooth field at ``theta = 2 pi j / M``.
        Z: the infinitesimal PRC at ``theta`` (rad per unit state, ``Z . F = omega``): the
            adjoint with the reset's saltation matrix. ``Z[0]`` is ``Z(0+)``, just after the
            reset; ``Z_minus`` is ``Z(T-)``, just before it (``Z`` jumps there).
        floquet_multipliers: the eigenvalues of ``monodromy``, the trivial one (1) first.
        monodromy: ``S Phi(T)``, the saltation matrix times the segment's flow Jacobian.
        status: a `CycleStatus` code (0 = SUCCESS). NO_OSCILLATION: no event from the first
            guess (e.g. a neuron whose input is below threshold); numbers are then NaN.
        closure_error: ``max_i |R(y(T)) - y+|_i / scale_i`` (``scale_i`` the larger of
            ``|y+_i|``, ``|y-_i|`` and ``|y+_i - y-_i|``; 1 where all are 0).
        normalisation_error: ``max |Z . F - omega| / omega`` over the samples.
        y_minus: the state just before the reset, ``y-`` (``R(y-) = y+``);
            ``velocity_minus`` the smooth field there.
        Z_minus: ``Z(T-) = S^T Z(0+)``.
        saltation: the reset's saltation matrix ``S`` at ``y-``.
        Z_slopes, Z_minus_slope: ``dZ / dtheta`` at the samples and just before the reset
            (the adjoint equation ``-J^T Z / omega``), the slopes of `prc`'s interpolant.
        jumps, state_jumps, event_index, saltations: for a model with several events only
            (None otherwise; multi.py): the cycle's resets in order, the last being the reset
            of event 0 at phase 2 pi = 0. ``jumps`` is a `PhaseJumps` of ``Z`` at the reset
            phases (``theta``, one-sided values and slopes; the reset at phase zero is listed
            at 0), ``state_jumps`` the same for the state (``y-``, ``y+``, ``F / omega``),
            ``event_index`` the event that fired at each reset (the first of an instant's
            cascade), ``saltations`` each reset's saltation matrix. ``y_minus``, ``Z_minus``,
            ``saltation``, ... are the phase-zero reset's; ``monodromy`` is the product of
            every segment's flow Jacobian and every saltation matrix over the period.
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
    normalisation_error: Float[Array, ""]
    y_minus: Float[Array, " n"]
    velocity_minus: Float[Array, " n"]
    Z_minus: Float[Array, " n"]
    saltation: Float[Array, "n n"]
    Z_slopes: Float[Array, "M n"]
    Z_minus_slope: Float[Array, " n"]
    jumps: PhaseJumps | None = None
    state_jumps: PhaseJumps | None = None
    event_index: Int[Array, " m"] | None = None
    saltations: Float[Array, "m n n"] | None = None
    status_enum = CycleStatus  # (a class variable: prints ``status=SUCCESS``)

    @property
    def theta(self) -> Float[Array, " M"]:
        return jnp.arange(self.num_points) * (_TWO_PI / self.num_points)

    def _open(self, values, end, slopes, end_slope, theta):
        # The cycle (and Z) jump at 2 pi = 0: the value just before the reset is the last node
        # (a periodic interpolant would be wrong on the last interval).
        return hermite_open(values, end, slopes, end_slope, theta)

    def state(self, theta: Float[ArrayLike, " *batch"]) -> Float[Array, "*batch n"]:
        """The cycle at ``theta`` (Hermite interpolation with exact slopes, one-sided at the
        reset: ``state(0) = y+``, ``state(2 pi - 0) -> y-``; piecewise between the resets of
        a model with several events, right-continuous at each)."""
        if self.state_jumps is not None:
            return hermite_jumps(self.states, self.velocities / self.omega, self.state_jumps, theta)
        return self._open(
            self.states,
            self.y_minus,
            self.velocities / self.omega,
            self.velocity_minus / self.omega,
            theta,
        )

    def prc(self, theta: Float[ArrayLike, " *batch"]) -> Float[Array, "*batch n"]:
        """``Z(theta)`` between the samples: cubic Hermite interpolation with the adjoint
        equation's slopes, one-sided at the reset (``prc(0) = Z(0+)``, ``prc(2 pi - 0) ->
        Z(T-)``; piecewise between the resets of a model with several events)."""
        if self.jumps is not None:
            return hermite_jumps(self.Z, self.Z_slopes, self.jumps, theta)
        return self._open(self.Z, self.Z_minus, self.Z_slopes, self.Z_minus_slope, theta)


# -- kernels -----------------------------------------------------------------------------------


@exported_jit
@no_host_checks
def _step(model, y, t1, rtol, atol, max_steps):
    """One application of the reset-to-reset map with its Jacobian and the event data."""
    seg = segment(model, y, t1, rtol=rtol, atol=atol, max_steps=max_steps, variational=True)
    ym = seg.y_minus
    f = lambda z: jnp.asarray(model.vector_field(0.0, z, None), dtype=z.dtype)
    reset = lambda z: jnp.asarray(model.reset(z), dtype=z.dtype)
    yp = reset(ym)
    f_minus, f_plus = f(ym), f(yp)
    grad_g = jax.grad(lambda z: event_value(model, z))(ym)
    DR = jax.jacfwd(reset)(ym)
    n = y.shape[0]
    dg = jnp.dot(grad_g, f_minus)
    proj = jnp.eye(n) - jnp.outer(f_minus, grad_g) / dg
    DP = DR @ proj @ seg.phi
    S = reset_saltation_matrix(f_minus, f_plus, DR, grad_g)
    return dict(
        P=yp,
        DP=DP,
        S=S,
        phi=seg.phi,
        tau=seg.tau,
        y_minus=ym,
        f_minus=f_minus,
        f_plus=f_plus,
        dg=dg,
        hit=seg.hit,
        ok=seg.ok,
        max_steps=seg.max_steps,
    )


def _chunks(num_points: int) -> int:
    """The number of backward chunks: the largest power of 2 <= 64 dividing ``num_points``."""
    k = 1
    while k < 64 and num_points % (2 * k) == 0:
        k *= 2
    return k


def sample_arc(f, y_start, t1, z_end, ts, ctrl):
    """States and Z of one smooth arc of ``y' = f(y)`` from ``y_start`` at time 0 to ``t1``,
    at the times ``ts`` (``(M + 1,)``, non-decreasing in [0, t1], the last ``t1``; ``M`` a
    multiple of `_chunks`'s count), shared by the one-event cycle (`_sample`) and the segments
    of several-event cycles (multi.py's ``_sample_piece``).

    The states come from one forward solve. The adjoint ``Z' = -J^T Z`` is integrated backward
    from ``z_end`` (Z just before ``t1``) in chunks (`_chunks`, up to 64): each chunk
    integrates the state backward beside ``Z``, restarted from the forward solution at the
    chunk's end, so the backward state never drifts (over a whole period it would amplify
    errors along the contracting directions by ``1 / |mu|``; over a chunk by its 64th root).
    ``ctrl`` is the step-size controller of both. Returns ``(states (M + 1, n), Z (M, n), Z at
    time 0, ok)``.
    """
    fwd = dfx.diffeqsolve(
        dfx.ODETerm(lambda t, y, a: f(y)),
        dfx.Dopri8(),
        0.0,
        t1,
        None,
        y_start,
        stepsize_controller=ctrl,
        saveat=dfx.SaveAt(ts=ts),
        max_steps=_SAMPLE_STEPS,
        throw=False,
    )
    states = fwd.ys
    num = ts.shape[0] - 1
    K = _chunks(num)
    L = num // K

    def adjoint(t, u, a):
        y, z = u
        fy, vjp = jax.vjp(f, y)
        return fy, -vjp(z)[0]

    def chunk(z_end, k):
        # Backward over [t_{kL}, t_{(k+1)L}], saving at t_{(k+1)L-1}, ..., t_{kL}.
        hi = (k + 1) * L
        times = jax.lax.dynamic_slice(ts, (k * L,), (L,))[::-1]
        sol = dfx.diffeqsolve(
            dfx.ODETerm(adjoint),
            dfx.Dopri8(),
            ts[hi],
            ts[k * L],
            None,
            (states[hi], z_end),
            stepsize_controller=ctrl,
            saveat=dfx.SaveAt(ts=times),
            max_steps=_SAMPLE_STEPS,
            throw=False,
        )
        z = sol.ys[1]
        return z[-1], (z[::-1], sol.result == dfx.RESULTS.successful)

    z_start, (Z, oks) = jax.lax.scan(chunk, z_end, jnp.arange(K), reverse=True)
    Z = Z.reshape(num, -1)
    ok = (fwd.result == dfx.RESULTS.successful) & jnp.all(oks)
    return states, Z, z_start, ok


@exported_jit
@no_host_checks
def _sample(model, y_plus, T, Z_minus, num_points, rtol, atol):
    """States, velocities, Z and its slopes at ``t_j = T j / M`` (`sample_arc` from ``y+``
    back from ``Z(T-)``), and Z's slope and the state at ``T-``."""
    f = lambda z: jnp.asarray(model.vector_field(0.0, z, None), dtype=z.dtype)
    ts = T * jnp.arange(num_points + 1) / num_points
    # dtmax: the samples are the dense output's, whose error on Dopri8's long steps (8 per
    # LIF period at rtol 1e-12) was 2e-10 relative; 64 steps per period make it negligible.
    ctrl = dfx.PIDController(rtol=rtol, atol=atol, dtmax=T / 64)
    states, Z, _, ok = sample_arc(f, y_plus, T, Z_minus, ts, ctrl)  # states: (M + 1, n)
    omega = 2 * jnp.pi / T
    slope = lambda y, z: -jax.vjp(f, y)[1](z)[0] / omega  # dZ / dtheta, the adjoint equation
    y_end = states[num_points]
    samples = states[:num_points]
    return (
        samples,
        jax.vmap(f)(samples),
        Z,
        jax.vmap(slope)(samples, Z),
        slope(y_end, Z_minus),
        y_end,
        ok,
    )


def _scale(a, b):
    s = np.maximum(np.maximum(np.abs(a), np.abs(b)), np.abs(a - b))
    return np.where(s > 0, s, 1.0)


def _host(d):
    return {k: np.asarray(v) for k, v in d.items()}


def _verdict(sampled, transversal, mults, closure, norm_err, simultaneous=False):
    """``(status, detail)`` of a shot reset cycle: the first failure in the order sampling,
    simultaneous events, grazing, periodicity (trivial multiplier and closure), stability,
    the adjoint's normalisation; ``detail`` ends the message of a failure. ``sampled``: the
    samples and the closure are finite; ``transversal``: every event is crossed with
    ``dg > 0``; ``simultaneous``: two events cross at one instant of the cycle."""
    if not sampled:
        return CycleStatus.SOLVER_FAILED, " (sampling the cycle failed)"
    if simultaneous:
        return CycleStatus.SOLVER_FAILED, (
            " (two events cross at the same instant on the cycle: the return map is not "
            "differentiable there)"
        )
    if not transversal:
        return CycleStatus.SOLVER_FAILED, " (the cycle grazes an event surface)"
    if abs(mults[0] - 1.0) > TRIVIAL_TOL or closure > CLOSURE_TOL:
        return CycleStatus.NOT_PERIODIC, ""
    if np.any(np.abs(mults[1:]) >= 1.0 - STABILITY_MARGIN):
        return CycleStatus.UNSTABLE, ""
    if norm_err > NORM_TOL:
        return CycleStatus.SOLVER_FAILED, (
            f" (the adjoint's normalisation drifted by {norm_err:.1e})"
        )
    return CycleStatus.SUCCESS, ""


def _failed(n, num_points, code, throw, detail=""):
    if throw:
        raise RuntimeError(CYCLE_MESSAGES[CycleStatus(code)] + detail)
    nan = lambda *s: jnp.full(s, jnp.nan)
    return ResetCycle(
        period=nan(),
        y0=nan(n),
        states=nan(num_points, n),
        velocities=nan(num_points, n),
        Z=nan(num_points, n),
        floquet_multipliers=nan(n),
        monodromy=nan(n, n),
        status=jnp.asarray(int(code)),
        closure_error=nan(),
        normalisation_error=nan(),
        y_minus=nan(n),
        velocity_minus=nan(n),
        Z_minus=nan(n),
        saltation=nan(n, n),
        Z_slopes=nan(num_points, n),
        Z_minus_slope=nan(n),
    )


def _refuse_tracers(*trees):
    leaves = jax.tree_util.tree_leaves(trees)
    if any(isinstance(x, jax.core.Tracer) for x in leaves):
        raise ValueError(
            "find_limit_cycle of a reset model runs its Newton loop on the host: it cannot be "
            "called under jax.jit, jax.grad or jax.vmap (a reset cycle is not differentiable "
            "with respect to parameters here; sweep parameters with a Python loop)"
        )


def _segment_failure(step) -> CycleStatus | None:
    if not bool(step["ok"]):
        return CycleStatus.MAX_STEPS if bool(step["max_steps"]) else CycleStatus.SOLVER_FAILED
    if not bool(step["hit"]):
        return CycleStatus.NO_OSCILLATION
    return None


def _inputs(model, y0, period_guess, num_points, rtol, atol):
    """The host checks of a reset-cycle call: ``(y0, t1, (rtol, atol))``, the start as a float
    array, the search window ``1000 * period_guess`` and the tolerances as arrays. Traced
    inputs are refused first (`_refuse_tracers`): the one-event and multi-event cycles alike."""
    _refuse_tracers(model, y0, period_guess)
    n = model.n
    y = np.asarray(model.default_y0 if y0 is None else y0, dtype=float)
    if y.shape != (n,):
        raise ValueError(f"y0 must have shape ({n},) for {type(model).__name__}, got {y.shape}")
    if not np.all(np.isfinite(y)):
        raise ValueError(f"y0 must be finite, got {y.tolist()}")
    hint = float(model.period_hint if period_guess is None else period_guess)
    if not (np.isfinite(hint) and hint > 0):
        raise ValueError(f"period_guess must be a positive finite number, got {hint}")
    if int(num_points) != num_points or num_points < 16:
        raise ValueError(f"num_points must be an integer >= 16, got {num_points}")
    t1 = jnp.asarray(1000.0 * hint)
    return y, t1, (jnp.asarray(float(rtol)), jnp.asarray(float(atol)))


def _converge(shoot, y, transients, jacobian, newton_tol):
    """The post-reset state of the cycle: ``transients`` shots of the return map, then Newton.

    ``shoot(y) -> (steps, failure)``: the segments of one period from ``y`` (the last one's
    ``"P"`` is the return map's value) or a `CycleStatus` failure; ``jacobian(steps)``: the
    return map's Jacobian from them. Returns ``(y, steps, None)`` at the best Newton iterate,
    or ``(None, None, status)`` for a failed shot or NEWTON_FAILED."""
    n = y.shape[0]
    for _ in range(transients):
        steps, bad = shoot(y)
        if bad is not None:
            return None, None, bad
        y = steps[-1]["P"]
    # Newton until the residual stops falling (quadratic convergence ends at round-off), so
    # that the cycle closes to ~1e-15, not just to newton_tol; SUCCESS needs <= newton_tol.
    best, best_r = None, np.inf
    for _ in range(_NEWTON_ITERATIONS):
        steps, bad = shoot(y)
        if bad is not None:
            return None, None, bad
        r = steps[-1]["P"] - y
        res = float(np.max(np.abs(r) / _scale(y, steps[-1]["y_minus"])))
        if not res < best_r / 2:
            if res < best_r:
                best, best_r = (y, steps), res
            break
        best, best_r = (y, steps), res
        if res <= 1e-15:
            break
        try:
            y = y - np.linalg.solve(jacobian(steps) - np.eye(n), r)
        except np.linalg.LinAlgError:
            break
        if not np.all(np.isfinite(y)):
            break
    if best is None or not best_r <= newton_tol:
        return None, None, CycleStatus.NEWTON_FAILED
    return *best, None


def _multipliers(M):
    """The eigenvalues of the monodromy ``M``: the one nearest 1 first, the rest by modulus,
    largest first."""
    mults = np.linalg.eigvals(M)
    k = int(np.argmin(np.abs(mults - 1.0)))
    mults = np.concatenate([mults[k : k + 1], np.delete(mults, k)])
    rest = mults[1:]
    return np.concatenate([mults[:1], rest[np.argsort(-np.abs(rest))]])


def _adjoint_start(M, f_plus, omega):
    """Z(0+): the left eigenvector of ``M`` for 1, normalised to ``Z . f+ = omega``."""
    n = M.shape[0]
    A = np.vstack([M.T - np.eye(n), f_plus[None, :]])
    b = np.concatenate([np.zeros(n), [omega]])
    return np.linalg.lstsq(A, b, rcond=None)[0]


def _normalisation_error(Z, vel, omega):
    """``max |Z . f - omega| / omega`` over the samples."""
    return float(np.max(np.abs(np.sum(Z * vel, axis=1) - omega)) / omega)


def _conclude(verdict, n, num_points, throw, arrays, **extra):
    """The result for a `_verdict` ``(status, detail)``: `_failed` for a failure (raised
    under ``throw``, as an UNSTABLE cycle is); else a `ResetCycle` of ``arrays`` (each through
    ``jnp.asarray``; ``period`` among them) and ``extra`` as given."""
    status, detail = verdict
    if status not in (CycleStatus.SUCCESS, CycleStatus.UNSTABLE):
        return _failed(n, num_points, status, throw, detail)
    if status == CycleStatus.UNSTABLE and throw:
        raise RuntimeError(CYCLE_MESSAGES[status] + f" (period {arrays['period']:.10g})")
    fields = {k: jnp.asarray(v) for k, v in arrays.items()}
    return ResetCycle(status=jnp.asarray(int(status)), **fields, **extra)


def reset_cycle(
    model,
    *,
    y0,
    period_guess,
    rtol,
    atol,
    num_points,
    max_steps,
    newton_tol,
    throw,
) -> ResetCycle:
    """The kernel behind `find_limit_cycle` for reset models (see the module docstring).

    ``period_guess`` sets the search window: a segment with no event within ``1000 *
    period_guess`` is NO_OSCILLATION (the trajectory settles without reaching the event, or its
    period is far longer than the guess)."""
    n = model.n
    y, t1, tols = _inputs(model, y0, period_guess, num_points, rtol, atol)
    run = lambda y: _host(_step(model, jnp.asarray(y), t1, *tols, int(max_steps)))

    def shoot(y):
        step = run(y)
        return [step], _segment_failure(step)

    y, steps, bad = _converge(
        shoot, y, _FIXED_POINT_ITERATIONS, lambda steps: steps[0]["DP"], newton_tol
    )
    if bad is not None:
        return _failed(n, num_points, bad, throw)
    (step,) = steps
    # The cycle through the converged post-reset state (the last step's event data are at y).
    T = float(step["tau"])
    S, phi = step["S"], step["phi"]
    M = S @ phi
    mults = _multipliers(M)
    omega = _TWO_PI / T
    Z0 = _adjoint_start(M, step["f_plus"], omega)
    Z_minus = S.T @ Z0
    states, vel, Z, dZ, dZ_minus, y_end, ok = _sample(
        model,
        jnp.asarray(y),
        jnp.asarray(T),
        jnp.asarray(Z_minus),
        int(num_points),
        *tols,
    )
    states, vel, Z = np.asarray(states), np.asarray(vel), np.asarray(Z)
    scale = _scale(y, step["y_minus"])
    closure = float(np.max(np.abs(np.asarray(model.reset(jnp.asarray(y_end))) - y) / scale))
    norm_err = _normalisation_error(Z, vel, omega)
    verdict = _verdict(
        bool(ok) and np.all(np.isfinite(Z)) and np.isfinite(closure),
        step["dg"] > 0,
        mults,
        closure,
        norm_err,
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
            y_minus=step["y_minus"],
            velocity_minus=step["f_minus"],
            Z_minus=Z_minus,
            saltation=S,
            Z_slopes=dZ,
            Z_minus_slope=dZ_minus,
        ),
    )
