"""The oscillator interface."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, PyTree

from .._host import device_array


def param(x: ArrayLike) -> Array:
    """Convert a parameter to a float64 JAX array (a traced leaf, so new values do not recompile)."""
    return device_array(x, float)


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def check_param(name: str, value, condition: Callable[[np.ndarray], Any], requirement: str) -> None:
    """Raise ``ValueError`` naming ``name`` if a concrete ``value`` fails ``condition``.

    Traced values (inside ``jit``/``grad``) cannot be checked before tracing and are skipped; the
    model's runtime checks (``find_limit_cycle``'s status) catch them later.
    """
    if not _is_concrete(value):
        return
    v = np.asarray(value)
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be finite, got {v.tolist()}")
    if not np.all(condition(v)):
        raise ValueError(f"{name} must be {requirement}, got {v.tolist()}")


class AbstractOscillator(eqx.Module):
    """An autonomous ODE ``dy/dt = vector_field(t, y, args)`` with a stable limit cycle.

    Subclasses are final ``eqx.Module`` s whose float parameters are stored as JAX arrays (use
    [`jaxphase.param`][] as the field converter), so that sweeping or differentiating a
    parameter never recompiles. They define:

    - ``vector_field(t, y, args)``: the right-hand side, ``y`` of shape ``(n,)`` (diffrax's
      signature; ``args`` is passed through and is usually ``None``);
    - ``state_names``: a class variable, one name per state component (its length is ``n``);
    - ``default_y0``: a state from which the stable cycle is reached;
    - ``period_hint``: a rough period (it sets transient and window lengths, not results);
    - ``__check_init__``: parameter validation raising ``ValueError`` with the bad value;
    - optionally ``state_units`` (one unit per state, ``"1"`` for dimensionless) and
      ``parameter_units`` (``{name: unit}``), class variables used in axis labels and in
      ``jaxphase models``.

    Example:
        >>> import jax.numpy as jnp, jaxphase as jp
        >>> class Hopf(jp.AbstractOscillator):
        ...     a: jnp.ndarray = eqx.field(converter=jp.param, default=1.0)
        ...     state_names = ("x", "y")
        ...     def vector_field(self, t, y, args):
        ...         x, v = y
        ...         r2 = x**2 + v**2
        ...         return jnp.stack([self.a * x - v - x * r2, x + self.a * v - v * r2])
    """

    state_names: ClassVar[tuple[str, ...]]
    #: Units of the time variable, used in labels.
    time_unit: ClassVar[str] = "time units"
    #: The model's kind: ``"smooth"`` (an autonomous ODE), ``"forced"``
    #: (`AbstractForcedOscillator`), ``"hybrid"`` (events and switching, `BeltFriction` in event
    #: mode), ``"reset"`` (a smooth flow with a reset map, `AbstractResetOscillator`) or
    #: ``"map"`` (a discrete-time system, `AbstractMap`), ``"delay"`` (a delay equation,
    #: `AbstractDelayOscillator`), ``"volterra"`` (`AbstractVolterraOscillator`). What differs between kinds is in the kernel hooks below; the tag is for kernels
    #: checking their input (they cannot import the kind's class, which imports them).
    kind: ClassVar[str] = "smooth"

    def vector_field(self, t, y: Float[Array, " n"], args: PyTree = None) -> Float[Array, " n"]:
        raise NotImplementedError

    @property
    def n(self) -> int:
        """The state dimension."""
        return len(self.state_names)

    @property
    def default_y0(self) -> Float[Array, " n"]:
        return device_array(np.full(self.n, 0.5))

    @property
    def period_hint(self) -> Float[Array, ""]:
        return jnp.asarray(2 * jnp.pi)

    def parameters(self) -> dict[str, Any]:
        """The model's parameters by name (as Python floats where concrete)."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, jax.Array) and _is_concrete(v) and v.ndim == 0:
                v = float(v)
            out[f.name] = v
        return out

    def __call__(self, t, y, args=None):
        return self.vector_field(t, y, args)

    # -- the model kind's kernels ---------------------------------------------------------------
    # One verb per concept for every kind of model (issue 29, docs/api.md): `find_limit_cycle`,
    # `asymptotic_phase`, `isochron_map`, `phase_response`, `simulate`, `cycle_sweep` /
    # `cycle_grid` and `phase_function` first ask the model for its own kernel through these
    # hooks, with the verb's arguments as keywords. ``NotImplemented`` (the default) means "an
    # autonomous smooth ODE": the verb's own shooting / phase kernel runs. A kind that differs
    # (a forced model, a hybrid model with events and resets) overrides them, so the verbs
    # never ask ``isinstance`` of a kind and a new kind is one class. The sweep and the phase
    # function need no hook of their own: a kind with ``_find_limit_cycle`` is swept by
    # continuation over it, one with ``_asymptotic_phase`` gets a phase function through it.

    def _find_limit_cycle(self, **options):
        """The kind's `find_limit_cycle` (``options``: the verb's arguments), or
        ``NotImplemented`` for the smooth shooting."""
        return NotImplemented

    def _asymptotic_phase(self, cycle, y0s, **options):
        """The kind's `asymptotic_phase`, or ``NotImplemented`` for the smooth kernel."""
        return NotImplemented

    def _isochron_map(self, cycle, xs, ys, **options):
        """The kind's `isochron_map` on the grid ``xs`` x ``ys`` (the two axes' points), or
        ``NotImplemented`` for the grid of `asymptotic_phase` calls (which already goes through
        ``_asymptotic_phase``)."""
        return NotImplemented

    def _phase_response(self, cycle, **options):
        """The kind's `phase_response`, or ``NotImplemented`` for the PRC methods."""
        return NotImplemented

    def _cycle_sweep(self, at, values, **options):
        """The kind's `cycle_sweep` / `cycle_grid` along the path ``values`` (``(K, p)``, ``p``
        swept parameters; ``at(value)`` is the model there): the cycles stacked with a leading
        axis ``K``, or ``NotImplemented`` (the default). Then the verb continues over the
        kind's own ``_find_limit_cycle`` where it has one (each value from the last good
        cycle), else (a smooth autonomous ODE) runs its compiled continuation (one
        ``lax.scan`` of warm-started Newton shootings)."""
        return NotImplemented

    def _phase_function(self, cycle, **options):
        """The kind's `phase_function` (an `AbstractPhaseFunction`), or ``NotImplemented``
        (the default). Then the verb asks ``_asymptotic_phase``: where the kind has its own,
        `phase_function` wraps it (`KernelPhaseFunction`: a host callback, traceable under
        ``jit``/``vmap`` of states, not differentiable); where that is ``NotImplemented`` too
        (a smooth autonomous ODE), the smooth kernel with its implicit derivative runs
        (`PhaseFunction`)."""
        return NotImplemented

    def _simulate(self, y0s, ts, **options):
        """The kind's `simulate` (``(ys, ok)`` for the rows of ``y0s`` at ``ts``), or
        ``NotImplemented`` for diffrax on ``vector_field``."""
        return NotImplemented


