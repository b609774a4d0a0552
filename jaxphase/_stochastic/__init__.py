"""Noisy oscillators: additive-noise SDE models, a streaming ensemble integrator, Poincaré
sections and return-time statistics, mean-return-time isophases, phase diffusion and locking."""

from .diffrax_sde import (
    IncrementPath as IncrementPath,
    sample_paths_diffrax as sample_paths_diffrax,
    sde_terms as sde_terms,
)
from .noise import (
    OU_CONVENTIONS as OU_CONVENTIONS,
    AbstractNoisyOscillator as AbstractNoisyOscillator,
    NoisyVanDerPol as NoisyVanDerPol,
    OUNoise as OUNoise,
    WhiteNoise as WhiteNoise,
    noisy_stuart_landau as noisy_stuart_landau,
)
from .return_times import (
    ReturnStatus as ReturnStatus,
    ReturnTimes as ReturnTimes,
    SamplePaths as SamplePaths,
    return_times as return_times,
    simulate_sde as simulate_sde,
)
from .schemes import (
    AbstractScheme as AbstractScheme,
    EulerMaruyamaScheme as EulerMaruyamaScheme,
    SRA1Scheme as SRA1Scheme,
)
from .sections import (
    AbstractSection as AbstractSection,
    FunctionSection as FunctionSection,
    LinearSection as LinearSection,
    paper_sections as paper_sections,
)
