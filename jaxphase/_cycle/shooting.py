"""Newton shooting: ``phi_T(y) - y = 0, g(y) = 0`` for ``(y, T)``, then the samples, Floquet
multipliers, iPRC and status of the cycle, and the derivative rule (implicit function theorem)."""

from __future__ import annotations

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._aot import exported_jit, small_model
from .._host import is_concrete
from .._hostchecks import no_host_checks
from .._interp import TWO_PI
from .._status import CycleStatus
from .flow import _flow, _flow_error, _nograd, _solve_code, _variational
from .newton import period_newton
from .result import LimitCycle
from .verify import _floquet, _turns, _verified_status


def _shoot(model, z0, oscillating, opts, guess_code=CycleStatus.SUCCESS):
    """`_shoot_newton`, or only the status where the guess's integrations already failed
    (MAX_STEPS or SOLVER_FAILED) or it saw no oscillation (NO_OSCILLATION): Newton and the
    samples would each run into the same step limit, or end with the same status. Van der Pol mu = 200 with Dopri8: the guess stops at max_steps after 5 s, the rest
    took 15 s more before the stiff fallback could start (and per value in `cycle_sweep`)."""
    go = lambda: _shoot_newton(model, z0, oscillating, opts, guess_code)
    if isinstance(guess_code, int):
        return go()
    # The failed branch needs go's output shapes. jax.lax.cond traces its branches in order, so
    # with go first its shapes are taken from that trace: jax.eval_shape(go) would trace the
    # whole Newton shooting a second time (measured: ~half of this kernel's 9 s of tracing, in
    # every process, since the persistent cache stores compiled code, not traces).
    shapes = []

    def traced_go():
        out = go()
        shapes.append(jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), out))
        return out

    # Where the guess saw no oscillation the status is NO_OSCILLATION whatever Newton does
    # (`_verified_status` ranks it before Newton's): Newton, the samples and the variational
    # matrix are skipped too (a sweep through an equilibrium; find_limit_cycle decides this on
    # the host before compiling the shooting).
    failed = _integration_failed(guess_code)
    code = jnp.where(failed, guess_code, CycleStatus.NO_OSCILLATION)

    def skip():
        return _failed_cycle(shapes[0] if shapes else jax.eval_shape(go), z0, code)

    return jax.lax.cond(~failed & oscillating, traced_go, skip)


def _join(y, T):
    """The Newton unknown ``(y, T)`` as one vector (in numpy on concrete values)."""
    if is_concrete(y, T):
        return np.concatenate([np.asarray(y), np.asarray(T)[None]])
    return jnp.concatenate([y, T[None]])


def _integration_failed(code):
    return (code == CycleStatus.MAX_STEPS) | (code == CycleStatus.SOLVER_FAILED)


def _failed_cycle(shapes, z0, code):
    """A `LimitCycle` of the structure ``shapes`` that is only a status: every number NaN (a
    failed result carries nothing that looks like a period or a state of a cycle)."""
    del z0
    nan = lambda s: jnp.full(
        s.shape, jnp.nan if jnp.issubdtype(s.dtype, jnp.inexact) else 0, s.dtype
    )
    cycle = jax.tree_util.tree_map(nan, shapes)
    return eqx.tree_at(lambda c: c.status, cycle, jnp.asarray(code, dtype=shapes.status.dtype))


