"""Noisy oscillators: additive-noise SDE models, a streaming ensemble integrator, Poincaré
sections and return-time statistics, mean-return-time isophases, phase diffusion and locking."""

from . import stuart_landau as stuart_landau  # closed forms of the noisy Stuart–Landau test case
from .diffrax_sde import IncrementPath as IncrementPath
from .diffrax_sde import sample_paths_diffrax as sample_paths_diffrax
from .diffrax_sde import sde_terms as sde_terms
from .diffusion import PhaseDiffusion as PhaseDiffusion
from .diffusion import phase_diffusion as phase_diffusion
from .isophases import AlmostIsophase as AlmostIsophase
from .isophases import MRTIsophase as MRTIsophase
from .isophases import PolarSection as PolarSection
from .isophases import fit_almost_isophase as fit_almost_isophase
from .isophases import mean_first_return_times as mean_first_return_times
from .isophases import mrt_isophase as mrt_isophase
from .isophases import protophase as protophase
from .isophases import section_phase as section_phase
from .locking import HarmonicForcing as HarmonicForcing
from .locking import PhaseLocking as PhaseLocking
from .locking import phase_locking as phase_locking
from .noise import OU_CONVENTIONS as OU_CONVENTIONS
from .noise import AbstractNoisyOscillator as AbstractNoisyOscillator
from .noise import NoisyVanDerPol as NoisyVanDerPol
from .noise import OUNoise as OUNoise
from .noise import WhiteNoise as WhiteNoise
from .noise import noisy_stuart_landau as noisy_stuart_landau
from .return_times import ReturnStatus as ReturnStatus
from .return_times import ReturnTimes as ReturnTimes
from .return_times import SamplePaths as SamplePaths
from .return_times import return_times as return_times
from .return_times import simulate_sde as simulate_sde
from .schemes import AbstractScheme as AbstractScheme
from .schemes import EulerMaruyamaScheme as EulerMaruyamaScheme
from .schemes import SRA1Scheme as SRA1Scheme
from .sections import AbstractSection as AbstractSection
from .sections import FunctionSection as FunctionSection
from .sections import LinearSection as LinearSection
from .sections import paper_sections as paper_sections
