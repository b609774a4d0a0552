"""Non-smooth oscillators: the stick-slip belt-friction oscillator (event and smoothed modes),
event-driven Filippov integration, saltation matrices, hybrid cycles, phases and PRCs."""

from .._models.registry import register_model
from .belt_friction import BeltFriction as BeltFriction
from .cycle import (
    HybridCycle as HybridCycle,
    PaperReference as PaperReference,
    find_hybrid_cycle as find_hybrid_cycle,
    hybrid_period as hybrid_period,
)
from .events import (
    HybridRun as HybridRun,
    HybridStatus as HybridStatus,
    hybrid_simulate as hybrid_simulate,
)
from .phase import HybridPhase as HybridPhase, hybrid_phase as hybrid_phase
from .saltation import saltation_matrix as saltation_matrix

register_model("belt-friction", BeltFriction)
