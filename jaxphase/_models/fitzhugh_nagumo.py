from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._host import device_array
from .base import AbstractOscillator, check_param, param


class FitzHughNagumo(AbstractOscillator):
    r"""The FitzHugh–Nagumo neuron model (a slow-fast relaxation oscillator).

    $$\dot v = v - v^3/3 - w + I, \qquad \dot w = \varepsilon (v + a - b w).$$

    State ``y = (v, w)``. With the defaults (``a = 0.7, b = 0.8, eps = 0.08, I = 0.5``) the
    equilibrium is unstable and a relaxation cycle of period 39.4744 exists (measured). Small ``eps``
    makes the isochrons fold tightly near the slow manifolds: a stress test for isochron maps.
    """

    a: Float[Array, ""] = eqx.field(converter=param, default=0.7)
    b: Float[Array, ""] = eqx.field(converter=param, default=0.8)
    eps: Float[Array, ""] = eqx.field(converter=param, default=0.08)
    I: Float[Array, ""] = eqx.field(converter=param, default=0.5)  # noqa: E741
    state_names: ClassVar[tuple[str, ...]] = ("v", "w")
    #: The model is dimensionless (its states and time are pure numbers).
    state_units: ClassVar[tuple[str, ...]] = ("1", "1")
    time_unit: ClassVar[str] = "1"

    def __check_init__(self):
        check_param("eps", self.eps, lambda v: v > 0, "> 0")
        check_param("b", self.b, lambda v: v >= 0, ">= 0")
        check_param("a", self.a, lambda v: True, "finite")
        check_param("I", self.I, lambda v: True, "finite")

    def vector_field(self, t, y, args=None):
        v, w = y[0], y[1]
        return jnp.stack([v - v**3 / 3 - w + self.I, self.eps * (v + self.a - self.b * w)])

    @property
    def default_y0(self):
        return device_array([-1.0, 1.0])

    @property
    def period_hint(self):
        return 3.0 / self.eps
