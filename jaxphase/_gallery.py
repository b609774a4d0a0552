"""The figure gallery: one function per figure of the paper that jaxphase reproduces.

Each ``figN(out, *, quick=False)`` computes its figure with public jaxphase APIs and
`jaxphase.plot` helpers only, writes ``out/<name>.png`` and returns the numbers the figure shows
(JSON-serialisable floats, lists and strings). ``quick=True`` shrinks grids, ensembles and
sample counts (for CI; its time, mostly compilation, is in benchmarks/results/latency.md).
Each figure's wall time in the full mode is recorded in docs/figures/gallery/figures.json, the one
source of the timing table in docs/reproduction.md. `make_gallery` runs a selection, records each figure's wall
time, and reports a failing figure in one line while the others still run.

Conventions are the library's (docs/conventions.md): phase in radians in [0, 2 pi), zero at the
cycle's ``y0`` (Van der Pol: the maximum of x; stick-slip: the paper's reference state reached
at t = 200 from (1, 1), via `jaxphase.PaperReference`).

Example:
    >>> from jaxphase._gallery import make_gallery
    >>> index = make_gallery("figs", quick=True, only=["fig4", "fig6b"])
    >>> index["figures"]["fig4"]["numbers"]["period"]          # 6.66328...
"""

from __future__ import annotations

import functools
import json
import os
import time
import traceback
from collections.abc import Callable, Iterable

import numpy as np

from ._files import write_json

TWO_PI = 2 * np.pi

#: The paper's initial conditions of Fig. 4 (Van der Pol, mu = 1).
VDP_ICS = ((0.0, 0.5), (-1.0, -0.75), (1.0, 0.75))
#: Three initial states for Fig. 9 (stick-slip); any state in the basin would do.
BELT_ICS = ((0.9, 0.6), (1.12, -0.4), (1.0, 1.0))


def _float(a) -> float:
    return float(np.asarray(a))


def _path(out, name: str) -> str:
    return os.path.join(os.fspath(out), f"{name}.png")


def _close(fig) -> None:
    import matplotlib.pyplot as plt

    plt.close(fig)


# -- shared computations (each done once per process, reused by the figures that need it) ------


@functools.cache
def _vdp():
    import jaxphase as jp

    model = jp.VanDerPol(mu=1.0)
    return model, jp.find_limit_cycle(model)


@functools.cache
def _vdp_map(quick: bool):
    import jaxphase as jp

    model, cycle = _vdp()
    n = 60 if quick else 300
    return jp.isochron_map(model, cycle, (-3.0, 3.0), (-3.0, 3.0), n, progress=False)


@functools.cache
def _belt():
    import jaxphase as jp

    model = jp.BeltFriction()
    return model, jp.find_limit_cycle(model, phase_condition=jp.PaperReference(), num_points=5000)


@functools.cache
def _noisy():
    import jaxphase as jp

    model = jp.NoisyVanDerPol()
    return model, jp.find_limit_cycle(model.oscillator)


@functools.cache
def _return_times(quick: bool):
    import jax

    import jaxphase as jp

    model, cycle = _noisy()
    T = _float(cycle.period)
    # Full: 16 paths x 1200 cycles (the paper averages over 1200 cycles of one trajectory).
    paths, cycles = (8, 120) if quick else (16, 1200)
    rt = jp.return_times(
        model,
        jp.paper_sections(),
        key=jax.random.key(0),
        num_paths=paths,
        num_cycles=cycles,
        max_store=cycles + 16,
        strobe_period=T,
        max_strobe=60,
        y0=cycle.y0,
    )
    return rt, paths, cycles


# -- the figures ---------------------------------------------------------------------------


