from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._host import device_array
from .base import AbstractOscillator, check_param, param


class StuartLandau(AbstractOscillator):
    r"""The Stuart–Landau oscillator $\dot z = (1 + i\omega) z - (1 + i c) |z|^2 z$.

    State ``y = (Re z, Im z)``. The stable cycle is the unit circle, travelled at angular speed
    ``omega - c`` (period ``2 pi / (omega - c)``), with Floquet multiplier ``exp(-2 T)``. It is the
    analytic test case: with phase zero at ``z = 1`` (the maximum of ``Re z``, jaxphase's default)
    the asymptotic phase is ``arg z - c ln|z|`` and the PRC is
    ``Z(phi) = (-sin phi - c cos phi, cos phi - c sin phi)`` (normalised so ``Z . F = omega - c``).
    See ``tests/README.md``.

    Arguments:
        omega: the linear frequency.
        c: the shear (amplitude-dependent frequency); ``omega - c`` must be ``> 0``, so that the
            phase increases counter-clockwise.
    """

    omega: Float[Array, ""] = eqx.field(converter=param, default=1.0)
    c: Float[Array, ""] = eqx.field(converter=param, default=0.0)
    state_names: ClassVar[tuple[str, ...]] = ("Re z", "Im z")
    #: The model is dimensionless (its states and time are pure numbers).
    state_units: ClassVar[tuple[str, ...]] = ("1", "1")
    time_unit: ClassVar[str] = "1"

    def __check_init__(self):
        check_param("c", self.c, lambda v: True, "finite")
        check_param(
            "omega - c",
            self.omega - self.c,
            lambda v: v > 0,
            "> 0 (counter-clockwise rotation on the unit circle)",
        )

    def vector_field(self, t, y, args=None):
        x, v = y[0], y[1]
        r2 = x**2 + v**2
        return jnp.stack(
            [x - self.omega * v - (x - self.c * v) * r2, self.omega * x + v - (v + self.c * x) * r2]
        )

    @property
    def default_y0(self):
        return device_array([0.5, 0.1])

    @property
    def period_hint(self):
        return 2 * jnp.pi / (self.omega - self.c)

    def exact_phase(self, y: Float[Array, "*batch 2"]) -> Float[Array, " *batch"]:
        """The closed-form asymptotic phase ``arg z - c ln|z|`` in [0, 2 pi)."""
        z = y[..., 0] + 1j * y[..., 1]
        return jnp.mod(jnp.angle(z) - self.c * jnp.log(jnp.abs(z)), 2 * jnp.pi)

    def exact_prc(self, theta: Float[Array, " *batch"]) -> Float[Array, "*batch 2"]:
        """The closed-form infinitesimal PRC at cycle phase ``theta``."""
        s, co = jnp.sin(theta), jnp.cos(theta)
        return jnp.stack([-s - self.c * co, co - self.c * s], axis=-1)
