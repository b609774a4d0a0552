"""Limit cycles by Newton shooting."""

from __future__ import annotations

import abc

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np
import optimistix as optx
from jaxtyping import Array, ArrayLike, Float, Int, PyTree

from ._aot import exported_jit
from ._host import device_array, is_concrete
from ._hostchecks import no_host_checks
from ._integrate import solve
from ._interp import TWO_PI, hermite, host_hermite, on_host, periodic_slopes
from ._models.base import AbstractOscillator
from ._results import AbstractCycle
from ._status import CYCLE_MESSAGES, CycleStatus


class AbstractPhaseCondition(eqx.Module):
    """Where phase zero is on a cycle.

    A phase condition is a scalar function ``g(y)`` of the state whose upward zero crossing
    along the cycle marks phase zero. Newton shooting appends ``g(y0) = 0`` to the periodicity
    equations; the transient is scanned for upward crossings of ``g`` to guess period and ``y0``.
    """

    @abc.abstractmethod
    def g(self, model: AbstractOscillator, y: Float[Array, " n"], args: PyTree) -> Float[Array, ""]:
        """The scalar whose upward zero crossing is phase zero."""

    def height(self, model, y, args) -> Float[Array, ""]:
        """Among several crossings per cycle, the one with the largest height is phase zero."""
        return jnp.zeros(())


class MaximumOf(AbstractPhaseCondition):
    """Phase zero at the (largest) maximum of state component ``index`` on the cycle: the default.

    This is the "peak" convention of XPPAUT's PRC tools and of the paper (Sec. 3.1).
    """

    index: int = eqx.field(static=True, default=0)

    def g(self, model, y, args):
        return -model.vector_field(0.0, y, args)[self.index]

    def height(self, model, y, args):
        return y[self.index]


class Section(AbstractPhaseCondition):
    """Phase zero where the cycle crosses the plane ``normal . y = offset`` with ``normal . F > 0``."""

    normal: Float[Array, " n"] = eqx.field(converter=lambda x: jnp.asarray(x, dtype=float))
    offset: Float[Array, ""] = eqx.field(
        converter=lambda x: jnp.asarray(x, dtype=float), default=0.0
    )

    def g(self, model, y, args):
        return jnp.dot(self.normal, y) - self.offset


#: Largest ``normalisation_error`` of a cycle whose adjoint samples are served as its PRC.
PRC_NORM_TOL = 1e-6
#: Largest ``|m_1 - 1|`` of the trivial Floquet multiplier of a SUCCESS or UNSTABLE cycle (every
#: periodic orbit of an autonomous flow has ``m_1 = 1`` exactly; the computed one misses by the
#: monodromy's error, measured below 1e-7 on the test models and XPPAUT's corpus).
TRIVIAL_TOL = 1e-4