def fig3(out, *, quick: bool = False) -> dict:
    """Fig. 3: recovery of the soft impact oscillator from the reset x(5) -> 0.9 x(5)."""
    import jaxphase as jp
    import jaxphase.plot as jpp

    model = jp.SoftImpactOscillator()
    orbit = jp.find_periodic_orbit(model)
    cycles = 40 if quick else 80
    resp = jp.reset_response(model, orbit, t_reset=5.0, factor=0.9, num_cycles=cycles)
    fig = jpp.reset_response(resp, model)
    ax = fig.axes[0]
    # Show the first 25 forcing cycles, where the two histories visibly differ.
    ax.set_xlim(0.0, 5.0 + 25 * _float(model.forcing_period))
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo, hi + 0.3 * (hi - lo))  # room for the legend above the peaks
    ax.legend(fontsize=8, loc="upper right", ncols=2)
    fig.suptitle("Soft impact oscillator: recovery from x(5) → 0.9 x(5) (cf. paper Fig. 3)")
    from .plot import savefig

    savefig(fig, _path(out, "fig3"))
    _close(fig)
    rec = {}
    for f in (0.5, 0.1, 0.01):
        c = resp.cycles_to_recover(f)
        rec[str(f)] = None if c is None else int(c)
    return {
        "forcing_period": _float(model.forcing_period),
        "response_period_multiple": int(orbit.multiple),
        "map_multiplier_moduli": [float(abs(z)) for z in np.asarray(orbit.map_multipliers)],
        "contraction_per_forcing_cycle": _float(resp.contraction),
        "initial_deviation": _float(resp.deviation[0]),
        "cycles_to_recover_below_fraction": rec,
        "floquet_cycles_to_1e-2": float(resp.predicted_cycles(0.01)),
        "num_cycles_simulated": cycles,
    }


def fig4(out, *, quick: bool = False) -> dict:
    """Fig. 4: Van der Pol time histories and phase portrait from the paper's three states."""
    import jaxphase as jp
    import jaxphase.plot as jpp

    model, cycle = _vdp()
    ics = np.asarray(VDP_ICS)
    res = jp.asymptotic_phase(model, cycle, ics)
    fig = jpp.time_histories(model, cycle, ics, t1=30.0, path=_path(out, "fig4"))
    _close(fig)
    return {
        "period": _float(cycle.period),
        "initial_conditions": ics.tolist(),
        "asymptotic_phase_rad": [float(p) for p in np.asarray(res.phase)],
        "status": [jp.PhaseStatus(int(s)).name for s in np.asarray(res.status)],
    }


def fig5(out, *, quick: bool = False) -> dict:
    """Fig. 5: isochrons of Van der Pol (mu = 1) over [-3, 3]^2, in the library's cyclic colour
    map (0 and 2 pi one colour; the paper's jet is ``cmap="jet"`` in `jaxphase.plot`)."""
    import jaxphase as jp
    import jaxphase.plot as jpp

    model, cycle = _vdp()
    t0 = time.perf_counter()
    pm = _vdp_map(quick)
    sec = time.perf_counter() - t0
    levels = [TWO_PI * k / 10 for k in range(10)]
    back = None
    if not quick:
        # Backward-integrated isochrons as an independent overlay (dashed white).
        back = jp.backward_isochrons(model, cycle, levels, periods=6, samples=150)
    back_err = None
    if back is not None:
        # Independent check: the asymptotic phase of points on the backward-integrated curves
        # (every 20th point, away from the repelling origin) against their level.
        pts, want = [], []
        for th, curves in back.items():
            for c in curves:
                c = c[np.all(np.isfinite(c), 1)][::20]
                c = c[np.linalg.norm(c, axis=1) > 0.05]
                pts.append(c)
                want.append(np.full(len(c), th))
        pts, want = np.concatenate(pts), np.concatenate(want)
        got = np.asarray(jp.asymptotic_phase(model, cycle, pts).phase)
        back_err = float(np.max(np.abs((got - want + np.pi) % TWO_PI - np.pi)))
    fig = jpp.phase_map(
        pm,
        cycle,
        levels=levels,
        backward=back,
        path=_path(out, "fig5"),
        title="Van der Pol μ = 1: isochrons at θ = 2πk/10 (cf. paper Fig. 5)",
    )
    _close(fig)
    status = np.asarray(pm.status)
    return {
        "grid": list(np.asarray(pm.phase).shape),
        "xlim": [-3.0, 3.0],
        "ylim": [-3.0, 3.0],
        "fraction_converged": float(np.mean(status == 0)),
        "isochron_levels_rad": levels,
        "backward_isochrons": back is not None,
        "backward_isochron_max_phase_error_rad": back_err,
        "map_seconds": sec,
    }


