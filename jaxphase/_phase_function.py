"""The asymptotic phase of one state as a JAX function: jit, vmap, grad and jacfwd."""

from __future__ import annotations

import abc
from typing import Any

import diffrax as dfx
import equinox as eqx
import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int, PyTree

from ._cycle.result import LimitCycle
from ._hostchecks import no_host_checks
from ._interp import TWO_PI, hermite
from ._models.base import AbstractOscillator
from ._phase import (
    _AT_REST,
    _CALIB,
    _RUNNING,
    AsymptoticPhase,
    _calibration,
    _check_settings,
    _classify_rest,
    _combo,
    _finish,
    _kernel,
    _project,
    _rk_parts,
    _start,
    _tableau,
    cycle_scales,
)
from ._status import PhaseStatus


def _nograd(tree):
    dynamic, static = eqx.partition(tree, eqx.is_array)
    return eqx.combine(jax.lax.stop_gradient(dynamic), static)


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


class AbstractPhaseFunction(eqx.Module):
    """The asymptotic phase of one state as a function (from `phase_function`, any kind).

    ``f(y0)`` returns ``(phase, status)`` (radians in [0, 2 pi), zero at ``cycle.y0``; NaN
    unless ``status`` is 0); ``f.solve(y0)`` the whole phase record of that state (the kind's
    `AbstractPhaseResult`, scalar fields). `PhaseFunction` (smooth models: a pure JAX function
    with implicit derivatives) and `KernelPhaseFunction` (the other kinds: their
    `asymptotic_phase` kernel behind a host callback) are its two implementations.
    """

    model: eqx.AbstractVar[AbstractOscillator]
    cycle: eqx.AbstractVar[Any]

    def __call__(self, y0: Float[ArrayLike, " n"]) -> tuple[Float[Array, ""], Int[Array, ""]]:
        r = self.solve(y0)
        return r.phase, r.status

    @abc.abstractmethod
    def solve(self, y0: Float[ArrayLike, " n"]):
        """The phase record of one state (scalar fields)."""


class PhaseFunction(AbstractPhaseFunction):
    """The asymptotic phase of one state, as a pure JAX function (see `phase_function`).

    ``f(y0)`` returns ``(phase, status)``: the phase in radians in [0, 2 pi) (zero at
    ``cycle.y0``), NaN unless ``status`` is ``PhaseStatus.CONVERGED``. ``f.solve(y0)`` returns
    the whole `AsymptoticPhase` record (error, time, distance) of that state.

    Both trace: use them under ``jax.jit``, ``jax.vmap`` (over states, or over parameters with
    the function built inside the mapped function) and ``jax.grad`` / ``jax.jacfwd``. The
    derivative is the implicit one (see `phase_function`), not autodiff through the solver's
    stopping logic. ``f`` is an equinox Module: pass it into jitted functions as an argument.
    """

    model: AbstractOscillator
    cycle: LimitCycle
    args: PyTree
    solver: dfx.AbstractSolver
    tol: tuple[Array, Array, Array, Array]
    max_periods: Int[Array, ""]
    max_steps: Int[Array, ""]
    factor: Float[Array, ""]
    bound_cycle: Float[Array, ""]
    cycle_ok: Array
    gradient_max_steps: int = eqx.field(static=True)

    def solve(self, y0: Float[ArrayLike, " n"]) -> AsymptoticPhase:
        """The `AsymptoticPhase` record of one state (scalar fields)."""
        y0 = jnp.asarray(y0, dtype=float)
        if y0.shape != (self.model.n,):
            raise ValueError(
                f"a phase function takes one state of shape ({self.model.n},) for "
                f"{type(self.model).__name__}, got {y0.shape}; use jax.vmap for batches"
            )
        out = _phase_record(y0, self)
        return AsymptoticPhase(
            phase=out[0],
            status=out[1].astype(int),
            error=out[2],
            time=out[3],
            distance=out[4],
        )


