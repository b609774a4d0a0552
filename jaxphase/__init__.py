"""jaxphase: phase analysis of oscillators in JAX.

Limit cycles, asymptotic phase and isochrons, phase response curves, and the phases of
non-smooth and noisy oscillators, batched over whole grids of initial conditions and
differentiable through the solver. Importing jaxphase enables float64 (see ``jaxphase._config``).
"""

# The command line checks its arguments before JAX is imported, so that a typo costs a fraction
# of a second: importing this module does it, and is a no-op unless this process is
# `jaxphase ...` or `python -m jaxphase` (jaxphase/cli/_precheck.py).
from .cli import _precheck  # noqa: F401
from . import _config  # noqa: F401  (enables float64 before anything is traced)
from ._cycle import (
    AbstractPhaseCondition as AbstractPhaseCondition,
    LimitCycle as LimitCycle,
    MaximumOf as MaximumOf,
    Section as Section,
    find_limit_cycle as find_limit_cycle,
)
from ._integrate import SimulationResult as SimulationResult, simulate as simulate
from ._models import (
    AbstractOscillator as AbstractOscillator,
    FitzHughNagumo as FitzHughNagumo,
    HodgkinHuxley as HodgkinHuxley,
    MorrisLecar as MorrisLecar,
    ODEOscillator as ODEOscillator,
    StuartLandau as StuartLandau,
    VanDerPol as VanDerPol,
    make_model as make_model,
)
from ._models.base import param as param
from ._map import AbstractMap as AbstractMap, MapCycle as MapCycle
from ._delay import (
    AbstractDelayOscillator as AbstractDelayOscillator,
    DelayCycle as DelayCycle,
    DelayODEOscillator as DelayODEOscillator,
)
from ._ode import (
    ODEFileDelayOscillator as ODEFileDelayOscillator,
    ODEFileError as ODEFileError,
    ODEFileMap as ODEFileMap,
    ODEFileNoisyOscillator as ODEFileNoisyOscillator,
    ODEFileOscillator as ODEFileOscillator,
    ODEFileResetOscillator as ODEFileResetOscillator,
    ODEFileVolterraOscillator as ODEFileVolterraOscillator,
    load_ode as load_ode,
)
from ._volterra import (
    AbstractVolterraOscillator as AbstractVolterraOscillator,
    VolterraSolution as VolterraSolution,
    volterra_solve as volterra_solve,
)
from ._reset import (
    AbstractResetOscillator as AbstractResetOscillator,
    LeakyIntegrateAndFire as LeakyIntegrateAndFire,
    ResetCycle as ResetCycle,
    ResetEvent as ResetEvent,
    ResetODEOscillator as ResetODEOscillator,
)
from ._status import (
    CycleStatus as CycleStatus,
    PhaseStatus as PhaseStatus,
    StatusEnum as StatusEnum,
)
from ._results import AbstractCycle as AbstractCycle, AbstractPhaseResult as AbstractPhaseResult
from ._checkpoint import CheckpointWarning as CheckpointWarning

# The version has one source, pyproject.toml, read from the installed distribution's metadata.
try:
    from importlib.metadata import PackageNotFoundError as _PackageNotFoundError
    from importlib.metadata import version as _version

    __version__ = _version("jaxphase")
except _PackageNotFoundError:  # a source tree on sys.path, never installed
    __version__ = "0+unknown"
