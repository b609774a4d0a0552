"""Reset models: `ResetODEOscillator` (plain functions) and `LeakyIntegrateAndFire`."""

from __future__ import annotations

from collections.abc import Callable
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PyTree

from .._models.base import _field_time_scale, check_param, param
from .base import AbstractResetOscillator
from .event import ResetEvent


class ResetODEOscillator(AbstractResetOscillator):
    """A reset model from plain functions, without subclassing (as `ODEOscillator`).

    Arguments:
        vector_field: ``f(t, y, params) -> dy/dt`` between resets (autonomous: ``t`` is passed
            for diffrax's signature, and a field that reads it has no limit cycle of its own).
        event: ``g(y, params) -> scalar``; the reset happens where ``direction * g`` crosses
            zero upwards. For several resets, a tuple ``(g_0, g_1, ...)`` (event.py: the first
            crossing of any fires; phase zero is just after a reset of event 0).
        reset: ``R(y, params) -> y``, the state just after the event (a tuple of the same
            length as ``event`` for several).
        params: any pytree (converted leaf by leaf to float arrays: sweeps do not recompile).
        y0: a state from which the cycle is reached; its length fixes ``n`` (>= 1).
        direction: +1 (default; ``g`` from negative to positive) or -1 (a tuple, one per
            event, or one value for all, for several events).
        period_hint: a rough period (default: the slowest rate of the linearisation at ``y0``,
            as `ODEOscillator`); it sets the search window (1000 hints) for the first event.
        names: state names (default ``x0, x1, ...``).

    Example:
        >>> lif = jp.ResetODEOscillator(
        ...     lambda t, y, p: (-y + p["I"]) / p["tau"],
        ...     lambda y, p: y[0] - 1.0,
        ...     lambda y, p: jnp.zeros_like(y),
        ...     {"I": 1.5, "tau": 2.0},
        ...     y0=[0.0],
        ... )
        >>> jp.find_limit_cycle(lif).period   # tau ln(I / (I - 1)) = 2 ln 3
    """

    fn: Callable = eqx.field(static=True)
    event_fn: Callable | tuple[Callable, ...] = eqx.field(static=True)
    reset_fn: Callable | tuple[Callable, ...] = eqx.field(static=True)
    params: PyTree
    y0: Float[Array, " n"]
    hint: Float[Array, ""]
    names: tuple[str, ...] = eqx.field(static=True)
    direction: int | tuple[int, ...] = eqx.field(static=True)

    def __init__(
        self,
        vector_field,
        event,
        reset,
        params=None,
        *,
        y0,
        direction=1,
        period_hint=None,
        names=None,
    ):
        several = isinstance(event, (tuple, list))
        if several:
            event, reset = tuple(event), reset
            if not isinstance(reset, (tuple, list)) or len(reset) != len(event):
                raise ValueError(
                    f"reset must be a tuple of {len(event)} functions, one per event, got {reset!r}"
                )
            if not event:
                raise ValueError("event is an empty tuple: a reset model needs an event")
            reset = tuple(reset)
            if isinstance(direction, (tuple, list)):
                if len(direction) != len(event):
                    raise ValueError(
                        f"direction has {len(direction)} entries for {len(event)} events"
                    )
                direction = tuple(direction)
            else:
                direction = (direction,) * len(event)
            fns = [("event", e) for e in event] + [("reset", r) for r in reset]
            dirs = direction
        else:
            if isinstance(reset, (tuple, list)) or isinstance(direction, (tuple, list)):
                raise ValueError("reset/direction are tuples but event is one function")
            fns = [("event", event), ("reset", reset)]
            dirs = (direction,)
        for name, fn in [("vector_field", vector_field)] + fns:
            if not callable(fn):
                raise ValueError(f"{name} must be callable, got {fn!r}")
        for d in dirs:
            if d not in (1, -1):
                raise ValueError(f"direction must be +1 or -1, got {d!r}")
        self.fn, self.event_fn, self.reset_fn = vector_field, event, reset
        self.direction = tuple(int(d) for d in direction) if several else int(direction)
        self.params = jax.tree_util.tree_map(param, params)
        y0 = param(y0)
        if y0.ndim != 1 or y0.shape[0] < 1:
            raise ValueError(f"y0 must be a 1-D state with at least 1 component, got {y0.shape}")
        check_param("y0", y0, lambda v: True, "finite")
        self.y0 = y0
        if period_hint is None:
            period_hint = _field_time_scale(vector_field, self.y0, self.params)
        check_param("period_hint", period_hint, lambda v: v > 0, "> 0")
        self.hint = param(period_hint)
        names = tuple(names) if names is not None else tuple(f"x{i}" for i in range(y0.shape[0]))
        if len(names) != y0.shape[0]:
            raise ValueError(f"names has {len(names)} entries but y0 has {y0.shape[0]} components")
        self.names = names
        for what, call, want in (
            [
                (
                    "vector_field(t, y, params)",
                    lambda: vector_field(0.0, self.y0, self.params),
                    y0.shape,
                ),
            ]
            + [
                (f"reset(y, params){tag}", lambda r=r: r(self.y0, self.params), y0.shape)
                for tag, r in _tagged(reset)
            ]
            + [
                (f"event(y, params){tag}", lambda e=e: e(self.y0, self.params), ())
                for tag, e in _tagged(event)
            ]
        ):
            out = jax.eval_shape(call)
            if getattr(out, "shape", None) != want:
                raise ValueError(
                    f"{what} must return an array of shape {want}, "
                    f"got {getattr(out, 'shape', type(out))}"
                )

    @property
    def state_names(self) -> tuple[str, ...]:  # type: ignore[override]
        return self.names

    @property
    def event_direction(self) -> int:  # type: ignore[override]
        return self.direction if isinstance(self.direction, int) else self.direction[0]

    def vector_field(self, t, y, args=None):
        return jnp.asarray(self.fn(t, y, self.params), dtype=y.dtype)

    def event(self, y):
        fn = self.event_fn if callable(self.event_fn) else self.event_fn[0]
        return jnp.asarray(fn(y, self.params), dtype=y.dtype)

    def reset(self, y):
        fn = self.reset_fn if callable(self.reset_fn) else self.reset_fn[0]
        return jnp.asarray(fn(y, self.params), dtype=y.dtype)

    def events(self):
        if callable(self.event_fn):
            return super().events()

        def bind(fn):
            return lambda y: jnp.asarray(fn(y, self.params), dtype=y.dtype)

        return tuple(
            ResetEvent(bind(g), bind(r), d)
            for g, r, d in zip(self.event_fn, self.reset_fn, self.direction)
        )

    @property
    def default_y0(self):
        return self.y0

    @property
    def period_hint(self):
        return self.hint

    def parameters(self):
        return {"params": self.params}


