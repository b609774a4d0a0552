"""The hybrid stick-slip limit cycle: period, stick fraction, Floquet multipliers, iPRC."""

from __future__ import annotations

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Float, Int

from .._aot import exported_jit
from .._cycle.phase_condition import AbstractPhaseCondition, MaximumOf
from .._cycle.result import LimitCycle
from .._hostchecks import no_host_checks
from .._interp import TWO_PI, PhaseJumps, hermite, linear
from .._results import AbstractCycle
from .._status import CycleStatus
from .events import hybrid_simulate, slip_segment
from .phase import event_phase
from .saltation import ift_event_correction, saltation_matrix

_MAX_ARCS = 8


class PaperReference(AbstractPhaseCondition):
    """The paper's phase convention (Sec. 4.1.1): phase zero is the state reached at time
    ``t_ref`` (200) by the trajectory from ``y0`` = (1, 1).

    Only for hybrid cycles (`find_limit_cycle` of the belt in event mode) and their phases; transients of the
    stick-slip oscillator end at the first landing on the belt, long before ``t_ref``.
    """

    y0: Float[Array, " 2"] = eqx.field(
        converter=lambda a: jnp.asarray(a, float), default=(1.0, 1.0)
    )
    t_ref: float = eqx.field(static=True, default=200.0)

    def g(self, model, y, args):  # pragma: no cover - not a crossing condition
        raise NotImplementedError("PaperReference is a reference state, not a crossing")


class HybridCycle(AbstractCycle):
    """The stick-slip limit cycle of a `BeltFriction` model in event mode.

    Phase ``theta = omega t`` in radians in [0, 2 pi), zero at ``y0`` (by default the maximum
    of ``x``, reached in slip just after release, as the core's `MaximumOf(0)`; or the paper's
    reference state, see `PaperReference`).

    Attributes:
        period: ``T`` (time units): slip arcs (event times) plus the exact stick time.
        y0: the state at phase zero.
        states, velocities: the cycle at the uniform phases ``theta`` (``num_points``, default
            5000 as the paper's T/5000) and the Filippov field there.
        Z: the hybrid infinitesimal PRC at ``theta`` (rad per unit state), from the adjoint
            equation on slip arcs with saltation matrices at the events; ``(omega / v, 0)`` on the
            stick segment (the phase advances by ``omega dx / v``; a velocity kick relaxes back
            onto the belt at no phase cost when it re-sticks, see docs/stick-slip.md).
        floquet_multipliers: ``(1, 0)``: the stick segment contracts the velocity exactly.
        monodromy: from the event-time (IFT) derivatives, ``-F(y*) grad t_release(y*)^T`` at the
            max-x point ``y*``; ``monodromy_saltation``: the product of slip-flow Jacobians and
            saltation matrices at the same point (the same arc Jacobians, from one variational
            solve per arc, composed the other way; both are checked against finite differences
            of the event-driven flow in tests/test_nonsmooth.py).
        stick_fraction: the fraction of the period spent stuck on the belt (exact).
        t_land, t_release: cycle times (from phase zero) of the landing on and release from the
            belt; ``x_land``, ``x_release`` the positions.
        status: a `CycleStatus` code: ``SUCCESS`` (0), or ``SOLVER_FAILED`` (5) where the
            trajectory from the release point did not land (as every cycle's status).
        event_theta: the phases (radians) of the events where ``Z`` jumps: slot 0 the release,
            slot ``i + 1`` the end of slip arc ``i`` (a slip reversal, or the landing for the
            last arc); NaN in unused slots (``num_arcs + 1`` are used).
        event_Z_before, event_Z_after, event_dZ_before, event_dZ_after: ``Z`` and
            ``dZ/dtheta`` just before and just after each event (`jumps` bundles them for
            `jaxphase.phase_response`'s piecewise interpolant, `PRC.evaluate`).
    """

    period: Float[Array, ""]
    y0: Float[Array, " 2"]
    states: Float[Array, "M 2"]
    velocities: Float[Array, "M 2"]
    Z: Float[Array, "M 2"]
    floquet_multipliers: Array
    monodromy: Float[Array, "2 2"]
    monodromy_saltation: Float[Array, "2 2"]
    stick_fraction: Float[Array, ""]
    t_land: Float[Array, ""]
    x_land: Float[Array, ""]
    t_release: Float[Array, ""]
    x_release: Float[Array, ""]
    num_arcs: Int[Array, ""]
    closure_error: Float[Array, ""]
    status: Int[Array, ""]
    event_theta: Float[Array, " K"]
    event_Z_before: Float[Array, "K 2"]
    event_Z_after: Float[Array, "K 2"]
    event_dZ_before: Float[Array, "K 2"]
    event_dZ_after: Float[Array, "K 2"]
    status_enum = CycleStatus  # (a class variable: prints ``status=SUCCESS``)

    @property
    def omega(self):
        return TWO_PI / self.period

    @property
    def num_points(self) -> int:
        return self.states.shape[0]

    @property
    def theta(self):
        return jnp.arange(self.num_points) * (TWO_PI / self.num_points)

    @property
    def jumps(self) -> PhaseJumps:
        """The events' phases and ``Z``'s one-sided values and slopes there, as a `PhaseJumps`."""
        return PhaseJumps(
            theta=self.event_theta,
            before=self.event_Z_before,
            after=self.event_Z_after,
            slope_before=self.event_dZ_before,
            slope_after=self.event_dZ_after,
        )

    @property
    def theta_land(self):
        """Phase of the landing point on the belt."""
        return jnp.mod(self.omega * self.t_land, TWO_PI)

    def state(self, theta):
        """Cycle state at ``theta`` (Hermite interpolation with exact slopes)."""
        return hermite(self.states, self.velocities / self.omega, jnp.asarray(theta, float))

    def prc(self, theta):
        """The hybrid iPRC ``Z(theta)`` (linear interpolation of the samples)."""
        return linear(self.Z, jnp.asarray(theta, float))

    def as_limit_cycle(self) -> LimitCycle:
        """The same cycle as a core `LimitCycle` (for the core's plotting and projection)."""
        return LimitCycle(
            period=self.period,
            y0=self.y0,
            states=self.states,
            velocities=self.velocities,
            Z=self.Z,
            floquet_multipliers=self.floquet_multipliers,
            monodromy=self.monodromy,
            status=self.status,
            closure_error=self.closure_error,
            normalisation_error=jnp.zeros(()),
        )


