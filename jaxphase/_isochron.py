"""Isochron maps on 2-D grids, their level sets, and isochrons by backward integration."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Sequence

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, ArrayLike, Float, Int, PyTree

from ._aot import exported_jit
from ._checkpoint import (
    check_max_steps,
    check_phase_status,
    fingerprint,
    run_chunks,
    unreadable_reason,
)
from ._cycle.result import LimitCycle
from ._distributed import process_split
from ._files import save_npz
from ._host import device_array
from ._hostchecks import no_host_checks
from ._interp import TWO_PI
from ._models.base import AbstractOscillator
from ._models.labels import model_label, state_units
from ._phase import asymptotic_phase, phase_estimate
from ._results import AbstractCycle
from ._status import PhaseStatus


class PhaseMap(eqx.Module):
    """Asymptotic phase on a 2-D grid of initial conditions.

    Attributes:
        x, y: grid axes, shapes ``(nx,)`` and ``(ny,)``.
        phase: radians in [0, 2 pi), shape ``(ny, nx)`` (row ``i`` is ``y[i]``); NaN where
            ``status`` is not ``CONVERGED``.
        status: `PhaseStatus` codes, shape ``(ny, nx)``.
        labels: names of the two axes (e.g. ``("x", "v")``).
        meta: JSON-able settings (model, parameters, period, tolerances, timing).
        gradient: with ``isochron_map(..., gradient=True)``, the gradient of the phase with
            respect to the whole state at each grid point, shape ``(ny, nx, n)``, in rad per
            unit of each state component (on the cycle it is the iPRC ``Z``); NaN where
            ``status`` is not ``CONVERGED``. ``None`` otherwise.
        cycle_index: with several cycles (``isochron_map(model, [c0, c1, ...], ...)``), the
            index of the cycle each point converges to and whose phase ``phase`` is, -1 where
            it converges to none of them; ``None`` for a one-cycle map.
    """

    x: Float[Array, " nx"]
    y: Float[Array, " ny"]
    phase: Float[Array, "ny nx"]
    status: Int[Array, "ny nx"]
    labels: tuple[str, str] = ("x", "y")
    meta: dict = eqx.field(default_factory=dict)
    gradient: Float[Array, "ny nx n"] | None = None
    cycle_index: Int[Array, "ny nx"] | None = None

    def __check_init__(self):
        ny, nx = np.shape(self.y)[0], np.shape(self.x)[0]
        if np.shape(self.phase) != (ny, nx) or np.shape(self.status) != (ny, nx):
            raise ValueError(
                f"phase and status must have shape (ny, nx) = {(ny, nx)}, got "
                f"{np.shape(self.phase)} and {np.shape(self.status)}"
            )
        if self.cycle_index is not None and np.shape(self.cycle_index) != (ny, nx):
            raise ValueError(
                f"cycle_index must have shape (ny, nx) = {(ny, nx)}, got "
                f"{np.shape(self.cycle_index)}"
            )
        if self.gradient is not None and np.shape(self.gradient)[:2] != (ny, nx):
            raise ValueError(
                f"gradient must have shape (ny, nx, n) = {(ny, nx)} + (n,), got "
                f"{np.shape(self.gradient)}"
            )

    def isochrons(self, levels: int | Sequence[float] = 10) -> dict[float, list[np.ndarray]]:
        """Isochron curves as level sets of the phase field.

        Arguments:
            levels: phases (radians) or a number ``k`` of equally spaced phases ``2 pi j / k``.

        Returns:
            ``{level: [curve, ...]}``, each curve an array ``(m, 2)`` of (x, y) points. The
            0/2 pi cut is handled by contouring ``sin(phase - level)`` where
            ``cos(phase - level) > 0``, so no spurious line appears along the cut.
        """
        import contourpy

        if isinstance(levels, int):
            levels = [TWO_PI * j / levels for j in range(levels)]
        x, y, ph = np.asarray(self.x), np.asarray(self.y), np.asarray(self.phase)
        out = {}
        for c in levels:
            f = np.sin(ph - c)
            f = np.ma.masked_where(~np.isfinite(ph) | (np.cos(ph - c) < 0.2), f)
            gen = contourpy.contour_generator(x, y, f, line_type="Separate")
            out[float(c)] = [ln for ln in gen.lines(0.0) if len(ln) > 1]
        return out

    def save(self, path: str | os.PathLike) -> None:
        """Write to ``path`` (``.npz``: arrays plus JSON metadata), atomically: a crash or a
        full disk leaves the old file (or none), never a truncated one; an `OSError` names
        ``path`` and the cause."""
        save_npz(
            path,
            compressed=True,
            x=np.asarray(self.x),
            y=np.asarray(self.y),
            phase=np.asarray(self.phase),
            status=np.asarray(self.status),
            labels=np.asarray(self.labels),
            meta=np.asarray(json.dumps(self.meta)),
            **({} if self.gradient is None else {"gradient": np.asarray(self.gradient)}),
            **({} if self.cycle_index is None else {"cycle_index": np.asarray(self.cycle_index)}),
        )

    @classmethod
    def load(cls, path: str | os.PathLike) -> PhaseMap:
        """Read a map written by `save`, checking it: the arrays ``x, y, phase, status, labels,
        meta``, shapes ``(nx,), (ny,), (ny, nx)``, increasing finite axes, phases in
        [0, 2 pi) or NaN, known `PhaseStatus` codes. Anything else is a one-line `ValueError`
        naming the file (an unreadable file too)."""
        path = os.fspath(path)
        need = {"x", "y", "phase", "status", "labels", "meta"}

        def bad(why):
            return ValueError(f"{path} is not a valid phase map: {why}")

        try:
            with np.load(path, allow_pickle=False) as d:
                missing = need - set(d.files)
                if missing:
                    raise bad(f"missing array(s) {', '.join(sorted(missing))}")
                a = {k: d[k] for k in need}
                gradient = d["gradient"] if "gradient" in d.files else None
                index = d["cycle_index"] if "cycle_index" in d.files else None
        except ValueError as e:
            if str(e).startswith(path):
                raise
            raise bad(f"unreadable ({unreadable_reason(e)})") from None
        except (FileNotFoundError, PermissionError, IsADirectoryError):
            raise  # no such file / not allowed: the OSError names it
        except Exception as e:  # BadZipFile, EOFError, ...
            raise bad(f"unreadable ({unreadable_reason(e)})") from None
        x, y, phase, status = a["x"], a["y"], a["phase"], a["status"]
        if x.ndim != 1 or y.ndim != 1 or x.size < 2 or y.size < 2:
            raise bad(f"x and y must be 1-D with >= 2 points, got shapes {x.shape}, {y.shape}")
        for name, v in (("x", x), ("y", y)):
            if not (np.issubdtype(v.dtype, np.floating) or np.issubdtype(v.dtype, np.integer)):
                raise bad(f"{name} has dtype {v.dtype}")
            if not (np.all(np.isfinite(v)) and np.all(np.diff(v) > 0)):
                raise bad(f"{name} must be finite and increasing")
        if phase.shape != (y.size, x.size) or status.shape != (y.size, x.size):
            raise bad(
                f"phase and status must have shape (ny, nx) = {(y.size, x.size)}, got "
                f"{phase.shape} and {status.shape}"
            )
        why = check_phase_status(phase, status)
        if why:
            raise bad(why)
        labels = a["labels"]
        if labels.shape != (2,):
            raise bad(f"labels must be two names, got shape {labels.shape}")
        try:
            meta = json.loads(str(a["meta"]))
        except ValueError:
            raise bad("meta is not JSON") from None
        if not isinstance(meta, dict):
            raise bad("meta is not a JSON object")
        if gradient is not None:
            if gradient.ndim != 3 or gradient.shape[:2] != phase.shape:
                raise bad(f"gradient must have shape (ny, nx, n), got {gradient.shape}")
            if np.any(np.isfinite(gradient).any(axis=2) & (status != PhaseStatus.CONVERGED)):
                raise bad("gradient must be NaN where status is not CONVERGED")
        if index is not None:
            if index.shape != phase.shape or not np.issubdtype(index.dtype, np.integer):
                raise bad(f"cycle_index must be integers of shape (ny, nx), got {index.shape}")
            if np.any((index < 0) & (status == PhaseStatus.CONVERGED)) or np.any(index < -1):
                raise bad("cycle_index must be >= 0 where CONVERGED and >= -1 elsewhere")
        return cls(
            x=jnp.asarray(x),
            y=jnp.asarray(y),
            phase=jnp.asarray(phase),
            status=jnp.asarray(status),
            labels=tuple(str(s) for s in labels),
            meta=meta,
            gradient=None if gradient is None else jnp.asarray(gradient),
            cycle_index=None if index is None else jnp.asarray(index),
        )

    def check_cycle(self, cycle) -> None:
        """Refuse (``ValueError``) a cycle that is not the one this map was computed for: its
        period and phase-zero state must match ``meta`` (to 1e-9 relative), when recorded."""
        T = self.meta.get("period")
        if T is not None and not np.isclose(float(cycle.period), T, rtol=1e-9, atol=0):
            raise ValueError(
                f"this map was computed for a cycle of period {T:.12g} "
                f"({self.meta.get('model', '?')}), not {float(cycle.period):.12g}: plot it "
                "with the cycle it was made for"
            )
        y0 = self.meta.get("cycle_y0")
        if y0 is not None:
            c0 = np.asarray(cycle.y0, dtype=float)
            if c0.shape != np.shape(y0) or not np.allclose(c0, y0, rtol=1e-9, atol=1e-12):
                raise ValueError(
                    f"this map was computed for a cycle with phase zero at {y0}, not "
                    f"{c0.tolist()}: plot it with the cycle it was made for"
                )

    def summary(self) -> dict[str, int]:
        return PhaseStatus.summary(self.status)

    def plot(self, cycle: LimitCycle | None = None, **kwargs):
        """Fig. 5-style figure; see [`jaxphase.plot.phase_map`][]."""
        from .plot import phase_map

        return phase_map(self, cycle, **kwargs)


def _grid_states(model, xs, ys, axes, base):
    X, Y = np.meshgrid(xs, ys)
    pts = np.broadcast_to(np.asarray(base, dtype=float), X.shape + (model.n,)).copy()
    pts[..., axes[0]] = X
    pts[..., axes[1]] = Y
    return pts.reshape(-1, model.n)


def _settings_json(phase_kwargs: dict) -> dict:
    """Human-readable settings for meta: every keyword of `asymptotic_phase` with the value it
    ran with (its default unless given), so a saved map says how it was computed (the
    fingerprint uses the values themselves)."""
    import inspect

    effective = {
        k: p.default
        for k, p in inspect.signature(asymptotic_phase).parameters.items()
        if p.kind is inspect.Parameter.KEYWORD_ONLY and k != "args"
    }
    effective.update(phase_kwargs)
    return {
        k: (v if v is None or isinstance(v, (int, float, str)) else repr(v))
        for k, v in effective.items()
    }


def cycle_meta(model, cycle) -> dict:
    """What identifies the oscillator a map was made for (compared by `check_cycle`)."""
    return {
        "model": type(model).__name__,
        "parameters": {k: v for k, v in model.parameters().items() if isinstance(v, float)},
        "period": float(cycle.period),
        "cycle_y0": np.asarray(cycle.y0, dtype=float).tolist(),
    }


def _plot_meta(model) -> dict:
    """What figures label a map with: the model and its parameters in one line, and the names
    and units (where the model declares them) of all its states."""
    return {
        "label": model_label(model),
        "state_names": list(model.state_names),
        "state_units": state_units(model),
    }


def _uniform_axes(xlim, ylim, shape):
    """``xlim``, ``ylim``, ``shape`` -> the uniform grid's points on the two axes."""
    nx, ny = (shape, shape) if isinstance(shape, int) else tuple(shape)
    if nx < 2 or ny < 2:
        raise ValueError(f"shape must be at least 2 x 2, got {(nx, ny)}")
    for name, lim in (("xlim", xlim), ("ylim", ylim)):
        arr = np.asarray(lim, dtype=float) if np.ndim(lim) == 1 else None
        if arr is None or arr.shape != (2,):
            got = f"shape {np.shape(lim)}" if np.size(lim) > 4 else repr(lim)
            raise ValueError(
                f"{name} must be a pair (low, high), not the grid's points (grid=(xs, ys)); "
                f"got {got}"
            )
        if not np.all(np.isfinite(arr)) or not arr[0] < arr[1]:
            raise ValueError(
                f"{name} must be (low, high) with low < high, got {tuple(arr.tolist())}"
            )
    return np.linspace(*xlim, nx), np.linspace(*ylim, ny)


