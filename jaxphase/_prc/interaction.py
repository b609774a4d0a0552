"""Weak coupling: the interaction function H and the phase-locked states of two oscillators."""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, PyTree

from .._cycle.result import LimitCycle
from .._hostchecks import no_host_checks
from .._interp import TWO_PI
from .._models.base import AbstractOscillator, check_param, param
from .base import PRC


class AbstractCoupling(eqx.Module):
    """The coupling term ``G(x_self, x_other)`` of ``dx_1/dt = F(x_1) + eps G(x_1, x_2)``."""

    @abc.abstractmethod
    def __call__(
        self, x_self: Float[Array, " n"], x_other: Float[Array, " n"]
    ) -> Float[Array, " n"]:
        raise NotImplementedError


class DiffusiveCoupling(AbstractCoupling):
    """``G(x_1, x_2) = C (x_2 - x_1)``; ``matrix=None`` is the identity (every state coupled).

    Example: coupling through the first state only of a 2-state model:
    ``DiffusiveCoupling(jnp.array([[1.0, 0.0], [0.0, 0.0]]))``.
    """

    matrix: Float[Array, "n n"] | None = eqx.field(
        default=None, converter=lambda m: None if m is None else jnp.asarray(m, dtype=float)
    )

    def __call__(self, x_self, x_other):
        d = x_other - x_self
        return d if self.matrix is None else self.matrix @ d


class FunctionCoupling(AbstractCoupling):
    """Any coupling function ``fn(x_self, x_other) -> (n,)``."""

    fn: object = eqx.field(static=True)

    def __call__(self, x_self, x_other):
        return jnp.asarray(self.fn(x_self, x_other), dtype=float)


class CoupledPair(AbstractOscillator):
    """Two identical oscillators, ``x_i' = F(x_i) + epsilon G(x_i, x_j)``: state ``(x_1, x_2)``.

    For checking phase-reduction predictions by direct simulation (`jaxphase.simulate`).
    """

    model: AbstractOscillator
    coupling: AbstractCoupling
    epsilon: Float[Array, ""] = eqx.field(converter=param, default=0.01)

    def __check_init__(self):
        check_param("epsilon", self.epsilon, lambda v: True, "finite")

    @property
    def state_names(self) -> tuple[str, ...]:  # type: ignore[override]
        names = self.model.state_names
        return tuple(f"{s}_1" for s in names) + tuple(f"{s}_2" for s in names)

    def vector_field(self, t, y, args=None):
        n = self.model.n
        x1, x2 = y[:n], y[n:]
        f1 = self.model.vector_field(t, x1, args) + self.epsilon * self.coupling(x1, x2)
        f2 = self.model.vector_field(t, x2, args) + self.epsilon * self.coupling(x2, x1)
        return jnp.concatenate([f1, f2])

    @property
    def default_y0(self):
        return jnp.concatenate([self.model.default_y0, self.model.default_y0 + 0.1])

    @property
    def period_hint(self):
        return self.model.period_hint


class PhaseLocking(eqx.Module):
    """Phase-locked states ``phi* = theta_2 - theta_1`` (radians in [0, 2 pi)) of a weakly coupled
    pair: zeros of ``D(phi) = H(-phi) - H(phi)``, with ``d phi/dt = epsilon D(phi)``.

    Attributes:
        phi: the locked phase differences.
        slope: ``D'(phi*)``; the locked state relaxes like ``exp(epsilon D'(phi*) t)``.
        stable: ``epsilon D'(phi*) < 0``, for the ``epsilon`` given (default positive coupling).
    """

    phi: Float[Array, " K"]
    slope: Float[Array, " K"]
    stable: Array