class LimitCycle(AbstractCycle):
    """A stable limit cycle (or, with status UNSTABLE, an unstable one), sampled on a uniform
    phase grid.

    Phase ``theta`` is in radians in [0, 2 pi): ``theta = omega t`` along the cycle, with
    ``theta = 0`` at ``y0`` (the point chosen by the phase condition, by default the maximum of
    the first state component).

    Attributes:
        period: ``T``, in the model's time units.
        omega: ``2 pi / T`` (rad per time unit).
        y0: the state at phase zero, shape ``(n,)``.
        theta: the phase grid ``2 pi j / M``, ``j = 0..M-1`` (M = ``num_points``, default 8192).
        states: the cycle at ``theta``, shape ``(M, n)``.
        velocities: the vector field ``F`` at ``states`` (``d state / dt``), shape ``(M, n)``.
        Z: the infinitesimal PRC (gradient of the asymptotic phase) at ``theta``, shape ``(M, n)``,
            in rad per unit state, from the adjoint equation, normalised so ``Z . F = omega``.
        floquet_multipliers: all ``n`` multipliers, the trivial one (~1) first, the others by
            decreasing modulus; not differentiable. Multipliers below round-off of the monodromy
            (``|m| < 10 rtol |M|``) are not eigenvalues of it: in the plane the non-trivial one is
            always ``exp(divergence_integral)`` (Liouville, exact); in higher dimension a single
            unresolved one is recovered the same way (the product of all is
            ``exp(divergence_integral)``); where two or more are unresolved each holds the bound
            ``10 rtol |M|`` and ``floquet_resolved`` is False. Van der Pol at mu = 10:
            ``exp(-311.84)``, where the monodromy's eigenvalue is round-off (~1e-14).
        floquet_resolved: per multiplier, whether its value is resolved (False: an upper bound).
        floquet_log_multipliers: ``log`` of each multiplier (complex), exact where recovered from
            the trace, an upper bound of the real part where unresolved. It does not underflow
            where the multiplier does: Van der Pol at mu = 1000 has ``log m_2 = -2.887e6``.
        divergence_integral: ``int_0^T div F dt`` along the cycle, integrated with the samples
            (``= log det monodromy``).
        monodromy: the monodromy matrix ``d phi_T / d y0``.
        status: a `CycleStatus` code (0 = success). Only SUCCESS and UNSTABLE (a periodic
            orbit that repels) carry numbers: for every other status all fields but
            ``closure_error`` are NaN.
        closure_error: ``max_i |phi_T(y0) - y0|_i / range_i`` after shooting, in units of each
            component's range on the orbit (at most 1e-6 for SUCCESS).
        normalisation_error: ``max |Z . F - omega| / omega`` of the adjoint solution before the
            pointwise renormalisation; above ``1e-6`` (`PRC_NORM_TOL`) ``prc()`` is NaN.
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
    # None for cycles built elsewhere (forced and non-smooth cycles): then the multipliers are
    # the monodromy's eigenvalues as they are.
    floquet_log_multipliers: Array | None = None
    floquet_resolved: Array | None = None
    divergence_integral: Array | None = None
    status_enum = CycleStatus  # (a class variable: prints ``status=SUCCESS``)

    @property
    def omega(self) -> Float[Array, ""]:
        return TWO_PI / self.period

    @property
    def num_points(self) -> int:
        return self.states.shape[0]

    @property
    def theta(self) -> Float[Array, " M"]:
        return jnp.arange(self.num_points) * (TWO_PI / self.num_points)

    @property
    def floquet_exponents(self) -> Array:
        """``log(multiplier) / T`` (per time unit); the first is ~0. From
        ``floquet_log_multipliers`` where present (exact where recovered from the trace, an upper
        bound of the real part where ``floquet_resolved`` is False): Van der Pol at mu = 10 gives
        -16.35 (the log of the monodromy's round-off eigenvalue would say -1.70)."""
        if self.floquet_log_multipliers is not None:
            return self.floquet_log_multipliers / self.period
        return jnp.log(self.floquet_multipliers.astype(complex)) / self.period

    def state(self, theta: Float[ArrayLike, " *batch"]) -> Float[Array, "*batch n"]:
        """The cycle state at phase ``theta`` (radians, any real value, taken mod 2 pi).

        Fourth-order Hermite interpolation of the samples with exact slopes F / omega: error
        ~1e-14 with the default 8192 samples.
        """
        if on_host(theta, self.states, self.velocities, self.period):
            vel = np.asarray(self.velocities) / (TWO_PI / float(self.period))
            return host_hermite(self.states, vel, theta)
        theta = jnp.asarray(theta, dtype=float)
        return hermite(self.states, self.velocities / self.omega, theta)

    def prc(self, theta: Float[ArrayLike, " *batch"]) -> Float[Array, "*batch n"]:
        """The infinitesimal PRC ``Z(theta)`` (rad per unit state), by periodic cubic Hermite
        interpolation of the adjoint samples with fourth-order difference slopes (error
        O(h^4), h = 2 pi / num_points: ~1e-13 relative on 8192 smooth samples).

        NaN where the samples are not a PRC: ``normalisation_error > 1e-6`` (the adjoint
        solution before renormalisation misses ``Z . F = omega`` by more than that). That is a
        relaxation cycle whose jumps the uniform phase samples do not resolve (Van der Pol at
        mu = 100: 1.3e7; mu = 10: 9.5e-7) or a stiff smoothed switch (the belt's smoothed mode
        at eps <= 3e-4). The asymptotic phase does not depend on it. For the PRC of such a
        cycle use ``phase_response(model, cycle, method=AutodiffPRC())`` (a monodromy from each
        phase, no interpolant; Van der Pol at mu = 100 agrees with finite differences of the
        asymptotic phase to 1e-5 rad per unit state, max |Z| 5.8): the default `AdjointPRC`
        rides on the same samples and reports every phase NOT_NORMALISED (NaN).
        """
        bad = self.normalisation_error > PRC_NORM_TOL
        if on_host(theta, self.Z, bad):
            z = np.asarray(self.Z)
            out = host_hermite(z, periodic_slopes(z, xp=np), theta)
            return jnp.full_like(out, np.nan) if bool(bad) else out
        out = hermite(self.Z, periodic_slopes(self.Z), jnp.asarray(theta, dtype=float))
        return jnp.where(bad, jnp.nan, out)

    def shift(self, dtheta: float) -> LimitCycle:
        """The same cycle with phase zero moved to the current phase ``dtheta``."""
        theta = self.theta + dtheta
        states, vel = hermite(self.states, self.velocities / self.omega, theta, derivatives=1)
        return eqx.tree_at(
            lambda c: (c.y0, c.states, c.velocities, c.Z),
            self,
            (states[0], states, vel * self.omega, self.prc(theta)),
        )

    def __check_init__(self):
        if self.states.ndim != 2:
            raise ValueError(f"states must be (M, n), got shape {self.states.shape}")


def stiff_solver() -> dfx.AbstractSolver:
    """The stiff solver of ``solver=None``: Kvaerno5 with a full Newton root finder.

    Measured on Van der Pol (one period at rtol 1e-12): mu = 1000 takes 3.4e3 steps against
    7.3e5 for Dopri8; with Kvaerno5's default chord root finder ~3e4 steps, half rejected.
    """
    return dfx.Kvaerno5(root_finder=dfx.with_stepsize_controller_tols(optx.Newton)())


def _nograd(tree):
    dynamic, static = eqx.partition(tree, eqx.is_array)
    return eqx.combine(jax.lax.stop_gradient(dynamic), static)


def _flow(model, y0, T, args, solver, rtol, atol, max_steps, adjoint):
    sol = solve(
        model,
        y0,
        0.0,
        T,
        args=args,
        solver=solver,
        rtol=rtol,
        atol=atol,
        adjoint=adjoint,
        max_steps=max_steps,
    )
    return sol.ys[-1], sol.result


def _variational(model, y0, T, ts, args, solver, rtol, atol, max_steps):
    """``(states, monodromy, div_integral, code)``: the cycle's states at the times ``ts``,
    ``d phi_T / d y0`` from the variational equation ``Phi' = J Phi`` integrated beside the
    state, and ``int_0^T div F dt`` (Liouville: the log of the monodromy's determinant), in one
    solve (one solve to trace and compile instead of two).

    The step-size control sees the state and ``Phi``, not the divergence. ``Phi``: not
    ``jax.jacfwd`` of the flow, because forward-mode tangents ride on the primal's step sizes,
    which nothing bounds once a strongly contracting component has decayed to zero (it does,
    during the transient): an explicit solver then steps outside its stability region for that
    component and the tangent grows. Measured on a Hopf cycle times ``z' = -50 z`` (period
    2 pi, Dopri8, rtol 1e-12): ``jacfwd`` gave the multiplier -1.4e8 (status UNSTABLE) where
    the truth is 3e-137. Not the divergence: it is a quadrature along the state, and
    controlling it stalled stiff cycles (the smoothed belt at eps 1e-4: div ~ -38 / eps, and
    its sensitivity to the state ~1 / eps^2 kept an implicit solver's Newton from converging,
    200 000 steps for a period the state alone takes in 251).
    """
    n = model.n

    def variational(t, u, args_):
        y, phi, _ = u
        f = lambda yy: model.vector_field(t, yy, args)
        jac = jax.jacfwd(f)(y)
        return f(y), jac @ phi, jnp.trace(jac)

    sol = dfx.diffeqsolve(
        dfx.ODETerm(variational),
        solver,
        0.0,
        T,
        None,
        (y0, jnp.eye(n, dtype=y0.dtype), jnp.zeros((), y0.dtype)),
        args=args,
        saveat=dfx.SaveAt(
            subs=[dfx.SubSaveAt(ts=ts, fn=lambda t, u, a: u[0]), dfx.SubSaveAt(t1=True)]
        ),
        stepsize_controller=dfx.PIDController(rtol=rtol, atol=atol, norm=_controlled_norm),
        adjoint=dfx.ForwardMode(),
        max_steps=max_steps,
        throw=False,
    )
    states, (_, phi, div) = sol.ys
    return states, phi[-1], div[-1], _solve_code(sol.result)


def _flow_error(model, y, T, args, solver, rtol, atol, max_steps):
    """About the global error of ``phi_T(y)`` at ``rtol``: its distance from the same flow at
    ``10 rtol``, which is ~8 times the error at ``rtol`` for Dopri8 or Kvaerno5 (error ~
    tol^(p/(p+1))), so an over-estimate by that factor. 0 where either integration fails.
    Returns ``(error, code)``, ``code`` the `CycleStatus` of the flow at ``rtol``."""
    # Not differentiated (it only sets the residual's units): no tangents into the solves.
    model, y, T, args = _nograd((model, y, T, args))
    # Both tolerances in one vmapped solve: one solve to trace and compile, not two (each
    # Dopri8 solve is ~0.5 s of XLA compilation in every cold process).
    scale = jnp.array([1.0, 10.0])

    def flow(k):
        end, res = _flow(model, y, T, args, solver, k * rtol, k * atol, max_steps, None)
        return end, _solve_code(res)

    ends, codes = jax.vmap(flow)(scale)
    err = jnp.linalg.norm(ends[0] - ends[1])
    ok = jnp.all(codes == CycleStatus.SUCCESS) & jnp.isfinite(err)
    return jnp.where(ok, err, 0.0), codes[0]


#: The most turns of the cycle every divisor of a converged shooting period is checked for
#: (`_turns`); beyond it the first return to the start decides (any number of turns).
_MAX_TURNS = 64
#: Samples of the orbit over ``[0, T]`` in which `_turns` looks for its first return.
_RETURN_SAMPLES = 4096
#: Scaled distance (in units of each component's range on the orbit) within which a closed orbit
#: returns to its start: shooting closes to ~rtol, a distinct loop of a period-k orbit misses by
#: far more.
_CLOSE_TOL = 1e-6


def _orbit_scales(ys):
    """Per-component range of the samples ``ys`` (m, n); a component constant on them is measured
    in the largest range of the others (as `cycle_scales`), so distances do not depend on the
    model's units."""
    ptp = jnp.ptp(ys, axis=0)
    big = jnp.max(ptp)
    big = jnp.where(big > 0, big, 1.0)
    return jnp.where(ptp > 1e-9 * big, ptp, big)


def _turns(model, y, T, args, solver, rtol, atol, max_steps):
    """``(k, closure)``: how many turns of the cycle the closed orbit ``phi_T(y) = y`` makes
    (``phi_{T/k}(y) = y`` to `_CLOSE_TOL` in units of each component's range on the orbit, else
    1), and the closure ``max_i |phi_{T/k}(y) - y|_i / range_i`` of that orbit (scaled, so
    it means the same in any units).

    Newton shooting converges as well to ``k T`` as to the period ``T`` when the crossing scan
    paired crossings ``k`` periods apart: Hodgkin-Huxley with ``period_guess=50`` gave
    ``3 x 14.636``, Van der Pol at mu = 200 ``2 x 323.9``, XPPAUT's ``transient.ode``
    ``29 x 0.19233``, all with status SUCCESS. The converged ``y`` is on the cycle, so the flow
    returns to ``y`` exactly at every multiple of the period. Two tests, one integration over
    ``[0, T]``: (1) every ``k <= _MAX_TURNS`` (the saved states at ``T / k``, dense output);
    (2) for any ``k``: the first return of the sampled orbit to within 1e-2 of ``y`` (scaled)
    after leaving it gives ``k = round(T / t_return)``, checked by one more integration to
    ``T / k``. A period-``k`` orbit (period doubling) does not close at ``T/k`` at all, so the
    bound separates them widely.

    The closure at ``k = 1`` is the end of the same integration: the same steps as Newton's
    residual (saving at ``T/k`` interpolates, it does not move the steps), so it is the residual
    Newton saw. (A variational solve takes other steps, and two discretisations of a relaxation
    cycle differ by the global error, Van der Pol mu = 1000 at rtol 1e-10: 1.4e-5, which says
    nothing about whether Newton stalled.)
    """
    ks = jnp.arange(_MAX_TURNS, 1, -1)  # T / ks increasing, as SaveAt needs
    model, y, T, args = _nograd((model, y, T, args))
    m = _RETURN_SAMPLES
    dense = jnp.linspace(0.0, T, m)
    sol = dfx.diffeqsolve(
        dfx.ODETerm(model.vector_field),
        solver,
        0.0,
        T,
        None,
        y,
        args=args,
        saveat=dfx.SaveAt(
            subs=[dfx.SubSaveAt(ts=T / ks), dfx.SubSaveAt(ts=dense), dfx.SubSaveAt(t1=True)]
        ),
        stepsize_controller=dfx.PIDController(rtol=rtol, atol=atol),
        max_steps=max_steps,
        throw=False,
    )
    at_k, samples, end = sol.ys
    scale = _orbit_scales(jnp.concatenate([samples, y[None]]))
    dist = lambda z: jnp.max(jnp.abs(z - y) / scale, axis=-1)
    ok = sol.result == dfx.RESULTS.successful
    closes = ok & (dist(at_k) <= _CLOSE_TOL)
    k_small = jnp.max(jnp.where(closes, ks, 1))
    # The first return: the first local minimum of the sampled distance below 1e-2 after the
    # orbit has been farther than 0.1 from y.
    d = dist(samples)
    j = jnp.arange(m)
    left = jnp.cumsum(d > 0.1) > 0
    minimum = (j > 0) & (j < m - 1) & (d <= jnp.roll(d, 1)) & (d <= jnp.roll(d, -1))
    cand = left & minimum & (d < 1e-2)
    first = jnp.argmax(cand)
    t_ret = dense[first]
    k_ret = jnp.where(jnp.any(cand) & ok, jnp.round(T / t_ret), 1.0)
    k_ret = jnp.maximum(k_ret, 1.0)
    big_k = k_ret > _MAX_TURNS
    # Only then integrated far (a short step otherwise: the result is not used).
    t_ret = jnp.where(big_k, T / k_ret, 1e-6 * T)
    y_ret, res_ret = _flow(model, y, t_ret, args, solver, rtol, atol, max_steps, None)
    ret_ok = big_k & (res_ret == dfx.RESULTS.successful)
    ret_ok = ret_ok & (dist(y_ret) <= _CLOSE_TOL)
    k = jnp.where(ret_ok, k_ret, k_small.astype(T.dtype))
    closure = jnp.where(
        ret_ok,
        dist(y_ret),
        jnp.where(k_small > 1, dist(at_k)[jnp.argmax(ks == k_small)], dist(end[-1])),
    )
    return k.astype(T.dtype), jnp.where(ok, closure, jnp.nan)


def _solve_code(result) -> Int[Array, ""]:
    """A diffrax result as a `CycleStatus`: SUCCESS, MAX_STEPS or SOLVER_FAILED."""
    return jnp.where(
        result == dfx.RESULTS.successful,
        CycleStatus.SUCCESS,
        jnp.where(
            result == dfx.RESULTS.max_steps_reached,
            CycleStatus.MAX_STEPS,
            CycleStatus.SOLVER_FAILED,
        ),
    )


def _first_failure(*codes):
    """The first code that is not SUCCESS (codes in order of precedence)."""
    out = jnp.asarray(CycleStatus.SUCCESS)
    for c in reversed(codes):
        out = jnp.where(c != CycleStatus.SUCCESS, c, out)
    return out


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
    return dict(hit=hit, frac=frac, yc=yc, dt=dt, last=last, prev=prev, ok=ok, moving=moving)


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

    def at(t):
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
        y = s.ys[-1]
        gy, dg = jax.jvp(
            lambda yy: phase_condition.g(model, yy, args),
            (y,),
            (model.vector_field(t, y, args),),
        )
        ok = (s.result == dfx.RESULTS.successful) & jnp.isfinite(gy) & jnp.all(jnp.isfinite(y))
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

    Returns ``(y_guess, T_guess, oscillating, code)`` with ``code`` a `CycleStatus` of the
    integrations (SUCCESS, MAX_STEPS or SOLVER_FAILED).
    """
    # A guess only: nothing here is differentiated (the period's gradient comes from the
    # implicit function theorem at the Newton solution), and the window loop cannot be.
    if T_hint is None:
        T_hint = jnp.asarray(model.period_hint, dtype=float)
    model, y0, T_hint = jax.lax.stop_gradient((model, y0, T_hint))
    k = _SAMPLES

    def window(y, W, tol):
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
        return s.ys, _solve_code(s.result)

    # Iteration 0 is the transient (at 1e-8; its samples are not analysed), then windows at
    # 1e-9: one solve in the loop, where a separate transient solve was one more to compile.
    def body(c):
        it, y, W, _, _, _, _, _ = c
        ys, code = window(y, W, jnp.where(it == 0, 1e-8, 1e-9))
        info = _analyse_window(model, ys, W, phase_condition, args)
        W_next = jnp.where(it == 0, W0, 2 * W)
        return it + 1, ys[-1], W_next, ys, W, code, info["ok"] & (it > 0), info["moving"]

    def cond(c):
        it, _, _, _, _, code, ok, moving = c
        again = ~ok & moving & (it <= _DOUBLINGS + 1)
        return (code == CycleStatus.SUCCESS) & ((it <= 1) | again)

    W0 = 4 * T_hint
    false = jnp.asarray(False)
    ys0 = jnp.zeros((k, model.n))
    code0 = jnp.asarray(CycleStatus.SUCCESS)
    init = (jnp.asarray(0), y0, transient_periods * T_hint, ys0, W0, code0, false, false)
    _, _, _, ys, W, code, _, _ = jax.lax.while_loop(cond, body, init)
    info = _analyse_window(model, ys, W, phase_condition, args)
    hit, frac, yc, dt = info["hit"], info["frac"], info["yc"], info["dt"]
    last, prev = info["last"], info["prev"]
    tc = (jnp.arange(k - 1) + frac) * dt
    hc = jax.vmap(lambda yy: phase_condition.height(model, yy, args))(yc)
    period_s = tc[last] - tc[prev]
    # Phase zero: the highest crossing within the last period.
    in_last = hit & (tc > tc[last] - period_s + 1e-9 * period_s)
    best = jnp.argmax(jnp.where(in_last, hc, -jnp.inf))
    # Exact crossings from the samples just before them (last, prev: the period; best: y).
    js = jnp.stack([jnp.maximum(last, 0), jnp.maximum(prev, 0), best])
    go = code == CycleStatus.SUCCESS
    t_ev, y_ev, found = jax.vmap(
        lambda y, tg: _refine_crossing(
            model, y, dt, tg, phase_condition, args, solver, max_steps, go
        )
    )(ys[js], frac[js] * dt)
    t_c = js * dt + jnp.where(found, t_ev, frac[js] * dt)
    period = jnp.where(found[0] & found[1], t_c[0] - t_c[1], period_s)
    y_best = jnp.where(found[2], y_ev[2], yc[best])
    oscillating = info["ok"] & (period > 0) & jnp.isfinite(period)
    safe = oscillating & jnp.all(jnp.isfinite(y_best))
    return (
        jnp.where(safe, y_best, jnp.nan_to_num(ys[-1])),
        jnp.where(safe, period, T_hint),
        oscillating,
        code,
    )


def _floquet(monodromy, div_integral, rtol):
    """Floquet multipliers, their logs and whether each is resolved.

    The monodromy's eigenvalues carry an absolute error of about ``rtol |M|`` (the accuracy of
    its columns), so a multiplier below ``10 rtol |M|`` is round-off, not a number. Liouville's
    formula gives the product of all multipliers exactly: ``det M = exp(int_0^T div F dt)``.
    When one non-trivial multiplier is unresolved (always the case that matters in the plane,
    where there is one), it is that product divided by the resolved ones (the trivial one is
    exactly 1), exact to the quadrature's accuracy; its sign is the one that makes ``det M > 0``.
    In the plane the non-trivial multiplier is always taken from the trace (it is exact at any
    size). Two or more unresolved multipliers get the bound ``10 rtol |M|`` as value,
    ``resolved = False`` and a log that is an upper bound of the true log-modulus.
    """
    n = monodromy.shape[0]
    mults = jnp.linalg.eigvals(monodromy)
    mults = mults[jnp.argsort(-jnp.abs(mults))]
    trivial = jnp.argmin(jnp.abs(mults - 1.0))
    mults = jnp.concatenate(
        [mults[trivial][None], jnp.delete(mults, trivial, assume_unique_indices=True)]
    )
    bound = 10 * rtol * jnp.linalg.norm(monodromy, 2)
    nontrivial = jnp.arange(n) > 0
    small = nontrivial & (jnp.abs(mults) < bound)
    if n == 2:
        small = nontrivial
    k = jnp.sum(small)
    safe = jnp.where(small | ~nontrivial, 1.0, mults)
    log_res = jnp.sum(jnp.log(jnp.abs(safe)))
    sign = jnp.sign(jnp.real(jnp.prod(safe)))
    sign = jnp.where(sign == 0, 1.0, sign)
    log_one = div_integral - log_res
    logs = jnp.log(mults.astype(complex))
    # The trivial multiplier is 1; the computed one is kept (its distance from 1 is a check).
    one = (k == 1) & small
    mults = jnp.where(one, sign * jnp.exp(log_one), jnp.where(small, bound, mults))
    logs = jnp.where(
        one,
        log_one + jnp.where(sign < 0, 1j * jnp.pi, 0.0),
        jnp.where(small, jnp.log(bound) + 0j, logs),
    )
    resolved = ~small | one
    return mults, logs, resolved


def _shoot(
    model,
    z0,
    oscillating,
    phase_condition,
    args,
    solver,
    rtol,
    atol,
    num_points,
    max_steps,
    newton_tol,
    guess_code=CycleStatus.SUCCESS,
):
    """`_shoot_newton`, or only the status where the guess's integrations already failed
    (MAX_STEPS or SOLVER_FAILED): Newton and the samples would each run into the same step
    limit. Van der Pol mu = 200 with Dopri8: the guess stops at max_steps after 5 s, the rest
    took 15 s more before the stiff fallback could start (and per value in `cycle_sweep`)."""
    go = lambda: _shoot_newton(
        model,
        z0,
        oscillating,
        phase_condition,
        args,
        solver,
        rtol,
        atol,
        num_points,
        max_steps,
        newton_tol,
        guess_code,
    )
    if isinstance(guess_code, int):
        return go()
    # The failed branch needs go's output shapes. jax.lax.cond traces its branches in order, so
    # with go first its shapes are taken from that trace: jax.eval_shape(go) would trace the
    # whole Newton shooting a second time (measured: ~half of this kernel's 9 s of tracing, in
    # every process, since the persistent cache stores compiled code, not traces).
    shapes = []

    def traced_go():
        out = go()
        shapes.append(jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), out))
        return out

    def skip():
        return _failed_cycle(shapes[0] if shapes else jax.eval_shape(go), z0, guess_code)

    return jax.lax.cond(~_integration_failed(guess_code), traced_go, skip)


def _join(y, T):
    """The Newton unknown ``(y, T)`` as one vector (in numpy on concrete values)."""
    if is_concrete(y, T):
        return np.concatenate([np.asarray(y), np.asarray(T)[None]])
    return jnp.concatenate([y, T[None]])


def _integration_failed(code):
    return (code == CycleStatus.MAX_STEPS) | (code == CycleStatus.SOLVER_FAILED)


def _failed_cycle(shapes, z0, code):
    """A `LimitCycle` of the structure ``shapes`` that is only a status: every number NaN (a
    failed result carries nothing that looks like a period or a state of a cycle)."""
    del z0
    nan = lambda s: jnp.full(
        s.shape, jnp.nan if jnp.issubdtype(s.dtype, jnp.inexact) else 0, s.dtype
    )
    cycle = jax.tree_util.tree_map(nan, shapes)
    return eqx.tree_at(lambda c: c.status, cycle, jnp.asarray(code, dtype=shapes.status.dtype))


def _nan_unless(valid, x):
    """``x`` where ``valid``, NaN (of its dtype) elsewhere."""
    return jnp.where(valid, x, jnp.asarray(jnp.nan, dtype=x.dtype))


def _newton(model, z0, phase_condition, args, solver, rtol, atol, max_steps, newton_tol):
    """Newton shooting from ``z0 = (y, T)``: ``(y, T, closure, converged, code, moving)``, the
    cycle's phase-zero state and period (the guess's where Newton's iterate is not finite), the
    closure ``|phi_T(y) - y|`` (`_turns`), whether Newton converged to a finite iterate, its
    integrations' `CycleStatus`, and whether the field moves at ``y``. Values only: not
    differentiated (`_shoot_newton_jvp`)."""
    n = model.n
    y_g, T_g = z0[:n], z0[n]

    def residual(z, model):
        y, T = z[:n], z[n]
        # Non-finite or non-positive iterates are not integrated (a NaN state inside an
        # implicit solver's linear solve raises; a negative T integrates a contracting cycle
        # backward, where it blows up): the residual is NaN and Newton reports failure.
        bad = ~(jnp.all(jnp.isfinite(z)) & (T > 0))
        # Newton's Jacobian is forward mode (optimistix linearizes the residual): ForwardMode,
        # not DirectAdjoint, whose reverse-capable bounded loop made this kernel's compile
        # 0.4 s longer for the same numbers (bit for bit on Van der Pol).
        yT, res = _flow(
            model,
            jnp.where(bad, y_g, y),
            jnp.where(bad, T_g, T),
            args,
            solver,
            rtol,
            atol,
            max_steps,
            dfx.ForwardMode(),
        )
        r = jnp.concatenate([yT - y, phase_condition.g(model, y, args)[None]]) / floor
        return jnp.where(bad, jnp.nan, r), res

    # Newton stops when both its step (in (y, T)) and |residual| are below newton_tol. The
    # residual cannot go below the integration's global error, which on relaxation cycles is
    # far above newton_tol (Van der Pol mu = 1000 at rtol 1e-10: |r| stalls at 2e-8..1e-7
    # while the steps in T are ~3e-8 = 2e-11 relative; cycle_sweep said NEWTON_FAILED). So the
    # residual is measured in units of that error where it is larger: Newton's iterates are
    # unchanged by the scaling, only its residual test stops asking for the impossible; the
    # test on the steps, which sets the accuracy of (y, T), is untouched.
    flow_err, guess_flow = _flow_error(model, y_g, T_g, args, solver, rtol, atol, max_steps)
    floor = jax.lax.stop_gradient(jnp.maximum(1.0, flow_err / newton_tol))
    # The guess's own period cannot be integrated at rtol (max_steps or a failure): Newton would
    # repeat that integration in every iteration, and the sampling after it. XPPAUT's
    # fieldnoy.ode (stiff, period 302.86): Kvaerno5 at rtol = atol = 1e-12 is below its error
    # floor (1e6 steps, 58 % rejected, for a period that 1e-10 does in 3507), and shooting took
    # 117 s to say MAX_STEPS. Now one integration says it.
    doomed = guess_flow != CycleStatus.SUCCESS

    model_nd = _nograd(model)

    def newton(_):
        sol = optx.root_find(
            residual,
            optx.Newton(rtol=newton_tol, atol=newton_tol, linear_solver=lx.LU()),
            jax.lax.stop_gradient(z0),
            args=model_nd,
            has_aux=True,
            max_steps=40,
            throw=False,
        )
        return sol.value, sol.result == optx.RESULTS.successful, _solve_code(sol.aux)

    def skip(_):
        return jax.lax.stop_gradient(z0), jnp.asarray(False), guess_flow

    value, newton_ok, newton_code = jax.lax.cond(doomed, skip, newton, None)
    # Not differentiated: the derivative rule (`_shoot_newton_jvp`) moves (y, T) by the
    # implicit function theorem (`_cycle_from`).
    z_n = jax.lax.stop_gradient(value)
    y_n, T_n = z_n[:n], z_n[n]
    finite = jnp.all(jnp.isfinite(value)) & (T_n > 0)
    # Every later solve starts from finite values (the guess where Newton failed), so that a
    # failure is a status, never a NaN inside a solver; where the guess's period could not be
    # integrated, the later solves only run a token interval (their results are not used).
    y_star = jnp.where(finite, y_n, y_g)
    T = jnp.where(finite, T_n, T_g)
    T = jnp.where(doomed, 1e-6 * T_g, T)
    turns, closure = _turns(model, y_star, T, args, solver, rtol, atol, max_steps)
    T = T / turns

    f0 = model.vector_field(0.0, y_star, args)
    # Whether the field moves at y: relative to the orbit's size in `_cycle_from` (the same in
    # any units); here only that it is not zero.
    moving = jnp.any(f0 != 0)

    return y_star, T, closure, newton_ok & finite, newton_code, moving


def _cycle_from(inputs, found):
    """The `LimitCycle` through Newton's result ``found`` (`_newton`): samples, monodromy,
    Floquet multipliers, iPRC and status; ``inputs`` are `_shoot_newton_impl`'s arguments."""
    model, _, oscillating, _, args, solver, rtol, atol, num_points, max_steps, _, guess_code = (
        inputs
    )
    n = model.n
    y_star, T, closure, converged, newton_code, moving = found
    states, velocities, monodromy, div_integral, sample_code, Z, norm_err = _sample_cycle(
        model, y_star, T, args, solver, rtol, atol, num_points, max_steps
    )
    mon = jax.lax.stop_gradient(monodromy)
    mults, logs, resolved = _floquet(
        jnp.where(jnp.isfinite(mon), mon, 0.0), jax.lax.stop_gradient(div_integral), rtol
    )
    # Stable: every non-trivial multiplier below 1 by more than the multipliers' accuracy (ten
    # times the trivial one's distance from 1, at least 1e-5); a semistable cycle (a double
    # multiplier 1: r' = -r (r - 1)^2) was SUCCESS with 1 - 1e-10 as the bound: Newton stops
    # short of the double root there, at r = 1 + 1.7e-7, where the multiplier is 1 - 2.2e-6.
    margin = jnp.maximum(1e-5, 10 * jnp.abs(mults[0] - 1.0))
    stable = jnp.max(jnp.where(jnp.arange(n) == 0, 0.0, jnp.abs(mults))) < 1.0 - margin

    # A converged Newton iterate must also close the orbit: a tiny step can stall far from a
    # periodic orbit. The closure is scaled per component (`_turns`), so the bound means the
    # same in any units (shooting closes to ~rtol of the orbit's range).
    closed = jnp.isfinite(closure) & (closure <= _CLOSE_TOL)
    newton_fail = jnp.where(
        converged & closed & jnp.all(jnp.isfinite(monodromy)),
        CycleStatus.SUCCESS,
        jnp.where(newton_code != CycleStatus.SUCCESS, newton_code, CycleStatus.NEWTON_FAILED),
    )
    # Moving: the orbit's largest speed, in ranges of each component per period (>= 2 on any
    # cycle), not round-off around an equilibrium (where Newton's g(y) = 0 holds at any T).
    speed = T * jnp.max(jnp.abs(velocities) / _orbit_scales(states))
    moving = moving & jnp.isfinite(speed) & (speed > 1e-6)
    no_osc = jnp.where(oscillating & moving, CycleStatus.SUCCESS, CycleStatus.NO_OSCILLATION)
    # Every periodic orbit of an autonomous flow has the multiplier 1 (its own direction): a
    # closed orbit without it is not one (a closed piece of a transient of a t-dependent
    # field: XPPAUT's wcstim.ode closed at 6.92 with multipliers 0.116 and 0.022).
    periodic = jnp.isfinite(mults[0]) & (jnp.abs(mults[0] - 1.0) <= TRIVIAL_TOL)
    not_cycle = jnp.where(periodic, CycleStatus.SUCCESS, CycleStatus.NOT_PERIODIC)
    unstable = jnp.where(stable, CycleStatus.SUCCESS, CycleStatus.UNSTABLE)
    status = _first_failure(
        jnp.asarray(guess_code), no_osc, newton_fail, sample_code, not_cycle, unstable
    )
    # A failed result carries no number that looks like a cycle's (NaN); an UNSTABLE one is a
    # periodic orbit and keeps its values. The closure is a diagnostic and is kept.
    valid = (status == CycleStatus.SUCCESS) | (status == CycleStatus.UNSTABLE)
    T, y_star, states, velocities, Z, mults, monodromy, norm_err, logs, div_integral = (
        _nan_unless(valid, x)
        for x in (T, y_star, states, velocities, Z, mults, monodromy, norm_err, logs, div_integral)
    )
    return LimitCycle(
        period=T,
        y0=y_star,
        states=states,
        velocities=velocities,
        Z=Z,
        floquet_multipliers=mults,
        monodromy=monodromy,
        status=status,
        closure_error=closure,
        normalisation_error=norm_err,
        floquet_log_multipliers=logs,
        floquet_resolved=resolved,
        divergence_integral=div_integral,
    )


