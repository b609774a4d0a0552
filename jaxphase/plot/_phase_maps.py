"""Figures of the deterministic phase study (paper Figs. 4, 5, 6a)."""

from __future__ import annotations

import numpy as np

from ._style import (
    PHASE_CMAP,
    PHASE_TICKLABELS,
    PHASE_TICKS,
    model_name,
    new_empty_figure,
    new_figure,
    savefig,
    state_label,
    time_label,
)

TWO_PI = 2 * np.pi


def _colorbar(fig, mappable, ax, **kwargs):
    cb = fig.colorbar(mappable, ax=ax, ticks=PHASE_TICKS, **kwargs)
    cb.ax.set_yticklabels(PHASE_TICKLABELS)
    cb.set_label("asymptotic phase θ [rad]")
    return cb


def _axis_labels(pm, units=None) -> tuple[str, str]:
    """``V [mV]``-style labels of the map's two axes: the state names, and the units where the
    model declares them (``pm.meta["state_units"]``, or ``units`` given here; ``x
    (dimensionless)`` for a unit ``"1"``)."""
    if units is None:
        all_units = pm.meta.get("state_units")
        axes = pm.meta.get("axes", [0, 1])
        if all_units is not None and len(all_units) > max(axes):
            units = [all_units[axes[0]], all_units[axes[1]]]
    if units is None:
        units = [None, None]
    from .._models.labels import axis_label

    return tuple(axis_label(name, u) for name, u in zip(pm.labels, units, strict=True))


def _model_line(pm) -> str:
    """The model's short name and its parameters (``Van der Pol (mu = 5)``), from the map's
    metadata: never the class repr (``VanDerPol(mu=5)``) that the metadata records."""
    import re

    label = pm.meta.get("label")
    if label:
        m = re.fullmatch(r"(\w+)\((.*)\)", label)
        if m is None:
            return label
        cls, parts = m.group(1), [t.strip() for t in m.group(2).split(",") if t.strip()]
        if cls == "ODEOscillator" and parts and "=" not in parts[0]:
            cls, parts = parts[0], parts[1:]  # named by its function
        name, ps = model_name(cls), [t.replace("=", " = ") for t in parts]
    else:
        name = model_name(pm.meta.get("model", "the oscillator"))
        params = dict(pm.meta.get("parameters") or {})
        if pm.meta.get("mode") == "event":
            params.pop("eps", None)  # the smoothing width: unused in event mode
        ps = [f"{k} = {v:g}" for k, v in params.items() if isinstance(v, (int, float))]
    return f"{name} ({', '.join(ps)})" if ps else name


def _slice_line(pm) -> str:
    """For a slice of a model with more than two states: the values the other states are held
    at (``pm.meta["base_state"]``), e.g. ``slice at m = 0.0529, h = 0.596, n = 0.318``."""
    base = pm.meta.get("base_state")
    names = pm.meta.get("state_names")
    axes = pm.meta.get("axes", [0, 1])
    if base is None or names is None or len(base) <= 2:
        return ""
    units = pm.meta.get("state_units") or [None] * len(base)
    held = [
        f"{names[k]} = {base[k]:.4g}" + (f" {units[k]}" if units[k] and units[k] != "1" else "")
        for k in range(len(base))
        if k not in axes
    ]
    return "slice at " + ", ".join(held)


def _title(pm, what: str, extra: str = "") -> str:
    import textwrap

    first = textwrap.fill(f"{what} of {_model_line(pm)}", 70)
    rest = textwrap.fill("; ".join(t for t in (_slice_line(pm), extra) if t), 80)
    return f"{first}\n{rest}" if rest else first


def _level_text(levels) -> str:
    if isinstance(levels, int):
        return f"isochrons at θ = 2πk/{levels}"
    return f"{len(levels)} isochrons"