# -- arc discovery (values only) and differentiable recomposition --------------------------


def _discover(model, y_start, side0, dt_first, rtol, atol, max_steps):
    """Follow slip arcs from ``y_start`` until the block lands on the belt.

    Returns the arc sides and durations (``_MAX_ARCS`` slots), the number of arcs, and whether it
    landed. Values only: the differentiable chain is `_chain`.
    """
    model = jax.lax.stop_gradient(model)
    big = 10.0 * model.period_hint

    def cond(c):
        y, side, i, landed, ok, sides, durs = c
        return ~landed & ok & (i < _MAX_ARCS)

    def body(c):
        y, side, i, landed, ok, sides, durs = c
        te, ye, hit, ok_i, _ = slip_segment(
            model, y, 0.0, big, side, ts=None, rtol=rtol, atol=atol, max_steps=max_steps
        )
        lands = hit & (jnp.abs(model.spring(ye[0])) < model.mu)
        sides = sides.at[i].set(side)
        durs = durs.at[i].set(te)
        y = ye.at[1].set(model.v)
        return (y, -side, i + 1, lands, ok_i & hit, sides, durs)

    c0 = (
        y_start,
        side0,
        jnp.zeros((), int),
        jnp.zeros((), bool),
        jnp.ones((), bool),
        jnp.ones(_MAX_ARCS),
        jnp.zeros(_MAX_ARCS),
    )
    y, side, n, landed, ok, sides, durs = jax.lax.while_loop(cond, body, c0)
    del dt_first
    return sides, durs, n, landed & ok