def _shoot_newton_impl(
    model,
    z0,
    oscillating,
    phase_condition,
    args,
    solver,
    rtol,
    atol,
    num_points,
    max_steps,
    newton_tol,
    guess_code=CycleStatus.SUCCESS,
):
    """Newton shooting from ``z0 = (y, T)`` (`_newton`), then sampling, Floquet multipliers and
    the iPRC (`_cycle_from`).

    Its derivative is `_shoot_newton_jvp`'s (the implicit function theorem at the converged
    ``(y, T)``), not autodiff through Newton's iterations."""
    found = _newton_jit(model, z0, phase_condition, args, solver, rtol, atol, max_steps, newton_tol)
    inputs = (model, z0, oscillating, phase_condition, args, solver, rtol, atol, num_points)
    return _cycle_from((*inputs, max_steps, newton_tol, guess_code), found)


def _is_none(x):
    return x is None


def _depends_on_time(model, y, args) -> bool:
    """Whether ``model.vector_field(t, y, args)`` uses ``t``: its jaxpr in ``t`` (abstract
    inputs: nothing is evaluated, under an outer trace too) after dead-code elimination still
    reads ``t``, or tracing fails on an abstract ``t`` (Python control flow on ``t``). A model
    written with ``t`` but not depending on it at its parameter values (``0 * t``, a pulse of
    amplitude 0) is autonomous: `_varies_in_time`."""
    from jax._src.interpreters import partial_eval as pe

    dyn, static = eqx.partition((model, args), eqx.is_array)
    spec = lambda x: jax.ShapeDtypeStruct(jnp.shape(x), jnp.result_type(x))

    def field(t, yy, dyn):
        m, a = eqx.combine(dyn, static)
        return m.vector_field(t, yy, a)

    try:
        closed = jax.make_jaxpr(field)(
            jax.ShapeDtypeStruct((), jnp.result_type(float)),
            spec(y),
            jax.tree_util.tree_map(spec, dyn),
        )
    except jax.errors.ConcretizationTypeError:
        return True
    jaxpr = closed.jaxpr
    _, used = pe.dce_jaxpr(jaxpr, [True] * len(jaxpr.outvars))
    if not used[0]:
        return False
    try:
        hint = float(model.period_hint)
    except Exception:  # traced (under an outer transformation) or not defined
        hint = 1.0
    return _varies_in_time(field, y, dyn, hint if np.isfinite(hint) and hint > 0 else 1.0)


