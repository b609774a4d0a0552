"""The verification of SUCCESS: the orbit closes at its minimal period (`_turns`), its Floquet
multipliers (the trivial one 1), and the first failing status."""

from __future__ import annotations

import diffrax as dfx
import jax.numpy as jnp
import numpy as np

from .._status import CycleStatus
from .flow import _flow, _nograd, _saving_flow

#: Largest ``|m_1 - 1|`` of the trivial Floquet multiplier of a SUCCESS or UNSTABLE cycle (every
#: periodic orbit of an autonomous flow has ``m_1 = 1`` exactly; the computed one misses by the
#: monodromy's error, measured below 1e-7 on the test models and XPPAUT's corpus).
TRIVIAL_TOL = 1e-4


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
    (at_k, samples), end, ok = _saving_flow(
        model, y, T, (T / ks, dense), args, solver, rtol, atol, max_steps
    )
    scale = _orbit_scales(jnp.concatenate([samples, y[None]]))
    dist = lambda z: jnp.max(jnp.abs(z - y) / scale, axis=-1)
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
        jnp.where(k_small > 1, dist(at_k)[jnp.argmax(ks == k_small)], dist(end)),
    )
    return k.astype(T.dtype), jnp.where(ok, closure, jnp.nan)


def _first_failure(*codes):
    """The first code that is not SUCCESS (codes in order of precedence)."""
    out = jnp.asarray(CycleStatus.SUCCESS)
    for c in reversed(codes):
        out = jnp.where(c != CycleStatus.SUCCESS, c, out)
    return out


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


def _verified_status(
    mults, monodromy, found, states, velocities, oscillating, guess_code, sample_code
):
    """The `CycleStatus` of a shot cycle: SUCCESS only for a stable periodic orbit that Newton
    converged to, that closes (`_turns`' scaled closure within `_CLOSE_TOL`), that moves, and
    whose trivial multiplier is 1 (`TRIVIAL_TOL`); else the first failure, in the order guess,
    oscillation, Newton, sampling, periodicity, stability (`_first_failure`). ``mults``: the
    Floquet multipliers of `_floquet` (trivial first); ``found``: `_newton`'s result ``(y, T,
    closure, converged, code, moving)``; ``states`` and ``velocities``: the samples."""
    _, T, closure, converged, newton_code, moving = found
    n = mults.shape[0]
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
    return _first_failure(
        jnp.asarray(guess_code), no_osc, newton_fail, sample_code, not_cycle, unstable
    )
