"""Noisy trajectories with diffrax's own SDE solvers (the reference for the scan engine)."""

from __future__ import annotations

import math
from typing import ClassVar

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, PRNGKeyArray, PyTree

from .._hostchecks import no_host_checks
from .noise import AbstractNoisyOscillator

_DEFAULT_SOLVER = dfx.SRA1()


def sde_terms(model: AbstractNoisyOscillator, brownian: dfx.AbstractBrownianPath):
    """``MultiTerm(ODETerm(drift), ControlTerm(B, W))``: the model as diffrax terms."""
    if model.additive:
        B = model.diffusion_matrix
        diffusion = dfx.ControlTerm(lambda t, y, args: B, brownian)
    else:  # G(t, y): state-dependent noise (read as Ito: sample_paths_diffrax checks the solver)
        diffusion = dfx.ControlTerm(model.diffusion, brownian)
    return dfx.MultiTerm(dfx.ODETerm(model.drift), diffusion)


class IncrementPath(dfx.AbstractBrownianPath):
    """A Brownian path given by its increments on a uniform grid ``t = k dt`` (and, optionally,
    its space-time Lévy areas), so that diffrax and the scan engine can be driven by the very
    same noise. Only steps aligned with the grid may be asked for."""

    W: Array  # (N, m)
    H: Array  # (N, m)
    dt: float = eqx.field(static=True)
    levy_area: ClassVar[type] = dfx.SpaceTimeLevyArea

    @property
    def t0(self):
        return 0.0

    @property
    def t1(self):
        return self.dt * self.W.shape[0]

    def evaluate(self, t0, t1=None, left=True, use_levy=False):
        i = jnp.clip(jnp.round(t0 / self.dt).astype(jnp.int32), 0, self.W.shape[0] - 1)
        if use_levy:
            return dfx.SpaceTimeLevyArea(dt=t1 - t0, W=self.W[i], H=self.H[i])
        return self.W[i]


def sample_paths_diffrax(
    model: AbstractNoisyOscillator,
    t1: float,
    *,
    key: PRNGKeyArray,
    num_paths: int = 16,
    dt: float = 0.005,
    solver: dfx.AbstractSolver = _DEFAULT_SOLVER,
    num_saves: int = 101,
    y0=None,
    args: PyTree = None,
):
    """``num_paths`` independent trajectories with ``diffrax.diffeqsolve``, ``vmap`` ped over keys
    in one compiled call (fixed step ``dt``; ``UnsafeBrownianPath`` with space-time Lévy area, so
    SRA1/ShARK can be used; ``ForwardMode`` adjoint, which that path requires in diffrax 0.7).

    Returns ``(ts, ys)`` with ``ys`` of shape ``(num_paths, num_saves, n_ext)``. Slower than
    `simulate_sde` (~3x, DIFFRAX-NOTES); it is the independent reference.
    """
    if not isinstance(model, AbstractNoisyOscillator):
        raise ValueError(f"model must be an AbstractNoisyOscillator, got {type(model).__name__}")
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"dt must be a positive float, got {dt}")
    if not model.additive and not isinstance(solver, dfx.AbstractItoSolver):
        raise ValueError(
            f"the noise of {type(model).__name__} depends on the state and is read as Ito: "
            f"pass an Ito solver (solver=diffrax.Euler() or diffrax.ItoMilstein()), got "
            f"{type(solver).__name__}"
        )
    y0 = jnp.asarray(model.default_y0 if y0 is None else y0, dtype=float)
    ts = jnp.linspace(0.0, t1, num_saves)
    keys = jax.random.split(key, num_paths)

    @eqx.filter_jit
    @no_host_checks
    def run(model, keys):
        def one(k):
            k_init, k_bm = jax.random.split(k)
            bm = dfx.UnsafeBrownianPath(
                shape=(model.noise_dim,), key=k_bm, levy_area=dfx.SpaceTimeLevyArea
            )
            sol = dfx.diffeqsolve(
                sde_terms(model, bm),
                solver,
                0.0,
                t1,
                dt,
                model.initial_state(k_init, y0),
                args=args,
                saveat=dfx.SaveAt(ts=ts),
                adjoint=dfx.ForwardMode(),
                max_steps=int(math.ceil(t1 / dt)) + 10,
                throw=False,
            )
            return sol.ys

        return jax.vmap(one)(keys)

    return ts, run(model, keys)
