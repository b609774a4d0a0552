"""Mean-return-time machinery against the isotropic noisy Stuart–Landau closed forms.

Truth (``jaxphase._stochastic.stuart_landau``): mean period ``2 pi / <omega - c r^2>_rho``
(truncated-Gaussian ``<r^2>``), MRT isophases ``phi = phi0 + c h(r)`` (radial for c = 0).
Tolerances are Monte-Carlo error bars (4 standard errors: a false alarm ~1e-4 per check).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp
from jaxphase._stochastic import stuart_landau as sl


def test_closed_forms_limits():
    # D -> 0: <r^2> -> 1 and h -> ln r (the deterministic isochron phi - c ln r).
    assert sl.mean_r2(1e-6) == pytest.approx(1.0, abs=1e-9)
    r = np.linspace(0.8, 1.2, 5)
    np.testing.assert_allclose(sl.mrt_shape(r, 1e-3), np.log(r), atol=2e-3)
    # <r^2> by quadrature of rho(r) ~ r exp((r^2/2 - r^4/4)/D)
    g = np.linspace(0, 4, 400_001)
    rho = g * np.exp((g**2 / 2 - g**4 / 4) / 0.15)
    assert sl.mean_r2(0.15) == pytest.approx(np.sum(rho * g**2) / np.sum(rho), rel=1e-8)


@pytest.mark.parametrize("c", [0.0, 1.0])
def test_mean_period_of_noisy_stuart_landau(c):
    # D = 0.15: strong enough that <r^2> = 1.043 shifts the c = 1 period by 4.5 % (6.564 vs
    # 6.283); for c = 0 it is exactly 2 pi / omega. Radial section, net-winding count.
    D = 0.15
    model = jp.noisy_stuart_landau(2.0, c, D)
    sec = jp.PolarSection([1.0], [0.0], name="radial")
    rt = jp.return_times(
        model, (sec,), key=jax.random.key(0), num_paths=64, num_cycles=150, dt=0.01, max_store=64
    )
    s = rt.summary()["radial"]
    assert s["status"] == "OK"
    truth = sl.mean_period(2.0, c, D)
    assert abs(s["mean"] - truth) < 4 * s["stderr"], (s, truth)
    if c != 0:  # and the test can tell the noisy period from the deterministic one
        assert abs(2 * np.pi / (2.0 - c) - truth) > 8 * s["stderr"]


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_mrt_isophase_matches_closed_form():
    # Schwabedal–Pikovsky iteration, c = 1, D = 0.05, 3 nodes, 768 paths per node: node angles
    # relative to the inner node against c (h(r) - h(r0)) within 4 combined standard errors.
    D, c = 0.05, 1.0
    model = jp.noisy_stuart_landau(2.0, c, D)
    radii = jnp.array([0.8, 1.0, 1.2])
    iso = jp.mrt_isophase(
        model, radii, key=jax.random.key(2), paths_per_point=768, num_iterations=3, dt=0.02
    )
    ang = np.asarray(iso.section.angles)
    h = c * sl.mrt_shape(np.asarray(radii), D)
    se = np.asarray(iso.node_stderr) * 2 * np.pi / float(iso.mean_period)
    tol = 4 * np.sqrt(se**2 + se[0] ** 2)
    assert np.all(np.abs((ang - ang[0]) - (h - h[0]))[1:] < tol[1:]), (ang, h, tol)
    # the radial line (iteration 0) is not an isophase here: its node means spread by more
    # than 3 standard errors
    assert float(iso.spread[0]) > 3 * float(np.mean(iso.node_stderr))
    assert iso.spread[-1] < iso.spread[0]
    assert abs(float(iso.mean_period) - sl.mean_period(2.0, c, D)) < 4 * float(se.mean())


@pytest.mark.slow
def test_almost_isophase_fit_reduces_spread():
    # optax fit, order 2 vs order 0 (the radial line), c = 1, D = 0.05: the fitted curve's
    # residual spread (fresh noise) is smaller, and it bends the way c h(r) does, by at least
    # half as much at the outer radius. (The pathwise-gradient fit is noisy: in measured runs
    # it recovered 0.25 and 0.42 rad of the closed form's 0.40 there, with wrong-signed
    # wiggles in between; the Schwabedal-Pikovsky iteration is the accurate construction, see
    # test_mrt_isophase_matches_closed_form and docs/noise.md.)
    model = jp.noisy_stuart_landau(2.0, 1.0, 0.05)
    kw = dict(key=jax.random.key(1), num_points=8, paths_per_point=128, dt=0.02)
    f0 = jp.fit_almost_isophase(model, 0.8, 1.2, order=0, **kw)
    f2 = jp.fit_almost_isophase(model, 0.8, 1.2, order=2, num_steps=120, learning_rate=0.1, **kw)
    assert float(f2.residual_std) < 0.8 * float(f0.residual_std)
    r = np.linspace(0.8, 1.2, 5)
    shape = np.asarray(f2.angles(r)) - float(f2.angles(r)[0])
    h = sl.mrt_shape(r, 0.05)
    assert 0.5 * (h[-1] - h[0]) < shape[-1] < 1.5 * (h[-1] - h[0])


def test_section_phase_is_the_angle_for_isotropic_stuart_landau():
    # c = 0: E[first passage to the ray angle 0 from angle phi] = (2 pi - phi) / omega exactly
    # (optional stopping of phi - omega t), so the MRT phase is the polar angle itself, at any
    # radius. 4 standard errors.
    model = jp.noisy_stuart_landau(2.0, 0.0, 0.1)
    sec = jp.PolarSection([1.0], [0.0], name="ray")
    phis = np.array([1.0, 2.5, 4.0])
    r = np.array([0.8, 1.0, 1.2])
    y0s = np.stack([r * np.cos(phis), r * np.sin(phis)], -1)
    ph, se = jp.section_phase(
        model, sec, y0s, np.pi, key=jax.random.key(4), paths_per_point=512, dt=0.02
    )
    assert np.all(np.abs(np.asarray(ph) - phis) < 4 * np.asarray(se) + 0.01), (ph, se)


def test_protophase_zero_noise_is_linear(vdp):
    # Without noise the protophase from Sigma2 crossings is omega (t - t0) to the precision of
    # the crossing interpolation and the discrete period (1e-4 rad over 10 periods).
    _, cycle = vdp
    rt = jp.return_times(
        jp.NoisyVanDerPol(n=0.0), key=jax.random.key(0), num_paths=8, num_cycles=15, max_store=64
    )
    tc = rt.crossing_times(1, 0)
    t = np.linspace(tc[0], tc[-1], 50)
    ph = np.asarray(jp.protophase(tc, t))
    np.testing.assert_allclose(ph, float(cycle.omega) * (t - tc[0]), atol=1e-3)