def _cycle_shapes(n, num_points):
    """The shapes and dtypes of the shooting's `LimitCycle` for ``n`` states and ``num_points``
    samples (what ``eqx.filter_eval_shape`` of `_shoot_jit` gives, tests/test_cycle_large.py),
    without tracing the shooting: for a result that is only a status (`_failed_cycle`) that
    trace was most of the time (XPPAUT's lecdiff200.ode, n = 400: 11 s of a 30 s answer)."""
    real, cplx = jnp.result_type(float), jnp.result_type(complex)
    s = lambda shape, dtype=real: jax.ShapeDtypeStruct(shape, dtype)
    m = num_points
    return LimitCycle(
        period=s(()),
        y0=s((n,)),
        states=s((m, n)),
        velocities=s((m, n)),
        Z=s((m, n)),
        floquet_multipliers=s((n,), cplx),
        monodromy=s((n, n)),
        status=s((), jnp.result_type(int)),
        closure_error=s(()),
        normalisation_error=s(()),
        floquet_log_multipliers=s((n,), cplx),
        floquet_resolved=s((n,), jnp.bool_),
        divergence_integral=s(()),
    )


def _nan_unless(valid, x):
    """``x`` where ``valid``, NaN (of its dtype) elsewhere."""
    return jnp.where(valid, x, jnp.asarray(jnp.nan, dtype=x.dtype))


def _newton(model, z0, opts):
    """Newton shooting from ``z0 = (y, T)`` with the settings ``opts`` (`ShootingOptions`):
    ``(y, T, closure, converged, code, moving)``, the cycle's phase-zero state and period (the
    guess's where Newton's iterate is not finite), the closure ``|phi_T(y) - y|`` (`_turns`),
    whether Newton converged to a finite iterate, its integrations' `CycleStatus`, and whether
    the field moves at ``y``. Values only: not differentiated (`_shoot_newton_jvp`)."""
    phase_condition, args, solver = opts.phase_condition, opts.args, opts.solver
    rtol, atol, max_steps, newton_tol = opts.rtol, opts.atol, opts.max_steps, opts.newton_tol
    n = model.n
    y_g, T_g = z0[:n], z0[n]

    def period_map(y, T, model):
        # Newton's Jacobian is forward mode (`period_newton`'s jacfwd): ForwardMode,
        # not DirectAdjoint, whose reverse-capable bounded loop made this kernel's compile
        # 0.4 s longer for the same numbers (bit for bit on Van der Pol).
        return _flow(model, y, T, args, solver, rtol, atol, max_steps, dfx.ForwardMode())

    def phase(y, model):
        return phase_condition.g(model, y, args)

    # Newton stops when both its step (in (y, T)) and |residual| are below newton_tol. The
    # residual cannot go below the integration's global error, which on relaxation cycles is
    # far above newton_tol (Van der Pol mu = 1000 at rtol 1e-10: |r| stalls at 2e-8..1e-7
    # while the steps in T are ~3e-8 = 2e-11 relative; cycle_sweep said NEWTON_FAILED). So the
    # residual is measured in units of that error where it is larger: Newton's iterates are
    # unchanged by the scaling, only its residual test stops asking for the impossible; the
    # test on the steps, which sets the accuracy of (y, T), is untouched.
    flow_err, guess_flow = _flow_error(model, y_g, T_g, args, solver, rtol, atol, max_steps)
    floor = jax.lax.stop_gradient(jnp.maximum(1.0, flow_err / newton_tol))
    # The guess's own period cannot be integrated at rtol (max_steps or a failure): Newton would
    # repeat that integration in every iteration, and the sampling after it. XPPAUT's
    # fieldnoy.ode (stiff, period 302.86): Kvaerno5 at rtol = atol = 1e-12 is below its error
    # floor (4e5 steps, 58 % rejected, for a period that 1e-11 does in 14 322), and shooting
    # took 117 s to say MAX_STEPS. Now one integration says it, and find_limit_cycle's stiff
    # fallback tries again at 1e-11 (find.py, `_stiff_floor`).
    doomed = guess_flow != CycleStatus.SUCCESS

    model_nd = _nograd(model)

    def newton(_):
        # The shooting core (`period_newton`), period free: (y, T) with the phase condition.
        z, ok, _, res = period_newton(
            period_map,
            z0,
            period="free",
            tol=newton_tol,
            max_steps=40,
            phase=phase,
            scale=floor,
            args=model_nd,
        )
        return z, ok, _solve_code(res)

    def skip(_):
        return jax.lax.stop_gradient(z0), jnp.asarray(False), guess_flow

    value, newton_ok, newton_code = jax.lax.cond(doomed, skip, newton, None)
    # Not differentiated: the derivative rule (`_shoot_newton_jvp`) moves (y, T) by the
    # implicit function theorem (`_cycle_from`).
    z_n = jax.lax.stop_gradient(value)
    y_n, T_n = z_n[:n], z_n[n]
    finite = jnp.all(jnp.isfinite(value)) & (T_n > 0)
    # Every later solve starts from finite values (the guess where Newton failed), so that a
    # failure is a status, never a NaN inside a solver; where the guess's period could not be
    # integrated, the later solves only run a token interval (their results are not used).
    y_star = jnp.where(finite, y_n, y_g)
    T = jnp.where(finite, T_n, T_g)
    T = jnp.where(doomed, 1e-6 * T_g, T)
    turns, closure = _turns(model, y_star, T, args, solver, rtol, atol, max_steps)
    T = T / turns

    f0 = model.vector_field(0.0, y_star, args)
    # Whether the field moves at y: relative to the orbit's size in `_cycle_from` (the same in
    # any units); here only that it is not zero.
    moving = jnp.any(f0 != 0)

    return y_star, T, closure, newton_ok & finite, newton_code, moving


