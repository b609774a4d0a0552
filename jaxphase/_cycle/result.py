"""The result type of the smooth autonomous cycle: `LimitCycle`."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from .._interp import TWO_PI, hermite, host_hermite, on_host, periodic_slopes
from .._results import AbstractCycle
from .._status import CycleStatus

#: Largest ``normalisation_error`` of a cycle whose adjoint samples are served as its PRC.
PRC_NORM_TOL = 1e-6


class LimitCycle(AbstractCycle):
    """A stable limit cycle (or, with status UNSTABLE, an unstable one), sampled on a uniform
    phase grid.

    Phase ``theta`` is in radians in [0, 2 pi): ``theta = omega t`` along the cycle, with
    ``theta = 0`` at ``y0`` (the point chosen by the phase condition, by default the maximum of
    the first state component).

    Attributes:
        period: ``T``, in the model's time units.
        omega: ``2 pi / T`` (rad per time unit).
        y0: the state at phase zero, shape ``(n,)``.
        theta: the phase grid ``2 pi j / M``, ``j = 0..M-1`` (M = ``num_points``, default 8192).
        states: the cycle at ``theta``, shape ``(M, n)``.
        velocities: the vector field ``F`` at ``states`` (``d state / dt``), shape ``(M, n)``.
        Z: the infinitesimal PRC (gradient of the asymptotic phase) at ``theta``, shape ``(M, n)``,
            in rad per unit state, from the adjoint equation, normalised so ``Z . F = omega``.
        floquet_multipliers: all ``n`` multipliers, the trivial one (~1) first, the others by
            decreasing modulus; not differentiable. Multipliers below round-off of the monodromy
            (``|m| < 10 rtol |M|``) are not eigenvalues of it: in the plane the non-trivial one is
            always ``exp(divergence_integral)`` (Liouville, exact); in higher dimension a single
            unresolved one is recovered the same way (the product of all is
            ``exp(divergence_integral)``); where two or more are unresolved each holds the bound
            ``10 rtol |M|`` and ``floquet_resolved`` is False. Van der Pol at mu = 10:
            ``exp(-311.84)``, where the monodromy's eigenvalue is round-off (~1e-14).
        floquet_resolved: per multiplier, whether its value is resolved (False: an upper bound).
        floquet_log_multipliers: ``log`` of each multiplier (complex), exact where recovered from
            the trace, an upper bound of the real part where unresolved. It does not underflow
            where the multiplier does: Van der Pol at mu = 1000 has ``log m_2 = -2.887e6``.
        divergence_integral: ``int_0^T div F dt`` along the cycle, integrated with the samples
            (``= log det monodromy``).
        monodromy: the monodromy matrix ``d phi_T / d y0``.
        status: a `CycleStatus` code (0 = success). Only SUCCESS and UNSTABLE (a periodic
            orbit that repels) carry numbers: for every other status all fields but
            ``closure_error`` are NaN (and it too where no shooting ran: a first guess whose
            integration failed or that saw no oscillation).
        closure_error: ``max_i |phi_T(y0) - y0|_i / range_i`` after shooting, in units of each
            component's range on the orbit (at most 1e-6 for SUCCESS).
        normalisation_error: ``max |Z . F - omega| / omega`` of the adjoint solution before the
            pointwise renormalisation; above ``1e-6`` (`PRC_NORM_TOL`) ``prc()`` is NaN.
    """

    period: Float[Array, ""]
    y0: Float[Array, " n"]
    states: Float[Array, "M n"]
    velocities: Float[Array, "M n"]
    Z: Float[Array, "M n"]
    floquet_multipliers: Array
    monodromy: Float[Array, "n n"]
    status: Int[Array, ""]
    closure_error: Float[Array, ""]
    normalisation_error: Float[Array, ""]
    # None for cycles built elsewhere (forced and non-smooth cycles): then the multipliers are
    # the monodromy's eigenvalues as they are.
    floquet_log_multipliers: Array | None = None
    floquet_resolved: Array | None = None
    divergence_integral: Array | None = None
    status_enum = CycleStatus  # (a class variable: prints ``status=SUCCESS``)

    @property
    def omega(self) -> Float[Array, ""]:
        return TWO_PI / self.period

    @property
    def num_points(self) -> int:
        return self.states.shape[0]

    @property
    def theta(self) -> Float[Array, " M"]:
        return jnp.arange(self.num_points) * (TWO_PI / self.num_points)

    @property
    def floquet_exponents(self) -> Array:
        """``log(multiplier) / T`` (per time unit); the first is ~0. From
        ``floquet_log_multipliers`` where present (exact where recovered from the trace, an upper
        bound of the real part where ``floquet_resolved`` is False): Van der Pol at mu = 10 gives
        -16.35 (the log of the monodromy's round-off eigenvalue would say -1.70)."""
        if self.floquet_log_multipliers is not None:
            return self.floquet_log_multipliers / self.period
        return jnp.log(self.floquet_multipliers.astype(complex)) / self.period

    def state(self, theta: Float[ArrayLike, " *batch"]) -> Float[Array, "*batch n"]:
        """The cycle state at phase ``theta`` (radians, any real value, taken mod 2 pi).

        Fourth-order Hermite interpolation of the samples with exact slopes F / omega: error
        ~1e-14 with the default 8192 samples.
        """
        if on_host(theta, self.states, self.velocities, self.period):
            vel = np.asarray(self.velocities) / (TWO_PI / float(self.period))
            return host_hermite(self.states, vel, theta)
        theta = jnp.asarray(theta, dtype=float)
        return hermite(self.states, self.velocities / self.omega, theta)

    def prc(self, theta: Float[ArrayLike, " *batch"]) -> Float[Array, "*batch n"]:
        """The infinitesimal PRC ``Z(theta)`` (rad per unit state), by periodic cubic Hermite
        interpolation of the adjoint samples with fourth-order difference slopes (error
        O(h^4), h = 2 pi / num_points: ~1e-13 relative on 8192 smooth samples).

        NaN where the samples are not a PRC: ``normalisation_error > 1e-6`` (the adjoint
        solution before renormalisation misses ``Z . F = omega`` by more than that). That is a
        relaxation cycle whose jumps the uniform phase samples do not resolve (Van der Pol at
        mu = 100: 1.3e7; mu = 10: 9.5e-7) or a stiff smoothed switch (the belt's smoothed mode
        at eps <= 3e-4). The asymptotic phase does not depend on it. For the PRC of such a
        cycle use ``phase_response(model, cycle, method=AutodiffPRC())`` (a monodromy from each
        phase, no interpolant; Van der Pol at mu = 100 agrees with finite differences of the
        asymptotic phase to 1e-5 rad per unit state, max |Z| 5.8): the default `AdjointPRC`
        rides on the same samples and reports every phase NOT_NORMALISED (NaN).
        """
        bad = self.normalisation_error > PRC_NORM_TOL
        if on_host(theta, self.Z, bad):
            z = np.asarray(self.Z)
            out = host_hermite(z, periodic_slopes(z, xp=np), theta)
            return jnp.full_like(out, np.nan) if bool(bad) else out
        out = hermite(self.Z, periodic_slopes(self.Z), jnp.asarray(theta, dtype=float))
        return jnp.where(bad, jnp.nan, out)

    def shift(self, dtheta: float) -> LimitCycle:
        """The same cycle with phase zero moved to the current phase ``dtheta``."""
        theta = self.theta + dtheta
        states, vel = hermite(self.states, self.velocities / self.omega, theta, derivatives=1)
        return eqx.tree_at(
            lambda c: (c.y0, c.states, c.velocities, c.Z),
            self,
            (states[0], states, vel * self.omega, self.prc(theta)),
        )

    def __check_init__(self):
        if self.states.ndim != 2:
            raise ValueError(f"states must be (M, n), got shape {self.states.shape}")