class InteractionFunction(eqx.Module):
    """The averaged interaction ``H(psi) = (1/2 pi) int_0^{2 pi} Z(theta) . G(gamma(theta),
    gamma(theta + psi)) d theta`` of two identical oscillators (Kuramoto 1984; Ermentrout &
    Terman 2010, Ch. 8), in rad per time unit per unit coupling strength:
    ``d theta_1/dt = omega + epsilon H(theta_2 - theta_1)``.

    Attributes:
        psi: the grid of phase differences ``2 pi k / M`` (radians).
        H: ``H(psi)`` on the grid.
    """

    psi: Float[Array, " M"]
    H: Float[Array, " M"]

    def _coefficients(self):
        return jnp.fft.rfft(self.H) / self.H.shape[0]

    def evaluate(self, psi: Float[ArrayLike, " *batch"], derivative: bool = False) -> Array:
        """``H(psi)`` (or ``H'(psi)``) at any phase difference, by its Fourier series (the
        trapezoid-rule coefficients, spectrally accurate for smooth cycles)."""
        psi = jnp.asarray(psi, dtype=float)
        c = self._coefficients()
        m = self.H.shape[0]
        k = jnp.arange(c.shape[0])
        w = jnp.where((k == 0) | ((m % 2 == 0) & (k == m // 2)), 1.0, 2.0)
        e = jnp.exp(1j * psi[..., None] * k)
        if derivative:
            return jnp.real(jnp.sum(w * c * 1j * k * e, axis=-1))
        return jnp.real(jnp.sum(w * c * e, axis=-1))

    def phase_difference_rate(self, phi: Float[ArrayLike, " *batch"]) -> Array:
        """``D(phi) = H(-phi) - H(phi)``: ``d phi/dt = epsilon D(phi)`` for ``phi = theta_2 -
        theta_1``."""
        phi = jnp.asarray(phi, dtype=float)
        return self.evaluate(-phi) - self.evaluate(phi)

    def locked_states(self, epsilon: float = 1.0, grid: int = 4096) -> PhaseLocking:
        """The zeros of ``D`` (sign changes on a fine grid, refined by Newton on the Fourier
        series) and their stability for coupling strength ``epsilon``."""

        def d(x):
            return np.asarray(self.phase_difference_rate(x))

        def dp(x):
            x = jnp.asarray(x)
            return np.asarray(-self.evaluate(-x, True) - self.evaluate(x, True))

        # Half-step offsets keep the grid off 0 and pi, where D vanishes by symmetry.
        x = (np.arange(grid) + 0.5) * (2 * np.pi / grid)
        v = d(x)
        v1 = np.roll(v, -1)
        idx = np.nonzero(np.sign(v) != np.sign(v1))[0]
        roots = x[idx] - v[idx] * ((2 * np.pi / grid) / (v1[idx] - v[idx]))
        for _ in range(8):
            roots = roots - d(roots) / dp(roots)
        roots = np.mod(roots, 2 * np.pi)
        roots = np.where(roots > 2 * np.pi - 1e-9, 0.0, roots)
        roots = np.unique(np.round(roots, 10))
        slope = dp(roots)
        return PhaseLocking(
            phi=jnp.asarray(roots),
            slope=jnp.asarray(slope),
            stable=jnp.asarray(epsilon * slope < 0),
        )


def interaction_function(
    model: AbstractOscillator,
    cycle: LimitCycle,
    prc: PRC | None = None,
    *,
    coupling: AbstractCoupling | None = None,
    num_points: int = 256,
    args: PyTree = None,
) -> InteractionFunction:
    """The interaction function ``H`` of two weakly coupled identical copies of ``model``.

    Phase reduction (Malkin's theorem): for ``x_i' = F(x_i) + epsilon G(x_i, x_j)`` with small
    ``epsilon`` the phases obey ``theta_i' = omega + epsilon H(theta_j - theta_i)`` with
    ``H(psi) = <Z(theta) . G(gamma(theta), gamma(theta + psi))>_theta``, and the phase difference
    ``phi = theta_2 - theta_1`` obeys ``phi' = epsilon (H(-phi) - H(phi))``. Its zeros
    (`InteractionFunction.locked_states`) are the phase-locked states, stable where the slope is
    negative. Accuracy O(epsilon) in the phase difference (first-order averaging).

    Arguments:
        model, cycle: the oscillator and its `LimitCycle`.
        prc: the infinitesimal PRC to use (default `phase_response(model, cycle,
            num_points=num_points)`, adjoint method); its grid is the quadrature grid.
        coupling: an `AbstractCoupling` (default `DiffusiveCoupling()`, ``G = x_other - x_self``).

    Example:
        >>> H = jp.interaction_function(model, cycle)
        >>> H.locked_states(epsilon=0.05).phi   # 0 (in-phase) and pi (anti-phase), with stability
    """
    from .response import phase_response

    coupling = DiffusiveCoupling() if coupling is None else coupling
    if not isinstance(coupling, AbstractCoupling):
        if callable(coupling):
            coupling = FunctionCoupling(coupling)
        else:
            raise ValueError(f"coupling must be an AbstractCoupling or callable, got {coupling!r}")
    if prc is None:
        prc = phase_response(model, cycle, num_points=num_points, args=args)
    return _interaction(cycle, prc, coupling)


@eqx.filter_jit
@no_host_checks
def _interaction(cycle, prc, coupling):
    theta = prc.theta
    m = theta.shape[0]
    gam = cycle.state(theta)
    # H(psi_k) = mean_j Z_j . G(gamma_j, gamma_{j+k}): psi is on the same grid, so a roll.
    shifted = jax.vmap(lambda k: jnp.roll(gam, -k, axis=0))(jnp.arange(m))  # (k, j, n)
    G = jax.vmap(jax.vmap(coupling, in_axes=(0, 0)), in_axes=(None, 0))(gam, shifted)
    H = jnp.mean(jnp.sum(prc.Z[None] * G, axis=-1), axis=1)
    return InteractionFunction(psi=theta, H=H)


def pair_phase_difference(cycle: LimitCycle, ys: Float[ArrayLike, "*batch two_n"]) -> Array:
    """``theta_2 - theta_1`` in [0, 2 pi) of states ``(x_1, x_2)`` of a `CoupledPair` near the
    cycle, by the linear-isochron phase estimate of each half (error O(distance^2))."""
    from .._phase import phase_estimate

    ys = jnp.asarray(ys, dtype=float)
    n = cycle.states.shape[1]
    flat = ys.reshape(-1, 2 * n)
    t1, _ = phase_estimate(cycle, flat[:, :n])
    t2, _ = phase_estimate(cycle, flat[:, n:])
    return jnp.mod(t2 - t1, TWO_PI).reshape(ys.shape[:-1])