def _run(pf: PhaseFunction, y0):
    """The kernel on one state; returns ``(phase, status, error, time, distance)`` and the
    final checkpoint time (for the implicit derivative)."""
    model, cycle, args = _nograd((pf.model, pf.cycle, pf.args))
    y0 = jax.lax.stop_gradient(y0)
    good = jnp.all(jnp.isfinite(y0)) & pf.cycle_ok
    status0 = jnp.where(good, _RUNNING, PhaseStatus.INVALID_INPUT)[None]
    y = jnp.where(good, y0, cycle.y0)[None]
    c = _start(y, status0, cycle.period / 64, pf.max_periods, False)
    c = _kernel(model, cycle, c, args, pf.solver, pf.tol, pf.max_steps, jnp.zeros(()))
    growth = _classify_rest(model, c.y, args)
    growth = jnp.where(c.status == _AT_REST, growth, jnp.nan)
    phase, status, error, _ = _finish(
        c.status,
        c.phase,
        c.error,
        c.eint,
        c.eamp,
        c.ezs,
        c.k,
        pf.factor,
        pf.bound_cycle,
        growth,
        pf.tol[2],
    )
    record = (phase[0], status[0], error[0], c.tconv[0], c.dist[0])
    return record, c.tconv[0]


def _flow_end(y0, model, args, cycle, tol, max_steps, t1, adjoint):
    """``phi_t1(y0)`` by diffrax (Dopri8), and whether the solve succeeded."""
    _, scale = jax.lax.stop_gradient(cycle_scales(cycle))
    sol = dfx.diffeqsolve(
        dfx.ODETerm(model.vector_field),
        dfx.Dopri8(),
        0.0,
        t1,
        jax.lax.stop_gradient(cycle.period) / 64,
        y0,
        args=args,
        saveat=dfx.SaveAt(t1=True),
        stepsize_controller=dfx.PIDController(rtol=tol[0], atol=tol[1] * scale),
        max_steps=max_steps,
        adjoint=adjoint,
        throw=False,
    )
    return sol.ys[-1], sol.result == dfx.RESULTS.successful


def _rk_flow(y0, model, args, cycle, tol, max_steps, t1, solver):
    """``phi_t1(y0)`` by the explicit Runge-Kutta tableau of ``solver`` with the step-size
    control of `asymptotic_phase`'s kernel, as a plain ``lax.while_loop`` so that forward-mode
    derivatives ride along the solve. The step sizes are not differentiated: the tangent is the
    exact derivative of the Runge-Kutta map over the chosen steps, a consistent discretisation of
    the variational equation. Returns ``(state, ok)``."""
    a_rows, cs, b_sol, b_err, _, step_factor = _rk_parts(solver)
    combo = _combo
    _, scale = jax.lax.stop_gradient(cycle_scales(cycle))
    rtol, atol = tol[0], tol[1]
    field = lambda t, y: model.vector_field(t, y, args)

    def step(s):
        t, y, dt, n = s
        h = jax.lax.stop_gradient(jnp.minimum(dt, t1 - t))
        ks = [field(t, y)]
        for j, a in enumerate(a_rows):
            ks.append(field(t + cs[j] * h, y + h * combo(a, ks)))
        y1 = y + h * combo(b_sol, ks)
        err = jax.lax.stop_gradient(h * combo(b_err, ks))
        w = atol * scale + rtol * jnp.maximum(jnp.abs(y), jnp.abs(y1))
        errn = jax.lax.stop_gradient(jnp.max(jnp.abs(err) / w))
        errn = jnp.where(jnp.isfinite(errn), errn, jnp.inf)
        accept = errn <= 1.0
        factor = step_factor(errn)
        last = h >= t1 - t
        t = jnp.where(accept, jnp.where(last, t1, t + h), t)
        return t, jnp.where(accept, y1, y), jnp.where(accept & last, dt, h * factor), n + 1

    dt0 = jax.lax.stop_gradient(cycle.period) / 64
    t, y, _, _ = jax.lax.while_loop(
        lambda s: (s[0] < t1) & (s[3] < max_steps), step, (jnp.zeros(()), y0, dt0, 0)
    )
    return y, (t >= t1) & jnp.all(jnp.isfinite(y))


