"""Plots for noisy oscillators: the paper's Fig. 7 (trajectory with strobe points and sections;
return times with mean, standard deviation and histogram), isophases and phase diffusion."""

from __future__ import annotations

import numpy as np

from ._style import new_figure, savefig, state_label


def _section_line(ax, sec, xlim, ylim, **kw):
    """Draw a LinearSection (restricted to its half-plane) or a PolarSection as a curve."""
    if hasattr(sec, "normal"):
        a, b = np.asarray(sec.normal, dtype=float)[:2]
        c = float(sec.offset)
        if abs(b) > abs(a):
            xs = np.linspace(*xlim, 400)
            ys = (c - a * xs) / b
        else:
            ys = np.linspace(*ylim, 400)
            xs = (c - b * ys) / a
        if sec.where_normal is not None:
            wn, wo = np.asarray(sec.where_normal)[:2], float(sec.where_offset)
            keep = wn[0] * xs + wn[1] * ys > wo
            xs, ys = xs[keep], ys[keep]
        return ax.plot(xs, ys, **kw)
    r = np.linspace(float(sec.radii[0]), float(sec.radii[-1]), 200)
    ang = sec.orientation * np.interp(r, np.asarray(sec.radii), np.asarray(sec.angles))
    cx, cy = np.asarray(sec.centre)
    return ax.plot(cx + r * np.cos(ang), cy + r * np.sin(ang), **kw)


def _section_label(name, k: int) -> str:
    """``Σ1: x = 0`` from a section named ``Sigma1: x = 0`` (the same label in Fig. 7a and 7b);
    ``Σ{k+1}`` for an unnamed one."""
    name = str(name) if name else f"Sigma{k + 1}"
    return name.replace("Sigma", "Σ")


def noisy_trajectory(
    paths, *, cycle=None, sections=(), strobe=None, path_index=0, ax=None, path=None, model=None
):
    """Fig. 7a: a noisy trajectory in the oscillator plane (blue), the deterministic cycle
    (black), points strobed at the deterministic period (red) and sections (yellow).

    Arguments:
        paths: a `SamplePaths` from `jaxphase.simulate_sde`.
        cycle: the deterministic `LimitCycle` (optional).
        sections: sections to draw.
        strobe: ``(K, 2)`` strobe points (e.g. ``ReturnTimes.strobe[0]``).
        model: the deterministic oscillator (``NoisyVanDerPol().oscillator``), for the axes'
            names and units (default: ``x`` and ``x'`` in state units).
    """
    fig, ax = (ax.figure, ax) if ax is not None else new_figure(figsize=(5, 4.5))
    ys = np.asarray(paths.ys)[path_index]
    ax.plot(ys[:, 0], ys[:, 1], lw=0.4, color="tab:blue", label="noisy trajectory")
    if cycle is not None:
        s = np.asarray(cycle.states)
        ax.plot(s[:, 0], s[:, 1], color="k", lw=1, label="deterministic cycle")
    xlim, ylim = ax.get_xlim(), ax.get_ylim()
    for k, sec in enumerate(sections):
        (ln,) = _section_line(
            ax, sec, xlim, ylim, color="gold", lw=2, label="sections" if k == 0 else None
        )
        # Each section named at its end inside the axes, as the panels of Fig. 7b are.
        xs, ys_ = ln.get_xdata(), ln.get_ydata()
        inside = (xs > xlim[0]) & (xs < xlim[1]) & (ys_ > ylim[0]) & (ys_ < ylim[1])
        if inside.any():
            idx = np.nonzero(inside)[0]
            i = idx[int(0.85 * (idx.size - 1))]  # near the end, clear of the frame
            ax.annotate(
                _section_label(getattr(sec, "name", None), k).split(":")[0],
                (xs[i], ys_[i]),
                fontsize=9,
                fontweight="bold",
                ha="center",
                va="center",
                bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "gold", "alpha": 0.9},
            )
    if strobe is not None:
        st = np.asarray(strobe)
        st = st[np.isfinite(st[:, 0])]
        ax.plot(st[:, 0], st[:, 1], ".", color="red", ms=4, label="strobed at T")
    ax.set_xlim(xlim)
    ax.set_ylim(ylim)
    if model is not None:
        ax.set_xlabel(state_label(model, 0))
        ax.set_ylabel(state_label(model, 1))
    else:
        ax.set_xlabel("x [state units]")
        ax.set_ylabel("x' [state units / time unit]")
    # Below the axes: inside, it would cover the trajectory or a section's name.
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncols=2, frameon=False)
    return savefig(fig, path)


