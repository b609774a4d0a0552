"""The amplitude (isostable) direction: the slowest non-trivial Floquet mode along the cycle."""

from __future__ import annotations

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int, PyTree

from .._aot import exported_jit
from .._cycle.result import LimitCycle
from .._hostchecks import no_host_checks
from .._interp import TWO_PI, linear
from .._models.base import AbstractOscillator


class AmplitudeResponse(eqx.Module):
    """The slowest-decaying amplitude (isostable) mode of a limit cycle.

    A small perturbation ``dy`` at phase ``theta`` splits into a phase part ``Z(theta) . dy`` that
    never decays and amplitude parts that decay like ``exp(kappa t)`` per Floquet exponent
    ``kappa < 0``. For the slowest (``|multiplier|`` closest to 1, real) mode:

    Attributes:
        theta: the phases (radians, zero at ``cycle.y0``), shape ``(M,)``.
        exponent: ``kappa = ln(multiplier) / T`` (per time unit, < 0 for a stable cycle).
        multiplier: the Floquet multiplier ``exp(kappa T)`` (per period).
        direction: the Floquet eigenfunction ``v(theta)`` (periodic; ``dy = v`` at phase ``theta``
            is, after time ``t``, ``exp(kappa t) v(theta + omega t)``), normalised ``|v(0)| = 1``,
            shape ``(M, n)``.
        irc: the isostable response curve ``I(theta)`` (the gradient of the isostable coordinate
            on the cycle; ``I . v = 1``, ``I . F = 0``), shape ``(M, n)``: a kick ``dy`` excites
            the mode with amplitude ``I . dy``.
        status: 0 if the mode is real and the solves succeeded; 1 if the slowest non-trivial
            multiplier is complex (then the arrays are NaN); 2 if a solve failed.
        normalisation_error: ``max |I . v - 1|`` before renormalisation.
    """

    theta: Float[Array, " M"]
    exponent: Float[Array, ""]
    multiplier: Float[Array, ""]
    direction: Float[Array, "M n"]
    irc: Float[Array, "M n"]
    status: Int[Array, ""]
    normalisation_error: Float[Array, ""]

    def periods_to_decay(self, factor: float = 1e-3) -> Array:
        """Number of periods for an amplitude perturbation to shrink by ``factor``
        (``ln factor / ln |multiplier|``): the paper's Fig. 3 point that some oscillators need
        tens of cycles to forget a perturbation."""
        return jnp.log(factor) / jnp.log(jnp.abs(self.multiplier))

    def evaluate(self, theta) -> tuple[Array, Array]:
        """``(v(theta), I(theta))`` at any phase (radians), by periodic linear interpolation
        (error ~ h^2 / 8 |v''|; pass a larger ``num_points`` for more)."""
        theta = jnp.asarray(theta, dtype=float)
        return linear(self.direction, theta), linear(self.irc, theta)


