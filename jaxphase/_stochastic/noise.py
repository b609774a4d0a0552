"""Noise models: additive-noise SDEs built on the deterministic oscillators.

Every noisy model is an SDE with *additive* noise on an extended state ``y`` (the oscillator's
state, followed by any auxiliary noise processes such as an Ornstein–Uhlenbeck forcing):

    dy = drift(t, y, args) dt + B dW(t),      B = ``diffusion_matrix``, shape (n_ext, m),

with ``W`` an ``m``-dimensional standard Wiener process (``E dW dW^T = I dt``). Because ``B`` is
constant, Itô and Stratonovich readings agree, and the additive-noise schemes of
``jaxphase._stochastic.schemes`` (SRA1: strong order 1.5, weak order 2) apply.
"""

from __future__ import annotations

import abc
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, PRNGKeyArray, PyTree

from .._models.base import AbstractOscillator, check_param, param
from .._models.stuart_landau import StuartLandau
from .._models.van_der_pol import VanDerPol

#: How the ``sigma`` of an Ornstein–Uhlenbeck process ``d lam = theta (alpha - lam) dt + s dW``
#: is read (the paper calls sigma a "variance" without saying of what):
#:
#: - ``"amplitude"`` (default, the standard SDE reading): ``s = sigma``; the stationary variance
#:   of ``lam`` is ``sigma**2 / (2 theta)``.
#: - ``"increment-variance"``: sigma is the variance rate of the white noise, ``s = sqrt(sigma)``.
#: - ``"stationary-variance"``: sigma is the stationary variance of ``lam``,
#:   ``s = sqrt(2 theta sigma)``.
OU_CONVENTIONS = ("amplitude", "increment-variance", "stationary-variance")


def _ou_amplitude(sigma, theta, convention: str):
    if convention == "amplitude":
        return sigma
    if convention == "increment-variance":
        return jnp.sqrt(sigma)
    if convention == "stationary-variance":
        return jnp.sqrt(2 * theta * sigma)
    raise ValueError(f"convention must be one of {OU_CONVENTIONS}, got {convention!r}")


class AbstractNoisyOscillator(eqx.Module):
    """An oscillator driven by additive noise: ``dy = drift dt + diffusion_matrix dW``.

    The first ``dim = oscillator.n`` components of the extended state are the oscillator's own state
    (what sections, phases and plots see); any further components are auxiliary noise processes.

    Subclasses define ``drift``, ``diffusion_matrix``, ``oscillator`` (the noise-free model, whose
    limit cycle is the reference), ``aux_names`` and ``initial_state``. A model whose noise
    depends on the state (``dy = f dt + G(t, y) dW``, read as Itô) also defines ``diffusion``
    and ``additive = False`` (`jaxphase.load_ode` of a file with ``wiener`` noise does).
    """

    aux_names: ClassVar[tuple[str, ...]] = ()

    @abc.abstractmethod
    def drift(self, t, y: Float[Array, " n_ext"], args: PyTree = None) -> Float[Array, " n_ext"]:
        """The drift of the extended state."""

    @property
    @abc.abstractmethod
    def diffusion_matrix(self) -> Float[Array, "n_ext m"]:
        """The constant noise matrix ``B`` (additive noise)."""

    @property
    @abc.abstractmethod
    def oscillator(self) -> AbstractOscillator:
        """The deterministic oscillator (the noise switched off)."""

    def initial_state(
        self, key: PRNGKeyArray, y0: Float[ArrayLike, " n"]
    ) -> Float[Array, " n_ext"]:
        """Extend an oscillator state ``y0`` with auxiliary processes drawn from their stationary
        law."""
        return jnp.asarray(y0, dtype=float)

    @property
    def additive(self) -> bool:
        """Whether the noise matrix is constant (additive noise, the default). A model with
        state-dependent noise ``dy = f dt + G(t, y) dW`` (Itô; an .ode file whose ``wiener``
        enters as ``g(x) w``) returns False and defines `diffusion`; the additive-noise
        schemes (`SRA1Scheme`) refuse it, `EulerMaruyamaScheme` integrates it (Itô)."""
        return True

    def diffusion(
        self, t, y: Float[Array, " n_ext"], args: PyTree = None
    ) -> Float[Array, "n_ext m"]:
        """The noise matrix ``G(t, y)`` (shape ``(n_ext, m)``): ``diffusion_matrix`` for
        additive noise; state-dependent models override it."""
        return self.diffusion_matrix

    @property
    def dim(self) -> int:
        """The oscillator's state dimension (the observed part of the extended state)."""
        return self.oscillator.n

    @property
    def n_ext(self) -> int:
        return self.dim + len(self.aux_names)

    @property
    def noise_dim(self) -> int:
        return self.diffusion_matrix.shape[1]

    @property
    def state_names(self) -> tuple[str, ...]:
        return tuple(self.oscillator.state_names) + tuple(self.aux_names)

    @property
    def period_hint(self):
        return self.oscillator.period_hint

    @property
    def default_y0(self):
        return self.oscillator.default_y0

    def rate_bound(self) -> Float[Array, ""]:
        """Largest relaxation rate of the auxiliary processes (1 / time unit), used to reject
        steps ``dt`` too large to resolve them."""
        return jnp.zeros(())


