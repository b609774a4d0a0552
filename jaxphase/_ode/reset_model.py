"""`ODEFileResetOscillator`: an XPPAUT .ode file with a ``global`` event, as a reset model."""

from __future__ import annotations

from .._reset.models import ResetODEOscillator
from .file_fields import _ODEFileFields
from .parser import STIFF_METHODS


class ODEFileResetOscillator(_ODEFileFields, ResetODEOscillator):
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
        ResetODEOscillator.__init__(
            self,
            fn,
            event,
            reset,
            params,
            y0=y0,
            direction=direction,
            period_hint=period_hint,
            names=names,
        )
        self._init_file(source, aux_names, aux_function, options, sets, notes, False)

    @property
    def stiff(self) -> bool:
        """Whether the file asks XPPAUT for a stiff method (informational here: reset
        segments are integrated with Dopri8)."""
        return self.xpp_method in STIFF_METHODS
