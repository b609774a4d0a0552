"""Phase diffusion against amplitude fluctuation of a noisy limit-cycle oscillator."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, PRNGKeyArray

from .._cycle import LimitCycle
from .._phase import phase_estimate
from .noise import AbstractNoisyOscillator
from .return_times import simulate_sde


class PhaseDiffusion(eqx.Module):
    """Growth of the phase variance and size of the amplitude fluctuation of an ensemble.

    Attributes:
        ts: sample times (time units), from the start on the cycle.
        phase_variance: ``Var_paths[theta(t) - theta(0) - omega t]`` (rad^2), unwrapped phase.
        amplitude_variance: ``Var_paths[d(t)]`` with ``d`` the distance from the cycle (state
            units squared).
        diffusion: ``D_phi``, half the slope of ``phase_variance`` over the second half of the
            run (rad^2 per time unit; ``Var ~ 2 D_phi t``).
        amplitude_diffusion: half the slope of ``amplitude_variance`` over the same window
            (state units^2 per time unit; ~0 when the amplitude is confined).
        frequency: mean phase velocity over the run (rad per time unit).
        max_distance: the largest distance from the cycle seen (the linear isochron used for the
            phase is accurate to O(distance^2)).
    """

    ts: Array
    phase_variance: Array
    amplitude_variance: Array
    diffusion: float
    amplitude_diffusion: float
    frequency: float
    max_distance: float


def phase_diffusion(
    model: AbstractNoisyOscillator,
    cycle: LimitCycle,
    t1: float,
    *,
    key: PRNGKeyArray,
    num_paths: int = 64,
    dt: float = 0.005,
    save_every: int = 100,
    devices=None,
) -> PhaseDiffusion:
    """Phase diffusion coefficient and amplitude fluctuation of ``model`` around ``cycle`` (the
    limit cycle of ``model.oscillator``). Paths start at the cycle's phase zero; the phase of a
    state is the cycle phase of its nearest point plus the linear isochron correction
    (`jaxphase.phase_estimate`), unwrapped in time (samples every ``save_every * dt``, which
    must be well below half a period). ``devices="all"`` shards the paths across devices
    (equal to the one-device result to round-off; see `simulate_sde`).

    Example:
        >>> pd = jp.phase_diffusion(jp.NoisyVanDerPol(), cycle, 500.0, key=jax.random.key(0))
        >>> pd.diffusion, pd.amplitude_diffusion
    """
    if save_every * dt > float(cycle.period) / 8:
        raise ValueError(
            f"save_every * dt = {save_every * dt} must be <= period / 8 = "
            f"{float(cycle.period) / 8:.4g} to unwrap the phase"
        )
    paths = simulate_sde(
        model,
        t1,
        key=key,
        num_paths=num_paths,
        dt=dt,
        save_every=save_every,
        y0=cycle.y0,
        devices=devices,
    )
    ys = paths.ys[..., : model.dim]
    P, T, n = ys.shape
    theta, dist = jax.jit(phase_estimate)(cycle, ys.reshape(-1, n))
    theta = np.unwrap(np.mod(np.asarray(theta).reshape(P, T), 2 * np.pi), axis=1)
    dist = np.asarray(dist).reshape(P, T)
    ts = np.asarray(paths.ts)
    freq = float(np.mean((theta[:, -1] - theta[:, 0]) / (ts[-1] - ts[0])))
    lag = theta - theta[:, :1] - freq * ts[None, :]
    pv = lag.var(0, ddof=1)
    av = dist.var(0, ddof=1)
    w = ts >= ts[-1] / 2
    slope = np.polyfit(ts[w], pv[w], 1)[0]
    aslope = np.polyfit(ts[w], av[w], 1)[0]
    return PhaseDiffusion(
        ts=jnp.asarray(ts),
        phase_variance=jnp.asarray(pv),
        amplitude_variance=jnp.asarray(av),
        diffusion=float(slope / 2),
        amplitude_diffusion=float(aslope / 2),
        frequency=freq,
        max_distance=float(dist.max()),
    )
