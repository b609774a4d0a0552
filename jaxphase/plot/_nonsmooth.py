"""Plots of the stick-slip oscillator (paper Figs. 9 and 11, smoothing convergence)."""

from __future__ import annotations

import numpy as np

from ._style import new_figure, savefig


def stick_slip_trajectories(
    model, cycle, y0s, t1: float = 10.0, *, num_samples: int = 4001, ax=None, path=None
):
    """Fig. 9: trajectories from ``y0s`` in the (x, xd) plane converging to the stick-slip
    cycle, each with its start (open circle) and its first landing on the belt (filled dot),
    where it joins the cycle's stick segment and its phase is fixed."""
    import jax.numpy as jnp

    from .._nonsmooth.events import hybrid_simulate

    y0s = jnp.atleast_2d(jnp.asarray(y0s, float))
    ts = jnp.linspace(0.0, t1, num_samples)
    run = hybrid_simulate(model, y0s, t1, ts=ts)
    if ax is None:
        fig, ax = new_figure(figsize=(6, 4.5))
    else:
        fig = ax.figure
    cyc = np.asarray(cycle.states)
    ax.plot(cyc[:, 0], cyc[:, 1], "k-", lw=2.5, label="limit cycle", zorder=3)
    for i in range(y0s.shape[0]):
        ys = np.asarray(run.ys[i])
        (ln,) = ax.plot(ys[:, 0], ys[:, 1], lw=0.8)
        ax.plot(*np.asarray(y0s[i]), "o", mfc="none", color=ln.get_color())
        if np.isfinite(float(run.x_land[i])):
            ax.plot(float(run.x_land[i]), float(model.v), "o", color=ln.get_color(), zorder=4)
    ax.set_xlabel("x (displacement)")
    ax.set_ylabel("xd (velocity)")
    ax.legend(loc="best")
    return savefig(fig, path)


def eta_response(resp, *, ax=None, path=None):
    """Fig. 11b: phase after the kick ``x -> eta x`` against ``eta`` (radians)."""
    if ax is None:
        fig, ax = new_figure(figsize=(6, 3.5))
    else:
        fig = ax.figure
    ok = np.asarray(resp.status) == 0
    ax.plot(np.asarray(resp.eta)[ok], np.asarray(resp.phase)[ok], ".", ms=2)
    ax.set_xlabel("eta (x -> eta x)")
    ax.set_ylabel("phase after the kick (rad)")
    ax.set_ylim(0, 2 * np.pi)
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
