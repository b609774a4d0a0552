"""Event-driven integration of (piecewise-smooth) forced oscillators, with the flow's Jacobian.

Each smooth piece is one ``diffrax.diffeqsolve`` with the vector field of the current region and
a terminating ``diffrax.Event`` on the switching function ``h``; the crossing time is found by
Newton's method on the solver's dense output (exact to solver tolerance, not to a step). The solve
then restarts from the crossing in the other region. The Jacobian of the flow is carried as a
variational equation inside each piece and across each crossing by the saltation matrix

    S = I + (f_+ - f_-) grad(h)^T / (grad(h) . f_-),

so no derivative is taken through the event machinery (upstream gradients of post-event states
can be wrong, see DIFFRAX-NOTES.md).
"""

from __future__ import annotations

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array, Float, Int, PyTree

#: Status codes of one piecewise solve (``PiecewiseSolution.status``).
OK = 0
SOLVER_FAILED = 1  # max_steps or step-size collapse inside one piece
TOO_MANY_CROSSINGS = 2  # more than max_crossings switchings (chattering or grazing sliding)


class PiecewiseSolution(eqx.Module):
    """End state of an event-driven solve.

    Attributes:
        t: the time reached (``t1`` unless the solve failed).
        y: the state at ``t``.
        jac: ``d y(t) / d y(t0)`` (``(n, n)``; identity-sized zeros when not requested).
        region: the region (0 or 1) at ``t``.
        num_crossings: the number of switchings located.
        crossing_times: their times, in order (``(max_crossings,)``, NaN-padded).
        status: ``OK`` (0), ``SOLVER_FAILED`` (1) or ``TOO_MANY_CROSSINGS`` (2).
    """

    t: Float[Array, ""]
    y: Float[Array, " n"]
    jac: Float[Array, "n n"]
    region: Int[Array, ""]
    num_crossings: Int[Array, ""]
    crossing_times: Float[Array, " C"]
    status: Int[Array, ""]


def initial_region(model, y) -> Int[Array, ""]:
    h = model.switching_function(y)
    if h is None:
        return jnp.zeros((), dtype=int)
    return (h > 0).astype(int)


def _saltation(model, t, y, args, r_old, r_new):
    grad_h = jax.grad(model.switching_function)(y)
    f_minus = model.region_field(t, y, args, r_old)
    f_plus = model.region_field(t, y, args, r_new)
    denom = jnp.dot(grad_h, f_minus)
    # A grazing crossing (denom -> 0) has an unbounded saltation; keep it finite and let the
    # callers' closure checks report the failure rather than propagate inf.
    denom = jnp.where(jnp.abs(denom) > 1e-300, denom, 1e-300)
    return jnp.eye(y.shape[0]) + jnp.outer(f_plus - f_minus, grad_h) / denom