def _failed_label(pm, bad) -> str:
    """``no phase: 12 of 3600 points (MAX_STEPS 10, OTHER_ATTRACTOR 2)``."""
    counts = {k: v for k, v in pm.summary().items() if k != "CONVERGED" and v}
    how = ", ".join(f"{k} {v}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1])[:3])
    if len(counts) > 3:
        how += ", ..."
    n_bad = int(bad.sum())
    return f"no phase: {n_bad} of {bad.size} points" + (f" ({how})" if how else "")


#: How points without a phase are drawn: grey, cross-hatched (no phase colour map has it).
FAILED_STYLE = {"facecolor": "0.6", "hatch": "xxx", "edgecolor": "0.25"}


def phase_map(
    pm,
    cycle=None,
    *,
    levels=10,
    backward=None,
    ax=None,
    path=None,
    title=None,
    show_zero=True,
    cmap=None,
    units=None,
):
    """Fig. 5: the phase field in a cyclic colour map, isochrons as black lines.

    Arguments:
        pm: a `PhaseMap`.
        cycle: the `LimitCycle` (drawn as a white line, its phase zero as a red dot).
        levels: isochron phases (radians) or their number (equally spaced).
        backward: optional ``{theta: [curves]}`` from `backward_isochrons`, drawn dashed.
        path: save the figure there (PNG) if given.
        title: default: the model with its parameters (from ``pm.meta``), the slice values of
            the other states for a model with more than two, and the isochron levels.
        cmap: the colour map of the phase, default ``"twilight"`` (cyclic: 0 and 2 pi have one
            colour, so the cut is no edge in the picture); ``cmap="jet"`` gives the paper's look
            (blue 0 to red 2 pi, the cut a blue/red edge).
        units: the two axes' units (default: the model's ``state_units`` recorded in
            ``pm.meta``; the axes then say just the state names where none are declared).

    Points without a converged phase (NaN) are drawn grey and cross-hatched, and counted by
    status in the legend. The legend sits below the axes, clear of the data.

    A ``cycle`` other than the one the map was computed for (its period and phase-zero state
    are in ``pm.meta``) is refused with a ``ValueError``.

    Example:
        >>> jp.plot.phase_map(pm, cycle, path="vdp.png")            # cyclic map
        >>> jp.plot.phase_map(pm, cycle, cmap="jet", path="fig5.png")  # the paper's colours
    """
    import matplotlib.patheffects as pe

    if cycle is not None and hasattr(pm, "check_cycle"):
        pm.check_cycle(cycle)
    if ax is None:
        fig, ax = new_figure(figsize=(6.4, 6.0))
    else:
        fig = ax.figure
    x, y, ph = np.asarray(pm.x), np.asarray(pm.y), np.asarray(pm.phase)
    mesh = ax.pcolormesh(
        x,
        y,
        np.ma.masked_invalid(ph),
        cmap=cmap or PHASE_CMAP,
        vmin=0,
        vmax=TWO_PI,
        shading="nearest",
        rasterized=True,
    )
    handles = []
    bad = ~np.isfinite(ph)
    _draw_failed(ax, pm, x, y, bad, handles)
    # Thin halos keep the lines readable over both the light and the dark parts of the map.
    light = [pe.Stroke(linewidth=2.2, foreground="w", alpha=0.7), pe.Normal()]
    dark = [pe.Stroke(linewidth=3.6, foreground="k"), pe.Normal()]
    first = True
    for curves in pm.isochrons(levels).values():
        for c in curves:
            (ln,) = ax.plot(c[:, 0], c[:, 1], color="k", lw=0.9, path_effects=light)
            if first:
                ln.set_label(_level_text(levels).replace("isochrons at", "isochrons,"))
                handles.insert(0, ln)
            first = False
    if backward is not None:
        first = True
        for curves in backward.values():
            for c in curves:
                (ln,) = ax.plot(c[:, 0], c[:, 1], color="gold", lw=0.9, ls="--", path_effects=dark)
                if first:
                    ln.set_label("backward-integrated isochrons")
                    handles.append(ln)
                first = False
    _draw_cycle(ax, pm, cycle, show_zero, handles)
    ax.set_xlim(x[0], x[-1])
    ax.set_ylim(y[0], y[-1])
    xlabel, ylabel = _axis_labels(pm, units)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title or _title(pm, "Asymptotic phase and isochrons", _level_text(levels)))
    _colorbar(fig, mesh, ax, shrink=0.9)
    _legend_below(ax, handles)
    return savefig(fig, path)


