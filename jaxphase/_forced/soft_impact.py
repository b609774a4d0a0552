"""The harmonically forced soft impact oscillator."""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._host import device_array
from .._models.base import check_param, param
from .base import AbstractForcedOscillator


class SoftImpactOscillator(AbstractForcedOscillator):
    r"""A harmonically forced linear oscillator meeting a stiff spring beyond a gap.

    $$\ddot x + 2\zeta\dot x + x + \beta\,(x - e)\,H(x - e) = a\,\omega^2 \sin(\omega t),$$

    in the non-dimensional form of Ing, Pavlovskaia, Wiercigroch and Banerjee (Phil. Trans. R. Soc.
    A 366, 679-704, 2008; Physica D 239, 312-321, 2010): time is scaled by the natural frequency
    of the free oscillator, ``x`` by a reference length, ``zeta`` is the damping ratio, ``beta`` the
    ratio of the constraint's stiffness to the oscillator's, ``e`` the gap to the constraint,
    ``a`` and ``omega`` the amplitude and frequency of the (base) excitation. State ``y = (x, v)``,
    ``v = dx/dt``. Contact is ``x > e`` (region 1, ``switching_function = x - e``). The contact
    force ``beta (x - e)`` vanishes on the boundary, so the vector field is continuous there (a
    *soft* impact: the saltation matrix is the identity and the flow is C^1, with a jump in the
    second derivative), which is why event location matters for accuracy, not for correctness.

    Defaults: ``zeta = 0.01`` and ``beta = 28`` are the damping and stiffness ratios of the Ing et
    al. rig as we recall them (we could not re-check the papers from this machine); ``e = 1``,
    ``a = 1`` and ``omega = 0.8`` were chosen by us, inside the range of their bifurcation study,
    so that the response is a stable period-1 orbit with one contact per forcing period (max x =
    1.122 > e). Nearby values give period-2, period-3 and non-impacting responses (e.g. ``a =
    0.7`` gives period 2), see ``docs/soft-impact.md``.

    Arguments:
        zeta: damping ratio, ``> 0`` (a stable, phase-locked response needs dissipation).
        beta: stiffness ratio of the constraint, ``>= 0`` (0 is the linear oscillator).
        gap: ``e``, the position of the constraint (any finite value).
        amplitude: ``a >= 0``, so that the forcing amplitude is ``a omega^2``.
        forcing_frequency: ``omega > 0`` (rad per time unit); forcing period ``2 pi / omega``.

    Example:
        >>> model = jp.SoftImpactOscillator()
        >>> cycle = jp.find_limit_cycle(model)        # the periodic response
        >>> float(cycle.period / model.forcing_period)  # period-1: 1.0
    """

    zeta: Float[Array, ""] = eqx.field(converter=param, default=0.01)
    beta: Float[Array, ""] = eqx.field(converter=param, default=28.0)
    gap: Float[Array, ""] = eqx.field(converter=param, default=1.0)
    amplitude: Float[Array, ""] = eqx.field(converter=param, default=1.0)
    forcing_frequency: Float[Array, ""] = eqx.field(converter=param, default=0.8)
    state_names: ClassVar[tuple[str, ...]] = ("x", "v")
    #: The non-dimensional form: states and time are pure numbers.
    state_units: ClassVar[tuple[str, ...]] = ("1", "1")
    time_unit: ClassVar[str] = "1"

    def __check_init__(self):
        check_param(
            "zeta", self.zeta, lambda v: v > 0, "> 0 (a damping ratio; 0 has no stable response)"
        )
        check_param("beta", self.beta, lambda v: v >= 0, ">= 0 (a stiffness ratio)")
        check_param("gap", self.gap, lambda v: True, "finite")
        check_param("amplitude", self.amplitude, lambda v: v >= 0, ">= 0")
        check_param("forcing_frequency", self.forcing_frequency, lambda v: v > 0, "> 0")

    def switching_function(self, y):
        return y[0] - self.gap

    def _field(self, t, y, contact):
        x, v = y[0], y[1]
        w = self.forcing_frequency
        force = self.amplitude * w * w * jnp.sin(w * t)
        spring = jnp.where(contact, self.beta * (x - self.gap), 0.0)
        return jnp.stack([v, force - 2 * self.zeta * v - x - spring])

    def vector_field(self, t, y, args=None):
        return self._field(t, y, y[0] > self.gap)

    def region_field(self, t, y, args, region):
        return self._field(t, y, region == 1)

    @property
    def default_y0(self):
        return device_array(np.zeros(2))