def fig6a(out, *, quick: bool = False) -> dict:
    """Fig. 6a: the Van der Pol asymptotic phase as a surface over the state plane."""
    import jaxphase.plot as jpp

    pm = _vdp_map(quick)
    fig = jpp.phase_surface(
        pm,
        path=_path(out, "fig6a"),
        title="Van der Pol μ = 1: asymptotic phase (cf. Fig. 6a)",
    )
    _close(fig)
    ph = np.asarray(pm.phase)
    return {
        "grid": list(ph.shape),
        "phase_min_rad": float(np.nanmin(ph)),
        "phase_max_rad": float(np.nanmax(ph)),
    }


def fig6b(out, *, quick: bool = False) -> dict:
    """Fig. 6b: the Van der Pol iPRC, adjoint method, with autodiff and direct kicks overlaid."""
    import jax.numpy as jnp

    import jaxphase as jp
    import jaxphase.plot as jpp

    model, cycle = _vdp()
    n_direct = 32 if quick else 64
    adj = jp.phase_response(model, cycle, num_points=256)
    auto = jp.phase_response(model, cycle, method=jp.AutodiffPRC(), num_points=n_direct)
    direct = jp.phase_response(
        model, cycle, num_points=n_direct, method=jp.DirectPRC(amplitude=1e-3, cycles=3)
    )
    fig = jpp.prc_curve(
        adj,
        model,
        others=[auto, direct],
        labels=["adjoint", "autodiff", "direct kicks A = 1e-3"],
        title="Van der Pol μ = 1: infinitesimal PRC (cf. paper Fig. 6b)",
        path=_path(out, "fig6b"),
    )
    _close(fig)
    th_d = jnp.asarray(direct.theta)
    Z_ref = adj.evaluate(th_d)
    Z = np.asarray(adj.Z)
    theta = np.asarray(adj.theta)
    return {
        "period": _float(cycle.period),
        "Zx_min": float(Z[:, 0].min()),
        "Zx_min_at_rad": float(theta[np.argmin(Z[:, 0])]),
        "Zx_max": float(Z[:, 0].max()),
        "Zx_max_at_rad": float(theta[np.argmax(Z[:, 0])]),
        "max_abs_adjoint_minus_autodiff": float(jnp.max(jnp.abs(auto.evaluate(th_d) - Z_ref))),
        "max_abs_adjoint_minus_direct": float(jnp.max(jnp.abs(direct.Z - Z_ref))),
        "direct_points": n_direct,
    }


def fig7a(out, *, quick: bool = False) -> dict:
    """Fig. 7a: a noisy Van der Pol trajectory, points strobed at T, the three sections."""
    import jax

    import jaxphase as jp
    import jaxphase.plot as jpp

    model, cycle = _noisy()
    T = _float(cycle.period)
    n = 30 if quick else 60
    paths = jp.simulate_sde(
        model, n * T, key=jax.random.key(0), num_paths=1, y0=cycle.y0, save_every=5
    )
    # Strobe the path that is shown, at t = k T (linear interpolation of the saved samples).
    ts, ys = np.asarray(paths.ts), np.asarray(paths.ys)[0]
    tk = T * np.arange(1, n)
    strobe = np.stack([np.interp(tk, ts, ys[:, i]) for i in range(2)], -1)
    fig = jpp.noisy_trajectory(
        paths, cycle=cycle, sections=jp.paper_sections(), strobe=strobe, model=model.oscillator
    )
    ax = fig.axes[0]
    ax.set_title(f"Noisy Van der Pol, {n} cycles, strobed at T = {T:.4f} (cf. Fig. 7a)", fontsize=9)
    from .plot import savefig

    savefig(fig, _path(out, "fig7a"))
    _close(fig)
    return {"deterministic_period": T, "cycles_shown": n, "num_strobe_points": int(tk.size)}