def _varies_in_time(field, y, dyn, hint) -> bool:
    """Whether a field whose jaxpr reads ``t`` gives other values at other times, at these
    parameter values: evaluated at three states and at times from 1e-3 to 1e4 (absolute, and
    relative to the model's period hint). A stimulus switched off by its parameters (XPPAUT's
    ``hhred.ode``: ``I0 + heav(POFF - t) heav(t - PON) IP`` with ``IP = 0``) is autonomous at
    them. A pulse narrower than the sampled times could be missed; a forced orbit found that
    way still fails SUCCESS, which needs the autonomous flow's trivial multiplier 1."""
    y = jnp.asarray(y, float)
    ys = jnp.stack([y, 1.1 * y + 0.05, 0.9 * y - 0.05])
    rel = np.array([0.0, 1e-3, 1e-2, 0.1, 0.37, 1.0, 2.3, 10.0, 100.0, 1e3])
    ts = np.unique(np.concatenate([rel, rel * hint, [0.5, 1.5, 5.0, 50.0, 500.0, 1e4]]))
    try:
        vals = jax.jit(jax.vmap(jax.vmap(field, in_axes=(None, 0, None)), in_axes=(0, None, None)))(
            jnp.asarray(ts, float), ys, dyn
        )
        vals = np.asarray(vals)
    except Exception:  # a field that cannot be evaluated here: keep the structural answer
        return True
    return not np.array_equal(vals, np.broadcast_to(vals[:1], vals.shape), equal_nan=True)


