"""The interface of harmonically forced (non-autonomous) oscillators."""

from __future__ import annotations

from typing import ClassVar

import diffrax as dfx
import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float, Int, PyTree

from .._interp import TWO_PI
from .._models.base import AbstractOscillator
from .orbit import find_limit_cycle_forced, find_periodic_orbit
from .phase import forced_phase


class AbstractForcedOscillator(AbstractOscillator):
    r"""A forced oscillator ``dy/dt = f(t, y)`` whose right-hand side is ``2 pi / Omega``-periodic in t.

    Conventions (used by every forced-model function of jaxphase):

    - The forcing has angular frequency ``forcing_frequency`` (``Omega``, rad per time unit) and
      period ``forcing_period = 2 pi / Omega``; its phase at time ``t`` is ``Omega t mod 2 pi``
      (phase zero at ``t = 0``, and at every ``t = k T_f``).
    - The stroboscopic (Poincaré) map samples the state at ``t = t0 + k T_f``; a response of period
      ``m T_f`` (an ``m``-periodic point of that map) is found by Newton's method on ``P^m(y) = y``.
    - The phase of the response is measured relative to the forcing: ``theta = omega_r (t - t0)
      mod 2 pi`` along the periodic response of period ``T = m T_f`` (``omega_r = 2 pi / T``).

    Piecewise-smooth models (impact, friction) override ``switching_function`` (a scalar ``h(y)``,
    positive in region 1, negative in region 0) and ``region_field`` (the smooth vector field of one
    region, analytic across the boundary). They are then integrated piece by piece, each crossing of
    ``h = 0`` located by a diffrax event with a Newton root find, and the state's sensitivity is
    carried across the crossing by the saltation matrix.

    Subclasses are final and store parameters as JAX arrays (``eqx.field(converter=jp.param)``).
    """

    forcing_frequency: eqx.AbstractVar[Float[Array, ""]]
    kind: ClassVar[str] = "forced"

    # -- the kind's kernels (called by the verbs; see AbstractOscillator) ----------------------

    def _find_limit_cycle(self, *, y0=None, solver=None, phase_condition=None, **options):
        # The periodic response to the forcing (`find_periodic_orbit`'s ``cycle``); phase zero
        # is set by the forcing, so the phase condition does not apply.
        del phase_condition
        solver = dfx.Dopri8() if solver is None else solver
        return find_limit_cycle_forced(self, y0, solver=solver, **options)

    def _asymptotic_phase(self, cycle, y0s, *, phase_tol=None, **options):
        # Phase relative to the forcing; its convergence test is the capture radius (see
        # `forced_phase`), so ``phase_tol`` does not apply. The kind's own options, passed
        # through the verb: ``t0``, ``capture_radius``, ``max_crossings``.
        del phase_tol
        return forced_phase(self, cycle, y0s, **options)

    @property
    def forcing_period(self) -> Float[Array, ""]:
        """``T_f = 2 pi / Omega`` (model time units)."""
        return TWO_PI / self.forcing_frequency

    def forcing_phase(self, t: Float[ArrayLike, " *batch"]) -> Float[Array, " *batch"]:
        """The forcing phase ``Omega t mod 2 pi`` (radians in [0, 2 pi)) at time(s) ``t``."""
        return jnp.mod(self.forcing_frequency * jnp.asarray(t, dtype=float), TWO_PI)

    def switching_function(self, y: Float[Array, " n"]) -> Float[Array, ""] | None:
        """``h(y)``: positive in region 1, negative in region 0. ``None`` for a smooth model."""
        return None

    def region_field(self, t, y: Float[Array, " n"], args: PyTree, region: Int[Array, ""]):
        """The vector field of ``region`` (0 or 1), smooth up to and across ``h = 0``."""
        return self.vector_field(t, y, args)

    @property
    def period_hint(self) -> Float[Array, ""]:
        return self.forcing_period

    def cycle_report(self) -> dict:
        """What ``jaxphase cycle --model ...`` prints for a forced model: the autonomous keys
        (``period``, ``omega``, ``y0``, ``floquet_multipliers`` with the trivial 1 first,
        ``closure_error``) plus ``forcing_period``, ``period_multiple``, ``map_multipliers`` and
        ``switchings_per_period``."""
        orbit = find_periodic_orbit(self)
        cycle = orbit.cycle
        params = {k: v for k, v in self.parameters().items() if isinstance(v, float)}
        return {
            "model": type(self).__name__,
            "parameters": params,
            "period": float(cycle.period),
            "omega": float(cycle.omega),
            "y0": [float(v) for v in cycle.y0],
            "floquet_multipliers": [complex(v) for v in cycle.floquet_multipliers],
            "closure_error": float(cycle.closure_error),
            "forcing_period": float(orbit.forcing_period),
            "period_multiple": orbit.multiple,
            "map_multipliers": [complex(v) for v in orbit.map_multipliers],
            "switchings_per_period": int(orbit.num_crossings),
        }
