"""Maps (discrete-time systems): the `AbstractMap` kind and its cycles (`MapCycle`)."""

from .base import AbstractMap as AbstractMap
from .cycle import MapCycle as MapCycle