def _field_time_scale(fn, y0, params) -> float:
    """A rough period of ``fn`` near ``y0`` in its own time unit: ``2 pi / |lambda|`` of the
    slowest eigenvalue of the Jacobian at ``y0`` (eigenvalues are invariant under rescaling
    each state, and scale with 1 / time unit), capped at 1000 times that of the fastest (a
    near-zero rate says nothing about the period; 1000 keeps a relaxation cycle within the first
    guess's window doubling). ``2 pi`` where the Jacobian is zero, not finite or not concrete.
    A fixed default (2 pi time units) was an absolute time: Hodgkin-Huxley in seconds (period
    0.0146) ran a transient of 8600 periods and ended MAX_STEPS."""
    # One compiled program for the Jacobian: evaluated op by op, a user's function cost a dozen
    # small XLA compilations (0.6 s of every process for a 2-D Hopf field).
    jacobian = jax.jit(jax.jacfwd(lambda y, p: jnp.asarray(fn(0.0, y, p))))
    try:
        jac = np.asarray(jacobian(y0, params), dtype=float)
    except (jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError):
        return 2 * np.pi
    n = int(np.size(y0))
    if jac.shape != (n, n):  # a field of the wrong shape: ODEOscillator's check names it
        return 2 * np.pi
    lam = np.abs(np.linalg.eigvals(jac))
    lam = lam[np.isfinite(lam)]
    if lam.size == 0 or lam.max() <= 0:
        return 2 * np.pi
    slow = max(lam[lam > 0].min(), 1e-3 * lam.max())
    return float(2 * np.pi / slow)