def _arc_flow(model, y, side, dur, max_steps, adjoint=None):
    """Slip flow over a fixed duration (differentiable: fixed interval, no event). Reverse mode
    by default; pass ``adjoint=dfx.ForwardMode()`` under ``jacfwd``."""
    sol = dfx.diffeqsolve(
        dfx.ODETerm(lambda t, yy, s: model.slip_field(yy, s)),
        dfx.Dopri8(),
        0.0,
        dur,
        None,
        y,
        args=side,
        stepsize_controller=dfx.PIDController(rtol=1e-12, atol=1e-12),
        adjoint=dfx.RecursiveCheckpointAdjoint() if adjoint is None else adjoint,
        max_steps=max_steps,
        throw=False,
    )
    return sol.ys[-1]


def _arc_variational(model, y, side, dur, max_steps):
    """``(y_end, Phi)``: the slip flow over ``[0, dur]`` from ``y`` and its Jacobian
    ``d y_end / d y``, from the variational equation ``Phi' = J Phi`` integrated beside the state
    (one solve; the step control sees both). Reverse-differentiable (checkpointed adjoint)."""

    def vf(t, u, s):
        yy, phi = u
        f = lambda z: model.slip_field(z, s)
        return f(yy), jax.jacfwd(f)(yy) @ phi

    sol = dfx.diffeqsolve(
        dfx.ODETerm(vf),
        dfx.Dopri8(),
        0.0,
        dur,
        None,
        (y, jnp.eye(2, dtype=y.dtype)),
        args=side,
        stepsize_controller=dfx.PIDController(rtol=1e-12, atol=1e-12),
        max_steps=max_steps,
        throw=False,
    )
    return sol.ys[0][-1], sol.ys[1][-1]


def _pieces(model, y_rel, t_max, sides, durs, n_arcs, max_steps):
    """Walk the cycle from the release point ``y_rel`` in ``_MAX_ARCS + 1`` pieces: release to
    the maximum of ``x`` (``t_max`` into the first arc), the rest of the first arc, then the
    other arcs; one variational solve per piece (`_arc_variational`).

    Returns ``t_slip`` (the slip time, each event time corrected to first order by the implicit
    function theorem, `ift_event_correction`: differentiable), ``x_land``, and per piece its
    side, end state (velocity set to the belt's at an event), flow Jacobian, the slip field just
    before its end, and whether it is active."""
    v = model.v
    p_sides = jnp.concatenate([sides[:1], sides])
    p_durs = jnp.concatenate([t_max[None], durs.at[0].add(-t_max)])
    idx = jnp.arange(_MAX_ARCS + 1)

    def step(carry, inp):
        y, t_acc = carry
        side, dur, i = inp
        active = i < n_arcs + 1
        ye, phi = _arc_variational(model, y, side, jnp.where(active, dur, 0.0), max_steps)
        f = model.slip_field(ye, side)
        event = active & (i > 0)  # every piece but the first ends on the belt's velocity
        g = jnp.where(event, side * (ye[1] - v), 0.0)
        dg = jnp.where(event, side * f[1], 1.0)
        dt = ift_event_correction(g, dg)
        y_next = jnp.where(event, (ye + f * dt).at[1].set(v), ye)
        t_next = t_acc + jnp.where(active, dur, 0.0) + jnp.where(event, dt, 0.0)
        y_end = jnp.where(event, ye.at[1].set(v), ye)
        return (jnp.where(active, y_next, y), t_next), (y_end, phi, f, active)

    (y_land, t_slip), (ends, jacs, fields, active) = jax.lax.scan(
        step, (y_rel, jnp.zeros(())), (p_sides, p_durs, idx)
    )
    return t_slip, y_land[0], (p_sides, ends, jacs, fields, active)


