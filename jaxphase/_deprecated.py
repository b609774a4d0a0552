"""The names that the verbs replaced (issue 29), kept one release as deprecated aliases.

Each forwards to the verb with the same settings and returns the same result, after a
`DeprecationWarning` that names the new call. `jaxphase.__getattr__` serves them, so
``jp.hybrid_phase`` and ``from jaxphase import hybrid_phase`` keep working, but they are not in
``dir(jaxphase)``: the namespace a newcomer reads holds the verbs only. The table of old and new
calls is in docs/api.md.
"""

from __future__ import annotations

import warnings

import diffrax as dfx


def _warn(old: str, new: str) -> None:
    warnings.warn(
        f"jp.{old} is deprecated and will be removed in the next release: use {new}",
        DeprecationWarning,
        stacklevel=3,
    )


def _arc_tol(rtol, atol) -> float:
    # The verb integrates the belt's slip arcs at min(rtol, phase_tol / 100) (and the same for
    # atol); phase_tol = 100 max(rtol, atol) keeps the old function's rtol and atol as they are.
    return 100.0 * max(float(rtol), float(atol))


def hybrid_phase(
    model,
    cycle,
    y0s,
    *,
    t_max=None,
    rtol=1e-11,
    atol=1e-11,
    max_steps=16_384,
    max_segments=4096,
    escape_amplitude=10.0,
    devices=None,
    method="kernel",
):
    """Deprecated: ``jp.asymptotic_phase(model, cycle, y0s, ...)`` (the belt's options
    ``method``, ``t_max``, ``max_segments``, ``escape_amplitude`` are the verb's options for
    this kind; its ``rtol``/``atol`` act on the slip arcs as ``min(rtol, phase_tol / 100)``)."""
    from ._phase import asymptotic_phase

    _warn(
        "hybrid_phase",
        "jp.asymptotic_phase(model, cycle, y0s) (BeltFriction in event mode; the options "
        "method=, t_max=, max_segments=, escape_amplitude= pass through; the slip arcs run at "
        "min(rtol, phase_tol / 100))",
    )
    return asymptotic_phase(
        model,
        cycle,
        y0s,
        rtol=rtol,
        atol=atol,
        phase_tol=_arc_tol(rtol, atol),
        max_steps=max_steps,
        devices=devices,
        method=method,
        t_max=t_max,
        max_segments=max_segments,
        escape_amplitude=escape_amplitude,
    )


def hybrid_phase_map(
    model,
    cycle,
    x,
    y,
    *,
    chunk_size=None,
    checkpoint_dir=None,
    progress=False,
    processes=None,
    gather_timeout=None,
    **kwargs,
):
    """Deprecated: ``jp.isochron_map(model, cycle, grid=(x, y), ...)`` (``kwargs``: the
    deprecated `hybrid_phase`'s settings)."""
    from ._isochron import isochron_map

    _warn(
        "hybrid_phase_map",
        "jp.isochron_map(model, cycle, grid=(x, y)) (or xlim, ylim, shape for a uniform grid)",
    )
    rtol, atol = kwargs.pop("rtol", 1e-11), kwargs.pop("atol", 1e-11)
    return isochron_map(
        model,
        cycle,
        grid=(x, y),
        chunk_size=chunk_size,
        checkpoint_dir=checkpoint_dir,
        progress=progress,
        processes=processes,
        gather_timeout=gather_timeout,
        rtol=rtol,
        atol=atol,
        phase_tol=_arc_tol(rtol, atol),
        **kwargs,
    )


def smooth_phase_map(
    model,
    cycle,
    x,
    y,
    *,
    chunk_size=None,
    checkpoint_dir=None,
    progress=False,
    processes=None,
    gather_timeout=None,
    **kwargs,
):
    """Deprecated: ``jp.isochron_map(model, cycle, grid=(x, y), ...)`` (the smoothed belt is
    an ordinary ODE; ``kwargs`` go to `asymptotic_phase` as before). ``meta`` is now
    `isochron_map`'s, and its checkpoints are not the old function's."""
    from ._isochron import isochron_map

    _warn("smooth_phase_map", "jp.isochron_map(model, cycle, grid=(x, y))")
    n = len(x) * len(y)
    return isochron_map(
        model,
        cycle,
        grid=(x, y),
        chunk_size=n if chunk_size is None else chunk_size,
        checkpoint_dir=checkpoint_dir,
        progress=progress,
        processes=processes,
        gather_timeout=gather_timeout,
        **kwargs,
    )


def forced_asymptotic_phase(
    model,
    cycle,
    y0s,
    *,
    t0=0.0,
    args=None,
    solver=dfx.Dopri8(),
    rtol=1e-9,
    atol=1e-9,
    max_periods=60,
    escape_radius=None,
    capture_radius=None,
    max_steps=100_000,
    max_crossings=64,
    devices=None,
):
    """Deprecated: ``jp.asymptotic_phase(model, cycle, y0s, t0=..., capture_radius=...)``
    (``t0``, ``capture_radius`` and ``max_crossings`` are the verb's options for forced
    models)."""
    from ._phase import asymptotic_phase

    _warn(
        "forced_asymptotic_phase",
        "jp.asymptotic_phase(model, cycle, y0s) (t0=, capture_radius=, max_crossings= pass "
        "through for forced models)",
    )
    return asymptotic_phase(
        model,
        cycle,
        y0s,
        args=args,
        solver=solver,
        rtol=rtol,
        atol=atol,
        max_periods=max_periods,
        escape_radius=escape_radius,
        max_steps=max_steps,
        devices=devices,
        t0=t0,
        capture_radius=capture_radius,
        max_crossings=max_crossings,
    )


def find_hybrid_cycle(model, **kwargs):
    """Deprecated: ``jp.find_limit_cycle(model)`` with ``model`` a `BeltFriction` in event mode
    (the default) returns the same `HybridCycle` (its ``num_points`` defaults to 8192 there,
    5000 here)."""
    from ._nonsmooth.cycle import hybrid_cycle

    _warn(
        "find_hybrid_cycle",
        "jp.find_limit_cycle(model) (BeltFriction in event mode goes through it, with the same "
        "phase_condition, num_points, rtol, atol, max_steps and throw; pass num_points=5000 for "
        "this function's default)",
    )
    return hybrid_cycle(model, **kwargs)


#: Deprecated name -> the alias above (served by `jaxphase.__getattr__`).
DEPRECATED = {
    f.__name__: f
    for f in (hybrid_phase, hybrid_phase_map, smooth_phase_map, forced_asymptotic_phase)
}
DEPRECATED["find_hybrid_cycle"] = find_hybrid_cycle
