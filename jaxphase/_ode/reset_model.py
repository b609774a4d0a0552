"""`ODEFileResetOscillator`: an XPPAUT .ode file with a ``global`` event, as a reset model."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from .._reset.models import ResetODEOscillator
from .parser import STIFF_METHODS


class ODEFileResetOscillator(ResetODEOscillator):
    """A reset model read from an XPPAUT .ode file with a ``global`` event (final).

    Made by [`jaxphase.load_ode`][] when the file has a ``global sign {condition} {x=...}``
    line: a `ResetODEOscillator` whose event is the condition (crossed in the direction of
    ``sign``) and whose reset applies the assignments in XPPAUT's order (docs/resets.md);
    several globals make several events, in file order (`num_events`, docs/resets.md, "Several
    resets"). The
    other attributes are those of `ODEFileOscillator` (``source``, ``aux_names``, ``options``,
    ``sets``, ``notes``; ``explicit_time`` is always False: a file whose event or field uses
    ``t`` is refused). One state variable is allowed (``iaf.ode``).

    Example:
        >>> model = jp.load_ode("iaf.ode")            # v' = -v + i, global 1 v-1 {v=-.5}
        >>> jp.find_limit_cycle(model).period         # ln((i + 0.5) / (i - 1))
    """

    source: str = eqx.field(static=True)
    aux_names: tuple[str, ...] = eqx.field(static=True)
    aux_function: object = eqx.field(static=True)
    options: tuple[tuple[str, str], ...] = eqx.field(static=True)
    sets: tuple[str, ...] = eqx.field(static=True)
    notes: tuple[str, ...] = eqx.field(static=True)
    explicit_time: bool = eqx.field(static=True)

    def __init__(
        self,
        fn,
        event,
        reset,
        params,
        *,
        y0,
        direction,
        period_hint,
        names,
        source,
        aux_names=(),
        aux_function=None,
        options=(),
        sets=(),
        notes=(),
    ):
        super().__init__(
            fn,
            event,
            reset,
            params,
            y0=y0,
            direction=direction,
            period_hint=period_hint,
            names=names,
        )
        self.source = source
        self.aux_names = tuple(aux_names)
        self.aux_function = aux_function
        self.options = tuple(options)
        self.sets = tuple(sets)
        self.notes = tuple(notes)
        self.explicit_time = False

    @property
    def xpp_method(self) -> str:
        """XPPAUT's integration method for the file (informational)."""
        return dict(self.options).get("meth", "rungekutta")

    @property
    def stiff(self) -> bool:
        """Whether the file asks XPPAUT for a stiff method (informational here: reset
        segments are integrated with Dopri8)."""
        return self.xpp_method in STIFF_METHODS

    def aux(self, t, y) -> dict:
        """The file's ``aux`` outputs at time ``t`` and state ``y`` (shape ``(..., n)``)."""
        if self.aux_function is None:
            return {}
        return self.aux_function(t, jnp.asarray(y, dtype=float), self.params)

    def parameters(self) -> dict:
        """The file's parameters by name, as floats where concrete."""
        return {
            k: float(v) if not isinstance(v, jax.core.Tracer) else v for k, v in self.params.items()
        }
