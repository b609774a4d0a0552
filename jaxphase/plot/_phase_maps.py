"""Figures of the deterministic phase study (paper Figs. 4, 5, 6a)."""

from __future__ import annotations

import numpy as np

from ._style import PHASE_CMAP, PHASE_TICKLABELS, PHASE_TICKS, new_figure, savefig

TWO_PI = 2 * np.pi


def _colorbar(fig, mappable, ax):
    cb = fig.colorbar(mappable, ax=ax, ticks=PHASE_TICKS, shrink=0.9)
    cb.ax.set_yticklabels(PHASE_TICKLABELS)
    cb.set_label("asymptotic phase θ [rad]")
    return cb


def phase_map(
    pm, cycle=None, *, levels=10, backward=None, ax=None, path=None, title=None, show_zero=True
):
    """Fig. 5: the phase field coloured blue (0) to red (2 pi), isochrons as black lines.

    Arguments:
        pm: a `PhaseMap`.
        cycle: the `LimitCycle` (drawn as a white line, its phase zero as a red dot).
        levels: isochron phases (radians) or their number (equally spaced).
        backward: optional ``{theta: [curves]}`` from `backward_isochrons`, drawn dashed.
        path: save the figure there (PNG) if given.

    A ``cycle`` other than the one the map was computed for (its period and phase-zero state
    are in ``pm.meta``) is refused with a ``ValueError``.
    """
    if cycle is not None and hasattr(pm, "check_cycle"):
        pm.check_cycle(cycle)
    if ax is None:
        fig, ax = new_figure(figsize=(6.4, 5.2))
    else:
        fig = ax.figure
    x, y, ph = np.asarray(pm.x), np.asarray(pm.y), np.asarray(pm.phase)
    mesh = ax.pcolormesh(
        x,
        y,
        np.ma.masked_invalid(ph),
        cmap=PHASE_CMAP,
        vmin=0,
        vmax=TWO_PI,
        shading="nearest",
        rasterized=True,
    )
    bad = ~np.isfinite(ph)
    if bad.any():
        ax.pcolormesh(
            x,
            y,
            np.ma.masked_where(~bad, np.ones_like(ph)),
            cmap="Greys",
            vmin=0,
            vmax=2,
            shading="nearest",
            rasterized=True,
        )
    first = True
    for curves in pm.isochrons(levels).values():
        for c in curves:
            ax.plot(c[:, 0], c[:, 1], color="k", lw=0.9, label="isochrons" if first else None)
            first = False
    if backward is not None:
        first = True
        for curves in backward.values():
            for c in curves:
                ax.plot(
                    c[:, 0],
                    c[:, 1],
                    color="w",
                    lw=0.8,
                    ls="--",
                    label="backward-integrated" if first else None,
                )
                first = False
    if cycle is not None:
        ax0, ax1 = pm.meta.get("axes", [0, 1])
        st = np.asarray(cycle.states)
        ax.plot(
            np.r_[st[:, ax0], st[0, ax0]],
            np.r_[st[:, ax1], st[0, ax1]],
            color="w",
            lw=2.0,
            label="limit cycle Γ",
        )
        if show_zero:
            y0 = np.asarray(cycle.y0)
            ax.plot(y0[ax0], y0[ax1], "o", ms=8, mfc="red", mec="k", label="phase zero")
    ax.legend(loc="upper right", fontsize=8, framealpha=0.85)
    ax.set_xlim(x[0], x[-1])
    ax.set_ylim(y[0], y[-1])
    ax.set_xlabel(f"{pm.labels[0]} [state units]")
    ax.set_ylabel(f"{pm.labels[1]} [state units]")
    ax.set_title(title or f"Isochrons of {pm.meta.get('model', 'the oscillator')}")
    _colorbar(fig, mesh, ax)
    return savefig(fig, path)


