import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp

VDP_PERIOD = 6.66328685932313  # mu = 1, literature value to 15 digits


def test_van_der_pol_period_and_floquet(vdp):
    _, cycle = vdp
    # Shooting at rtol 1e-12 with Newton tol 1e-10: the period is good to ~1e-11.
    assert abs(float(cycle.period) - VDP_PERIOD) < 1e-9
    assert int(cycle.status) == jp.CycleStatus.SUCCESS
    mults = np.asarray(cycle.floquet_multipliers)
    assert abs(mults[0] - 1) < 1e-8
    assert abs(abs(mults[1]) - 8.597e-4) < 1e-6
    # Liouville: the product of multipliers is exp(int div F dt) = exp(mu int (1 - x^2) dt).
    x = np.asarray(cycle.states[:, 0])
    div = np.mean(1 - x**2) * float(cycle.period)
    assert abs(np.prod(mults).real - np.exp(div)) < 1e-8
    assert float(cycle.closure_error) < 1e-9
    # Phase zero is the maximum of x: v = 0 there and x is the largest sample.
    assert abs(float(cycle.y0[1])) < 1e-9
    assert float(cycle.y0[0]) >= float(jnp.max(cycle.states[:, 0])) - 1e-12
    assert cycle.states.shape == (8192, 2) and cycle.theta.shape == (8192,)


def test_cycle_interpolant_matches_integration(vdp):
    model, cycle = vdp
    theta = jnp.array([0.1, 1.3, 2.9, 5.5])
    ref = jp.simulate(model, cycle.y0, float(theta[-1] / cycle.omega), num_samples=2).ys[-1]
    np.testing.assert_allclose(cycle.state(theta[-1]), ref, atol=1e-8)
    np.testing.assert_allclose(cycle.state(cycle.theta[:5]), cycle.states[:5], atol=1e-14)


@pytest.mark.parametrize("omega, c", [(1.0, 0.0), (2.0, 0.7), (1.0, -1.5)])
def test_stuart_landau_closed_form(omega, c):
    model = jp.StuartLandau(omega=omega, c=c)
    cycle = jp.find_limit_cycle(model)
    th = cycle.theta
    assert abs(float(cycle.period) - 2 * np.pi / (omega - c)) < 1e-10
    np.testing.assert_allclose(cycle.states, jnp.stack([jnp.cos(th), jnp.sin(th)], 1), atol=1e-9)
    # The adjoint PRC against Z = (-sin - c cos, cos - c sin): limited by the 1e-12 solves.
    np.testing.assert_allclose(cycle.Z, model.exact_prc(th), atol=1e-8)
    assert abs(abs(complex(cycle.floquet_multipliers[1])) - np.exp(-2 * float(cycle.period))) < 1e-9
    assert float(cycle.normalisation_error) < 1e-8


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_cycle_gradient_stuart_landau_closed_form():
    """d/dc of the Stuart-Landau cycle (omega = 2, c = 0.7): the period 2 pi / (omega - c) has
    derivative 2 pi / (omega - c)^2; the samples (cos, sin) do not move; Z = (-sin - c cos,
    cos - c sin) has derivative (-cos, -sin). Before the implicit derivative was taken by
    recursive checkpointing (optimistix's transposed DirectAdjoint), d period / d c was off by
    1.1e-4 relative and d Z / d c by 1.2e-4, and jax.jacfwd did not run (recursive
    checkpointing has no forward mode)."""
    k = 1000
    th = 2 * np.pi * k / 8192

    def parts(c):
        cycle = jp.find_limit_cycle(jp.StuartLandau(omega=2.0, c=c))
        return jnp.stack([cycle.period, cycle.Z[k, 0], cycle.Z[k, 1], cycle.states[k, 0]])

    exact = np.array([2 * np.pi / 1.3**2, -np.cos(th), -np.sin(th), 0.0])
    # Reverse mode transposes the forward-mode Jacobian of the shooting's derivative rule
    # (forward mode itself: test_phase_function's slow Stuart-Landau test, through jacfwd).
    # Limited by the 1e-12 solves (and Z's adjoint solve, ~1e-8).
    np.testing.assert_allclose(np.asarray(jax.jacrev(parts)(0.7)), exact, rtol=1e-7, atol=1e-8)


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_user_function_route():
    def hopf(t, y, p):
        x, v = y
        r2 = x**2 + v**2
        return jnp.stack([x - p["w"] * v - x * r2, p["w"] * x + v - v * r2])

    model = jp.ODEOscillator(hopf, {"w": 2.0}, y0=[0.5, 0.0], period_hint=3.0)
    cycle = jp.find_limit_cycle(model)
    assert abs(float(cycle.period) - np.pi) < 1e-10


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_section_phase_condition_and_shift(vdp):
    model, cycle = vdp
    # Phase zero at the upward crossing of x = 0 (v > 0 there).
    c2 = jp.find_limit_cycle(model, phase_condition=jp.Section(normal=[1.0, 0.0], offset=0.0))
    assert abs(float(c2.y0[0])) < 1e-9 and float(c2.y0[1]) > 0
    assert abs(float(c2.period) - float(cycle.period)) < 1e-9
    # The same point is found on the default cycle at some phase; shifting there reproduces c2.
    th = jnp.asarray(cycle.theta)
    idx = int(jnp.argmin(jnp.linalg.norm(cycle.states - c2.y0, axis=1)))
    shifted = cycle.shift(float(th[idx]))
    assert float(jnp.linalg.norm(shifted.y0 - c2.y0)) < 2 * np.pi / 8192 * 3


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_no_oscillation_is_a_clear_error():
    # A damped linear oscillator: every trajectory spirals into the origin.
    damped = jp.ODEOscillator(
        lambda t, y, p: jnp.stack([y[1], -y[0] - 0.5 * y[1]]), None, y0=[1.0, 0.0]
    )
    with pytest.raises(RuntimeError, match="no oscillation found"):
        jp.find_limit_cycle(damped)
    cycle = jp.find_limit_cycle(damped, throw=False)
    assert int(cycle.status) == jp.CycleStatus.NO_OSCILLATION


