"""Periodic responses of forced oscillators: fixed points of the stroboscopic map."""

from __future__ import annotations

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int, PyTree

from .._aot import exported_jit
from .._cycle.newton import period_newton
from .._cycle.result import LimitCycle
from .._hostchecks import no_host_checks
from .._status import CYCLE_MESSAGES, CycleStatus
from .integrate import OK, piecewise_solve


class ForcedPeriodicOrbit(eqx.Module):
    """A stable periodic response of a forced oscillator, locked to the forcing.

    The response has period ``T = multiple * T_f`` (``T_f`` the forcing period). Its phase is
    relative to the forcing: ``theta = 2 pi (t - t0) / T mod 2 pi``, zero at the stroboscopic
    reference time ``t0`` (and at ``t0 + k T``), where the state is ``fixed_point``.

    Attributes:
        cycle: the response as a `LimitCycle` (see `find_periodic_orbit` for what its fields mean
            for a forced model); ``cycle.state(theta)`` is the response at ``t = t0 + theta / omega``.
        t0: the stroboscopic reference time (forcing phase ``Omega t0`` is the orbit's phase zero).
        forcing_period: ``T_f``.
        multiple: ``m``; 1 for a period-1 response, 2 for period doubling, ...
        map_jacobian: ``d P^m / d y`` at the fixed point (``P`` the one-forcing-period map).
        map_multipliers: its eigenvalues (the Floquet multipliers of the orbit), by decreasing
            modulus. Their product is ``exp(-int_0^T div f dt)`` (Liouville).
        crossing_times: the times of the switchings along one period (NaN-padded).
        num_crossings: how many there are (e.g. 2 for one contact: entry and exit).
        newton_steps: Newton iterations used.
        status: a `CycleStatus` code (0 = success).
    """

    cycle: LimitCycle
    t0: Float[Array, ""]
    forcing_period: Float[Array, ""]
    multiple: int = eqx.field(static=True)
    map_jacobian: Float[Array, "n n"]
    map_multipliers: Array
    crossing_times: Float[Array, " C"]
    num_crossings: Int[Array, ""]
    newton_steps: Int[Array, ""]
    status: Int[Array, ""]

    @property
    def fixed_point(self) -> Float[Array, " n"]:
        return self.cycle.y0

    @property
    def period(self) -> Float[Array, ""]:
        return self.cycle.period

    @property
    def contraction(self) -> Float[Array, ""]:
        """Spectral radius of the map per forcing period, ``max |lambda|^(1/m)``: a small
        perturbation shrinks by about this factor every forcing period."""
        return jnp.max(jnp.abs(self.map_multipliers)) ** (1.0 / self.multiple)


def _settings(args, solver, rtol, atol, max_steps, max_crossings):
    return dict(
        args=args,
        solver=solver,
        rtol=rtol,
        atol=atol,
        max_steps=max_steps,
        max_crossings=max_crossings,
    )


@eqx.filter_jit
@no_host_checks
def stroboscopic_map(
    model,  # an AbstractForcedOscillator
    y: Float[Array, " n"],
    *,
    t0: float | Float[Array, ""] = 0.0,
    periods: int | Int[Array, ""] = 1,
    args: PyTree = None,
    solver: dfx.AbstractSolver = dfx.Dopri8(),
    rtol: float = 1e-12,
    atol: float = 1e-12,
    max_steps: int = 100_000,
    max_crossings: int = 64,
):
    """``P^k(y)``: the state at ``t0 + k T_f`` of the trajectory from ``y`` at ``t0``.

    Returns ``(P^k(y), jacobian, status)``; the Jacobian comes from the variational equation and
    the saltation matrices at the switchings (not from autodiff through events); status is 0
    when the event-driven solve succeeded (see ``jaxphase._forced.integrate``).

    Example:
        >>> model = jp.SoftImpactOscillator()
        >>> y1, J, status = jp.stroboscopic_map(model, jnp.array([0.5, 0.0]))
    """
    y = jnp.asarray(y, dtype=float)
    t0 = jnp.asarray(t0, dtype=float)
    # Pass periods as a JAX integer to reuse one compilation for every count.
    sol = piecewise_solve(
        model,
        y,
        t0,
        t0 + periods * model.forcing_period,
        jacobian=True,
        **_settings(args, solver, rtol, atol, max_steps, max_crossings),
    )
    return sol.y, sol.jac, sol.status


