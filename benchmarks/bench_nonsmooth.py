"""Benchmark: belt-friction stick-slip phase maps (event mode, smoothed mode) against a scipy
event-driven loop at the same tolerance, and the cost/accuracy of the smoothed mode against eps.

Run: python benchmarks/bench_nonsmooth.py [--n 200] [--scipy-points 60] [--quick]
Writes benchmarks/results/nonsmooth.md and .json. Times are wall-clock on a shared machine:
compare ratios within one run.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import diffrax as dfx
import jax
import numpy as np
import optimistix as optx
from scipy.integrate import solve_ivp

import jaxphase as jp

HERE = os.path.dirname(os.path.abspath(__file__))


def scipy_phase(
    y0, cyc, k=1000.0, m=1.0, v=0.1, mu=100.0, a=-0.3, b=-25.0, g=-0.3, rtol=1e-11, t_max=100.0
):
    """Event-driven loop with solve_ivp (DOP853): slip arcs until the first landing."""
    x, xd = float(y0[0]), float(y0[1])
    t = 0.0
    u = xd - v
    if u == 0 and abs(k * (1 - x)) < mu:
        t_land, x_land = 0.0, x
    else:
        side = np.sign(u) if u != 0 else (1.0 if k * (1 - x) >= 0 else -1.0)
        while True:
            s = side

            def f(tt, y, s=s):
                uu = y[1] - v
                return [y[1], (k * (1 - y[0]) + s * (g * np.exp(-2 * s * uu) + b) - a * uu) / m]

            def ev(tt, y, s=s):
                return s * (y[1] - v)

            ev.terminal, ev.direction = True, -1
            sol = solve_ivp(
                f,
                (0.0, t_max - t),
                [x, xd],
                method="DOP853",
                rtol=rtol,
                atol=rtol,
                events=ev,
                first_step=1e-6,
            )
            if not sol.t_events[0].size:
                return np.nan
            t += sol.t_events[0][0]
            x, xd = sol.y_events[0][0][0], v
            if abs(k * (1 - x)) < mu:
                t_land, x_land = t, x
                break
            side = -side
    th = float(cyc.theta_land) + float(cyc.omega) * ((x_land - float(cyc.x_land)) / v - t_land)
    return th % (2 * np.pi)


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--scipy-points", type=int, default=60)
    ap.add_argument("--quick", action="store_true", help="small grids (CI smoke run)")
    args = ap.parse_args()
    n = 40 if args.quick else args.n
    out = {"jax": jax.__version__, "devices": str(jax.devices())}
    model = jp.BeltFriction()

    t0 = time.perf_counter()
    cyc = jp.find_hybrid_cycle(model)
    out["cycle_first_call_s"] = time.perf_counter() - t0
    out["period"] = float(cyc.period)
    out["stick_fraction"] = float(cyc.stick_fraction)

    # ---- event-mode phase map: n x n --------------------------------------------------
    xs, ys = np.linspace(0.0, 2.0, n), np.linspace(-3.0, 3.0, n)
    t0 = time.perf_counter()
    pm = jp.hybrid_phase_map(model, cyc, xs, ys)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    pm = jp.hybrid_phase_map(model, cyc, xs, ys)
    run = time.perf_counter() - t0
    out["event_map"] = {
        "n": n,
        "first_call_s": first,
        "run_s": run,
        "compile_s": first - run,
        "status": jp.PhaseStatus.summary(pm.status),
    }
    print(f"event map {n}x{n}: run {run:.2f} s, compile ~{first - run:.1f} s")
    sharded = None
    if len(jax.devices()) > 1:  # e.g. XLA_FLAGS=--xla_force_host_platform_device_count=2
        t0 = time.perf_counter()
        jp.hybrid_phase_map(model, cyc, xs, ys, devices="all")
        first_d = time.perf_counter() - t0
        t0 = time.perf_counter()
        pm_d = jp.hybrid_phase_map(model, cyc, xs, ys, devices="all")
        run_d = time.perf_counter() - t0
        diff = float(np.nanmax(np.abs(wrap(np.asarray(pm_d.phase) - np.asarray(pm.phase)))))
        same_status = bool(np.array_equal(np.asarray(pm_d.status), np.asarray(pm.status)))
        sharded = {"devices": len(jax.devices()), "first_call_s": first_d, "run_s": run_d}
        sharded["max_abs_diff_vs_one_device_rad"] = diff
        sharded["same_status"] = same_status
        out["event_map_sharded"] = sharded
        print(f"sharded over {len(jax.devices())} devices: run {run_d:.2f} s, max diff {diff:.1e}")

    # ---- scipy event loop on a random subset, same rtol ----------------------------------
    rng = np.random.default_rng(0)
    K = args.scipy_points
    ii, jj = rng.integers(0, n, K), rng.integers(0, n, K)
    pts = np.stack([xs[jj], ys[ii]], 1)
    t0 = time.perf_counter()
    sp = np.array([scipy_phase(p, cyc) for p in pts])
    sp_t = time.perf_counter() - t0
    ours = np.asarray(pm.phase)[ii, jj]
    err = np.abs(wrap(sp - ours))
    ok = np.isfinite(err)
    per_point = sp_t / K
    out["scipy"] = {
        "points": K,
        "s": sp_t,
        "s_per_point": per_point,
        "extrapolated_grid_s": per_point * n * n,
        "max_phase_diff_rad": float(np.max(err[ok])),
        "median_phase_diff_rad": float(np.median(err[ok])),
    }
    out["speedup_event_vs_scipy"] = per_point * n * n / run
    if sharded is not None:
        sharded["speedup_vs_scipy"] = per_point * n * n / sharded["run_s"]
    print(
        f"scipy: {per_point * 1e3:.1f} ms/point -> {per_point * n * n:.0f} s for the grid "
        f"(extrapolated); speed-up {out['speedup_event_vs_scipy']:.0f}x; "
        f"max |dphase| {np.max(err[ok]):.2e} rad"
    )

    # ---- smoothed mode: cycle vs eps (Kvaerno5 with Newton, as DIFFRAX-NOTES) -------------
    solver = dfx.Kvaerno5(root_finder=dfx.with_stepsize_controller_tols(optx.Newton)())
    rows = []
    eps_list = [1e-2, 3e-3, 1e-3] if args.quick else [1e-2, 3e-3, 1e-3, 3e-4, 1e-4]
    from jaxphase._nonsmooth.report import smooth_stick_fraction

    for eps in eps_list:
        sm = jp.BeltFriction(mode="smooth", eps=eps)
        t0 = time.perf_counter()
        c = jp.find_limit_cycle(
            sm,
            np.array([1.05, 0.1]),
            transient_periods=2.0,
            solver=solver,
            rtol=1e-10,
            atol=1e-10,
            num_points=4096,
            throw=False,
        )
        wall = time.perf_counter() - t0
        row = {
            "eps": eps,
            "status": int(c.status),
            "period": float(c.period),
            "period_error": float(c.period) - float(cyc.period),
            "stick_fraction": smooth_stick_fraction(sm, c),
            "stick_fraction_error": smooth_stick_fraction(sm, c) - float(cyc.stick_fraction),
            "multiplier_2": abs(complex(c.floquet_multipliers[1])),
            "wall_s": wall,
        }
        rows.append(row)
        print(row)
    out["smooth_cycle"] = rows

    # ---- smoothed-mode phase map (core asymptotic_phase) vs the exact event map -----------
    ns = 16 if args.quick else 20
    xs2, ys2 = np.linspace(0.0, 2.0, ns), np.linspace(-3.0, 3.0, ns)
    ev_map = jp.hybrid_phase_map(model, cyc, xs2, ys2)
    maps = []
    for eps in [3e-3] if args.quick else [1e-2, 3e-3]:
        sm = jp.BeltFriction(mode="smooth", eps=eps)
        c = jp.find_limit_cycle(
            sm,
            np.array([1.05, 0.1]),
            transient_periods=2.0,
            solver=solver,
            rtol=1e-10,
            atol=1e-10,
            num_points=4096,
            throw=False,
        )
        t0 = time.perf_counter()
        smm = jp.smooth_phase_map(sm, c, xs2, ys2, rtol=1e-8, atol=1e-8, max_periods=30)
        wall = time.perf_counter() - t0
        d = np.abs(wrap(np.asarray(smm.phase) - np.asarray(ev_map.phase)))
        good = np.isfinite(d)
        maps.append(
            {
                "eps": eps,
                "n": ns,
                "wall_s": wall,
                "converged": int(good.sum()),
                "median_abs_diff_rad": float(np.median(d[good])) if good.any() else None,
                "frac_within_0.1rad": float(np.mean(d[good] < 0.1)) if good.any() else None,
            }
        )
        print(maps[-1])
    out["smooth_map"] = maps

    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    with open(os.path.join(HERE, "results", "nonsmooth.json"), "w") as f:
        json.dump(out, f, indent=2, default=str)
    lines = [
        "# Belt-friction stick-slip benchmark",
        "",
        f"jax {out['jax']}, {out['devices']}. Shared machine: compare ratios within a run.",
        "",
        f"Hybrid cycle: period {out['period']:.12f}, stick fraction {out['stick_fraction']:.6f}.",
        "",
        "## Event-mode phase map vs scipy event loop (DOP853, same rtol 1e-11)",
        "",
        "| grid | jaxphase run (s) | compile (s) | scipy per point (ms) | scipy grid (s, extrap.) "
        "| speed-up | max / median phase diff (rad) |",
        "|---|---|---|---|---|---|---|",
        f"| {n}x{n} | {run:.2f} | {first - run:.1f} | {per_point * 1e3:.1f} | "
        f"{per_point * n * n:.0f} | {out['speedup_event_vs_scipy']:.0f}x | "
        f"{out['scipy']['max_phase_diff_rad']:.1e} / {out['scipy']['median_phase_diff_rad']:.1e} |",
    ]
    if sharded is not None:
        lines.append(
            f"| {n}x{n}, sharded over {sharded['devices']} devices | {sharded['run_s']:.2f} | "
            f"{sharded['first_call_s'] - sharded['run_s']:.1f} | | | "
            f"{sharded['speedup_vs_scipy']:.0f}x | vs the one-device map: "
            f"{sharded['max_abs_diff_vs_one_device_rad']:.1e} rad, same statuses: "
            f"{sharded['same_status']} |"
        )
    lines += [
        "",
        f"scipy timed on {K} random grid points and extrapolated.",
        "",
        "## Smoothed mode: cycle against eps (Kvaerno5 + Newton, rtol 1e-10)",
        "",
        "| eps | period | period error | stick fraction error | |mult 2| | wall (s) |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['eps']:.0e} | {r['period']:.6f} | {r['period_error']:+.2e} | "
            f"{r['stick_fraction_error']:+.2e} | {r['multiplier_2']:.1e} | "
            f"{r['wall_s']:.1f} |"
        )
    lines += [
        "",
        "First row includes compilation.",
        "",
        f"## Smoothed-mode phase map ({ns}x{ns}, core asymptotic_phase) vs exact event map",
        "",
        "| eps | converged | median abs diff (rad) | within 0.1 rad | wall (s) |",
        "|---|---|---|---|---|",
    ]
    for r in maps:
        lines.append(
            f"| {r['eps']:.0e} | {r['converged']} | {r['median_abs_diff_rad']} | "
            f"{r['frac_within_0.1rad']} | {r['wall_s']:.1f} |"
        )
    with open(os.path.join(HERE, "results", "nonsmooth.md"), "w") as f:
        f.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
