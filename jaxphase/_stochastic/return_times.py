"""Return-time statistics of noisy oscillators to Poincaré sections, streamed over long runs."""

from __future__ import annotations

import math

import equinox as eqx
import numpy as np
from jaxtyping import Array, ArrayLike, Float, PRNGKeyArray, PyTree

from .._host import device_array
from .._sharding import DevicesLike, put_batch, resolve_devices
from .._status import StatusEnum
from ._engine import run_engine_from_key, run_paths, start_states_jit
from .noise import AbstractNoisyOscillator
from .schemes import AbstractScheme, SRA1Scheme, check_scheme
from .sections import AbstractSection, paper_sections

_DEFAULT_SCHEME = SRA1Scheme()


class ReturnStatus(StatusEnum):
    """Per-section status of return-time statistics (``mean`` etc. are NaN unless ``OK``).

    ====  ============  ================================================================
    0     OK            mean, std and standard error are valid
    1     NO_RETURNS    no path returned to the section (never crossed, or only once)
    2     NO_ERROR_BAR  mean and std valid, but too few paths / returns for an error bar
    3     ALL_DIVERGED  every path left the finite range (dt too large for the model?)
    ====  ============  ================================================================
    """

    OK = 0
    NO_RETURNS = 1
    NO_ERROR_BAR = 2
    ALL_DIVERGED = 3
    #: The one spelling of success across status enums (an alias; the printed name stays ``OK``).
    SUCCESS = 0


