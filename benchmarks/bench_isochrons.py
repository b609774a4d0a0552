"""Benchmark: a 200 x 200 Van der Pol (mu = 1) isochron map on [-3, 3]^2 at the benchmark
settings (rtol = atol = 1e-7, phase_tol 1e-6; target error 1e-6 rad, measured 2.5e-9).

Times, in the same run:
1. jaxphase (`isochron_map`), compile reported separately (first call minus steady call);
2. a `scipy.integrate.solve_ivp` loop doing the same job at the same accuracy (DOP853 with an
   event at each maximum of x; the phase is -omega t_e at the last maximum after 8 periods) on a
   random subset, extrapolated to the grid;
3. brute force: `jax.vmap(diffrax.diffeqsolve)` integrating every point to t = 200 (Tsit5, PID
   1e-8), then the phase at t = 200 by nearest cycle point + linear isochron, on a subset,
   extrapolated.
4. a hand-written C peer of jaxphase's own algorithm (benchmarks/peer_kernel.c: the same Dopri8
   tableau, controller, per-point steps, period checkpoints and linear-isochron reading from
   jaxphase's cycle arrays), built by the benchmark with the system C compiler, OpenMP over all
   cores; run at each jaxphase row's settings right after it, and the ratio jaxphase / peer.
Accuracy of each is measured against a tight jaxphase reference (rtol 1e-12) on the subset.

Usage: python benchmarks/bench_isochrons.py [--grid 200] [--subset 40] [--brute 4000]
Writes benchmarks/results/isochrons.{json,md}.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import diffrax as dfx
import jax
import jax.numpy as jnp
import numpy as np
from scipy.integrate import solve_ivp

import jaxphase as jp

HERE = os.path.dirname(os.path.abspath(__file__))


def load():
    return os.getloadavg()[0]


def circ(a, b):
    return np.abs((np.asarray(a) - np.asarray(b) + np.pi) % (2 * np.pi) - np.pi)


def scipy_phase(y0, omega, t_end, rtol):
    f = lambda t, y: [y[1], (1 - y[0] ** 2) * y[1] - y[0]]
    ev = lambda t, y: y[1]
    ev.direction = -1
    sol = solve_ivp(f, (0, t_end), y0, method="DOP853", rtol=rtol, atol=rtol, events=ev)
    te = sol.t_events[0]
    return (-omega * te[-1]) % (2 * np.pi)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--grid", type=int, default=200)
    ap.add_argument("--subset", type=int, default=40)
    ap.add_argument("--brute", type=int, default=4000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=os.path.join(HERE, "results"))
    a = ap.parse_args()

    model = jp.VanDerPol(mu=1.0)
    cycle = jp.find_limit_cycle(model)
    T, omega = float(cycle.period), float(cycle.omega)
    g = np.linspace(-3, 3, a.grid)
    grid = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    n = grid.shape[0]
    rng = np.random.default_rng(0)
    sub = grid[rng.choice(n, a.subset, replace=False)]
    ref_sub = np.asarray(
        jp.asymptotic_phase(model, cycle, sub, rtol=1e-12, atol=1e-12, phase_tol=1e-12).phase
    )
    results = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, jax {jax.__version__}",
        "grid": [a.grid, a.grid],
        "points": n,
    }

    # 1. jaxphase, at the benchmark settings (target 1e-6 rad) and at the library defaults.
    bench = dict(rtol=1e-7, atol=1e-7, phase_tol=1e-6)
    # Settings whose error is below the scipy loop's on the whole grid, not only on the subset
    # (with per-point steps, rtol 1e-7 gives 6.5e-8 on the subset but 9.3e-7 near the focus).
    matched = dict(rtol=1e-8, atol=1e-8, phase_tol=1e-7)
    variants = [
        ("jaxphase_1e-6", bench),
        ("jaxphase_default", {}),
        ("jaxphase_scipy_accuracy", matched),
    ]
    if len(jax.devices()) > 1:  # e.g. XLA_FLAGS=--xla_force_host_platform_device_count=2
        variants.append(("jaxphase_1e-6_all_devices", dict(bench, devices="all")))
        variants.append(("jaxphase_scipy_accuracy_all_devices", dict(matched, devices="all")))
    sys.path.insert(0, HERE)
    from _peer import Peer

    peer = Peer(model, cycle)
    results["c_peer_build"] = peer.info
    for label, kw in variants:
        t0 = time.perf_counter()
        pm = jp.isochron_map(model, cycle, (-3, 3), (-3, 3), a.grid, progress=False, **kw)
        first = time.perf_counter() - t0
        runs = []
        for _ in range(a.repeats):
            t0 = time.perf_counter()
            pm = jp.isochron_map(model, cycle, (-3, 3), (-3, 3), a.grid, progress=False, **kw)
            runs.append(time.perf_counter() - t0)
        run = float(np.median(runs))
        mine = np.asarray(jp.asymptotic_phase(model, cycle, sub, **kw).phase)
        results[label] = {
            "settings": kw,
            "run_s": run,
            "runs_s": runs,
            "compile_s": max(first - run, 0.0),
            "points_per_s": n / run,
            "max_err_rad_subset": float(circ(mine, ref_sub).max()),
            "status": pm.summary(),
            "load_1min": load(),
        }
        print(label, results[label])
        # The C peer at the same settings, right after (same machine state).
        pk = {k: v for k, v in kw.items() if k in ("rtol", "atol", "phase_tol")}
        pk = dict(dict(rtol=1e-9, atol=1e-9, phase_tol=1e-9), **pk)
        peer(grid, **pk)
        pruns = []
        for _ in range(a.repeats):
            t0 = time.perf_counter()
            ph, st, _, steps = peer(grid, **pk)
            pruns.append(time.perf_counter() - t0)
        prun = float(np.median(pruns))
        mine_grid = np.asarray(pm.phase).reshape(-1)
        both = np.isfinite(ph) & np.isfinite(mine_grid)
        results[label]["c_peer"] = {
            "threads": os.cpu_count(),
            "run_s": prun,
            "runs_s": pruns,
            "max_err_rad_subset": float(circ(peer(sub, **pk)[0], ref_sub).max()),
            "max_diff_to_jaxphase_rad_grid": float(circ(ph[both], mine_grid[both]).max()),
            "converged": int(np.sum(st == 0)),
            "mean_steps_per_point": float(steps.mean()),
            "load_1min": load(),
        }
        results[label]["jaxphase_over_c_peer"] = run / prun
        print(" c peer", results[label]["c_peer"], "ratio", run / prun)

    # 2. scipy loop at the same accuracy (DOP853 rtol 1e-8 gives ~1e-7 rad after 8 periods).
    t0 = time.perf_counter()
    sp = np.array([scipy_phase(p, omega, 8 * T, 1e-8) for p in sub])
    per_point = (time.perf_counter() - t0) / len(sub)
    results["scipy_loop"] = {
        "per_point_s": per_point,
        "extrapolated_s": per_point * n,
        "subset": len(sub),
        "max_err_rad_subset": float(circ(sp, ref_sub).max()),
    }
    print("scipy", results["scipy_loop"])

    # 3. brute-force vmap(diffeqsolve) to t = 200 on a subset, extrapolated.
    m = min(a.brute, n)
    bsub = jnp.asarray(grid[rng.choice(n, m, replace=False)])

    @jax.jit
    def brute(y0s):
        def one(y0):
            return dfx.diffeqsolve(
                dfx.ODETerm(model.vector_field),
                dfx.Tsit5(),
                0.0,
                200.0,
                0.01,
                y0,
                stepsize_controller=dfx.PIDController(rtol=1e-8, atol=1e-8),
                max_steps=100_000,
            ).ys[-1]

        y = jax.vmap(one)(y0s)
        th, _ = jp.phase_estimate(cycle, y)
        return jnp.mod(th - omega * 200.0, 2 * jnp.pi)

    t0 = time.perf_counter()
    brute(bsub).block_until_ready()
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    brute(bsub).block_until_ready()
    run = time.perf_counter() - t0
    bs = np.asarray(brute(jnp.asarray(sub)))
    results["brute_vmap"] = {
        "subset": m,
        "run_s": run,
        "extrapolated_s": run * n / m,
        "compile_s": max(first - run, 0.0),
        "max_err_rad_subset": float(circ(bs, ref_sub).max()),
    }
    print("brute", results["brute_vmap"])

    sp_s, br_s = results["scipy_loop"]["extrapolated_s"], results["brute_vmap"]["extrapolated_s"]
    sp_err = results["scipy_loop"]["max_err_rad_subset"]
    for label, _ in variants:
        v = results[label]
        v["scipy_over_this"] = sp_s / v["run_s"]
        v["brute_over_this"] = br_s / v["run_s"]
        v["at_least_as_accurate_as_scipy"] = v["max_err_rad_subset"] <= sp_err
    j = results["jaxphase_1e-6"]["run_s"]
    results["ratios"] = {
        "jaxphase_over_c_peer": results["jaxphase_1e-6"]["jaxphase_over_c_peer"],
        "scipy_loop_over_jaxphase": sp_s / j,
        "brute_vmap_over_jaxphase": br_s / j,
    }
    if "jaxphase_1e-6_all_devices" in results:
        jd = results["jaxphase_1e-6_all_devices"]["run_s"]
        results["ratios"]["scipy_loop_over_jaxphase_all_devices"] = sp_s / jd
        results["ratios"]["brute_vmap_over_jaxphase_all_devices"] = br_s / jd
    print(results["ratios"])
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "isochrons.json"), "w") as f:
        json.dump(results, f, indent=2)
    r = results
    names = {
        "jaxphase_1e-6": "jaxphase, benchmark settings (rtol 1e-7, phase_tol 1e-6), 1 device",
        "jaxphase_1e-6_all_devices": f"jaxphase, benchmark settings, {len(jax.devices())} devices",
        "jaxphase_default": "jaxphase, library defaults (rtol 1e-9, phase_tol 1e-9), 1 device",
        "jaxphase_scipy_accuracy": "jaxphase, scipy's accuracy (rtol 1e-8, phase_tol 1e-7), 1 device",
        "jaxphase_scipy_accuracy_all_devices": f"jaxphase, scipy's accuracy, {len(jax.devices())} devices",
    }
    rows = []
    for label, _ in variants:
        v = r[label]
        rows.append(
            f"| {names[label]} | {v['run_s']:.2f} s | {v['compile_s']:.1f} s | "
            f"{v['points_per_s']:.0f} | {v['max_err_rad_subset']:.1e} | "
            f"{v['scipy_over_this']:.0f}x | {v['brute_over_this']:.0f}x | "
            f"{v['jaxphase_over_c_peer']:.1f}x | {v['load_1min']:.1f} |"
        )
        cp = v["c_peer"]
        rows.append(
            f"| C peer, same settings, {cp['threads']} threads | {cp['run_s']:.2f} s | "
            f"build | {n / cp['run_s']:.0f} | {cp['max_err_rad_subset']:.1e} | "
            f"{sp_s / cp['run_s']:.0f}x | {br_s / cp['run_s']:.0f}x | 1 | {cp['load_1min']:.1f} |"
        )
    md = (
        f"""# Isochron map benchmark (Van der Pol mu = 1, {a.grid} x {a.grid} on [-3, 3]^2)

