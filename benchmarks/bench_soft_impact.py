"""Soft impact oscillator, event mode: jaxphase against a scipy event-driven loop, same run.

1. The periodic response (transient + Newton + sampling) and one stroboscopic map evaluation.
2. 256 initial conditions integrated 100 forcing periods (stroboscopic end state), jaxphase
   vmapped event-driven solves vs scipy solve_ivp (DOP853 + terminal events, restarted at each
   contact), both at rtol = atol = 1e-9; scipy is timed on 16 points and scaled.
Compile time is reported separately. Writes benchmarks/results/soft_impact.{md,json}.
Run: python benchmarks/bench_soft_impact.py
"""

import json
import pathlib
import sys
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import jaxphase as jp
from jaxphase._forced.integrate import piecewise_solve

sys.path.insert(0, str(pathlib.Path(__file__).parent.parent / "tests"))
from test_forced import scipy_soft_impact  # noqa: E402


def main():
    model = jp.SoftImpactOscillator()
    T_f = float(model.forcing_period)
    out = {}
    t = time.perf_counter()
    jp.find_periodic_orbit(model)
    out["orbit_first_call_s"] = time.perf_counter() - t
    t = time.perf_counter()
    jp.find_periodic_orbit(model)
    out["orbit_second_call_s"] = time.perf_counter() - t

    periods, n_pts, n_scipy = 100, 256, 16
    rng = np.random.default_rng(0)
    y0s = rng.uniform(-2, 2, size=(n_pts, 2))

    @eqx.filter_jit
    def run(y0s):
        f = lambda y: piecewise_solve(  # noqa: E731
            model, y, 0.0, periods * T_f, rtol=1e-9, atol=1e-9, max_crossings=64 * periods
        )
        sol = jax.vmap(f)(y0s)
        return sol.y, sol.status

    t = time.perf_counter()
    jax.block_until_ready(run(jnp.asarray(y0s)))
    first = time.perf_counter() - t
    t = time.perf_counter()
    ys, status = jax.block_until_ready(run(jnp.asarray(y0s)))
    out["batch_jax_run_s"] = time.perf_counter() - t
    out["batch_jax_compile_s"] = first - out["batch_jax_run_s"]
    t = time.perf_counter()
    ref = np.array(
        [
            scipy_soft_impact(model, y, 0.0, periods * T_f, rtol=1e-9, atol=1e-9)[0]
            for y in y0s[:n_scipy]
        ]
    )
    out["batch_scipy_s_extrapolated"] = (time.perf_counter() - t) * n_pts / n_scipy
    diff = np.max(np.abs(np.asarray(ys)[:n_scipy] - ref), axis=1)
    out["batch_max_diff_vs_scipy"] = float(np.max(diff))
    out["batch_median_diff_vs_scipy"] = float(np.median(diff))
    out["batch_all_ok"] = bool(np.all(np.asarray(status) == 0))
    out["batch_speedup"] = out["batch_scipy_s_extrapolated"] / out["batch_jax_run_s"]
    out.update(n_points=n_pts, periods=periods, rtol=1e-9)
    lines = [
        "# Soft impact oscillator benchmark (event mode)",
        "",
        f"- periodic response, first call (compile + run): {out['orbit_first_call_s']:.1f} s; "
        f"second call: {out['orbit_second_call_s']:.3f} s",
        f"- {n_pts} points x {periods} forcing periods, rtol 1e-9: jaxphase {out['batch_jax_run_s']:.2f} s "
        f"(compile {out['batch_jax_compile_s']:.1f} s), scipy loop {out['batch_scipy_s_extrapolated']:.1f} s "
        f"(from {n_scipy} points): ratio {out['batch_speedup']:.1f}x; "
        f"|difference| median {out['batch_median_diff_vs_scipy']:.1e}, "
        f"max {out['batch_max_diff_vs_scipy']:.1e}",
        "",
        "Steps are capped at T_f / 64 in event mode: without the cap Dopri8 at rtol 1e-9 stepped",
        "over a 0.34-long shallow contact of the start (-1.887, -1.503) (max difference 8.4e-4",
        "here, 0.5 after 10 periods); the batch took 3.7-4.8 s without it (earlier runs).",
        "",
        "2-core shared CPU; times are ratios within one run.",
    ]
    res = pathlib.Path(__file__).parent / "results"
    res.mkdir(exist_ok=True)
    (res / "soft_impact.md").write_text("\n".join(lines) + "\n")
    (res / "soft_impact.json").write_text(json.dumps(out, indent=2))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
