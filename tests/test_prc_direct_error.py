"""DirectPRC's own error estimate, INACCURATE status and cycles="auto" (issue 11, item 4).

The truth is closed form: the Stuart-Landau cycle ``z' = (lam + i omega) z - (1 + i c)|z|^2 z``
has ``|z| = sqrt(lam)``, asymptotic phase ``arg z - c ln|z|`` and so
``Z(phi) = (-sin phi - c cos phi, cos phi - c sin phi) / sqrt(lam)`` (phase zero at the maximum of
Re z, jaxphase's default), with multiplier ``exp(-2 lam T)``: small ``lam`` relaxes slowly.
Hodgkin-Huxley (1952 rates) is checked against the adjoint PRC.
"""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp
from jaxphase._prc.direct import _event_phase

OMEGA, C = 0.3, -2.5


def _sl_field(t, y, p):
    x, v = y
    r2 = x * x + v * v
    return jnp.stack([p * x - OMEGA * v - (x - C * v) * r2, OMEGA * x + p * v - (v + C * x) * r2])


def _sl(lam):
    # One module-level field for both lambdas: the second cycle reuses the first's compilation.
    # The default (Jacobian-based) period hint: 4.19 at lam = 0.1, whose cycle lands y0 on the
    # maximum of x to round-off (see test_jit_agrees_with_eager_on_the_default_hint).
    return jp.ODEOscillator(_sl_field, lam, y0=[0.5, 0.1])


def _exact(theta, lam):
    s, co = np.sin(theta), np.cos(theta)
    return np.stack([-s - C * co, co - C * s], -1) / np.sqrt(lam)


@pytest.fixture(scope="module", params=[0.1, 0.02])
def slow_sl(request):
    lam = request.param
    model = _sl(lam)
    return lam, model, jp.find_limit_cycle(model)


def _errors(prc, lam):
    return np.max(np.abs(np.asarray(prc.Z) - _exact(np.asarray(prc.theta), lam)), axis=1)


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_cycles_3_on_slow_stuart_landau_is_flagged(slow_sl):
    # The input: DirectPRC(cycles=3) with SUCCESS everywhere, far off at lam = 0.02.
    lam, model, cycle = slow_sl
    prc = jp.phase_response(model, cycle, method=jp.DirectPRC(cycles=3), num_points=32)
    err = _errors(prc, lam)
    est = np.asarray(prc.error_estimate)
    zmax = np.max(np.linalg.norm(np.asarray(cycle.Z), axis=1))
    # The estimate is an upper bound at every phase (measured: 1.1-1.3 x the true error)...
    assert np.all(est >= err)
    # ...so every SUCCESS phase is within the asked 1e-2 x max|Z|, and the others are flagged.
    ok = np.asarray(prc.ok)
    assert np.all(err[ok] <= 1e-2 * zmax)
    assert np.all(np.asarray(prc.status)[~ok] == jp.PRCStatus.INACCURATE)
    if lam == 0.02:  # multiplier 0.49: three cycles leave ~20 % of max|Z| (error 4.0)
        assert not ok.any() and err.max() > 1.0
    # INACCURATE keeps the measured value (not NaN).
    assert np.all(np.isfinite(np.asarray(prc.Z)))


def test_cycles_auto_meets_the_tolerance(slow_sl):
    lam, model, cycle = slow_sl
    meth = jp.DirectPRC(cycles="auto")
    k = meth.resolve(model, cycle).cycles
    lam2 = abs(complex(cycle.floquet_multipliers[1]))
    assert lam2 ** (k - 0.75) <= 0.5e-2 < lam2 ** (k - 1.75)  # the fewest cycles that do
    prc = jp.phase_response(model, cycle, method=meth, num_points=32)
    zmax = np.max(np.linalg.norm(np.asarray(cycle.Z), axis=1))
    assert prc.summary() == {"SUCCESS": 32}
    assert _errors(prc, lam).max() <= 1e-2 * zmax


