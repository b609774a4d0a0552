"""Phase diffusion and noisy phase locking (issue 5)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp

# Weak-noise phase reduction: with white noise <xi xi^T> = 2 D delta, d theta = omega dt +
# Z(theta) . sqrt(2D) dW, so Var[theta(t + tau) - theta(t)] = 2 D_phi tau with
# D_phi = (1/T) int_0^T Z^T D Z dt, up to O(D) corrections from the amplitude fluctuation.
# phase_diffusion returns a bootstrap standard error over the paths: with 128 paths of t = 200 it
# is 6-11 % of D_phi (measured over keys 0-3 for both models, whose estimates scattered by
# 0.87-1.13 x theory, i.e. within 2 standard errors). Tolerance: 4 standard errors, and the
# standard error itself must stay below 15 % so the test keeps its power.


def _check_reduction(pd, theory):
    assert pd.num_paths == 128 and pd.ambiguous_steps == 0
    assert pd.diffusion_stderr < 0.15 * theory
    assert abs(pd.diffusion - theory) < 4 * pd.diffusion_stderr, (pd.diffusion, theory)
    # the fitted line 2 D_phi t + offset follows the ensemble variance from the start too
    # (its own, larger scatter: relative standard error sqrt(2 / 127) = 13 % at t = 200)
    ts = np.asarray(pd.ts)
    line = pd.offset + 2 * pd.diffusion * ts[-1]
    assert float(pd.phase_variance[-1]) == pytest.approx(line, rel=0.5)


@pytest.mark.slow  # ~40 s of CPU cold: the Stuart-Landau cycle, SDE and phase kernels
def test_phase_diffusion_matches_reduction_stuart_landau():
    # Closed form: Z(phi) = (-sin phi - c cos phi, cos phi - c sin phi), |Z|^2 = 1 + c^2, so
    # with isotropic D, D_phi = D (1 + c^2) exactly (the cycle's own PRC is not used).
    omega, c, D = 2.0, 0.5, 1e-3
    cycle = jp.find_limit_cycle(jp.StuartLandau(omega=omega, c=c))
    noisy = jp.noisy_stuart_landau(omega, c, D)
    pd = jp.phase_diffusion(
        noisy, cycle, 200.0, key=jax.random.key(0), num_paths=128, save_every=100
    )
    _check_reduction(pd, D * (1 + c**2))


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_phase_diffusion_matches_reduction_van_der_pol(vdp):
    # Z from the adjoint PRC (jp.phase_response), isotropic white noise on (x, v):
    # D_phi = D <|Z|^2> over uniform phases (the periodic trapezoid rule on 256 phases).
    model, cycle = vdp
    D = 2e-4
    prc = jp.phase_response(model, cycle)
    theory = D * float(jnp.mean(jnp.sum(prc.Z**2, axis=1)))
    pd = jp.phase_diffusion(
        jp.WhiteNoise(model, D), cycle, 200.0, key=jax.random.key(0), num_paths=128, save_every=100
    )
    _check_reduction(pd, theory)
    # amplitude fluctuations are confined: their variance stops growing
    assert abs(pd.amplitude_diffusion) < 1e-3 * pd.diffusion


def test_phase_diffusion_rejects_bad_settings(vdp):
    model, cycle = vdp
    noisy = jp.WhiteNoise(model, 1e-4)
    with pytest.raises(ValueError, match="period / 8"):
        jp.phase_diffusion(noisy, cycle, 100.0, key=jax.random.key(0), save_every=1000)
    with pytest.raises(ValueError, match="fit_lags"):
        jp.phase_diffusion(noisy, cycle, 100.0, key=jax.random.key(0), fit_lags=(30.0, 80.0))
    with pytest.raises(ValueError, match="num_paths"):
        jp.phase_diffusion(noisy, cycle, 100.0, key=jax.random.key(0), num_paths=1)


@pytest.mark.slow
def test_phase_diffusion_dominates_amplitude_for_paper_noise(vdp):
    # The paper's claim: phase diffusion "orders of magnitude" above amplitude diffusion.
    _, cycle = vdp
    pd = jp.phase_diffusion(
        jp.NoisyVanDerPol(n=0.3), cycle, 200.0, key=jax.random.key(1), num_paths=64
    )
    assert float(pd.phase_variance[-1]) > 100 * float(pd.amplitude_variance[-1])


def test_noisy_locking_bound_grows_with_intensity(vdp):
    _, cycle = vdp
    out = []
    for n in (0.0, 0.05, 0.15):
        f = jp.HarmonicForcing(jp.NoisyVanDerPol(n=n), amplitude=0.5, frequency=float(cycle.omega))
        out.append(jp.phase_locking(f, cycle, 250.0, key=jax.random.key(0), num_paths=8))
    assert out[0].max_deviation < 1e-9  # no noise: the same trajectory
    assert abs(out[0].detuning_drift) < 1e-4  # the forcing locks the oscillator 1:1
    assert 0 < out[1].bound < out[2].bound < np.pi
    assert out[1].slips == 0