def fig7b(out, *, quick: bool = False) -> dict:
    """Fig. 7b: return times to the paper's three sections, mean and standard deviation."""
    import jaxphase.plot as jpp

    model, cycle = _noisy()
    rt, paths, cycles = _return_times(quick)
    fig = jpp.return_time_panels(rt)
    fig.suptitle(
        f"Noisy Van der Pol: return times to the paper's sections, T = {_float(cycle.period):.4f};"
        f"\n{paths} paths, each run for {cycles} T (returns are longer than T, so fewer returns)",
        fontsize=9,
    )
    from .plot import savefig

    savefig(fig, _path(out, "fig7b"))
    _close(fig)
    summ = rt.summary()
    T = _float(cycle.period)
    return {
        "deterministic_period": T,
        "num_paths": paths,
        "num_cycles_per_path": cycles,
        "returns_of_path_0": {
            name: int(np.isfinite(np.asarray(rt.times)[0, j]).sum())
            for j, name in enumerate(rt.section_names)
        },
        "sections": {
            name: {k: v for k, v in s.items() if isinstance(v, (int, float))}
            for name, s in summ.items()
        },
        "mean_minus_T": {name: float(s["mean"]) - T for name, s in summ.items()},
    }


def fig9(out, *, quick: bool = False) -> dict:
    """Fig. 9: three stick-slip trajectories converging onto the stick-slip cycle."""
    import jaxphase.plot as jpp

    model, cyc = _belt()
    fig = jpp.stick_slip_trajectories(model, cyc, np.asarray(BELT_ICS), t1=10.0)
    x_land = [float(v) for v in fig.x_land]
    ax = fig.axes[0]
    ax.set_xlabel("x [length units]")
    ax.set_ylabel("ẋ [length units / time unit]")
    ax.set_title(
        f"Stick-slip cycle: T = {_float(cyc.period):.4f}, "
        f"stick fraction {100 * _float(cyc.stick_fraction):.2f} % (cf. Fig. 9)"
    )
    from .plot import savefig

    savefig(fig, _path(out, "fig9"))
    _close(fig)
    return {
        "period": _float(cyc.period),
        "stick_fraction": _float(cyc.stick_fraction),
        "x_land": _float(cyc.x_land),
        "x_release": _float(cyc.x_release),
        "floquet_multipliers": [float(abs(z)) for z in np.asarray(cyc.floquet_multipliers)],
        "initial_conditions": [list(p) for p in BELT_ICS],
        "first_landing_x": x_land,
        "stick_set_x": [1 - _float(model.mu / model.k), _float(model.x_release)],
    }


def fig10(out, *, quick: bool = False) -> dict:
    """Fig. 10: exact asymptotic phase of the stick-slip oscillator over the state plane."""
    import jaxphase as jp
    import jaxphase.plot as jpp

    model, cyc = _belt()
    n = 60 if quick else 240
    x = np.linspace(0.8, 1.2, n)
    y = np.linspace(-3.0, 2.5, n)
    t0 = time.perf_counter()
    pm = jp.isochron_map(model, cyc, grid=(x, y), chunk_size=x.size * y.size, progress=False)
    sec = time.perf_counter() - t0
    from .plot import savefig

    # The paper's parameters (v = 0.1 the belt speed, k = 1000 the stiffness), exact event mode.
    fig = jpp.phase_surface(
        pm, title="Stick-slip oscillator (v = 0.1, k = 1000): asymptotic phase (cf. Fig. 10)"
    )
    fig.axes[0].set_xlabel("x [length units]")
    fig.axes[0].set_ylabel("ẋ [length units / time unit]")
    savefig(fig, _path(out, "fig10"))
    _close(fig)
    fig = jpp.phase_map(
        pm,
        cyc.as_limit_cycle(),
        levels=8,
        title=(
            "Stick-slip oscillator (v = 0.1, k = 1000): asymptotic phase and isochrons "
            f"θ = 2πk/8\n(cf. Fig. 10; exact event mode, {n} × {n} grid)"
        ),
    )
    fig.axes[0].set_xlabel("x [length units]")
    fig.axes[0].set_ylabel("ẋ [length units / time unit]")
    savefig(fig, _path(out, "fig10_map"))
    _close(fig)
    status = np.asarray(pm.status)
    return {
        "grid": [n, n],
        "xlim": [float(x[0]), float(x[-1])],
        "ylim": [float(y[0]), float(y[-1])],
        "fraction_ok": float(np.mean(status == 0)),
        "map_seconds": sec,
        "extra_png": "fig10_map.png",
    }