def _chain(model, y_start, sides, durs, n_arcs, max_steps, adjoint=None):
    """Total slip time and landing position from ``y_start``, differentiable in the model's
    parameters and in ``y_start``: each arc end is corrected to first order by the implicit
    function theorem (`ift_event_correction`)."""
    durs = jax.lax.stop_gradient(durs)

    def step(carry, inp):
        y, t_acc = carry
        side, dur, i = inp
        active = i < n_arcs
        ye = _arc_flow(model, y, side, jnp.where(active, dur, 0.0), max_steps, adjoint)
        f = model.slip_field(ye, side)
        g = jnp.where(active, side * (ye[1] - model.v), 0.0)
        dg = jnp.where(active, side * f[1], 1.0)
        dt = ift_event_correction(g, dg)
        yc = (ye + f * dt).at[1].set(model.v)
        return (jnp.where(active, yc, y), jnp.where(active, t_acc + dur + dt, t_acc)), None

    (y_land, t_slip), _ = jax.lax.scan(
        step, (y_start, jnp.zeros(())), (sides, durs, jnp.arange(_MAX_ARCS))
    )
    return t_slip, y_land[0]


@exported_jit
@no_host_checks
def hybrid_period(
    model, *, rtol: float = 1e-12, atol: float = 1e-12, max_steps: int = 4096
) -> Float[Array, ""]:
    """The period of the stick-slip cycle (release to release), differentiable in the model's
    parameters by the implicit function theorem at each event (not autodiff through events).

    Example:
        >>> jax.grad(lambda k: jp.hybrid_period(jp.BeltFriction(k=k)))(1000.0)
    """
    y_rel = jnp.stack([model.x_release, model.v])
    sides, durs, n, _ = _discover(model, y_rel, -1.0, 0.0, rtol, atol, max_steps)
    t_slip, x_land = _chain(model, y_rel, sides, durs, n, max_steps)
    return t_slip + (model.x_release - x_land) / model.v


def _first_zero_of_velocity(model, y_rel, rtol, atol, max_steps):
    """Cycle time after release where ``xd`` falls through 0 (the maximum of ``x``)."""

    def cond(t, y, args, *, t0, **kwargs):
        return jnp.where(t == t0, 1.0, y[1])

    sol = dfx.diffeqsolve(
        dfx.ODETerm(lambda t, y, s: model.slip_field(y, s)),
        dfx.Dopri8(),
        0.0,
        10 * model.period_hint,
        None,
        y_rel,
        args=-1.0,
        stepsize_controller=dfx.PIDController(rtol=rtol, atol=atol),
        event=dfx.Event(cond, root_finder=optx.Newton(rtol=rtol, atol=atol), direction=False),
        max_steps=max_steps,
        throw=False,
    )
    return sol.ts[-1], sol.ys[-1]


# -- adjoint iPRC ----------------------------------------------------------------------------


def _adjoint_arc(model, y_end, z_end, side, dur, t_query, rtol, atol, max_steps):
    """Integrate state and adjoint ``dZ/dt = -J^T Z`` backward over a slip arc ending at
    ``y_end``, ``Z = z_end``; return Z at arc-local times ``t_query`` (clipped to [0, dur])."""

    def vf(t, yz, s):
        y, z = yz[:2], yz[2:]
        f, vjp = jax.vjp(lambda yy: model.slip_field(yy, s), y)
        return jnp.concatenate([f, -vjp(z)[0]])

    tq = jnp.clip(t_query, 0.0, dur)[::-1]
    sol = dfx.diffeqsolve(
        dfx.ODETerm(vf),
        dfx.Dopri8(),
        dur,
        0.0,
        None,
        jnp.concatenate([y_end, z_end]),
        args=side,
        stepsize_controller=dfx.PIDController(rtol=rtol, atol=atol),
        saveat=dfx.SaveAt(ts=jnp.concatenate([tq, jnp.zeros(1)])),
        max_steps=max_steps,
        throw=False,
    )
    return sol.ys[:-1, 2:][::-1], sol.ys[-1, 2:]


