"""Phase response: infinitesimal PRCs (adjoint, autodiff, direct), finite-amplitude responses,
weak-coupling interaction functions and the amplitude (isostable) response."""

from .adjoint import AdjointPRC as AdjointPRC
from .autodiff import AutodiffPRC as AutodiffPRC
from .base import PRC as PRC
from .base import AbstractPRCMethod as AbstractPRCMethod
from .base import PRCStatus as PRCStatus
from .direct import DirectPRC as DirectPRC
from .finite import AbstractPerturbation as AbstractPerturbation
from .finite import FinitePRC as FinitePRC
from .finite import Kick as Kick
from .finite import Scale as Scale
from .finite import finite_phase_response as finite_phase_response
from .interaction import AbstractCoupling as AbstractCoupling
from .interaction import CoupledPair as CoupledPair
from .interaction import DiffusiveCoupling as DiffusiveCoupling
from .interaction import FunctionCoupling as FunctionCoupling
from .interaction import InteractionFunction as InteractionFunction
from .interaction import PhaseLocking as PhaseLocking
from .interaction import interaction_function as interaction_function
from .interaction import pair_phase_difference as pair_phase_difference
from .isostable import AmplitudeResponse as AmplitudeResponse
from .isostable import amplitude_response as amplitude_response
from .response import phase_response as phase_response