def _eta_period(eta, phase, ok):
    """The eta-period ``2 pi / (d phase / d eta)`` of the rising (linear) branches of the
    response, from the median finite-difference slope of the data (wraps excluded)."""
    e, p = np.asarray(eta)[ok], np.asarray(phase)[ok]
    slope = np.diff(p) / np.diff(e)
    rising = slope[(slope > 0) & (np.abs(np.diff(p)) < np.pi)]
    if rising.size < 3:
        return None
    return float(TWO_PI / np.median(rising))


def _zigzag_end(eta, phase, ok):
    """The largest eta at which the response still falls (the right end of the last falling
    branch: a negative finite-difference slope between neighbours, wraps excluded), or None."""
    e, p = np.asarray(eta)[ok], np.asarray(phase)[ok]
    d = np.diff(p)
    falling = (d < 0) & (np.abs(d) < np.pi)
    return float(e[1:][falling].max()) if falling.any() else None


def fig11a(out, *, quick: bool = False) -> dict:
    """Fig. 11a: time histories after the kicks x -> eta x, eta = 0.97, 0.96, 0.92."""
    import jax.numpy as jnp

    import jaxphase as jp

    from .plot._style import new_figure, savefig

    model, cyc = _belt()
    t_ref, tau, span = 200.0, 5.0, 7.0
    etas = np.array([0.97, 0.96, 0.92])
    ref = jp.hybrid_simulate(model, jnp.array([[1.0, 1.0]]), t_ref + tau)
    yp = np.asarray(ref.y[0])
    kicked = np.stack([np.r_[yp[0], etas * yp[0]], np.full(4, yp[1])], -1)
    ts = jnp.linspace(t_ref + tau, t_ref + tau + span, 2001)
    run = jp.hybrid_simulate(model, jnp.asarray(kicked), t_ref + tau + span, t0=t_ref + tau, ts=ts)
    pre_ts = jnp.linspace(t_ref, t_ref + tau, 501)
    pre = jp.hybrid_simulate(model, jnp.array([[1.0, 1.0]]), t_ref + tau, ts=pre_ts)
    resp = jp.eta_response(model, cyc, etas, tau=tau, t_ref=t_ref)
    fig, ax = new_figure(figsize=(10, 3.6))
    tt = np.asarray(ts) - t_ref
    ax.plot(np.asarray(pre_ts) - t_ref, np.asarray(pre.ys[0, :, 0]), "k--", lw=1)
    ax.plot(tt, np.asarray(run.ys[0, :, 0]), "k--", lw=1, label="unperturbed")
    for k, (e, col) in enumerate(zip(etas, ("tab:blue", "tab:red", "k"), strict=True)):
        ax.plot(
            tt,
            np.asarray(run.ys[k + 1, :, 0]),
            color=col,
            lw=1.1,
            label=f"η = {e:g}: Δθ = {float(resp.shift[k]):+.3f} rad",
        )
    ax.axvline(tau, color="0.5", lw=0.8, ls=":")
    ax.set_xlabel(f"t − {t_ref:g} [time units] (kick x → ηx at t − {t_ref:g} = {tau:g})")
    ax.set_ylabel("x [length units]")
    ax.set_title("Stick-slip oscillator: phase shifts after x → ηx (cf. paper Fig. 11a)")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    savefig(fig, _path(out, "fig11a"))
    _close(fig)
    return {
        "t_ref": t_ref,
        "tau": tau,
        "eta": etas.tolist(),
        "phase_shift_rad": [float(s) for s in np.asarray(resp.shift)],
        "status": [int(s) for s in np.asarray(resp.status)],
    }