def _cycle_from(inputs, found):
    """The `LimitCycle` through Newton's result ``found`` (`_newton`): samples, monodromy,
    Floquet multipliers, iPRC and status; ``inputs`` are `_shoot_newton_impl`'s arguments."""
    model, _, oscillating, opts, guess_code = inputs
    args, solver, rtol, atol = opts.args, opts.solver, opts.rtol, opts.atol
    num_points, max_steps = opts.num_points, opts.max_steps
    y_star, T, closure = found[:3]
    states, velocities, monodromy, div_integral, sample_code, Z, norm_err = _sample_cycle(
        model, y_star, T, args, solver, rtol, atol, num_points, max_steps
    )
    mon = jax.lax.stop_gradient(monodromy)
    mults, logs, resolved = _floquet(
        jnp.where(jnp.isfinite(mon), mon, 0.0), jax.lax.stop_gradient(div_integral), rtol
    )
    status = _verified_status(
        mults, monodromy, found, states, velocities, oscillating, guess_code, sample_code
    )
    # A failed result carries no number that looks like a cycle's (NaN); an UNSTABLE one is a
    # periodic orbit and keeps its values. The closure is a diagnostic and is kept.
    valid = (status == CycleStatus.SUCCESS) | (status == CycleStatus.UNSTABLE)
    T, y_star, states, velocities, Z, mults, monodromy, norm_err, logs, div_integral = (
        _nan_unless(valid, x)
        for x in (T, y_star, states, velocities, Z, mults, monodromy, norm_err, logs, div_integral)
    )
    return LimitCycle(
        period=T,
        y0=y_star,
        states=states,
        velocities=velocities,
        Z=Z,
        floquet_multipliers=mults,
        monodromy=monodromy,
        status=status,
        closure_error=closure,
        normalisation_error=norm_err,
        floquet_log_multipliers=logs,
        floquet_resolved=resolved,
        divergence_integral=div_integral,
    )


def _shoot_newton_impl(model, z0, oscillating, opts, guess_code=CycleStatus.SUCCESS):
    """Newton shooting from ``z0 = (y, T)`` (`_newton`), then sampling, Floquet multipliers and
    the iPRC (`_cycle_from`).

    Its derivative is `_shoot_newton_jvp`'s (the implicit function theorem at the converged
    ``(y, T)``), not autodiff through Newton's iterations."""
    found = _newton_jit(model, z0, opts)
    return _cycle_from((model, z0, oscillating, opts, guess_code), found)