class WhiteNoise(AbstractNoisyOscillator):
    r"""Additive white noise on the state of any oscillator: $dy = F(y)\,dt + \sqrt{2D}\,dW$.

    Convention: ``D`` is the diffusion coefficient,
    ``<xi_i(t) xi_j(s)> = 2 D_i delta_ij delta(t - s)``.
    If you think of the noise as ``sigma dW`` instead, use ``WhiteNoise.from_amplitude(model,
    sigma)`` (``D = sigma**2 / 2``).

    Arguments:
        model: any [`jaxphase.AbstractOscillator`][] (built-in or your own).
        D: the noise intensity, ``>= 0``: a scalar or one value per noisy component.
        components: indices of the state components that receive noise (default: all), e.g.
            ``(1,)`` for noise on the velocity of a mechanical oscillator.

    Example:
        >>> noisy = jp.WhiteNoise(jp.StuartLandau(omega=2.0), D=0.05)
        >>> noisy.diffusion_matrix.shape    # (2, 2)
    """

    model: AbstractOscillator
    D: Float[Array, " k"]
    components: tuple[int, ...] = eqx.field(static=True)

    def __init__(self, model: AbstractOscillator, D: ArrayLike = 0.01, *, components=None):
        if not isinstance(model, AbstractOscillator):
            raise ValueError(f"model must be an AbstractOscillator, got {type(model).__name__}")
        comps = tuple(range(model.n)) if components is None else tuple(int(c) for c in components)
        if len(comps) == 0 or any(c < 0 or c >= model.n for c in comps):
            raise ValueError(f"components must be indices in [0, {model.n}), got {components}")
        D = jnp.broadcast_to(param(D), (len(comps),))
        check_param("D", D, lambda v: v >= 0, ">= 0 (a noise intensity)")
        self.model, self.D, self.components = model, D, comps

    @classmethod
    def from_amplitude(cls, model, sigma: ArrayLike, *, components=None) -> WhiteNoise:
        """The same noise written as ``sigma dW`` (``D = sigma**2 / 2``)."""
        sigma = param(sigma)
        check_param("sigma", sigma, lambda v: v >= 0, ">= 0 (a noise amplitude)")
        return cls(model, sigma**2 / 2, components=components)

    def drift(self, t, y, args=None):
        return self.model.vector_field(t, y, args)

    @property
    def diffusion_matrix(self):
        B = np.zeros((self.model.n, len(self.components)))
        B[list(self.components), list(range(len(self.components)))] = 1.0
        return jnp.asarray(B) * jnp.sqrt(2 * self.D)[None, :]

    @property
    def oscillator(self):
        return self.model


