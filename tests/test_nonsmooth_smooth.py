"""Smoothed mode of the belt-friction oscillator converging to the event mode as eps -> 0.

Slow (stiff solves, ~1-3 min): run with ``pytest -m slow tests/test_nonsmooth_smooth.py``.
"""

import diffrax as dfx
import numpy as np
import optimistix as optx
import pytest

import jaxphase as jp
from jaxphase._nonsmooth.report import smooth_stick_fraction

pytestmark = pytest.mark.slow

SOLVER = dfx.Kvaerno5(root_finder=dfx.with_stepsize_controller_tols(optx.Newton)())


@pytest.fixture(scope="module")
def event_cycle():
    return jp.find_limit_cycle(jp.BeltFriction(), num_points=5000)


def _smooth(eps):
    model = jp.BeltFriction(mode="smooth", eps=eps)
    cyc = jp.find_limit_cycle(
        model,
        np.array([1.05, 0.1]),
        transient_periods=2.0,
        solver=SOLVER,
        rtol=1e-10,
        atol=1e-10,
        num_points=4096,
    )
    return model, cyc


def test_period_and_stick_fraction_converge(event_cycle):
    # Down to eps = 1e-4 (the divergence quadrature is kept out of the sampling's step control:
    # controlled too, it stalled Newton at eps <= 3e-4 and the cycle was MAX_STEPS).
    T0, s0 = float(event_cycle.period), float(event_cycle.stick_fraction)
    errs, serrs = [], []
    for eps in (3e-3, 1e-3, 3e-4, 1e-4):
        model, cyc = _smooth(eps)  # throw=True: SUCCESS or an error
        errs.append(abs(float(cyc.period) - T0))
        serrs.append(abs(smooth_stick_fraction(model, cyc) - s0))
        # The trivial multiplier is 1 to the accuracy of the (very stiff) variational solve.
        assert abs(abs(complex(cyc.floquet_multipliers[0])) - 1) < 1e-4
    # Error falls at least like eps^0.7 (measured ~eps^0.8-1: creep during stick).
    for a, b in zip(errs, errs[1:]):
        assert b < a * (1 / 3) ** 0.7, errs
    assert errs[-1] < 3e-3
    assert max(serrs) < 2e-3


def test_smooth_prc_approaches_hybrid_prc(event_cycle):
    """On the stick segment (most of the cycle) the smoothed adjoint solution tends to
    (omega/v, 0). Not as a PRC: the adjoint samples miss Z . F = omega by 5e-2 (eps 3e-3) and
    1.2 (eps 1e-3) near the switches, so `cycle.prc` is NaN and `phase_response` reports
    NOT_NORMALISED everywhere; the raw samples away from the switches are compared."""
    diffs = []
    for eps in (3e-3, 1e-3):
        model, cyc = _smooth(eps)
        assert float(cyc.normalisation_error) > 1e-6 and np.isnan(np.asarray(cyc.prc(0.5))).all()
        th = np.asarray(event_cycle.theta)
        stuck = np.asarray(event_cycle.states[:, 1]) == 0.1
        # Stay away from the switches (the smoothed transitions have width ~eps).
        core = stuck & (np.abs(np.asarray(event_cycle.states[:, 0]) - 1.02) < 0.05)
        grid = np.asarray(cyc.theta)
        raw = np.asarray(cyc.Z)
        z_s = np.stack(
            [np.interp(th[core], grid, raw[:, i], period=2 * np.pi) for i in range(2)], -1
        )
        z_h = np.asarray(event_cycle.Z)[core]
        diffs.append(np.median(np.abs(z_s[:, 0] - z_h[:, 0])) / abs(z_h[0, 0]))
    assert diffs[1] < diffs[0] and diffs[1] < 0.05


@pytest.mark.slow
def test_deprecated_smooth_phase_map():
    """`smooth_phase_map` (deprecated) warns and gives `isochron_map`'s phases on its grid."""
    model, cyc = _smooth(3e-3)
    xs, ys = np.array([0.95, 1.05]), np.array([0.1, 0.5])
    with pytest.warns(DeprecationWarning, match="isochron_map"):
        old = jp.smooth_phase_map(model, cyc, xs, ys, max_periods=20)
    new = jp.isochron_map(model, cyc, grid=(xs, ys), progress=False, max_periods=20)
    np.testing.assert_array_equal(np.asarray(old.phase), np.asarray(new.phase))
    np.testing.assert_array_equal(np.asarray(old.status), np.asarray(new.status))
