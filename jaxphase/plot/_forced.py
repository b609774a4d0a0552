"""Plots of forced responses: the periodic orbit and the recovery from a reset (paper Fig. 3)."""

from __future__ import annotations

import numpy as np

from .._models.labels import axis_label
from ._style import new_figure, savefig, state_label, time_label


def forced_response(model, orbit, *, path=None):
    """The periodic response of a forced oscillator: (a) phase portrait with the stroboscopic
    points (forcing phase zero) and, for a piecewise model, the switching boundary; (b) the first
    state over one response period against time, with the forcing phase on a second axis.

    Example:
        >>> fig = jp.plot.forced_response(model, jp.find_periodic_orbit(model))
    """
    cycle = orbit.cycle
    states = np.asarray(cycle.states)
    t = float(orbit.t0) + np.asarray(cycle.theta) / float(cycle.omega)
    fig, (ax0, ax1) = new_figure(1, 2, figsize=(10, 4))
    ax0.plot(states[:, 0], states[:, 1], "b-", lw=1.2, label=f"period-{orbit.multiple} response")
    m = orbit.multiple
    strobe = np.asarray(cycle.state(2 * np.pi * np.arange(m) / m))
    ax0.plot(strobe[:, 0], strobe[:, 1], "ro", label="stroboscopic points (t = t0 + k T_f)")
    gap = getattr(model, "gap", None)
    if gap is not None:
        ax0.axvline(float(gap), color="k", ls="--", lw=0.8, label="contact boundary x = e")
    ax0.set_xlabel(state_label(model, 0))
    ax0.set_ylabel(state_label(model, 1))
    ax0.legend(fontsize=8, loc="lower left")
    ax0.set_title("(a) phase portrait")
    ax1.plot(t, states[:, 0], "b-", lw=1.2)
    if gap is not None:
        contact = states[:, 0] > float(gap)
        ax1.fill_between(
            t,
            states[:, 0].min(),
            states[:, 0].max(),
            where=contact,
            color="0.85",
            label="in contact",
        )
        ax1.legend(fontsize=8, loc="upper right")
    ax1.set_xlabel(time_label(model))
    ax1.set_ylabel(state_label(model, 0))
    twin = ax1.twinx()
    twin.plot(t, np.asarray(model.forcing_phase(t)), "g:", lw=1)
    twin.set_ylabel("forcing phase [rad]", color="g")
    ax1.set_title(f"(b) one response period, T = {float(cycle.period):.6g}")
    return savefig(fig, path)


def reset_response(resp, model=None, *, component: int = 0, path=None):
    """Recovery from a reset (paper Fig. 3): (a) the reference response (blue dashed) and the
    reset trajectory (red); (b) the stroboscopic distance to the response against forcing cycles
    after the reset, with the Floquet rate ``contraction^k``; (c) the phase lag relative to the
    forcing-locked response (rad).

    Example:
        >>> fig = jp.plot.reset_response(jp.reset_response(model, orbit), model)
    """
    ts = np.asarray(resp.ts)
    fig, axes = new_figure(3, 1, figsize=(9, 8))
    ax = axes[0]
    ax.plot(ts, np.asarray(resp.ys_ref)[:, component], "b--", lw=1.2, label="response")
    ax.plot(
        ts,
        np.asarray(resp.ys)[:, component],
        "r-",
        lw=0.9,
        label=f"reset at t = {float(resp.t_reset):g}: x -> {float(resp.factor):g} x",
    )
    name = state_label(model, component) if model is not None else f"y{component}"
    ax.set_ylabel(name)
    ax.set_xlabel(time_label(model) if model is not None else "t [time units]")
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title("(a) time history")
    dev = np.asarray(resp.deviation)
    k = np.arange(dev.size)
    ax = axes[1]
    ax.semilogy(k, dev, "ko", ms=3, label="|y(t_k) - response(t_k)|")
    ax.semilogy(
        k,
        dev[0] * float(resp.contraction) ** k,
        "g-",
        lw=1,
        label=f"Floquet rate {float(resp.contraction):.4f}^k",
    )
    ax.set_xlabel("forcing cycles after the reset")
    units = set(getattr(model, "state_units", None) or ()) if model is not None else set()
    # |y(t_k) - response(t_k)| mixes the states: one unit only where they share it.
    unit = units.pop() if len(units) == 1 else "state units"
    ax.set_ylabel(axis_label("deviation |Δy|", unit))
    ax.legend(fontsize=8)
    ax.set_title("(b) decay of the perturbation")
    ax = axes[2]
    ax.plot(k, np.asarray(resp.phase_lag), "m.-", lw=0.8)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("forcing cycles after the reset")
    ax.set_ylabel("phase lag [rad]")
    ax.set_title("(c) phase relative to the forcing-locked response")
    return savefig(fig, path)


# Former names (before the plot functions were named after what they draw), kept so that
# existing code keeps working.
plot_forced_response = forced_response
plot_reset_response = reset_response