def piecewise_solve(
    model,
    y0: Float[Array, " n"],
    t0,
    t1,
    *,
    args: PyTree = None,
    solver: dfx.AbstractSolver = dfx.Dopri8(),
    rtol: float = 1e-12,
    atol: float = 1e-12,
    max_steps: int = 100_000,
    max_crossings: int = 64,
    jacobian: bool = False,
    saveat_ts: Float[Array, " K"] | None = None,
    max_dt=None,
):
    """Integrate ``model`` from ``(t0, y0)`` to ``t1 > t0``, piece by piece.

    Jittable and vmappable. ``jacobian=True`` also returns the flow's Jacobian (variational
    equation plus saltation matrices). ``saveat_ts`` (sorted times in ``[t0, t1]``) additionally
    returns the states there, as ``(solution, ys)``. ``max_dt`` caps the step (default: a 64th
    of the forcing period for piecewise models, so that short contacts are not stepped over;
    shorter contacts can still be missed, as by any event-detecting integrator).
    """
    n = y0.shape[0]
    smooth = model.switching_function(y0) is None
    t0 = jnp.asarray(t0, dtype=float)
    t1 = jnp.asarray(t1, dtype=float)

    def field(t, z, a):
        user_args, region = a
        y = z[0]
        f = model.region_field(t, y, user_args, region)
        if not jacobian:
            return (f, z[1])
        jf = jax.jacfwd(lambda yy: model.region_field(t, yy, user_args, region))(y)
        return (f, jf @ z[1])

    term = dfx.ODETerm(field)
    # A contact shorter than one step changes no sign at the step ends and would be missed: cap
    # the step at T_f / 64 (measured: at rtol 1e-9 Dopri8 otherwise steps over a 0.34-long
    # shallow contact and the trajectory is off by 0.5 ten periods later).
    if max_dt is None and not smooth:
        max_dt = getattr(model, "forcing_period", None)
        max_dt = None if max_dt is None else max_dt / 64
    controller = dfx.PIDController(rtol=rtol, atol=atol, dtmax=max_dt)

    def cond_fn(t, y, args, **kwargs):  # diffrax passes these by name
        region = args[1]
        inside = jnp.where(region == 1, 1.0, -1.0)
        # At the restart point h is +-1e-16: report the region's own sign there so that the
        # event does not fire again at once.
        return jnp.where(t == kwargs["t0"], inside, model.switching_function(y[0]))

    # Newton on the dense output converges quadratically, so its last step (< 1e-12 relative) is
    # far above the crossing time's actual error; tighter tolerances stall on rounding at t ~ 1e3.
    event = None if smooth else dfx.Event(cond_fn, root_finder=optx.Newton(rtol=1e-12, atol=1e-12))
    jac0 = jnp.eye(n) if jacobian else jnp.zeros((n, n))
    if saveat_ts is None:
        ts = t1[None]
    else:
        ts = jnp.asarray(saveat_ts, dtype=float)

    def cond(c):
        sol, _, done = c
        return (~done) & (sol.status == OK)

    def body(c):
        sol, ys, _ = c
        tsc = jnp.clip(ts, sol.t, t1)
        out = dfx.diffeqsolve(
            term,
            solver,
            sol.t,
            t1,
            None,
            (sol.y, sol.jac),
            args=(args, sol.region),
            saveat=dfx.SaveAt(subs=[dfx.SubSaveAt(ts=tsc), dfx.SubSaveAt(t1=True)]),
            stepsize_controller=controller,
            event=event,
            max_steps=max_steps,
            throw=False,
        )
        # The second SubSaveAt holds the end state (the event state if one fired); samples
        # after an event are inf.
        t_end = out.ts[1][-1]
        y_end, jac_end = out.ys[1][0][-1], out.ys[1][1][-1]
        fired = jnp.asarray(False) if smooth else jnp.any(jnp.asarray(out.event_mask))
        # A root find stalled by rounding ("nonlinear max steps") still returns its best iterate,
        # accurate to rounding: accept it when the event did fire.
        ok = (
            (out.result == dfx.RESULTS.successful)
            | (out.result == dfx.RESULTS.event_occurred)
            | (fired & (out.result == dfx.RESULTS.nonlinear_max_steps_reached))
        )
        new_region = jnp.where(fired, 1 - sol.region, sol.region)
        if jacobian and not smooth:
            S = _saltation(model, t_end, y_end, args, sol.region, new_region)
            jac_end = jnp.where(fired, S @ jac_end, jac_end)
        # Keep the samples this piece covers: [piece start, piece end], later pieces overwrite.
        covered = (ts >= sol.t) & (ts <= t_end)
        ys = jnp.where(covered[:, None], out.ys[0][0], ys)
        crossings = sol.num_crossings + fired.astype(int)
        idx = jnp.minimum(sol.num_crossings, max_crossings - 1)
        times = jnp.where(fired, sol.crossing_times.at[idx].set(t_end), sol.crossing_times)
        status = jnp.where(
            ~ok, SOLVER_FAILED, jnp.where(crossings > max_crossings, TOO_MANY_CROSSINGS, OK)
        )
        new = PiecewiseSolution(
            t=t_end,
            y=y_end,
            jac=jac_end,
            region=new_region,
            num_crossings=crossings,
            crossing_times=times,
            status=status,
        )
        done = ~fired | (t_end >= t1)
        return new, ys, done

    start = PiecewiseSolution(
        t=t0,
        y=y0,
        jac=jac0,
        region=initial_region(model, y0),
        num_crossings=jnp.zeros((), dtype=int),
        crossing_times=jnp.full(max_crossings, jnp.nan),
        status=jnp.zeros((), dtype=int),
    )
    ys0 = jnp.full((ts.shape[0], n), jnp.nan)
    sol, ys, _ = jax.lax.while_loop(cond, body, (start, ys0, jnp.asarray(False)))
    if saveat_ts is None:
        return sol
    return sol, ys
