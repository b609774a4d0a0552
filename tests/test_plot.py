"""Figures of jaxphase.plot, on synthetic inputs (no computation): what a reader must be able to
see in them (issue 16). Each test draws one small figure (well under a second)."""

import os

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import jaxphase as jp  # noqa: E402
from jaxphase import plot  # noqa: E402
from jaxphase.plot._phase_maps import _surface_quads  # noqa: E402

TWO_PI = 2 * np.pi


def _angle_map(n=41, bad=(), meta=None, labels=("x", "v")):
    """The phase arg(x + i v) in [0, 2 pi) on [-1, 1]^2: one cut, along the positive x axis."""
    x = np.linspace(-1.0, 1.0, n)
    y = np.linspace(-1.025, 0.975, n)  # no grid row on the cut (y = 0)
    X, Y = np.meshgrid(x, y)
    ph = np.mod(np.arctan2(Y, X), TWO_PI)
    st = np.zeros(ph.shape, int)
    for (i, j), code in bad:
        ph[i, j] = np.nan
        st[i, j] = int(code)
    return jp.PhaseMap(x=x, y=y, phase=ph, status=st, labels=labels, meta=meta or {})


@pytest.fixture(autouse=True)
def _close():
    yield
    plt.close("all")


def _inside(bbox_a, bbox_b) -> bool:
    """Whether two display boxes overlap."""
    return bbox_a.overlaps(bbox_b)


def test_phase_map_cyclic_by_default_and_jet_on_request():
    pm = _angle_map()
    fig = plot.phase_map(pm)
    assert fig.axes[0].collections[0].get_cmap().name == "twilight"
    fig = plot.phase_map(pm, cmap="jet")
    assert fig.axes[0].collections[0].get_cmap().name == "jet"


def test_phase_map_failed_points_counted_and_legend_off_the_data():
    MT, OA = jp.PhaseStatus.MAX_TIME, jp.PhaseStatus.OTHER_ATTRACTOR
    pm = _angle_map(bad=[((3, 4), MT), ((3, 5), MT), ((30, 30), OA)])
    fig = plot.phase_map(pm)
    ax = fig.axes[0]
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "no phase: 3 of 1681 points (MAX_TIME 2, OTHER_ATTRACTOR 1)" in texts
    # With every point converged the count is still given (0), not silently dropped.
    texts = [t.get_text() for t in plot.phase_map(_angle_map()).axes[0].get_legend().get_texts()]
    assert "no phase: 0 of 1681 points" in texts
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    assert not _inside(ax.get_legend().get_window_extent(r), ax.get_window_extent(r))


def test_phase_map_labels_units_and_slice_title():
    meta = {
        "label": "HodgkinHuxley(I=10)",
        "state_names": ["V", "m", "h", "n"],
        "state_units": ["mV", "1", "1", "1"],
        "axes": [0, 1],
        "base_state": [-60.0, 0.05, 0.6, 0.32],
    }
    pm = _angle_map(meta=meta, labels=("V", "m"))
    for fig in (plot.phase_map(pm, levels=4), plot.phase_surface(pm)):
        ax = fig.axes[0]
        assert ax.get_xlabel() == "V [mV]" and ax.get_ylabel() == "m (dimensionless)"
        title = ax.get_title()
        assert "Hodgkin–Huxley (I = 10)" in title and "slice at h = 0.6, n = 0.32" in title
    # A map without recorded units or label (an old file): names only, model from meta.
    pm = _angle_map(meta={"model": "VanDerPol", "parameters": {"mu": 5.0}})
    ax = plot.phase_map(pm).axes[0]
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("x", "v")
    assert "Van der Pol (mu = 5)" in ax.get_title()  # a short name, not the class repr


def _area(poly) -> float:
    """The area of a polygon's projection on the (x, y) plane (shoelace)."""
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def test_surface_drawn_up_to_the_cut_from_both_sides():
    # arg(z) jumps from 2 pi to 0 across the positive x axis. Each cell across it is split along
    # the level line 2 pi = 0, which here is y = 0 exactly (the grid is symmetric about it, so
    # the linear interpolation of the unwrapped phase crosses zero there): both sheets run to
    # the cut, no gap, no wall, and the cut is returned as segments at z = 2 pi and z = 0.
    pm = _angle_map(n=41)
    x, y, ph = np.asarray(pm.x), np.asarray(pm.y), np.asarray(pm.phase)
    polys, face, segs, n_out = _surface_quads(x, y, ph)
    cell = (x[1] - x[0]) * (y[1] - y[0])
    for q in polys:
        assert np.all((q[:, 2] >= 0) & (q[:, 2] <= TWO_PI)) and np.ptp(q[:, 2]) < np.pi
    # The cells cover the plane except those left out (at most the 2 at the phaseless origin).
    assert n_out <= 2
    assert sum(_area(q) for q in polys) == pytest.approx((40 * 40 - n_out) * cell, rel=1e-12)
    # One cell per column right of the origin straddles y = 0 (less those left out at the
    # origin), each giving a segment at the top and one at the bottom.
    across = np.sum(x[1:] > 0)
    segs = np.asarray(segs)
    assert across - n_out <= len(segs) // 2 <= across and len(segs) % 2 == 0
    assert np.sort(segs[..., 2].ravel())[[0, -1]] == pytest.approx([0.0, TWO_PI])
    assert np.max(np.abs(segs[..., 1])) < 1e-12  # on y = 0
    assert np.all(segs[..., 0] > 0)
    # A point without a phase removes the 4 cells around it.
    pm = _angle_map(n=41, bad=[((10, 10), jp.PhaseStatus.MAX_TIME)])
    polys2, _, _, n_out2 = _surface_quads(x, y, np.asarray(pm.phase))
    assert sum(_area(q) for q in polys) - sum(_area(q) for q in polys2) == pytest.approx(4 * cell)
    assert n_out2 == n_out + 4