def phase_sensitivity(pm, cycle=None, *, ax=None, path=None, title=None, cmap="magma", units=None):
    """Where the oscillator is most easily reset: ``log10 |grad theta|`` over the map.

    ``|grad theta|`` is the length of the phase gradient's two in-plane components (the map's
    two axes, ``d theta / d x_a`` and ``d theta / d x_b``), in rad per unit of the axes' states
    (``PhaseMap.gradient``, from ``isochron_map(..., gradient=True)``). It is the phase shift per
    unit kick in the most effective in-plane direction: large near the phaseless set (an unstable
    focus, where all isochrons meet) and along thin bundles of isochrons, ``|Z|`` on the cycle.
    Where the two axes have different units the length mixes them; read it per axis from
    ``pm.gradient`` then.

    Example:
        >>> pm = jp.isochron_map(model, cycle, (-3, 3), (-3, 3), 200, gradient=True)
        >>> jp.plot.phase_sensitivity(pm, cycle, path="sensitivity.png")
    """
    if pm.gradient is None:
        raise ValueError(
            "this PhaseMap has no gradient: compute it with isochron_map(..., gradient=True)"
        )
    if cycle is not None and hasattr(pm, "check_cycle"):
        pm.check_cycle(cycle)
    if ax is None:
        fig, ax = new_figure(figsize=(6.4, 6.0))
    else:
        fig = ax.figure
    x, y = np.asarray(pm.x), np.asarray(pm.y)
    ax0, ax1 = pm.meta.get("axes", [0, 1])
    g = np.asarray(pm.gradient)
    norm = np.hypot(g[..., ax0], g[..., ax1])
    with np.errstate(divide="ignore", invalid="ignore"):
        val = np.log10(norm)
    ok = np.isfinite(val)
    mesh = ax.pcolormesh(
        x, y, np.ma.masked_invalid(val), cmap=cmap, shading="nearest", rasterized=True
    )
    handles = []
    _draw_failed(ax, pm, x, y, ~ok, handles)
    _draw_cycle(ax, pm, cycle, True, handles)
    ax.set_xlim(x[0], x[-1])
    ax.set_ylim(y[0], y[-1])
    xlabel, ylabel = _axis_labels(pm, units)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    lo, hi = (np.nanmin(val[ok]), np.nanmax(val[ok])) if ok.any() else (np.nan, np.nan)
    extra = f"|∇θ| from {10**lo:.2g} to {10**hi:.2g} rad per unit" if ok.any() else ""
    ax.set_title(title or _title(pm, "Phase sensitivity", extra))
    cb = fig.colorbar(mesh, ax=ax, shrink=0.9)
    cb.set_label("log10 |∇θ|  [rad per unit state]")
    _legend_below(ax, handles)
    return savefig(fig, path)


