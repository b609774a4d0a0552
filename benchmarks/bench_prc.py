"""Benchmark: PRC queries in jaxphase against a scipy implementation of the same methods.

Van der Pol, mu = 1, 256 phases. Times one compiled query per method (compile time reported
separately), a gradient query (d max Z_v / d mu through find_limit_cycle and the adjoint solve),
and, in the same run, scipy's solve_ivp (DOP853, the same tolerances) doing:

- the adjoint method: dZ/dt = -J^T Z backward over one period from the left Floquet vector, with
  the cycle from a dense forward solve (the cycle and monodromy are given to both sides, as
  `LimitCycle` gives them to jaxphase);
- the direct method: for each phase, the unkicked and two kicked trajectories (one per state
  axis, A = 1e-4), with a terminal-free event on the maxima of x and the 3rd peak's time.
  Timed on 32 phases and scaled to 256 (stated in the output).

Run: python benchmarks/bench_prc.py   (writes benchmarks/results/prc.md and prc.json)
"""

from __future__ import annotations

import json
import os
import platform
import time

import _timing  # benchmarks/, the script's folder
import jax
import jax.numpy as jnp
import numpy as np
from scipy.integrate import solve_ivp

import jaxphase as jp

HERE = os.path.dirname(os.path.abspath(__file__))
RTOL = ATOL = 1e-11
M = 256


def timed(fn, repeats=5):
    return _timing.timed(fn, repeats)


def vdp_rhs(mu):
    def f(t, y):
        return np.array([y[1], mu * (1 - y[0] ** 2) * y[1] - y[0]])

    def jac(y):
        return np.array([[0.0, 1.0], [-2 * mu * y[0] * y[1] - 1.0, mu * (1 - y[0] ** 2)]])

    return f, jac


def scipy_adjoint(mu, y0, T, monodromy):
    f, jac = vdp_rhs(mu)
    cyc = solve_ivp(f, (0.0, T), y0, method="DOP853", rtol=RTOL, atol=ATOL, dense_output=True)
    omega = 2 * np.pi / T
    f0 = f(0.0, y0)
    a = np.block([[monodromy.T - np.eye(2), f0[:, None]], [f0[None, :], np.zeros((1, 1))]])
    w = np.linalg.solve(a, np.r_[0.0, 0.0, omega])[:2]
    ts = (np.arange(M) * (2 * np.pi / M) / omega)[::-1]
    sol = solve_ivp(
        lambda t, z: -jac(cyc.sol(t)).T @ z,
        (T, 0.0),
        w,
        method="DOP853",
        rtol=RTOL,
        atol=ATOL,
        t_eval=ts,
    )
    Z = sol.y.T[::-1]
    F = np.array([f(0.0, cyc.sol(t)) for t in ts[::-1]])
    return Z * (omega / np.sum(Z * F, 1))[:, None]


def scipy_direct(mu, cycle_states_fn, T, phases, amplitude=1e-4, cycles=3):
    f, _ = vdp_rhs(mu)

    def peak(t, y):  # maxima of x: v crosses 0 downwards
        return y[1]

    peak.direction = -1
    omega = 2 * np.pi / T
    Z = np.zeros((len(phases), 2))
    for p, th in enumerate(phases):
        y = cycle_states_fn(th)
        t_exp = (np.mod(-th, 2 * np.pi) + 2 * np.pi * (cycles - 1)) / omega
        if t_exp < 0.25 * T:
            t_exp += T
        times = []
        for dy in ([0.0, 0.0], [amplitude, 0.0], [0.0, amplitude]):
            s = solve_ivp(
                f,
                (0.0, (cycles + 1.5) * T),
                y + np.array(dy),
                method="DOP853",
                rtol=RTOL,
                atol=ATOL,
                events=peak,
            )
            te = s.t_events[0]
            te = te[np.abs(te - t_exp) < 0.5 * T]
            times.append(te[0] if te.size else np.nan)
        Z[p] = [
            -omega * (times[1] - times[0]) / amplitude,
            -omega * (times[2] - times[0]) / amplitude,
        ]
    return Z


