"""XPPAUT .ode files as jaxphase oscillators: a parser (parser.py, expr.py), arrays
(arrays.py) and tables (tables.py), a translator to JAX (translate.py), ``global`` events
(events.py, reset_model.py), maps (map_model.py), ``wiener`` noise (noise_model.py), delays
(delays.py, delay_model.py), Volterra integrals (volterra.py, volterra_model.py) and the
loader (model.py)."""

from .delay_model import ODEFileDelayOscillator as ODEFileDelayOscillator
from .errors import ODEFileError as ODEFileError
from .map_model import ODEFileMap as ODEFileMap
from .model import ODEFileOscillator as ODEFileOscillator
from .model import load_ode as load_ode
from .noise_model import ODEFileNoisyOscillator as ODEFileNoisyOscillator
from .reset_model import ODEFileResetOscillator as ODEFileResetOscillator
from .volterra_model import ODEFileVolterraOscillator as ODEFileVolterraOscillator
