"""Exact asymptotic phase of the stick-slip oscillator in event mode."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float, Int

from .._interp import TWO_PI
from .events import HybridStatus, hybrid_simulate


class HybridPhase(eqx.Module):
    """Asymptotic phases from `hybrid_phase` (batch shape of the input).

    Attributes:
        phase: radians in [0, 2 pi), zero at ``cycle.y0``; NaN unless ``status == 0``.
        status: a `HybridStatus` code (0: landed on the belt, phase exact).
        t_land, x_land: time and position of the first landing on the belt.
    """

    phase: Float[Array, "*batch"]
    status: Int[Array, "*batch"]
    t_land: Float[Array, "*batch"]
    x_land: Float[Array, "*batch"]


def phase_of_landing(model, cycle, t_land, x_land):
    """Phase of a trajectory that lands on the belt at ``x_land`` at time ``t_land``.

    Once stuck, a trajectory has forgotten its velocity: it moves with the belt and joins the
    cycle's stick segment, reaching the cycle's landing point ``x_L`` after ``(x_L - x_land) / v``
    (negative if it landed further along). So its asymptotic phase is exactly
    ``theta_L + omega ((x_land - x_L) / v - t_land)``, with no asymptotic convergence loop.
    """
    th = cycle.theta_land + cycle.omega * ((x_land - cycle.x_land) / model.v - t_land)
    th = jnp.mod(th, TWO_PI)
    return jnp.where(th >= TWO_PI, 0.0, th)


def hybrid_phase(
    model,
    cycle,
    y0s: Float[ArrayLike, "*batch 2"],
    *,
    t_max: float | None = None,
    rtol: float = 1e-11,
    atol: float = 1e-11,
    max_steps: int = 16_384,
    max_segments: int = 4096,
    escape_amplitude: float = 10.0,
    devices=None,
) -> HybridPhase:
    """Exact asymptotic phase of every state in ``y0s`` (event mode).

    Each trajectory is integrated event-driven only until it first lands on the belt (one
    compiled, vmapped call for the whole batch); its phase then follows exactly from the
    landing time and position (`phase_of_landing`). Phase jumps are resolved to the solver
    tolerance, not smeared by a grid or a convergence criterion.

    Arguments:
        model: a `BeltFriction`; cycle: its `HybridCycle`.
        y0s: states ``(x, xd)``, shape ``(..., 2)``.
        t_max: give up (``MAX_TIME``) after this time (default 60 periods).
        rtol, atol, max_steps, max_segments, escape_amplitude, devices: see
            `hybrid_simulate` (``devices="all"`` shards the batch; results equal to round-off).

    Example:
        >>> model = jp.BeltFriction(); cyc = jp.find_hybrid_cycle(model)
        >>> jp.hybrid_phase(model, cyc, jnp.array([[0.5, 0.0], [1.0, 1.0]])).phase
    """
    y0s = jnp.asarray(y0s, dtype=float)
    if t_max is None:
        t_max = 60.0 * float(cycle.period)
    run = hybrid_simulate(
        model,
        y0s,
        t_max,
        stop_at_land=True,
        rtol=rtol,
        atol=atol,
        max_steps=max_steps,
        max_segments=max_segments,
        escape_amplitude=escape_amplitude,
        devices=devices,
    )
    th = phase_of_landing(model, cycle, run.t_land, run.x_land)
    ok = run.status == HybridStatus.OK
    return HybridPhase(
        phase=jnp.where(ok, th, jnp.nan), status=run.status, t_land=run.t_land, x_land=run.x_land
    )
