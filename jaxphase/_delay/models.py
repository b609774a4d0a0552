"""`DelayODEOscillator`: a delay model from plain functions."""

from __future__ import annotations

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PyTree

from .._models.base import check_param, param
from .base import AbstractDelayOscillator


class DelayODEOscillator(AbstractDelayOscillator):
    """A delay model from plain functions, without subclassing (as `ODEOscillator`).

    Arguments:
        vector_field: ``f(t, y, y_lagged, params) -> dy/dt`` with ``y_lagged[i] = y(t -
            tau_i)`` of shape ``(d, n)``.
        delays: ``delays(params) -> (d,)`` (a callable), or a sequence of numbers; each 0 or
            positive, at most ``max_delay``.
        params: any pytree (converted leaf by leaf to float arrays: sweeps do not recompile).
        y0: the state at ``t0``; its length fixes ``n`` (>= 1).
        history: ``history(t, y0, params) -> (n,)``, the state for ``t < t0`` (default: the
            constant ``y0``).
        max_delay: the longest delay the buffer holds (default: the largest delay).
        step: the step of the method of steps (default: from the delays and the field's rate).
        period_hint: a rough period (default: 4 times the largest delay, or 2 pi).
        names: state names (default ``x0, x1, ...``).

    Example:
        >>> model = jp.DelayODEOscillator(
        ...     lambda t, y, yl, p: p["a"] * y * (1 - yl[0]), [1.0], {"a": 2.0}, y0=[0.5]
        ... )
        >>> jp.find_limit_cycle(model).period   # Hutchinson's equation, a tau = 2
    """

    fn: Callable = eqx.field(static=True)
    delays_fn: Callable = eqx.field(static=True)
    history_fn: Callable | None = eqx.field(static=True)
    params: PyTree
    y0: Float[Array, " n"]
    hint: Float[Array, ""]
    names: tuple[str, ...] = eqx.field(static=True)
    bound: float = eqx.field(static=True)
    step: float | None = eqx.field(static=True)

    def __init__(
        self,
        vector_field,
        delays,
        params=None,
        *,
        y0,
        history=None,
        max_delay=None,
        step=None,
        period_hint=None,
        names=None,
    ):
        if not callable(vector_field):
            raise ValueError(f"vector_field must be callable, got {vector_field!r}")
        if history is not None and not callable(history):
            raise ValueError(f"history must be callable or None, got {history!r}")
        if not callable(delays):
            values = tuple(float(d) for d in np.ravel(np.asarray(delays, dtype=float)))
            delays_fn = _Constant(values)
        else:
            delays_fn = delays
        self.fn, self.delays_fn, self.history_fn = vector_field, delays_fn, history
        self.params = jax.tree_util.tree_map(param, params)
        y0 = param(y0)
        if y0.ndim != 1 or y0.shape[0] < 1:
            raise ValueError(f"y0 must be a 1-D state with at least 1 component, got {y0.shape}")
        check_param("y0", y0, lambda v: True, "finite")
        self.y0 = y0
        taus = jnp.asarray(self.delays_fn(self.params), dtype=float)
        if taus.ndim != 1 or taus.shape[0] < 1:
            raise ValueError(
                f"delays must give a 1-D array of at least one delay, got {taus.shape}"
            )
        check_param("delays", taus, lambda v: v >= 0, ">= 0")
        if max_delay is None:
            max_delay = float(np.max(np.asarray(taus)))
        check_param(
            "max_delay", max_delay, lambda v: v >= np.max(np.asarray(taus)), ">= every delay"
        )
        self.bound = float(max_delay)
        if step is not None:
            check_param("step", step, lambda v: v > 0, "> 0")
            pos = np.asarray(taus)[np.asarray(taus) > 0]
            if pos.size and float(step) > pos.min():
                raise ValueError(f"step must be at most the shortest delay {pos.min()}, got {step}")
            step = float(step)
        self.step = step
        if period_hint is None:
            period_hint = 4 * float(np.max(np.asarray(taus))) or 2 * np.pi
        check_param("period_hint", period_hint, lambda v: v > 0, "> 0")
        self.hint = param(period_hint)
        names = tuple(names) if names is not None else tuple(f"x{i}" for i in range(y0.shape[0]))
        if len(names) != y0.shape[0]:
            raise ValueError(f"names has {len(names)} entries but y0 has {y0.shape[0]} components")
        self.names = names
        lag = jnp.broadcast_to(self.y0, (taus.shape[0],) + self.y0.shape)
        checks = [
            (
                "vector_field(t, y, y_lagged, params)",
                lambda: vector_field(0.0, self.y0, lag, self.params),
            )
        ]
        if history is not None:
            checks.append(("history(t, y0, params)", lambda: history(-1.0, self.y0, self.params)))
        for what, call in checks:
            out = jax.eval_shape(call)
            if getattr(out, "shape", None) != y0.shape:
                raise ValueError(
                    f"{what} must return an array of shape {y0.shape}, "
                    f"got {getattr(out, 'shape', type(out))}"
                )

    @property
    def state_names(self) -> tuple[str, ...]:  # type: ignore[override]
        return self.names

    @property
    def delay_step(self):  # type: ignore[override]
        return self.step

    @property
    def max_delay(self) -> float:  # type: ignore[override]
        return self.bound

    def delays(self):
        return jnp.asarray(self.delays_fn(self.params), dtype=float)

    def delay_field(self, t, y, y_lagged, args=None):
        return jnp.asarray(self.fn(t, y, y_lagged, self.params), dtype=y.dtype)

    def history(self, t, y0):
        if self.history_fn is None:
            return y0
        return jnp.asarray(self.history_fn(t, y0, self.params), dtype=y0.dtype)

    @property
    def default_y0(self):
        return self.y0

    @property
    def period_hint(self):
        return self.hint

    def parameters(self):
        return {"params": self.params}


class _Constant:
    """Fixed delays (hashable: a static field)."""

    def __init__(self, values):
        self.values = values

    def __call__(self, params):
        return jnp.asarray(self.values, dtype=float)

    def __eq__(self, other):
        return isinstance(other, _Constant) and other.values == self.values

    def __hash__(self):
        return hash(self.values)