def _near_orbit(cycle, y, tol) -> bool:
    """Whether the state ``y`` is within ``tol`` of the orbit ``cycle.states`` (in units of
    each component's range on it)."""
    st = np.asarray(cycle.states)
    if not np.all(np.isfinite(st)):
        return False
    ptp = np.ptp(st, axis=0)
    big = ptp.max() if ptp.max() > 0 else 1.0
    scale = np.where(ptp > 1e-9 * big, ptp, big)
    return bool(np.min(np.max(np.abs(st - np.asarray(y)) / scale, axis=1)) <= tol)


def _controlled_norm(error):
    """The error norm of a (state, variational matrix, quadrature) triple: the quadrature's
    error is not controlled (`_variational`)."""
    return optx.rms_norm(error[:2])


def _sample_cycle(model, y_star, T, args, solver, rtol, atol, num_points, max_steps):
    """``(states, velocities, monodromy, div_integral, code, Z, norm_err)`` of the cycle through
    ``y_star`` of period ``T``: the samples at ``num_points`` uniform phases (phase zero at
    ``y_star``), the monodromy and divergence integral (`_variational`), and the iPRC (adjoint).
    Shared by the shooting and its derivative rule, which differentiates it."""
    from ._adjoint_samples import adjoint_prc_samples

    omega = TWO_PI / T
    theta = jnp.arange(num_points) * (TWO_PI / num_points)
    states, monodromy, div_integral, code = _variational(
        model, y_star, T, theta / omega, args, solver, rtol, atol, max_steps
    )
    velocities = jax.vmap(lambda y: model.vector_field(0.0, y, args))(states)
    Z, norm_err = adjoint_prc_samples(
        model,
        monodromy,
        T,
        states,
        velocities,
        args=args,
        solver=solver,
        rtol=rtol,
        atol=atol,
        max_steps=max_steps,
        adjoint=dfx.ForwardMode(),
    )
    return states, velocities, monodromy, div_integral, code, Z, norm_err


