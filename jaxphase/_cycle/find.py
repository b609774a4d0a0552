"""`find_limit_cycle`: the verb (the model kind's own kernel, else the first guess and Newton
shooting of an autonomous smooth ODE, with the stiff fallback)."""

from __future__ import annotations

import warnings

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike, Float, PyTree

from .._host import device_array
from .._models.base import AbstractOscillator
from .._rk import is_lean
from .._status import CYCLE_MESSAGES, CycleStatus
from .flow import _flow, _nograd, _solve_code, stiff_solver
from .guess import _guess_jit
from .phase_condition import AbstractPhaseCondition, MaximumOf
from .problem import ShootingOptions, _depends_on_time
from .result import LimitCycle
from .shooting import _cycle_shapes, _failed_cycle, _integration_failed, _join, _shoot_jit
from .verify import _near_orbit


def find_limit_cycle(
    model: AbstractOscillator,
    y0: Float[ArrayLike, " n"] | None = None,
    *,
    period_guess: float | None = None,
    phase_condition: AbstractPhaseCondition = MaximumOf(0),
    args: PyTree = None,
    solver: dfx.AbstractSolver | None = None,
    rtol: float = 1e-12,
    atol: float = 1e-12,
    num_points: int = 8192,
    max_steps: int = 200_000,
    transient_periods: float = 20.0,
    newton_tol: float = 1e-10,
    throw: bool = True,
) -> LimitCycle:
    """Find the stable limit cycle of ``model`` by Newton shooting.

    The trajectory from ``y0`` is run for ``transient_periods`` periods (of ``period_guess`` or
    ``model.period_hint``); upward crossings of the phase condition over the next four periods
    give a first period and phase-zero state. Newton's method (optimistix's iterates, with the
    residual and its Jacobian from one forward-mode pass) then solves ``phi_T(y) - y = 0,
    g(y) = 0`` for ``(y, T)``. The cycle is sampled on a uniform phase grid of ``num_points``
    points, and its Floquet multipliers (eigenvalues of the monodromy matrix) and its
    infinitesimal PRC (adjoint equation) are computed.

    A SUCCESS is a stable periodic orbit at its minimal period: it closes to 1e-6 of each
    component's range, its trivial Floquet multiplier is within 1e-4 (`TRIVIAL_TOL`) of 1, the
    others are below 1 by more than their accuracy, and it does not close at ``T / k`` for any
    ``k >= 2`` (docs/conventions.md). An orbit whose trivial multiplier misses 1 is shot again
    at 100 times tighter ``rtol``/``atol`` (down to 1e-12) before it is called NOT_PERIODIC:
    on a stiff cycle the monodromy is far less accurate than the orbit (Van der Pol at mu = 727,
    rtol 1e-10: 1.00012), and the result at the tighter tolerances is returned where it passes
    (docs/conventions.md). A vector field that reads ``t`` is refused
    (``ValueError``): it is not autonomous (see `find_periodic_orbit` for forced models). With
    both ``y0`` and ``period_guess`` given, a cycle through ``y0`` is looked for as well by
    Newton straight from there: an unstable one is returned with status UNSTABLE and its
    multipliers (with ``throw=False``; ``throw=True`` raises naming its period).

    The period, ``y0`` and the samples are differentiable with respect to the model's parameters
    (implicit function theorem through the Newton solve): ``jax.grad(lambda mu:
    find_limit_cycle(VanDerPol(mu)).period)(1.0)`` works.

    Arguments:
        model: the oscillator.
        y0: a state in the cycle's basin (default ``model.default_y0``).
        period_guess: a rough period (default ``model.period_hint``).
        phase_condition: where phase zero is (default `MaximumOf(0)`: the maximum of the first
            state component). `Section` gives a crossing of a plane.
        solver: the integrator. ``None`` (default, "auto"): ``diffrax.Dopri8()``, and if it hits
            ``max_steps``, fails or Newton does not converge with it, again with the stiff
            `stiff_solver` (Kvaerno5 with a Newton root finder), as relaxation cycles need
            (Van der Pol mu = 1000: 7.3e5 Dopri8 steps per period against 3.4e3). Where
            Kvaerno5 cannot integrate a period at ``rtol``/``atol`` below 1e-11 within
            ``max_steps`` (its error estimate's floor: XPPAUT's fieldnoy.ode at 1e-12), the
            fallback runs again at 1e-11, then 1e-10, and warns (``RuntimeWarning``) naming
            the tolerance the cycle was computed at. The fallback needs a concrete status:
            under ``jit`` or ``grad`` of the whole call only Dopri8 is tried (pass a solver to
            choose).
        rtol, atol, max_steps: integration settings (diffrax names) for shooting and sampling.
        num_points: number of phase samples of the cycle (>= 16; default 8192).
        newton_tol: Newton's rtol/atol on ``(y, T)``.
        throw: raise on failure (an error naming the cause). With ``throw=False`` inspect
            ``cycle.status`` (a `CycleStatus`: NEWTON_FAILED, NO_OSCILLATION, UNSTABLE,
            MAX_STEPS, SOLVER_FAILED, NOT_PERIODIC); the numbers are then NaN, except for
            UNSTABLE (the unstable orbit's).

    Returns:
        A `LimitCycle`.

    Example:
        >>> cycle = jp.find_limit_cycle(jp.VanDerPol(mu=1.0))
        >>> float(cycle.period), abs(complex(cycle.floquet_multipliers[1]))
        (6.663286859323..., 0.000859...)
    """
    if not isinstance(model, AbstractOscillator):
        raise ValueError(
            f"model must be a jaxphase oscillator (AbstractOscillator), got {type(model).__name__}"
        )
    # The model kind's own kernel (forced, hybrid: see AbstractOscillator._find_limit_cycle);
    # NotImplemented for a smooth autonomous ODE, which the shooting below handles.
    own = model._find_limit_cycle(
        y0=y0,
        period_guess=period_guess,
        phase_condition=phase_condition,
        args=args,
        solver=solver,
        rtol=rtol,
        atol=atol,
        num_points=num_points,
        max_steps=max_steps,
        transient_periods=transient_periods,
        newton_tol=newton_tol,
        throw=throw,
    )
    if own is not NotImplemented:
        return own
    user_y0 = y0
    y0 = model.default_y0 if y0 is None else device_array(y0, float)
    if y0.shape != (model.n,):
        raise ValueError(
            f"y0 must have shape ({model.n},) for {type(model).__name__}, got {y0.shape}"
        )
    if not isinstance(y0, jax.core.Tracer) and not np.all(np.isfinite(np.asarray(y0))):
        raise ValueError(f"y0 must be finite, got {np.asarray(y0).tolist()}")
    if period_guess is not None and not isinstance(period_guess, jax.core.Tracer):
        if not (np.isfinite(period_guess) and period_guess > 0):
            raise ValueError(f"period_guess must be a positive finite number, got {period_guess}")
    if num_points < 16:
        raise ValueError(f"num_points must be >= 16, got {num_points}")
    if transient_periods < 0:
        raise ValueError(f"transient_periods must be >= 0, got {transient_periods}")
    if solver is not None and not isinstance(solver, dfx.AbstractSolver):
        raise ValueError(f"solver must be a diffrax solver or None (auto), got {solver!r}")
    if _depends_on_time(model, y0, args):
        # A closed orbit of a t-dependent field from t = 0 is not a cycle: XPPAUT's wcstim.ode
        # (a stimulus for t < 1) and forcpend.ode (forced by cos t) were SUCCESS here.
        raise ValueError(
            f"find_limit_cycle: the right-hand side of {type(model).__name__} depends on the "
            "time t explicitly, so it is not autonomous and has no limit cycle of its own. For a "
            "periodically forced model write it as a jp.AbstractForcedOscillator and use "
            "jp.find_periodic_orbit (the periodic response to the forcing); find_limit_cycle "
            "treats autonomous models only."
        )
    # The user asks for the cycle near a state (y0 and period_guess both given): Newton straight
    # from there as well, which converges to unstable cycles as readily as to stable ones (the
    # transient runs away from an unstable cycle and finds another attractor or none).
    near = user_y0 is not None and period_guess is not None
    # None: the model's period_hint, evaluated inside the guess kernel (on the host it would be
    # a few separately compiled eager ops).
    T_hint = None if period_guess is None else device_array(period_guess, float)
    # The first guess only starts Newton: the cycle does not depend on it, so it is not
    # differentiated (under grad/jvp of the whole call it is then traced once, not with tangents,
    # and the cycle's derivative rule has fewer inputs).
    guess = lambda s, steps=max_steps: _guess_jit(
        *_nograd((model, y0, T_hint, phase_condition, args)), s, steps, transient_periods
    )
    options = lambda s, r=rtol, a=atol: ShootingOptions(
        phase_condition, args, s, r, a, num_points, max_steps, newton_tol
    )
    shoot = lambda s, g, r=rtol, a=atol: _shoot_jit(
        model, _join(g[0], g[1]), g[2], options(s, r, a), g[3]
    )

    def shoot_stiff(s, g):
        # The stiff solver's shooting, unless one period of the guess cannot be integrated at
        # rtol/atol within max_steps: then MAX_STEPS, as the kernel would say after one such
        # integration, without tracing and compiling it (XPPAUT's fieldnoy.ode at 1e-12: 57 s
        # of the kernel's 70 s), and `_stiff_floor` relaxes the tolerance.
        if solver is None and isinstance(s, type(stiff_solver())):
            code = _period_code(model, g, args, s, rtol, atol, max_steps)
            if code == CycleStatus.MAX_STEPS:
                z0 = _join(g[0], g[1])
                return _failed_cycle(_cycle_shapes(model.n, num_points), z0, np.asarray(code))
        return shoot(s, g)

    s = dfx.Dopri8() if solver is None else solver
    _prefetch_shooting(model, s, options(s))
    g = guess(s)
    concrete = not isinstance(g[3], jax.core.Tracer)
    # The stiff fallback as soon as the explicit guess hits max_steps (or fails): the explicit
    # shooting is then not even compiled (Van der Pol mu = 200: 16 s saved).
    if solver is None and concrete and bool(_integration_failed(np.asarray(g[3]))):
        s = stiff_solver()
        g = guess(s)
    if concrete and bool(_integration_failed(np.asarray(g[3]))):
        z0 = _join(g[0], g[1])
        cycle = _failed_cycle(_cycle_shapes(model.n, num_points), z0, g[3])
    elif concrete and not bool(np.asarray(g[2])):
        # The first guess saw no oscillation: the shooting's status would be NO_OSCILLATION
        # whatever Newton did (`_verified_status` ranks it before Newton's), so it is neither
        # compiled nor run. XPPAUT's lecdiff200.ode (a 400-state cable that goes to rest):
        # the guess says so in 10 s; the shooting's Jacobians (401 tangents through Dopri8,
        # a 400 x 400 variational matrix) then ran for minutes to the same answer.
        z0 = _join(g[0], g[1])
        code = np.asarray(CycleStatus.NO_OSCILLATION)
        cycle = _failed_cycle(_cycle_shapes(model.n, num_points), z0, code)
    elif concrete:
        cycle = shoot_stiff(s, g)
    else:
        cycle = shoot(s, g)
    if solver is None and not isinstance(cycle.status, jax.core.Tracer):
        # Newton failing with the explicit solver is a sign of stiffness too: on Van der Pol at
        # mu = 134 (rtol 1e-10) Dopri8's shooting ends NEWTON_FAILED or MAX_STEPS depending on
        # the guess's last digits, where Kvaerno5 converges from either.
        retry = (CycleStatus.MAX_STEPS, CycleStatus.SOLVER_FAILED, CycleStatus.NEWTON_FAILED)
        if int(cycle.status) in retry:
            if not isinstance(s, type(stiff_solver())):
                s_explicit, g_explicit = s, g
                s = stiff_solver()
                # At most one step more per solve than the explicit guess took in all: a solve
                # that needs more decides "not stiff" below as surely as the full run would
                # (the total is then larger), and a guess that stays within it is the same
                # guess (max_steps only stops a solve). XPPAUT's itoy.ode (not stiff, a
                # chaotic orbit): Kvaerno5's guess ran to 200 000 steps, 214 s, to be refused.
                g = guess(s, min(max_steps, int(g_explicit[4]) + 1))
                # Only a stiff model is helped by the implicit solver, and stiff means the
                # implicit solver needs fewer steps than the explicit one over the same
                # windows (the explicit one is held to its stability limit). Where it needs as
                # many or more, the explicit failure stands. XPPAUT's elaspen.ode (a
                # conservative pendulum on a spring, no isolated cycle): Dopri8's guess 38 455
                # steps, Kvaerno5's 103 720, whose shooting then ran 436 s to MAX_STEPS (and on
                # in `_stiff_floor`); lorenz.ode: 29 725 and 101 774, then 197 s to
                # NO_OSCILLATION. Stiff, for scale: Van der Pol mu = 134, Kvaerno5 15 834 where
                # Dopri8 hits max_steps (200 000).
                if _not_stiff(g_explicit, g):
                    s, g = s_explicit, g_explicit
                else:
                    cycle = shoot_stiff(s, g)
        cycle = _stiff_floor(cycle, s, g, shoot, rtol, atol, model)
    if not isinstance(cycle.status, jax.core.Tracer):
        cycle = _tighter_check(cycle, s, g, shoot, rtol, atol)
    if near and not isinstance(cycle.status, jax.core.Tracer):
        # Unless the cycle found passes by y0 already: then Newton from y0 finds the same one.
        far = int(cycle.status) != CycleStatus.SUCCESS or not _near_orbit(cycle, y0, 0.05)
        if far:
            g0 = (y0, T_hint, jnp.ones_like(g[2]), jnp.zeros_like(g[3]))
            direct = shoot(s, g0)
            ok = (CycleStatus.SUCCESS, CycleStatus.UNSTABLE)
            if int(direct.status) in ok and _near_orbit(direct, y0, 0.1):
                cycle = direct
    if throw:
        status = cycle.status
        if not isinstance(status, jax.core.Tracer):
            code = int(status)
            if code != CycleStatus.SUCCESS:
                extra = ""
                if code == CycleStatus.UNSTABLE:
                    mult = np.asarray(cycle.floquet_multipliers)[1:]
                    extra = (
                        f" Period {float(cycle.period):.10g}, largest non-trivial multiplier "
                        f"modulus {np.max(np.abs(mult)):.6g}."
                    )
                # The model by name (and file): its repr spans lines, and the CLI prints one.
                source = getattr(model, "source", None)
                who = type(model).__name__ + (f" from {source}" if source else "")
                raise RuntimeError(CYCLE_MESSAGES[CycleStatus(code)] + extra + f" (model: {who})")
        else:
            msgs = [""] + [CYCLE_MESSAGES[CycleStatus(i)] for i in range(1, len(CycleStatus))]
            cycle = eqx.tree_at(
                lambda c: c.period,
                cycle,
                eqx.branched_error_if(cycle.period, status != 0, status, msgs),
            )
    return cycle


