from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._host import device_array, is_concrete
from .base import AbstractOscillator, check_param, param


class VanDerPol(AbstractOscillator):
    r"""The Van der Pol oscillator, $\ddot x - \mu (1 - x^2) \dot x + x = 0$ (paper Eq. 3).

    State ``y = (x, v)`` with ``v = dx/dt``; time is dimensionless. For ``mu > 0`` there is a
    unique stable limit cycle (period 6.66328685932313 at ``mu = 1``) around the unstable
    equilibrium at the origin, which is the phaseless set.

    Arguments:
        mu: the damping coefficient, ``> 0``.

    Example:
        >>> cycle = jp.find_limit_cycle(jp.VanDerPol(mu=1.0))
        >>> float(cycle.period)   # 6.66328685932...
    """

    mu: Float[Array, ""] = eqx.field(converter=param, default=1.0)
    state_names: ClassVar[tuple[str, ...]] = ("x", "v")
    #: The model is dimensionless (its states and time are pure numbers).
    state_units: ClassVar[tuple[str, ...]] = ("1", "1")
    time_unit: ClassVar[str] = "1"

    def __check_init__(self):
        check_param("mu", self.mu, lambda v: v > 0, "> 0 for a Van der Pol limit cycle")

    def vector_field(self, t, y, args=None):
        x, v = y[0], y[1]
        return jnp.stack([v, self.mu * (1 - x**2) * v - x])

    @property
    def default_y0(self):
        return device_array([2.0, 0.0])

    @property
    def period_hint(self):
        # (3 - 2 ln 2) mu for large mu, 2 pi for small mu.
        xp = np if is_concrete(self.mu) else jnp  # numpy on the host: no eager XLA ops
        return xp.maximum(2 * np.pi, (3 - 2 * np.log(2)) * xp.asarray(self.mu) + 2.0)
