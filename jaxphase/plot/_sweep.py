"""Parameter sweeps of limit cycles: period, Floquet multiplier and PRC extremes."""

from __future__ import annotations

import numpy as np
from matplotlib.ticker import MaxNLocator

from ._style import new_figure, savefig

#: What the panels cannot show, by the cycle type (the model's kind) of a sweep.
_NO_MULTIPLIER = {
    "DelayCycle": "not computed for delay equations\n(DelayCycle's multipliers are NaN)",
}
_NO_PRC = {
    "MapCycle": "no iPRC: a map has no asymptotic phase",
    "DelayCycle": "no iPRC: not computed for delay equations",
}


def _note(ax, text):
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", color="0.3")
    ax.set_yticks([])


def cycle_sweep(sweep, *, component: int = 0, log: bool | None = None, path=None):
    """Three panels against the swept parameter: the period (model time units; iterates for a
    map), the modulus of the slowest non-trivial multiplier (log scale; < 1 is stable; see
    `CycleSweep.slowest_multiplier`) and the max and min of the iPRC component ``component``
    (rad per unit state). Failed values are left out. For every kind of model: what a kind does
    not have is said in its panel (a one-state reset model has no non-trivial multiplier, a map
    and a delay cycle no iPRC, a forced response's iPRC is identically 0). A smooth cycle's
    multipliers are drawn as they are, down to any size (below the monodromy's round-off they
    are recovered exactly, `LimitCycle.floquet_resolved`; unresolved upper bounds are
    triangles); the other kinds' are the monodromy's eigenvalues, and those below the round-off
    floor 1e-13, among them exact zeros (the belt in event mode: the stick set contracts the
    velocity to one point), are triangles on that floor.

    Example:
        >>> sw = jp.cycle_sweep(jp.VanDerPol(), "mu", np.geomspace(0.1, 10, 30))
        >>> jp.plot.cycle_sweep(sw, path="sweep.png")
    """
    if isinstance(sweep.name, tuple):
        raise ValueError("cycle_sweep draws a 1-D sweep; index a cycle_grid row first")
    kind = type(sweep.cycles).__name__
    x = np.asarray(sweep.values)
    ok = np.asarray(sweep.status) == 0
    slow = np.asarray(sweep.slowest_multiplier())
    ext = sweep.prc_extrema()
    zmax = np.asarray(ext["max"])[:, component]
    zmin = np.asarray(ext["min"])[:, component]
    log = bool(x.min() > 0 and x.max() / x.min() > 20) if log is None else log
    fig, axes = new_figure(3, 1, figsize=(6, 7), sharex=True)
    axes[0].plot(x[ok], np.asarray(sweep.period)[ok], "o-", ms=3)
    if kind == "MapCycle":  # k, a whole number of iterates
        axes[0].set_ylabel("period [iterates]")
        axes[0].yaxis.set_major_locator(MaxNLocator(integer=True))
        if ok.any():
            k = np.asarray(sweep.period)[ok]
            axes[0].set_ylim(max(0.0, float(k.min()) - 1), float(k.max()) + 1)
    else:
        axes[0].set_ylabel("period [time units]")

    ax = axes[1]
    ax.set_ylabel(
        "|slowest multiplier|"
        if kind == "MapCycle"
        else "|slowest non-trivial\nFloquet multiplier|"
    )
    has = ok & np.isfinite(slow)
    floor = 1e-13
    resolved = getattr(sweep.cycles, "floquet_resolved", None)
    if resolved is not None:
        # A smooth cycle's multipliers below the monodromy's round-off are recovered exactly
        # (Liouville: exp of the divergence integral) or flagged as upper bounds: drawn as
        # they are, the bounds as triangles.
        mult = np.abs(np.asarray(sweep.floquet_multipliers))[:, 1:]
        res = np.asarray(resolved)[:, 1:]
        if mult.shape[1]:
            col = np.argmax(np.where(np.isfinite(mult), mult, -1.0), axis=1)
            bound = has & ~res[np.arange(res.shape[0]), col]
        else:
            bound = np.zeros_like(has)
        pos, low = has & ~bound & (slow > 0), bound
        low_y, low_label = slow, "upper bound (not resolved)"
    else:
        # The other kinds' multipliers are the monodromy's eigenvalues as they are: below
        # ~1e-13 round-off, or exactly 0 (the belt in event mode: the stick set contracts the
        # velocity to one point), which has no place on a log axis: triangles on that floor.
        pos, low = has & (slow >= floor), has & (slow < floor)
        low_y, low_label = np.full(slow.shape, floor), "< 1e-13: round-off, or exactly 0"
    if pos.any():
        ax.semilogy(x[pos], slow[pos], "o-", ms=3, color="C1")
    if low.any():
        ax.semilogy(x[low], low_y[low], "v", ms=6, color="C1", label=low_label)
        ax.legend(loc="best", fontsize=8)
        if resolved is None and not pos.any():
            ax.set_ylim(1e-15, 2.0)
    if resolved is None and has.any() and slow[has].min() < 1e-8:
        # (only where the values come near it: elsewhere the floor would squash them)
        ax.axhline(floor, color="0.5", ls=":", lw=1)
        ax.annotate(
            "round-off floor", (0.01, floor), xycoords=("axes fraction", "data"), va="bottom",
            fontsize=8, color="0.4",
        )  # fmt: skip
    if not has.any():
        if kind in _NO_MULTIPLIER:
            _note(ax, _NO_MULTIPLIER[kind])
        elif np.asarray(sweep.floquet_multipliers).shape[-1] == 1 and kind != "MapCycle":
            _note(ax, "no non-trivial multiplier: one state\n(the trivial multiplier 1 only)")
        else:
            _note(ax, "no value succeeded")

    ax = axes[2]
    ax.set_ylabel(f"iPRC $Z_{component}$ [rad / state unit]")
    if kind in _NO_PRC:
        _note(ax, _NO_PRC[kind])
    elif ok.any() and not np.any(zmax[ok]) and not np.any(zmin[ok]):
        # A forced (entrained) response: kicks decay and cannot shift the forcing's phase.
        _note(ax, f"$Z_{component}$ = 0 at every value (exactly): a forced response's\n"
              "phase is the forcing's, which no kick shifts")  # fmt: skip
    else:
        ax.plot(x[ok], zmax[ok], "o-", ms=3, color="C2", label=f"max $Z_{component}$")
        ax.plot(x[ok], zmin[ok], "o-", ms=3, color="C3", label=f"min $Z_{component}$")
        if ok.any():
            ax.legend(loc="best")
    axes[2].set_xlabel(sweep.name)
    if log:
        axes[2].set_xscale("log")
    if not ok.all():
        axes[0].set_title(f"{int((~ok).sum())} of {ok.size} values failed (left out)")
    return savefig(fig, path)


# Former names (before the plot functions were named after what they draw), kept so that
# existing code keeps working.
cycle_sweep_plot = cycle_sweep
