"""Thin, shared wrappers around ``diffrax.diffeqsolve``."""

from __future__ import annotations

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, PyTree

from ._aot import exported_jit
from ._hostchecks import no_host_checks
from ._models.base import AbstractOscillator


def solve(
    model: AbstractOscillator,
    y0,
    t0,
    t1,
    *,
    args: PyTree = None,
    solver: dfx.AbstractSolver | None = None,
    rtol: float = 1e-10,
    atol: float = 1e-10,
    saveat: dfx.SaveAt | None = None,
    adjoint: dfx.AbstractAdjoint | None = None,
    max_steps: int = 100_000,
    dt0=None,
    throw: bool = False,
) -> dfx.Solution:
    """Integrate one trajectory of ``model`` from ``t0`` to ``t1`` (either direction)."""
    solver = dfx.Dopri8() if solver is None else solver
    return dfx.diffeqsolve(
        dfx.ODETerm(model.vector_field),
        solver,
        t0,
        t1,
        dt0,
        y0,
        args=args,
        saveat=dfx.SaveAt(t1=True) if saveat is None else saveat,
        stepsize_controller=dfx.PIDController(rtol=rtol, atol=atol),
        adjoint=dfx.RecursiveCheckpointAdjoint() if adjoint is None else adjoint,
        max_steps=max_steps,
        throw=throw,
    )


class SimulationResult(eqx.Module):
    """Time histories from [`jaxphase.simulate`][]: ``ts`` (T,), ``ys`` (*batch, T, n)."""

    ts: Float[Array, " T"]
    ys: Float[Array, "*batch T n"]
    ok: Array


def simulate(
    model: AbstractOscillator,
    y0: Float[ArrayLike, "*batch n"],
    t1: float,
    *,
    t0: float = 0.0,
    num_samples: int = 2001,
    args: PyTree = None,
    solver: dfx.AbstractSolver | None = None,
    rtol: float = 1e-10,
    atol: float = 1e-10,
    max_steps: int = 1_000_000,
) -> SimulationResult:
    """Time histories of ``model`` from one or a batch of initial conditions.

    Arguments:
        model: the oscillator.
        y0: initial state(s), shape ``(..., n)``.
        t1: final time (``t0`` to ``t1``, in the model's time units).
        num_samples: number of uniformly spaced output times, including both ends.

    Returns:
        ``SimulationResult`` with ``ts`` of shape ``(num_samples,)`` and ``ys`` of shape
        ``(..., num_samples, n)``; ``ok`` is False where the integrator failed (e.g. max_steps).

    A kind with its own integration runs it (the ``_simulate`` hook, docs/api.md): a reset
    model applies every reset in ``[t0, t1]`` (the state just after a reset at its time;
    ``ok`` False and NaN from a failing segment on, docs/resets.md), the belt in event mode
    goes to `hybrid_simulate`, a delay model to the method of steps, a Volterra model to its
    product-trapezoid scheme. These integrate forward only.

    Example:
        >>> sim = jp.simulate(jp.VanDerPol(), [[0.0, 0.5], [1.0, 0.75]], t1=30.0)
        >>> sim.ys.shape   # (2, 2001, 2)
    """
    y0 = jnp.asarray(y0, dtype=float)
    if y0.ndim == 0 or y0.shape[-1] != model.n:
        raise ValueError(
            f"y0 must have shape (..., {model.n}) for {type(model).__name__}, got {y0.shape}"
        )
    if not np.isfinite(t1) or t1 == t0:
        raise ValueError(f"t1 must be finite and differ from t0 = {t0}, got {t1}")
    if num_samples < 2:
        raise ValueError(f"num_samples must be >= 2, got {num_samples}")
    ts = jnp.linspace(t0, t1, num_samples)
    flat = y0.reshape(-1, model.n)

    # The model kind's own integration (a delay model: the method of steps); NotImplemented
    # for diffrax on the vector field.
    own = model._simulate(
        flat, ts, args=args, solver=solver, rtol=rtol, atol=atol, max_steps=max_steps
    )
    if own is not NotImplemented:
        ys, ok = own
        return SimulationResult(
            ts=ts,
            ys=ys.reshape(*y0.shape[:-1], num_samples, model.n),
            ok=ok.reshape(y0.shape[:-1]),
        )
    ys, ok = _simulate_batch(model, flat, ts, args, solver, rtol, atol, max_steps)
    return SimulationResult(
        ts=ts, ys=ys.reshape(*y0.shape[:-1], num_samples, model.n), ok=ok.reshape(y0.shape[:-1])
    )


# Module-level (not a closure per call), so that it is traced once per configuration and stored
# (jaxphase/_aot.py).
@exported_jit
@no_host_checks
def _simulate_batch(model, flat, ts, args, solver, rtol, atol, max_steps):
    def one(y):
        return solve(
            model,
            y,
            ts[0],
            ts[-1],
            args=args,
            solver=solver,
            rtol=rtol,
            atol=atol,
            saveat=dfx.SaveAt(ts=ts),
            max_steps=max_steps,
        )

    sol = jax.vmap(one)(flat)
    return sol.ys, sol.result == dfx.RESULTS.successful