from ._phase import (
    AsymptoticPhase as AsymptoticPhase,
    asymptotic_phase as asymptotic_phase,
    cycle_scales as cycle_scales,
    phase_estimate as phase_estimate,
)
from ._phase_function import (
    AbstractPhaseFunction as AbstractPhaseFunction,
    KernelPhaseFunction as KernelPhaseFunction,
    PhaseFunction as PhaseFunction,
    phase_function as phase_function,
)
from ._distributed import initialize as distributed_initialize
from ._isochron import (
    PhaseMap as PhaseMap,
    backward_isochrons as backward_isochrons,
    isochron_map as isochron_map,
)
from ._stochastic import (
    AbstractNoisyOscillator as AbstractNoisyOscillator,
    AbstractScheme as AbstractScheme,
    AbstractSection as AbstractSection,
    EulerMaruyamaScheme as EulerMaruyamaScheme,
    FunctionSection as FunctionSection,
    HarmonicForcing as HarmonicForcing,
    LinearSection as LinearSection,
    NoisyVanDerPol as NoisyVanDerPol,
    OUNoise as OUNoise,
    ReturnStatus as ReturnStatus,
    ReturnTimes as ReturnTimes,
    SRA1Scheme as SRA1Scheme,
    WhiteNoise as WhiteNoise,
    PolarSection as PolarSection,
    fit_almost_isophase as fit_almost_isophase,
    mean_first_return_times as mean_first_return_times,
    mrt_isophase as mrt_isophase,
    noisy_stuart_landau as noisy_stuart_landau,
    paper_sections as paper_sections,
    phase_diffusion as phase_diffusion,
    phase_locking as phase_locking,
    protophase as protophase,
    return_times as return_times,
    section_phase as section_phase,
    sample_paths_diffrax as sample_paths_diffrax,
    simulate_sde as simulate_sde,
)
from ._prc import (
    PRC as PRC,
    AbstractCoupling as AbstractCoupling,
    AbstractPerturbation as AbstractPerturbation,
    AbstractPRCMethod as AbstractPRCMethod,
    AdjointPRC as AdjointPRC,
    AmplitudeResponse as AmplitudeResponse,
    AutodiffPRC as AutodiffPRC,
    CoupledPair as CoupledPair,
    DiffusiveCoupling as DiffusiveCoupling,
    DirectPRC as DirectPRC,
    FinitePRC as FinitePRC,
    FunctionCoupling as FunctionCoupling,
    InteractionFunction as InteractionFunction,
    Kick as Kick,
    PhaseLocking as PhaseLocking,
    PRCStatus as PRCStatus,
    Scale as Scale,
    amplitude_response as amplitude_response,
    finite_phase_response as finite_phase_response,
    interaction_function as interaction_function,
    pair_phase_difference as pair_phase_difference,
    phase_response as phase_response,
)
from ._nonsmooth import (
    BeltFriction as BeltFriction,
    HybridCycle as HybridCycle,
    HybridPhase as HybridPhase,
    HybridRun as HybridRun,
    HybridStatus as HybridStatus,
    PaperReference as PaperReference,
    hybrid_period as hybrid_period,
    period_from_crossings as period_from_crossings,
    hybrid_simulate as hybrid_simulate,
    saltation_matrix as saltation_matrix,
    EtaResponse as EtaResponse,
    eta_response as eta_response,
)
from ._forced import (
    AbstractForcedOscillator as AbstractForcedOscillator,
    ForcedPeriodicOrbit as ForcedPeriodicOrbit,
    ResetResponse as ResetResponse,
    SoftImpactOscillator as SoftImpactOscillator,
    find_periodic_orbit as find_periodic_orbit,
    reset_response as reset_response,
    response_phase as response_phase,
    stroboscopic_map as stroboscopic_map,
)
from ._sweep import CycleSweep as CycleSweep, cycle_grid as cycle_grid, cycle_sweep as cycle_sweep


#: The type aliases of jaxphase's signatures, once re-exported here (jaxtyping's own names and
#: jaxphase's shorthands of them): deprecated, see `__getattr__`.
_TYPE_ALIASES = ("Array", "ArrayLike", "Float", "Int", "Scalar", "ScalarLike", "State", "States")
_TYPE_ALIASES += ("Phase",)


def __getattr__(name):
    # `jp.plot` without importing matplotlib at `import jaxphase` time.
    if name == "plot":
        import importlib

        return importlib.import_module(".plot", __name__)
    # The deprecated names (one release; docs/api.md): served here, not in dir(jaxphase).
    from ._deprecated import DEPRECATED

    if name in DEPRECATED:
        return DEPRECATED[name]
    if name in _TYPE_ALIASES:
        import warnings

        from . import _custom_types

        warnings.warn(
            f"jp.{name} is deprecated and will be removed in the next release: import the "
            "annotation types from jaxtyping (Array, ArrayLike, Float, Int; jaxphase's "
            "shorthands are spelled out in jaxphase/_custom_types.py)",
            DeprecationWarning,
            stacklevel=2,
        )
        return getattr(_custom_types, name)
    raise AttributeError(f"module 'jaxphase' has no attribute {name!r}")