class OUNoise(AbstractNoisyOscillator):
    r"""Coloured (Ornstein–Uhlenbeck) forcing ``gain * lam(t)`` added to one state component of
    any oscillator: $\dot y_k = F_k(y) + g\,\lambda$,
    $d\lambda = \theta(\alpha - \lambda)dt + s\,dW$.

    The extended state is ``(y, lam)``. ``lam(0)`` is drawn from the stationary law
    ``N(alpha, s**2 / (2 theta))`` by ``initial_state``; the correlation time is ``1 / theta``.

    Arguments:
        model: any [`jaxphase.AbstractOscillator`][].
        gain: the noise gain ``g`` (the paper's intensity ``n``), ``>= 0``.
        theta: the mean-reversion rate (1 / time unit), ``> 0``.
        sigma: the OU noise parameter, ``>= 0``, read according to ``convention``
            (see ``OU_CONVENTIONS``: ``"amplitude"`` by default, i.e. ``s = sigma``).
        alpha: the OU mean. With ``alpha != 0`` the noise has a constant part ``g alpha``, so the
            noise-free reference ``oscillator`` is not the model's own cycle; keep 0 unless you
            mean it.
        component: which state component receives the forcing (default: the last one, e.g. the
            velocity equation of a second-order oscillator).
    """

    model: AbstractOscillator
    gain: Float[Array, ""]
    theta: Float[Array, ""]
    sigma: Float[Array, ""]
    alpha: Float[Array, ""]
    component: int = eqx.field(static=True)
    convention: str = eqx.field(static=True)
    aux_names: ClassVar[tuple[str, ...]] = ("lambda",)

    def __init__(
        self,
        model,
        gain=0.3,
        theta=0.1,
        sigma=0.6,
        alpha=0.0,
        *,
        component=-1,
        convention="amplitude",
    ):
        if not isinstance(model, AbstractOscillator):
            raise ValueError(f"model must be an AbstractOscillator, got {type(model).__name__}")
        if convention not in OU_CONVENTIONS:
            raise ValueError(f"convention must be one of {OU_CONVENTIONS}, got {convention!r}")
        comp = int(component) % model.n
        self.model, self.component, self.convention = model, comp, convention
        self.gain, self.theta, self.sigma, self.alpha = map(param, (gain, theta, sigma, alpha))
        check_param("gain", self.gain, lambda v: v >= 0, ">= 0 (a noise intensity)")
        check_param("theta", self.theta, lambda v: v > 0, "> 0 (a mean-reversion rate)")
        check_param("sigma", self.sigma, lambda v: v >= 0, ">= 0")
        check_param("alpha", self.alpha, lambda v: True, "finite")

    @property
    def ou_amplitude(self):
        """``s``, the factor of ``dW`` in the OU equation."""
        return _ou_amplitude(self.sigma, self.theta, self.convention)

    @property
    def stationary_std(self):
        return self.ou_amplitude / jnp.sqrt(2 * self.theta)

    def drift(self, t, y, args=None):
        f = self.model.vector_field(t, y[:-1], args)
        f = f.at[self.component].add(self.gain * y[-1])
        return jnp.concatenate([f, (self.theta * (self.alpha - y[-1]))[None]])

    @property
    def diffusion_matrix(self):
        return jnp.zeros((self.model.n + 1, 1)).at[-1, 0].set(self.ou_amplitude)

    @property
    def oscillator(self):
        return self.model

    def initial_state(self, key, y0):
        lam = self.alpha + self.stationary_std * jax.random.normal(key, ())
        return jnp.concatenate([jnp.asarray(y0, dtype=float), lam[None]])

    def rate_bound(self):
        return self.theta