def _reading(y, cycle, t1):
    """``theta_hat(y) - omega t1``: the linear-isochron reading ``theta* + Z(theta*) . (y -
    gamma(theta*))`` of a state near the cycle, minus the cycle's advance over ``t1``.
    ``theta*`` is the nearest cycle phase (`_project`, not differentiated) refined by one
    differentiable Newton step, whose derivative at the converged point is the implicit-function
    one. Straight-line code (no loops), so its derivatives transpose."""
    center, scale = jax.lax.stop_gradient(cycle_scales(cycle))
    theta0, _, _ = _project(*_nograd((cycle, center, scale, y[None])))
    theta0 = jax.lax.stop_gradient(theta0)
    slopes = cycle.velocities / cycle.omega
    g, g1, g2 = hermite(cycle.states, slopes, theta0, derivatives=2)
    w = 1.0 / scale**2
    r = g[0] - y
    f = jnp.sum(w * r * g1[0])
    fp = jnp.sum(w * g1[0] * g1[0]) + jnp.sum(w * r * g2[0])
    theta = theta0[0] - f / fp
    return theta + jnp.sum(cycle.prc(theta) * (y - cycle.state(theta))) - cycle.omega * t1


# Up to this many states + parameters the flow's derivative is taken in forward mode through the
# kernel's own Runge-Kutta step; beyond, in reverse mode through diffrax. Measured on Van der Pol,
# 10 000 state gradients on 2 shared cores: 1.5 s forward, 9.2 s reverse through diffrax (and
# 10.4 s forward through diffrax's ForwardMode: diffrax's per-step cost, not the mode, dominates).
_FORWARD_MAX = 32


def _dot_tangents(grads, tangents):
    flat_g = jax.tree_util.tree_leaves(grads, is_leaf=lambda x: x is None)
    flat_t = jax.tree_util.tree_leaves(tangents, is_leaf=lambda x: x is None)
    total = jnp.zeros(())
    for g, t in zip(flat_g, flat_t, strict=True):
        if g is not None and t is not None:
            total = total + jnp.sum(g * t)
    return total


def _dphase(y0, pf: PhaseFunction, t1, tangents):
    """The phase's tangent in the direction ``tangents`` of ``(y0, pf)``.

    ``theta(y0) = theta_hat(phi_t1(y0)) - omega t1`` holds for the converged phase at its final
    checkpoint time ``t1``; its derivative equals the phase's to second order in the final
    distance to the cycle (docs/isochrons.md). The flow part (state, model, args) is a gradient
    by one reverse-mode pass (small: n + the parameters); the cycle part a forward derivative of
    the reading, linear in the cycle's tangent (which ``find_limit_cycle`` provides), so no
    cycle-sized gradient is formed per state."""
    ty0, tpf = tangents
    cyc = _nograd(pf.cycle)

    dynamic, static = eqx.partition((y0, pf.model, pf.args), eqx.is_inexact_array)
    flat, unravel = jax.flatten_util.ravel_pytree(dynamic)

    def through_flow(x, adjoint):
        d = eqx.combine(unravel(x), static)
        if adjoint is None:
            y, ok = _rk_flow(d[0], d[1], d[2], cyc, pf.tol, pf.gradient_max_steps, t1, pf.solver)
        else:
            y, ok = _flow_end(d[0], d[1], d[2], cyc, pf.tol, pf.gradient_max_steps, t1, adjoint)
        return _reading(y, cyc, t1), (y, ok)

    # Forward mode (the tangents ride along one solve) while the state and parameters are few;
    # reverse mode (recursive checkpointing) for many parameters.
    if flat.size <= _FORWARD_MAX:
        g, (y_end, ok) = jax.jacfwd(through_flow, has_aux=True)(flat, None)
    else:
        g, (y_end, ok) = jax.grad(through_flow, has_aux=True)(
            flat, dfx.RecursiveCheckpointAdjoint()
        )
    g = eqx.combine(unravel(g), static)
    total = _dot_tangents(g, (ty0, tpf.model, tpf.args))
    if any(t is not None for t in jax.tree_util.tree_leaves(tpf.cycle)):
        y_end = jax.lax.stop_gradient(y_end)
        _, dc = eqx.filter_jvp(lambda c: _reading(y_end, c, t1), (pf.cycle,), (tpf.cycle,))
        total = total + dc
    return total, ok


@eqx.filter_custom_jvp
def _phase_record_inner(y0, pf):
    record, _ = _run(pf, y0)
    return jnp.stack([record[0], record[1].astype(float), *record[2:]])


@_phase_record_inner.def_jvp
@no_host_checks  # the rule is traced by the caller's jvp/grad
def _phase_record_jvp(primals, tangents):
    y0, pf = primals
    record, t1 = _run(pf, y0)
    out = jnp.stack([record[0], record[1].astype(float), *record[2:]])
    dphase, ok = _dphase(y0, pf, t1, tangents)
    # A factor, not a select: a NaN offset would vanish when reverse mode transposes the rule.
    dphase = dphase * jnp.where(ok & (record[1] == PhaseStatus.CONVERGED), 1.0, jnp.nan)
    return out, jnp.zeros_like(out).at[0].set(dphase)


