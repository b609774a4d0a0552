"""The Volterra model kind: integral and integro-differential equations (docs/volterra.md)."""

from .base import AbstractVolterraOscillator as AbstractVolterraOscillator
from .base import VolterraSolution as VolterraSolution
from .base import volterra_solve as volterra_solve