def _is_none(x):
    return x is None


def _sample_cycle(model, y_star, T, args, solver, rtol, atol, num_points, max_steps):
    """``(states, velocities, monodromy, div_integral, code, Z, norm_err)`` of the cycle through
    ``y_star`` of period ``T``: the samples at ``num_points`` uniform phases (phase zero at
    ``y_star``), the monodromy and divergence integral (`_variational`), and the iPRC (adjoint).
    Shared by the shooting and its derivative rule, which differentiates it."""
    from .._adjoint_samples import adjoint_prc_samples

    omega = TWO_PI / T
    theta = jnp.arange(num_points) * (TWO_PI / num_points)
    states, monodromy, div_integral, code = _variational(
        model, y_star, T, theta / omega, args, solver, rtol, atol, max_steps
    )
    velocities = jax.vmap(lambda y: model.vector_field(0.0, y, args))(states)
    Z, norm_err = adjoint_prc_samples(
        model,
        monodromy,
        T,
        states,
        velocities,
        args=args,
        solver=solver,
        rtol=rtol,
        atol=atol,
        max_steps=max_steps,
        adjoint=dfx.ForwardMode(),
    )
    return states, velocities, monodromy, div_integral, code, Z, norm_err


# Stored as well (jaxphase/_aot.py): inside a surrounding trace (the caller's jit, the branch
# of `_shoot`'s cond) the primal shooting is then a call to the stored program, not traced again.
_newton_jit = exported_jit(no_host_checks(_newton), "cycle.newton", quick=small_model)
_shoot_newton_jit = exported_jit(
    no_host_checks(_shoot_newton_impl), "cycle.shoot_newton", quick=small_model
)
_shoot_newton = eqx.filter_custom_jvp(_shoot_newton_jit)


@_shoot_newton.def_jvp
@no_host_checks  # the rule is traced by the caller's jvp/grad, outside _shoot_jit's trace
def _shoot_newton_jvp(primals, tangents):
    """The cycle's derivative as an explicit Jacobian with respect to the differentiated inputs
    (the model's, the phase condition's and args' parameters: a handful), by forward mode
    through the sampling's own solves (ForwardMode) and the implicit-function correction of
    ``(y, T)`` (`_cycle_jacobian`), then applied to the tangent. The tangent is then linear in
    the inputs' tangent through a plain matrix product, so reverse mode transposes it without
    differentiating any solve backward, and a forward pass gives every sample's derivative at
    once: per-state parameter derivatives of many phases share one cycle tangent instead of one
    reverse pass through the cycle each (benchmarks/bench_phase_gradient.py).

    Newton's solve is the primal kernel's (`_newton_jit`, the same traced or stored program as
    without derivatives: not traced again); the samples are computed once, with their
    tangents."""
    flat_p = jax.tree_util.tree_leaves(primals, is_leaf=_is_none)
    flat_t = jax.tree_util.tree_leaves(tangents, is_leaf=_is_none)
    if len(flat_t) != len(flat_p):  # equinox passes one tangent (or None) per primal leaf
        raise AssertionError(f"{len(flat_t)} tangents for {len(flat_p)} inputs")
    idx = tuple(i for i, t in enumerate(flat_t) if t is not None)
    if not idx:
        return _shoot_newton_jit(*primals), None
    model, z0, _, opts = primals[:4]
    found = _newton_jit(model, z0, opts)
    t_vec = jnp.concatenate([jnp.ravel(flat_t[i]).astype(float) for i in idx])
    jac, cycle = _jacobian_jit(primals, idx, found)
    t_real = iter([j @ t_vec for j in jac])
    t_out = jax.tree_util.tree_map(lambda x: next(t_real) if _real(x) else None, cycle)
    return cycle, t_out


def _real(x):
    return eqx.is_array(x) and jnp.issubdtype(x.dtype, jnp.floating)


