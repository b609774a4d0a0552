"""Finite-amplitude phase response: the asymptotic phase after an arbitrary perturbation map."""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int, PyTree

from .._cycle.result import LimitCycle
from .._hostchecks import no_host_checks
from .._interp import TWO_PI
from .._models.base import AbstractOscillator
from .._phase import asymptotic_phase
from .._status import PhaseStatus


class AbstractPerturbation(eqx.Module):
    """An instantaneous perturbation ``y -> P(y, a)`` of amplitude ``a``.

    Subclasses implement ``__call__(y, amplitude)`` for one state ``y`` of shape ``(n,)``. Any
    plain callable with that signature is accepted by `finite_phase_response` too.
    """

    @abc.abstractmethod
    def __call__(self, y: Float[Array, " n"], amplitude: Float[Array, ""]) -> Float[Array, " n"]:
        raise NotImplementedError

    def identity_amplitude(self) -> float:
        """The amplitude that leaves the state unchanged (0 for a kick, 1 for a scaling)."""
        return 0.0


class Kick(AbstractPerturbation):
    """``y -> y + a d``: a kick of size ``a`` along ``direction`` (a state index or a vector)."""

    direction: Float[Array, " n"] | int = eqx.field(
        converter=lambda d: d if isinstance(d, int) else jnp.asarray(d, dtype=float)
    )

    def __call__(self, y, amplitude):
        if isinstance(self.direction, int):
            return y.at[self.direction].add(amplitude)
        return y + amplitude * self.direction


class Scale(AbstractPerturbation):
    """``y_i -> a y_i`` (state ``index``; ``None`` scales the whole state): the paper's reset
    ``x(t) -> eta x(t)`` (Fig. 3 with eta = 0.9, Fig. 11 with eta in [0.6, 1.07])."""

    index: int | None = eqx.field(static=True, default=0)

    def __call__(self, y, amplitude):
        if self.index is None:
            return amplitude * y
        return y.at[self.index].multiply(amplitude)

    def identity_amplitude(self) -> float:
        return 1.0


class FinitePRC(eqx.Module):
    """Phase responses to finite perturbations, on a grid of phases x amplitudes.

    Attributes:
        theta: the cycle phases at which the perturbation was applied (radians, zero at
            ``cycle.y0``), shape ``(P,)``.
        amplitude: the perturbation amplitudes, shape ``(A,)``.
        phase: the new asymptotic phase of each perturbed state, radians in [0, 2 pi), shape
            ``(P, A)``; NaN where ``status`` is not ``PhaseStatus.CONVERGED``.
        shift: ``phase - theta`` wrapped to [-pi, pi): the phase advance caused by the
            perturbation (positive = advanced). The paper's relative period change of the cycle
            containing the perturbation is ``-shift / (2 pi)`` once transients have died out.
        status: a `PhaseStatus` code per (phase, amplitude) (e.g. a perturbation onto the
            phaseless set gives ``EQUILIBRIUM``, one out of the basin ``DIVERGED``).
        states: the perturbed states, shape ``(P, A, n)``.
    """

    theta: Float[Array, " P"]
    amplitude: Float[Array, " A"]
    phase: Float[Array, "P A"]
    shift: Float[Array, "P A"]
    status: Int[Array, "P A"]
    states: Float[Array, "P A n"]

    def summary(self) -> dict[str, int]:
        return PhaseStatus.summary(self.status)

    def phase_at(self, t: Float[ArrayLike, ""], t_kick: Float[ArrayLike, ""] = 0.0, *, omega):
        """The asymptotic phase of the oscillation at time ``t`` for a perturbation at time
        ``t_kick`` (as the paper's Fig. 11b, phase at t = 10 after a kick at t = 5):
        ``phase + omega (t - t_kick)`` mod 2 pi."""
        return jnp.mod(self.phase + omega * (jnp.asarray(t) - jnp.asarray(t_kick)), TWO_PI)