@eqx.filter_jit
def _phase_record(y0, pf):
    return _phase_record_inner(y0, pf)


@eqx.filter_jit
def _calibrate(model, cycle, args, solver, tol, max_steps):
    theta = TWO_PI * jnp.arange(_CALIB) / _CALIB
    y = cycle.state(theta)
    c = _start(y, jnp.full(_CALIB, _RUNNING), cycle.period / 64, 2, True)
    c = _kernel(model, cycle, c, args, solver, tol, max_steps, jnp.zeros(()))
    return _calibration(c.est, theta, c.eint)


def phase_function(
    model: AbstractOscillator,
    cycle: LimitCycle,
    *,
    args: PyTree = None,
    solver: dfx.AbstractSolver = dfx.Dopri8(),
    rtol: float = 1e-9,
    atol: float = 1e-9,
    phase_tol: float = 1e-9,
    max_periods: int = 60,
    escape_radius: float | None = None,
    max_steps: int = 100_000,
    gradient_max_steps: int = 65_536,
    **options,
) -> AbstractPhaseFunction:
    """The asymptotic phase of one state as a JAX function ``f(y0) -> (phase, status)``.

    ``f`` runs the same per-point kernel and the same status logic as `asymptotic_phase` (its
    results for a state equal that function's to round-off), but it is a pure JAX function:
    it works under ``jax.jit``, ``jax.vmap`` and ``jax.grad`` / ``jax.jacfwd``, with the model,
    cycle and args as traced values (build ``f`` inside the function you map or differentiate
    over parameters). Phase is in radians in [0, 2 pi), zero at ``cycle.y0``; NaN unless
    ``status == PhaseStatus.CONVERGED``.

    Derivatives are implicit, not autodiff through the solver's stopping logic. At convergence
    ``theta(y0) = theta_hat(phi_t(y0)) - omega t``, where ``phi_t(y0)`` is the state at the
    final checkpoint time ``t`` and ``theta_hat`` the linear-isochron reading ``theta* + Z(theta*)
    . (y - gamma(theta*))`` at the nearest cycle point ``theta*``. The derivative of the right-hand
    side (a reverse-mode pass through one diffrax solve of ``phi_t`` and through the cycle's
    interpolants, with ``theta*`` differentiated by the implicit function theorem) equals the
    phase's to second order in the final distance to the cycle, because the reading is exact on
    the cycle and consistent with the flow to first order off it (docs/isochrons.md). Derivatives
    with respect to the model's parameters include the cycle's own dependence on them when the
    cycle is computed from the model inside the differentiated function (``find_limit_cycle``
    is differentiable in forward and reverse mode; ``jax.jacfwd`` over a parameter of a vmapped
    ``f`` gives every state's derivative from one cycle tangent). Where ``status`` is not CONVERGED the derivative is NaN. On the cycle
    ``grad f = cycle.prc(theta)``.

    Every kind of model goes through this call. For a reset, hybrid or forced model the
    result is a `KernelPhaseFunction`: the kind's own `asymptotic_phase` kernel behind
    ``jax.pure_callback``, so ``f`` works eagerly, under ``jax.jit`` and ``jax.vmap`` over
    states (values and statuses those of `asymptotic_phase` on the same batch), but has no
    derivative (``jax.grad`` raises ``ValueError``) and cannot be vmapped over the model or
    cycle. A map or a delay model has no asymptotic phase: ``ValueError`` (docs/api.md).

    Arguments:
        model, cycle: the oscillator and its `LimitCycle`. If ``cycle.status`` is not SUCCESS,
            `ValueError` (or, for a traced cycle, every state gets ``INVALID_INPUT``).
        args, solver, rtol, atol, phase_tol, max_periods, escape_radius, max_steps: as for
            `asymptotic_phase`.
        gradient_max_steps: step budget of the derivative's diffrax solve (its reverse pass
            checkpoints against it); a derivative whose solve runs out is NaN. (Smooth models
            only.)
        options: the model kind's own settings of `asymptotic_phase` (a forced model's
            ``t0``, ``capture_radius``, ``max_crossings``; the belt's ``method``, ``t_max``,
            ``max_segments``, ``escape_amplitude``); a smooth model has none: ``TypeError``.

    Returns:
        A `PhaseFunction` (smooth) or `KernelPhaseFunction` (the other kinds), both an
        `AbstractPhaseFunction`: ``f(y0) -> (phase, status)``, ``f.solve(y0)`` the phase
        record (`AsymptoticPhase`; `HybridPhase` for the belt).

    Example:
        >>> m = jp.VanDerPol(mu=1.0); c = jp.find_limit_cycle(m)
        >>> f = jp.phase_function(m, c)
        >>> jax.grad(lambda y: f(y)[0])(jnp.array([0.5, 0.5]))   # d phase / d y0, rad/unit
        >>> jax.jit(jax.vmap(f))(jnp.array([[0.5, 0.5], [1.0, 0.0]]))   # (phases, statuses)
    """
    if not isinstance(model, AbstractOscillator):
        raise ValueError(
            f"model must be a jaxphase oscillator (AbstractOscillator), got {type(model).__name__}"
        )
    settings = dict(
        args=args,
        solver=solver,
        rtol=rtol,
        atol=atol,
        phase_tol=phase_tol,
        max_periods=max_periods,
        escape_radius=escape_radius,
        max_steps=max_steps,
        **options,
    )
    # The model kind's own phase function (AbstractOscillator._phase_function), else its own
    # asymptotic phase behind a host callback (a reset, hybrid or forced model: the smooth
    # kernel below would integrate the wrong flow), else (NotImplemented twice: a smooth
    # autonomous ODE) the smooth kernel with its implicit derivative.
    own = model._phase_function(cycle, **settings)
    if own is NotImplemented:
        own = _kernel_phase_function(model, cycle, settings)
    if own is not NotImplemented:
        return own
    if options:
        raise TypeError(
            f"phase_function got options {sorted(options)} that {type(model).__name__} (a "
            f"{model.kind} model) does not take: they are the settings of the hybrid belt "
            "(method, t_max, max_segments, escape_amplitude) or of forced models (t0, "
            "capture_radius, max_crossings)"
        )
    if cycle.states.shape[1] != model.n:
        raise ValueError(f"cycle has {cycle.states.shape[1]} states but the model has {model.n}")
    if _is_concrete(cycle.status) and int(cycle.status) != 0:
        raise ValueError(
            f"cycle.status is {int(cycle.status)} (not SUCCESS): no stable cycle to phase against"
        )
    _tableau(solver)
    radius = _check_settings(rtol, atol, phase_tol, max_periods, max_steps, escape_radius)
    if not (int(gradient_max_steps) == gradient_max_steps and gradient_max_steps >= 16):
        raise ValueError(f"gradient_max_steps must be an integer >= 16, got {gradient_max_steps}")
    tol = tuple(jnp.asarray(v, dtype=float) for v in (rtol, atol, phase_tol, radius))
    steps = jnp.asarray(int(max_steps))
    # The integration-error calibration of `asymptotic_phase` (on-cycle lanes over two periods),
    # run once here for every state f will see.
    factor, bound = _calibrate(*_nograd((model, cycle, args)), solver, tol, steps)
    return PhaseFunction(
        model=model,
        cycle=cycle,
        args=args,
        solver=solver,
        tol=tol,
        max_periods=jnp.asarray(int(max_periods)),
        max_steps=steps,
        factor=factor,
        bound_cycle=bound,
        cycle_ok=jax.lax.stop_gradient(cycle.status) == 0,
        gradient_max_steps=int(gradient_max_steps),
    )


