"""The integrations of the shooting: the flow over one period, its variational equation, an
estimate of its global error, and diffrax results as `CycleStatus` codes."""

from __future__ import annotations

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array, Int

from .._integrate import solve
from .._rk import SUCCESSFUL, is_lean, rk_solve
from .._status import CycleStatus


def stiff_solver() -> dfx.AbstractSolver:
    """The stiff solver of ``solver=None``: Kvaerno5 with a full Newton root finder.

    Measured on Van der Pol (one period at rtol 1e-12): mu = 1000 takes 3.4e3 steps against
    7.3e5 for Dopri8; with Kvaerno5's default chord root finder ~3e4 steps, half rejected.
    """
    return dfx.Kvaerno5(root_finder=dfx.with_stepsize_controller_tols(optx.Newton)())


def _nograd(tree):
    dynamic, static = eqx.partition(tree, eqx.is_array)
    return eqx.combine(jax.lax.stop_gradient(dynamic), static)


def _lean(solver, adjoint=None) -> bool:
    """Whether the integrations here run `jaxphase._rk.rk_solve` (an explicit solver it
    reproduces, and no reverse-mode adjoint asked for: its loop has forward-mode derivatives
    only; ``adjoint=None`` is used here only on inputs whose gradient is stopped)."""
    return is_lean(solver) and (adjoint is None or isinstance(adjoint, dfx.ForwardMode))


def _as_result(code):
    """`jaxphase._rk`'s result code as a diffrax ``RESULTS`` value."""
    return dfx.RESULTS.where(
        code == SUCCESSFUL, dfx.RESULTS.successful, dfx.RESULTS.max_steps_reached
    )


def _flow(model, y0, T, args, solver, rtol, atol, max_steps, adjoint):
    """``(phi_T(y0), result)``, ``result`` a diffrax ``RESULTS``. An explicit solver runs the
    lean loop (`jaxphase._rk`: diffrax's steps, a third of the compilation), any other
    ``diffeqsolve``."""
    if _lean(solver, adjoint):
        field = lambda t, y: model.vector_field(t, y, args)
        end, _, code, _ = rk_solve(
            field, y0, 0.0, T, solver=solver, rtol=rtol, atol=atol, max_steps=max_steps
        )
        return end, _as_result(code)
    sol = solve(
        model,
        y0,
        0.0,
        T,
        args=args,
        solver=solver,
        rtol=rtol,
        atol=atol,
        adjoint=adjoint,
        max_steps=max_steps,
    )
    return sol.ys[-1], sol.result


def _saving_flow(model, y0, T, groups, args, solver, rtol, atol, max_steps):
    """``(saved, end, ok)``: the flow from ``y0`` over ``[0, T]`` saved at each increasing
    array of times in ``groups`` (``saved``: one array of states per group), its end state and
    whether it succeeded; one integration (``diffeqsolve`` with one ``SubSaveAt`` per group, or
    the lean loop at the groups' merged times). Not differentiated (`_turns`)."""
    if _lean(solver):
        field = lambda t, y: model.vector_field(t, y, args)
        ts = jnp.concatenate(groups)
        order = jnp.argsort(ts)
        end, ys, code, _ = rk_solve(
            field,
            y0,
            0.0,
            T,
            solver=solver,
            rtol=rtol,
            atol=atol,
            max_steps=max_steps,
            ts=ts[order],
        )
        ys = jnp.empty_like(ys).at[order].set(ys)
        sizes = [g.shape[0] for g in groups]
        cuts = [sum(sizes[: i + 1]) for i in range(len(sizes) - 1)]
        return jnp.split(ys, cuts), end, code == SUCCESSFUL
    sol = dfx.diffeqsolve(
        dfx.ODETerm(model.vector_field),
        solver,
        0.0,
        T,
        None,
        y0,
        args=args,
        saveat=dfx.SaveAt(subs=[dfx.SubSaveAt(ts=g) for g in groups] + [dfx.SubSaveAt(t1=True)]),
        stepsize_controller=dfx.PIDController(rtol=rtol, atol=atol),
        max_steps=max_steps,
        throw=False,
    )
    *saved, end = sol.ys
    return saved, end[-1], sol.result == dfx.RESULTS.successful


def _controlled_norm(error):
    """The error norm of a (state, variational matrix, quadrature) triple: the quadrature's
    error is not controlled (`_variational`)."""
    return optx.rms_norm(error[:2])


