import os

import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp


# 27 s (suite budget): test_stuart_landau_grid_matches_closed_form checks the sweep against
# closed forms in the default suite.
@pytest.mark.slow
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


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_stuart_landau_grid_matches_closed_form():
    """A 2-D (omega, c) grid walked as a boustrophedon: period 2 pi / (omega - c), Floquet
    multiplier exp(-2 T) and Z = (-c, 1) at phase zero, every point, back on the grid."""
    omegas, cs = np.array([1.5, 2.0, 2.5]), np.array([0.0, 0.4, 0.8, 1.2])
    sw = jp.cycle_grid(jp.StuartLandau(), ("omega", "c"), (omegas, cs))
    assert sw.period.shape == (3, 4) and sw.values.shape == (3, 4, 2)
    assert np.all(np.asarray(sw.status) == jp.CycleStatus.SUCCESS)
    W, C = np.meshgrid(omegas, cs, indexing="ij")
    np.testing.assert_allclose(np.asarray(sw.values), np.stack([W, C], -1))
    T = 2 * np.pi / (W - C)
    np.testing.assert_allclose(np.asarray(sw.period), T, rtol=1e-9)
    mult = np.abs(np.asarray(sw.floquet_multipliers)[..., 1])
    np.testing.assert_allclose(mult, np.exp(-2 * T), rtol=1e-6, atol=1e-12)
    z0 = np.asarray(sw.cycles.Z)[:, :, 0, :]
    np.testing.assert_allclose(z0, np.stack([-C, np.ones_like(C)], -1), atol=1e-7)
    assert sw.prc_extrema()["max"].shape == (3, 4, 2)
    assert float(sw.cycle((2, 1)).period) == float(sw.period[2, 1])


def test_grid_bad_input():
    with pytest.raises(ValueError, match="two distinct parameter names"):
        jp.cycle_grid(jp.StuartLandau(), ("c", "c"), ([1.0], [2.0]))
    with pytest.raises(ValueError, match="no scalar parameter 'w'"):
        jp.cycle_grid(jp.StuartLandau(), ("w", "c"), ([1.0], [0.0]))
    with pytest.raises(ValueError, match="values for 'c'"):
        jp.cycle_grid(jp.StuartLandau(), ("omega", "c"), ([1.0], []))


# -- sweeps of ODEOscillator / loaded .ode files: parameters are keys of the params dict ------

LAMOMEG = os.path.join(os.path.dirname(__file__), "data", "lamomeg.ode")


def test_ode_file_parameter_names_resolve_without_compiling():
    """Fast check of the name resolution a sweep of a loaded file uses: the params-dict key
    (case-insensitive, as XPPAUT), set in the model exactly as load_ode(..., omega=v) would."""
    from jaxphase._sweep import _parameter_keys, _with

    model = jp.load_ode(LAMOMEG)
    keys = _parameter_keys(model, ("OMEGA", "c"))
    assert keys == (("params", "omega"), ("params", "c"))
    moved = _with(model, keys, [2.5, 0.25])
    want = jp.load_ode(LAMOMEG, omega=2.5, c=0.25)
    y = np.array([0.3, -0.7])
    np.testing.assert_array_equal(moved.vector_field(0.0, y), want.vector_field(0.0, y))
    with pytest.raises(ValueError, match=r"no scalar parameter 'iapp' in its params.*'c', 'omega'"):
        jp.cycle_sweep(model, "iapp", [1.0, 2.0])
    # A plain ODEOscillator: exact keys (no case folding), never its private 'hint' field.
    plain = jp.ODEOscillator(
        lambda t, y, p: p["w"] * jnp.stack([-y[1], y[0]]), {"w": 1.0}, y0=[1.0, 0.0]
    )
    assert _parameter_keys(plain, ("w",)) == (("params", "w"),)
    for bad in ("W", "hint"):
        with pytest.raises(ValueError, match=f"no scalar parameter '{bad}'"):
            jp.cycle_sweep(plain, bad, [1.0])