def main():
    mu = 1.0
    model = jp.VanDerPol(mu)
    t0 = time.perf_counter()
    cycle = jp.find_limit_cycle(model)
    cycle_s = time.perf_counter() - t0
    results = {
        "machine": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "jax": jax.__version__,
        "phases": M,
        "rtol": RTOL,
        "atol": ATOL,
        "find_limit_cycle_first_call_s": cycle_s,
    }

    methods = {
        # The adjoint integration itself (the default serves the cycle's own samples,
        # reuse_cycle=True, which has nothing to time against scipy's integration).
        "adjoint": jp.AdjointPRC(reuse_cycle=False),
        "autodiff": jp.AutodiffPRC(),
        "direct": jp.DirectPRC(amplitude=1e-4, cycles=3),
    }
    prcs = {}
    for name, meth in methods.items():
        prc, run, comp = timed(
            lambda meth=meth: jp.phase_response(model, cycle, method=meth, num_points=M)
        )
        prcs[name] = prc
        results[f"jaxphase_{name}_run_s"] = run
        results[f"jaxphase_{name}_compile_s"] = comp

    def grad_query(mu):
        m = jp.VanDerPol(mu)
        c = jp.find_limit_cycle(m, num_points=1024)
        return jnp.max(jp.phase_response(m, c, num_points=M).Z[:, 1])

    gfn = jax.jit(jax.grad(grad_query))
    g, run, comp = timed(lambda: gfn(jnp.asarray(mu)), repeats=3)
    results["jaxphase_gradient_run_s"] = run
    results["jaxphase_gradient_compile_s"] = comp
    results["d_maxZv_dmu"] = float(g)

    y0, T, mono = np.asarray(cycle.y0), float(cycle.period), np.asarray(cycle.monodromy)
    t0 = time.perf_counter()
    Zs = scipy_adjoint(mu, y0, T, mono)
    results["scipy_adjoint_run_s"] = time.perf_counter() - t0
    results["adjoint_max_abs_diff_vs_scipy"] = float(
        np.max(np.abs(Zs - np.asarray(prcs["adjoint"].Z)))
    )

    sub = 32
    phases = np.arange(sub) * (2 * np.pi / sub)
    t0 = time.perf_counter()
    Zd = scipy_direct(mu, lambda th: np.asarray(cycle.state(th)), T, phases)
    results["scipy_direct_run_s"] = (time.perf_counter() - t0) * (M / sub)
    results["scipy_direct_note"] = f"timed on {sub} phases, scaled by {M // sub}"
    results["direct_max_abs_diff_vs_scipy"] = float(
        np.max(np.abs(Zd - np.asarray(prcs["direct"].Z)[:: M // sub]))
    )
    results["adjoint_vs_autodiff_max_abs_diff"] = float(
        np.max(np.abs(np.asarray(prcs["adjoint"].Z) - np.asarray(prcs["autodiff"].Z)))
    )
    results["adjoint_vs_direct_max_abs_diff"] = float(
        np.max(np.abs(np.asarray(prcs["adjoint"].Z) - np.asarray(prcs["direct"].Z)))
    )
    results["ratio_scipy_over_jaxphase_adjoint"] = (
        results["scipy_adjoint_run_s"] / results["jaxphase_adjoint_run_s"]
    )
    results["ratio_scipy_over_jaxphase_direct"] = (
        results["scipy_direct_run_s"] / results["jaxphase_direct_run_s"]
    )

    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    with open(os.path.join(HERE, "results", "prc.json"), "w") as f:
        json.dump(results, f, indent=2)
    r = results
    lines = [
        "# PRC benchmark (Van der Pol, mu = 1, 256 phases)",
        "",
        f"Machine: {r['cpus']} CPUs ({r['machine']}), jax {r['jax']}; tolerances rtol = atol = "
        "1e-11 on both sides; times are medians of repeated compiled calls, compile time apart. "
        "The machine is shared: treat ratios as +-50 %.",
        "",
        "| query | jaxphase run [s] | jaxphase compile [s] | scipy run [s] | scipy / jaxphase |",
        "|---|---|---|---|---|",
        f"| adjoint PRC | {r['jaxphase_adjoint_run_s']:.4f} "
        f"| {r['jaxphase_adjoint_compile_s']:.1f} "
        f"| {r['scipy_adjoint_run_s']:.3f} | {r['ratio_scipy_over_jaxphase_adjoint']:.0f}x |",
        f"| autodiff PRC (Floquet vector per phase) | {r['jaxphase_autodiff_run_s']:.4f} "
        f"| {r['jaxphase_autodiff_compile_s']:.1f} | - | - |",
        f"| direct PRC (A = 1e-4, 3 cycles, 2 axes) | {r['jaxphase_direct_run_s']:.4f} "
        f"| {r['jaxphase_direct_compile_s']:.1f} | {r['scipy_direct_run_s']:.2f} "
        f"({r['scipy_direct_note']}) | {r['ratio_scipy_over_jaxphase_direct']:.0f}x |",
        f"| gradient d max Z_v / d mu (cycle + PRC) | {r['jaxphase_gradient_run_s']:.3f} "
        f"| {r['jaxphase_gradient_compile_s']:.1f} | - | - |",
        "",
        f"Agreement: adjoint vs scipy adjoint {r['adjoint_max_abs_diff_vs_scipy']:.1e}, "
        f"adjoint vs autodiff {r['adjoint_vs_autodiff_max_abs_diff']:.1e}, direct vs scipy "
        f"direct {r['direct_max_abs_diff_vs_scipy']:.1e}, adjoint vs direct "
        f"{r['adjoint_vs_direct_max_abs_diff']:.1e} (O(A)). d max Z_v / d mu = "
        f"{r['d_maxZv_dmu']:.6f}.",
        "",
    ]
    with open(os.path.join(HERE, "results", "prc.md"), "w") as f:
        f.write("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
