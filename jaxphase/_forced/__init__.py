"""Harmonically forced (non-autonomous) oscillators: the soft impact oscillator, stroboscopic maps,
periodic responses and their phase relative to the forcing."""

from .._models.registry import register_model
from .base import AbstractForcedOscillator as AbstractForcedOscillator
from .orbit import ForcedPeriodicOrbit as ForcedPeriodicOrbit
from .orbit import find_periodic_orbit as find_periodic_orbit
from .orbit import stroboscopic_map as stroboscopic_map
from .phase import ResetResponse as ResetResponse
from .phase import reset_response as reset_response
from .phase import response_phase as response_phase
from .soft_impact import SoftImpactOscillator as SoftImpactOscillator

register_model(
    "soft-impact",
    SoftImpactOscillator,
    "Harmonically forced oscillator meeting a stiff spring beyond a gap",
)