@eqx.filter_jit
def _period_flow(model, y, T, args, solver, rtol, atol, max_steps):
    return _solve_code(_flow(model, y, T, args, solver, rtol, atol, max_steps, None)[1])


#: The largest state count whose shooting program `_prefetch_shooting` compiles ahead (its
#: variational matrix is n x n: a large network's compilation is long and its guess may well
#: say NO_OSCILLATION, as XPPAUT's 400-state lecdiff200.ode does).
_PREFETCH_MAX_N = 32


def _prefetch_shooting(model, solver, opts):
    """Trace and compile the shooting program in a background thread while the first guess is
    traced, compiled and run (`jaxphase._aot` prefetch): the shooting needs only the guess's
    shapes, known now. On a 2-core machine the two compilations overlap. Only for a concrete
    call (not under ``jit``/``grad``) of a small model with an explicit solver (the stiff
    fallback's programs are compiled when it is needed)."""
    if model.n > _PREFETCH_MAX_N or not is_lean(solver):
        return
    leaves = jax.tree_util.tree_leaves((model, opts))
    if any(isinstance(x, jax.core.Tracer) for x in leaves):
        return
    prefetch = getattr(_shoot_jit, "prefetch", None)
    if prefetch is None:
        return
    # The guess's outputs as the shooting gets them: (y, T) joined on the host (numpy), the
    # kernel's bool and int outputs (not weak-typed), so the key is the real call's.
    z0 = np.zeros(model.n + 1, dtype=np.float64)
    oscillating = jax.device_put(np.asarray(True))
    code = jax.device_put(np.asarray(0, dtype=jnp.result_type(int)))
    prefetch(model, z0, oscillating, opts, code)


