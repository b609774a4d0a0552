"""The reset model kind: a smooth flow, an event surface and a reset map."""

from __future__ import annotations

from typing import ClassVar

from jaxtyping import Array, Float

from .._models.base import AbstractOscillator
from .._models.options import kind_options
from .cycle import ResetCycle, reset_cycle
from .event import ResetEvent, check_events
from .multi import multi_cycle
from .phase import reset_phase
from .prc import reset_phase_response
from .simulate import simulate_hook


class AbstractResetOscillator(AbstractOscillator):
    """A model with resets (an integrate-and-fire neuron, an XPPAUT ``global`` event).

    Between events the state follows the smooth, autonomous ``vector_field(t, y, args)``. When
    ``event_direction * event(y)`` crosses zero upwards (``event_direction = +1``: ``g`` goes
    from negative to positive; ``-1``: from positive to negative), the state jumps to
    ``reset(y)``. The event time is located by Newton's method on the solver's dense output
    (diffrax events), to the integration tolerance.

    Subclasses define ``vector_field``, ``event(y) -> scalar``, ``reset(y) -> y`` (same shape),
    ``state_names`` -- or, for several resets, ``events()`` returning a tuple of `ResetEvent`
    (jaxphase/_reset/event.py: the first crossing of any fires; XPPAUT's order where several
    fire at one instant) -- and optionally ``event_direction`` (a class variable, default +1),
    ``default_y0`` and ``period_hint``. Any state dimension ``n >= 1`` works (a 1-D flow with a
    reset oscillates).

    The verbs treat the kind through its kernels (docs/resets.md):

    - `jaxphase.find_limit_cycle` -> `ResetCycle`, **phase zero just after the reset** (the
      post-reset state ``y+``; with several events, just after a reset of event 0, the cycle
      the segments between resets);
    - `jaxphase.asymptotic_phase` -> `AsymptoticPhase`, from the times of a trajectory's resets
      (of event 0's, with several events);
    - `jaxphase.phase_response` -> `PRC`, the adjoint with the reset's saltation matrix
      (``Z . F = omega``, rad per unit state; ``Z`` jumps at the reset);
    - `jaxphase.isochron_map` (2-D and higher, on a plane of two states): the grid of phases.

    Example:
        >>> class LIF(jp.AbstractResetOscillator):
        ...     I: jnp.ndarray = eqx.field(converter=jp.param, default=1.5)
        ...     state_names = ("v",)
        ...     def vector_field(self, t, y, args):
        ...         return -y + self.I
        ...     def event(self, y):
        ...         return y[0] - 1.0           # fires when v crosses 1 upwards
        ...     def reset(self, y):
        ...         return jnp.zeros_like(y)    # v -> 0
        >>> cycle = jp.find_limit_cycle(LIF())  # period ln(I / (I - 1)) = ln 3
    """

    #: +1: the event fires when ``event(y)`` crosses zero from below; -1: from above.
    event_direction: ClassVar[int] = 1
    kind: ClassVar[str] = "reset"

    def event(self, y: Float[Array, " n"]) -> Float[Array, ""]:
        """The event function ``g(y)``; the reset happens where it crosses zero."""
        raise NotImplementedError

    def reset(self, y: Float[Array, " n"]) -> Float[Array, " n"]:
        """The reset map ``R``: the state just after the event, from the state just before."""
        raise NotImplementedError

    def events(self) -> tuple[ResetEvent, ...]:
        """The model's reset events, in order (`ResetEvent` ``(condition, reset, direction)``).

        The default is the one event ``(self.event, self.reset, self.event_direction)``. A model
        with several resets overrides this instead of ``event``/``reset``; the order matters
        where two fire at the same instant (they are applied in this order, as XPPAUT applies
        its ``global`` lines in file order; jaxphase/_reset/event.py) and phase zero is just
        after a reset of event 0.
        """
        return (ResetEvent(self.event, self.reset, self.event_direction),)

    @property
    def num_events(self) -> int:
        """The number of reset events (``len(self.events())``)."""
        return len(self.events())

    # -- the kind's kernels (called by the verbs; see AbstractOscillator) ----------------------

    def _find_limit_cycle(self, **options):
        o = kind_options(
            self,
            "find_limit_cycle",
            options,
            uses=(
                "y0",
                "period_guess",
                "rtol",
                "atol",
                "num_points",
                "max_steps",
                "newton_tol",
                "throw",
            ),
            ignores=("transient_periods",),  # the reset-to-reset map is iterated (cycle.py)
            who=self._who,
            why={
                "phase_condition": "phase zero is the state just after the reset (use "
                "cycle.state(theta) and shift phases by hand to put it elsewhere)",
                **_FIELDS_AND_SOLVER,
            },
        )
        _check_direction(self)
        return (multi_cycle if self.num_events > 1 else reset_cycle)(self, **o)

    def _asymptotic_phase(self, cycle, y0s, **options):
        o = kind_options(
            self,
            "asymptotic_phase",
            options,
            uses=("rtol", "atol", "phase_tol", "max_periods", "max_steps"),
            who=self._who,
            why={
                "escape_radius": "a trajectory that does not reach the event within "
                "max_periods is MAX_TIME",
                "devices": "not supported for reset models yet",
                **_FIELDS_AND_SOLVER,
            },
        )
        _check_direction(self)
        return reset_phase(self, _reset_cycle(self, cycle), y0s, **o)

    def _simulate(self, y0s, ts, **options):
        return simulate_hook(self, y0s, ts, **options)  # every reset applied (simulate.py)

    def _isochron_map(self, cycle, xs, ys, **options):
        # The grid of asymptotic_phase calls, which come back to _asymptotic_phase (and check
        # the phase options there); only gradient is the map's own to refuse.
        kind_options(
            self,
            "isochron_map",
            {"gradient": options.get("gradient", False)},
            who=self._who,
            why={"gradient": "the phase is not differentiated through resets"},
        )
        return NotImplemented

    def _phase_response(self, cycle, **options):
        o = kind_options(
            self,
            "phase_response",
            options,
            uses=("method", "num_points"),
            who=self._who,
            why={"devices": "the PRC is the cycle's own samples", **_FIELDS_AND_SOLVER},
        )
        method = o["method"]
        if method is not None and type(method).__name__ != "AdjointPRC":
            raise ValueError(
                f"phase_response of {type(self).__name__} (a reset model): only the adjoint "
                f"(method=None or AdjointPRC()) is supported, got {type(method).__name__}: the "
                "other methods assume a smooth cycle (use jp.finite_phase_response-style kicks "
                "with jp.asymptotic_phase for a direct check, docs/resets.md)"
            )
        return reset_phase_response(self, _reset_cycle(self, cycle), o["num_points"])

    @property
    def _who(self) -> str:
        return f"{type(self).__name__} (a reset model)"


_FIELDS_AND_SOLVER = {
    "args": "the model's fields are its parameters",
    "solver": "segments are integrated with Dopri8",
}


def _check_direction(model):
    if model.num_events > 1:
        check_events(model)
        return
    if model.event_direction not in (1, -1):
        raise ValueError(
            f"{type(model).__name__}.event_direction must be +1 or -1, got "
            f"{model.event_direction!r}"
        )


def _reset_cycle(model, cycle):
    if not isinstance(cycle, ResetCycle):
        raise ValueError(
            f"{type(model).__name__} needs its reset cycle (jp.find_limit_cycle(model) with "
            f"the same model), got {type(cycle).__name__}"
        )
    if int(cycle.status) != 0:
        raise ValueError(
            f"cycle.status is {cycle.status_name} (not SUCCESS): no stable cycle to phase against"
        )
    return cycle