def _draw_failed(ax, pm, x, y, bad, handles):
    """Points without a phase: grey and cross-hatched, counted by status in the legend (also
    when there are none: ``no phase: 0 of 57600 points``, so that the count is always read)."""
    import matplotlib.patches as mpatches

    if not bad.any():
        handles.append(mpatches.Patch(**FAILED_STYLE, label=_failed_label(pm, bad)))
        return
    ax.pcolormesh(
        x,
        y,
        np.ma.masked_where(~bad, np.ones(bad.shape)),
        cmap="Greys",
        vmin=0,
        vmax=1.0 / 0.6,  # -> grey 0.6, FAILED_STYLE's face colour
        shading="nearest",
        rasterized=True,
    )
    # Hatching over the failed cells (contourf of the 0/1 mask at the cell edges), so they
    # read as "no data" in any colour map and in greyscale print.
    xe, ye = _edges(x), _edges(y)
    mask = np.pad(bad.astype(float), 1)
    with _hatch_colour(FAILED_STYLE["edgecolor"]):
        ax.contourf(
            np.r_[xe[0], 0.5 * (xe[:-1] + xe[1:]), xe[-1]],
            np.r_[ye[0], 0.5 * (ye[:-1] + ye[1:]), ye[-1]],
            mask,
            levels=[0.5, 1.5],
            colors="none",
            hatches=[FAILED_STYLE["hatch"]],
        )
    handles.append(mpatches.Patch(**FAILED_STYLE, label=_failed_label(pm, bad)))


def _draw_cycle(ax, pm, cycle, show_zero, handles):
    """The cycle as a white line (dark halo), its phase zero as a red dot."""
    import matplotlib.patheffects as pe

    dark = [pe.Stroke(linewidth=3.6, foreground="k"), pe.Normal()]
    if cycle is None:
        return
    ax0, ax1 = pm.meta.get("axes", [0, 1])
    st = np.asarray(cycle.states)
    (ln,) = ax.plot(
        np.r_[st[:, ax0], st[0, ax0]],
        np.r_[st[:, ax1], st[0, ax1]],
        color="w",
        lw=2.0,
        path_effects=dark,
        label="limit cycle Γ",
    )
    handles.append(ln)
    if show_zero:
        y0 = np.asarray(cycle.y0)
        (ln,) = ax.plot(y0[ax0], y0[ax1], "o", ms=8, mfc="red", mec="k", label="phase zero")
        handles.append(ln)


def _legend_below(ax, handles):
    """The legend below the axes (under the x label), never over the map."""
    if handles:
        ax.legend(
            handles=handles,
            loc="upper center",
            bbox_to_anchor=(0.5, -0.12),
            ncols=_legend_columns([h.get_label() for h in handles]),
            fontsize=8,
            frameon=False,
        )


def _legend_columns(labels) -> int:
    """As many columns as fit under a 6.4-inch-wide map at font size 8 (~80 characters), so
    that the legend never widens the figure and squeezes the map."""
    for n in (3, 2):
        rows = [labels[i::n] for i in range(n)]
        if sum(max((len(t) for t in r), default=0) + 6 for r in rows) <= 80:
            return min(n, len(labels))
    return 1


def _edges(v):
    """Cell edges of a grid of cell centres ``v`` (as ``shading="nearest"`` draws them)."""
    v = np.asarray(v, dtype=float)
    mid = 0.5 * (v[1:] + v[:-1])
    return np.r_[v[0] - (mid[0] - v[0]), mid, v[-1] + (v[-1] - mid[-1])]


def _hatch_colour(colour):
    import matplotlib as mpl

    return mpl.rc_context({"hatch.color": colour, "hatch.linewidth": 0.6})


def _clip_polygon(poly, z0, keep_above):
    """Sutherland–Hodgman: the part of the 3-D polygon ``poly`` (``(k, 3)``) with ``z >= z0``
    (``keep_above``) or ``z <= z0``, and the new edge that lies in the plane ``z = z0`` (two
    points, or None)."""
    out, cut = [], []
    k = len(poly)
    for i in range(k):
        a, b = poly[i], poly[(i + 1) % k]
        ina = (a[2] >= z0) if keep_above else (a[2] <= z0)
        inb = (b[2] >= z0) if keep_above else (b[2] <= z0)
        if ina:
            out.append(a)
        if ina != inb:
            t = (z0 - a[2]) / (b[2] - a[2])
            p = a + t * (b - a)
            p[2] = z0
            out.append(p)
            cut.append(p)
    seg = np.array(cut[:2]) if len(cut) >= 2 else None
    return (np.array(out) if len(out) >= 3 else None), seg


