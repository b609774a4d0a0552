"""Phase maps over the (x, xd) plane and the response to x -> eta x (paper Figs. 10, 11)."""

from __future__ import annotations

import time

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from .._checkpoint import check_max_steps, fingerprint, run_chunks
from .._interp import TWO_PI
from .._isochron import PhaseMap
from .events import HybridStatus, hybrid_simulate
from .phase import event_phase


def _chunked_map(
    model,
    cycle,
    xs,
    ys,
    phase_fn,
    *,
    tag,
    settings,
    chunk_size,
    checkpoint_dir,
    progress,
    processes,
    gather_timeout,
):
    """(phase, status, info) on the grid ``xs`` by ``ys`` from ``phase_fn(points) ->
    (phase, status)``, through the shared chunk/checkpoint loop."""
    check_max_steps(settings)

    if xs.ndim != 1 or ys.ndim != 1 or xs.size < 1 or ys.size < 1:
        raise ValueError(f"x and y must be 1-D and non-empty, got shapes {xs.shape}, {ys.shape}")
    X, Y = np.meshgrid(xs, ys)
    pts = np.stack([X, Y], -1).reshape(-1, 2)
    total = pts.shape[0]
    if chunk_size is None:
        chunk_size = total
    if not (isinstance(chunk_size, (int, np.integer)) and chunk_size >= 1):
        raise ValueError(f"chunk_size must be an integer >= 1 or None, got {chunk_size!r}")
    size = min(int(chunk_size), total)
    pad = np.asarray(cycle.y0, dtype=float)

    def compute(a, b):
        chunk = pts[a:b]
        m = chunk.shape[0]
        if m < size:  # a state on the cycle: converges at once, keeps the compiled shape
            chunk = np.concatenate([chunk, np.broadcast_to(pad, (size - m, 2))])
        ph, st = phase_fn(chunk)
        return np.asarray(ph)[:m], np.asarray(st)[:m]

    key = fingerprint(tag, type(model), model, cycle, xs, ys, settings)
    describe = {
        "model": type(model).__name__,
        "mode": tag,
        "period": float(cycle.period),
        "grid": [int(ys.size), int(xs.size)],
        "xlim": [float(xs[0]), float(xs[-1])],
        "ylim": [float(ys[0]), float(ys[-1])],
        "settings": {
            k: v if isinstance(v, (int, float, str)) else repr(v) for k, v in settings.items()
        },
    }
    phase, status, info = run_chunks(
        compute,
        total,
        size,
        key=key,
        describe=describe,
        checkpoint_dir=checkpoint_dir,
        processes=processes,
        progress=progress,
        desc=f"{tag} phase map {ys.size}x{xs.size}",
        gather_timeout=gather_timeout,
        # The event map's chunks were HybridStatus codes (MAX_SEGMENTS = 6) before issue 29:
        # such a chunk (format 2) is recomputed, never read as PhaseStatus (6 = OTHER_ATTRACTOR).
        legacy_status_codes=None,
    )
    shape = (ys.size, xs.size)
    return phase.reshape(shape), status.reshape(shape), info, key, size


def _cycle_meta(cycle) -> dict:
    return {"period": float(cycle.period), "cycle_y0": np.asarray(cycle.y0, float).tolist()}


def event_phase_map(
    model,
    cycle,
    x: Float[ArrayLike, " nx"],
    y: Float[ArrayLike, " ny"],
    *,
    chunk_size: int | None = None,
    checkpoint_dir=None,
    progress: bool = False,
    processes: bool | None = None,
    gather_timeout: float | None = None,
    **kwargs,
):
    """Exact asymptotic phase of the event-mode oscillator on the grid ``x`` by ``y`` (= xd).

    A compiled, vmapped event-driven call per chunk (`event_phase`): each point is
    integrated until it lands on the belt, and its phase follows exactly from the landing. The
    abrupt transitions of the map (paper Fig. 10) are therefore located to solver tolerance
    between grid points, not smeared. Returns a `jaxphase.PhaseMap` (phase in radians in
    [0, 2 pi), zero at ``cycle.y0``; ``PhaseStatus`` codes, chattering as ``MAX_SEGMENTS``;
    ``meta["hybrid_status"]`` counts the same codes under `HybridStatus` names).
    Each trajectory is integrated on its own, so the chunking does not change the phases.
    Chunking and resume, as `jaxphase.isochron_map`: the grid is computed in chunks of
    ``chunk_size`` points (default: the whole grid in one compiled call; the last chunk is
    padded with ``cycle.y0`` so one compilation serves all), and with ``checkpoint_dir`` every
    finished chunk is written at once, with its fingerprint and checksum, so an interrupted map
    resumes from the finished chunks (damaged or foreign chunk files are recomputed, another
    sweep's folder is refused). ``processes`` and ``gather_timeout`` split the chunks between
    `jax.distributed` processes (see ``docs/scaling.md``).

    Example:
        >>> pm = jp.isochron_map(model, cyc, grid=(np.linspace(0, 2, 200), np.linspace(-3, 3, 200)))
        >>> jp.plot.phase_map(pm, cyc.as_limit_cycle())
    """
    xs, ys = np.asarray(x, float), np.asarray(y, float)

    def phase_fn(pts):
        res = event_phase(model, cycle, pts, **kwargs)
        return np.asarray(res.phase), np.asarray(res.status)

    t0 = time.perf_counter()
    phase, status, info, key, size = _chunked_map(
        model,
        cycle,
        xs,
        ys,
        phase_fn,
        tag="event",
        settings=kwargs,
        chunk_size=chunk_size,
        checkpoint_dir=checkpoint_dir,
        progress=progress,
        processes=processes,
        gather_timeout=gather_timeout,
    )
    wall = time.perf_counter() - t0
    meta = {
        "model": "BeltFriction",
        "parameters": {k: v for k, v in model.parameters().items() if isinstance(v, float)},
        "mode": "event",
        **_cycle_meta(cycle),
        "method": "event-driven until landing on the belt (exact phase)",
        "seconds": wall,
        "chunk_size": size,
        "chunks": info,
        "fingerprint": key,
        # Kept for code that reads it (notebooks/03_stick_slip.ipynb): the same counts as
        # pm.summary(), under the run's names (OK for CONVERGED).
        "hybrid_status": {
            s.name: int(np.sum(status == s)) for s in HybridStatus if np.any(status == s)
        },
        **{k: float(v) for k, v in kwargs.items() if isinstance(v, (int, float))},
    }
    return PhaseMap(
        x=jnp.asarray(xs),
        y=jnp.asarray(ys),
        phase=jnp.asarray(phase),
        status=jnp.asarray(status),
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
        status: `PhaseStatus` codes (as `jaxphase.asymptotic_phase`'s).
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
        >>> cyc = jp.find_limit_cycle(model, phase_condition=jp.PaperReference())
        >>> r = jp.eta_response(model, cyc, np.linspace(0.6, 1.07, 471), tau=5.0)
    """
    eta = jnp.asarray(eta, float)
    run = hybrid_simulate(model, jnp.asarray(y0, float)[None], t_ref + tau)
    yp = run.y[0]
    kicked = jnp.stack([eta * yp[0], jnp.broadcast_to(yp[1], eta.shape)], -1)
    res = event_phase(model, cycle, jnp.concatenate([yp[None], kicked]), **kwargs)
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