class _Held:
    """A value held by identity in a static field (hashable, never traced)."""

    def __init__(self, value):
        self.value = value

    def __repr__(self) -> str:
        return repr(self.value)


class KernelPhaseFunction(AbstractPhaseFunction):
    """The asymptotic phase of one state of a model of another kind than smooth (a reset,
    hybrid or forced model; see `phase_function`): the kind's own `asymptotic_phase` kernel,
    behind ``jax.pure_callback``.

    ``f(y0) -> (phase, status)`` and ``f.solve(y0)`` (the kind's phase record: `AsymptoticPhase`
    for reset and forced models, `HybridPhase` for the belt) work eagerly, under ``jax.jit``
    and under ``jax.vmap`` over states: a vmapped (or jitted and vmapped) call hands the whole
    batch to one `asymptotic_phase` call on the host, so every value and status equals that
    function's for the same states. What differs from the smooth `PhaseFunction`: no
    derivatives (``jax.grad`` / ``jax.jacfwd`` raise ``ValueError``: the kinds' kernels step
    through events and resets on the host and are not differentiated; `phase_response` gives
    the iPRC on the cycle), and no ``vmap`` over the model or the cycle (build one ``f`` per
    parameter value: the kinds' cycles are found on the host).
    """

    model: AbstractOscillator
    cycle: Any
    settings: _Held = eqx.field(static=True)
    template: tuple = eqx.field(static=True, repr=False)

    def solve(self, y0: Float[ArrayLike, " n"]):
        y0 = jnp.asarray(y0, dtype=float)
        if y0.shape != (self.model.n,):
            raise ValueError(
                f"a phase function takes one state of shape ({self.model.n},) for "
                f"{type(self.model).__name__}, got {y0.shape}; use jax.vmap for batches"
            )
        treedef, shapes = self.template
        dynamic, static = eqx.partition((self.model, self.cycle), eqx.is_array)
        leaves, dyn_def = jax.tree_util.tree_flatten(dynamic)
        expected = [np.shape(x) for x in leaves]
        settings = self.settings.value
        kind = f"{type(self.model).__name__} (kind {self.model.kind!r})"

        def host(y, *xs):
            y = np.asarray(y)
            batch = y.shape[:-1]
            fixed = []
            for x, want in zip(xs, expected):
                x = np.asarray(x)
                extra = x.ndim - len(want)
                if extra and (x.shape[:extra] != (1,) * extra):
                    raise ValueError(
                        f"phase_function of {kind}: jax.vmap over the model or the cycle is "
                        "not supported (build one phase function per parameter value)"
                    )
                fixed.append(x.reshape(want))
            model, cycle = eqx.combine(jax.tree_util.tree_unflatten(dyn_def, fixed), static)
            res = model._asymptotic_phase(cycle, y.reshape(-1, y.shape[-1]), **settings)
            out = jax.tree_util.tree_leaves(res)
            return [
                np.asarray(a).reshape(batch + s.shape).astype(s.dtype) for a, s in zip(out, shapes)
            ]

        @jax.custom_jvp
        def run(y, xs):
            return jax.pure_callback(host, list(shapes), y, *xs, vmap_method="expand_dims")

        @run.defjvp
        def _no_derivative(primals, tangents):
            raise ValueError(
                f"phase_function of {kind} has no derivative: its phase comes from the kind's "
                "asymptotic_phase kernel (events and resets stepped on the host), which is not "
                "differentiated; jp.phase_response(model, cycle) gives the iPRC on the cycle"
            )

        return jax.tree_util.tree_unflatten(treedef, run(y0, leaves))