def _cycle_jacobian(primals, idx, found):
    """``(jacobian, cycle)``: the forward-mode Jacobian of the cycle's real outputs (in the order
    of its leaves) with respect to the primal leaves ``idx`` (raveled and concatenated), and the
    cycle, from Newton's result ``found``.

    ``(y, T)`` moves by the implicit function theorem, ``dz/dp = -J_z^-1 J_p``, with ``J_z`` and
    ``J_p`` the shooting residual's Jacobians in ``z = (y, T)`` and in the parameters at the
    converged ``z``, both from one forward-mode solve. Not optimistix's implicit adjoint: reverse
    mode through it transposes DirectAdjoint's forward-mode solve, which is wrong for parameters
    of the vector field in diffrax 0.7.2 (Stuart-Landau, d period / d c: 3.71745 against the
    exact 3.71786; tests/test_cycle.py). The samples then follow ``(y, T)`` and the parameters
    through the sampling solves (`_sample_cycle`), with their tangents."""
    flat_p, treedef = jax.tree_util.tree_flatten(primals, is_leaf=_is_none)
    shapes = [(jnp.shape(flat_p[i]), jnp.result_type(flat_p[i])) for i in idx]
    p0 = jnp.concatenate([jnp.ravel(flat_p[i]).astype(float) for i in idx])

    def rebuild(p):
        leaves, off = list(flat_p), 0
        for i, (shape, dtype) in zip(idx, shapes):
            k = int(np.prod(shape))
            leaves[i] = p[off : off + k].reshape(shape).astype(dtype)
            off += k
        return jax.tree_util.tree_unflatten(treedef, leaves)

    model, z0, _, opts = primals[:4]
    solver, rtol, atol, max_steps = opts.solver, opts.rtol, opts.atol, opts.max_steps
    n = model.n
    y_star, T, *rest = found
    z_c = jax.lax.stop_gradient(jnp.concatenate([y_star, T[None]]))
    # Linearized at a point that integrates (the guess where Newton's result cannot be).
    safe = jnp.all(jnp.isfinite(z_c)) & (T > 0)
    z_lin = jax.lax.stop_gradient(jnp.where(safe, z_c, z0))

    def residual(zp):
        z, (model, _, _, o) = zp[: n + 1], rebuild(zp[n + 1 :])[:4]
        phase_condition, args = o.phase_condition, o.args
        yT, _ = _flow(model, z[:n], z[n], args, solver, rtol, atol, max_steps, dfx.ForwardMode())
        return jnp.concatenate([yT - z[:n], phase_condition.g(model, z[:n], args)[None]])

    jac = jax.jacfwd(residual)(jax.lax.stop_gradient(jnp.concatenate([z_lin, p0])))
    dz_dp = -jnp.linalg.solve(jac[:, : n + 1], jac[:, n + 1 :])
    dz_dp = jnp.where(jnp.all(jnp.isfinite(dz_dp)), dz_dp, 0.0)

    def outputs(p):
        # Zero in value, dz/dp in derivative.
        z = z_c + dz_dp @ (p - jax.lax.stop_gradient(p))
        cycle = _cycle_from(rebuild(p), (z[:n], z[n], *rest))
        return [x for x in jax.tree_util.tree_leaves(cycle) if _real(x)], cycle

    return jax.jacfwd(outputs, has_aux=True)(p0)


# Stored (jaxphase/_aot.py): the rule is traced inside the caller's jit/grad, where this Jacobian
# (a forward-mode pass through the sampling solves) was most of the tracing.
_jacobian_jit = exported_jit(
    no_host_checks(_cycle_jacobian),
    "cycle.shoot_jacobian",
    quick=lambda primals, *a: small_model(primals[0]),
)


# Exported as well as jitted: a later process reuses the traced kernel (jaxphase/_aot.py).
_shoot_jit = exported_jit(no_host_checks(_shoot), "cycle.shoot", quick=small_model)
