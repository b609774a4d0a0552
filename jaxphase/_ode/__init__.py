"""XPPAUT .ode files as jaxphase oscillators: a parser (parser.py, expr.py), arrays
(arrays.py) and tables (tables.py), a translator to JAX (translate.py), ``global`` events
(events.py, reset_model.py), delays (delays.py, delay_model.py) and the loader (model.py)."""

from .delay_model import ODEFileDelayOscillator as ODEFileDelayOscillator
from .errors import ODEFileError as ODEFileError
from .model import ODEFileOscillator as ODEFileOscillator
from .model import load_ode as load_ode
from .reset_model import ODEFileResetOscillator as ODEFileResetOscillator
