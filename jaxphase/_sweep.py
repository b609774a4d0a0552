"""Parameter sweeps of limit cycles with continuation warm starts."""

from __future__ import annotations

import dataclasses

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int, PyTree

from ._aot import exported_jit
from ._cycle.find import find_limit_cycle
from ._cycle.flow import stiff_solver
from ._cycle.guess import _initial_guess
from ._cycle.phase_condition import AbstractPhaseCondition, MaximumOf
from ._cycle.problem import ShootingOptions
from ._cycle.result import LimitCycle
from ._cycle.shooting import _shoot
from ._hostchecks import no_host_checks
from ._models.base import AbstractOscillator, ODEOscillator
from ._status import CycleStatus


class CycleSweep(eqx.Module):
    """Limit cycles over a 1-D grid of one parameter (from [`jaxphase.cycle_sweep`][]) or a
    2-D grid of two (from [`jaxphase.cycle_grid`][]).

    Attributes:
        name: the swept parameter, or the pair of them for a grid.
        values: its values, shape ``(K,)``; for a grid ``(A, B, 2)`` (both parameters at each
            grid point).
        cycles: a `LimitCycle` whose every array has the leading axes ``(K,)`` or ``(A, B)``
            (``cycles.period`` is ``(K,)``, ``cycles.Z`` is ``(K, M, n)``...); index one with
            ``sweep.cycle(k)`` or ``sweep.cycle((i, j))``.
        status: `CycleStatus` per value.
    """

    name: str | tuple[str, ...] = eqx.field(static=True)
    values: Float[Array, "*grid"]
    cycles: LimitCycle
    status: Int[Array, " *grid"]

    @property
    def period(self) -> Float[Array, " K"]:
        return self.cycles.period

    @property
    def floquet_multipliers(self) -> Array:
        return self.cycles.floquet_multipliers

    def cycle(self, k: int) -> LimitCycle:
        return jax.tree_util.tree_map(lambda x: x[k], self.cycles)

    def prc_extrema(self) -> dict[str, Array]:
        """Per value and state component: max and min of the iPRC (rad per unit state) and the
        phases (rad) where they occur."""
        Z = self.cycles.Z  # (*grid, M, n)
        m = Z.shape[-2]
        th = jnp.arange(m) * (2 * jnp.pi / m)
        return {
            "max": Z.max(-2),
            "argmax_phase": th[Z.argmax(-2)],
            "min": Z.min(-2),
            "argmin_phase": th[Z.argmin(-2)],
        }


def _dict_params(model) -> dict | None:
    """The ``params`` dict of an `ODEOscillator` (and so of a loaded .ode file), else None."""
    if isinstance(model, ODEOscillator) and isinstance(model.params, dict):
        return model.params
    return None


def _get(m, key):
    # ("params", k): a key of an ODEOscillator's params dict; otherwise a dataclass field.
    return m.params[key[1]] if isinstance(key, tuple) else getattr(m, key)


def _with(model, names, value):
    """``model`` with parameters ``names`` (from `_parameter_keys`) set to ``value``."""
    value = jnp.asarray(value, dtype=float)
    return eqx.tree_at(
        lambda m: tuple(_get(m, k) for k in names),
        model,
        tuple(value[i] for i in range(len(names))),
    )


def _parameter_keys(model, names):
    """Resolve swept names: scalar dataclass fields of a model class, or for an `ODEOscillator`
    scalar entries of its ``params`` dict (for a loaded .ode file case-insensitively, as XPPAUT).
    ``ValueError`` naming the model's parameters otherwise."""
    params = _dict_params(model)
    if params is not None:
        scal = sorted(k for k, v in params.items() if getattr(v, "ndim", None) == 0)
        fold = type(model).__name__ == "ODEFileOscillator"  # XPPAUT names ignore case
        keys = []
        for name in names:
            key = name.lower() if fold and isinstance(name, str) else name
            if key not in scal:
                raise ValueError(
                    f"{type(model).__name__} has no scalar parameter {name!r} in its params; "
                    f"it has {scal}"
                )
            keys.append(("params", key))
        return tuple(keys)
    field_names = {f.name for f in dataclasses.fields(model)}
    scal = sorted(f for f in field_names if getattr(getattr(model, f), "ndim", None) == 0)
    for name in names:
        if name not in field_names or getattr(getattr(model, name), "ndim", None) != 0:
            raise ValueError(
                f"{type(model).__name__} has no scalar parameter {name!r}; it has {scal}"
            )
    return tuple(names)