class NoisyVanDerPol(AbstractNoisyOscillator):
    r"""The paper's noisy Van der Pol oscillator (its Eq. 4):

    $\ddot x = \mu(1 - x^2)\dot x - x + n\,\lambda(t)$,
    $d\lambda = \theta(\alpha - \lambda)\,dt + s\,dW$.

    Extended state ``(x, v, lambda)`` with ``v = dx/dt``. Defaults are the paper's: ``n = 0.3``,
    ``mu = 1``, ``alpha = 0``, ``sigma = 0.6``, ``theta = 0.1`` (the paper's "mean reversion
    speed", which it also calls xi). ``lambda(0)`` is drawn from its stationary law by
    ``initial_state``. With ``convention="amplitude"`` (default) ``s = sigma``, so ``lambda`` has
    stationary standard deviation ``0.6 / sqrt(0.2) = 1.342`` and correlation time 10, longer than
    the period 6.663: slow, strongly coloured noise. The paper calls sigma a "variance"; pass
    ``convention="increment-variance"`` (``s = sqrt(sigma)``) or ``"stationary-variance"``
    (``Var lambda = sigma``) for the other readings.

    Arguments:
        mu: Van der Pol damping, ``> 0``.
        n: the noise intensity (gain of ``lambda``), ``>= 0``.
        alpha: OU mean (the reference cycle is the ``alpha = 0`` one; see `OUNoise`).
        sigma: OU noise parameter, ``>= 0``.
        theta: OU mean-reversion rate, ``> 0`` (1 / time unit).

    Example:
        >>> model = jp.NoisyVanDerPol()            # the paper's parameters
        >>> float(model.stationary_std)            # 1.3416...
    """

    mu: Float[Array, ""] = eqx.field(converter=param, default=1.0)
    n: Float[Array, ""] = eqx.field(converter=param, default=0.3)
    alpha: Float[Array, ""] = eqx.field(converter=param, default=0.0)
    sigma: Float[Array, ""] = eqx.field(converter=param, default=0.6)
    theta: Float[Array, ""] = eqx.field(converter=param, default=0.1)
    convention: str = eqx.field(static=True, default="amplitude")
    aux_names: ClassVar[tuple[str, ...]] = ("lambda",)

    def __check_init__(self):
        check_param("mu", self.mu, lambda v: v > 0, "> 0 for a Van der Pol limit cycle")
        check_param("n", self.n, lambda v: v >= 0, ">= 0 (a noise intensity)")
        check_param("sigma", self.sigma, lambda v: v >= 0, ">= 0")
        check_param("theta", self.theta, lambda v: v > 0, "> 0 (a mean-reversion rate)")
        check_param("alpha", self.alpha, lambda v: True, "finite")
        if self.convention not in OU_CONVENTIONS:
            raise ValueError(f"convention must be one of {OU_CONVENTIONS}, got {self.convention!r}")

    @property
    def ou_amplitude(self):
        return _ou_amplitude(self.sigma, self.theta, self.convention)

    @property
    def stationary_std(self):
        return self.ou_amplitude / jnp.sqrt(2 * self.theta)

    def drift(self, t, y, args=None):
        x, v, lam = y[0], y[1], y[2]
        return jnp.stack(
            [v, self.mu * (1 - x**2) * v - x + self.n * lam, self.theta * (self.alpha - lam)]
        )

    @property
    def diffusion_matrix(self):
        return jnp.zeros((3, 1)).at[2, 0].set(self.ou_amplitude)

    @property
    def oscillator(self):
        return VanDerPol(mu=self.mu)

    @property
    def state_names(self):
        return ("x", "v", "lambda")

    def initial_state(self, key, y0):
        lam = self.alpha + self.stationary_std * jax.random.normal(key, ())
        return jnp.concatenate([jnp.asarray(y0, dtype=float), lam[None]])

    def rate_bound(self):
        return self.theta


def noisy_stuart_landau(omega=1.0, c=0.0, D=0.05) -> WhiteNoise:
    """The isotropic noisy Stuart–Landau oscillator, ``dz = f(z) dt + sqrt(2 D) (dW1 + i dW2)``:
    the analytic test case for mean periods and mean-return-time isophases (see
    ``jaxphase._stochastic.stuart_landau``)."""
    return WhiteNoise(StuartLandau(omega=omega, c=c), D)


#: Noisy models by command-line name (a registry of their own: they are not
#: ``AbstractOscillator`` s, so the deterministic commands must not see them).
NOISY_MODELS = {
    "noisy-van-der-pol": NoisyVanDerPol,
    "noisy-stuart-landau": noisy_stuart_landau,
}