def _grid_axes(grid):
    """``grid=(xs, ys)`` -> the two axes' points, checked (1-D, finite, increasing, >= 2)."""
    if not (isinstance(grid, (tuple, list)) and len(grid) == 2):
        raise ValueError(f"grid must be a pair (xs, ys) of 1-D arrays, got {type(grid).__name__}")
    out = []
    for name, g in zip(("xs", "ys"), grid):
        arr = np.asarray(g, dtype=float)
        if arr.ndim != 1 or arr.size < 2:
            raise ValueError(f"grid's {name} must be 1-D with >= 2 points, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)) or not np.all(np.diff(arr) > 0):
            raise ValueError(f"grid's {name} must be finite and strictly increasing")
        out.append(arr)
    return tuple(out)


def isochron_map(
    model: AbstractOscillator,
    cycle: LimitCycle | Sequence[LimitCycle],
    xlim: tuple[float, float] | None = None,
    ylim: tuple[float, float] | None = None,
    shape: int | tuple[int, int] = 200,
    *,
    grid: tuple[Float[ArrayLike, " nx"], Float[ArrayLike, " ny"]] | None = None,
    axes: tuple[int, int] = (0, 1),
    base_state: Float[Array, " n"] | None = None,
    chunk_size: int = 20_000,
    checkpoint_dir: str | os.PathLike | None = None,
    progress: bool = True,
    processes: bool | None = None,
    gather_timeout: float | None = None,
    gradient: bool = False,
    **phase_kwargs,
) -> PhaseMap:
    """Asymptotic phase over a uniform 2-D grid of initial conditions.

    For models with more than two states the grid is a slice: state components ``axes`` vary
    over ``xlim`` x ``ylim``, the others are taken from ``base_state`` (default ``cycle.y0``).

    The grid is processed in chunks of ``chunk_size`` points (one compiled call each, the last
    padded, so one compilation serves them all), with a progress bar. With ``checkpoint_dir``
    every finished chunk is written to disk at once (atomically), and a rerun with the same
    settings resumes from the finished chunks (an interrupted sweep loses at most the chunk in
    flight). Each chunk file carries the sweep's fingerprint (model type and parameter values,
    the cycle, grid, settings), its index, size and a checksum: a damaged or foreign chunk is
    named in a `CheckpointWarning` and recomputed, and a folder of another sweep or of another
    ``chunk_size`` is refused (`ValueError`) before anything is rewritten. See
    ``docs/scaling.md``.

    With several coexisting cycles (``cycle`` a sequence ``[c0, c1, ...]``) every point gets the
    phase of the cycle it converges to and ``PhaseMap.cycle_index`` says which: the grid is
    first phased against ``c0`` (checkpointed as above); the points that converge to another
    attractor (``OTHER_ATTRACTOR``) or run out of time are then phased against ``c1``, and so
    on. Points that converge to none keep the status of the last attempt, index -1. The basins'
    boundary (a repelling cycle) shows as ``ILL_CONDITIONED`` points between the families.

    Arguments:
        model, cycle: the oscillator and its `LimitCycle`, or a sequence of its coexisting
            stable cycles.
        xlim, ylim: ranges of the two axes.
        shape: grid size, ``N`` for ``N x N`` or ``(nx, ny)``.
        grid: instead of ``xlim``, ``ylim`` and ``shape``, the grid's points on the two axes
            ``(xs, ys)``: increasing, finite, at least 2 each, spaced as you like (a refined
            band across a phase jump, say). ``PhaseMap.x``, ``.y`` are these points.
        chunk_size: points per compiled call (bounds memory: tens of bytes per point).
        checkpoint_dir: folder for per-chunk checkpoints (resume after an interruption).
        progress: show a progress bar (on process 0 only, when several processes run).
        processes: split the chunks between the processes of a `jax.distributed` run
            (process ``p`` of ``P`` computes chunks ``p, p + P, ...`` on its own devices; the
            finished chunks are then all-gathered, so every process returns the whole map).
            ``None`` (default): split when ``jax.process_count() > 1``; ``False``: every
            process computes the whole map. With a shared ``checkpoint_dir`` every process
            also resumes from the chunks any process finished. See ``docs/scaling.md``.
        gather_timeout: seconds a process that finished its chunks waits for the others
            before the all-gather (default 24 h, or ``$JAXPHASE_GATHER_TIMEOUT``).
        gradient: also compute ``PhaseMap.gradient``, the phase's gradient with respect to the
            state at every grid point (`phase_function`'s implicit derivative; ~1.5 s per 10 000
            points on 2 cores after compilation). It is a second pass over the grid, after the
            phases, in chunks of ``chunk_size`` (not checkpointed); its phases are checked
            against the map's. `jaxphase.plot.phase_sensitivity` draws ``|grad theta|``.
        phase_kwargs: passed to [`jaxphase.asymptotic_phase`][] (``rtol``, ``phase_tol``,
            ``devices="all"`` to shard each chunk over this process's devices, ...).

    Returns:
        A `PhaseMap` (``meta`` holds the settings, the cycle's period and phase-zero state,
        timing and chunk counts).

    Example:
        >>> model = jp.VanDerPol(); cycle = jp.find_limit_cycle(model)
        >>> pm = jp.isochron_map(model, cycle, (-3, 3), (-3, 3), 200)
        >>> curves = pm.isochrons(10); pm.save("vdp.npz")
    """
    others: list = []
    if not isinstance(cycle, AbstractCycle):
        cycles = list(cycle) if isinstance(cycle, Sequence) else []
        if not cycles or not all(isinstance(c, AbstractCycle) for c in cycles):
            raise ValueError(
                "cycle must be a cycle (find_limit_cycle's result) or a non-empty sequence of "
                f"them, got {type(cycle).__name__}"
            )
        cycle, others = cycles[0], cycles[1:]
    if grid is not None:
        if xlim is not None or ylim is not None:
            raise ValueError("pass either grid=(xs, ys) or xlim and ylim, not both")
        xs, ys = _grid_axes(grid)
    elif xlim is None or ylim is None:
        raise ValueError("isochron_map needs xlim and ylim (the grid's ranges) or grid=(xs, ys)")
    else:
        xs, ys = _uniform_axes(xlim, ylim, shape)
    # The model kind's own map (hybrid: see AbstractOscillator._isochron_map); NotImplemented
    # for the chunks of `asymptotic_phase` below (which asks the kind for its phase kernel).
    own = model._isochron_map(
        cycle,
        xs,
        ys,
        axes=axes,
        base_state=base_state,
        gradient=gradient,
        chunk_size=chunk_size,
        checkpoint_dir=checkpoint_dir,
        progress=progress,
        processes=processes,
        gather_timeout=gather_timeout,
        **phase_kwargs,
    )
    if own is not NotImplemented:
        if others:
            raise ValueError(
                f"isochron_map of {type(model).__name__}: several cycles are supported for "
                "smooth models only (this model kind maps one cycle)"
            )
        return own
    nx, ny = xs.size, ys.size
    if len(axes) != 2 or axes[0] == axes[1] or not all(0 <= a < model.n for a in axes):
        raise ValueError(f"axes must be two distinct state indices in [0, {model.n}), got {axes}")
    if not (isinstance(chunk_size, (int, np.integer)) and chunk_size >= 1):
        raise ValueError(f"chunk_size must be an integer >= 1, got {chunk_size!r}")
    check_max_steps(phase_kwargs)
    if others and gradient:
        raise ValueError("gradient=True takes one cycle (a map of several cycles has none)")
    base = np.asarray(cycle.y0 if base_state is None else base_state, dtype=float)
    if base.shape != (model.n,):
        raise ValueError(f"base_state must have shape ({model.n},), got {base.shape}")
    pts = _grid_states(model, xs, ys, axes, base)
    total = pts.shape[0]
    size = min(chunk_size, total)
    settings = _settings_json(phase_kwargs)
    key = fingerprint("isochron_map", type(model), model, cycle, xs, ys, axes, base, phase_kwargs)
    pad = np.asarray(cycle.y0)

    def compute(a, b):
        chunk = pts[a:b]
        m = chunk.shape[0]
        if m < size:  # pad with the cycle's phase-zero state: converges at once, keeps the shape
            chunk = np.concatenate([chunk, np.broadcast_to(pad, (size - m, model.n))])
        res = asymptotic_phase(model, cycle, chunk, **phase_kwargs)
        st = np.asarray(res.status)[:m]
        # A map's phase is NaN unless CONVERGED (an ILL_CONDITIONED estimate is not drawn).
        return np.where(st == PhaseStatus.CONVERGED, np.asarray(res.phase)[:m], np.nan), st

    describe = {
        **cycle_meta(model, cycle),
        "grid": [ny, nx],
        "xlim": [float(xs[0]), float(xs[-1])],
        "ylim": [float(ys[0]), float(ys[-1])],
        "axes": list(axes),
        "settings": settings,
    }
    t_start = time.perf_counter()
    phase, status, info = run_chunks(
        compute,
        total,
        size,
        key=key,
        describe=describe,
        checkpoint_dir=checkpoint_dir,
        processes=processes,
        progress=progress,
        desc=f"isochron map {ny}x{nx}",
        gather_timeout=gather_timeout,
    )
    index = None
    if others:
        index = np.where(status == PhaseStatus.CONVERGED, 0, -1)
        phase = np.where(status == PhaseStatus.CONVERGED, phase, np.nan)
        for j, other in enumerate(others, start=1):
            # Only the points that went elsewhere (or ran out of time) are tried on the next
            # cycle; an unstable equilibrium, a divergence or an ill-conditioned point is not.
            todo = np.nonzero(
                (status == PhaseStatus.OTHER_ATTRACTOR) | (status == PhaseStatus.MAX_TIME)
            )[0]
            for a in range(0, todo.size, size):
                sel = todo[a : a + size]
                chunk = pts[sel]
                if sel.size < size:
                    chunk = np.concatenate(
                        [chunk, np.broadcast_to(np.asarray(other.y0), (size - sel.size, model.n))]
                    )
                res = asymptotic_phase(model, other, chunk, **phase_kwargs)
                ph, st = np.asarray(res.phase)[: sel.size], np.asarray(res.status)[: sel.size]
                ok = st == PhaseStatus.CONVERGED
                phase[sel] = np.where(ok, ph, np.nan)
                status[sel] = st
                index[sel] = np.where(ok, j, -1)
    elapsed = time.perf_counter() - t_start
    grad_field = None
    if gradient:
        t_grad = time.perf_counter()
        grad_field = _gradient_field(model, cycle, pts, phase, status, size, phase_kwargs)
        grad_field = grad_field.reshape(ny, nx, model.n)
        grad_seconds = time.perf_counter() - t_grad
    names = model.state_names
    meta = {
        **cycle_meta(model, cycle),
        **_plot_meta(model),
        "axes": list(axes),
        "base_state": base.tolist(),
        "settings": settings,
        "chunk_size": size,
        "seconds": elapsed,
        "processes": process_split(processes)[1],
        "chunks": info,
        "fingerprint": key,
    }
    if gradient:
        meta["gradient_seconds"] = grad_seconds
    if others:
        meta["cycles"] = [cycle_meta(model, c) for c in [cycle, *others]]
    return PhaseMap(
        x=device_array(xs),
        y=device_array(ys),
        phase=device_array(phase.reshape(ny, nx)),
        status=device_array(status.reshape(ny, nx)),
        labels=(names[axes[0]], names[axes[1]]),
        meta=meta,
        gradient=None if grad_field is None else device_array(grad_field),
        cycle_index=None if index is None else device_array(index.reshape(ny, nx)),
    )


# The settings of `asymptotic_phase` that `phase_function` takes too.
_PHASE_FUNCTION_KEYS = (
    "args",
    "solver",
    "rtol",
    "atol",
    "phase_tol",
    "max_periods",
    "escape_radius",
    "max_steps",
)


def _gradient_field(model, cycle, pts, phase, status, size, phase_kwargs):
    """``d phase / d state`` at ``pts`` (N, n) in chunks of ``size``, by `phase_function`; NaN
    where the map's status is not CONVERGED or where the phase function's value disagrees
    with the map's (it runs the same kernel: they agree to round-off)."""
    from ._phase_function import phase_function

    f = phase_function(
        model, cycle, **{k: v for k, v in phase_kwargs.items() if k in _PHASE_FUNCTION_KEYS}
    )
    value_and_grad = _value_and_grad_batch
    out = np.full(pts.shape, np.nan)
    pad = np.asarray(cycle.y0)
    for a in range(0, pts.shape[0], size):
        chunk = pts[a : a + size]
        m = chunk.shape[0]
        if m < size:
            chunk = np.concatenate([chunk, np.broadcast_to(pad, (size - m, model.n))])
        val, g = value_and_grad(f, jnp.asarray(chunk))
        val, g = np.asarray(val)[:m], np.asarray(g)[:m]
        agree = np.abs(np.angle(np.exp(1j * (val - phase[a : a + m])))) < 1e-9
        ok = (status[a : a + m] == PhaseStatus.CONVERGED) & agree
        out[a : a + m] = np.where(ok[:, None], g, np.nan)
    return out


@eqx.filter_jit
def _value_and_grad_batch(f, ys):
    return jax.vmap(jax.value_and_grad(lambda y: f(y)[0]))(ys)


@exported_jit
@no_host_checks
def _backward_kernel(model, cycle, thetas, s, periods, lo, hi, args, rtol, atol, max_steps):
    T = cycle.period
    p = cycle.state(thetas)  # (P, 2)
    z = cycle.prc(thetas)
    v = jnp.stack([-z[:, 1], z[:, 0]], 1) / jnp.linalg.norm(z, axis=1, keepdims=True)
    # q(s) on the linear isochron, both branches: (P, 2, S, 2)
    q = (
        p[:, None, None, :]
        + jnp.array([1.0, -1.0])[None, :, None, None] * s[None, None, :, None] * v[:, None, None, :]
    )
    shape = q.shape
    q = q.reshape(-1, 2)
    target = jnp.broadcast_to(thetas[:, None, None], shape[:3]).reshape(-1)
    zq = jnp.broadcast_to(z[:, None, None, :], shape).reshape(-1, 2)

    vf = lambda t, y, a: jax.vmap(model.vector_field, in_axes=(None, 0, None))(t, y, args)
    controller = dfx.PIDController(rtol=rtol, atol=atol, norm=optx.max_norm)

    def phase_of(q):
        # One period forward shrinks the distance by the Floquet multiplier, so the linear
        # isochron estimate there is accurate to O((rho s)^2).
        # throw=False (throw=True is a host callback, which keeps the kernel out of the
        # persistent compilation cache): a failed solve gives NaN, and a NaN point is not drawn.
        sol = dfx.diffeqsolve(
            dfx.ODETerm(vf),
            dfx.Dopri8(),
            0.0,
            T,
            T / 64,
            q,
            stepsize_controller=controller,
            max_steps=max_steps,
            throw=False,
        )
        th, _ = phase_estimate(cycle, sol.ys[-1])
        return jnp.where(sol.result == dfx.RESULTS.successful, th, jnp.nan)

    def correct(q, _):
        d = jnp.mod(phase_of(q) - target + jnp.pi, TWO_PI) - jnp.pi
        return q - (d / jnp.sum(zq * zq, 1))[:, None] * zq, None

    q, _ = jax.lax.scan(correct, q, None, length=2)

    def caged(t, y, a):
        inside = jnp.all((y >= lo) & (y <= hi), axis=1)
        return jnp.where(inside[:, None], vf(t, y, a), 0.0)

    ts = -T * jnp.arange(periods + 1)
    sol = dfx.diffeqsolve(
        dfx.ODETerm(caged),
        dfx.Dopri8(),
        0.0,
        ts[-1],
        -T / 64,
        q,
        saveat=dfx.SaveAt(ts=ts),
        stepsize_controller=controller,
        max_steps=max_steps,
        throw=False,
    )
    ys = sol.ys  # (K+1, P*2*S, 2)
    inside = jnp.all((ys > lo) & (ys < hi), axis=2)
    ys = jnp.where(inside[..., None], ys, jnp.nan)
    # (K+1, P, 2, S, 2) -> (P, 2, K+1, S, 2): branch curves ordered by distance from the cycle.
    return jnp.transpose(ys.reshape((periods + 1,) + shape), (1, 2, 0, 3, 4))


def backward_isochrons(
    model: AbstractOscillator,
    cycle: LimitCycle,
    phases: Sequence[float] | int = 10,
    *,
    xlim: tuple[float, float] = (-3.0, 3.0),
    ylim: tuple[float, float] = (-3.0, 3.0),
    periods: int = 8,
    samples: int = 200,
    s0: float = 1e-5,
    args: PyTree = None,
    rtol: float = 1e-10,
    atol: float = 1e-10,
    max_steps: int = 100_000,
) -> dict[float, list[np.ndarray]]:
    """Isochrons of a planar cycle by backward integration (Guckenheimer 1975; the paper's [25]).

    Points ``gamma(theta) +/- s v`` on the linear isochron (``v`` perpendicular to the PRC
    ``Z(theta)``), with ``s`` spanning one fundamental domain ``[s0, s0 / |rho|]`` (``rho`` the
    non-trivial Floquet multiplier), are first corrected onto the isochron by two Newton steps
    on their phase, then flowed backward by whole periods: ``phi_{-kT}`` maps the isochron of
    ``theta`` onto itself, so the images for ``k = 0..periods`` trace both branches. Points
    leaving the box ``xlim x ylim`` are dropped (NaN).

    Returns:
        ``{theta: [inner_branch, outer_branch]}``, each an ``(m, 2)`` array of points ordered
        away from the cycle (NaN rows where the branch left the box).
    """
    if model.n != 2:
        raise ValueError(f"backward_isochrons needs a planar model (n = 2), got n = {model.n}")
    if isinstance(phases, int):
        phases = [TWO_PI * j / phases for j in range(phases)]
    rho = float(np.min(np.abs(np.asarray(cycle.floquet_multipliers[1:]))))
    if not 0 < rho < 1:
        raise ValueError(f"the non-trivial Floquet multiplier must be in (0, 1), got {rho}")
    s = s0 * np.exp(np.linspace(0.0, -np.log(rho), samples, endpoint=False))
    thetas = jnp.asarray(np.asarray(phases, dtype=float))
    lo = jnp.array([xlim[0], ylim[0]], dtype=float)
    hi = jnp.array([xlim[1], ylim[1]], dtype=float)
    curves = _backward_kernel(
        model, cycle, thetas, jnp.asarray(s), int(periods), lo, hi, args, rtol, atol, max_steps
    )
    curves = np.asarray(curves)
    return {
        float(th): [curves[i, b].reshape(-1, 2) for b in range(2)] for i, th in enumerate(phases)
    }
