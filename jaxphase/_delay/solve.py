"""Delay-model trajectories: the kind's `simulate` and the chunks the cycle finder runs."""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import steps


def model_step(model, tol: float | None = None) -> float:
    """The step of the method of steps for ``model`` (static): its ``delay_step`` where set,
    else `steps.default_step` from its delays and field rate at ``tol`` (1e-10 by default)."""
    h = model.delay_step
    if h is not None:
        return float(h)
    return steps.default_step(
        np.asarray(model.delays()), model.field_rate(), 1e-10 if tol is None else tol
    )


def _fns(model, y0, args):
    def field(t, y, lagged):
        return jnp.asarray(model.delay_field(t, y, lagged, args), dtype=y.dtype)

    def history(s):
        return jnp.asarray(model.history(s, y0), dtype=y0.dtype)

    return field, history


@eqx.filter_jit
def _trajectory(model, y0, t0, h, max_delay, num_steps, args):
    """The stored grid ``(ys, fs)`` of ``num_steps + 1`` points from ``t0`` (the last point's
    derivative from one more field evaluation), and whether all is finite."""
    field, history = _fns(model, y0, args)
    taus = model.delays()
    m = steps.ring_size(max_delay, h)
    carry = steps.initial_carry(y0, m, history, taus, t0)
    carry, ys, fs = steps.run(field, history, taus, t0, h, max_delay, carry, num_steps)
    # One more stage-one evaluation for the last point's slope (the end of the last cell).
    _, (y_end, f_end) = steps.make_stepper(field, history, taus, t0, h, m)(carry, None)
    ys = jnp.concatenate([ys, y_end[None]])
    fs = jnp.concatenate([fs, f_end[None]])
    return ys, fs, jnp.all(jnp.isfinite(ys)) & jnp.all(jnp.isfinite(fs))


def simulate_delay(model, y0s, ts, args, h):
    """``(ys, ok)`` at the times ``ts`` (uniform, increasing) from each row of ``y0s``."""
    t0, t1 = float(ts[0]), float(ts[-1])
    num_steps = max(int(math.ceil((t1 - t0) / h * (1 - 1e-12))), 1)
    max_delay = float(model.max_delay)  # static: the ring's size

    def one(y0):
        ys, fs, ok = _trajectory(model, y0, t0, h, max_delay, num_steps, args)
        return steps.sample(t0, h, ys, fs, ts), ok

    return jax.vmap(one)(y0s)


def check_y0(model, y0):
    y0 = jnp.asarray(model.default_y0 if y0 is None else y0, dtype=float)
    if y0.shape != (model.n,):
        raise ValueError(
            f"y0 must have shape ({model.n},) for {type(model).__name__}, got {y0.shape}"
        )
    if not np.all(np.isfinite(np.asarray(y0))):
        raise ValueError(f"y0 must be finite, got {np.asarray(y0).tolist()}")
    return y0


@eqx.filter_jit
def _start(model, y0, t0, h, max_delay, args):
    _, history = _fns(model, y0, args)
    m = steps.ring_size(max_delay, h)
    return steps.initial_carry(y0, m, history, model.delays(), t0)


@eqx.filter_jit
def _chunk(model, y0, carry, t0, h, max_delay, num_steps, args):
    field, history = _fns(model, y0, args)
    return steps.run(field, history, model.delays(), t0, h, max_delay, carry, num_steps)


class Chunks:
    """A trajectory run chunk by chunk (one compiled chunk of ``num_steps`` steps, reused):
    ``advance()`` runs the next chunk and returns its grid ``(t, ys, fs)`` (host arrays, the
    chunk's start point included, its end point not)."""

    def __init__(self, model, y0, h, num_steps, args=None, t0=0.0):
        self.model, self.y0, self.h, self.num_steps, self.args = model, y0, h, num_steps, args
        self.t0 = float(t0)
        self.max_delay = float(model.max_delay)
        self.carry = _start(model, y0, self.t0, h, self.max_delay, args)
        self.done = 0

    def advance(self):
        self.carry, ys, fs = _chunk(
            self.model,
            self.y0,
            self.carry,
            self.t0,
            self.h,
            self.max_delay,
            self.num_steps,
            self.args,
        )
        t = self.t0 + self.h * (self.done + np.arange(self.num_steps))
        self.done += self.num_steps
        return t, np.asarray(ys), np.asarray(fs)
