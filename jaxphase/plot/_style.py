from __future__ import annotations

import os
import sys

import matplotlib

from .. import _config

if not os.environ.get("DISPLAY") and "MPLBACKEND" not in os.environ:
    matplotlib.use("Agg")

#: Default phase colour map: cyclic (0 and 2 pi share a colour), because the asymptotic phase is
#: an angle and the 0/2 pi cut is a convention, not an edge of the field. The paper's figures use
#: jet (blue 0 to red 2 pi, the cut a blue/red edge): pass ``cmap="jet"`` for that look.
PHASE_CMAP = "twilight"
PHASE_TICKS = [0, 1.5707963267948966, 3.141592653589793, 4.71238898038469, 6.283185307179586]
PHASE_TICKLABELS = ["0", "π/2", "π", "3π/2", "2π"]


def savefig(fig, path=None, dpi: int = 150):
    """Save ``fig`` to ``path`` (creating folders) if given, atomically (a temp file renamed
    into place: an interrupted or failed save leaves the old figure); return ``fig``."""
    if path is not None:
        from .._files import save_figure

        save_figure(fig, path, dpi=dpi, bbox_inches="tight")
    return fig


#: `new_figure`'s keywords that belong to the figure (the rest go to ``Figure.subplots``).
_FIGURE_KEYS = ("figsize", "dpi", "facecolor", "edgecolor", "frameon", "layout")


def new_figure(*args, **kwargs):
    """``plt.subplots(*args, **kwargs)`` with a constrained layout; on the command line
    (`jaxphase._config.headless_figures`, pyplot not imported) the same figure and axes
    without pyplot."""
    kwargs.setdefault("layout", "constrained")
    fig = new_empty_figure(**{k: kwargs.pop(k) for k in _FIGURE_KEYS if k in kwargs})
    return fig, fig.subplots(*args, **kwargs)


def new_empty_figure(**kwargs):
    """``plt.figure(**kwargs)``; on the command line (`jaxphase._config.headless_figures`,
    pyplot not imported) a ``matplotlib.figure.Figure`` without pyplot."""
    if _config.headless_figures and "matplotlib.pyplot" not in sys.modules:
        from matplotlib.figure import Figure

        return Figure(**kwargs)
    import matplotlib.pyplot as plt

    return plt.figure(**kwargs)


def state_label(model, i: int) -> str:
    """``V [mV]``: the state's name and its unit where the model declares one, ``x
    (dimensionless)`` for a dimensionless state (``"1"``), the bare name where none is declared."""
    from .._models.labels import axis_label

    return axis_label(model.state_names[i], state_unit(model, i))


def time_label(model) -> str:
    """``t [ms]``; ``t (dimensionless)`` for a model whose ``time_unit`` is ``"1"``."""
    from .._models.labels import axis_label

    return axis_label("t", getattr(model, "time_unit", None) or "time units")


#: Short human names of the built-in models, for titles (never a class repr with parameters).
_HUMAN_NAMES = {
    "VanDerPol": "Van der Pol",
    "StuartLandau": "Stuart–Landau",
    "FitzHughNagumo": "FitzHugh–Nagumo",
    "HodgkinHuxley": "Hodgkin–Huxley",
    "MorrisLecar": "Morris–Lecar",
    "BeltFriction": "belt friction",
    "SoftImpactOscillator": "soft impact oscillator",
    "NoisyVanDerPol": "noisy Van der Pol",
}


def model_name(model) -> str:
    """A short human name of ``model`` for titles: ``Hodgkin–Huxley`` for a built-in model, the
    file name (``lecar.ode``) for an XPPAUT file from `jaxphase.load_ode`, the function's name
    for an `ODEOscillator`, else the class name. A string (a class name, as saved in a
    `PhaseMap`'s metadata) is looked up the same way."""
    if isinstance(model, str):
        return _HUMAN_NAMES.get(model, model)
    source = getattr(model, "source", None)
    if isinstance(source, str):  # ODEFileOscillator
        return "an .ode text" if source == "<string>" else os.path.basename(source)
    fn = getattr(model, "fn", None)
    if fn is not None and getattr(fn, "__name__", "<lambda>") != "<lambda>":
        return fn.__name__
    cls = type(model).__name__
    return _HUMAN_NAMES.get(cls, cls)


def state_unit(model, i: int) -> str | None:
    """The unit of state ``i`` (``"1"`` for dimensionless) where the model declares one."""
    units = getattr(model, "state_units", None) if model is not None else None
    return str(units[i]) if units else None