# Stored as well (jaxphase/_aot.py): inside a surrounding trace (the caller's jit, the branch
# of `_shoot`'s cond) the primal shooting is then a call to the stored program, not traced again.
_newton_jit = exported_jit(no_host_checks(_newton), "cycle.newton")
_shoot_newton_jit = exported_jit(no_host_checks(_shoot_newton_impl), "cycle.shoot_newton")
_shoot_newton = eqx.filter_custom_jvp(_shoot_newton_jit)


@_shoot_newton.def_jvp
@no_host_checks  # the rule is traced by the caller's jvp/grad, outside _shoot_jit's trace
def _shoot_newton_jvp(primals, tangents):
    """The cycle's derivative as an explicit Jacobian with respect to the differentiated inputs
    (the model's, the phase condition's and args' parameters: a handful), by forward mode
    through the sampling's own solves (ForwardMode) and the implicit-function correction of
    ``(y, T)`` (`_cycle_jacobian`), then applied to the tangent. The tangent is then linear in
    the inputs' tangent through a plain matrix product, so reverse mode transposes it without
    differentiating any solve backward, and a forward pass gives every sample's derivative at
    once: per-state parameter derivatives of many phases share one cycle tangent instead of one
    reverse pass through the cycle each (benchmarks/bench_phase_gradient.py).

    Newton's solve is the primal kernel's (`_newton_jit`, the same traced or stored program as
    without derivatives: not traced again); the samples are computed once, with their
    tangents."""
    flat_p = jax.tree_util.tree_leaves(primals, is_leaf=_is_none)
    flat_t = jax.tree_util.tree_leaves(tangents, is_leaf=_is_none)
    if len(flat_t) != len(flat_p):  # equinox passes one tangent (or None) per primal leaf
        raise AssertionError(f"{len(flat_t)} tangents for {len(flat_p)} inputs")
    idx = tuple(i for i, t in enumerate(flat_t) if t is not None)
    if not idx:
        return _shoot_newton_jit(*primals), None
    model, z0, _, phase_condition, args, solver, rtol, atol, _, max_steps, newton_tol = primals[:11]
    found = _newton_jit(model, z0, phase_condition, args, solver, rtol, atol, max_steps, newton_tol)
    t_vec = jnp.concatenate([jnp.ravel(flat_t[i]).astype(float) for i in idx])
    jac, cycle = _jacobian_jit(primals, idx, found)
    t_real = iter([j @ t_vec for j in jac])
    t_out = jax.tree_util.tree_map(lambda x: next(t_real) if _real(x) else None, cycle)
    return cycle, t_out