@exported_jit
@no_host_checks
def _transient(model, y0, t0, num_periods, keep, settings):
    T_f = model.forcing_period

    def body(k, c):
        y, status, buf = c
        sol = piecewise_solve(model, y, t0 + k * T_f, t0 + (k + 1) * T_f, **settings)
        buf = jnp.concatenate([buf[1:], sol.y[None]])
        return sol.y, jnp.maximum(status, sol.status), buf

    buf = jnp.full((keep, y0.shape[0]), jnp.nan)
    return jax.lax.fori_loop(0, num_periods, body, (y0, jnp.zeros((), dtype=int), buf))


@exported_jit
@no_host_checks
def _newton(model, y, t0, m, tol, max_iter, settings):
    """Newton on ``P^m(y) = y`` by the shooting core (`period_newton`, period fixed at
    ``m T_f``), with the map's Jacobian from the variational equation and the saltation matrices:
    ``(y, sol, iterations, converged)``, ``sol`` the map's solve at ``y``."""
    T = m * model.forcing_period

    def period_map(y, _):
        sol = piecewise_solve(model, y, t0, t0 + T, jacobian=True, **settings)
        return sol.y, sol.jac, sol.status == OK, sol

    y_last, converged, it, sol = period_newton(
        period_map, y, period="fixed", tol=tol, max_steps=max_iter
    )
    return y_last, sol, it, converged


@exported_jit
@no_host_checks
def _sample(model, y, t0, T, num_points, settings):
    ts = t0 + jnp.arange(num_points) * (T / num_points)
    sol, ys = piecewise_solve(model, y, t0, t0 + T, saveat_ts=ts, **settings)
    vel = jax.vmap(lambda t, yy: model.vector_field(t, yy, settings["args"]))(ts, ys)
    return ys, vel, sol.status


