"""XPPAUT's fieldnoy.ode (the Field-Noyes / Oregonator model, "a very hard problem for most
numerical integrators"; meth=cvode): find_limit_cycle returns the right cycle (issue 25, section 4).

Truth: scipy's Radau (rtol 1e-11, atol 1e-12, with the analytic Jacobian) on the field written
again in numpy: the period from upward mid-level crossings of ln x after a transient (302.858044;
XPPAUT: 302.86).

What it took (stop 26): Dopri8's transient hits max_steps (stiff), so Kvaerno5's guess runs. The
crossings of the maximum of x, a spike to ~1e5 narrower than the samples (~1 time unit apart),
with spurious crossings in the stiff slow phase, matched best 5 or 9 periods apart; the guess's
recurrence test (`_lag_divisor`) now divides such a lag, and the period is then measured between
two spike tops (302.85804425 against 302.858044). Kvaerno5 cannot integrate one period at
rtol = atol = 1e-12 (its error estimate has a floor above it: 400 000 steps, 58 % rejected),
so the stiff fallback relaxes to 1e-11 with a RuntimeWarning (`_stiff_floor`), where Newton
converges: period 302.8580440294, trivial multiplier 1 + 1.3e-9, closure 1.4e-12. The adjoint's
normalisation misses by 7e-2 on the spike, so `cycle.prc()` is NaN there (above PRC_NORM_TOL),
as it should be. 10 minutes on the shared 2-core machine at load 8.
"""

import os

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jaxphase as jp
from jaxphase._cycle.result import PRC_NORM_TOL

Q, S, F, W = 8.375e-6, 77.27, 1.0, 0.1610


def _field(t, u):
    x, y, z = u
    return [S * (y - x * y + x - Q * x * x), (-y - x * y + F * z) / S, W * (x - z)]


def _jac(t, u):
    x, y, z = u
    return [[S * (1 - y - 2 * Q * x), S * (1 - x), 0.0], [-y / S, (-1 - x) / S, F / S], [W, 0, -W]]


def _scipy_period():
    sol = solve_ivp(
        _field, (0, 1700), [1, 1, 1], method="Radau", jac=_jac, rtol=1e-11, atol=1e-12,
        dense_output=True,
    )  # fmt: skip
    assert sol.status == 0
    ts = np.linspace(700, 1700, 1_000_001)
    lx = np.log(sol.sol(ts)[0])
    mid = 0.5 * (lx.min() + lx.max())
    g0, g1 = lx[:-1] - mid, lx[1:] - mid
    i = (g0 < 0) & (g1 >= 0)
    tc = ts[:-1][i] + (ts[1] - ts[0]) * (-g0[i] / (g1[i] - g0[i]))
    d = np.diff(tc)
    assert len(d) >= 2 and np.ptp(d) <= 1e-6 * d.mean()  # a regular oscillation
    return float(d[-1])


@pytest.mark.slow  # minutes: the stiff fallback's compilations and integrations
def test_fieldnoy_right_cycle_or_honest_failure():
    xpplab = pytest.importorskip("xpplab")
    path = os.path.join(os.path.dirname(xpplab.__file__), "examples", "fieldnoy.ode")
    model = jp.load_ode(path)
    assert model.stiff  # meth=cvode
    with pytest.warns(RuntimeWarning, match="computed at rtol=1e-11"):
        cycle = jp.find_limit_cycle(model, throw=False)
    T_ref = _scipy_period()
    assert abs(T_ref - 302.86) < 0.01  # XPPAUT's period, to its printed digits
    assert int(cycle.status) == jp.CycleStatus.SUCCESS, jp.CycleStatus(int(cycle.status)).name
    # The reference's own period is good to ~1e-9 (crossings of a dense output at 1e-11).
    assert abs(float(cycle.period) - T_ref) <= 1e-7 * T_ref
    assert abs(complex(cycle.floquet_multipliers[0]) - 1) <= 1e-6
    assert float(cycle.closure_error) <= 1e-9
    # The adjoint along the spike is not normalised to PRC_NORM_TOL: no PRC is served.
    if float(cycle.normalisation_error) > PRC_NORM_TOL:
        assert np.all(np.isnan(np.asarray(cycle.prc(np.array([0.0, 1.0])))))
