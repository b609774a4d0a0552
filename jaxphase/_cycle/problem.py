"""Problem set-up: the settings of one shooting problem (`ShootingOptions`), and whether a model
is autonomous (`find_limit_cycle` treats autonomous fields only)."""

from __future__ import annotations

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import PyTree

from .phase_condition import AbstractPhaseCondition


def _tolerance(x):
    """``rtol``/``atol`` as a 0-d float array (traced, not a constant of the program), a
    tracer or an array as it is."""
    if isinstance(x, jax.core.Tracer) or eqx.is_array(x):
        return x
    return np.asarray(x, dtype=jnp.result_type(float))


class ShootingOptions(eqx.Module):
    """The settings of one shooting problem, passed as one argument through the Newton
    shooting, the sampling and the derivative rule (`jaxphase._cycle.shooting`) and the sweep's
    scan: `find_limit_cycle`'s and `cycle_sweep`'s keywords of the same names (``solver`` the
    one in use, never None). Python numbers stay static under ``eqx.filter_jit``, as they were as
    separate arguments; arrays in ``phase_condition`` and ``args`` are traced (and
    differentiated). ``rtol`` and ``atol`` are arrays, inputs of the compiled programs: the
    stiff fallback's looser tolerances and the tighter re-check of a NOT_PERIODIC orbit
    (`find_limit_cycle`) reuse the programs compiled at the first tolerance."""

    phase_condition: AbstractPhaseCondition
    args: PyTree
    solver: dfx.AbstractSolver
    rtol: float = eqx.field(converter=_tolerance)
    atol: float = eqx.field(converter=_tolerance)
    num_points: int
    max_steps: int
    newton_tol: float


def _depends_on_time(model, y, args) -> bool:
    """Whether ``model.vector_field(t, y, args)`` uses ``t``: its jaxpr in ``t`` (abstract
    inputs: nothing is evaluated, under an outer trace too) after dead-code elimination still
    reads ``t``, or tracing fails on an abstract ``t`` (Python control flow on ``t``). A model
    written with ``t`` but not depending on it at its parameter values (``0 * t``, a pulse of
    amplitude 0) is autonomous: `_varies_in_time`."""
    from jax._src.interpreters import partial_eval as pe

    dyn, static = eqx.partition((model, args), eqx.is_array)
    spec = lambda x: jax.ShapeDtypeStruct(jnp.shape(x), jnp.result_type(x))

    def field(t, yy, dyn):
        m, a = eqx.combine(dyn, static)
        return m.vector_field(t, yy, a)

    try:
        closed = jax.make_jaxpr(field)(
            jax.ShapeDtypeStruct((), jnp.result_type(float)),
            spec(y),
            jax.tree_util.tree_map(spec, dyn),
        )
    except jax.errors.ConcretizationTypeError:
        return True
    jaxpr = closed.jaxpr
    _, used = pe.dce_jaxpr(jaxpr, [True] * len(jaxpr.outvars))
    if not used[0]:
        return False
    try:
        hint = float(model.period_hint)
    except Exception:  # traced (under an outer transformation) or not defined
        hint = 1.0
    return _varies_in_time(field, y, dyn, hint if np.isfinite(hint) and hint > 0 else 1.0)


def _varies_in_time(field, y, dyn, hint) -> bool:
    """Whether a field whose jaxpr reads ``t`` gives other values at other times, at these
    parameter values: evaluated at three states and at times from 1e-3 to 1e4 (absolute, and
    relative to the model's period hint). A stimulus switched off by its parameters (XPPAUT's
    ``hhred.ode``: ``I0 + heav(POFF - t) heav(t - PON) IP`` with ``IP = 0``) is autonomous at
    them. A pulse narrower than the sampled times could be missed; a forced orbit found that
    way still fails SUCCESS, which needs the autonomous flow's trivial multiplier 1."""
    y = jnp.asarray(y, float)
    ys = jnp.stack([y, 1.1 * y + 0.05, 0.9 * y - 0.05])
    rel = np.array([0.0, 1e-3, 1e-2, 0.1, 0.37, 1.0, 2.3, 10.0, 100.0, 1e3])
    ts = np.unique(np.concatenate([rel, rel * hint, [0.5, 1.5, 5.0, 50.0, 500.0, 1e4]]))
    try:
        vals = jax.jit(jax.vmap(jax.vmap(field, in_axes=(None, 0, None)), in_axes=(0, None, None)))(
            jnp.asarray(ts, float), ys, dyn
        )
        vals = np.asarray(vals)
    except Exception:  # a field that cannot be evaluated here: keep the structural answer
        return True
    return not np.array_equal(vals, np.broadcast_to(vals[:1], vals.shape), equal_nan=True)
