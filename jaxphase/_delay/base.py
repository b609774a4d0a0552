"""The delay model kind: ``y'(t) = F(t, y(t), y(t - tau_1), ..., y(t - tau_d))``."""

from __future__ import annotations

from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PyTree

from .._cycle import MaximumOf
from .._models.base import AbstractOscillator
from .._models.options import kind_options
from .cycle import delay_cycle
from .solve import model_step, simulate_delay


class AbstractDelayOscillator(AbstractOscillator):
    """A delay differential equation with constant delays (docs/delays.md).

    ``y'(t) = delay_field(t, y(t), y_lagged, args)`` where ``y_lagged[i] = y(t - delays()[i])``
    (shape ``(d, n)``), and ``y(t) = history(t, y0)`` for ``t < t0`` (default: the constant
    ``y0``, XPPAUT's default history). Integrated by the method of steps (fixed-step RK4 with a
    cubic Hermite interpolant of the stored solution, order 4 where the delays are multiples of
    the step; jaxphase/_delay/steps.py).

    Subclasses define ``delay_field``, ``delays()`` (each ``0`` or positive; they may depend on
    the model's parameters, not on the state or time), ``state_names``, and optionally
    ``history(t, y0)``, ``max_delay`` (the longest delay the buffer holds, a Python float:
    XPPAUT's ``@ delay=``; default the largest of ``delays()`` at construction), ``delay_step``
    (the step, a Python float; default from the delays and `field_rate`), ``default_y0`` and
    ``period_hint``. Any state dimension ``n >= 1`` works (a scalar delay equation oscillates).

    The verbs treat the kind through its kernels:

    - `jaxphase.simulate` -> the method of steps, sampled at the output times;
    - `jaxphase.find_limit_cycle` -> `DelayCycle`: the period from crossings, verified by the
      recurrence of the stored solution over a whole period and by a second run at half the
      step (SUCCESS only where both hold to the tolerance); Floquet multipliers and the PRC are
      NaN (the linearisation of a DDE acts on the history, an infinite-dimensional space);
    - `jaxphase.asymptotic_phase`, `jaxphase.phase_response`, `jaxphase.isochron_map` raise a
      ``ValueError`` (the phase of a DDE is a function of the whole history segment).

    ``vector_field(t, y, args)`` raises: a delay model has no field of the state alone.
    `constant_history_field` is the field on a constant history (the state at an equilibrium,
    XPPAUT's right-hand side at its initial state).

    Example:
        >>> class Hutchinson(jp.AbstractDelayOscillator):
        ...     a: jnp.ndarray = eqx.field(converter=jp.param, default=2.0)
        ...     tau: jnp.ndarray = eqx.field(converter=jp.param, default=1.0)
        ...     state_names = ("x",)
        ...     def delays(self):
        ...         return jnp.stack([self.tau])
        ...     def delay_field(self, t, y, y_lagged, args):
        ...         return self.a * y * (1 - y_lagged[0])
        >>> cycle = jp.find_limit_cycle(Hutchinson())   # period 4.52...
    """

    kind: ClassVar[str] = "delay"
    #: The step of the method of steps (None: `jaxphase._delay.steps.default_step`).
    delay_step: ClassVar[float | None] = None

    def delays(self) -> Float[Array, " d"]:
        """The delays ``tau_i`` (model time units), each 0 or positive."""
        raise NotImplementedError

    def delay_field(
        self, t, y: Float[Array, " n"], y_lagged: Float[Array, "d n"], args: PyTree = None
    ) -> Float[Array, " n"]:
        """``dy/dt`` from the state and the delayed states ``y_lagged[i] = y(t - tau_i)``."""
        raise NotImplementedError

    def history(self, t, y0: Float[Array, " n"]) -> Float[Array, " n"]:
        """The state at ``t < t0`` (default: constant, ``y0``)."""
        return y0

    @property
    def max_delay(self) -> float:
        """The longest delay the history buffer holds (default: the largest delay)."""
        taus = self.delays()
        if isinstance(taus, jax.core.Tracer):
            raise ValueError(
                f"{type(self).__name__}.max_delay must be a number when the delays are traced "
                "(define max_delay on the class)"
            )
        return float(np.max(np.asarray(taus, dtype=float), initial=0.0))

    def vector_field(self, t, y, args=None):
        raise ValueError(
            f"{type(self).__name__} is a delay model: its field needs the history "
            "(delay_field(t, y, y_lagged, args)); use jp.simulate / jp.find_limit_cycle, or "
            "constant_history_field for the field on a constant history"
        )

    def constant_history_field(self, t, y, args=None):
        """The field where the history is constant and equal to ``y`` (every delayed state
        is ``y``): the field at an equilibrium, and XPPAUT's right-hand side at its initial
        state with the default history."""
        taus = jnp.asarray(self.delays())
        lagged = jnp.broadcast_to(y, (taus.shape[0],) + y.shape)
        return self.delay_field(t, y, lagged, args)

    def field_rate(self) -> float:
        """A rate of the field (1 / time unit) at ``default_y0`` on a constant history: the
        largest absolute row sum of the Jacobians in ``y`` and in the delayed states (it sets
        the default step)."""
        y = jnp.asarray(self.default_y0, dtype=float)
        taus = jnp.asarray(self.delays())
        lag = jnp.broadcast_to(y, (taus.shape[0],) + y.shape)
        jy = np.abs(np.asarray(jax.jacfwd(lambda v: self.delay_field(0.0, v, lag, None))(y)))
        jl = np.abs(np.asarray(jax.jacfwd(lambda v: self.delay_field(0.0, y, v, None))(lag)))
        rate = jy.sum(axis=1) + jl.reshape(y.shape[0], -1).sum(axis=1)
        rate = rate[np.isfinite(rate)]
        return float(rate.max()) if rate.size and rate.max() > 0 else 1.0

    # -- the kind's kernels (called by the verbs; see AbstractOscillator) ----------------------

    def _simulate(self, y0s, ts, **options):
        o = kind_options(
            self,
            "simulate",
            options,
            uses=("args", "rtol"),
            ignores=("atol", "max_steps"),  # the method of steps: rtol sets its fixed step
            who=self._who,
            why={"solver": _STEPS},
        )
        if float(ts[-1]) <= float(ts[0]):
            raise ValueError(f"{type(self).__name__} (a delay model) integrates forward only")
        return simulate_delay(self, y0s, ts, o["args"], model_step(self, o["rtol"]))

    def _find_limit_cycle(self, **options):
        o = kind_options(
            self,
            "find_limit_cycle",
            options,
            uses=(
                "y0",
                "period_guess",
                "phase_condition",
                "args",
                "rtol",
                "num_points",
                "max_steps",
                "transient_periods",
                "throw",
            ),
            # the method of steps: rtol sets its step and the cycle's closure (atol and
            # newton_tol pass, e.g. a cycle_sweep's)
            ignores=("atol", "newton_tol"),
            who=self._who,
            why={"solver": _STEPS},
        )
        phase_condition = o.pop("phase_condition")
        if not isinstance(phase_condition, MaximumOf):
            raise ValueError(
                f"phase_condition for {type(self).__name__} (a delay model) must be "
                f"MaximumOf(k), got {phase_condition!r}"
            )
        return delay_cycle(self, component=int(phase_condition.index), tol=o.pop("rtol"), **o)

    @property
    def _who(self) -> str:
        return f"{type(self).__name__} (a delay model)"

    def _asymptotic_phase(self, cycle, y0s, **options):
        raise ValueError(_NO_PHASE.format(type(self).__name__, "asymptotic_phase"))

    def _isochron_map(self, cycle, xs, ys, **options):
        raise ValueError(_NO_PHASE.format(type(self).__name__, "isochron_map"))

    def _phase_response(self, cycle, **options):
        raise ValueError(
            f"phase_response of {type(self).__name__} (a delay model) is not supported: the "
            "PRC of a delay equation needs the adjoint of its linearisation on the history "
            "segment (a method-of-lines discretisation), which jaxphase does not have yet"
        )


_STEPS = "it is integrated by the method of steps (RK4 with a Hermite history)"

_NO_PHASE = (
    "{1} of {0} (a delay model) is not supported: the phase of a delay equation is a function "
    "of its whole history segment, not of a state y; jaxphase has no isochrons for delay models "
    "yet (find_limit_cycle and simulate work)"
)