def _surface_quads(x, y, ph):
    """The grid's cells as 3-D polygons, and the 0/2 pi cut as line segments.

    A cell whose corner phases lie within pi of each other is drawn as it is. A cell across the
    cut (corners more than pi apart, e.g. 6.2 and 0.1) is unwrapped about its first corner (6.2,
    6.38) and drawn twice, clipped to [0, 2 pi]: once as it is (the part below 2 pi) and once
    shifted by 2 pi (the part above 0), so that both sheets run exactly to the cut, which is
    the straight-edged level line θ = 2 pi ≡ 0 inside the cell (the returned segments, at
    z = 2 pi and z = 0). A cell that cannot be unwrapped (its phases spread over more than pi
    even then: a phaseless point inside) or that touches a point without a phase is left out.

    Returns ``(polygons, face_phase, cut_segments, n_left_out)``.
    """
    X, Y = np.meshgrid(x, y)
    corners = np.stack([ph[:-1, :-1], ph[:-1, 1:], ph[1:, 1:], ph[1:, :-1]], axis=-1)
    cx = np.stack([X[:-1, :-1], X[:-1, 1:], X[1:, 1:], X[1:, :-1]], axis=-1)
    cy = np.stack([Y[:-1, :-1], Y[:-1, 1:], Y[1:, 1:], Y[1:, :-1]], axis=-1)
    finite = np.all(np.isfinite(corners), axis=-1)
    filled = np.where(finite[..., None], corners, 0.0)
    span = filled.max(-1) - filled.min(-1)
    plain = finite & (span < np.pi)
    polys = list(np.stack([cx[plain], cy[plain], corners[plain]], axis=-1))
    faces = list(corners[plain].mean(axis=-1))
    # Cells across the cut: unwrap about the first corner.
    across = finite & ~plain
    c = corners[across]
    u = c[:, :1] + (c - c[:, :1] + np.pi) % TWO_PI - np.pi
    ok = (u.max(-1) - u.min(-1)) < np.pi
    segments = []
    for qx, qy, qu in zip(cx[across][ok], cy[across][ok], u[ok], strict=True):
        base = np.stack([qx, qy, qu], axis=-1)
        for shift in (-TWO_PI, 0.0, TWO_PI):
            q = base + [0.0, 0.0, shift]
            if q[:, 2].max() <= 0 or q[:, 2].min() >= TWO_PI:
                continue
            for z0, above in ((0.0, True), (TWO_PI, False)):
                if q is None:
                    break
                q, seg = _clip_polygon(q, z0, above)
                if seg is not None:
                    segments.append(seg)
            if q is not None:
                polys.append(q)
                faces.append(float(q[:, 2].mean()))
    n_out = int((~finite).sum() + (~ok).sum())
    return polys, np.asarray(faces), segments, n_out