class ODEOscillator(AbstractOscillator):
    """Wrap a plain function as an oscillator, without subclassing.

    Arguments:
        fn: ``fn(t, y, params) -> dy/dt`` with ``y`` of shape ``(n,)`` and ``params`` any pytree
            (converted leaf by leaf to float arrays, so it can be swept and differentiated).
        params: the parameters passed to ``fn``.
        y0: a state in the basin of the stable cycle; its length fixes ``n``.
        period_hint: a rough period (default: from the linearization at ``y0``, ``2 pi /
            |lambda|`` of its slowest eigenvalue, at most 1000 times that of its fastest; 2 pi
            where it is zero). It depends on neither the time unit nor the states' units: the
            same model in ms or in s gets the same hint in its own unit.
        names: state names (default ``x0, x1, ...``).

    Example:
        >>> def hopf(t, y, p):
        ...     x, v = y; r2 = x**2 + v**2
        ...     return jnp.stack([x - p["w"] * v - x * r2, p["w"] * x + v - v * r2])
        >>> model = jp.ODEOscillator(hopf, {"w": 2.0}, y0=[0.5, 0.0], period_hint=3.0)
        >>> cycle = jp.find_limit_cycle(model)   # period pi
    """

    fn: Callable = eqx.field(static=True)
    params: PyTree
    y0: Float[Array, " n"]
    hint: Float[Array, ""]
    names: tuple[str, ...] = eqx.field(static=True)
    #: The fewest state components accepted (a subclass whose cycle verbs refuse a 1-D flow
    #: themselves, `ODEFileOscillator`, accepts one).
    _min_states: ClassVar[int] = 2

    def __init__(self, fn, params=None, *, y0, period_hint=None, names=None):
        if not callable(fn):
            raise ValueError(f"fn must be callable, got {fn!r}")
        self.fn = fn
        self.params = jax.tree_util.tree_map(param, params)
        y0 = param(y0)
        if y0.ndim != 1 or y0.shape[0] < self._min_states:
            raise ValueError(
                f"y0 must be a 1-D state with at least {self._min_states} components, got "
                f"shape {y0.shape}"
            )
        check_param("y0", y0, lambda v: True, "finite")
        self.y0 = y0
        if period_hint is None:
            period_hint = _field_time_scale(fn, self.y0, self.params)
        check_param("period_hint", period_hint, lambda v: v > 0, "> 0")
        self.hint = param(period_hint)
        names = tuple(names) if names is not None else tuple(f"x{i}" for i in range(y0.shape[0]))
        if len(names) != y0.shape[0]:
            raise ValueError(f"names has {len(names)} entries but y0 has {y0.shape[0]} components")
        self.names = names
        out = jax.eval_shape(lambda: fn(0.0, self.y0, self.params))
        if getattr(out, "shape", None) != self.y0.shape:
            raise ValueError(
                f"fn(t, y, params) must return an array of shape {self.y0.shape}, "
                f"got {getattr(out, 'shape', type(out))}"
            )

    @property
    def state_names(self) -> tuple[str, ...]:  # type: ignore[override]
        return self.names

    def vector_field(self, t, y, args=None):
        return jnp.asarray(self.fn(t, y, self.params), dtype=y.dtype)

    @property
    def default_y0(self):
        return self.y0

    @property
    def period_hint(self):
        return self.hint

    def parameters(self):
        return {"params": self.params}