def phase_surface(pm, *, path=None, title=None, elev=35, azim=-125):
    """Fig. 6a: the asymptotic phase as a surface over the initial-condition plane."""
    fig = __import__("matplotlib.pyplot").pyplot.figure(figsize=(7, 5.5))
    ax = fig.add_subplot(projection="3d")
    stride = max(1, np.asarray(pm.phase).shape[0] // 120)
    X, Y = np.meshgrid(np.asarray(pm.x)[::stride], np.asarray(pm.y)[::stride])
    ph = np.array(pm.phase, dtype=float)[::stride, ::stride]
    # The 0/2 pi cut is a jump of the phase, not a wall: leave the cells across it out.
    cut = np.zeros(ph.shape, bool)
    jx = np.abs(np.diff(ph, axis=1)) > np.pi
    jy = np.abs(np.diff(ph, axis=0)) > np.pi
    cut[:, 1:] |= jx
    cut[1:, :] |= jy
    ph[cut] = np.nan
    surf = ax.plot_surface(
        X,
        Y,
        ph,
        cmap=PHASE_CMAP,
        vmin=0,
        vmax=TWO_PI,
        linewidth=0,
        antialiased=False,
    )
    ax.set_xlabel(f"{pm.labels[0]} [state units]")
    ax.set_ylabel(f"{pm.labels[1]} [state units]")
    ax.set_zlabel("θ [rad]")
    ax.set_zlim(0, TWO_PI)
    ax.set_zticks(PHASE_TICKS)
    ax.set_zticklabels(PHASE_TICKLABELS)
    ax.view_init(elev=elev, azim=azim)
    ax.set_title(title or "Asymptotic phase over the state plane")
    cb = fig.colorbar(surf, ax=ax, shrink=0.6, pad=0.1, ticks=PHASE_TICKS)
    cb.ax.set_yticklabels(PHASE_TICKLABELS)
    cb.set_label("θ [rad]")
    return savefig(fig, path)


def time_histories(
    model, cycle, y0s, *, t1=30.0, path=None, colors=("tab:blue", "tab:red", "k"), tol=1e-2
):
    """Fig. 4: (a) time histories of a few initial conditions, (b) their phase portrait.

    Open circles are the initial states; filled dots mark where each trajectory first comes
    within ``tol`` of the cycle (its entry onto the attractor).
    """
    import jax.numpy as jnp

    from .._integrate import simulate
    from .._phase import project_to_cycle

    y0s = np.atleast_2d(np.asarray(y0s, dtype=float))
    sim = simulate(model, y0s, t1, num_samples=3001)
    ts, ys = np.asarray(sim.ts), np.asarray(sim.ys)
    fig, (a, b) = new_figure(1, 2, figsize=(11, 4.3))
    names = model.state_names
    st = np.asarray(cycle.states)
    b.plot(
        np.r_[st[:, 0], st[0, 0]],
        np.r_[st[:, 1], st[0, 1]],
        color="0.6",
        lw=3,
        label="limit cycle Γ",
    )
    for k, y in enumerate(ys):
        col = colors[k % len(colors)]
        _, d = project_to_cycle(cycle, jnp.asarray(y))
        d = np.asarray(d)
        j = int(np.argmax(d < tol)) if np.any(d < tol) else len(ts) - 1
        lab = f"y0 = ({y0s[k, 0]:g}, {y0s[k, 1]:g})"
        a.plot(ts, y[:, 0], color=col, lw=1.2, label=lab)
        b.plot(y[:, 0], y[:, 1], color=col, lw=1.0)
        b.plot(*y0s[k, :2], "o", mfc="none", mec=col, ms=8)
        b.plot(y[j, 0], y[j, 1], "o", color=col, ms=6)
        a.axvline(ts[j], color=col, lw=0.6, ls=":")
    a.set_xlabel(f"t [{model.time_unit}]")
    a.set_ylabel(f"{names[0]} [state units]")
    a.set_title("(a) time histories (dotted: entry onto Γ)")
    a.legend(fontsize=8, loc="lower left")
    b.set_xlabel(f"{names[0]} [state units]")
    b.set_ylabel(f"{names[1]} [state units]")
    b.set_title("(b) phase portrait (○ start, ● entry onto Γ)")
    b.legend(fontsize=8, loc="upper right")
    return savefig(fig, path)