class _FakePRC:  # only what prc_curve reads
    def __init__(self, method, shift=0.0, scale=(1.0, 1.0)):
        self.theta = np.linspace(0, TWO_PI, 32, endpoint=False)
        self.Z = np.stack([scale[0] * np.sin(self.theta + shift), scale[1] * np.cos(self.theta)], 1)
        self.method = method


def test_prc_legend_outside_and_zero_line_visible():
    fig = plot.prc_curve(_FakePRC("adjoint"), others=[_FakePRC("autodiff"), _FakePRC("direct")])
    ax = fig.axes[0]
    assert ax.get_xlim()[0] < 0  # the dashed theta = 0 line is off the left spine
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    for a in fig.axes:
        assert not _inside(ax.get_legend().get_window_extent(r), a.get_window_extent(r))
    # The two overlaid methods sit on different samples (staggered), so neither hides the other.
    marks = [ln for ln in ax.get_lines() if ln.get_marker() in ("o", "s")]
    xs = [set(np.round(ln.get_xdata(), 12)) for ln in marks]
    assert xs[0].isdisjoint(xs[1]) and len(xs[0]) == 16


def test_prc_one_panel_per_component_with_units_and_name():
    # A neuron-like PRC: Z_V is 100x smaller than Z_w; each panel must scale to its own data.
    model = jp.MorrisLecar()
    fig = plot.prc_curve(_FakePRC("adjoint", scale=(0.01, 1.0)), model)
    a0, a1 = fig.axes[:2]
    assert len(fig.axes) == 2 and a0.get_shared_x_axes().joined(a0, a1)
    assert a0.get_ylabel() == "$Z_{V}$ [rad/mV]" and a1.get_ylabel() == "$Z_{w}$ [rad]"
    assert 0.009 < a0.get_ylim()[1] < 0.02 and 0.9 < a1.get_ylim()[1] < 2
    assert a0.get_title() == "Morris–Lecar: infinitesimal PRC"
    assert "(" not in plot.model_name(jp.VanDerPol(mu=1.0))  # never a class repr
    # an .ode model is named by its file, a plain function by its name
    ode = jp.load_ode("tests/data/morris_lecar.ode")
    assert plot.model_name(ode) == "morris_lecar.ode"

    def hopf(t, y, p):
        return y

    assert plot.model_name(jp.ODEOscillator(hopf, {}, y0=[1.0, 0.0], period_hint=1.0)) == "hopf"
    with pytest.raises(ValueError, match="one Axes per state"):
        plot.prc_curve(_FakePRC("adjoint"), ax=a0)


def test_map_meta_records_effective_settings():
    from jaxphase._isochron import _settings_json

    s = _settings_json({"rtol": 1e-7})
    assert s["rtol"] == 1e-7 and s["atol"] == 1e-9 and s["phase_tol"] == 1e-9
    assert s["max_periods"] == 60 and s["solver"] == "Dopri8()"


def test_labels_units_and_event_mode_name():
    from jaxphase._models.labels import axis_label, model_label

    assert axis_label("V", "mV") == "V [mV]"
    assert axis_label("x", "1") == "x (dimensionless)"
    assert axis_label("x", None) == "x"
    # Built-in dimensionless models say so on their axes.
    for model in (jp.VanDerPol(), jp.StuartLandau(), jp.FitzHughNagumo()):
        assert plot._style.state_label(model, 0).endswith("(dimensionless)")
        assert plot._style.time_label(model) == "t (dimensionless)"
    assert plot._style.time_label(jp.MorrisLecar()) == "t [ms]"
    # The smoothing width is no parameter of the event-mode belt: not in its name.
    assert "eps" not in model_label(jp.BeltFriction())
    assert "eps=0.001" in model_label(jp.BeltFriction(mode="smooth"))
    pm = _angle_map(
        meta={"model": "BeltFriction", "mode": "event", "parameters": {"k": 1e3, "eps": 1e-3}}
    )
    title = plot.phase_map(pm).axes[0].get_title()
    assert "belt friction (k = 1000)" in title and "eps" not in title


_HEADLESS = r"""
import sys
from jaxphase import _config
_config.headless_figures = sys.argv[1] == "1"
from jaxphase.plot._style import new_figure, savefig
fig, (a, b) = new_figure(2, 1, figsize=(3, 2.5), sharex=True)
a.plot([0, 1, 2], [1, 0, 1]); b.plot([0, 2], [0, 1]); a.set_title("θ [rad]")
savefig(fig, sys.argv[2])
print("pyplot" if "matplotlib.pyplot" in sys.modules else "no pyplot")
"""


def test_command_line_figures_are_drawn_without_pyplot_and_the_same(tmp_path):
    import subprocess
    import sys

    out = {}
    for flag in ("1", "0"):
        path = tmp_path / f"fig{flag}.png"
        r = subprocess.run(
            [sys.executable, "-c", _HEADLESS, flag, str(path)],
            capture_output=True,
            text=True,
            env={**os.environ, "MPLBACKEND": "Agg"},
        )
        assert r.returncode == 0, r.stderr
        out[flag] = (r.stdout.strip(), path.read_bytes())
    assert out["1"][0] == "no pyplot" and out["0"][0] == "pyplot"
    assert out["1"][1][:8] == b"\x89PNG\r\n\x1a\n"
    # The same pixels either way (matplotlib's Agg canvas draws both).
    assert out["1"][1] == out["0"][1]