@exported_jit
@no_host_checks
def _build(model, phase_shift, num_points, rtol, atol, max_steps):
    v = model.v
    y_rel = jnp.stack([model.x_release, v])
    sides, durs, n, landed = _discover(model, y_rel, -1.0, 0.0, rtol, atol, max_steps)

    # Phase zero (default): the maximum of x, in the first arc after release.
    t_max, y_max = _first_zero_of_velocity(model, y_rel, rtol, atol, max_steps)
    t_max = jnp.where(t_max < durs[0], t_max, 0.0)
    y_max = jnp.where(t_max > 0, y_max, y_rel)
    t_slip, x_land, pieces = _pieces(model, y_rel, t_max, sides, durs, n, max_steps)
    t_stick = (model.x_release - x_land) / v
    T = t_slip + t_stick
    omega = TWO_PI / T
    s0 = t_max + phase_shift / omega  # cycle time (from release) of phase zero

    # Samples at uniform phase, from an event-driven run started at the release point.
    ts = jnp.mod(s0 + jnp.arange(num_points) * (T / num_points), T)
    order = jnp.argsort(ts)
    run = hybrid_simulate(model, y_rel[None], 1.0001 * T + 1.0, ts=ts[order], rtol=rtol, atol=atol)
    states = jnp.zeros((num_points, 2)).at[order].set(run.ys[0])
    velocities = jax.vmap(model.filippov_field)(states)
    y0 = states[0]

    # Monodromy at the max-x point, from the pieces' flow Jacobians composed two ways.
    e_u = jnp.array([0.0, 1.0])
    stick_f = jnp.stack([v, 0.0])

    def event_saltation(ye, side, i):
        # At the end of arc i: the landing (the last arc), slip -> stick field (v, 0);
        # otherwise a crossing to the other side.
        f_minus = model.slip_field(ye, side)
        f_plus = jnp.where(i == n - 1, stick_f, model.slip_field(ye, -side))
        return saltation_matrix(f_minus, f_plus, e_u)

    def compose(carry, inp):
        # (a) the gradient of the time to release by the IFT at each event, (b) the product of
        # flow Jacobians and saltation matrices, both from y_max (pieces 1..n).
        d, grad_t, m_b = carry
        side, ye, jac, f, on, i = inp
        d_e = jac @ d
        dt = -d_e[1] / f[1]
        d_new = (d_e + jnp.outer(f, dt)).at[1].set(0.0)
        m_new = event_saltation(ye, side, i - 1) @ jac @ m_b  # piece i ends arc i - 1
        keep = on & (i > 0)
        return (
            jnp.where(keep, d_new, d),
            jnp.where(keep, grad_t + dt, grad_t),
            jnp.where(keep, m_new, m_b),
        ), None

    (d, grad_t, m_b), _ = jax.lax.scan(
        compose,
        (jnp.eye(2), jnp.zeros(2), jnp.eye(2)),
        (*pieces, jnp.arange(_MAX_ARCS + 1)),
    )
    ends, jacs = pieces[1], pieces[2]
    grad_tr = grad_t - d[0] / v
    f_max = model.slip_field(y_max, -1.0)
    mono = -jnp.outer(f_max, grad_tr)
    # Release: stick field (v, 0) -> slip, on h = x - x_release; then release -> max (piece 0).
    f_slip_rel = model.slip_field(y_rel, -1.0)
    salt_rel = saltation_matrix(stick_f, f_slip_rel, jnp.array([1.0, 0.0]))
    m_b = jacs[0] @ salt_rel @ m_b

    mults = jnp.linalg.eigvals(jax.lax.stop_gradient(mono))
    mults = mults[jnp.argsort(-jnp.abs(mults))]

    # Hybrid iPRC by the adjoint, at the sorted sample times (cycle time from release).
    tc = ts[order]
    z_stick = jnp.stack([omega / v, 0.0])
    starts = jnp.concatenate([jnp.zeros(1), jnp.cumsum(durs)[:-1]])

    y_ends = ends[1:]  # the arc ends (velocity on the belt's)
    idx = jnp.arange(_MAX_ARCS)

    # Backward from the landing, Z(land-) = S_land^T Z_stick; at a crossing Z- = S^T Z+.
    def adj_step(carry, inp):
        z_plus, Z = carry
        side, dur, start, ye, i = inp
        active = i < n
        z_minus = event_saltation(ye, side, i).T @ z_plus
        dur = jnp.where(active, dur, 0.0)
        z_q, z_start = _adjoint_arc(
            model, ye, z_minus, side, dur, tc - start, rtol, atol, max_steps
        )
        inside = active & (tc >= start) & (tc <= start + dur)
        Z = jnp.where(inside[:, None], z_q, Z)
        return (jnp.where(active, z_start, z_plus), Z), (z_minus, z_start)

    Z0 = jnp.broadcast_to(z_stick, (num_points, 2))
    (_, Z), (z_ends, z_starts) = jax.lax.scan(
        adj_step, (z_stick, Z0), (sides, durs, starts, y_ends, idx), reverse=True
    )
    Z = jnp.zeros((num_points, 2)).at[order].set(Z)
    jumps = _event_jumps(model, y_rel, sides, durs, starts, y_ends, n, z_ends, z_starts, omega)
    jumps = eqx.tree_at(lambda j: j.theta, jumps, jnp.mod(omega * (jumps.theta - s0), TWO_PI))
    closure = jnp.abs(T - (t_slip + t_stick))
    status = jnp.where(landed & jnp.isfinite(T), CycleStatus.SUCCESS, CycleStatus.SOLVER_FAILED)
    t_land = jnp.mod(t_slip - s0, T)
    t_release = jnp.mod(T - s0, T)
    return HybridCycle(
        period=T,
        y0=y0,
        states=states,
        velocities=velocities,
        Z=Z,
        floquet_multipliers=mults,
        monodromy=mono,
        monodromy_saltation=m_b,
        stick_fraction=t_stick / T,
        t_land=t_land,
        x_land=x_land,
        t_release=t_release,
        x_release=model.x_release,
        num_arcs=n,
        closure_error=closure,
        status=status,
        event_theta=jumps.theta,
        event_Z_before=jumps.before,
        event_Z_after=jumps.after,
        event_dZ_before=jumps.slope_before,
        event_dZ_after=jumps.slope_after,
    )