def finite_phase_response(
    model: AbstractOscillator,
    cycle: LimitCycle,
    perturbation,
    amplitudes: Float[ArrayLike, " A"],
    *,
    theta: Float[ArrayLike, " P"] | None = None,
    times: Float[ArrayLike, " P"] | None = None,
    num_points: int = 64,
    args: PyTree = None,
    **phase_kwargs,
) -> FinitePRC:
    """The phase response to finite perturbations ``y -> perturbation(y, a)`` applied on the cycle.

    For every phase ``theta_p`` and amplitude ``a_k`` the cycle point ``gamma(theta_p)`` is
    perturbed and its new asymptotic phase is computed by `asymptotic_phase` (the whole
    ``P x A`` grid in one batched integration, with a per-point status). No linearisation is
    made, so large perturbations (the paper's ``x -> eta x`` resets of Fig. 3 and Fig. 11, or
    kicks that cross many isochrons) are exact up to the phase tolerance; for small ``a`` the
    shift tends to ``a Z(theta) . d`` (the infinitesimal PRC).

    Arguments:
        model, cycle: the oscillator and its `LimitCycle`.
        perturbation: an `AbstractPerturbation` (`Kick`, `Scale`) or a callable
            ``(y, amplitude) -> y``.
        amplitudes: the amplitudes, shape ``(A,)``.
        theta: the phases (radians) at which to perturb; or
        times: the times after a phase-zero crossing (theta = omega t mod 2 pi); default: a
            uniform grid of ``num_points`` phases.
        phase_kwargs: passed to `asymptotic_phase` (``phase_tol``, ``max_periods``, ``rtol``,
            ``devices="all"`` to shard the ``P x A`` batch: equal to round-off).

    Returns:
        A `FinitePRC` with arrays of shape ``(P, A)``.

    Example:
        >>> model = jp.StuartLandau(c=0.5); cycle = jp.find_limit_cycle(model)
        >>> res = jp.finite_phase_response(model, cycle, jp.Kick([1.0, 0.0]), [0.1, 0.5],
        ...                                theta=[0.0, 1.0])
        >>> res.shift   # arg(e^{i theta} + a) - c ln|e^{i theta} + a| - theta
    """
    if not callable(perturbation):
        raise ValueError(f"perturbation must be callable (y, amplitude) -> y, got {perturbation!r}")
    if theta is not None and times is not None:
        raise ValueError("pass theta or times, not both")
    amps = jnp.atleast_1d(jnp.asarray(amplitudes, dtype=float))
    if amps.ndim != 1 or not np.all(np.isfinite(np.asarray(amps))):
        raise ValueError(f"amplitudes must be a finite 1-D array, got {np.asarray(amplitudes)}")
    if theta is None and times is None:
        if int(num_points) != num_points or num_points < 1:
            raise ValueError(f"num_points must be a positive integer, got {num_points}")
        th = jnp.arange(num_points) * (TWO_PI / num_points)
    elif times is not None:
        th = jnp.mod(cycle.omega * jnp.atleast_1d(jnp.asarray(times, dtype=float)), TWO_PI)
    else:
        th = jnp.mod(jnp.atleast_1d(jnp.asarray(theta, dtype=float)), TWO_PI)
    if th.ndim != 1:
        raise ValueError(f"theta/times must be 1-D, got shape {th.shape}")
    base = cycle.state(th)
    states = _perturb(perturbation, base, amps)
    res = asymptotic_phase(model, cycle, states, args=args, **phase_kwargs)
    shift = jnp.mod(res.phase - th[:, None] + jnp.pi, TWO_PI) - jnp.pi
    return FinitePRC(
        theta=th, amplitude=amps, phase=res.phase, shift=shift, status=res.status, states=states
    )


@eqx.filter_jit
@no_host_checks
def _perturb(perturbation, base, amps):
    per_amp = jax.vmap(perturbation, in_axes=(None, 0))
    return jax.vmap(per_amp, in_axes=(0, None))(base, amps)
