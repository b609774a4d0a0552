"""Parameter sweeps of limit cycles: period, Floquet multiplier and PRC extremes."""

from __future__ import annotations

import numpy as np

from ._style import new_figure, savefig


def cycle_sweep(sweep, *, component: int = 0, log: bool | None = None, path=None):
    """Three panels against the swept parameter: the period (model time units), the modulus of
    the slowest non-trivial Floquet multiplier (log scale; < 1 is stable) and the max and min of
    the iPRC component ``component`` (rad per unit state). Failed values are left out.

    Example:
        >>> sw = jp.cycle_sweep(jp.VanDerPol(), "mu", np.geomspace(0.1, 10, 30))
        >>> jp.plot.cycle_sweep(sw, path="sweep.png")
    """
    if isinstance(sweep.name, tuple):
        raise ValueError("cycle_sweep draws a 1-D sweep; index a cycle_grid row first")
    x = np.asarray(sweep.values)
    ok = np.asarray(sweep.status) == 0
    mult = np.abs(np.asarray(sweep.floquet_multipliers))
    slow = np.sort(mult, axis=1)[:, -2] if mult.shape[1] > 1 else np.full(x.shape, np.nan)
    ext = sweep.prc_extrema()
    zmax = np.asarray(ext["max"])[:, component]
    zmin = np.asarray(ext["min"])[:, component]
    log = bool(x.min() > 0 and x.max() / x.min() > 20) if log is None else log
    fig, axes = new_figure(3, 1, figsize=(6, 7), sharex=True)
    axes[0].plot(x[ok], np.asarray(sweep.period)[ok], "o-", ms=3)
    axes[0].set_ylabel("period [time units]")
    axes[1].semilogy(x[ok], np.maximum(slow[ok], 1e-300), "o-", ms=3, color="C1")
    axes[1].set_ylabel("|slowest non-trivial\nFloquet multiplier|")
    # Below ~1e-13 the monodromy's small eigenvalue is round-off, not the true exp(int div F).
    axes[1].axhline(1e-13, color="0.5", ls=":", lw=1)
    axes[1].annotate(
        "round-off floor", (0.01, 1e-13), xycoords=("axes fraction", "data"), va="bottom",
        fontsize=8, color="0.4",
    )  # fmt: skip
    axes[2].plot(x[ok], zmax[ok], "o-", ms=3, color="C2", label=f"max $Z_{component}$")
    axes[2].plot(x[ok], zmin[ok], "o-", ms=3, color="C3", label=f"min $Z_{component}$")
    axes[2].set_ylabel(f"iPRC $Z_{component}$ [rad / state unit]")
    axes[2].legend(loc="best")
    axes[2].set_xlabel(sweep.name)
    if log:
        axes[2].set_xscale("log")
    if not ok.all():
        axes[0].set_title(f"{int((~ok).sum())} of {ok.size} values failed (left out)")
    return savefig(fig, path)


# Former names (before the plot functions were named after what they draw), kept so that
# existing code keeps working.
cycle_sweep_plot = cycle_sweep