def test_jit_agrees_with_eager_on_the_default_hint(slow_sl):
    # The event function is zero to round-off at the cycle's y0 (its phase condition is the same
    # maximum of x). Under jit XLA evaluated that sample with two roundings (-1e-18 as its own g,
    # a non-negative value as its neighbour's), the crossing vanished and every phase was
    # NO_EVENT, while eagerly the same samples succeed. The sign test now has a dead band. The
    # full jitted PRC on this cycle is test_cycles_3_on_slow_stuart_landau_is_flagged (which
    # allows SUCCESS and INACCURATE only); here the event scan itself, jit against eager.
    lam, model, cycle = slow_sl
    if lam != 0.1:
        # Reason: the module fixture is parametrized for the other tests; the round-off event
        # of this regression test occurs at lam = 0.1 only (the default hint 4.19 there).
        pytest.skip("one lambda is enough: the bug showed at lam = 0.1 (hint 4.19)")
    g0 = float(-model.vector_field(0.0, cycle.y0)[0])
    assert abs(g0) < 1e-14  # the case that broke: the event exactly at a cycle sample
    scan = lambda m, c: _event_phase(m, c, jp.MaximumOf(0), None)  # noqa: E731
    th_e, _, has_e = scan(model, cycle)
    th_j, _, has_j = eqx.filter_jit(scan)(model, cycle)
    assert bool(has_e) and bool(has_j)
    # The same crossing (2 pi and 0 are the same phase).
    assert abs(np.angle(np.exp(1j * (float(th_e) - float(th_j))))) < 1e-9


def test_prc_rtol_and_cycles_are_checked():
    with pytest.raises(ValueError, match="prc_rtol"):
        jp.DirectPRC(prc_rtol=0.0)
    with pytest.raises(ValueError, match="cycles must be an integer >= 1 or 'auto'"):
        jp.DirectPRC(cycles="many")


def _xexp(x):
    """x / (1 - exp(-x)) with its limit 1 at x = 0 (the 1952 rates' removable singularities)."""
    small = jnp.abs(x) < 1e-6
    safe = jnp.where(small, 1.0, x)
    return jnp.where(small, 1.0 + x / 2, safe / (1 - jnp.exp(-safe)))


def _hh_field(t, y, p):
    V, m, h, n = y
    am, bm = _xexp((V + 40) / 10), 4 * jnp.exp(-(V + 65) / 18)
    ah, bh = 0.07 * jnp.exp(-(V + 65) / 20), 1 / (1 + jnp.exp(-(V + 35) / 10))
    an, bn = 0.1 * _xexp((V + 55) / 10), 0.125 * jnp.exp(-(V + 65) / 80)
    ina = 120.0 * m**3 * h * (V - 50.0)
    ik = 36.0 * n**4 * (V + 77.0)
    il = 0.3 * (V + 54.387)
    return jnp.stack(
        [
            (p - ina - ik - il) / 1.0,
            am * (1 - m) - bm * m,
            ah * (1 - h) - bh * h,
            an * (1 - n) - bn * n,
        ]
    )


@pytest.mark.slow
def test_hodgkin_huxley_one_cycle_is_flagged():
    # HH 1952, I = 10 uA/cm^2, V in mV, t in ms. cycles=1 (XPPAUT's default) was off by 2.3 on
    # Z_n with SUCCESS; the estimate must cover the error against the adjoint PRC and flag it.
    model = jp.ODEOscillator(_hh_field, 10.0, y0=[-65.0, 0.05, 0.6, 0.32], period_hint=15.0)
    cycle = jp.find_limit_cycle(model)
    adj = jp.phase_response(model, cycle, num_points=32)
    prc = jp.phase_response(model, cycle, method=jp.DirectPRC(cycles=1), num_points=32)
    err = np.max(np.abs(np.asarray(prc.Z) - np.asarray(adj.Z)), axis=1)
    est = np.asarray(prc.error_estimate)
    assert np.all(est >= err)
    zmax = np.max(np.linalg.norm(np.asarray(cycle.Z), axis=1))
    assert np.all(err[np.asarray(prc.ok)] <= 1e-2 * zmax)
    assert not np.asarray(prc.ok).all()
