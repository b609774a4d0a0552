"""The infinitesimal PRC: the result type, the method interface and the entry point."""

from __future__ import annotations

import abc
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float, Int

from .._aot import exported_jit, small_model
from .._cycle.result import LimitCycle
from .._hostchecks import no_host_checks
from .._interp import TWO_PI, PhaseJumps, hermite, hermite_jumps, hermite_open
from .._results import AbstractResult
from .._sharding import shard_batch
from .._status import StatusEnum


class PRCStatus(StatusEnum):
    """Per-phase status of a PRC sample (integer codes, so they live inside compiled code).

    ====  ==================  ==================================================================
    code  name                meaning
    ====  ==================  ==================================================================
    0     SUCCESS             ``Z`` at this phase is valid
    2     NOT_NORMALISED      ``|Z . F - omega| / omega`` exceeded the method's ``norm_tol``
    3     NO_EVENT            direct method: no peak/section crossing where one was expected
    4     INACCURATE          direct method: the estimated error (``PRC.error_estimate``)
                              exceeds ``prc_rtol`` x max |Z|; ``Z`` is kept (the measured value)
    5     SOLVER_FAILED       the integrator failed (e.g. ``max_steps``); ``Z`` is NaN
    ====  ==================  ==================================================================

    ``SOLVER_FAILED`` is 5, as in every status enum (it was 1 before issue 29; code 1 is unused).
    """

    SUCCESS = 0
    NOT_NORMALISED = 2
    NO_EVENT = 3
    INACCURATE = 4
    SOLVER_FAILED = 5


class PRC(AbstractResult):
    """An infinitesimal phase response curve sampled on a uniform phase grid.

    Convention (paper Eq. 2): a weak perturbation ``p(t)`` of the state changes the phase as
    ``d theta / dt = omega + Z(theta) . p(t)``; a small instantaneous kick ``dy`` at phase
    ``theta`` advances the asymptotic phase by ``Z(theta) . dy`` (radians, positive = advance).
    ``Z`` is the gradient of the asymptotic phase on the cycle, so ``Z . F = omega``.

    Attributes:
        theta: the phases ``2 pi j / M`` (radians, zero at ``cycle.y0``), shape ``(M,)``.
        Z: the PRC at ``theta``, shape ``(M, n)``, in rad per unit of each state component.
        dZ: ``dZ / d theta``, the slopes of the Hermite interpolant in `PRC.evaluate`: the adjoint
            equation ``dZ/dt = -J^T Z`` evaluated on the samples (central differences for
            `DirectPRC`).
        omega: the cycle's angular frequency (rad per time unit).
        status: a `PRCStatus` code per phase.
        normalisation_error: ``max |Z . F - omega| / omega`` over the valid phases, as the method
            produced ``Z`` (before any renormalisation).
        method: the name of the method that produced it.
        error_estimate: per phase, the method's own estimate of ``max_i |Z_i - Z_i^true|`` (rad
            per unit state), where it makes one (`DirectPRC`); None otherwise.
        Z_end, dZ_end: ``Z`` and its slope at ``theta -> 2 pi`` from below, for a PRC that jumps
            at phase zero (a model with a reset: `ResetCycle.Z_minus`); `evaluate` then ends
            its last interval there instead of wrapping to ``Z[0]``. None for smooth cycles.
        jumps: for a PRC that jumps at interior phases (a hybrid cycle's events: the belt's
            release, slip reversals and landing), a `PhaseJumps` with the event phases and the
            one-sided values and slopes of ``Z`` there; `evaluate` then interpolates within each
            smooth arc only. None for smooth cycles.
    """

    theta: Float[Array, " M"]
    Z: Float[Array, "M n"]
    dZ: Float[Array, "M n"]
    omega: Float[Array, ""]
    status: Int[Array, " M"]
    normalisation_error: Float[Array, ""]
    method: str = eqx.field(static=True)
    error_estimate: Float[Array, " M"] | None = None
    Z_end: Float[Array, " n"] | None = None
    dZ_end: Float[Array, " n"] | None = None
    jumps: PhaseJumps | None = None
    status_enum = PRCStatus  # (a class variable: prints ``status={SUCCESS: 256}``)

    @property
    def num_points(self) -> int:
        return self.theta.shape[0]

    @property
    def ok(self) -> Array:
        return self.status == PRCStatus.SUCCESS

    def evaluate(self, theta: Float[ArrayLike, " *batch"]) -> Float[Array, "*batch n"]:
        """``Z`` at any phase (radians, taken mod 2 pi): periodic cubic Hermite interpolation
        with the adjoint-equation slopes, fourth order in the grid spacing (one-sided at phase
        zero where ``Z_end`` is set: a reset's jump). Where ``jumps`` is set (a hybrid cycle's
        events) the interpolant is piecewise: each grid interval that holds an event is split
        there and each side uses the one-sided value and slope of its own arc, so a jump is
        never smeared across an interval; at an event phase itself the value is the one just
        after the event (right-continuous, as at a reset's phase zero)."""
        if self.jumps is not None:
            return hermite_jumps(self.Z, self.dZ, self.jumps, theta)
        if self.Z_end is not None:
            return hermite_open(self.Z, self.Z_end, self.dZ, self.dZ_end, theta)
        return hermite(self.Z, self.dZ, jnp.asarray(theta, dtype=float))

    def summary(self) -> dict[str, int]:
        return PRCStatus.summary(self.status)


