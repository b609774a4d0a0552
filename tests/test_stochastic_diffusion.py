"""Phase diffusion and noisy phase locking (issue 5)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp


def test_phase_diffusion_matches_prc_theory(vdp):
    # Weak white noise on the velocity: d theta = omega dt + Z_v sqrt(2D) dW, so
    # Var[theta - omega t] = 2 D <Z_v^2> t with <.> the average over the cycle (the adjoint
    # PRC of the core, an independent method). 256 paths: the variance has relative standard
    # error sqrt(2/255) = 9 %; tolerance 30 %.
    model, cycle = vdp
    D = 2e-4
    noisy = jp.WhiteNoise(model, D, components=(1,))
    pd = jp.phase_diffusion(noisy, cycle, 200.0, key=jax.random.key(0), num_paths=256)
    theory = D * float(jnp.mean(cycle.Z[:, 1] ** 2))
    measured = float(pd.phase_variance[-1]) / (2 * float(pd.ts[-1]))
    assert measured == pytest.approx(theory, rel=0.3)
    # amplitude fluctuations are confined: their variance stops growing
    assert abs(pd.amplitude_diffusion) < 1e-3 * pd.diffusion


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
