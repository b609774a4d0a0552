import numpy as np
import pytest

import jaxphase as jp


def test_van_der_pol_mu_sweep_matches_single_solves():
    values = np.geomspace(0.1, 10.0, 12)
    sw = jp.cycle_sweep(jp.VanDerPol(), "mu", values)
    assert np.all(np.asarray(sw.status) == jp.CycleStatus.SUCCESS)
    per = np.asarray(sw.period)
    assert np.all(np.diff(per) > 0)  # the period grows with mu
    # Known values: 2 pi (1 + mu^2 / 16) for small mu; 19.0784 at mu = 10.
    assert abs(per[0] - 2 * np.pi * (1 + 0.1**2 / 16)) < 1e-4
    assert abs(per[-1] - 19.0784) < 1e-3
    for k in (0, 7):
        c = jp.find_limit_cycle(jp.VanDerPol(mu=float(values[k])))
        assert abs(float(c.period) - per[k]) < 1e-9
        assert (
            abs(abs(complex(c.floquet_multipliers[1])) - abs(complex(sw.floquet_multipliers[k, 1])))
            < 1e-9
        )
    ext = sw.prc_extrema()
    assert ext["max"].shape == (12, 2)
    np.testing.assert_allclose(
        sw.cycle(7).Z,
        jp.find_limit_cycle(jp.VanDerPol(mu=float(values[7])), num_points=1024).Z,
        atol=1e-6,
    )


def test_sweep_bad_input():
    with pytest.raises(ValueError, match="no scalar parameter 'nu'"):
        jp.cycle_sweep(jp.VanDerPol(), "nu", [1.0, 2.0])
    with pytest.raises(ValueError, match="mu must be > 0"):
        jp.cycle_sweep(jp.VanDerPol(), "mu", [1.0, -2.0])
    with pytest.raises(ValueError, match="non-empty 1-D array"):
        jp.cycle_sweep(jp.VanDerPol(), "mu", [])