def _kernel_phase_function(model, cycle, settings):
    """`KernelPhaseFunction` over ``model._asymptotic_phase``, or ``NotImplemented`` where the
    kind has none (a smooth autonomous ODE). A probe at ``cycle.y0`` gives the record's
    structure, and a kind whose concept has no phase (a map, a delay equation) refuses there."""
    kind = f"{type(model).__name__} (kind {model.kind!r})"
    status = getattr(cycle, "status", None)
    if status is not None and _is_concrete(status) and np.ndim(status) == 0 and int(status) != 0:
        # The smooth check below, before the kind's kernel is asked (for every kind).
        raise ValueError(
            f"cycle.status is {int(status)} (not SUCCESS): no stable cycle to phase against"
        )
    try:
        probe = model._asymptotic_phase(
            cycle, jnp.asarray(cycle.y0, dtype=float)[None], devices=None, **settings
        )
    except ValueError as e:
        raise ValueError(f"phase_function of {kind} has no phase to give: {e}") from e
    if probe is NotImplemented:
        return NotImplemented
    leaves, treedef = jax.tree_util.tree_flatten(probe)
    shapes = tuple(jax.ShapeDtypeStruct(np.shape(x)[1:], np.asarray(x).dtype) for x in leaves)
    return KernelPhaseFunction(
        model=model,
        cycle=cycle,
        settings=_Held(dict(settings, devices=None)),
        template=(treedef, shapes),
    )