def return_time_panels(rt, *, path_index=0, bins=40, path=None):
    """Fig. 7b: for each section, the return times of one path against the return number (red
    dots), the pooled mean (blue dashed) and mean ± standard deviation (grey dashed), and beside
    it the histogram of all stored returns of all paths on the same return-time axis.

    Arguments:
        rt: a `ReturnTimes` (from `return_times`).
        path_index: the path whose returns are drawn against the return number.
        bins: histogram bins.
        path: save the figure there if given.

    Returns:
        The ``Figure``.
    """
    S = len(rt.section_names)
    fig, axes = new_figure(
        S,
        2,
        figsize=(7.2, 2.3 * S),
        sharey="row",
        squeeze=False,
        gridspec_kw={"width_ratios": [4, 1]},
    )
    mean, std = rt.mean, rt.std
    times = np.asarray(rt.times)
    for j in range(S):
        ax, hist = axes[j, 0], axes[j, 1]
        t = times[path_index, j]
        t = t[np.isfinite(t)]
        ax.plot(np.arange(1, t.size + 1), t, ".", ms=2, color="tab:red", label="return time")
        ax.axhline(mean[j], ls="--", color="tab:blue", label=f"mean {mean[j]:.3f}")
        for k, sgn in enumerate((-1, 1)):
            ax.axhline(
                mean[j] + sgn * std[j],
                ls="--",
                color="grey",
                lw=0.8,
                label=f"mean ± σ (σ = {std[j]:.3f})" if k == 0 else None,
            )
        ax.set_ylabel("return time\n[time units]")
        ax.set_xlim(0, max(t.size, 1) + 1)
        # Above the axes, never over the data; the section's name above its histogram.
        ax.legend(fontsize=7, loc="lower left", bbox_to_anchor=(0.0, 1.0), ncols=3, frameon=False)
        hist.set_title(_section_label(rt.section_names[j], j), fontsize=8)
        allt = times[:, j].ravel()
        hist.hist(allt[np.isfinite(allt)], bins=bins, color="tab:gray", orientation="horizontal")
        hist.set_xlabel("count (all paths)" if j == S - 1 else "")
        hist.tick_params(labelleft=False)
    axes[-1, 0].set_xlabel(
        f"n (return number of path {path_index}; {int(np.isfinite(times[path_index, -1]).sum())} "
        "returns to the last section)"
    )
    return savefig(fig, path)


def isophase_curves(curves, *, cycle=None, labels=None, ax=None, path=None, model=None):
    """Isophases (`PolarSection` s, e.g. ``MRTIsophase.section`` or ``AlmostIsophase.section``)
    over the deterministic cycle; ``model`` (the deterministic oscillator) names the axes."""
    fig, ax = (ax.figure, ax) if ax is not None else new_figure(figsize=(4.5, 4.5))
    if cycle is not None:
        s = np.asarray(cycle.states)
        ax.plot(s[:, 0], s[:, 1], color="k", lw=1)
    for k, c in enumerate(curves):
        _section_line(ax, c, None, None, lw=2, label=None if labels is None else labels[k])
    ax.set_aspect("equal")
    ax.set_xlabel(state_label(model, 0) if model is not None else "state 0")
    ax.set_ylabel(state_label(model, 1) if model is not None else "state 1")
    if labels is not None:
        ax.legend(fontsize=7)
    return savefig(fig, path)


def phase_diffusion_curves(results, labels, *, path=None):
    """The growth of the phase variance and the saturation of the amplitude variance, for
    several `PhaseDiffusion` results (one column each, linear axes so that linear growth can be
    judged by eye).

    Top row: the ensemble variance of the phase from the start (rad^2, line), the
    time-averaged variance of the phase displacement over lag ``tau`` that ``D_phi`` is fitted
    to (dots, at ``t = tau``), and the fitted line ``offset + 2 D_phi t`` (dashed) over the whole
    run, with ``D_phi`` and its standard error in the panel's title; grey, the range that the
    ensemble variance of that many paths falls in 95 % of the time about the line. Bottom row: the variance of
    the distance from the cycle (state units^2).

    Arguments:
        results: `PhaseDiffusion` s (from `phase_diffusion`).
        labels: one label per result (e.g. ``"n = 0.3"``).
        path: save the figure there if given.

    Returns:
        The ``Figure``.
    """
    k = len(results)
    fig, axes = new_figure(2, k, figsize=(3.6 * k + 0.4, 5.2), sharex=True, squeeze=False)
    for j, (r, lab) in enumerate(zip(results, labels, strict=True)):
        ts = np.asarray(r.ts)
        top, bottom = axes[0, j], axes[1, j]
        top.plot(ts, np.asarray(r.phase_variance), color="C0", lw=1.4, label="ensemble Var θ(t)")
        top.plot(
            np.asarray(r.lags),
            np.asarray(r.lag_variance),
            "o",
            ms=3.5,
            color="C1",
            label="time-averaged Var over lag τ = t",
        )
        line = np.maximum(r.offset + 2 * r.diffusion * ts, 0.0)
        top.plot(ts, line, "--", color="k", lw=1.0, label="fit 2 D_φ t + offset")
        # Where the ensemble variance of this many paths falls 95 % of the time about the line
        # (the sample variance of P Gaussian values has relative standard error sqrt(2/(P-1))).
        rel = 2 * np.sqrt(2 / max(r.num_paths - 1, 1))
        top.fill_between(
            ts,
            line * (1 - rel),
            line * (1 + rel),
            color="0.85",
            lw=0,
            zorder=0,
            label=f"95 % range of a {r.num_paths}-path variance",
        )
        top.set_title(
            f"{lab}: D_φ = {r.diffusion:.3g} ± {r.diffusion_stderr:.2g} rad²/time\n"
            f"({r.num_paths} paths)",
            fontsize=9,
        )
        top.set_ylim(bottom=0)
        bottom.plot(ts, np.asarray(r.amplitude_variance), color="C2", lw=1.2)
        bottom.set_ylim(bottom=0)
        bottom.set_xlabel("t [time units]")
        bottom.set_xlim(0, ts[-1])
    axes[0, 0].set_ylabel("phase variance [rad²]")
    axes[1, 0].set_ylabel("amplitude variance\n[state units²]")
    axes[0, 0].legend(fontsize=7, loc="upper left")
    return savefig(fig, path)
