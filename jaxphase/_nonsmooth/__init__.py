"""Non-smooth oscillators: the stick-slip belt-friction oscillator (event and smoothed modes),
event-driven Filippov integration, saltation matrices, hybrid cycles, phases and PRCs."""

from .._models.registry import register_model
from .belt_friction import BeltFriction as BeltFriction
from .cycle import HybridCycle as HybridCycle
from .cycle import PaperReference as PaperReference
from .cycle import hybrid_period as hybrid_period
from .cycle import period_from_crossings as period_from_crossings
from .events import HybridRun as HybridRun
from .events import HybridStatus as HybridStatus
from .events import hybrid_simulate as hybrid_simulate
from .maps import EtaResponse as EtaResponse
from .maps import eta_response as eta_response
from .phase import HybridPhase as HybridPhase
from .saltation import saltation_matrix as saltation_matrix

register_model(
    "belt-friction",
    BeltFriction,
    "Stick-slip block on a moving belt, with dry friction (paper Eq. 9)",
)
