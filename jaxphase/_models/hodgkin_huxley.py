from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._host import device_array
from .base import AbstractOscillator, check_param, param


def _vtrap(u):
    """``u / (1 - exp(-u))``, continuous through its removable singularity at ``u = 0``."""
    small = jnp.abs(u) < 1e-6
    safe = jnp.where(small, 1.0, u)
    return jnp.where(small, 1.0 + u / 2, safe / -jnp.expm1(-safe))


class HodgkinHuxley(AbstractOscillator):
    r"""The Hodgkin–Huxley (1952) squid giant axon, in the modern convention (rest near -65 mV).

    $$C \dot V = I - g_{Na} m^3 h (V - E_{Na}) - g_K n^4 (V - E_K) - g_L (V - E_L),$$
    $$\dot x = \alpha_x(V) (1 - x) - \beta_x(V) x, \quad x = m, h, n,$$

    with the rate functions of Hodgkin & Huxley, J. Physiol. 117:500 (1952), shifted so that rest
    is near -65 mV (as in Dayan & Abbott, *Theoretical Neuroscience*, 2001, and Ermentrout &
    Terman, *Mathematical Foundations of Neuroscience*, 2010, Ch. 1):
    ``alpha_m = 0.1 (V + 40) / (1 - exp(-(V + 40) / 10))``, ``beta_m = 4 exp(-(V + 65) / 18)``,
    ``alpha_h = 0.07 exp(-(V + 65) / 20)``, ``beta_h = 1 / (1 + exp(-(V + 35) / 10))``,
    ``alpha_n = 0.01 (V + 55) / (1 - exp(-(V + 55) / 10))``, ``beta_n = 0.125 exp(-(V + 65) / 80)``.

    State ``y = (V, m, h, n)``: V in mV, the gates dimensionless in [0, 1]; time in ms; currents
    in µA/cm², conductances in mS/cm², C in µF/cm². At the default ``I = 10`` µA/cm² the neuron
    fires periodically (period 14.64 ms, measured); repetitive firing starts near I = 6.3 (a
    subcritical Hopf bifurcation, so a stable rest state coexists with the cycle just below).

    Example:
        >>> cycle = jp.find_limit_cycle(jp.HodgkinHuxley())
        >>> float(cycle.period)   # ms
    """

    I: Float[Array, ""] = eqx.field(converter=param, default=10.0)  # noqa: E741
    C: Float[Array, ""] = eqx.field(converter=param, default=1.0)
    gNa: Float[Array, ""] = eqx.field(converter=param, default=120.0)
    gK: Float[Array, ""] = eqx.field(converter=param, default=36.0)
    gL: Float[Array, ""] = eqx.field(converter=param, default=0.3)
    ENa: Float[Array, ""] = eqx.field(converter=param, default=50.0)
    EK: Float[Array, ""] = eqx.field(converter=param, default=-77.0)
    EL: Float[Array, ""] = eqx.field(converter=param, default=-54.387)
    state_names: ClassVar[tuple[str, ...]] = ("V", "m", "h", "n")
    state_units: ClassVar[tuple[str, ...]] = ("mV", "1", "1", "1")
    parameter_units: ClassVar[dict[str, str]] = {
        "I": "µA/cm²",
        "C": "µF/cm²",
        **dict.fromkeys(("gNa", "gK", "gL"), "mS/cm²"),
        **dict.fromkeys(("ENa", "EK", "EL"), "mV"),
    }
    time_unit: ClassVar[str] = "ms"

    def __check_init__(self):
        check_param("C", self.C, lambda v: v > 0, "> 0")
        for name in ("gNa", "gK", "gL"):
            check_param(name, getattr(self, name), lambda v: v >= 0, ">= 0")
        for name in ("I", "ENa", "EK", "EL"):
            check_param(name, getattr(self, name), lambda v: True, "finite")

    def vector_field(self, t, y, args=None):
        V, m, h, n = y[0], y[1], y[2], y[3]
        am = _vtrap((V + 40.0) / 10.0)
        bm = 4.0 * jnp.exp(-(V + 65.0) / 18.0)
        ah = 0.07 * jnp.exp(-(V + 65.0) / 20.0)
        bh = 1.0 / (1.0 + jnp.exp(-(V + 35.0) / 10.0))
        an = 0.1 * _vtrap((V + 55.0) / 10.0)
        bn = 0.125 * jnp.exp(-(V + 65.0) / 80.0)
        current = (
            self.I
            - self.gNa * m**3 * h * (V - self.ENa)
            - self.gK * n**4 * (V - self.EK)
            - self.gL * (V - self.EL)
        )
        return jnp.stack(
            [
                current / self.C,
                am * (1 - m) - bm * m,
                ah * (1 - h) - bh * h,
                an * (1 - n) - bn * n,
            ]
        )

    @property
    def default_y0(self):
        return device_array([-65.0, 0.05, 0.6, 0.32])

    @property
    def period_hint(self):
        return jnp.asarray(15.0)
