"""Phase conditions: where phase zero is on a cycle (the extra equation of Newton shooting)."""

from __future__ import annotations

import abc

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float, PyTree

from .._models.base import AbstractOscillator


class AbstractPhaseCondition(eqx.Module):
    """Where phase zero is on a cycle.

    A phase condition is a scalar function ``g(y)`` of the state whose upward zero crossing
    along the cycle marks phase zero. Newton shooting appends ``g(y0) = 0`` to the periodicity
    equations; the transient is scanned for upward crossings of ``g`` to guess period and ``y0``.
    """

    @abc.abstractmethod
    def g(self, model: AbstractOscillator, y: Float[Array, " n"], args: PyTree) -> Float[Array, ""]:
        """The scalar whose upward zero crossing is phase zero."""

    def height(self, model, y, args) -> Float[Array, ""]:
        """Among several crossings per cycle, the one with the largest height is phase zero."""
        return jnp.zeros(())


class MaximumOf(AbstractPhaseCondition):
    """Phase zero at the (largest) maximum of state component ``index`` on the cycle: the default.

    This is the "peak" convention of XPPAUT's PRC tools and of the paper (Sec. 3.1).
    """

    index: int = eqx.field(static=True, default=0)

    def g(self, model, y, args):
        return -model.vector_field(0.0, y, args)[self.index]

    def height(self, model, y, args):
        return y[self.index]


class Section(AbstractPhaseCondition):
    """Phase zero where the cycle crosses the plane ``normal . y = offset`` with ``normal . F > 0``."""

    normal: Float[Array, " n"] = eqx.field(converter=lambda x: jnp.asarray(x, dtype=float))
    offset: Float[Array, ""] = eqx.field(
        converter=lambda x: jnp.asarray(x, dtype=float), default=0.0
    )

    def g(self, model, y, args):
        return jnp.dot(self.normal, y) - self.offset