@pytest.mark.slow
def test_ode_file_sweep_matches_closed_form():
    """cycle_sweep over a loaded file's parameter: lamomeg's period is 2 pi / (omega - c)."""
    model = jp.load_ode(LAMOMEG)
    omegas = np.array([2.0, 2.3, 2.6])
    sw = jp.cycle_sweep(model, "OMEGA", omegas, period_guess=4.2, num_points=64)
    assert np.all(np.asarray(sw.status) == jp.CycleStatus.SUCCESS)
    np.testing.assert_allclose(np.asarray(sw.period), 2 * np.pi / (omegas - 0.5), rtol=1e-9)


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_sweep_point_where_the_cycle_is_lost_carries_its_failure():
    """Through a Hopf bifurcation (a user Hopf normal form, x' = a x - y - x r^2, ...): for
    a > 0 the cycle r = sqrt(a) of period 2 pi (closed form), for a < 0 none. The lost points
    carry NO_OSCILLATION and NaN numbers, not the last good point's (issue 25, section 4)."""

    def hopf(t, y, p):
        x, v = y[0], y[1]
        r2 = x**2 + v**2
        return jnp.stack([p["a"] * x - v - x * r2, p["a"] * v + x - v * r2])

    model = jp.ODEOscillator(hopf, {"a": 1.0}, y0=[0.5, 0.0], period_hint=6.0)
    sw = jp.cycle_sweep(model, "a", [1.0, 0.5, -0.5, -1.0], num_points=64)
    status = np.asarray(sw.status)
    assert list(status[:2]) == [jp.CycleStatus.SUCCESS] * 2
    np.testing.assert_allclose(np.asarray(sw.period[:2]), 2 * np.pi, rtol=1e-9)
    assert np.all(status[2:] != jp.CycleStatus.SUCCESS)
    for x in (sw.period, sw.floquet_multipliers, sw.cycles.states, sw.cycles.y0):
        assert np.all(np.isnan(np.asarray(x)[2:]))


def test_sweep_of_another_kind_resolves_its_parameters_first():
    # The kinds with their own cycle kernel are swept too (tests/test_sweep_kinds.py); a name
    # the model does not have is still refused before anything runs.
    with pytest.raises(ValueError, match="no scalar parameter 'x'"):
        jp.cycle_sweep(jp.LeakyIntegrateAndFire(tau=2.0, I=1.5), "x", np.array([1.0, 2.0]))
    with pytest.raises(ValueError, match="no scalar parameter 'a'"):
        jp.cycle_grid(jp.BeltFriction(), ("a", "b"), (np.array([1.0]), np.array([2.0])))
    with pytest.raises(ValueError, match="tau must be > 0"):
        jp.cycle_sweep(jp.LeakyIntegrateAndFire(), "tau", [1.0, -1.0])


def test_retries_start_from_the_nearest_retried_neighbour_then_from_scratch(monkeypatch):
    """The one-by-one retries (`_retry_alone`) go in order, each from the nearest SUCCESS
    including the values retried before it (Van der Pol mu = 1000 failed from mu = 530's cycle,
    period 856 against 1614, and succeeds from mu = 728's), and where the neighbour's start
    fails, from `find_limit_cycle`'s own start (y0 and period_guess not given)."""
    import collections

    from jaxphase import _sweep

    Cyc = collections.namedtuple("Cyc", "status y0 period")
    calls = []

    def fake(model, y0=None, *, period_guess=None, throw=True, **options):
        assert throw is False and options == {"rtol": 1e-10}
        calls.append((float(model.mu), None if y0 is None else float(y0[0]), period_guess))
        if float(model.mu) == 4.0 and y0 is not None:  # the neighbour's start fails here
            return Cyc(np.int32(1), np.full(2, np.nan), np.float64(np.nan))
        return Cyc(np.int32(0), np.array([10 * model.mu, 0.0]), np.float64(model.mu))

    monkeypatch.setattr(_sweep, "find_limit_cycle", fake)
    values = np.array([[1.0], [2.0], [3.0], [4.0]])
    cycles = Cyc(
        np.array([0, 1, 1, 1], np.int32),
        np.array([[10.0, 0.0]] + [[np.nan, np.nan]] * 3),
        np.array([1.0, np.nan, np.nan, np.nan]),
    )
    out = _sweep._retry_alone(jp.VanDerPol(), ("mu",), values, cycles, {"rtol": 1e-10})
    # 2 from 1's cycle, 3 from 2's (retried), 4 from 3's (fails), then 4 from scratch.
    assert calls == [(2.0, 10.0, 1.0), (3.0, 20.0, 2.0), (4.0, 30.0, 3.0), (4.0, None, None)]
    assert list(np.asarray(out.status)) == [0, 0, 0, 0]
    np.testing.assert_array_equal(np.asarray(out.period), [1.0, 2.0, 3.0, 4.0])
    np.testing.assert_array_equal(np.asarray(out.y0)[:, 0], [10.0, 20.0, 30.0, 40.0])