def _period_code(model, g, args, solver, rtol, atol, max_steps) -> int:
    """The `CycleStatus` of one flow over the guess's period ``g[1]`` from ``g[0]`` at
    ``rtol``/``atol`` (the integration that the shooting's Newton starts with)."""
    y, T = _nograd((jnp.asarray(g[0]), jnp.asarray(g[1])))
    return int(_period_flow(_nograd(model), y, T, _nograd(args), solver, rtol, atol, max_steps))


def _not_stiff(g_explicit, g_implicit) -> bool:
    """Whether the implicit solver's first guess took at least as many steps as the explicit
    one's over the same windows (or failed where the explicit one did not): then the model is
    not stiff at this start, and the implicit shooting cannot help."""
    code_e, code_i = int(g_explicit[3]), int(g_implicit[3])
    if code_e != CycleStatus.SUCCESS:
        return False
    if code_i != CycleStatus.SUCCESS:
        return True
    return int(g_implicit[4]) >= int(g_explicit[4])


#: The tightest tolerance `_tighter_check` shoots again at.
_TIGHTEST = 1e-12


def _tighter_check(cycle, s, g, shoot, rtol, atol):
    """NOT_PERIODIC checked again by shooting at 100 times tighter tolerances (at most down to
    `_TIGHTEST`): the result at the tighter tolerances replaces the NOT_PERIODIC where it passes
    every check of SUCCESS (or is UNSTABLE) there.

    The trivial multiplier is the monodromy's eigenvalue nearest 1, and the monodromy's error
    can be far above ``rtol |M|`` on a stiff cycle. Van der Pol at mu = 727 with Kvaerno5 at
    rtol = atol = 1e-10: the cycle is right (its period within 4e-9 of the one at 1e-12) but
    the monodromy ``[[0.0101, 4.6e-6], [2160, 0.990]]`` has the trivial multiplier 1.00012,
    outside `TRIVIAL_TOL`; at 1e-12 it is 1.0000014. On a true periodic orbit the distance
    from 1 shrinks with the tolerance; a closed piece of a transient (XPPAUT's wcstim.ode:
    multipliers 0.116 and 0.022) keeps it, so the check stays a check."""
    if int(cycle.status) != CycleStatus.NOT_PERIODIC:
        return cycle
    r, a = max(rtol * 1e-2, _TIGHTEST), max(atol * 1e-2, _TIGHTEST)
    if r >= rtol and a >= atol:
        return cycle
    tight = shoot(s, g, r, a)
    if int(tight.status) in (CycleStatus.SUCCESS, CycleStatus.UNSTABLE):
        return tight
    return cycle