def phase_surface(
    pm, *, path=None, title=None, elev=35, azim=-125, cmap=None, units=None, max_cells=120
):
    """Fig. 6a: the asymptotic phase as a surface over the initial-condition plane.

    The phase is an angle: where it passes 2 pi it continues at 0. The surface is drawn up to
    that cut from both sides (each cell across it is split along the level line θ = 2 pi ≡ 0)
    and the cut is drawn as a black line at the top (2 pi) and the bottom (0): a line, not a
    wall of steep cells, nor a ragged gap. Points without a phase leave holes. ``cmap``
    (default ``"twilight"``, ``"jet"`` for the paper's look), ``units`` and the default
    ``title`` are as in `phase_map`; at most ``max_cells`` grid points per axis are drawn
    (every k-th point).

    Example:
        >>> jp.plot.phase_surface(pm, path="surface.png")
    """
    import matplotlib
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import LightSource, Normalize
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    fig = new_empty_figure(figsize=(7.4, 5.8), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    ph_full = np.asarray(pm.phase, dtype=float)
    sy = max(1, -(-ph_full.shape[0] // max_cells))
    sx = max(1, -(-ph_full.shape[1] // max_cells))
    x, y = np.asarray(pm.x)[::sx], np.asarray(pm.y)[::sy]
    ph = ph_full[::sy, ::sx]
    polys, face_phase, segments, _ = _surface_quads(x, y, ph)
    cm = matplotlib.colormaps.get_cmap(cmap or PHASE_CMAP)
    norm = Normalize(0, TWO_PI)
    colours = cm(norm(face_phase))
    # The cut as a thin black ribbon standing on each sheet's edge (at 2 pi and at 0), drawn as
    # polygons of the surface so that the depth sort hides it where the surface is in front (a
    # separate line collection is sorted as a whole: always in front or always behind).
    h = 0.012 * TWO_PI
    ribbons = []
    for seg in segments:
        dz = np.array([0.0, 0.0, h])
        ribbons.append(np.array([seg[0], seg[1], seg[1] + dz, seg[0] + dz]))
    if ribbons:
        colours = np.concatenate([colours, np.tile([0.0, 0.0, 0.0, 1.0], (len(ribbons), 1))])
    coll = Poly3DCollection(
        polys + ribbons,
        facecolors=colours,
        shade=True,
        lightsource=LightSource(azdeg=225, altdeg=50),
        linewidths=0,
        antialiased=False,
    )
    # Limits are set below; autolim=False because mplot3d scales to `_faces`, whose padding for
    # polygons of unequal length is uninitialised memory (np.empty) when the cells are ragged
    # (split at the cut): the likely cause of an intermittent "Axis limits cannot be NaN or Inf"
    # (fig10, twice in 8 regenerations; not reproduced on demand).
    ax.add_collection3d(coll, autolim=False)
    ax.set_xlim(x[0], x[-1])
    ax.set_ylim(y[0], y[-1])
    ax.set_zlim(0, TWO_PI)
    xlabel, ylabel = _axis_labels(pm, units)
    ax.set_xlabel(xlabel, labelpad=8)
    ax.set_ylabel(ylabel, labelpad=8)
    # Upright (matplotlib turns the z label with the axis, upside down at this view).
    ax.zaxis.set_rotate_label(False)
    ax.set_zlabel("θ [rad]", rotation=90, labelpad=6)
    ax.set_zticks(PHASE_TICKS)
    ax.set_zticklabels(PHASE_TICKLABELS)
    # The lowest x and y ticks meet at the front corner: leave them out there.
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_locator(MaxNLocator(6, steps=[1, 2, 5, 10], prune="lower"))
    ax.view_init(elev=elev, azim=azim)
    n_bad = int((~np.isfinite(ph_full)).sum())
    extra = "black line: the cut where θ passes 2π and continues at 0" + (
        f"; {n_bad} of {ph_full.size} points without a phase (holes)" if n_bad else ""
    )
    ax.set_title(title or _title(pm, "Asymptotic phase", extra))
    if segments:
        ax.legend(
            handles=[Line2D([], [], color="k", lw=1.0, label="cut θ = 2π ≡ 0")],
            loc="upper left",
            fontsize=8,
            frameon=False,
        )
    sm = ScalarMappable(norm=norm, cmap=cm)
    cb = fig.colorbar(sm, ax=ax, shrink=0.6, pad=0.1, ticks=PHASE_TICKS)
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
    a.set_xlabel(time_label(model))
    a.set_ylabel(state_label(model, 0))
    a.set_title("(a) time histories (dotted: entry onto Γ)")
    a.legend(fontsize=8, loc="lower left")
    b.set_xlabel(state_label(model, 0))
    b.set_ylabel(state_label(model, 1))
    b.set_title("(b) phase portrait (○ start, ● entry onto Γ)")
    b.legend(fontsize=8, loc="upper right")
    return savefig(fig, path)
