"""The reset model kind: integrate-and-fire neurons and XPPAUT ``global`` events (docs/resets.md)."""

from .base import AbstractResetOscillator as AbstractResetOscillator
from .cycle import ResetCycle as ResetCycle
from .event import ResetEvent as ResetEvent
from .models import LeakyIntegrateAndFire as LeakyIntegrateAndFire
from .models import ResetODEOscillator as ResetODEOscillator
from .saltation import reset_saltation_matrix as reset_saltation_matrix
