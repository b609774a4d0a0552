"""The periodic orbit of a map: a cycle of ``k`` iterates, by Newton's method on ``F^k(y) - y``.

A cycle of a map ``y_{n+1} = F(y_n)`` is a point ``y0`` with ``F^k(y0) = y0``, ``k`` its
(minimal) period in iterates. Its multipliers are the eigenvalues of the ``k``-fold Jacobian
``M = DF(y_{k-1}) ... DF(y_0)`` (forward-mode autodiff through the ``k`` iterates: exact to
rounding); it is stable when every one has modulus below 1. A map's cycle has no trivial
multiplier (there is no flow direction along it) and no asymptotic phase.

The search runs on the host around compiled kernels (the iteration, and one Newton step with
its Jacobian): a transient, the period if none is given (the first return of the iterates to
their start), Newton's method, then the verification of SUCCESS (`map_cycle`).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from .._results import AbstractCycle
from .._status import CycleStatus

_TWO_PI = 2 * np.pi
#: Iterates of the transient per unit of the verb's ``transient_periods`` (1000 at its default
#: of 20): a map's transient is counted in iterates, not periods.
TRANSIENT_PER_PERIOD = 50
#: The longest period looked for when none is given.
MAX_PERIOD = 64
#: Scaled distance within which an iterate is taken as a return to the start when the period
#: is looked for (Newton then closes the cycle to rounding). Small, so that a cycle just born
#: in a period doubling (points 1e-4 apart) is not taken for the fixed point beside it.
_DETECT_TOL = 1e-6
#: Scaled closure ``max_i |F^k(y0) - y0|_i / scale_i`` of a SUCCESS (Newton reaches ~1e-15).
CLOSURE_TOL = 1e-9
#: Scaled distance below which an earlier iterate is the start again (a shorter period).
_MINIMAL_TOL = 1e-6
#: Every multiplier must be below ``1 - STABILITY_MARGIN`` in modulus for SUCCESS (the reset
#: kind's margin): a multiplier within it of 1 cannot be told from a bifurcation.
STABILITY_MARGIN = 1e-6
_NEWTON_ITERATIONS = 60


class MapCycle(AbstractCycle):
    """A periodic orbit of a map (`AbstractMap`), from `jaxphase.find_limit_cycle`.

    The fields of every cycle (`AbstractCycle`), read for a map:

    Attributes:
        period: ``k``, the number of iterates (a float array; the map's time unit is one
            iterate, so ``omega = 2 pi / k``).
        y0: the first point of the cycle (where the search converged).
        states: the ``k`` points ``y0, F(y0), ..., F^{k-1}(y0)`` (shape ``(k, n)``).
        velocities, Z: NaN (shape ``(k, n)``): a map has no velocity and no asymptotic phase.
        floquet_multipliers: the multipliers, eigenvalues of ``monodromy``, by decreasing
            modulus (no trivial multiplier 1: a map has no flow direction).
        monodromy: the ``k``-fold Jacobian ``DF^k(y0)``.
        status: a `CycleStatus` (0 = SUCCESS: Newton converged, the orbit closes to
            `CLOSURE_TOL`, ``k`` is its minimal period, every multiplier has modulus below
            ``1 - STABILITY_MARGIN``). UNSTABLE: a multiplier of modulus ``>= 1 - 1e-6`` (the
            numbers are the unstable cycle's); NEWTON_FAILED: no convergence (NaN numbers);
            NOT_PERIODIC: no period up to `MAX_PERIOD` found from ``y0`` (chaos, a long
            period, a slow transient: pass ``period_guess``); SOLVER_FAILED: the iterates went
            non-finite.
        closure_error: ``max_i |F^k(y0) - y0|_i / scale_i`` (``scale_i`` the larger of the
            component's range and its largest modulus on the cycle; where both are 0, the
            largest of the other scales, else 1).
    """

    period: Float[Array, ""]
    y0: Float[Array, " n"]
    states: Float[Array, "k n"]
    velocities: Float[Array, "k n"]
    Z: Float[Array, "k n"]
    floquet_multipliers: Array
    monodromy: Float[Array, "n n"]
    status: Int[Array, ""]
    closure_error: Float[Array, ""]
    status_enum = CycleStatus

    @property
    def multipliers(self) -> Array:
        """The cycle's multipliers (``floquet_multipliers``)."""
        return self.floquet_multipliers

    @property
    def iterates(self) -> Float[Array, "k n"]:
        """The ``k`` points of the cycle (``states``)."""
        return self.states


MAP_MESSAGES = {
    CycleStatus.NEWTON_FAILED: (
        "find_limit_cycle (map): Newton's method on F^k(y) - y = 0 did not converge from y0 "
        "(no cycle of that period nearby, or a multiplier 1 there). Pass another y0 or "
        "period_guess."
    ),
    CycleStatus.NOT_PERIODIC: (
        "find_limit_cycle (map): the iterates from y0 did not return to within 1e-6 of their "
        f"start within {MAX_PERIOD} iterates after the transient (a chaotic or quasi-periodic "
        "orbit, a longer period, or a slow transient): pass period_guess (and y0 near the "
        "cycle), or raise transient_periods."
    ),
    CycleStatus.UNSTABLE: (
        "find_limit_cycle (map): the cycle found is not stable (a multiplier has modulus >= 1, "
        "or within 1e-6 of 1: too close to tell). With throw=False the result carries the "
        "unstable cycle (points and multipliers)."
    ),
    CycleStatus.SOLVER_FAILED: (
        "find_limit_cycle (map): the iterates went non-finite (the map blows up from y0, or "
        "returns NaN there)."
    ),
}


@eqx.filter_jit
def _iterate(model, y, t0, n: int, args):
    """``(n + 1, dim)`` iterates from ``y`` (``y`` first), time ``t0 + k`` at iterate ``k``."""

    def step(c, k):
        y = model.next_state(t0 + k, c, args)
        return y, y

    _, ys = jax.lax.scan(step, y, jnp.arange(n, dtype=y.dtype))
    return jnp.concatenate([y[None], ys])


def _power(model, y, k: int, args):
    """``F^k(y)`` (autonomous: the time is not read)."""
    return jax.lax.fori_loop(0, k, lambda i, z: model.next_state(0.0, z, args), y)


def _value_and_jacobian(model, y, k: int, args):
    """``(F^k(y), DF^k(y))`` in one forward-mode pass."""
    f = lambda z: _power(model, z, k, args)
    return f(y), jax.jacfwd(f)(y)


@eqx.filter_jit
def _newton_step(model, y, k: int, args):
    """``(y_new, residual, monodromy)`` of one Newton step on ``F^k(y) - y``."""
    r, M = _value_and_jacobian(model, y, k, args)
    r = r - y
    dy = jnp.linalg.solve(M - jnp.eye(y.shape[0]), -r)
    return y + dy, r, M


@eqx.filter_jit
def _monodromy(model, y, k: int, args):
    return jax.jacfwd(lambda z: _power(model, z, k, args))(y)


def _scales(points: np.ndarray) -> np.ndarray:
    """Per-component scale of a set of points: the larger of its range and its size (a fixed
    point's range is rounding noise), else the largest scale of the others, else 1."""
    s = np.maximum(np.ptp(points, axis=0), np.max(np.abs(points), axis=0))
    big = np.max(s) if np.all(np.isfinite(s)) and s.size else 0.0
    return np.where(s > 0, s, big) if big > 0 else np.ones_like(s)


def _dist(a, b, s) -> float:
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b)) / s))