def find_periodic_orbit(
    model,  # an AbstractForcedOscillator
    y0: Float[ArrayLike, " n"] | None = None,
    *,
    t0: float = 0.0,
    multiple: int | None = None,
    max_multiple: int = 8,
    transient_periods: int = 200,
    args: PyTree = None,
    solver: dfx.AbstractSolver = dfx.Dopri8(),
    transient_solver: dfx.AbstractSolver = dfx.Tsit5(),
    rtol: float = 1e-12,
    atol: float = 1e-12,
    num_points: int = 8192,
    max_steps: int = 200_000,
    max_crossings: int = 64,
    newton_tol: float = 1e-10,
    throw: bool = True,
) -> ForcedPeriodicOrbit:
    """The stable periodic response of a forced oscillator, by Newton on the stroboscopic map.

    The trajectory from ``y0`` at ``t0`` is run for ``transient_periods`` forcing periods; the
    last ``2 max_multiple`` stroboscopic points give the response's period multiple ``m`` (the
    smallest ``m`` with ``|P^m(y) - y|`` below 1e-3 of the response's size, unless ``multiple`` is
    given). Newton's method then solves ``P^m(y) = y``, with the map's Jacobian from the
    variational equation and saltation matrices; if it fails or the orbit is unstable the other
    multiples up to ``max_multiple`` are tried. Multipliers are the eigenvalues of ``d P^m / d y``.

    The returned ``cycle`` (a `LimitCycle`, the object ``jp.find_limit_cycle`` returns for forced
    models) has: ``period = m T_f``; ``y0`` the fixed point at ``t0``; ``states`` the response at
    ``t = t0 + theta / omega`` (so phase zero is forcing phase ``Omega t0`` and the phase is
    relative to the forcing); ``velocities`` the vector field there; ``floquet_multipliers`` the
    ``n + 1`` multipliers of the extended autonomous system ``(y, forcing phase)``: a trivial 1
    (the forcing's own direction) first, then ``map_multipliers``; ``monodromy`` the map's
    Jacobian ``d P^m / d y``; ``Z`` identically zero: the response is entrained, so the asymptotic
    phase *relative to the forcing* of every state near the orbit is the same (a state
    perturbation decays and cannot shift it), i.e. its gradient is exactly zero;
    ``normalisation_error`` NaN (the autonomous normalisation ``Z . F = omega`` does not apply).

    Arguments:
        model: a forced oscillator.
        y0: start of the transient (default ``model.default_y0``), at time ``t0``.
        t0: the stroboscopic reference time (phase zero), default 0 (forcing phase zero).
        multiple: impose the period multiple ``m`` instead of detecting it (the orbit found is
            reported by its minimal period, a divisor of ``m``).
        max_multiple: the largest ``m`` detected or tried.
        transient_periods: forcing periods run before the detection (lightly damped impact
            oscillators settle slowly: ``zeta = 0.01`` loses ~7.5 % per forcing period).
        transient_solver: the solver of the transient (default Tsit5 at ``max(rtol, 1e-9)``:
            Newton polishes its end point, so it needs no 8th-order accuracy, and it compiles
            faster than Dopri8).
        solver, rtol, atol, max_steps: integration (diffrax names), per smooth piece.
        max_crossings: switchings allowed per forcing period (more is reported as a failure).
        num_points: samples of the response (>= 16).
        newton_tol: Newton's relative tolerance on the fixed point.
        throw: raise ``RuntimeError`` if no stable orbit is found (else read ``status``).

    Example:
        >>> orbit = jp.find_periodic_orbit(jp.SoftImpactOscillator())
        >>> orbit.multiple, orbit.map_multipliers
    """
    if getattr(model, "kind", None) != "forced":
        raise ValueError(
            f"model must be a forced oscillator (AbstractForcedOscillator), got "
            f"{type(model).__name__}"
        )
    y0 = model.default_y0 if y0 is None else jnp.asarray(y0, dtype=float)
    if y0.shape != (model.n,):
        raise ValueError(
            f"y0 must have shape ({model.n},) for {type(model).__name__}, got {y0.shape}"
        )
    if not np.all(np.isfinite(np.asarray(y0))):
        raise ValueError(f"y0 must be finite, got {np.asarray(y0).tolist()}")
    if not np.isfinite(t0):
        raise ValueError(f"t0 must be finite, got {t0}")
    if multiple is not None and not (int(multiple) == multiple and multiple >= 1):
        raise ValueError(f"multiple must be a positive integer, got {multiple}")
    if not (int(max_multiple) == max_multiple and max_multiple >= 1):
        raise ValueError(f"max_multiple must be a positive integer, got {max_multiple}")
    if not (int(transient_periods) == transient_periods and transient_periods >= 0):
        raise ValueError(f"transient_periods must be an integer >= 0, got {transient_periods}")
    if num_points < 16:
        raise ValueError(f"num_points must be >= 16, got {num_points}")
    if not (int(max_crossings) == max_crossings and max_crossings >= 1):
        raise ValueError(f"max_crossings must be a positive integer, got {max_crossings}")
    for name, v in (("rtol", rtol), ("atol", atol), ("newton_tol", newton_tol)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive number, got {v}")
    settings = _settings(args, solver, rtol, atol, max_steps, int(max_crossings))
    # The transient needs no Jacobian and no 1e-12 accuracy: Newton polishes the end point.
    loose = dict(settings, rtol=max(rtol, 1e-9), atol=max(atol, 1e-9), solver=transient_solver)
    t0a = jnp.asarray(float(t0))
    keep = 2 * int(max_multiple) + 1
    y, status, buf = _transient(model, y0, t0a, int(transient_periods), keep, loose)
    buf = np.asarray(buf)
    if multiple is not None:
        candidates = [int(multiple)]
    else:
        detected = []
        if int(status) == OK and np.all(np.isfinite(buf)):
            size = 1.0 + np.max(np.abs(buf))
            for m in range(1, int(max_multiple) + 1):
                if np.linalg.norm(buf[-1] - buf[-1 - m]) < 1e-3 * size:
                    detected.append(m)
                    break
        candidates = detected + [m for m in range(1, int(max_multiple) + 1) if m not in detected]
    y_start = y if np.all(np.isfinite(np.asarray(y))) else y0
    result = None
    for m in candidates:
        y_star, sol, it, converged = _newton(
            model, y_start, t0a, jnp.asarray(m), newton_tol, 40, settings
        )
        jac = np.asarray(sol.jac)
        if not (bool(converged) and np.all(np.isfinite(jac))):
            code = CycleStatus.NEWTON_FAILED
        else:
            mults = np.linalg.eigvals(jac)
            code = (
                CycleStatus.SUCCESS if np.max(np.abs(mults)) < 1 - 1e-10 else CycleStatus.UNSTABLE
            )
        if result is None or code == CycleStatus.SUCCESS:
            result = (m, y_star, sol, it, code)
        if code == CycleStatus.SUCCESS:
            break
    m, y_star, sol, it, code = result
    if code == CycleStatus.SUCCESS and m > 1:
        # A fixed point of P^m may have a smaller minimal period d | m (Newton on P^8 can land on
        # a period-1 orbit): report the response by its minimal period.
        for d in range(1, m):
            if m % d:
                continue
            y_d, sol_d, it_d, conv_d = _newton(
                model, y_star, t0a, jnp.asarray(d), newton_tol, 40, settings
            )
            yd = np.asarray(y_d)
            same = np.linalg.norm(yd - np.asarray(y_star)) < 1e-8 * (1 + np.linalg.norm(yd))
            if bool(conv_d) and same:
                m, y_star, sol, it = d, y_d, sol_d, it_d
                break
    T = m * model.forcing_period
    ys, vel, sample_status = _sample(model, y_star, t0a, T, int(num_points), settings)
    if int(sample_status) != OK and code == CycleStatus.SUCCESS:
        code = CycleStatus.NEWTON_FAILED
    jac = sol.jac
    mults = np.linalg.eigvals(np.asarray(jac))
    mults = jnp.asarray(mults[np.argsort(-np.abs(mults))])
    n = model.n
    cycle = LimitCycle(
        period=jnp.asarray(T, dtype=float),
        y0=y_star,
        states=ys,
        velocities=vel,
        Z=jnp.zeros((int(num_points), n)),
        floquet_multipliers=jnp.concatenate([jnp.ones(1, dtype=mults.dtype), mults]),
        monodromy=jac,
        status=jnp.asarray(int(code)),
        closure_error=jnp.linalg.norm(sol.y - y_star),
        normalisation_error=jnp.asarray(jnp.nan),
    )
    orbit = ForcedPeriodicOrbit(
        cycle=cycle,
        t0=t0a,
        forcing_period=jnp.asarray(model.forcing_period),
        multiple=int(m),
        map_jacobian=jac,
        map_multipliers=mults,
        crossing_times=sol.crossing_times,
        num_crossings=sol.num_crossings,
        newton_steps=jnp.asarray(it),
        status=jnp.asarray(int(code)),
    )
    if throw and code != CycleStatus.SUCCESS:
        raise RuntimeError(
            CYCLE_MESSAGES[CycleStatus(code)] + f" (model: {model}; forced response, "
            f"tried period multiples {candidates})"
        )
    return orbit


def find_limit_cycle_forced(
    model,
    y0=None,
    *,
    period_guess=None,
    args=None,
    solver=dfx.Dopri8(),
    rtol=1e-12,
    atol=1e-12,
    num_points=8192,
    max_steps=200_000,
    transient_periods=20.0,
    newton_tol=1e-10,
    throw=True,
) -> LimitCycle:
    """``jp.find_limit_cycle`` for a forced model: the ``cycle`` of `find_periodic_orbit`.

    ``period_guess`` selects the period multiple ``m = round(period_guess / T_f)``; the transient
    is ``max(transient_periods, 200)`` forcing periods (lightly damped responses settle slowly);
    the phase condition does not apply (phase zero is set by the forcing, at ``t = 0``).
    """
    multiple = None
    if period_guess is not None:
        multiple = max(1, int(round(float(period_guess) / float(model.forcing_period))))
    orbit = find_periodic_orbit(
        model,
        y0,
        multiple=multiple,
        transient_periods=max(int(transient_periods), 200),
        args=args,
        solver=solver,
        rtol=rtol,
        atol=atol,
        num_points=num_points,
        max_steps=max_steps,
        newton_tol=newton_tol,
        throw=throw,
    )
    return orbit.cycle