@exported_jit
@no_host_checks
def _sweep(
    model,
    names,
    values,
    y0,
    T_hint,
    opts,
    transient_periods,
    warm_periods,
):
    n = model.n

    def step(carry, inputs):
        z, first = carry
        value = inputs
        m = _with(model, names, value)
        # Warm start: a short transient from the neighbour's cycle with its period as the hint
        # re-detects period and phase zero robustly; Newton straight from the neighbour's
        # (y0, T) diverges for relaxation cycles, whose shape moves fast with mu.
        periods = jnp.where(first, transient_periods, warm_periods)
        y_g, T_g, osc, code, _ = _initial_guess(
            m, z[:n], z[n], opts.phase_condition, opts.args, opts.solver, opts.max_steps, periods
        )
        cyc = _shoot(m, jnp.concatenate([y_g, T_g[None]]), osc, opts, code)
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
    solver: dfx.AbstractSolver | None = None,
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

    ``name`` is a scalar field of a model class (``"mu"`` of `VanDerPol`), or for an
    `ODEOscillator` a key of its ``params`` dict; for a file from [`jaxphase.load_ode`][] one of
    the file's parameters, in any case (XPPAUT names ignore case). Anything else is a
    ``ValueError`` listing the model's parameters.

    ``solver=None`` (default) is automatic, as in `find_limit_cycle`: the sweep runs with
    ``diffrax.Dopri8()``; from the first value where it hits ``max_steps`` (or fails), the rest
    is run again with `stiff_solver` (Kvaerno5), continuing from the last good cycle. Van der
    Pol over ``np.geomspace(0.1, 1000, 30)`` finds every cycle this way.

    Returns:
        A `CycleSweep` (periods, Floquet multipliers, iPRCs with a leading axis per value).

    Example:
        >>> sw = jp.cycle_sweep(jp.VanDerPol(), "mu", np.geomspace(0.1, 10, 40))
        >>> sw.period, sw.floquet_multipliers[:, 1], sw.prc_extrema()["max"][:, 1]
        >>> jp.cycle_sweep(jp.load_ode("lecar.ode"), "iapp", np.linspace(0.08, 0.12, 9))
    """
    _smooth_kind(model, "cycle_sweep")
    values = np.asarray(values, dtype=float)
    if values.ndim != 1 or values.size == 0 or not np.all(np.isfinite(values)):
        raise ValueError(
            f"values must be a non-empty 1-D array of finite numbers, got shape {values.shape}"
        )
    cycles = _continuation(
        model,
        (name,),
        values[:, None],
        y0=y0,
        period_guess=period_guess,
        phase_condition=phase_condition,
        args=args,
        solver=solver,
        rtol=rtol,
        atol=atol,
        num_points=num_points,
        max_steps=max_steps,
        transient_periods=transient_periods,
        warm_periods=warm_periods,
        newton_tol=newton_tol,
    )
    return CycleSweep(name=name, values=jnp.asarray(values), cycles=cycles, status=cycles.status)


def cycle_grid(
    model: AbstractOscillator,
    names: tuple[str, str],
    values: tuple[Float[ArrayLike, " A"], Float[ArrayLike, " B"]],
    **kwargs,
) -> CycleSweep:
    """Limit cycles over the 2-D grid ``values[0] x values[1]`` of parameters ``names``, in one
    compiled call.

    The grid is walked as a boustrophedon (row ``i`` of ``values[0]`` left to right, the next
    right to left), so that every cycle is warm-started from a grid neighbour's, exactly as in
    [`jaxphase.cycle_sweep`][] (whose keyword arguments this takes). The results come back on
    the grid: ``sweep.period`` is ``(A, B)``, ``sweep.values[i, j] = (values[0][i],
    values[1][j])``.

    Example:
        >>> sw = jp.cycle_grid(jp.FitzHughNagumo(), ("a", "eps"),
        ...                    (np.linspace(0.5, 0.9, 5), np.geomspace(0.05, 0.2, 6)))
        >>> sw.period.shape, sw.floquet_multipliers.shape     # (5, 6), (5, 6, 2)
    """
    _smooth_kind(model, "cycle_grid")
    if not (isinstance(names, (tuple, list)) and len(names) == 2 and names[0] != names[1]):
        raise ValueError(f"names must be two distinct parameter names, got {names!r}")
    if not (isinstance(values, (tuple, list)) and len(values) == 2):
        raise ValueError("values must be a pair of 1-D arrays, one per parameter")
    va, vb = (np.asarray(v, dtype=float) for v in values)
    for nm, v in zip(names, (va, vb)):
        if v.ndim != 1 or v.size == 0 or not np.all(np.isfinite(v)):
            raise ValueError(f"values for {nm!r} must be a non-empty 1-D array of finite numbers")
    A, B = va.size, vb.size
    order = [(i, j if i % 2 == 0 else B - 1 - j) for i in range(A) for j in range(B)]
    path = np.array([[va[i], vb[j]] for i, j in order])
    cycles = _continuation(model, tuple(names), path, **kwargs)
    flat = np.array([i * B + j for i, j in order])  # path position -> grid position
    inverse = np.argsort(flat)
    cycles = jax.tree_util.tree_map(lambda x: x[inverse].reshape(A, B, *x.shape[1:]), cycles)
    grid = np.stack(np.meshgrid(va, vb, indexing="ij"), -1)
    return CycleSweep(
        name=tuple(names), values=jnp.asarray(grid), cycles=cycles, status=cycles.status
    )


def _smooth_kind(model, verb):
    # The continuation runs the smooth shooting kernels inside one lax.scan; a model with resets,
    # events, a map or forcing has its own cycle kernel (model._find_limit_cycle), which is not
    # traceable into the scan. Without this a LeakyIntegrateAndFire sweep said NO_OSCILLATION
    # (the flow without its reset has none) and the belt raised a TypeError deep inside.
    kind = getattr(model, "kind", None)
    if kind != "smooth":
        raise ValueError(
            f"{verb} continues smooth autonomous cycles only; {type(model).__name__} is of kind "
            f"{kind!r}: call jp.find_limit_cycle once per parameter value instead "
            "(eqx.tree_at(lambda m: m.<name>, model, value))"
        )


def _continuation(
    model,
    names,
    values,
    *,
    y0=None,
    period_guess=None,
    phase_condition=MaximumOf(0),
    args=None,
    solver=None,
    rtol=1e-10,
    atol=1e-10,
    num_points=1024,
    max_steps=200_000,
    transient_periods=20.0,
    warm_periods=2.0,
    newton_tol=1e-9,
):
    """Cycles along the path ``values`` (K, len(names)) in parameter space."""
    names = _parameter_keys(model, names)
    if _dict_params(model) is None:
        # Validate every value before tracing (each model's __check_init__ names a bad one);
        # an ODEOscillator's params have no declared domain (values are checked finite).
        field_names = {f.name for f in dataclasses.fields(model)}
        for v in values:
            type(model)(
                **{**{f: getattr(model, f) for f in field_names}, **dict(zip(names, map(float, v)))}
            )
    y0 = model.default_y0 if y0 is None else jnp.asarray(y0, dtype=float)
    T_hint = jnp.asarray(
        _with(model, names, values[0]).period_hint if period_guess is None else period_guess,
        dtype=float,
    )

    def run(vals, y0, T_hint, transient, solver):
        return _sweep(
            model,
            names,
            jnp.asarray(vals),
            y0,
            T_hint,
            ShootingOptions(
                phase_condition, args, solver, rtol, atol, num_points, max_steps, newton_tol
            ),
            jnp.asarray(transient, dtype=float),
            jnp.asarray(warm_periods, dtype=float),
        )

    cycles = run(values, y0, T_hint, transient_periods, dfx.Dopri8() if solver is None else solver)
    if solver is None:
        status = np.asarray(cycles.status)
        stiff = np.isin(status, [CycleStatus.MAX_STEPS, CycleStatus.SOLVER_FAILED])
        if stiff.any():
            k = int(np.argmax(stiff))
            good = np.flatnonzero(status[:k] == CycleStatus.SUCCESS)
            if good.size:  # continue from the last good explicit cycle
                j = int(good[-1])
                start = (cycles.y0[j], cycles.period[j], warm_periods)
            else:
                start = (y0, T_hint, transient_periods)
            rest = run(values[k:], *start, stiff_solver())
            cycles = jax.tree_util.tree_map(
                lambda a, b: None if a is None else jnp.concatenate([a[:k], b]), cycles, rest
            )
    options = dict(
        phase_condition=phase_condition,
        args=args,
        solver=solver,
        rtol=rtol,
        atol=atol,
        num_points=num_points,
        max_steps=max_steps,
        newton_tol=newton_tol,
    )
    return _retry_alone(model, names, values, cycles, options)


def _retry_alone(model, names, values, cycles, options):
    """Values where continuation failed are solved again one by one with `find_limit_cycle`
    (its own transient and initial guess, the automatic stiff fallback), from the nearest good
    neighbour's cycle: continuation's 2-period warm start can leave Newton too far from a
    relaxation cycle (Van der Pol at mu = 108 and 149 in a 30-value sweep to 1000)."""
    status = np.asarray(cycles.status)
    good = np.flatnonzero(status == CycleStatus.SUCCESS)
    bad = np.flatnonzero(status != CycleStatus.SUCCESS)
    if not bad.size or not good.size:
        return cycles
    leaves, treedef = jax.tree_util.tree_flatten(cycles, is_leaf=lambda x: x is None)
    leaves = [None if x is None else np.array(x) for x in leaves]
    for i in bad:
        j = int(good[np.argmin(np.abs(good - i))])
        one = find_limit_cycle(
            _with(model, names, values[i]),
            np.asarray(cycles.y0[j]),
            period_guess=float(cycles.period[j]),
            throw=False,
            **options,  # `find_limit_cycle`'s keywords, as the sweep's
        )
        if int(one.status) != CycleStatus.SUCCESS:
            continue
        new = jax.tree_util.tree_leaves(one, is_leaf=lambda x: x is None)
        if len(new) != len(leaves):
            continue
        for a, b in zip(leaves, new):
            if a is not None and b is not None and np.shape(a)[1:] == np.shape(b):
                a[i] = np.asarray(b)
    return jax.tree_util.tree_unflatten(
        treedef, [None if x is None else jnp.asarray(x) for x in leaves]
    )
