from .base import AbstractOscillator as AbstractOscillator, ODEOscillator as ODEOscillator
from .fitzhugh_nagumo import FitzHughNagumo as FitzHughNagumo
from .registry import MODELS as MODELS, make_model as make_model
from .stuart_landau import StuartLandau as StuartLandau
from .van_der_pol import VanDerPol as VanDerPol
