from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._host import device_array
from .base import AbstractOscillator, check_param, param


class MorrisLecar(AbstractOscillator):
    r"""The Morris–Lecar (1981) barnacle muscle fibre model, in Rinzel & Ermentrout's form.

    $$C \dot V = I - g_L (V - V_L) - g_{Ca} m_\infty(V) (V - V_{Ca}) - g_K w (V - V_K),$$
    $$\dot w = \phi (w_\infty(V) - w) \cosh((V - V_3) / (2 V_4)),$$

    with ``m_inf = (1 + tanh((V - V1) / V2)) / 2`` and ``w_inf = (1 + tanh((V - V3) / V4)) / 2``
    (Rinzel & Ermentrout, in *Methods in Neuronal Modeling*, 2nd ed., 1998, Table 7.1; Ermentrout
    & Terman 2010, Sec. 3.1). State ``y = (V, w)``: V in mV, w dimensionless; time in ms.

    The defaults are the type II (Hopf) set at ``I = 100`` µA/cm² (period 85.29 ms, measured).
    `MorrisLecar.type_I` gives the type I (saddle-node on invariant circle) set, and
    `MorrisLecar.type_II` the type II one, each with its own default current. For the type II set
    at ``I = 90`` a stable focus coexists with the stable cycle (bistability).

    Example:
        >>> cycle = jp.find_limit_cycle(jp.MorrisLecar.type_I())
        >>> float(cycle.period)   # ms
    """

    I: Float[Array, ""] = eqx.field(converter=param, default=100.0)  # noqa: E741
    C: Float[Array, ""] = eqx.field(converter=param, default=20.0)
    gL: Float[Array, ""] = eqx.field(converter=param, default=2.0)
    gCa: Float[Array, ""] = eqx.field(converter=param, default=4.4)
    gK: Float[Array, ""] = eqx.field(converter=param, default=8.0)
    VL: Float[Array, ""] = eqx.field(converter=param, default=-60.0)
    VCa: Float[Array, ""] = eqx.field(converter=param, default=120.0)
    VK: Float[Array, ""] = eqx.field(converter=param, default=-84.0)
    V1: Float[Array, ""] = eqx.field(converter=param, default=-1.2)
    V2: Float[Array, ""] = eqx.field(converter=param, default=18.0)
    V3: Float[Array, ""] = eqx.field(converter=param, default=2.0)
    V4: Float[Array, ""] = eqx.field(converter=param, default=30.0)
    phi: Float[Array, ""] = eqx.field(converter=param, default=0.04)
    #: A rough period (ms): it sets transient and window lengths, not results.
    hint: Float[Array, ""] = eqx.field(converter=param, default=85.0)
    state_names: ClassVar[tuple[str, ...]] = ("V", "w")
    state_units: ClassVar[tuple[str, ...]] = ("mV", "1")
    parameter_units: ClassVar[dict[str, str]] = {
        "I": "µA/cm²",
        "C": "µF/cm²",
        **dict.fromkeys(("gL", "gCa", "gK"), "mS/cm²"),
        **dict.fromkeys(("VL", "VCa", "VK", "V1", "V2", "V3", "V4"), "mV"),
        "phi": "1/ms",
        "hint": "ms",
    }
    time_unit: ClassVar[str] = "ms"

    @classmethod
    def type_I(cls, I: float = 45.0, **kwargs) -> "MorrisLecar":  # noqa: E741
        """Type I excitability (firing onset at a saddle-node on the invariant circle near
        I = 40): gCa = 4, V3 = 12, V4 = 17.4, phi = 1/15; period 99.31 ms at I = 45 (measured)."""
        kw = dict(gCa=4.0, V3=12.0, V4=17.4, phi=1.0 / 15.0, hint=100.0)
        return cls(I=I, **{**kw, **kwargs})

    @classmethod
    def type_II(cls, I: float = 100.0, **kwargs) -> "MorrisLecar":  # noqa: E741
        """Type II excitability (Hopf onset): gCa = 4.4, V3 = 2, V4 = 30, phi = 0.04."""
        kw = dict(gCa=4.4, V3=2.0, V4=30.0, phi=0.04)
        return cls(I=I, **{**kw, **kwargs})

    def __check_init__(self):
        for name in ("C", "V2", "V4", "phi"):
            check_param(name, getattr(self, name), lambda v: v > 0, "> 0")
        for name in ("gL", "gCa", "gK"):
            check_param(name, getattr(self, name), lambda v: v >= 0, ">= 0")

    def vector_field(self, t, y, args=None):
        V, w = y[0], y[1]
        m_inf = 0.5 * (1 + jnp.tanh((V - self.V1) / self.V2))
        w_inf = 0.5 * (1 + jnp.tanh((V - self.V3) / self.V4))
        rate = self.phi * jnp.cosh((V - self.V3) / (2 * self.V4))
        current = (
            self.I
            - self.gL * (V - self.VL)
            - self.gCa * m_inf * (V - self.VCa)
            - self.gK * w * (V - self.VK)
        )
        return jnp.stack([current / self.C, rate * (w_inf - w)])

    @property
    def default_y0(self):
        return device_array([10.0, 0.3])

    @property
    def period_hint(self):
        return self.hint