def _real(x):
    return eqx.is_array(x) and jnp.issubdtype(x.dtype, jnp.floating)


def _cycle_jacobian(primals, idx, found):
    """``(jacobian, cycle)``: the forward-mode Jacobian of the cycle's real outputs (in the order
    of its leaves) with respect to the primal leaves ``idx`` (raveled and concatenated), and the
    cycle, from Newton's result ``found``.

    ``(y, T)`` moves by the implicit function theorem, ``dz/dp = -J_z^-1 J_p``, with ``J_z`` and
    ``J_p`` the shooting residual's Jacobians in ``z = (y, T)`` and in the parameters at the
    converged ``z``, both from one forward-mode solve. Not optimistix's implicit adjoint: reverse
    mode through it transposes DirectAdjoint's forward-mode solve, which is wrong for parameters
    of the vector field in diffrax 0.7.2 (Stuart-Landau, d period / d c: 3.71745 against the
    exact 3.71786; tests/test_cycle.py). The samples then follow ``(y, T)`` and the parameters
    through the sampling solves (`_sample_cycle`), with their tangents."""
    flat_p, treedef = jax.tree_util.tree_flatten(primals, is_leaf=_is_none)
    shapes = [(jnp.shape(flat_p[i]), jnp.result_type(flat_p[i])) for i in idx]
    p0 = jnp.concatenate([jnp.ravel(flat_p[i]).astype(float) for i in idx])

    def rebuild(p):
        leaves, off = list(flat_p), 0
        for i, (shape, dtype) in zip(idx, shapes):
            k = int(np.prod(shape))
            leaves[i] = p[off : off + k].reshape(shape).astype(dtype)
            off += k
        return jax.tree_util.tree_unflatten(treedef, leaves)

    model, z0, _, _, _, solver, rtol, atol, _, max_steps = primals[:10]
    n = model.n
    y_star, T, *rest = found
    z_c = jax.lax.stop_gradient(jnp.concatenate([y_star, T[None]]))
    # Linearized at a point that integrates (the guess where Newton's result cannot be).
    safe = jnp.all(jnp.isfinite(z_c)) & (T > 0)
    z_lin = jax.lax.stop_gradient(jnp.where(safe, z_c, z0))

    def residual(zp):
        z, (model, _, _, phase_condition, args) = zp[: n + 1], rebuild(zp[n + 1 :])[:5]
        yT, _ = _flow(model, z[:n], z[n], args, solver, rtol, atol, max_steps, dfx.ForwardMode())
        return jnp.concatenate([yT - z[:n], phase_condition.g(model, z[:n], args)[None]])

    jac = jax.jacfwd(residual)(jax.lax.stop_gradient(jnp.concatenate([z_lin, p0])))
    dz_dp = -jnp.linalg.solve(jac[:, : n + 1], jac[:, n + 1 :])
    dz_dp = jnp.where(jnp.all(jnp.isfinite(dz_dp)), dz_dp, 0.0)

    def outputs(p):
        # Zero in value, dz/dp in derivative.
        z = z_c + dz_dp @ (p - jax.lax.stop_gradient(p))
        cycle = _cycle_from(rebuild(p), (z[:n], z[n], *rest))
        return [x for x in jax.tree_util.tree_leaves(cycle) if _real(x)], cycle

    return jax.jacfwd(outputs, has_aux=True)(p0)


# Stored (jaxphase/_aot.py): the rule is traced inside the caller's jit/grad, where this Jacobian
# (a forward-mode pass through the sampling solves) was most of the tracing.
_jacobian_jit = exported_jit(no_host_checks(_cycle_jacobian), "cycle.shoot_jacobian")


# Exported as well as jitted: a later process reuses the traced kernels (jaxphase/_aot.py).
_guess_jit = exported_jit(no_host_checks(_initial_guess), "cycle.initial_guess")
_shoot_jit = exported_jit(no_host_checks(_shoot), "cycle.shoot")


