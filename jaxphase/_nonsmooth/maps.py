"""Phase maps over the (x, xd) plane and the response to x -> eta x (paper Figs. 10, 11)."""

from __future__ import annotations

import time

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from .._interp import TWO_PI
from .._status import PhaseStatus
from .events import HybridStatus, hybrid_simulate
from .phase import hybrid_phase

_TO_PHASE_STATUS = {
    HybridStatus.OK: PhaseStatus.CONVERGED,
    HybridStatus.MAX_TIME: PhaseStatus.MAX_TIME,
    HybridStatus.DIVERGED: PhaseStatus.DIVERGED,
    HybridStatus.INVALID_INPUT: PhaseStatus.INVALID_INPUT,
    HybridStatus.SOLVER_FAILED: PhaseStatus.SOLVER_FAILED,
    HybridStatus.MAX_SEGMENTS: PhaseStatus.SOLVER_FAILED,
}


def to_phase_status(status) -> np.ndarray:
    """`HybridStatus` codes -> `PhaseStatus` codes (``MAX_SEGMENTS`` becomes ``SOLVER_FAILED``)."""
    s = np.asarray(status)
    out = np.full(s.shape, int(PhaseStatus.SOLVER_FAILED))
    for h, p in _TO_PHASE_STATUS.items():
        out[s == h] = int(p)
    return out


def hybrid_phase_map(
    model, cycle, x: Float[ArrayLike, " nx"], y: Float[ArrayLike, " ny"], **kwargs
):
    """Exact asymptotic phase of the event-mode oscillator on the grid ``x`` by ``y`` (= xd).

    One compiled, vmapped event-driven call for the whole grid (`hybrid_phase`): each point is
    integrated until it lands on the belt, and its phase follows exactly from the landing. The
    abrupt transitions of the map (paper Fig. 10) are therefore located to solver tolerance
    between grid points, not smeared. Returns a `jaxphase.PhaseMap` (phase in radians in
    [0, 2 pi), zero at ``cycle.y0``; ``PhaseStatus`` codes, with chattering (``MAX_SEGMENTS``)
    reported as ``SOLVER_FAILED``; ``meta["hybrid_status"]`` counts the original codes).

    Example:
        >>> pm = jp.hybrid_phase_map(model, cyc, np.linspace(0, 2, 200), np.linspace(-3, 3, 200))
        >>> jp.plot.phase_map(pm, cyc.as_limit_cycle())
    """
    from .._isochron import PhaseMap

    xs, ys = np.asarray(x, float), np.asarray(y, float)
    if xs.ndim != 1 or ys.ndim != 1:
        raise ValueError(f"x and y must be 1-D, got shapes {xs.shape} and {ys.shape}")
    X, Y = np.meshgrid(xs, ys)
    pts = np.stack([X, Y], -1)
    t0 = time.perf_counter()
    res = hybrid_phase(model, cycle, pts, **kwargs)
    phase = np.asarray(res.phase)
    wall = time.perf_counter() - t0
    hs = np.asarray(res.status)
    meta = {
        "model": "BeltFriction",
        "mode": "event",
        "period": float(cycle.period),
        "method": "event-driven until landing on the belt (exact phase)",
        "seconds": wall,
        "hybrid_status": {s.name: int(np.sum(hs == s)) for s in HybridStatus if np.any(hs == s)},
        **{k: float(v) for k, v in kwargs.items() if isinstance(v, (int, float))},
    }
    return PhaseMap(
        x=jnp.asarray(xs),
        y=jnp.asarray(ys),
        phase=jnp.asarray(phase),
        status=jnp.asarray(to_phase_status(hs)),
        labels=("x", "xd"),
        meta=meta,
    )


def smooth_phase_map(model, cycle, x, y, **kwargs):
    """The same map for the smoothed mode, by the core's `jaxphase.asymptotic_phase` (the
    smoothed model is an ordinary ODE). ``kwargs`` go to `asymptotic_phase` (e.g. a stiff
    ``solver``)."""
    import jaxphase as jp

    from .._isochron import PhaseMap

    xs, ys = np.asarray(x, float), np.asarray(y, float)
    X, Y = np.meshgrid(xs, ys)
    t0 = time.perf_counter()
    res = jp.asymptotic_phase(model, cycle, np.stack([X, Y], -1), **kwargs)
    wall = time.perf_counter() - t0
    meta = {
        "model": "BeltFriction",
        "mode": "smooth",
        "eps": float(model.eps),
        "period": float(cycle.period),
        "seconds": wall,
        "method": "jaxphase.asymptotic_phase",
    }
    return PhaseMap(
        x=jnp.asarray(xs),
        y=jnp.asarray(ys),
        phase=jnp.asarray(res.phase),
        status=jnp.asarray(res.status),
        labels=("x", "xd"),
        meta=meta,
    )


class EtaResponse(eqx.Module):
    """Phase response to ``x -> eta x`` (paper Fig. 11b).

    Attributes:
        eta: the perturbation factors.
        phase: asymptotic phase after the perturbation (radians in [0, 2 pi), in the cycle's
            convention; with `PaperReference` this is the paper's phase).
        shift: ``phase - phase_unperturbed`` wrapped to (-pi, pi].
        status: `HybridStatus` codes.
        y_perturbed: the state just before the kick.
        eta_period_linear: ``v T / x`` (the eta-period of the response while ``eta x`` stays on
            the stick segment, where the phase is ``omega (eta - 1) x / v`` + const).
    """

    eta: Float[Array, " K"]
    phase: Float[Array, " K"]
    shift: Float[Array, " K"]
    status: Int[Array, " K"]
    y_perturbed: Float[Array, " 2"]
    eta_period_linear: Float[Array, ""]


def eta_response(
    model,
    cycle,
    eta: Float[ArrayLike, " K"],
    *,
    tau: float = 5.0,
    t_ref: float = 200.0,
    y0=(1.0, 1.0),
    **kwargs,
) -> EtaResponse:
    """The paper's finite perturbation ``x -> eta x`` at ``t = t_ref + tau`` of the reference
    trajectory from ``y0``, and the asymptotic phase it leads to (exact, event mode).

    Example:
        >>> cyc = jp.find_hybrid_cycle(model, phase_condition=jp.PaperReference())
        >>> r = jp.eta_response(model, cyc, np.linspace(0.6, 1.07, 471), tau=5.0)
    """
    eta = jnp.asarray(eta, float)
    run = hybrid_simulate(model, jnp.asarray(y0, float)[None], t_ref + tau)
    yp = run.y[0]
    kicked = jnp.stack([eta * yp[0], jnp.broadcast_to(yp[1], eta.shape)], -1)
    res = hybrid_phase(model, cycle, jnp.concatenate([yp[None], kicked]), **kwargs)
    ph0 = res.phase[0]
    shift = jnp.mod(res.phase[1:] - ph0 + jnp.pi, TWO_PI) - jnp.pi
    return EtaResponse(
        eta=eta,
        phase=res.phase[1:],
        shift=shift,
        status=res.status[1:],
        y_perturbed=yp,
        eta_period_linear=model.v * cycle.period / yp[0],
    )
