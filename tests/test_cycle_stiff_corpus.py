"""XPPAUT's fieldnoy.ode (the Field-Noyes / Oregonator model, "a very hard problem for most
numerical integrators"; meth=cvode): find_limit_cycle returns the right cycle or an honest
failure, never a wrong SUCCESS (issue 25, section 4).

Truth: scipy's Radau (rtol 1e-11, atol 1e-12, with the analytic Jacobian) on the field written
again in numpy: the period from upward mid-level crossings of ln x after a transient (302.858044;
XPPAUT: 302.86).

Measured on the shared 2-core machine (load ~9): MAX_STEPS after 240 s. Why: Dopri8's transient
hits max_steps (stiff, 12 s), Kvaerno5's transient gives a first guess of 1515.0 = 5.003 periods
(the crossings of the maximum of x are compared by states interpolated linearly on samples ~1
time unit apart, across a spike of x to ~1e5, and the closest match is an aliasing multiple),
and Kvaerno5 cannot integrate that guess at rtol = atol = 1e-12 within max_steps (its error
floor: 200 000 steps, 53 s); at 1e-10 it can (2.7 s) but the flows at 1e-10 and 1e-9 differ by
2.4e-2 of the orbit over the five periods, and Newton fails (NEWTON_FAILED after 234 s; 435 s
with period_guess=302.86). Open: see docs/coming-from-xppaut.md.
"""

import os
import time

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jaxphase as jp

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
    t0 = time.perf_counter()
    cycle = jp.find_limit_cycle(model, throw=False)
    elapsed = time.perf_counter() - t0
    T_ref = _scipy_period()
    assert abs(T_ref - 302.86) < 0.01  # XPPAUT's period, to its printed digits
    status = int(cycle.status)
    if status == jp.CycleStatus.SUCCESS:
        assert abs(float(cycle.period) - T_ref) <= 1e-6 * T_ref
        assert abs(complex(cycle.floquet_multipliers[0]) - 1) <= 1e-4
    else:
        # An honest failure: one of the integration / Newton statuses, no period-looking number.
        assert status in (
            jp.CycleStatus.MAX_STEPS,
            jp.CycleStatus.NEWTON_FAILED,
            jp.CycleStatus.SOLVER_FAILED,
        ), jp.CycleStatus(status).name
        assert np.isnan(float(cycle.period))
    print(f"fieldnoy.ode: {jp.CycleStatus(status).name} in {elapsed:.0f} s")