def fig11b(out, *, quick: bool = False) -> dict:
    """Fig. 11b: asymptotic phase after x -> eta x at t = t_ref + 5, eta in [0.6, 1.07]."""
    import jaxphase as jp
    import jaxphase.plot as jpp

    model, cyc = _belt()
    k = 95 if quick else 941
    eta = np.linspace(0.6, 1.07, k)
    resp = jp.eta_response(model, cyc, eta, tau=5.0)
    fig = jpp.eta_response(resp)
    ax = fig.axes[0]
    ax.set_xlabel("η (kick x → ηx at t = t_ref + 5)")
    ax.set_ylabel("asymptotic phase after the kick [rad]")
    ax.set_title("Stick-slip oscillator: response to x → ηx (cf. paper Fig. 11b)")
    ok = np.asarray(resp.status) == 0
    period = _eta_period(resp.eta, resp.phase, ok)
    zigzag_end = _zigzag_end(resp.eta, resp.phase, ok)
    # Below eta x = 1 - mu / k the kicked state (eta x, v) is off the stick set (the spring
    # force exceeds the static limit): the block slips first and the phase falls with eta.
    x_kick = _float(resp.y_perturbed[0])
    stick_edge = (1 - _float(model.mu / model.k)) / x_kick
    ax.axvline(stick_edge, color="0.4", lw=0.8, ls=":")
    ax.annotate(
        f"η x = 1 − μ/k\n(η = {stick_edge:.4f})",
        (stick_edge, 0.97),
        xycoords=("data", "axes fraction"),
        xytext=(3, 0),
        textcoords="offset points",
        fontsize=7,
        va="top",
    )
    if period is not None:
        ax.set_title(
            "Stick-slip oscillator: response to x → ηx (cf. paper Fig. 11b)\n"
            f"η-period of the rising branches {period:.4f} (paper: ≃ 0.105)",
            fontsize=10,
        )
    from .plot import savefig

    savefig(fig, _path(out, "fig11b"))
    _close(fig)
    return {
        "eta_range": [0.6, 1.07],
        "num_eta": k,
        "fraction_ok": float(np.mean(ok)),
        "eta_period_linear": _float(resp.eta_period_linear),
        "eta_period_from_slope": period,
        "x_at_kick": x_kick,
        "zigzag_end_eta": zigzag_end,
        "stick_set_edge_eta": stick_edge,
    }


def diffusion(out, *, quick: bool = False) -> dict:
    """The abstract's claim (no figure in the paper): with noise, the phase of noisy Van der Pol
    diffuses (variance growing linearly in time) while the amplitude variance saturates."""
    import jax

    import jaxphase as jp
    import jaxphase.plot as jpp

    _, cycle = _noisy()
    t1, paths = (100.0, 16) if quick else (400.0, 64)
    levels = (0.1, 0.3)
    results = [
        jp.phase_diffusion(
            jp.NoisyVanDerPol(n=n), cycle, t1, key=jax.random.key(4), num_paths=paths
        )
        for n in levels
    ]
    fig = jpp.phase_diffusion_curves(results, [f"n = {n:g}" for n in levels])
    fig.suptitle("Noisy Van der Pol: the phase diffuses, the amplitude saturates", fontsize=10)
    from .plot import savefig

    savefig(fig, _path(out, "diffusion"))
    _close(fig)
    return {
        "t1": t1,
        "num_paths": paths,
        "noise_n": list(levels),
        "D_phi_rad2_per_time": [float(r.diffusion) for r in results],
        "D_phi_stderr": [float(r.diffusion_stderr) for r in results],
        "ambiguous_steps": [int(r.ambiguous_steps) for r in results],
        "phase_variance_at_t1": [float(np.asarray(r.phase_variance)[-1]) for r in results],
        "amplitude_variance_at_t1": [float(np.asarray(r.amplitude_variance)[-1]) for r in results],
        "variance_ratio_at_t1": [
            float(np.asarray(r.phase_variance)[-1] / np.asarray(r.amplitude_variance)[-1])
            for r in results
        ],
    }


