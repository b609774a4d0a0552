"""Models by command-line name."""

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


def register_model(name: str, cls: Callable[..., AbstractOscillator]) -> None:
    MODELS[name] = cls


def make_model(name: str, **params) -> AbstractOscillator:
    """Build a model by its command-line name, e.g. ``make_model("van-der-pol", mu=2.0)``."""
    if name not in MODELS:
        raise ValueError(f"unknown model {name!r}; known models: {', '.join(sorted(MODELS))}")
    try:
        return MODELS[name](**params)
    except TypeError as e:
        raise ValueError(f"bad parameters for model {name!r}: {e}") from None
