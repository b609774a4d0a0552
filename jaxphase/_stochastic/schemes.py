"""Fixed-step schemes for additive-noise SDEs, written for a whole ensemble at once.

A scheme advances the stacked ensemble ``y`` of shape ``(P, n_ext)`` by one step ``dt`` given the
Brownian increments ``dW`` (``(P, m)``, ``N(0, dt)``) and, for schemes that need it, the
space-time Lévy area ``H`` (``(P, m)``, ``N(0, dt / 12)``, independent of ``dW``): the same random
variables, with the same meaning, as ``diffrax.SpaceTimeLevyArea``. Writing the drift on the
whole stack inside ``lax.scan`` is ~3x faster than ``vmap(diffeqsolve)`` (DIFFRAX-NOTES); the
test suite checks both schemes step for step against diffrax's own solvers driven by the same
increments.
"""

from __future__ import annotations

import abc
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp


def _drift(model, t, y, args):
    return jax.vmap(model.drift, in_axes=(None, 0, None))(t, y, args)


def _noise(model, t, y, dW, args):
    """``G dW`` for the stacked ensemble: one matrix for additive noise, else ``G(t, y)`` per
    path (Itô: evaluated at the start of the step)."""
    if model.additive:
        return dW @ model.diffusion_matrix.T
    G = jax.vmap(model.diffusion, in_axes=(None, 0, None))(t, y, args)
    return jnp.einsum("pnm,pm->pn", G, dW)


def check_scheme(model, scheme) -> None:
    """``ValueError`` where ``scheme`` is for additive noise and ``model``'s is not."""
    if not isinstance(scheme, AbstractScheme):
        raise ValueError(f"scheme must be an AbstractScheme, got {type(scheme).__name__}")
    if scheme.additive_only and not model.additive:
        raise ValueError(
            f"{type(scheme).__name__} is a scheme for additive noise, and the noise of "
            f"{type(model).__name__} depends on the state (G(t, y) dW, Ito): pass "
            "scheme=jp.EulerMaruyamaScheme()"
        )


class AbstractScheme(eqx.Module):
    """A one-step scheme for ``dy = f(t, y) dt + B dW`` with constant ``B``."""

    #: Whether ``step`` uses the space-time Lévy area ``H``.
    uses_levy_area: ClassVar[bool]
    #: Whether the scheme needs a constant noise matrix (additive noise).
    additive_only: ClassVar[bool] = True
    #: Orders for additive noise (strong: pathwise error ~ dt**strong_order; weak: error of
    #: smooth expectations ~ dt**weak_order).
    strong_order: ClassVar[float]
    weak_order: ClassVar[float]

    @abc.abstractmethod
    def step(self, model, t, y, dt, dW, H, args):
        """Return ``y(t + dt)``."""


class EulerMaruyamaScheme(AbstractScheme):
    """Euler–Maruyama, ``y + f(t, y) dt + B dW``: one drift evaluation per step; for additive
    noise strong order 1.0 and weak order 1.0. It is biased at the paper's resolutions (mean
    return time of the noisy Van der Pol oscillator off by ~0.03 at dt = 0.005, DIFFRAX-NOTES);
    it is here as the peer of the numpy benchmark and as ``diffrax.Euler``'s twin. With
    state-dependent noise it is the Itô Euler–Maruyama ``y + f dt + G(t, y) dW`` (strong order
    0.5, weak order 1), what XPPAUT's ``euler`` runs for a ``wiener`` file."""

    uses_levy_area: ClassVar[bool] = False
    additive_only: ClassVar[bool] = False
    strong_order: ClassVar[float] = 1.0
    weak_order: ClassVar[float] = 1.0

    def step(self, model, t, y, dt, dW, H, args):
        return y + dt * _drift(model, t, y, args) + _noise(model, t, y, dW, args)


class SRA1Scheme(AbstractScheme):
    """Rößler's SRA1 for additive noise (SIAM J. Numer. Anal. 48, 922 (2010)), the tableau of
    ``diffrax.SRA1``: two drift evaluations per step, strong order 1.5, weak order 2. The default.
    """

    uses_levy_area: ClassVar[bool] = True
    strong_order: ClassVar[float] = 1.5
    weak_order: ClassVar[float] = 2.0

    def step(self, model, t, y, dt, dW, H, args):
        check_scheme(model, self)
        B = model.diffusion_matrix
        f1 = _drift(model, t, y, args)
        z2 = y + 0.75 * dt * f1 + (0.75 * dW + 1.5 * H) @ B.T
        f2 = _drift(model, t + 0.75 * dt, z2, args)
        return y + dt * (f1 / 3 + 2 * f2 / 3) + dW @ B.T
