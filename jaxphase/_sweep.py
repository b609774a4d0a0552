"""Parameter sweeps of limit cycles with continuation warm starts."""

from __future__ import annotations

import dataclasses
import functools
import inspect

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
            ``sweep.cycle(k)`` or ``sweep.cycle((i, j))``. For another kind of model, the
            kind's cycle type the same way (`ResetCycle`, `HybridCycle`, `MapCycle`,
            `DelayCycle`; a map's ``states`` padded with NaN rows where its period changes).
        status: the cycle type's status code per value (`CycleStatus`; `HybridStatus` for
            the belt in event mode); ``sweep.summary()`` counts them by name.
    """

    name: str | tuple[str, ...] = eqx.field(static=True)
    values: Float[Array, "*grid"]
    cycles: LimitCycle
    status: Int[Array, " *grid"]

    @property
    def period(self) -> Float[Array, " K"]:
        return self.cycles.period

    @property
    def status_name(self) -> str:
        """The statuses by name, counted (the cycle type's status enum)."""
        return type(self.cycles).status_enum.describe(self.status)

    def summary(self) -> dict[str, int]:
        """Count of points per status name."""
        return type(self.cycles).status_enum.summary(self.status)

    @property
    def floquet_multipliers(self) -> Array:
        return self.cycles.floquet_multipliers

    def cycle(self, k: int) -> LimitCycle:
        return jax.tree_util.tree_map(lambda x: x[k], self.cycles)

    def slowest_multiplier(self) -> Float[Array, " *grid"]:
        """Per value: the modulus of the slowest non-trivial multiplier (< 1: stable). A flow's
        cycle (every kind but a map) lists its trivial multiplier 1 first: the largest modulus
        of the others. A map's cycle has none: the largest modulus of all. NaN where there is
        no other (a one-state reset model such as `LeakyIntegrateAndFire`: the trivial 1 only)
        or where the kind does not compute them (`DelayCycle`: NaN)."""
        from ._map.cycle import MapCycle

        mult = jnp.abs(jnp.asarray(self.cycles.floquet_multipliers))
        rest = mult if isinstance(self.cycles, MapCycle) else mult[..., 1:]
        if rest.shape[-1] == 0:
            return jnp.full(mult.shape[:-1], jnp.nan)
        return rest.max(-1)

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
    """The ``params`` dict of an `ODEOscillator` (and so of a loaded .ode file), or of a model
    of another kind built from plain functions the same way (`ResetODEOscillator`,
    `DelayODEOscillator` and their .ode files), else None. A smooth model that is not an
    `ODEOscillator` sweeps its dataclass fields, as before."""
    params = getattr(model, "params", None)
    if not isinstance(params, dict):
        return None
    if isinstance(model, ODEOscillator):
        return params
    fields = {f.name for f in dataclasses.fields(model)}
    if getattr(model, "kind", "smooth") != "smooth" and "params" in fields:
        return params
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
        # XPPAUT names ignore case: a loaded file (ODEFileOscillator, ODEFileResetOscillator...)
        fold = type(model).__name__ == "ODEFileOscillator" or (
            getattr(model, "kind", "smooth") != "smooth"
            and type(model).__name__.startswith("ODEFile")
        )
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

    Every kind of model goes through this call. A kind with its own cycle kernel (a reset,
    hybrid, forced, map or delay model: `find_limit_cycle`'s) is continued on the host instead
    of in one ``lax.scan``: each value from the last SUCCESS cycle (its ``y0`` and period as
    the guess, ``warm_periods`` of transient), a failed one tried once more from the first
    value's start; the result is a `CycleSweep` of the kind's cycles (docs/api.md). ``name``
    is then a scalar field, or a key of ``params`` for `ResetODEOscillator`,
    `DelayODEOscillator` and their .ode files. The settings are passed to the kind's kernel as
    `find_limit_cycle`'s (those that do not apply to it raise there, e.g. ``solver`` for a
    reset model).

    A point that fails carries its own status and NaN numbers (UNSTABLE: the unstable cycle's
    own), never its neighbour's.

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
        >>> jp.cycle_sweep(jp.LeakyIntegrateAndFire(), "I", [1.2, 1.5, 2.0]).period
    """
    values = np.asarray(values, dtype=float)
    if values.ndim != 1 or values.size == 0 or not np.all(np.isfinite(values)):
        raise ValueError(
            f"values must be a non-empty 1-D array of finite numbers, got shape {values.shape}"
        )
    options = dict(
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
    cycles = _continuation(model, (name,), values[:, None], options)
    return CycleSweep(name=name, values=jnp.asarray(values), cycles=cycles, status=cycles.status)


def _sweep_options(caller, kwargs):
    """`cycle_sweep`'s keyword arguments: its defaults updated with ``kwargs`` (a keyword it
    does not take is the ``TypeError`` that a call of ``caller`` with it would raise)."""
    defaults = {
        p.name: p.default
        for p in inspect.signature(cycle_sweep).parameters.values()
        if p.kind is inspect.Parameter.KEYWORD_ONLY
    }
    for key in kwargs:
        if key not in defaults:
            raise TypeError(f"{caller}() got an unexpected keyword argument {key!r}")
    return {**defaults, **kwargs}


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
    cycles = _continuation(model, tuple(names), path, _sweep_options("cycle_grid", kwargs))
    flat = np.array([i * B + j for i, j in order])  # path position -> grid position
    inverse = np.argsort(flat)
    cycles = jax.tree_util.tree_map(lambda x: x[inverse].reshape(A, B, *x.shape[1:]), cycles)
    grid = np.stack(np.meshgrid(va, vb, indexing="ij"), -1)
    return CycleSweep(
        name=tuple(names), values=jnp.asarray(grid), cycles=cycles, status=cycles.status
    )


#: `cycle_sweep`'s keywords for the start and the transients (`_continuation` unpacks them in
#: this order), which `find_limit_cycle`'s one-by-one retries (`_retry_alone`) set themselves.
_START_KEYS = ("y0", "period_guess", "transient_periods", "warm_periods")


def _continuation(model, names, values, options):
    """Cycles along the path ``values`` (K, len(names)) in parameter space; ``options``:
    every keyword argument of `cycle_sweep`."""
    names = _parameter_keys(model, names)
    if _dict_params(model) is None:
        # Validate every value before tracing (each model's __check_init__ names a bad one);
        # an ODEOscillator's params have no declared domain (values are checked finite).
        field_names = {f.name for f in dataclasses.fields(model)}
        for v in values:
            type(model)(
                **{**{f: getattr(model, f) for f in field_names}, **dict(zip(names, map(float, v)))}
            )
    # The model kind's own sweep (AbstractOscillator._cycle_sweep), else a continuation over
    # the kind's own cycle kernel (_find_limit_cycle), else (a smooth autonomous ODE: both
    # NotImplemented) the compiled continuation below. The verb never asks the kind's class.
    at = lambda v: _with(model, names, v)
    own = model._cycle_sweep(at, values, **options)
    if own is NotImplemented:
        own = _kind_continuation(at, values, **options)
    if own is not NotImplemented:
        return own
    # The compiled continuation. The rest of the keywords are find_limit_cycle's, for the
    # one-by-one retries, and (with the solver in use) ShootingOptions' fields.
    y0, period_guess, transient_periods, warm_periods = (options[k] for k in _START_KEYS)
    shooting = {k: v for k, v in options.items() if k not in _START_KEYS}
    solver = shooting["solver"]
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
            ShootingOptions(**{**shooting, "solver": solver}),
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
    return _retry_alone(model, names, values, cycles, shooting)


def _retry_alone(model, names, values, cycles, options):
    """Values where continuation failed are solved again one by one with `find_limit_cycle`
    (its own transient and initial guess, the automatic stiff fallback), from the nearest good
    neighbour's cycle: continuation's 2-period warm start can leave Newton too far from a
    relaxation cycle (Van der Pol at mu = 108 and 149 in a 30-value sweep to 1000).

    The values are retried in order and a retry that succeeds is a good neighbour for the next
    (mu = 1000 then starts from mu = 728's cycle, not from mu = 530's, whose period is half of
    its own). Where the neighbour's start fails too, `find_limit_cycle`'s own start is tried
    (the model's ``default_y0`` and ``period_hint``), as a call for that value alone would."""
    status = np.asarray(cycles.status)
    good = list(np.flatnonzero(status == CycleStatus.SUCCESS))
    bad = np.flatnonzero(status != CycleStatus.SUCCESS)
    if not bad.size or not good:
        return cycles
    leaves, treedef = jax.tree_util.tree_flatten(cycles, is_leaf=lambda x: x is None)
    leaves = [None if x is None else np.array(x) for x in leaves]
    y0s, periods = np.array(cycles.y0), np.array(cycles.period)
    for i in bad:
        j = min(good, key=lambda g: (abs(g - i), g))
        m = _with(model, names, values[i])
        one = find_limit_cycle(
            m, y0s[j], period_guess=float(periods[j]), throw=False, **options
        )  # `find_limit_cycle`'s keywords, as the sweep's
        if int(one.status) != CycleStatus.SUCCESS:
            one = find_limit_cycle(m, throw=False, **options)
        if int(one.status) != CycleStatus.SUCCESS:
            continue
        new = jax.tree_util.tree_leaves(one, is_leaf=lambda x: x is None)
        if len(new) != len(leaves):
            continue
        for a, b in zip(leaves, new):
            if a is not None and b is not None and np.shape(a)[1:] == np.shape(b):
                a[i] = np.asarray(b)
        y0s[i], periods[i] = np.asarray(one.y0), float(one.period)
        good.append(int(i))
    return jax.tree_util.tree_unflatten(
        treedef, [None if x is None else jnp.asarray(x) for x in leaves]
    )


def _kind_continuation(at, values, *, y0, period_guess, transient_periods, warm_periods, **options):
    """Continuation over a model kind's own cycle kernel (``_find_limit_cycle``: a reset,
    hybrid, forced, map or delay model), on the host, one value after the other.

    The first value is found from ``y0`` / ``period_guess`` (``None``: the kind's defaults)
    with ``transient_periods``; each next one from the last SUCCESS cycle (its ``y0`` as the
    guess, its period as ``period_guess``) with ``warm_periods``. A value where that fails is
    tried once more from the first value's start (as `find_limit_cycle` alone would), and keeps
    the retry where it succeeds. A point that fails keeps its own status, and every float of it
    is NaN (an UNSTABLE one keeps the unstable cycle's numbers, as `find_limit_cycle` returns
    them): never a neighbour's. ``NotImplemented`` where the kind has no cycle kernel of its own
    (a smooth autonomous ODE: the compiled continuation runs instead).
    """

    def find(m, y, T, periods):
        return m._find_limit_cycle(
            y0=y, period_guess=T, transient_periods=periods, throw=False, **options
        )

    cycles, last = [], None  # last: (y0, period) of the last SUCCESS
    for k, v in enumerate(values):
        m = at(v)
        if last is None:
            c = find(m, y0, period_guess, transient_periods)
        else:
            c = find(m, *last, warm_periods)
            if c is not NotImplemented and int(c.status) != 0:
                cold = find(m, y0, period_guess, transient_periods)
                if int(cold.status) == 0:
                    c = cold
        if c is NotImplemented:
            if k == 0:
                return NotImplemented
            raise TypeError(
                f"{type(m).__name__}._find_limit_cycle returned NotImplemented at value {k} "
                "only: a kind's cycle kernel must not depend on the parameter values"
            )
        if int(c.status) == 0:
            last = (np.asarray(c.y0), float(c.period))
        cycles.append(c)
    return _stack_cycles(cycles)


def _stack_cycles(cycles):
    """One cycle pytree whose every array has a leading axis over ``cycles`` (the sweep's
    points). A failed point's floats are NaN (its integers and status its own). Arrays whose
    shapes differ between points (a map's ``k`` states, where its period changes along the
    sweep) are padded at the end of each axis with NaN (0 for integers) to the largest."""
    ref = next((c for c in cycles if int(c.status) == 0), cycles[0])
    unstable = getattr(type(ref).status_enum, "UNSTABLE", None)
    treedef = jax.tree_util.tree_structure(ref)
    dtype = np.asarray(ref.status).dtype
    rows = []
    for c in cycles:
        status = int(c.status)
        own = status == 0 or (unstable is not None and status == int(unstable))
        keep_ints = True
        if jax.tree_util.tree_structure(c) != treedef:
            if status == 0:
                raise ValueError(
                    f"the cycles of {type(c).__name__} along the sweep differ in structure "
                    "(their static fields): they cannot be stacked"
                )
            c, own, keep_ints = ref, False, False  # ref's shapes only: its numbers go below
        if not own:
            c = jax.tree_util.tree_map(functools.partial(_blank, keep_ints=keep_ints), c)
        c = eqx.tree_at(lambda c: c.status, c, np.asarray(status, dtype))
        rows.append([np.asarray(x) for x in jax.tree_util.tree_leaves(c)])
    out = []
    for column in zip(*rows):
        ndims = {x.ndim for x in column}
        if len(ndims) != 1:
            raise ValueError("the cycles along the sweep have arrays of different ranks")
        shape = tuple(max(s) for s in zip(*(x.shape for x in column)))
        padded = []
        for x in column:
            if x.shape != shape:
                fill = np.nan if np.issubdtype(x.dtype, np.inexact) else 0
                pad = np.full(shape, fill, x.dtype)
                pad[tuple(slice(0, n) for n in x.shape)] = x
                x = pad
            padded.append(x)
        out.append(jnp.asarray(np.stack(padded)))
    return jax.tree_util.tree_unflatten(treedef, out)


def _blank(x, keep_ints):
    """A failed point's leaf: NaN for floats; integers its own (or 0 where they are not)."""
    x = np.asarray(x)
    if np.issubdtype(x.dtype, np.inexact):
        return np.full(x.shape, np.nan, x.dtype)
    return x if keep_ints else np.zeros(x.shape, x.dtype)
