"""Exact asymptotic phase of the stick-slip oscillator in event mode."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from .._interp import TWO_PI
from .._results import AbstractPhaseResult
from .._sharding import resolve_devices
from .._status import PhaseStatus
from .events import hybrid_simulate
from .landing import first_landing


class HybridPhase(AbstractPhaseResult):
    """Asymptotic phases of the belt in event mode (`jaxphase.asymptotic_phase`; batch shape of
    the input).

    Attributes:
        phase: radians in [0, 2 pi), zero at ``cycle.y0``; NaN unless ``status == 0``.
        status: a `PhaseStatus` code (``CONVERGED``: landed on the belt, phase exact; or
            ``MAX_TIME``, ``DIVERGED``, ``INVALID_INPUT``, ``SOLVER_FAILED``,
            ``MAX_SEGMENTS``).
        t_land, x_land: time and position of the first landing on the belt (NaN unless
            ``status == 0``; ``t_land = 0`` for a state that starts stuck).
    """

    phase: Float[Array, "*batch"]
    status: Int[Array, "*batch"]
    t_land: Float[Array, "*batch"]
    x_land: Float[Array, "*batch"]
    status_enum = PhaseStatus  # (a class variable: prints ``status={CONVERGED: ...}``)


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


def event_phase(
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
    method: str = "kernel",
) -> HybridPhase:
    """Exact asymptotic phase of every state in ``y0s`` (event mode).

    Each trajectory is integrated event-driven only until it first lands on the belt; its phase
    then follows exactly from the landing time and position (`phase_of_landing`). Phase jumps
    are resolved to the solver tolerance, not smeared by a grid or a convergence criterion.

    Method (``method="kernel"``, default; ``jaxphase/_nonsmooth/landing.py``): one compiled
    loop over steps for the whole batch, every point with its own adaptive Dopri8 step (diffrax's
    tableau and I-controller, RMS error norm), time, slip side and status, as in
    `asymptotic_phase`. A step that ends beyond the switching surface ``xd = v`` is retried from
    its start with shorter lengths (Newton on ``side * (xd - v)`` inside the bracket of lengths
    on either side, each trial a full Dopri8 step) until the surface is hit to round-off; there
    Eq. 9's rule lands the point (``|k (1 - x)| < mu``) or sends it across. Points are fed to the
    lanes from a queue, so slow points do not hold the batch. Accuracy at the defaults
    (rtol = atol = 1e-11): phases agree with the diffrax event path to 2e-9 rad and with a
    scipy DOP853 event loop to 1e-9 rad, with the same statuses but for one point 1e-4 from the
    unstable slip equilibrium that the diffrax path fails on (200 x 200 map over x in [0, 2],
    xd in [-3, 3]; benchmarks/results/nonsmooth.md, tests/test_nonsmooth_landing.py). Near
    that equilibrium, and far out near the unstable large oscillation, the phase itself is
    ill-conditioned (errors of ~3e-7 rad at 1e-6 from the equilibrium, in both paths).
    ``method="diffrax"``: the older path, `hybrid_simulate` with ``stop_at_land=True`` (diffrax
    solves with a diffrax ``Event`` per slip segment, vmapped; 24x slower on the 200 x 200
    map), kept for comparison.

    Arguments:
        model: a `BeltFriction`; cycle: its `HybridCycle`.
        y0s: states ``(x, xd)``, shape ``(..., 2)``.
        t_max: give up (``MAX_TIME``) after this time (default 60 periods).
        rtol, atol: the step-size controller's tolerances.
        max_steps: steps (accepted, rejected and event-location trials) per slip arc before
            ``SOLVER_FAILED``; a step size below 1e-12 ``period_hint`` is ``SOLVER_FAILED``.
        max_segments, escape_amplitude, devices: see `hybrid_simulate` (``devices="all"``
            shards the batch; every point is integrated on its own, so results equal one
            device's).
        method: ``"kernel"`` or ``"diffrax"`` (above).

    Returns:
        A `HybridPhase`; ``status`` per point, a `PhaseStatus` code: ``CONVERGED`` (landed;
        phase exact to solver tolerance), ``MAX_TIME`` (no landing by ``t_max``), ``DIVERGED``
        (beyond ``escape_amplitude``), ``INVALID_INPUT`` (NaN/inf row), ``SOLVER_FAILED``
        (``max_steps``, step-size underflow, non-finite arithmetic, an event not located),
        ``MAX_SEGMENTS`` (``max_segments`` crossings). Phase, ``t_land`` and ``x_land`` are NaN
        unless ``CONVERGED``; a state that starts stuck lands at ``t = 0``.

    Example:
        >>> model = jp.BeltFriction(); cyc = jp.find_limit_cycle(model)
        >>> jp.asymptotic_phase(model, cyc, jnp.array([[0.5, 0.0], [1.0, 1.0]])).phase
    """
    y0s = jnp.asarray(y0s, dtype=float)
    if t_max is None:
        t_max = 60.0 * float(cycle.period)
    if method == "diffrax":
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
        status, t_land, x_land = run.status, run.t_land, run.x_land
    elif method == "kernel":
        if y0s.ndim == 0 or y0s.shape[-1] != 2:
            raise ValueError(f"y0s must have shape (..., 2), got {y0s.shape}")
        _check(t_max=t_max, rtol=rtol, atol=atol, escape_amplitude=escape_amplitude)
        for name, v in (("max_steps", max_steps), ("max_segments", max_segments)):
            if not (int(v) == v and v >= 1):
                raise ValueError(f"{name} must be an integer >= 1, got {v}")
        batch = y0s.shape[:-1]
        status, t_land, x_land, _ = first_landing(
            model,
            y0s.reshape(-1, 2),
            t_max,
            rtol=rtol,
            atol=atol,
            max_steps=int(max_steps),
            max_segments=int(max_segments),
            escape_amplitude=escape_amplitude,
            place=resolve_devices(devices),
        )
        status, t_land, x_land = (a.reshape(batch) for a in (status, t_land, x_land))
    else:
        raise ValueError(f"method must be 'kernel' or 'diffrax', got {method!r}")
    # The run's HybridStatus codes are PhaseStatus's for the same names (OK = CONVERGED = 0:
    # landed), so they are the phase's status as they are (tests/test_status.py).
    ok = status == PhaseStatus.CONVERGED
    th = phase_of_landing(model, cycle, t_land, x_land)
    return HybridPhase(
        phase=jnp.where(ok, th, jnp.nan),
        status=status,
        t_land=jnp.where(ok, t_land, jnp.nan),
        x_land=jnp.where(ok, x_land, jnp.nan),
    )


def _check(**values):
    """`ValueError` naming a setting that is not a positive number (traced values pass)."""
    for name, v in values.items():
        if not isinstance(v, jax.core.Tracer) and not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive number, got {v}")