#: Every figure, in the paper's order (then the phase-diffusion claim of the abstract).
FIGURES: dict[str, Callable[..., dict]] = {
    "fig3": fig3,
    "fig4": fig4,
    "fig5": fig5,
    "fig6a": fig6a,
    "fig6b": fig6b,
    "fig7a": fig7a,
    "fig7b": fig7b,
    "fig9": fig9,
    "fig10": fig10,
    "fig11a": fig11a,
    "fig11b": fig11b,
    "diffusion": diffusion,
}


def make_gallery(
    out: str | os.PathLike,
    *,
    quick: bool = False,
    only: Iterable[str] | None = None,
    log: Callable[[str], None] | None = print,
) -> dict:
    """Make the figures ``only`` (default all of `FIGURES`) in the folder ``out``.

    Writes ``out/<name>.png`` for each figure and ``out/figures.json``, the index: for each
    figure its PNG, wall time (seconds, including JAX compilation on first use), status
    (``"ok"`` or ``"failed"``, with the error's first line) and the numbers it shows. A failing
    figure does not stop the others. With ``only``, the entries of the other figures in an
    existing index of the same mode are kept (``seconds`` is then this run's). Returns the
    index.

    Raises ``ValueError`` for an unknown figure name (before anything runs).
    """
    names = list(FIGURES) if only is None else list(only)
    bad = [n for n in names if n not in FIGURES]
    if bad:
        raise ValueError(f"unknown figure(s) {', '.join(bad)}; choose from {', '.join(FIGURES)}")
    os.makedirs(out, exist_ok=True)
    index = {"quick": bool(quick), "figures": {}}
    path = os.path.join(out, "figures.json")
    if only is not None and os.path.exists(path):
        # A partial rerun updates the index of a previous run in the same mode.
        try:
            with open(path) as f:
                old = json.load(f)
            if old.get("quick") == bool(quick):
                index["figures"] = {
                    k: v for k, v in old.get("figures", {}).items() if k not in names
                }
        except (OSError, ValueError):
            pass
    total = time.perf_counter()
    for name in names:
        t0 = time.perf_counter()
        try:
            numbers = FIGURES[name](out, quick=quick)
            entry = {"status": "ok", "png": f"{name}.png", "numbers": numbers}
        except Exception as e:  # one failing figure must not stop the gallery
            first = (str(e).strip().splitlines() or [type(e).__name__])[0]
            entry = {
                "status": "failed",
                "error": f"{type(e).__name__}: {first}",
                "traceback": traceback.format_exc(),
            }
        entry["seconds"] = time.perf_counter() - t0
        index["figures"][name] = entry
        if log is not None:
            if entry["status"] == "ok":
                log(f"{name}: ok ({entry['seconds']:.1f} s)")
            else:
                log(f"{name}: FAILED ({entry['seconds']:.1f} s): {entry['error']}")
        # Write the index after each figure, so an interrupted run keeps what it finished.
        index["seconds"] = time.perf_counter() - total
        order = {k: i for i, k in enumerate(FIGURES)}
        index["figures"] = dict(
            sorted(index["figures"].items(), key=lambda kv: order.get(kv[0], len(order)))
        )
        write_json(path, index, indent=2, default=_json_default)  # atomic: never half-written
    return index


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, complex):
        return [o.real, o.imag]
    return str(o)


# -- freshness of committed figures -----------------------------------------------------------

