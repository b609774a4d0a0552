"""Parameter sweeps of limit cycles with continuation warm starts."""

from __future__ import annotations

import dataclasses

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int, PyTree

from ._cycle import AbstractPhaseCondition, LimitCycle, MaximumOf, _initial_guess, _shoot
from ._models.base import AbstractOscillator
from ._status import CycleStatus


class CycleSweep(eqx.Module):
    """Limit cycles over a 1-D grid of one parameter (from [`jaxphase.cycle_sweep`][]).

    Attributes:
        name: the swept parameter.
        values: its values, shape ``(K,)``.
        cycles: a `LimitCycle` whose every array has a leading axis ``K`` (``cycles.period`` is
            ``(K,)``, ``cycles.Z`` is ``(K, M, n)``...); index one with ``sweep.cycle(k)``.
        status: `CycleStatus` per value.
    """

    name: str = eqx.field(static=True)
    values: Float[Array, " K"]
    cycles: LimitCycle
    status: Int[Array, " K"]

    @property
    def period(self) -> Float[Array, " K"]:
        return self.cycles.period

    @property
    def floquet_multipliers(self) -> Array:
        return self.cycles.floquet_multipliers

    def cycle(self, k: int) -> LimitCycle:
        return jax.tree_util.tree_map(lambda x: x[k], self.cycles)

    def prc_extrema(self) -> dict[str, Array]:
        """Per value and state component: max and min of the iPRC and the phases where they occur."""
        Z = self.cycles.Z  # (K, M, n)
        m = Z.shape[1]
        th = jnp.arange(m) * (2 * jnp.pi / m)
        return {
            "max": Z.max(1),
            "argmax_phase": th[Z.argmax(1)],
            "min": Z.min(1),
            "argmin_phase": th[Z.argmin(1)],
        }


def _with(model, name, value):
    return eqx.tree_at(lambda m: getattr(m, name), model, jnp.asarray(value, dtype=float))


@eqx.filter_jit
def _sweep(
    model,
    name,
    values,
    y0,
    T_hint,
    phase_condition,
    args,
    solver,
    rtol,
    atol,
    num_points,
    max_steps,
    transient_periods,
    warm_periods,
    newton_tol,
):
    n = model.n

    def step(carry, inputs):
        z, first = carry
        value = inputs
        m = _with(model, name, value)
        # Warm start: a short transient from the neighbour's cycle with its period as the hint
        # re-detects period and phase zero robustly; Newton straight from the neighbour's
        # (y0, T) diverges for relaxation cycles, whose shape moves fast with mu.
        periods = jnp.where(first, transient_periods, warm_periods)
        y_g, T_g, osc = _initial_guess(
            m, z[:n], z[n], phase_condition, args, solver, max_steps, periods
        )
        cyc = _shoot(
            m,
            jnp.concatenate([y_g, T_g[None]]),
            osc,
            phase_condition,
            args,
            solver,
            rtol,
            atol,
            num_points,
            max_steps,
            newton_tol,
        )
        good = cyc.status == CycleStatus.SUCCESS
        z_next = jnp.where(good, jnp.concatenate([cyc.y0, cyc.period[None]]), z)
        return (z_next, first & ~good), cyc

    z0 = jnp.concatenate([y0, T_hint[None]])
    _, cycles = jax.lax.scan(step, (z0, jnp.array(True)), values)
    return cycles


def cycle_sweep(
    model: AbstractOscillator,
    name: str,
    values: Float[ArrayLike, " K"],
    *,
    y0: Float[ArrayLike, " n"] | None = None,
    period_guess: float | None = None,
    phase_condition: AbstractPhaseCondition = MaximumOf(0),
    args: PyTree = None,
    solver: dfx.AbstractSolver = dfx.Dopri8(),
    rtol: float = 1e-10,
    atol: float = 1e-10,
    num_points: int = 1024,
    max_steps: int = 200_000,
    transient_periods: float = 20.0,
    warm_periods: float = 2.0,
    newton_tol: float = 1e-9,
) -> CycleSweep:
    """Limit cycles of ``model`` for every value of parameter ``name``, in one compiled call.

    Numerical continuation: the first value is found as by [`jaxphase.find_limit_cycle`][]
    (``transient_periods`` of transient, then Newton shooting); each following value starts
    from its neighbour's cycle: ``warm_periods`` of transient from the neighbour's ``y0`` with its
    period as the hint, then Newton, all inside one ``lax.scan``. Order ``values`` so that neighbours are close
    (e.g. a geometric grid for Van der Pol's mu in [0.1, 10]). A value where Newton fails gets
    its status and the next one restarts from the last good cycle.

    Returns:
        A `CycleSweep` (periods, Floquet multipliers, iPRCs with a leading axis per value).

    Example:
        >>> sw = jp.cycle_sweep(jp.VanDerPol(), "mu", np.geomspace(0.1, 10, 40))
        >>> sw.period, sw.floquet_multipliers[:, 1], sw.prc_extrema()["max"][:, 1]
    """
    field_names = {f.name for f in dataclasses.fields(model)}
    if name not in field_names or getattr(getattr(model, name), "ndim", None) != 0:
        scal = sorted(f for f in field_names if getattr(getattr(model, f), "ndim", None) == 0)
        raise ValueError(f"{type(model).__name__} has no scalar parameter {name!r}; it has {scal}")
    values = np.asarray(values, dtype=float)
    if values.ndim != 1 or values.size == 0 or not np.all(np.isfinite(values)):
        raise ValueError(
            f"values must be a non-empty 1-D array of finite numbers, got shape {values.shape}"
        )
    # Validate every value before tracing (each model's __check_init__ names a bad one).
    for v in values:
        type(model)(**{**{f: getattr(model, f) for f in field_names}, name: float(v)})
    y0 = model.default_y0 if y0 is None else jnp.asarray(y0, dtype=float)
    T_hint = jnp.asarray(
        _with(model, name, values[0]).period_hint if period_guess is None else period_guess,
        dtype=float,
    )
    cycles = _sweep(
        model,
        name,
        jnp.asarray(values),
        y0,
        T_hint,
        phase_condition,
        args,
        solver,
        rtol,
        atol,
        num_points,
        max_steps,
        jnp.asarray(transient_periods, dtype=float),
        jnp.asarray(warm_periods, dtype=float),
        newton_tol,
    )
    return CycleSweep(name=name, values=jnp.asarray(values), cycles=cycles, status=cycles.status)