def _result(n, k, y0, states, M, status, closure):
    nan = np.full((max(k, 1), n), np.nan)
    mults = np.linalg.eigvals(M) if np.all(np.isfinite(M)) else np.full(n, np.nan + 0j)
    mults = mults[np.argsort(-np.abs(mults), kind="stable")]
    return MapCycle(
        period=jnp.asarray(float(k)),
        y0=jnp.asarray(y0, dtype=float),
        states=jnp.asarray(states, dtype=float),
        velocities=jnp.asarray(nan),
        Z=jnp.asarray(nan),
        floquet_multipliers=jnp.asarray(mults.astype(complex)),
        monodromy=jnp.asarray(M, dtype=float),
        status=jnp.asarray(int(status)),
        closure_error=jnp.asarray(float(closure)),
    )


def _failed(n, code, throw, detail=""):
    if throw:
        raise RuntimeError(MAP_MESSAGES[CycleStatus(code)] + detail)
    nan = np.full(n, np.nan)
    return _result(n, 1, nan, nan[None], np.full((n, n), np.nan), code, np.nan)


def map_cycle(model, *, y0, period_guess, args, transient_periods, newton_tol, throw) -> MapCycle:
    """The cycle of ``model`` (an `AbstractMap`) near ``y0``: see `AbstractMap`."""
    n = model.n
    explicit = y0 is not None and period_guess is not None
    y = np.asarray(model.default_y0 if y0 is None else y0, dtype=float)
    if y.shape != (n,):
        raise ValueError(f"y0 must have shape ({n},) for {type(model).__name__}, got {y.shape}")
    if not np.all(np.isfinite(y)):
        raise ValueError(f"y0 must be finite, got {y.tolist()}")
    k = None
    if period_guess is not None:
        p = float(period_guess)
        if not (np.isfinite(p) and p >= 1 and p == int(p)):
            raise ValueError(
                f"period_guess of a map is its number of iterates, a positive integer; got "
                f"{period_guess!r}"
            )
        k = int(p)
    if not (newton_tol > 0):
        raise ValueError(f"newton_tol must be > 0, got {newton_tol}")
    if transient_periods < 0:
        raise ValueError(f"transient_periods must be >= 0, got {transient_periods}")
    t0 = jnp.asarray(0.0)
    if not explicit:
        m = int(round(TRANSIENT_PER_PERIOD * transient_periods))
        if m > 0:
            ys = np.asarray(_iterate(model, jnp.asarray(y), t0, m, args))
            if not np.all(np.isfinite(ys)):
                return _failed(n, CycleStatus.SOLVER_FAILED, throw)
            y = ys[-1]
    if k is None:
        ys = np.asarray(_iterate(model, jnp.asarray(y), t0, MAX_PERIOD, args))
        if not np.all(np.isfinite(ys)):
            return _failed(n, CycleStatus.SOLVER_FAILED, throw)
        s = _scales(ys)
        d = np.max(np.abs(ys[1:] - ys[0]) / s, axis=1)
        hits = np.nonzero(d <= _DETECT_TOL)[0]
        if hits.size == 0:
            return _failed(n, CycleStatus.NOT_PERIODIC, throw)
        k = int(hits[0]) + 1
    # Newton on G(y) = F^k(y) - y, the step measured in the scale of the orbit.
    yj = jnp.asarray(y)
    converged = False
    for _ in range(_NEWTON_ITERATIONS):
        y_new, _, _ = _newton_step(model, yj, k, args)
        y_new = np.asarray(y_new)
        if not np.all(np.isfinite(y_new)):
            break
        orbit = np.asarray(_iterate(model, jnp.asarray(y_new), t0, k, args))
        s = _scales(orbit)
        step = _dist(y_new, yj, s)
        yj = jnp.asarray(y_new)
        if step <= newton_tol:
            converged = True
            break
    if not converged:
        return _failed(n, CycleStatus.NEWTON_FAILED, throw, f" (period {k})")
    orbit = np.asarray(_iterate(model, yj, t0, k, args))
    s = _scales(orbit)
    # The minimal period: the first iterate back at the start.
    back = [j for j in range(1, k + 1) if _dist(orbit[j], orbit[0], s) <= _MINIMAL_TOL]
    if back and back[0] < k:
        k = back[0]
        orbit = orbit[: k + 1]
        s = _scales(orbit)
    closure = _dist(orbit[k], orbit[0], s)
    M = np.asarray(_monodromy(model, yj, k, args))
    if not (np.isfinite(closure) and closure <= CLOSURE_TOL and np.all(np.isfinite(M))):
        return _failed(n, CycleStatus.NEWTON_FAILED, throw, f" (period {k}, closure {closure:.3g})")
    out = _result(n, k, orbit[0], orbit[:k], M, CycleStatus.SUCCESS, closure)
    if np.max(np.abs(np.asarray(out.floquet_multipliers))) >= 1.0 - STABILITY_MARGIN:
        if throw:
            mu = np.max(np.abs(np.asarray(out.floquet_multipliers)))
            raise RuntimeError(
                MAP_MESSAGES[CycleStatus.UNSTABLE] + f" (period {k}, |multiplier| {mu:.6g})"
            )
        out = eqx.tree_at(lambda c: c.status, out, jnp.asarray(int(CycleStatus.UNSTABLE)))
    return out