def _event_jumps(model, y_rel, sides, durs, starts, y_ends, n, z_ends, z_starts, omega):
    """The iPRC's one-sided values and slopes at the cycle's events, as a `PhaseJumps` whose
    ``theta`` holds, for now, the event times from the release: slot 0 the release (stick ->
    slip), slot ``i + 1`` the end of slip arc ``i`` (a slip reversal, or the landing for the
    last arc); unused slots NaN. On the stick segment ``Z = (omega / v, 0)`` is constant (slope
    0); on a slip arc of side ``s`` the slope is the adjoint equation's, ``dZ/dtheta = -J_s^T Z
    / omega`` with the side's own field (continued to the surface, where the event is)."""
    z_stick = jnp.stack([omega / model.v, 0.0])
    zero = jnp.zeros(2)

    def slope(y, side, z):
        _, vjp = jax.vjp(lambda yy: model.slip_field(yy, side), y)
        return -vjp(z)[0] / omega

    k = jnp.arange(_MAX_ARCS)
    last = k == n - 1
    # after the end of arc i: the next arc's start, or the stick segment after the landing
    z_next = jnp.concatenate([z_starts[1:], z_stick[None]])
    after = jnp.where(last[:, None], z_stick, z_next)
    s_before = jax.vmap(slope)(y_ends, sides, z_ends)
    s_after = jnp.where(last[:, None], zero, jax.vmap(slope)(y_ends, -sides, after))
    t = jnp.concatenate([jnp.zeros(1), starts + durs])
    used = jnp.concatenate([jnp.ones(1, bool), k < n])
    return PhaseJumps(
        theta=jnp.where(used, t, jnp.nan),
        before=jnp.concatenate([z_stick[None], z_ends]),
        after=jnp.concatenate([z_starts[:1], after]),
        slope_before=jnp.concatenate([zero[None], s_before]),
        slope_after=jnp.concatenate([slope(y_rel, sides[0], z_starts[0])[None], s_after]),
    )


