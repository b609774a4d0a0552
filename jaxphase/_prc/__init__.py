"""Phase response: infinitesimal PRCs (adjoint, autodiff, direct), finite-amplitude responses,
weak-coupling interaction functions and the amplitude (isostable) response."""

from .adjoint import AdjointPRC as AdjointPRC
from .autodiff import AutodiffPRC as AutodiffPRC
from .base import PRC as PRC
from .base import AbstractPRCMethod as AbstractPRCMethod
from .base import PRCStatus as PRCStatus
from .base import phase_response as phase_response
from .direct import DirectPRC as DirectPRC
