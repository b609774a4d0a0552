from .base import AbstractOscillator as AbstractOscillator
from .base import ODEOscillator as ODEOscillator
from .fitzhugh_nagumo import FitzHughNagumo as FitzHughNagumo
from .registry import MODELS as MODELS
from .registry import make_model as make_model
from .stuart_landau import StuartLandau as StuartLandau
from .van_der_pol import VanDerPol as VanDerPol
