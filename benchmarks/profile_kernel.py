"""Where `_kernel` spends its time: one 20 480-point chunk of the 200 x 200 Van der Pol map at
the benchmark settings. Times the whole kernel, a fixed number of steps, one checkpoint (the
projection), a bare vectorised field call, and counts steps and periods.

Usage: PYTHONPATH=. python benchmarks/profile_kernel.py
"""

import json
import os
import time

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import jaxphase as jp
from jaxphase import _phase as P


def best(f, *a, n=5):
    jax.block_until_ready(f(*a))
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*a))
        ts.append(time.perf_counter() - t0)
    return min(ts)


def main():
    model = jp.VanDerPol(1.0)
    cycle = jp.find_limit_cycle(model)
    g = np.linspace(-3, 3, 200)
    grid = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)[:20000]
    size = 20480
    n = grid.shape[0]
    theta = 2 * np.pi * (np.arange(size - n) % 16) / 16
    flat = np.concatenate([grid, np.asarray(cycle.state(theta))])
    calib = np.arange(size) >= n
    status0 = np.full(size, P._RUNNING)
    limit = np.where(calib, 2, 60)
    carry = P._start(flat, status0, float(cycle.period) / 64, limit, calib)
    tol = tuple(jnp.asarray(v, dtype=float) for v in (1e-7, 1e-7, 1e-6, 1e3))
    solver = dfx.Dopri8()
    ms = jnp.asarray(100_000)
    sf = jnp.asarray(0.01)
    out = {"load_1min_start": os.getloadavg()[0]}

    @eqx.filter_jit
    def kernel(c):
        return P._kernel(model, cycle, c, None, solver, tol, ms, sf)

    @eqx.filter_jit
    def parts_prep(c):
        parts = P._kernel_parts(model, cycle, None, solver, tol, ms, sf, size)
        return parts["prepare"](c)

    def with_parts(fn):
        @eqx.filter_jit
        def run(c):
            parts = P._kernel_parts(model, cycle, None, solver, tol, ms, sf, size)
            return fn(parts, c)

        return run

    nsteps = 20
    steps = with_parts(lambda p, c: jax.lax.fori_loop(0, nsteps, lambda i, c: p["step"](c), c))
    ckpt = with_parts(lambda p, c: p["checkpoint"](c))
    field = with_parts(lambda p, c: p["fields"](c.t, c.y))

    # Count: steps per period of the batch (inner loop trips) and periods (outer trips).
    @eqx.filter_jit
    def counted(c):
        parts = P._kernel_parts(model, cycle, None, solver, tol, ms, sf, size)

        def period(s):
            c, ni, no = s
            c, k = jax.lax.while_loop(
                lambda s: parts["n_short"](s[0]) > parts["stop_count"],
                lambda s: (parts["step"](s[0]), s[1] + 1),
                (c, 0),
            )
            return parts["checkpoint"](c), ni + k, no + 1

        c, ni, no = jax.lax.while_loop(
            lambda s: parts["running"](s[0]), period, (parts["prepare"](c), 0, 0)
        )
        return ni, no, jnp.sum(c.status == P._RUNNING)

    c1 = parts_prep(carry)
    t_kernel = best(kernel, carry)
    t_steps = best(steps, c1)
    t_ckpt = best(ckpt, c1)
    t_field = best(field, c1)
    ni, no, left = (int(x) for x in counted(carry))
    out.update(
        kernel_s=t_kernel,
        inner_steps=ni,
        periods=no,
        stragglers=left,
        step_ms=1e3 * t_steps / nsteps,
        checkpoint_ms=1e3 * t_ckpt,
        field_call_ms=1e3 * t_field,
        ns_per_point_stage=1e9 * t_steps / nsteps / size / 13,
        est_steps_s=ni * t_steps / nsteps,
        est_ckpt_s=no * t_ckpt,
        load_1min_end=os.getloadavg()[0],
    )
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
