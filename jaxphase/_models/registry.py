"""Models by command-line name."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from .base import AbstractOscillator
from .fitzhugh_nagumo import FitzHughNagumo
from .hodgkin_huxley import HodgkinHuxley
from .morris_lecar import MorrisLecar
from .stuart_landau import StuartLandau
from .van_der_pol import VanDerPol

#: Command-line name -> model class. Other subpackages register theirs with ``register_model``.
MODELS: dict[str, Callable[..., AbstractOscillator]] = {
    "van-der-pol": VanDerPol,
    "stuart-landau": StuartLandau,
    "fitzhugh-nagumo": FitzHughNagumo,
    "hodgkin-huxley": HodgkinHuxley,
    "morris-lecar": MorrisLecar,
    "morris-lecar-type-i": MorrisLecar.type_I,
}

#: Command-line name -> one plain-text line for `jaxphase models` (no markup: it is printed to a
#: terminal, where the docstrings' LaTeX would show raw).
DESCRIPTIONS: dict[str, str] = {
    "van-der-pol": "Van der Pol oscillator x'' - mu (1 - x^2) x' + x = 0 (paper Eq. 3)",
    "stuart-landau": "Stuart-Landau normal form of a Hopf bifurcation; exact phase and PRC",
    "fitzhugh-nagumo": "FitzHugh-Nagumo neuron, a slow-fast relaxation oscillator",
    "hodgkin-huxley": "Hodgkin-Huxley (1952) squid axon, rest near -65 mV; time in ms",
    "morris-lecar": "Morris-Lecar (1981) neuron, type II (Hopf) set; time in ms",
    "morris-lecar-type-i": "Morris-Lecar (1981) neuron, type I (SNIC) set; time in ms",
}


def register_model(
    name: str, cls: Callable[..., AbstractOscillator], description: str | None = None
) -> None:
    """Make ``cls`` (a class or a factory) available as ``--model name``; ``description`` is
    the plain-text line `jaxphase models` prints for it."""
    MODELS[name] = cls
    if description is not None:
        DESCRIPTIONS[name] = description


def model_parameters(model) -> dict:
    """A model's constructor parameters and their values, in field order (floats where
    numeric, e.g. ``{"mu": 1.0}``; static options such as ``mode="event"`` as they are)."""
    out = {}
    for f in dataclasses.fields(model):
        if not f.init:
            continue
        v = getattr(model, f.name)
        if getattr(v, "ndim", None) == 0:
            v = float(v)
        out[f.name] = v
    return out


def _format_defaults(defaults: dict) -> str:
    return ", ".join(
        f"{k} (default {v:g})" if isinstance(v, float) else f"{k} (default {v!r})"
        for k, v in defaults.items()
    )


def check_parameters(name: str, model, params: dict) -> None:
    """Refuse parameter names that ``model`` (a default instance of ``name``) does not have,
    with a ``ValueError`` listing the valid ones and their defaults."""
    defaults = model_parameters(model)
    unknown = [k for k in params if k not in defaults]
    if unknown:
        s = "s" if len(unknown) > 1 else ""
        raise ValueError(
            f"bad parameters for model {name!r}: no parameter{s} "
            f"{', '.join(map(repr, unknown))}; its parameters are {_format_defaults(defaults)}"
        )


def make_model(name: str, **params) -> AbstractOscillator:
    """Build a model by its command-line name, e.g. ``make_model("van-der-pol", mu=2.0)``.

    An unknown name or parameter is a ``ValueError`` listing the valid ones."""
    if name not in MODELS:
        raise ValueError(f"unknown model {name!r}; known models: {', '.join(sorted(MODELS))}")
    check_parameters(name, MODELS[name](), params)
    try:
        return MODELS[name](**params)
    except TypeError as e:
        raise ValueError(f"bad parameters for model {name!r}: {e}") from None