#: Figures that are not drawn by a gallery function: the README's main-job figure, drawn by
#: ``jaxphase isochrons`` (its command is in scripts/regenerate_figures.py). The files whose
#: code draws it.
OTHER_FIGURE_CODE = {
    "vdp_isochrons": (
        "jaxphase/cli/isochrons.py",
        "jaxphase/_isochron.py",
        "jaxphase/_phase.py",
        "jaxphase/_rk.py",
        "jaxphase/_adjoint_samples.py",
        "jaxphase/_cycle/__init__.py",
        "jaxphase/_cycle/find.py",
        "jaxphase/_cycle/flow.py",
        "jaxphase/_cycle/guess.py",
        "jaxphase/_cycle/phase_condition.py",
        "jaxphase/_cycle/problem.py",
        "jaxphase/_cycle/result.py",
        "jaxphase/_cycle/shooting.py",
        "jaxphase/_cycle/verify.py",
        "jaxphase/plot/_phase_maps.py",
        "jaxphase/plot/_style.py",
    ),
}


def figure_owner(stem: str) -> str | None:
    """The gallery function (or `OTHER_FIGURE_CODE` entry) that draws ``<stem>.png``:
    ``fig10_map`` is drawn by ``fig10``."""
    if stem in FIGURES or stem in OTHER_FIGURE_CODE:
        return stem
    owners = [k for k in FIGURES if stem.startswith(k + "_")]
    return max(owners, key=len) if owners else None


def _code_parts(name: str) -> tuple[list[str], list[str]]:
    """``(functions, files)``: the `_gallery` functions the figure ``name`` runs (its own and the
    helpers it calls, transitively) and the files (relative to the repository root) of every
    ``jp.X`` and ``jpp.X`` they name, with the plot style. A change anywhere in those files
    marks the figure stale; a change in what those modules import in turn does not (one
    level)."""
    import ast
    import inspect

    import jaxphase as jp
    import jaxphase.plot as jpp

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    if name in OTHER_FIGURE_CODE:
        return [], sorted(OTHER_FIGURE_CODE[name])
    here = globals()
    files = {"jaxphase/plot/_style.py"}
    seen, todo = set(), [name]
    while todo:
        fn = todo.pop()
        if fn in seen:
            continue
        seen.add(fn)
        tree = ast.parse(inspect.getsource(here[fn]).lstrip())
        for node in ast.walk(tree):
            if isinstance(node, ast.Name) and callable(here.get(node.id)) and node.id not in seen:
                if getattr(here[node.id], "__module__", None) == __name__:
                    todo.append(node.id)
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
                mod = {"jp": jp, "jpp": jpp}.get(node.value.id)
                obj = getattr(mod, node.attr, None) if mod is not None else None
                if obj is None:
                    continue
                try:
                    src = inspect.getsourcefile(obj)
                except TypeError:  # a constant or an instance: no source of its own
                    src = inspect.getsourcefile(type(obj))
                if src and os.path.abspath(src).startswith(root + os.sep):
                    files.add(os.path.relpath(src, root).replace(os.sep, "/"))
    return sorted(seen), sorted(files - {"jaxphase/_gallery.py"})


def figure_code_hash(name: str) -> tuple[str, list[str]]:
    """``(sha256, parts)``: the hash of the code that draws figure ``name`` (`_code_parts`: the
    source of its gallery functions, each with its name, and the files it names, each with its
    path), and the list of those parts."""
    import hashlib
    import inspect

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    functions, files = _code_parts(name)
    h = hashlib.sha256()
    for fn in functions:
        h.update(fn.encode() + b"\0" + inspect.getsource(globals()[fn]).encode() + b"\0")
    for rel in files:
        with open(os.path.join(root, rel), "rb") as f:
            h.update(rel.encode() + b"\0" + f.read() + b"\0")
    return h.hexdigest(), [f"jaxphase._gallery.{fn}" for fn in functions] + files


def numbers_hash(numbers) -> str:
    """sha256 of a figure's numbers (its ``figures.json`` entry) as canonical JSON."""
    import hashlib

    text = json.dumps(numbers, sort_keys=True, default=_json_default, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()