def test_start_on_equilibrium_is_a_clear_error():
    with pytest.raises(RuntimeError, match="no oscillation found"):
        jp.find_limit_cycle(jp.VanDerPol(), y0=[0.0, 0.0])


def test_bad_arguments():
    with pytest.raises(ValueError, match=r"y0 must have shape \(2,\)"):
        jp.find_limit_cycle(jp.VanDerPol(), y0=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="y0 must be finite"):
        jp.find_limit_cycle(jp.VanDerPol(), y0=[np.nan, 0.0])
    with pytest.raises(ValueError, match="period_guess must be a positive"):
        jp.find_limit_cycle(jp.VanDerPol(), period_guess=-3.0)
    with pytest.raises(ValueError, match="model must be a jaxphase oscillator"):
        jp.find_limit_cycle(lambda t, y, a: y)


def test_prc_interpolation_is_fourth_order():
    """``LimitCycle.prc`` between the samples: Hermite with fourth-order difference slopes.

    Off-grid phases of the Stuart-Landau cycle (c = 1) against the closed form. The samples are
    accurate to ~1e-9 (the solves); the interpolant must add nothing visible on top. Linear
    interpolation would add h^2 |Z''| / 8 ~ 1e-7 at 8192 samples and, at 256 samples, the
    Hermite error must drop 16x when the sample count doubles (O(h^4))."""
    model = jp.StuartLandau(omega=2.0, c=1.0)
    cycle = jp.find_limit_cycle(model)
    th = np.random.default_rng(3).uniform(0, 2 * np.pi, 500)
    exact = np.asarray(model.exact_prc(th))
    assert np.max(np.abs(np.asarray(cycle.prc(th)) - exact)) < 2e-9
    errs = []
    for m in (128, 256):
        coarse = eqx.tree_at(lambda c: c.Z, cycle, cycle.Z[:: cycle.num_points // m])
        errs.append(np.max(np.abs(np.asarray(coarse.prc(th)) - exact)))
    assert 12 < errs[0] / errs[1] < 20, errs


@pytest.mark.parametrize(
    "dt, t_guess, found",
    [
        (0.4, 0.25, True),  # the usual case: the crossing inside (0, dt], a fair first guess
        (0.4, 0.001, True),  # a poor guess: bisection brings Newton back into the bracket
        (0.29, 0.28, True),  # re-integrated, the crossing lies just past the sample at dt
        (0.1, 0.05, False),  # no crossing within 2 dt: not found, never a made-up time
    ],
)
def test_refine_crossing_on_the_stuart_landau_circle(dt, t_guess, found):
    # On the unit circle of Stuart-Landau (omega = 1, c = 0) the angle is phi0 + t, and phase
    # zero (MaximumOf(0): the maximum of x, an upward zero of g = -dx/dt = sin phi) is phi = 0:
    # from phi0 = -0.3 the crossing is at t = 0.3 exactly, at the state (1, 0).
    import diffrax as dfx

    from jaxphase._cycle.guess import _refine_crossing

    phi0 = -0.3
    y_start = jnp.array([np.cos(phi0), np.sin(phi0)])
    t, y, ok = jax.jit(
        lambda y0: _refine_crossing(
            jp.StuartLandau(), y0, dt, t_guess, jp.MaximumOf(0), None, dfx.Dopri8(), 10_000
        )
    )(y_start)
    assert bool(ok) == found
    if found:
        # Newton stops at a step of 1e-9 dt; the integrations are at 1e-11.
        assert abs(float(t) - 0.3) < 1e-10
        assert np.allclose(np.asarray(y), [1.0, 0.0], atol=1e-10)