def hybrid_cycle(
    model,  # a BeltFriction
    *,
    phase_condition: AbstractPhaseCondition = MaximumOf(0),
    num_points: int = 5000,
    rtol: float = 1e-12,
    atol: float = 1e-12,
    max_steps: int = 16_384,
    throw: bool = True,
) -> HybridCycle:
    """The stick-slip limit cycle of a `BeltFriction` model (event mode), by its return map.

    Every stick ends at the release point ``(x_release, v)``, so the stick segment is a
    section on which the return map is constant: the cycle is the event-driven trajectory from
    the release point to the next release (slip arcs ending at events located by Newton's
    method, exact stick). No shooting is needed and the cycle is exact to the solver tolerance.
    Its period is differentiable (see `hybrid_period`).

    Arguments:
        model: a `BeltFriction` (its mode is ignored).
        phase_condition: `MaximumOf(0)` (default, the core's convention: maximum of ``x``) or
            `PaperReference()` (the paper's: state at t = 200 from (1, 1)).
        num_points: phase samples (default 5000: the paper's T/5000).
        rtol, atol, max_steps: slip-arc integration settings.
        throw: raise ``RuntimeError`` if the trajectory from the release point never lands.

    ``jp.find_limit_cycle(BeltFriction())`` (event mode) calls it; ``find_hybrid_cycle`` is its
    deprecated alias.

    Example:
        >>> cyc = jp.find_limit_cycle(jp.BeltFriction())
        >>> float(cyc.period), float(cyc.stick_fraction)   # 1.613632820..., 0.936793...
    """
    # (No isinstance: this module lies below belt_friction.py, whose class calls it.)
    if not callable(getattr(model, "slip_field", None)):
        raise ValueError(f"model must be a BeltFriction, got {type(model).__name__}")
    if num_points < 16:
        raise ValueError(f"num_points must be >= 16, got {num_points}")
    if isinstance(phase_condition, PaperReference):
        base = _build(model, jnp.zeros(()), num_points, rtol, atol, max_steps)

        run = hybrid_simulate(
            model, phase_condition.y0[None], phase_condition.t_ref, rtol=rtol, atol=atol
        )
        shift = event_phase(model, base, run.y, rtol=rtol, atol=atol).phase[0]
    elif isinstance(phase_condition, MaximumOf) and phase_condition.index == 0:
        shift = jnp.zeros(())
    else:
        raise ValueError(
            "phase_condition must be MaximumOf(0) or PaperReference() for a hybrid cycle, got "
            f"{phase_condition!r}"
        )
    cyc = _build(model, shift, num_points, rtol, atol, max_steps)
    if throw and int(cyc.status) != 0:
        raise RuntimeError(
            "find_limit_cycle: the trajectory from the release point did not land on the belt "
            f"within {_MAX_ARCS} slip arcs (model: {model})"
        )
    return cyc


def period_from_crossings(
    model,  # a BeltFriction
    y0=(1.0, 1.0),
    *,
    x_section: float = 1.04,
    num_cycles: int = 100,
    num_transient: int = 10,
    rtol: float = 1e-11,
    atol: float = 1e-11,
) -> Float[Array, ""]:
    """The paper's period estimate: mean interval between the crossings of the point
    ``(x_section, v)`` (on the stick segment) over ``num_cycles`` cycles of the event-driven
    trajectory from ``y0``, after dropping the first ``num_transient`` crossings.

    Each crossing time is exact to the event tolerance: the trajectory is followed from landing
    to landing (event-driven), and on the stick segment ``x`` is linear in time.

    Example:
        >>> jp.period_from_crossings(jp.BeltFriction())   # 1.6136328...
    """
    v, x_rel = float(model.v), float(model.x_release)
    y = jnp.asarray(y0, float)[None]
    t, crossings = 0.0, []
    big = 100.0 * float(model.period_hint)
    while len(crossings) < num_transient + num_cycles + 1:
        run = hybrid_simulate(model, y, big, stop_at_land=True, rtol=rtol, atol=atol)
        if int(run.status[0]) != 0:
            raise RuntimeError("period_from_crossings: the trajectory did not land on the belt")
        t_land, x_land = t + float(run.t_land[0]), float(run.x_land[0])
        if x_land <= x_section:
            crossings.append(t_land + (x_section - x_land) / v)
        # Continue from the release point (the stick is exact).
        t = t_land + (x_rel - x_land) / v
        y = jnp.array([[x_rel, v]])
    tc = np.asarray(crossings[num_transient:])
    return jnp.asarray(np.mean(np.diff(tc)))