def _variational(model, y0, T, ts, args, solver, rtol, atol, max_steps):
    """``(states, monodromy, div_integral, code)``: the cycle's states at the times ``ts``,
    ``d phi_T / d y0`` from the variational equation ``Phi' = J Phi`` integrated beside the
    state, and ``int_0^T div F dt`` (Liouville: the log of the monodromy's determinant), in one
    solve (one solve to trace and compile instead of two).

    The step-size control sees the state and ``Phi``, not the divergence. ``Phi``: not
    ``jax.jacfwd`` of the flow, because forward-mode tangents ride on the primal's step sizes,
    which nothing bounds once a strongly contracting component has decayed to zero (it does,
    during the transient): an explicit solver then steps outside its stability region for that
    component and the tangent grows. Measured on a Hopf cycle times ``z' = -50 z`` (period
    2 pi, Dopri8, rtol 1e-12): ``jacfwd`` gave the multiplier -1.4e8 (status UNSTABLE) where
    the truth is 3e-137. Not the divergence: it is a quadrature along the state, and
    controlling it stalled stiff cycles (the smoothed belt at eps 1e-4: div ~ -38 / eps, and
    its sensitivity to the state ~1 / eps^2 kept an implicit solver's Newton from converging,
    200 000 steps for a period the state alone takes in 251).
    """
    n = model.n
    if _lean(solver, dfx.ForwardMode()):
        # One flat state (y, Phi, div); the norm over its first n + n^2 components, the saves
        # of its first n: the same steps as the diffeqsolve below.
        def flat_field(t, u):
            y, phi = u[:n], u[n : n + n * n].reshape(n, n)
            f = lambda yy: model.vector_field(t, yy, args)
            jac = jax.jacfwd(f)(y)
            return jnp.concatenate([f(y), (jac @ phi).reshape(-1), jnp.trace(jac)[None]])

        u0 = jnp.concatenate([y0, jnp.eye(n, dtype=y0.dtype).reshape(-1), jnp.zeros(1, y0.dtype)])
        end, states, code, _ = rk_solve(
            flat_field,
            u0,
            0.0,
            T,
            solver=solver,
            rtol=rtol,
            atol=atol,
            max_steps=max_steps,
            ts=ts,
            num_saved=n,
            num_controlled=n + n * n,
        )
        phi = end[n : n + n * n].reshape(n, n)
        return states, phi, end[-1], _solve_code(_as_result(code))

    def variational(t, u, args_):
        y, phi, _ = u
        f = lambda yy: model.vector_field(t, yy, args)
        jac = jax.jacfwd(f)(y)
        return f(y), jac @ phi, jnp.trace(jac)

    sol = dfx.diffeqsolve(
        dfx.ODETerm(variational),
        solver,
        0.0,
        T,
        None,
        (y0, jnp.eye(n, dtype=y0.dtype), jnp.zeros((), y0.dtype)),
        args=args,
        saveat=dfx.SaveAt(
            subs=[dfx.SubSaveAt(ts=ts, fn=lambda t, u, a: u[0]), dfx.SubSaveAt(t1=True)]
        ),
        stepsize_controller=dfx.PIDController(rtol=rtol, atol=atol, norm=_controlled_norm),
        adjoint=dfx.ForwardMode(),
        max_steps=max_steps,
        throw=False,
    )
    states, (_, phi, div) = sol.ys
    return states, phi[-1], div[-1], _solve_code(sol.result)


def _flow_error(model, y, T, args, solver, rtol, atol, max_steps):
    """About the global error of ``phi_T(y)`` at ``rtol``: its distance from the same flow at
    ``10 rtol``, which is ~8 times the error at ``rtol`` for Dopri8 or Kvaerno5 (error ~
    tol^(p/(p+1))), so an over-estimate by that factor. 0 where either integration fails.
    Returns ``(error, code)``, ``code`` the `CycleStatus` of the flow at ``rtol``."""
    # Not differentiated (it only sets the residual's units): no tangents into the solves.
    model, y, T, args = _nograd((model, y, T, args))
    # Both tolerances through one solve in a loop: one solve to trace and compile, not two
    # (each Dopri8 solve is ~0.5 s of XLA compilation in every cold process).
    scale = jnp.array([1.0, 10.0])

    def flow(k):
        end, res = _flow(model, y, T, args, solver, k * rtol, k * atol, max_steps, None)
        return end, _solve_code(res)

    # One after the other (lax.map), not vmapped: a batched while loop runs both sides of every
    # branch of the lean integration loop (ml1.ode: 1.1 s of XLA compilation against 0.7 s).
    ends, codes = jax.lax.map(flow, scale)
    err = jnp.linalg.norm(ends[0] - ends[1])
    ok = jnp.all(codes == CycleStatus.SUCCESS) & jnp.isfinite(err)
    return jnp.where(ok, err, 0.0), codes[0]


def _solve_code(result) -> Int[Array, ""]:
    """A diffrax result as a `CycleStatus`: SUCCESS, MAX_STEPS or SOLVER_FAILED."""
    return jnp.where(
        result == dfx.RESULTS.successful,
        CycleStatus.SUCCESS,
        jnp.where(
            result == dfx.RESULTS.max_steps_reached,
            CycleStatus.MAX_STEPS,
            CycleStatus.SOLVER_FAILED,
        ),
    )