class AbstractPRCMethod(eqx.Module):
    """A way to compute the infinitesimal PRC at given cycle phases.

    Subclasses implement ``samples(model, cycle, theta, args) -> (Z, status, residual)`` with
    ``theta`` of shape ``(M,)``, returning ``Z`` of shape ``(M, n)``, a `PRCStatus` code per phase
    and ``max |Z . F - omega| / omega`` before any renormalisation. It runs under ``jit``.

    ``exact_slopes``: whether the samples are accurate enough for the interpolant's slopes to
    come from the adjoint equation (``dZ/dtheta = -J^T Z / omega``); otherwise (the O(amplitude)
    direct method, whose columns may be partial) periodic central differences are used.
    """

    exact_slopes: ClassVar[bool] = True
    #: Whether each phase is computed independently (so ``devices=`` can shard the phases).
    phase_parallel: ClassVar[bool] = True
    #: Whether the samples take little arithmetic once compiled (one trajectory, not every
    #: phase at once): the PRC's program of a small model then compiles with LLVM's passes off
    #: (`jaxphase._aot.QUICK_COMPILE`).
    brief: ClassVar[bool] = False

    @abc.abstractmethod
    def samples(self, model, cycle: LimitCycle, theta, args):
        raise NotImplementedError

    def resolve(self, model, cycle: LimitCycle) -> AbstractPRCMethod:
        """The method with any setting that depends on the concrete cycle fixed (before
        ``jit``; e.g. `DirectPRC`'s ``cycles="auto"``). Default: itself."""
        return self

    @property
    def name(self) -> str:
        return type(self).__name__


def prc_slopes(model, cycle: LimitCycle, theta, Z, args):
    """``dZ/dtheta = -J(gamma(theta))^T Z / omega``, the adjoint equation at the samples."""

    def one(th, z):
        y = cycle.state(th)
        _, vjp = jax.vjp(lambda yy: model.vector_field(0.0, yy, args), y)
        return -vjp(z)[0] / cycle.omega

    return jax.vmap(one)(theta, Z)


def normalisation_residual(model, cycle, theta, Z, ok, args):
    """``max |Z . F - omega| / omega`` over the phases where ``ok``."""
    F = jax.vmap(lambda th: model.vector_field(0.0, cycle.state(th), args))(theta)
    dots = jnp.sum(Z * F, axis=1)
    worst = jnp.max(jnp.where(ok, jnp.abs(dots - cycle.omega), 0.0)) / cycle.omega
    # No valid phase: nothing was checked, which is not a residual of 0.
    return jnp.where(jnp.any(ok), worst, jnp.nan), dots


def _adjoint_of_a_small_model(model, cycle, method, *args, **kwargs) -> bool:
    """`_phase_response`'s ``quick`` rule: a ``brief`` method (the adjoint's one trajectory, or
    the cycle's own samples) of a small model; the direct and autodiff methods integrate every
    phase at once, vectorised arithmetic that ran 3 times longer without LLVM's passes."""
    return bool(method.brief) and small_model(model)


@exported_jit(quick=_adjoint_of_a_small_model)
@no_host_checks
def _phase_response(model, cycle, method, num_points, args, place=None):
    theta = jnp.arange(num_points) * (TWO_PI / num_points)
    # Methods return (Z, status, residual) or, with their own error estimate, a fourth entry.
    if place is None:
        Z, status, residual, *err = method.samples(model, cycle, theta, args)
    else:

        def local(th, r):
            Z, status, residual, *err = r[2].samples(r[0], r[1], th, r[3])
            # The residual is a max over phases: spread each slice's over its rows, max below.
            return Z, status, jnp.broadcast_to(residual, th.shape), *err

        Z, status, residual, *err = shard_batch(
            local, theta, (model, cycle, method, args), place=place
        )
        residual = jnp.max(residual)
    err = err[0] if err else None
    # INACCURATE keeps its value: it is the measurement, flagged as less accurate than asked.
    keep = (status == PRCStatus.SUCCESS) | (status == PRCStatus.INACCURATE)
    Z = jnp.where(keep[:, None], Z, jnp.nan)
    if method.exact_slopes:
        dZ = prc_slopes(model, cycle, theta, jnp.nan_to_num(Z), args)
    else:
        dZ = (jnp.roll(Z, -1, axis=0) - jnp.roll(Z, 1, axis=0)) / (2 * TWO_PI / num_points)
    dZ = jnp.where(keep[:, None], dZ, jnp.nan)
    return PRC(
        theta=theta,
        Z=Z,
        dZ=dZ,
        omega=cycle.omega,
        status=status,
        normalisation_error=residual,
        method=method.name,
        error_estimate=err,
    )
