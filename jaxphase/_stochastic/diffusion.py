"""Phase diffusion against amplitude fluctuation of a noisy limit-cycle oscillator."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, PRNGKeyArray

from .._cycle.result import LimitCycle
from .._phase import asymptotic_phase, phase_estimate
from .noise import AbstractNoisyOscillator
from .return_times import simulate_sde

# Bootstrap resamples of the paths for the standard error of D_phi (fixed seed: the error bar
# of a given run is reproducible).
_BOOTSTRAP = 400
# Lags on which the time-averaged variance is evaluated and fitted.
_NUM_LAGS = 16


class PhaseDiffusion(eqx.Module):
    """Growth of the phase variance and size of the amplitude fluctuation of an ensemble.

    The phase of each sampled state is its asymptotic phase (`jaxphase.asymptotic_phase`: the
    exact isochron it lies on, wherever it is in the basin), lifted to a continuous function of
    time along each path.

    Attributes:
        ts: sample times (time units), from the start on the cycle.
        phase_variance: ``Var_paths[theta(t) - theta(0)]`` (rad^2), the ensemble variance of the
            lifted phase from the common start (one Monte-Carlo estimate per time: relative
            standard error ``sqrt(2 / (paths - 1))``, and correlated in time).
        amplitude_variance: ``Var_paths[d(t)]`` with ``d`` the distance from the cycle (state
            units squared).
        lags: the lags ``tau`` (time units) of ``lag_variance``.
        lag_variance: ``Var[theta(s + tau) - theta(s)]`` over every path and every start ``s``
            (rad^2): the time-averaged mean squared phase displacement, the estimate ``D_phi`` is
            fitted to (far less scatter than ``phase_variance`` at one time).
        diffusion: ``D_phi`` (rad^2 per time unit): half the least-squares slope of
            ``lag_variance`` against ``lags`` (``Var ~ 2 D_phi tau + offset``; the offset absorbs
            the transient of coloured noise, shorter than the smallest fitted lag).
        diffusion_stderr: standard error of ``diffusion`` from a bootstrap over the paths (the
            paths are independent; the windows along one path are not).
        offset: the fitted line's intercept (rad^2): ``offset + 2 D_phi t`` is the line to
            compare with ``phase_variance``.
        amplitude_diffusion: half the slope of ``amplitude_variance`` over the second half of
            the run (state units^2 per time unit; ~0 when the amplitude is confined).
        frequency: mean phase velocity over the run (rad per time unit).
        max_distance: the largest distance from the cycle seen (state units).
        num_paths: paths in the statistics: those whose every sample has a converged asymptotic
            phase (a state at the phaseless set, e.g. an unstable focus, has none).
        ambiguous_steps: sample steps whose phase advance differs from ``omega * dt_sample`` by
            more than pi/2, where lifting the phase is ambiguous (sample more often, smaller
            ``save_every``, if this is not 0).
    """

    ts: Array
    phase_variance: Array
    amplitude_variance: Array
    lags: Array
    lag_variance: Array
    diffusion: float
    diffusion_stderr: float
    offset: float
    amplitude_diffusion: float
    frequency: float
    max_distance: float
    num_paths: int
    ambiguous_steps: int


def _lag_moments(theta: np.ndarray, ks: np.ndarray):
    """Per path and lag ``k``: the sums of ``theta[t + k] - theta[t]`` and of its square over
    all starts ``t``, and the number of starts."""
    s1 = np.empty((theta.shape[0], ks.size))
    s2 = np.empty_like(s1)
    for j, k in enumerate(ks):
        d = theta[:, k:] - theta[:, :-k]
        s1[:, j] = d.sum(1)
        s2[:, j] = (d * d).sum(1)
    return s1, s2, theta.shape[1] - ks


def _msd_slope(w, s1, s2, nk, taus):
    """Variance at each lag for path weights ``w`` (``(B, P)``) and the least-squares line
    through it: returns ``(variances (B, K), slopes (B,), intercepts (B,))``."""
    tot = w.sum(1, keepdims=True) * nk[None, :]
    mean = (w @ s1) / tot
    var = (w @ s2) / tot - mean**2
    a = np.stack([np.ones_like(taus), taus], 1)
    coef = np.linalg.lstsq(a, var.T, rcond=None)[0]
    return var, coef[1], coef[0]


def phase_diffusion(
    model: AbstractNoisyOscillator,
    cycle: LimitCycle,
    t1: float,
    *,
    key: PRNGKeyArray,
    num_paths: int = 64,
    dt: float = 0.005,
    save_every: int = 20,
    fit_lags: tuple[float, float] | None = None,
    devices=None,
) -> PhaseDiffusion:
    """Phase diffusion coefficient and amplitude fluctuation of ``model`` around ``cycle`` (the
    limit cycle of ``model.oscillator``).

    Paths start at the cycle's phase zero (`simulate_sde`, samples every ``save_every * dt``,
    which must be at most a period / 8). The phase of every sampled state is its asymptotic
    phase (`jaxphase.asymptotic_phase`, tolerances 1e-8, phase_tol 1e-6 rad), not the linear
    isochron, which is only O(distance^2) accurate and at the paper's noise (n = 0.3, states up
    to 1.6 from the cycle) was off by up to 1.8 rad. It is lifted in time along each path.

    ``D_phi`` is fitted to the time-averaged variance of the phase displacement over lags
    ``tau`` in ``fit_lags`` (default ``(t1 / 10, t1 / 4)``, which must exceed the noise's
    correlation time), pooled over every start along every path: with 64 paths of t1 = 400 the
    ensemble variance at one time scatters by ~18 % (``sqrt(2/63)``) and its slope over half
    the run by a factor of several between keys, the pooled estimate far less (its bootstrap
    standard error is returned). For weak white noise ``<xi xi^T> = 2 D delta`` it approaches
    the phase-reduction value ``(1/T) int_0^T Z^T D Z dt`` (tested on Stuart–Landau and Van der
    Pol). ``devices="all"`` shards the paths across devices (equal to the one-device result to
    round-off; see `simulate_sde`).

    Example:
        >>> pd = jp.phase_diffusion(jp.NoisyVanDerPol(), cycle, 400.0, key=jax.random.key(0))
        >>> pd.diffusion, pd.diffusion_stderr, pd.amplitude_diffusion
    """
    period = float(cycle.period)
    if save_every * dt > period / 8:
        raise ValueError(
            f"save_every * dt = {save_every * dt} must be <= period / 8 = {period / 8:.4g} to "
            "lift the phase in time"
        )
    lo, hi = (t1 / 10, t1 / 4) if fit_lags is None else (float(fit_lags[0]), float(fit_lags[1]))
    ds = save_every * dt
    if not 0 < lo < hi <= t1 / 2 or hi - lo < 2 * ds:
        raise ValueError(
            f"fit_lags = ({lo:g}, {hi:g}) must satisfy 0 < lo < hi <= t1 / 2 = {t1 / 2:g}, "
            f"with at least two samples ({ds:g} apart) between them"
        )
    if num_paths < 2:
        raise ValueError(f"num_paths must be >= 2 for a variance, got {num_paths}")
    paths = simulate_sde(
        model,
        t1,
        key=key,
        num_paths=num_paths,
        dt=dt,
        save_every=save_every,
        y0=cycle.y0,
        devices=devices,
    )
    ys = paths.ys[..., : model.dim]
    P, T, n = ys.shape
    flat = ys.reshape(-1, n)
    res = asymptotic_phase(
        model.oscillator, cycle, flat, rtol=1e-8, atol=1e-8, phase_tol=1e-6, devices=devices
    )
    _, dist = jax.jit(phase_estimate)(cycle, flat)
    theta = np.asarray(res.phase).reshape(P, T)
    ok = np.all(np.isfinite(theta), axis=1)
    theta = np.unwrap(theta[ok], axis=1)
    dist = np.asarray(dist).reshape(P, T)[ok]
    ts = np.asarray(paths.ts)
    used = int(ok.sum())
    if used < 2:
        raise ValueError(
            f"only {used} of {P} paths have an asymptotic phase at every sample (the others "
            "reached the phaseless set or left the basin)"
        )
    steps = np.diff(theta, axis=1) - float(cycle.omega) * ds
    ambiguous = int(np.sum(np.abs(steps) > np.pi / 2))
    freq = float(np.mean((theta[:, -1] - theta[:, 0]) / (ts[-1] - ts[0])))
    pv = (theta - theta[:, :1]).var(0, ddof=1)
    av = dist.var(0, ddof=1)
    w = ts >= ts[-1] / 2
    aslope = np.polyfit(ts[w], av[w], 1)[0]

    k_lo, k_hi = int(np.ceil(lo / ds - 1e-9)), int(np.floor(hi / ds + 1e-9))
    ks = np.unique(np.linspace(k_lo, k_hi, _NUM_LAGS).round().astype(int))
    taus = ks * ds
    s1, s2, nk = _lag_moments(theta, ks)
    var, slope, icpt = _msd_slope(np.ones((1, used)), s1, s2, nk, taus)
    rng = np.random.default_rng(0)
    counts = rng.multinomial(used, np.full(used, 1 / used), size=_BOOTSTRAP).astype(float)
    _, bslopes, _ = _msd_slope(counts, s1, s2, nk, taus)
    return PhaseDiffusion(
        ts=jnp.asarray(ts),
        phase_variance=jnp.asarray(pv),
        amplitude_variance=jnp.asarray(av),
        lags=jnp.asarray(taus),
        lag_variance=jnp.asarray(var[0]),
        diffusion=float(slope[0] / 2),
        diffusion_stderr=float(np.std(bslopes, ddof=1) / 2),
        offset=float(icpt[0]),
        amplitude_diffusion=float(aslope / 2),
        frequency=freq,
        max_distance=float(dist.max()),
        num_paths=used,
        ambiguous_steps=ambiguous,
    )