class ReturnTimes(eqx.Module):
    """Return-time statistics of an ensemble to a set of sections (from [`return_times`][]).

    Time in the model's time units. A return time is the time between two consecutive counted
    crossings of one section by one path (see ``jaxphase._stochastic.sections`` for what counts).
    Arrays are indexed ``[path, section]``; the summary statistics (``mean``, ``std``,
    ``stderr``, ``num_returns``, ``status``) are per section and pool all paths that stayed
    finite. The standard error is the ratio-estimator error over independent paths (return
    times of one path are correlated: coloured noise, amplitude memory), or, with fewer than 8
    paths, a batch-means error over the stored returns.
    """

    section_names: tuple[str, ...] = eqx.field(static=True)
    count: Array
    total: Array
    total_sq: Array
    ncross: Array
    first: Array
    buffer: Array
    strobe: Array
    alive: Array
    final_state: Array
    dt: float = eqx.field(static=True)
    t_end: float = eqx.field(static=True)

    @property
    def times(self) -> Float[Array, "P S K"]:
        """The first ``max_store`` return times per path and section (NaN-padded; the first
        entry is always NaN: it is the first crossing, which has no predecessor)."""
        return self.buffer[..., 0]

    @property
    def points(self) -> Float[Array, "P S K dim"]:
        """The interpolated crossing points (oscillator state) matching ``times``."""
        return self.buffer[..., 1:]

    def _pooled(self):
        a = np.asarray(self.alive)
        c = np.asarray(self.count)[a].astype(float)
        s1 = np.asarray(self.total)[a]
        s2 = np.asarray(self.total_sq)[a]
        return a, c, s1, s2

    @property
    def num_returns(self) -> np.ndarray:
        _, c, _, _ = self._pooled()
        return c.sum(0).astype(int)

    @property
    def num_diverged(self) -> int:
        return int(np.sum(~np.asarray(self.alive)))

    def _stats(self):
        a, c, s1, s2 = self._pooled()
        S = len(self.section_names)
        mean, std, se = np.full(S, np.nan), np.full(S, np.nan), np.full(S, np.nan)
        status = np.full(S, int(ReturnStatus.NO_RETURNS))
        if not a.any():
            return mean, std, se, np.full(S, int(ReturnStatus.ALL_DIVERGED))
        for j in range(S):
            N = c[:, j].sum()
            if N < 2:
                continue
            mu = s1[:, j].sum() / N
            var = max(s2[:, j].sum() / N - mu**2, 0.0) * N / (N - 1)
            mean[j], std[j] = mu, math.sqrt(var)
            used = c[:, j] > 0
            if used.sum() >= 8:
                # ratio estimator over independent paths
                cp, sp = c[used, j], s1[used, j]
                P = used.sum()
                resid = sp - mu * cp
                se[j] = math.sqrt(np.sum(resid**2) / (P * (P - 1))) / cp.mean()
            else:
                rt = np.asarray(self.times)[np.asarray(self.alive), j].ravel()
                rt = rt[np.isfinite(rt)]
                if rt.size >= 40 and rt.size == N:  # batch means over 20 batches
                    b = rt[: rt.size // 20 * 20].reshape(20, -1).mean(1)
                    se[j] = b.std(ddof=1) / math.sqrt(20)
            status[j] = int(ReturnStatus.OK if np.isfinite(se[j]) else ReturnStatus.NO_ERROR_BAR)
        return mean, std, se, status

    @property
    def mean(self) -> np.ndarray:
        return self._stats()[0]

    @property
    def std(self) -> np.ndarray:
        return self._stats()[1]

    @property
    def stderr(self) -> np.ndarray:
        return self._stats()[2]

    @property
    def status(self) -> np.ndarray:
        return self._stats()[3]

    def crossing_times(self, section: int, path: int = 0) -> np.ndarray:
        """Absolute times of the stored counted crossings of one section by one path."""
        rt = np.asarray(self.times)[path, section]
        n = min(int(self.ncross[path, section]), rt.shape[0])
        if n == 0:
            return np.zeros(0)
        return float(self.first[path, section]) + np.concatenate([[0.0], np.cumsum(rt[1:n])])

    def histogram(self, section: int, bins=40, range=None):
        """Histogram ``(counts, edges)`` of the stored return times of one section."""
        rt = np.asarray(self.times)[np.asarray(self.alive), section].ravel()
        rt = rt[np.isfinite(rt)]
        return np.histogram(rt, bins=bins, range=range)

    def summary(self) -> dict:
        """Per-section ``{"mean", "std", "stderr", "num_returns", "status"}`` (plain floats)."""
        mean, std, se, status = self._stats()
        n = self.num_returns
        return {
            name: {
                "mean": float(mean[j]),
                "std": float(std[j]),
                "stderr": float(se[j]),
                "num_returns": int(n[j]),
                "status": ReturnStatus(int(status[j])).name,
            }
            for j, name in enumerate(self.section_names)
        }


def _check_dt(model: AbstractNoisyOscillator, dt):
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive float, got {dt!r}")
    T = float(model.period_hint)
    if dt > T / 50:
        raise ValueError(
            f"dt = {dt} is too large: it must resolve the oscillation (dt <= period / 50 = "
            f"{T / 50:.4g}) for crossings to be located"
        )
    rate = float(model.rate_bound())
    if dt * rate > 0.2:
        raise ValueError(
            f"dt = {dt} is too large for the noise process: dt * rate = {dt * rate:.3g} > 0.2 "
            f"(rate {rate:.3g} per time unit)"
        )


def _path_starts(model, y0, num_paths: int) -> np.ndarray:
    """The oscillator state of each of ``num_paths`` paths (padding included), checked, in
    numpy: one row for all, or one per path (a padded ensemble repeats the last)."""
    y0 = np.asarray(model.default_y0 if y0 is None else y0, dtype=float)
    if y0.ndim == 0 or y0.shape[-1] != model.dim:
        raise ValueError(
            f"y0 must have shape (..., {model.dim}) (the oscillator state), got {y0.shape}"
        )
    if not np.all(np.isfinite(y0)):
        raise ValueError("y0 must be finite")
    if y0.ndim == 2 and 1 < y0.shape[0] < num_paths:  # per-path starts, padded ensemble
        y0 = np.concatenate([y0, np.broadcast_to(y0[-1], (num_paths - y0.shape[0], model.dim))])
    return np.ascontiguousarray(np.broadcast_to(y0, (num_paths, model.dim)))


#: Steps per noise chunk (static; the number of chunks is traced, so run lengths never recompile).
CHUNK_LEN = 512


def _steps(t_total, dt, chunk_len=CHUNK_LEN):
    n = max(int(math.ceil(t_total / dt - 1e-9)), 1)
    return int(math.ceil(n / chunk_len)), chunk_len


def return_times(
    model: AbstractNoisyOscillator,
    sections: tuple[AbstractSection, ...] | None = None,
    *,
    key: PRNGKeyArray,
    num_paths: int = 64,
    t1: float | None = None,
    num_cycles: float | None = None,
    dt: float = 0.005,
    scheme: AbstractScheme = _DEFAULT_SCHEME,
    y0: Float[ArrayLike, "... dim"] | None = None,
    transient: float | None = None,
    max_store: int = 256,
    strobe_period: float | None = None,
    max_strobe: int = 0,
    args: PyTree = None,
    devices: DevicesLike = None,
) -> ReturnTimes:
    """Simulate ``num_paths`` independent noisy trajectories and stream their return times.

    The ensemble runs as one stacked state in ``lax.scan`` (memory independent of the run
    length). Crossing times are interpolated within the step.

    Arguments:
        model: a noisy oscillator (e.g. `NoisyVanDerPol()`).
        sections: the sections; default the paper's three (`paper_sections()`), which need a
            2-D oscillator state ``(x, v)``.
        key: a ``jax.random`` key; the run is reproducible from it.
        num_paths: number of independent trajectories.
        t1: run length per path (time units), counted after ``transient``; or
        num_cycles: run length in periods (``period_hint``) per path.
        dt: the fixed step (time units); ``ValueError`` if too large for the oscillation
            (``> period / 50``) or for the noise process (``dt * rate > 0.2``).
        scheme: `SRA1Scheme()` (default; strong order 1.5 for additive noise) or
            `EulerMaruyamaScheme()`.
        y0: initial oscillator state(s) (default ``model.default_y0``); auxiliary noise
            processes start in their stationary law.
        transient: crossings before this time are not counted (default 3 periods).
        max_store: how many crossings per path and section to keep (for histograms, Fig. 7b,
            protophases); the running mean and variance use all of them.
        strobe_period: store the states at multiples of this time (Fig. 7a's strobe points).
        max_strobe: how many strobe points per path to keep (0: none).
        devices: ``"all"`` or a list of devices to shard the paths across (``None``: one
            device). Paths are independent and each draws its noise from its own key
            (``fold_in(key, path)``), so the result is bit-for-bit the one-device result.

    Returns:
        `ReturnTimes`; see its ``summary()``.

    Example:
        >>> rt = jp.return_times(jp.NoisyVanDerPol(), key=jax.random.key(0), num_paths=64,
        ...                      num_cycles=20)
        >>> rt.summary()["Sigma1: x = 0"]["mean"]      # ~6.7
    """
    if not isinstance(model, AbstractNoisyOscillator):
        raise ValueError(
            "model must be a noisy oscillator (AbstractNoisyOscillator, e.g. "
            "WhiteNoise(model, D)),"
            f" got {type(model).__name__}"
        )
    if sections is None:
        if model.dim != 2:
            raise ValueError("the default (paper) sections need a 2-D oscillator; pass sections")
        sections = paper_sections()
    sections = tuple(sections)
    if len(sections) == 0 or not all(isinstance(s, AbstractSection) for s in sections):
        raise ValueError("sections must be a non-empty sequence of AbstractSection")
    if not isinstance(num_paths, int) or num_paths < 1:
        raise ValueError(f"num_paths must be a positive int, got {num_paths!r}")
    _check_dt(model, dt)
    check_scheme(model, scheme)
    T = float(model.period_hint)
    transient = 3 * T if transient is None else float(transient)
    if transient < 0:
        raise ValueError(f"transient must be >= 0, got {transient}")
    if (t1 is None) == (num_cycles is None):
        raise ValueError("pass exactly one of t1 and num_cycles")
    t_run = float(t1) if t1 is not None else float(num_cycles) * T
    if not (math.isfinite(t_run) and t_run > 0):
        raise ValueError(f"the run length must be positive and finite, got {t_run}")
    if max_strobe > 0 and not (strobe_period is not None and strobe_period > 0):
        raise ValueError(f"strobe_period must be > 0 when max_strobe > 0, got {strobe_period}")
    place = resolve_devices(devices)
    # Extra paths pad the ensemble to a multiple of the device count; they are dropped below.
    padded = num_paths if place is None else place.round_up(num_paths)
    y0 = _path_starts(model, y0, padded)
    nc, L = _steps(t_run + transient, dt)
    traced = (dt, 0.0, transient, strobe_period or 1.0)
    out = run_engine_from_key(
        place,
        model,
        sections,
        scheme,
        key,
        y0,
        (*(device_array(v, float) for v in traced), args, device_array(nc)),
        num_paths,
        L,
        int(max_store),
        int(max_strobe),
    )
    return ReturnTimes(
        section_names=tuple(s.name for s in sections),
        count=out.count,
        total=out.total,
        total_sq=out.total_sq,
        ncross=out.ncross,
        first=out.first,
        buffer=out.buffer,
        strobe=out.strobe,
        alive=out.alive,
        final_state=out.y,
        dt=float(dt),
        t_end=float(nc * L * dt),
    )


class SamplePaths(eqx.Module):
    """Saved ensemble trajectories: ``ts`` (T,) and ``ys`` (P, T, n_ext)."""

    ts: Array
    ys: Array


def simulate_sde(
    model: AbstractNoisyOscillator,
    t1: float,
    *,
    key: PRNGKeyArray,
    num_paths: int = 1,
    dt: float = 0.005,
    save_every: int = 10,
    scheme: AbstractScheme = _DEFAULT_SCHEME,
    y0=None,
    args: PyTree = None,
    devices: DevicesLike = None,
) -> SamplePaths:
    """Noisy trajectories saved every ``save_every`` steps (for plots; use `return_times` for
    statistics of long runs). The same paths as `return_times` follows for the same key
    (the same noise, chunk by chunk, and initial states: equal to rounding, ~1e-15).
    ``devices="all"`` shards the paths across devices (equal to the one-device result to
    round-off).

    Example:
        >>> paths = jp.simulate_sde(jp.NoisyVanDerPol(), 100.0, key=jax.random.key(0))
        >>> paths.ys.shape          # (1, 2001, 3)
    """
    if not isinstance(model, AbstractNoisyOscillator):
        raise ValueError(f"model must be an AbstractNoisyOscillator, got {type(model).__name__}")
    _check_dt(model, dt)
    check_scheme(model, scheme)
    if not isinstance(save_every, int) or save_every < 1:
        raise ValueError(f"save_every must be a positive int, got {save_every!r}")
    place = resolve_devices(devices)
    padded = num_paths if place is None else place.round_up(num_paths)
    keys, y = start_states_jit(model, key, _path_starts(model, y0, padded))
    n = max(int(math.ceil(t1 / dt - 1e-9)), 1)
    n = int(math.ceil(n / save_every)) * save_every
    # Laid out by path (GSPMD): each path's arithmetic is unchanged, so results are identical.
    y, keys = put_batch((y, keys), place)
    ts, ys = run_paths(
        model,
        scheme,
        y,
        keys,
        device_array(dt, float),
        device_array(0.0, float),
        args,
        n,
        CHUNK_LEN,
        save_every,
    )
    return SamplePaths(ts=ts, ys=ys[:num_paths])
