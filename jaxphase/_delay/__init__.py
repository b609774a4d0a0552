"""The delay model kind: delay differential equations by the method of steps (docs/delays.md)."""

from .base import AbstractDelayOscillator as AbstractDelayOscillator
from .cycle import DelayCycle as DelayCycle
from .models import DelayODEOscillator as DelayODEOscillator
