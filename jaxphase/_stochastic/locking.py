"""Harmonically forced noisy oscillators: how far noise moves the phase off the locked one."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, PRNGKeyArray

from .._cycle.result import LimitCycle
from .._models.base import check_param, param
from .._phase import phase_estimate
from .noise import AbstractNoisyOscillator
from .return_times import simulate_sde


class HarmonicForcing(AbstractNoisyOscillator):
    """``model`` with ``amplitude * cos(frequency * t)`` added to state component ``component``
    (default the last oscillator component, e.g. the velocity equation).

    Example:
        >>> forced = jp.HarmonicForcing(jp.NoisyVanDerPol(n=0.1), amplitude=0.3, frequency=1.0)
    """

    model: AbstractNoisyOscillator
    amplitude: Array
    frequency: Array
    component: int = eqx.field(static=True)

    def __init__(self, model, amplitude=0.3, frequency=1.0, *, component=-1):
        if not isinstance(model, AbstractNoisyOscillator):
            raise ValueError(
                f"model must be an AbstractNoisyOscillator, got {type(model).__name__}"
            )
        self.model = model
        self.amplitude, self.frequency = param(amplitude), param(frequency)
        check_param("amplitude", self.amplitude, lambda v: v >= 0, ">= 0")
        check_param("frequency", self.frequency, lambda v: v > 0, "> 0 (rad per time unit)")
        self.component = int(component) % model.dim

    @property
    def aux_names(self):  # type: ignore[override]
        return self.model.aux_names

    def drift(self, t, y, args=None):
        f = self.model.drift(t, y, args)
        return f.at[self.component].add(self.amplitude * jnp.cos(self.frequency * t))

    @property
    def diffusion_matrix(self):
        return self.model.diffusion_matrix

    @property
    def oscillator(self):
        return self.model.oscillator

    def initial_state(self, key, y0):
        return self.model.initial_state(key, y0)

    def rate_bound(self):
        return self.model.rate_bound()


class PhaseLocking(eqx.Module):
    """Phase of a forced noisy oscillator relative to the same forced oscillator without noise.

    Attributes:
        ts: sample times after the transient.
        deviation: ``(P, T)`` unwrapped phase difference noisy - noise-free (rad), same start.
        bound: the 95th percentile of ``|deviation|`` over paths and times (rad).
        max_deviation: the largest ``|deviation|`` (rad).
        slips: number of paths whose deviation ever exceeded pi (a phase slip: unlocked).
        detuning_drift: drift of the noise-free phase relative to the forcing (rad per time
            unit; ~0 when the deterministic oscillator is locked 1:1).
    """

    ts: Array
    deviation: Array
    bound: float
    max_deviation: float
    slips: int
    detuning_drift: float


def phase_locking(
    model: HarmonicForcing,
    cycle: LimitCycle,
    t1: float,
    *,
    key: PRNGKeyArray,
    num_paths: int = 32,
    dt: float = 0.005,
    transient: float = 100.0,
    save_every: int = 100,
    devices=None,
) -> PhaseLocking:
    """Phase deviation of a forced noisy oscillator from its noise-free twin (phase from the
    autonomous ``cycle`` via `jaxphase.phase_estimate`, a good proxy for weak forcing). Both
    start at ``cycle.y0`` at ``t = 0``; statistics use ``t >= transient``. ``devices="all"``
    shards the noisy paths across devices (equal to the one-device result to round-off)."""
    clean = eqx.tree_at(lambda m: m.model, model, _silent(model.model))
    noisy = simulate_sde(
        model,
        t1,
        key=key,
        num_paths=num_paths,
        dt=dt,
        save_every=save_every,
        y0=cycle.y0,
        devices=devices,
    )
    ref = simulate_sde(clean, t1, key=key, num_paths=1, dt=dt, save_every=save_every, y0=cycle.y0)
    ts = np.asarray(noisy.ts)

    def unwrapped(ys):
        P, T, _ = ys.shape
        th, _ = jax.jit(phase_estimate)(cycle, ys.reshape(P * T, -1)[:, : model.dim])
        return np.unwrap(np.mod(np.asarray(th).reshape(P, T), 2 * np.pi), axis=1)

    th, th0 = unwrapped(noisy.ys), unwrapped(ref.ys)
    keep = ts >= transient
    dev = (th - th0)[:, keep]
    dev = dev - np.round(dev[:, :1] / (2 * np.pi)) * 2 * np.pi  # same branch at the start
    lag0 = th0[0, keep] - float(model.frequency) * ts[keep]
    drift = float(np.polyfit(ts[keep], lag0, 1)[0])
    a = np.abs(dev)
    return PhaseLocking(
        ts=jnp.asarray(ts[keep]),
        deviation=jnp.asarray(dev),
        bound=float(np.quantile(a, 0.95)),
        max_deviation=float(a.max()),
        slips=int(np.sum(a.max(1) > np.pi)),
        detuning_drift=drift,
    )


def _silent(model):
    """The same noise model with its noise matrix zeroed (the noise-free twin)."""
    return _ZeroNoise(model)


class _ZeroNoise(AbstractNoisyOscillator):
    model: AbstractNoisyOscillator

    @property
    def aux_names(self):  # type: ignore[override]
        return self.model.aux_names

    def drift(self, t, y, args=None):
        return self.model.drift(t, y, args)

    @property
    def diffusion_matrix(self):
        return jnp.zeros_like(self.model.diffusion_matrix)

    @property
    def oscillator(self):
        return self.model.oscillator

    def initial_state(self, key, y0):
        # the auxiliary processes start at their mean: noise-free
        y = self.model.initial_state(key, y0)
        return y.at[self.model.dim :].set(0.0)

    def rate_bound(self):
        return self.model.rate_bound()