#: The tolerances the stiff fallback relaxes to, in turn, where Kvaerno5 cannot integrate a
#: period at the requested ones within ``max_steps``. XPPAUT's fieldnoy.ode (Field-Noyes, x up
#: to 1e5): one period from a point of the cycle takes 1 327 steps at 1e-9, 3 520 at 1e-10,
#: 14 322 at 1e-11 (end state within 5e-11 of scipy's Radau at 1e-12), and at 1e-12 is still
#: rejecting steps after 400 000 (230 940 rejected): the error estimate has a floor above the
#: tolerance there (round-off in x' = s (y - x y + x - q x^2) with x ~ 1e5).
_STIFF_FLOORS = (1e-11, 1e-10)


def _stiff_floor(cycle, s, g, shoot, rtol, atol, model):
    """The stiff shooting again at a looser tolerance where it hit ``max_steps`` at the
    requested one, with a warning naming both; the relaxed result replaces the MAX_STEPS only
    where it is SUCCESS or UNSTABLE (its own checks passed at the tolerance it ran at)."""
    if int(cycle.status) != CycleStatus.MAX_STEPS or not isinstance(s, type(stiff_solver())):
        return cycle
    if bool(_integration_failed(np.asarray(g[3]))):
        return cycle  # the first guess failed already: a looser shooting has nothing to start from
    for floor in _STIFF_FLOORS:
        if rtol >= floor and atol >= floor:
            continue
        r, a = max(rtol, floor), max(atol, floor)
        relaxed = shoot(s, g, r, a)
        code = int(relaxed.status)
        if code in (CycleStatus.SUCCESS, CycleStatus.UNSTABLE):
            warnings.warn(
                f"find_limit_cycle: Kvaerno5 (the stiff fallback) could not integrate a period "
                f"of {type(model).__name__} at rtol={rtol:g}, atol={atol:g} within max_steps "
                f"(its error estimate has a floor above that tolerance on this model); the "
                f"cycle was computed at rtol={r:g}, atol={a:g}",
                RuntimeWarning,
                stacklevel=3,
            )
            return relaxed
        if code != CycleStatus.MAX_STEPS:
            break
    return cycle
