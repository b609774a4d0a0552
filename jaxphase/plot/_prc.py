"""Figures of phase responses (paper Fig. 6b; finite responses as in Fig. 11b)."""

from __future__ import annotations

import numpy as np

from ._style import PHASE_TICKLABELS, PHASE_TICKS, model_name, new_figure, savefig, state_unit

TWO_PI = 2 * np.pi
_STYLES = ["-", "--", ":", "-."]


def _names(model, n):
    if model is not None:
        return list(model.state_names)
    return [f"y{i}" for i in range(n)]


def _z_label(name: str, unit: str | None) -> str:
    """``Z_V [rad/mV]``; a dimensionless state (unit ``"1"``) gives ``[rad]``."""
    if unit is None:
        return f"$Z_{{{name}}}$ [rad per unit {name}]"
    if unit == "1":
        return f"$Z_{{{name}}}$ [rad]"
    return f"$Z_{{{name}}}$ [rad/{unit}]"


def prc_curve(
    prc,
    model=None,
    *,
    others=(),
    labels=None,
    ax=None,
    path=None,
    title=None,
    zero_label="phase zero (peak of the first state)",
):
    """Fig. 6b: the infinitesimal PRC, one panel per state component against the phase.

    The panels share the phase axis; each has its own vertical scale and unit (``Z_i`` in rad
    of phase per unit of state ``i``, from the model's ``state_units``), so that a small
    component (the voltage of a neuron, next to its gating variables) is as readable as a
    large one.

    Arguments:
        prc: a `PRC` (from `phase_response`).
        model: the oscillator (state names and units, and the default title).
        others: more `PRC` s (e.g. other methods) overlaid as markers on the same panels.
        labels: legend labels for ``(prc, *others)`` (default: the method names).
        ax: a sequence of one `Axes` per state component to draw into (default: a new figure).
        path: save the figure there if given.
        title: the title (default: the model's short name, `model_name`, e.g.
            ``"Hodgkin–Huxley: infinitesimal PRC"``; for an .ode model its file name).
        zero_label: what phase zero is, shown at the marked line theta = 0.

    Returns:
        The ``Figure``.

    ``Z_i(theta) > 0`` is a phase advance; the paper's relative period change of a kick
    ``A e_i`` is ``(T_1 - T_0) / T_0 = -A Z_i / (2 pi)``.
    """
    n = prc.Z.shape[1]
    if ax is None:
        fig, axes = new_figure(n, 1, figsize=(8.4, 1.2 + 1.5 * n), sharex=True, squeeze=False)
        axes = list(axes[:, 0])
    else:
        axes = [ax] if hasattr(ax, "plot") else list(ax)
        if len(axes) != n:
            raise ValueError(f"ax must hold one Axes per state component ({n}), got {len(axes)}")
        fig = axes[0].figure
    names = _names(model, n)
    all_prcs = [prc, *others]
    labels = list(labels) if labels is not None else [p.method for p in all_prcs]
    theta = np.asarray(prc.theta)
    Z = np.asarray(prc.Z)
    markers = ["o", "s", "^", "v", "x"]
    pad = 0.03 * TWO_PI  # a margin either side: the phase-zero line is not hidden in the spine
    for i, a in enumerate(axes):
        a.plot(np.r_[theta, TWO_PI], np.r_[Z[:, i], Z[0, i]], lw=1.8, color="C0", label=labels[0])
        for k, other in enumerate(others):
            th, Zo = np.asarray(other.theta), np.asarray(other.Z)
            if np.all(np.isnan(Zo[:, i])):
                continue
            # At most ~48 markers per curve, and each method on its own samples (staggered), so
            # that methods that agree do not hide each other's markers.
            step = max(1, len(th) // 48, len(others))
            start = (k * step) // max(1, len(others))
            a.plot(
                th[start::step],
                Zo[start::step, i],
                markers[k % len(markers)],
                ms=4,
                mfc="none",
                color=f"C{k + 1}",
                label=labels[k + 1],
            )
        a.axhline(0.0, color="0.6", lw=0.8)
        a.axvline(0.0, color="red", lw=1.2, ls="--", label=f"θ = 0, {zero_label}")
        a.set_ylabel(_z_label(names[i], state_unit(model, i)))
        a.set_xlim(-pad, TWO_PI + pad)
        a.set_xticks(PHASE_TICKS)
        a.set_xticklabels(PHASE_TICKLABELS)
    axes[-1].set_xlabel("phase θ at the perturbation [rad]")
    # One legend (the same entries on every panel), outside the axes, above the first panel's
    # right end: a legend inside would cover some curve at some phase.
    handles, texts = axes[0].get_legend_handles_labels()
    axes[0].legend(
        handles,
        [t.replace(" (", "\n(", 1) if t.startswith("θ = 0") else t for t in texts],
        fontsize=8,
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
        frameon=False,
    )
    if title is None and model is not None:
        title = f"{model_name(model)}: infinitesimal PRC"
    if title:
        axes[0].set_title(title)
    return savefig(fig, path)


def finite_prc_surface(res, *, ax=None, path=None, title=None, amplitude_label="amplitude"):
    """The phase shift of finite perturbations over (phase, amplitude) (cf. paper Fig. 11b).

    Arguments:
        res: a `FinitePRC` (from `finite_phase_response`).
        amplitude_label: the name (and unit) of the amplitude axis, e.g. "η (x → η x)".

    Colour: the shift ``phase - theta`` in rad, wrapped to [-pi, pi) (a diverging map: red =
    advance, blue = delay; range symmetric about 0); points without a converged phase are grey.
    """
    if ax is None:
        fig, ax = new_figure(figsize=(6.4, 4.6))
    else:
        fig = ax.figure
    th = np.asarray(res.theta)
    amp = np.asarray(res.amplitude)
    shift = np.asarray(res.shift)
    order = np.argsort(th)
    # Symmetric colour range: the data's own (small shifts stay visible), at most +-pi.
    finite = np.abs(shift[np.isfinite(shift)])
    vlim = float(min(np.pi, finite.max())) if finite.size and finite.max() > 0 else np.pi
    mesh = ax.pcolormesh(
        th[order],
        amp,
        np.ma.masked_invalid(shift[order].T),
        cmap="RdBu_r",
        vmin=-vlim,
        vmax=vlim,
        shading="nearest",
        rasterized=True,
    )
    bad = ~np.isfinite(shift[order].T)
    if bad.any():
        ax.pcolormesh(
            th[order],
            amp,
            np.ma.masked_where(~bad, np.ones_like(shift[order].T)),
            cmap="Greys",
            vmin=0,
            vmax=2,
            shading="nearest",
            rasterized=True,
        )
    cb = fig.colorbar(mesh, ax=ax)
    if vlim == np.pi:
        cb.set_ticks([-np.pi, -np.pi / 2, 0, np.pi / 2, np.pi])
        cb.ax.set_yticklabels(["-π", "-π/2", "0", "π/2", "π"])
    cb.set_label("phase shift Δθ [rad] (+ = advance)")
    ax.set_xticks(PHASE_TICKS)
    ax.set_xticklabels(PHASE_TICKLABELS)
    ax.set_xlim(0.0, TWO_PI)
    ax.set_xlabel("phase θ at the perturbation [rad]")
    ax.set_ylabel(amplitude_label)
    if title:
        ax.set_title(title)
    return savefig(fig, path)


def interaction_curve(H, lock=None, *, epsilon=1.0, ax=None, path=None, title=None):
    """The interaction function ``H(psi)`` and the phase-difference rate ``D(phi) = H(-phi) -
    H(phi)`` of a weakly coupled pair, with the locked states (filled = stable)."""
    if ax is None:
        fig, ax = new_figure(figsize=(6.4, 4.0))
    else:
        fig = ax.figure
    x = np.linspace(0.0, TWO_PI, 721)
    ax.plot(x, np.asarray(H.evaluate(x)), lw=1.6, label="H(ψ)")
    ax.plot(x, np.asarray(H.phase_difference_rate(x)), lw=1.6, ls="--", label="D(φ) = H(−φ) − H(φ)")
    if lock is None:
        lock = H.locked_states(epsilon=epsilon)
    for phi, st in zip(np.asarray(lock.phi), np.asarray(lock.stable), strict=True):
        ax.plot(phi, 0.0, "o", ms=9, mec="k", mfc="k" if st else "w")
    ax.plot([], [], "o", mec="k", mfc="k", label="stable locked state")
    ax.plot([], [], "o", mec="k", mfc="w", label="unstable locked state")
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set_xticks(PHASE_TICKS)
    ax.set_xticklabels(PHASE_TICKLABELS)
    ax.set_xlim(0.0, TWO_PI)
    ax.set_xlabel("phase difference ψ, φ = θ₂ − θ₁ [rad]")
    ax.set_ylabel("[rad per time unit per unit coupling]")
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    return savefig(fig, path)