def amplitude_response(
    model: AbstractOscillator,
    cycle: LimitCycle,
    *,
    num_points: int = 256,
    args: PyTree = None,
    periods: int = 3,
    solver: dfx.AbstractSolver | None = None,
    rtol: float = 1e-11,
    atol: float = 1e-11,
    max_steps: int = 100_000,
) -> AmplitudeResponse:
    """The slowest non-trivial Floquet exponent of the cycle and its eigenfunctions.

    From the eigen-decomposition of ``cycle.monodromy`` (at phase zero): the real multiplier
    ``lambda`` of largest modulus below 1, its right eigenvector ``v_0`` and left eigenvector
    ``w_0``. Then ``v' = (J - kappa) v`` is integrated *backward* and ``I' = -(J - kappa)^T I``
    *forward* over ``periods`` periods, keeping the last: each direction is the stable one for
    that equation (the neutral mode is the wanted one, the other decays by ``lambda`` per
    period), so numerical errors do not grow and the start vectors are refined. Works for any
    ``n``; the slowest mode must be real (status 1 otherwise).

    Reference: Wilson & Moehlis, Phys. Rev. E 94, 052213 (2016), isostable reduction.

    A host-level function (the eigen-decomposition runs in numpy, outside ``jit``); the
    eigenfunction integration is compiled.

    Example:
        >>> amp = jp.amplitude_response(model, cycle)
        >>> float(amp.exponent), float(amp.periods_to_decay(1e-3))
    """
    if int(num_points) != num_points or num_points < 4:
        raise ValueError(f"num_points must be an integer >= 4, got {num_points}")
    if int(periods) != periods or periods < 1:
        raise ValueError(f"periods must be an integer >= 1, got {periods}")
    solver = dfx.Dopri8() if solver is None else solver
    if model.n < 2:
        raise ValueError("an amplitude direction needs at least 2 states")
    mon = np.asarray(jax.lax.stop_gradient(cycle.monodromy))
    vals, right = np.linalg.eig(mon)
    trivial = int(np.argmin(np.abs(vals - 1.0)))
    others = [i for i in range(len(vals)) if i != trivial]
    k = max(others, key=lambda i: abs(vals[i]))
    lam = vals[k]
    is_real = abs(lam.imag) <= 1e-12 * max(1.0, abs(lam)) and lam.real > 0
    # lam < 0 (a real flip multiplier) has no real periodic eigenfunction over one period either.
    if not is_real:
        nan = jnp.full((int(num_points), model.n), jnp.nan)
        theta = jnp.arange(num_points) * (TWO_PI / num_points)
        kappa = jnp.asarray(np.log(abs(lam)) / float(cycle.period))
        return AmplitudeResponse(
            theta=theta,
            exponent=kappa,
            multiplier=jnp.asarray(abs(lam)),
            direction=nan,
            irc=nan,
            status=jnp.asarray(1),
            normalisation_error=jnp.asarray(jnp.nan),
        )
    vl, left = np.linalg.eig(mon.T)
    kl = int(np.argmin(np.abs(vl - lam)))
    v0 = np.real(right[:, k])
    v0 = v0 / np.linalg.norm(v0)
    w0 = np.real(left[:, kl])
    w0 = w0 / np.dot(w0, v0)
    return _amplitude(
        model,
        cycle,
        jnp.asarray(v0),
        jnp.asarray(w0),
        jnp.asarray(lam.real),
        int(num_points),
        int(periods),
        args,
        solver,
        rtol,
        atol,
        max_steps,
    )


@exported_jit
@no_host_checks
def _amplitude(model, cycle, v0, w0, lam, num_points, periods, args, solver, rtol, atol, max_steps):
    T, omega = cycle.period, cycle.omega
    kappa = jnp.log(lam) / T
    theta = jnp.arange(num_points) * (TWO_PI / num_points)

    def jac(t, y):
        return jax.jacfwd(lambda yy: model.vector_field(t, yy, args))(y)

    def vf_v(t, v, _):
        return jac(t, cycle.state(omega * t)) @ v - kappa * v

    def vf_i(t, z, _):
        return -(jac(t, cycle.state(omega * t)).T @ z) + kappa * z

    ctrl = dfx.PIDController(rtol=rtol, atol=atol)
    # v backward from K T to 0 and I forward from 0 to K T, saving the last period only: the
    # unwanted mode decays by lambda per period, which also cleans up v0 and w0 (an
    # eigenvector of a monodromy with a tiny multiplier is only known to ~atol / lambda).
    K = periods
    sol_v = dfx.diffeqsolve(
        dfx.ODETerm(vf_v),
        solver,
        K * T,
        0.0,
        None,
        v0,
        saveat=dfx.SaveAt(ts=(theta / omega)[::-1]),
        stepsize_controller=ctrl,
        max_steps=max_steps,
        throw=False,
    )
    ts_i = (K - 1) * T + jnp.concatenate([theta[1:] / omega, T[None]])
    sol_i = dfx.diffeqsolve(
        dfx.ODETerm(vf_i),
        solver,
        0.0,
        K * T,
        None,
        w0,
        saveat=dfx.SaveAt(ts=ts_i),
        stepsize_controller=ctrl,
        max_steps=max_steps,
        throw=False,
    )
    v = sol_v.ys[::-1]
    v = v / jnp.linalg.norm(v[0])
    # I at theta_1..theta_{M-1}, then I(K T) = I(0).
    irc = jnp.concatenate([sol_i.ys[-1:], sol_i.ys[:-1]])
    dots = jnp.sum(irc * v, axis=1)
    err = jnp.max(jnp.abs(dots - 1.0))
    irc = irc / dots[:, None]
    ok = (sol_v.result == dfx.RESULTS.successful) & (sol_i.result == dfx.RESULTS.successful)
    return AmplitudeResponse(
        theta=theta,
        exponent=kappa,
        multiplier=lam,
        direction=v,
        irc=irc,
        status=jnp.where(ok, 0, 2),
        normalisation_error=err,
    )
