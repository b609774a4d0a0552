"""Plots of the stick-slip oscillator (paper Figs. 9 and 11, smoothing convergence)."""

from __future__ import annotations

import numpy as np

from ._style import new_figure, savefig


def stick_slip_trajectories(
    model, cycle, y0s, t1: float = 10.0, *, num_samples: int = 4001, ax=None, path=None
):
    """Fig. 9: trajectories from ``y0s`` in the (x, xd) plane converging to the stick-slip
    cycle Γ, each with its start (open circle) and its first landing on the belt (filled dot,
    at the event-located landing state ``(x_land, v)``), where the block sticks and its phase is
    fixed. A landing inside Γ's stick segment ``[cycle.x_land, cycle.x_release]`` is on Γ; one
    left of it (a larger slip arc) rides with the belt (``xd = v``) onto Γ at ``cycle.x_land``
    (a square marks Γ's landing point).

    Returns the ``Figure``; ``fig.x_land`` holds the landing positions (NaN: no landing by
    ``t1``)."""
    import jax.numpy as jnp

    from .._nonsmooth.events import hybrid_simulate
    from ._style import state_label

    y0s = jnp.atleast_2d(jnp.asarray(y0s, float))
    ts = jnp.linspace(0.0, t1, num_samples)
    run = hybrid_simulate(model, y0s, t1, ts=ts)
    if ax is None:
        fig, ax = new_figure(figsize=(6.4, 4.8))
    else:
        fig = ax.figure
    cyc = np.asarray(cycle.states)
    cyc = np.vstack([cyc, cyc[:1]])  # closed: the samples end one step before phase zero
    v = float(model.v)
    ax.plot(
        cyc[:, 0], cyc[:, 1], "k-", lw=2.5, solid_capstyle="round", label="limit cycle Γ", zorder=3
    )
    x_land_cycle = float(cycle.x_land)
    ax.plot(
        x_land_cycle,
        v,
        "s",
        color="k",
        mfc="w",
        mec="k",
        ms=6,
        zorder=5,
        label=f"Γ's landing point x = {x_land_cycle:.4f}",
    )
    x_land = np.asarray(run.x_land, dtype=float)
    for i in range(y0s.shape[0]):
        ys = np.asarray(run.ys[i])
        y0 = np.asarray(y0s[i])
        (ln,) = ax.plot(ys[:, 0], ys[:, 1], lw=0.9, label=f"from ({y0[0]:g}, {y0[1]:g})")
        ax.plot(*y0, "o", mfc="none", color=ln.get_color())
        if np.isfinite(x_land[i]):
            ax.plot(x_land[i], v, "o", color=ln.get_color(), mec="k", mew=0.5, zorder=4)
    # Marker keys (one each, grey): what the open circles and dots mean.
    ax.plot([], [], "o", mfc="none", mec="0.3", label="start")
    ax.plot([], [], "o", color="0.3", label="first landing on the belt (sticks)")
    ax.set_xlabel(state_label(model, 0))
    ax.set_ylabel(state_label(model, 1))
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    fig.x_land = x_land
    return savefig(fig, path)


def eta_response(resp, *, ax=None, path=None):
    """Fig. 11b: the phase after the kick ``x -> eta x`` against ``eta`` (radians, in
    [0, 2 pi); kicks without a converged phase are left out and counted in the legend).

    Arguments:
        resp: an `EtaResponse` (from `eta_response`).
        ax: an `Axes` to draw into (default: a new figure).
        path: save the figure there if given.

    Returns:
        The ``Figure``.
    """
    from ._style import PHASE_TICKLABELS, PHASE_TICKS

    if ax is None:
        fig, ax = new_figure(figsize=(6, 3.5))
    else:
        fig = ax.figure
    ok = np.asarray(resp.status) == 0
    ax.plot(np.asarray(resp.eta)[ok], np.asarray(resp.phase)[ok], ".", ms=2, label="phase")
    if not ok.all():
        ax.plot([], [], " ", label=f"no phase: {int((~ok).sum())} of {ok.size} kicks")
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    ax.set_xlabel("η (kick x → η x)")
    ax.set_ylabel("phase after the kick [rad]")
    # A margin above 2 pi: phases just below 2 pi (6.2-6.28) must not sit on the frame.
    ax.set_ylim(-0.1, 2 * np.pi + 0.1)
    ax.set_yticks(PHASE_TICKS)
    ax.set_yticklabels(PHASE_TICKLABELS)
    return savefig(fig, path)


def smoothing_convergence(eps, errors: dict, *, ax=None, path=None):
    """Error of the smoothed mode against ``eps`` (log-log), one line per quantity."""
    if ax is None:
        fig, ax = new_figure(figsize=(5, 3.5))
    else:
        fig = ax.figure
    for name, err in errors.items():
        ax.loglog(eps, np.abs(err), "o-", label=name)
    ax.set_xlabel("eps (smoothing width in slip velocity)")
    ax.set_ylabel("|smoothed - event|")
    ax.legend()
    return savefig(fig, path)


# Former names (before the plot functions were named after what they draw), kept so that
# existing code keeps working.
eta_response_plot = eta_response
smoothing_convergence_plot = smoothing_convergence