Machine: {r["machine"]}. Times are wall-clock medians of {a.repeats} steady runs; compile separately.
Errors are max |phase - reference| on {a.subset} random grid points (reference: rtol 1e-12).
The peers run in the same process. "scipy's accuracy" rows use settings whose measured error is
at most the scipy loop's ({sp_err:.1e} rad). Each jaxphase row is followed by the hand-written C
peer of the same algorithm (benchmarks/peer_kernel.c, {r["c_peer_build"]["compiler"]},
`{r["c_peer_build"]["flags"]}`, OpenMP: {r["c_peer_build"]["openmp"]}; lanes of 8 points per
thread, vectorised by the compiler) at the same settings, timed right after it. The machine is shared: "load" is the
1-minute load average when the row was measured, and times are upper bounds.

| method | time for the grid | compile | points/s | max error (rad) | scipy loop / this | brute force / this | jaxphase / C peer | load |
|---|---|---|---|---|---|---|---|---|
"""
        + "\n".join(rows)
        + f"""
| scipy `solve_ivp` DOP853 loop (rtol 1e-8, 8 periods, {a.subset} points, extrapolated) | {sp_s:.0f} s | - | {n / sp_s:.1f} | {sp_err:.1e} | 1 | | | |
| brute force `vmap(diffeqsolve)` Tsit5 to t = 200 ({m} points, extrapolated) | {br_s:.1f} s | {r["brute_vmap"]["compile_s"]:.1f} s | {n / br_s:.0f} | {r["brute_vmap"]["max_err_rad_subset"]:.1e} | | 1 | | |
"""
    )
    with open(os.path.join(a.out, "isochrons.md"), "w") as f:
        f.write(md)
    print(md)


if __name__ == "__main__":
    main()