def _tagged(fns):
    if callable(fns):
        return [("", fns)]
    return [(f" (event {i})", f) for i, f in enumerate(fns)]


class LeakyIntegrateAndFire(AbstractResetOscillator):
    r"""The leaky integrate-and-fire neuron: ``tau v' = -v + I``, and ``v -> v_reset`` when
    ``v`` reaches ``v_th`` from below.

    For ``I > v_th`` it fires with period ``T = tau ln((I - v_reset) / (I - v_th))``; with phase
    zero at the reset and ``t`` the time since it, ``v(t) = I - (I - v_reset) e^{-t/tau}`` and
    the infinitesimal PRC is ``Z(t) = omega / v'(t) = omega tau e^{t/tau} / (I - v_reset)``
    (rad per unit voltage). For ``I <= v_th`` ``v`` settles at ``I`` without firing:
    `find_limit_cycle` reports NO_OSCILLATION. Dimensionless (time in units of ``tau``'s).

    Arguments:
        tau: the membrane time constant (> 0).
        I: the input (the voltage ``v`` settles at without a threshold).
        v_th: the threshold (default 1).
        v_reset: the reset value (< ``v_th``; default 0).

    Example:
        >>> model = jp.LeakyIntegrateAndFire(tau=1.0, I=1.5)
        >>> cycle = jp.find_limit_cycle(model)   # period ln 3
        >>> jp.phase_response(model, cycle, num_points=32).Z[:, 0]
    """

    tau: Float[Array, ""] = eqx.field(converter=param, default=1.0)
    I: Float[Array, ""] = eqx.field(converter=param, default=1.5)  # noqa: E741
    v_th: Float[Array, ""] = eqx.field(converter=param, default=1.0)
    v_reset: Float[Array, ""] = eqx.field(converter=param, default=0.0)

    state_names: ClassVar[tuple[str, ...]] = ("v",)

    def __check_init__(self):
        check_param("tau", self.tau, lambda a: a > 0, "> 0")
        check_param("I", self.I, lambda a: True, "finite")
        check_param("v_th", self.v_th, lambda a: True, "finite")
        check_param("v_reset", self.v_reset, lambda a: True, "finite")
        if not any(isinstance(a, jax.core.Tracer) for a in (self.v_th, self.v_reset)):
            if not float(self.v_reset) < float(self.v_th):
                raise ValueError(
                    f"v_reset must be below v_th, got v_reset={float(self.v_reset)}, "
                    f"v_th={float(self.v_th)}"
                )

    def vector_field(self, t, y, args=None):
        return (self.I - y) / self.tau

    def event(self, y):
        return y[0] - self.v_th

    def reset(self, y):
        return jnp.full_like(y, self.v_reset)

    @property
    def default_y0(self):
        return jnp.reshape(self.v_reset, (1,))

    @property
    def period_hint(self):
        # The exact period where it fires; tau (the relaxation time) where it does not.
        fires = self.I > self.v_th
        safe = jnp.where(fires, self.I - self.v_th, 1.0)
        exact = self.tau * jnp.log(jnp.where(fires, (self.I - self.v_reset) / safe, np.e))
        return jnp.where(fires, exact, self.tau)
