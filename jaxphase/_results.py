"""Abstract bases of the result types: one per concept, whatever the model's kind.

`AbstractCycle` is what `find_limit_cycle` returns for every kind of model (`LimitCycle` for a
smooth or forced model, `HybridCycle` for a hybrid one: the same fields, plus the kind's own);
`AbstractPhaseResult` is what `asymptotic_phase` returns (`AsymptoticPhase`, `HybridPhase`).
Both print their status by name (``status=SUCCESS``, ``status={CONVERGED: 3600}``) rather than
as ``Array(0, dtype=int64)``. A leaf module: it imports only ``_status``.
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax
import numpy as np
from jaxtyping import Array, Float, Int

from ._status import StatusEnum

_TWO_PI = 2 * np.pi


def _short(x) -> str:
    """A field's value in a result's repr: small arrays in full (6 significant digits), big
    ones by shape and dtype (as equinox prints them)."""
    if isinstance(x, jax.core.Tracer):
        return repr(x)
    if isinstance(x, (jax.Array, np.ndarray)):
        a = np.asarray(x)
        if a.size <= 4:
            return (
                np.array2string(a, precision=10, separator=", ") if a.ndim else f"{a.item():.10g}"
            )
        return f"{a.dtype.name}{list(a.shape)}"
    if isinstance(x, eqx.Module):
        return f"{type(x).__name__}(...)"
    return repr(x)


class AbstractResult(eqx.Module):
    """A repr naming the status (the rest as equinox prints it, arrays by shape)."""

    status_enum: ClassVar[type[StatusEnum]]

    def __repr__(self) -> str:
        import dataclasses

        parts = []
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "status":
                parts.append(f"status={self.status_enum.describe(v)}")
            elif v is not None:
                parts.append(f"{f.name}={_short(v)}")
        return f"{type(self).__name__}({', '.join(parts)})"

    @property
    def status_name(self) -> str:
        """The status by name: ``"SUCCESS"`` for a scalar status, the counts per name for an
        array (`StatusEnum.describe`)."""
        return self.status_enum.describe(self.status)

    def summary(self) -> dict[str, int]:
        """Count of entries per status name (`StatusEnum.summary`)."""
        return self.status_enum.summary(self.status)


class AbstractCycle(AbstractResult):
    """A stable periodic orbit sampled on a uniform phase grid (any kind of model).

    Phase ``theta = omega t`` in radians in [0, 2 pi), zero at ``y0``.

    Fields every kind has: ``period`` (model time units), ``y0`` (the state at phase zero),
    ``states`` and ``velocities`` (``(M, n)``, at ``theta = 2 pi j / M``), ``Z`` (the
    infinitesimal PRC at ``theta``, rad per unit state), ``floquet_multipliers``,
    ``monodromy``, ``status`` (a status code, 0 = success), ``closure_error``.
    """

    period: eqx.AbstractVar[Float[Array, ""]]
    y0: eqx.AbstractVar[Float[Array, " n"]]
    states: eqx.AbstractVar[Float[Array, "M n"]]
    velocities: eqx.AbstractVar[Float[Array, "M n"]]
    Z: eqx.AbstractVar[Float[Array, "M n"]]
    floquet_multipliers: eqx.AbstractVar[Array]
    monodromy: eqx.AbstractVar[Float[Array, "n n"]]
    status: eqx.AbstractVar[Int[Array, ""]]
    closure_error: eqx.AbstractVar[Float[Array, ""]]

    @property
    def omega(self) -> Float[Array, ""]:
        return _TWO_PI / self.period

    @property
    def num_points(self) -> int:
        return self.states.shape[0]


class AbstractPhaseResult(AbstractResult):
    """Asymptotic phases of a batch of states (any kind of model): ``phase`` (radians in
    [0, 2 pi), zero at ``cycle.y0``; NaN unless ``status`` is 0) and ``status`` per point."""

    phase: eqx.AbstractVar[Float[Array, " *batch"]]
    status: eqx.AbstractVar[Int[Array, " *batch"]]

    @property
    def converged(self) -> Array:
        """Where the phase is valid (status 0)."""
        return self.status == 0