def find_limit_cycle(
    model: AbstractOscillator,
    y0: Float[ArrayLike, " n"] | None = None,
    *,
    period_guess: float | None = None,
    phase_condition: AbstractPhaseCondition = MaximumOf(0),
    args: PyTree = None,
    solver: dfx.AbstractSolver | None = None,
    rtol: float = 1e-12,
    atol: float = 1e-12,
    num_points: int = 8192,
    max_steps: int = 200_000,
    transient_periods: float = 20.0,
    newton_tol: float = 1e-10,
    throw: bool = True,
) -> LimitCycle:
    """Find the stable limit cycle of ``model`` by Newton shooting.

    The trajectory from ``y0`` is run for ``transient_periods`` periods (of ``period_guess`` or
    ``model.period_hint``); upward crossings of the phase condition over the next four periods
    give a first period and phase-zero state. Newton's method (optimistix) then solves
    ``phi_T(y) - y = 0, g(y) = 0`` for ``(y, T)``, with the flow's Jacobian by forward-mode
    autodiff through diffrax. The cycle is sampled on a uniform phase grid of ``num_points``
    points, and its Floquet multipliers (eigenvalues of the monodromy matrix) and its
    infinitesimal PRC (adjoint equation) are computed.

    A SUCCESS is a stable periodic orbit at its minimal period: it closes to 1e-6 of each
    component's range, its trivial Floquet multiplier is within 1e-4 (`TRIVIAL_TOL`) of 1, the
    others are below 1 by more than their accuracy, and it does not close at ``T / k`` for any
    ``k >= 2`` (docs/conventions.md). A vector field that reads ``t`` is refused
    (``ValueError``): it is not autonomous (see `find_periodic_orbit` for forced models). With
    both ``y0`` and ``period_guess`` given, a cycle through ``y0`` is looked for as well by
    Newton straight from there: an unstable one is returned with status UNSTABLE and its
    multipliers (with ``throw=False``; ``throw=True`` raises naming its period).

    The period, ``y0`` and the samples are differentiable with respect to the model's parameters
    (implicit function theorem through the Newton solve): ``jax.grad(lambda mu:
    find_limit_cycle(VanDerPol(mu)).period)(1.0)`` works.

    Arguments:
        model: the oscillator.
        y0: a state in the cycle's basin (default ``model.default_y0``).
        period_guess: a rough period (default ``model.period_hint``).
        phase_condition: where phase zero is (default `MaximumOf(0)`: the maximum of the first
            state component). `Section` gives a crossing of a plane.
        solver: the integrator. ``None`` (default, "auto"): ``diffrax.Dopri8()``, and if it hits
            ``max_steps``, fails or Newton does not converge with it, again with the stiff
            `stiff_solver` (Kvaerno5 with a Newton root finder), as relaxation cycles need
            (Van der Pol mu = 1000: 7.3e5 Dopri8 steps per period against 3.4e3). The fallback needs a concrete status: under ``jit`` or
            ``grad`` of the whole call only Dopri8 is tried (pass a solver to choose).
        rtol, atol, max_steps: integration settings (diffrax names) for shooting and sampling.
        num_points: number of phase samples of the cycle (>= 16; default 8192).
        newton_tol: Newton's rtol/atol on ``(y, T)``.
        throw: raise on failure (an error naming the cause). With ``throw=False`` inspect
            ``cycle.status`` (a `CycleStatus`: NEWTON_FAILED, NO_OSCILLATION, UNSTABLE,
            MAX_STEPS, SOLVER_FAILED, NOT_PERIODIC); the numbers are then NaN, except for
            UNSTABLE (the unstable orbit's).

    Returns:
        A `LimitCycle`.

    Example:
        >>> cycle = jp.find_limit_cycle(jp.VanDerPol(mu=1.0))
        >>> float(cycle.period), abs(complex(cycle.floquet_multipliers[1]))
        (6.663286859323..., 0.000859...)
    """
    if not isinstance(model, AbstractOscillator):
        raise ValueError(
            f"model must be a jaxphase oscillator (AbstractOscillator), got {type(model).__name__}"
        )
    # The model kind's own kernel (forced, hybrid: see AbstractOscillator._find_limit_cycle);
    # NotImplemented for a smooth autonomous ODE, which the shooting below handles.
    own = model._find_limit_cycle(
        y0=y0,
        period_guess=period_guess,
        phase_condition=phase_condition,
        args=args,
        solver=solver,
        rtol=rtol,
        atol=atol,
        num_points=num_points,
        max_steps=max_steps,
        transient_periods=transient_periods,
        newton_tol=newton_tol,
        throw=throw,
    )
    if own is not NotImplemented:
        return own
    user_y0 = y0
    y0 = model.default_y0 if y0 is None else device_array(y0, float)
    if y0.shape != (model.n,):
        raise ValueError(
            f"y0 must have shape ({model.n},) for {type(model).__name__}, got {y0.shape}"
        )
    if not isinstance(y0, jax.core.Tracer) and not np.all(np.isfinite(np.asarray(y0))):
        raise ValueError(f"y0 must be finite, got {np.asarray(y0).tolist()}")
    if period_guess is not None and not isinstance(period_guess, jax.core.Tracer):
        if not (np.isfinite(period_guess) and period_guess > 0):
            raise ValueError(f"period_guess must be a positive finite number, got {period_guess}")
    if num_points < 16:
        raise ValueError(f"num_points must be >= 16, got {num_points}")
    if transient_periods < 0:
        raise ValueError(f"transient_periods must be >= 0, got {transient_periods}")
    if solver is not None and not isinstance(solver, dfx.AbstractSolver):
        raise ValueError(f"solver must be a diffrax solver or None (auto), got {solver!r}")
    if _depends_on_time(model, y0, args):
        # A closed orbit of a t-dependent field from t = 0 is not a cycle: XPPAUT's wcstim.ode
        # (a stimulus for t < 1) and forcpend.ode (forced by cos t) were SUCCESS here.
        raise ValueError(
            f"find_limit_cycle: the right-hand side of {type(model).__name__} depends on the "
            "time t explicitly, so it is not autonomous and has no limit cycle of its own. For a "
            "periodically forced model write it as a jp.AbstractForcedOscillator and use "
            "jp.find_periodic_orbit (the periodic response to the forcing); find_limit_cycle "
            "treats autonomous models only."
        )
    # The user asks for the cycle near a state (y0 and period_guess both given): Newton straight
    # from there as well, which converges to unstable cycles as readily as to stable ones (the
    # transient runs away from an unstable cycle and finds another attractor or none).
    near = user_y0 is not None and period_guess is not None
    # None: the model's period_hint, evaluated inside the guess kernel (on the host it would be
    # a few separately compiled eager ops).
    T_hint = None if period_guess is None else device_array(period_guess, float)
    # The first guess only starts Newton: the cycle does not depend on it, so it is not
    # differentiated (under grad/jvp of the whole call it is then traced once, not with tangents,
    # and the cycle's derivative rule has fewer inputs).
    guess = lambda s: _guess_jit(
        *_nograd((model, y0, T_hint, phase_condition, args)), s, max_steps, transient_periods
    )
    shoot = lambda s, g: _shoot_jit(
        model,
        _join(g[0], g[1]),
        g[2],
        phase_condition,
        args,
        s,
        rtol,
        atol,
        num_points,
        max_steps,
        newton_tol,
        g[3],
    )
    s = dfx.Dopri8() if solver is None else solver
    g = guess(s)
    concrete = not isinstance(g[3], jax.core.Tracer)
    # The stiff fallback as soon as the explicit guess hits max_steps (or fails): the explicit
    # shooting is then not even compiled (Van der Pol mu = 200: 16 s saved).
    if solver is None and concrete and bool(_integration_failed(np.asarray(g[3]))):
        s = stiff_solver()
        g = guess(s)
    if concrete and bool(_integration_failed(np.asarray(g[3]))):
        z0 = _join(g[0], g[1])
        cycle = _failed_cycle(eqx.filter_eval_shape(shoot, s, g), z0, g[3])
    else:
        cycle = shoot(s, g)
    if solver is None and not isinstance(cycle.status, jax.core.Tracer):
        # Newton failing with the explicit solver is a sign of stiffness too: on Van der Pol at
        # mu = 134 (rtol 1e-10) Dopri8's shooting ends NEWTON_FAILED or MAX_STEPS depending on
        # the guess's last digits, where Kvaerno5 converges from either.
        retry = (CycleStatus.MAX_STEPS, CycleStatus.SOLVER_FAILED, CycleStatus.NEWTON_FAILED)
        if int(cycle.status) in retry:
            if not isinstance(s, type(stiff_solver())):
                s = stiff_solver()
                cycle = shoot(s, guess(s))
    if near and not isinstance(cycle.status, jax.core.Tracer):
        # Unless the cycle found passes by y0 already: then Newton from y0 finds the same one.
        far = int(cycle.status) != CycleStatus.SUCCESS or not _near_orbit(cycle, y0, 0.05)
        if far:
            g0 = (y0, T_hint, jnp.ones_like(g[2]), jnp.zeros_like(g[3]))
            direct = shoot(s, g0)
            ok = (CycleStatus.SUCCESS, CycleStatus.UNSTABLE)
            if int(direct.status) in ok and _near_orbit(direct, y0, 0.1):
                cycle = direct
    if throw:
        status = cycle.status
        if not isinstance(status, jax.core.Tracer):
            code = int(status)
            if code != CycleStatus.SUCCESS:
                extra = ""
                if code == CycleStatus.UNSTABLE:
                    mult = np.asarray(cycle.floquet_multipliers)[1:]
                    extra = (
                        f" Period {float(cycle.period):.10g}, largest non-trivial multiplier "
                        f"modulus {np.max(np.abs(mult)):.6g}."
                    )
                raise RuntimeError(CYCLE_MESSAGES[CycleStatus(code)] + extra + f" (model: {model})")
        else:
            msgs = [""] + [CYCLE_MESSAGES[CycleStatus(i)] for i in range(1, len(CycleStatus))]
            cycle = eqx.tree_at(
                lambda c: c.period,
                cycle,
                eqx.branched_error_if(cycle.period, status != 0, status, msgs),
            )
    return cycle
