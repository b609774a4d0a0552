"""Benchmark: belt-friction stick-slip phase maps (event mode, smoothed mode) against a scipy
event-driven loop at the same tolerance, and the cost/accuracy of the smoothed mode against eps.

The event map is timed with the landing kernel (the belt's `asymptotic_phase` default) and the diffrax event
path (``method="diffrax"``) in the same run, beside the 200 x 200 Van der Pol isochron map at the
benchmark settings of bench_kernel_ab.py (the issue's yardstick: the belt map within 10x of it).

Run: JAXPHASE_CACHE_DIR=off PYTHONPATH=. python benchmarks/bench_nonsmooth.py [--n 200]
[--scipy-points 60] [--quick] [--skip-smooth] (the last writes the .md without the
smoothed-mode tables). Writes benchmarks/results/nonsmooth.md and .json. Times are
wall-clock on a shared machine: compare ratios within one run. "first call" minus "run" is the
compile time only with the persistent compilation cache off (JAXPHASE_CACHE_DIR=off).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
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
    ap.add_argument("--skip-smooth", action="store_true", help="event-mode maps only")
    args = ap.parse_args()
    n = 40 if args.quick else args.n
    out = {"jax": jax.__version__, "devices": str(jax.devices())}
    model = jp.BeltFriction()

    t0 = time.perf_counter()
    cyc = jp.find_limit_cycle(model, num_points=5000)
    out["cycle_first_call_s"] = time.perf_counter() - t0
    out["period"] = float(cyc.period)
    out["stick_fraction"] = float(cyc.stick_fraction)

    # ---- event-mode phase map: n x n, landing kernel and diffrax path ------------------
    xs, ys = np.linspace(0.0, 2.0, n), np.linspace(-3.0, 3.0, n)
    out["uptime_before"] = _uptime()

    def timed(fn, repeats):
        t0 = time.perf_counter()
        res = fn()
        first = time.perf_counter() - t0
        runs = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            res = fn()
            np.asarray(res.phase)
            runs.append(time.perf_counter() - t0)
        return res, first, min(runs)

    pm, first, run = timed(
        lambda: jp.isochron_map(
            model, cyc, grid=(xs, ys), chunk_size=xs.size * ys.size, progress=False
        ),
        3,
    )
    out["event_map"] = {
        "n": n,
        "method": "kernel",
        "first_call_s": first,
        "run_s": run,
        "compile_s": first - run,
        "status": jp.PhaseStatus.summary(pm.status),
    }
    print(f"event map {n}x{n}, kernel: run {run:.2f} s, first call {first:.1f} s")
    pm_old, first_o, run_o = timed(
        lambda: jp.isochron_map(
            model,
            cyc,
            grid=(xs, ys),
            chunk_size=xs.size * ys.size,
            progress=False,
            method="diffrax",
        ),
        1,
    )
    d_old = np.abs(wrap(np.asarray(pm.phase) - np.asarray(pm_old.phase)))
    s_new, s_old = np.asarray(pm.status), np.asarray(pm_old.status)
    out["event_map_diffrax"] = {
        "n": n,
        "method": "diffrax",
        "first_call_s": first_o,
        "run_s": run_o,
        "compile_s": first_o - run_o,
        "status": jp.PhaseStatus.summary(pm_old.status),
        "max_phase_diff_vs_kernel_rad": float(np.nanmax(d_old)),
        "median_phase_diff_vs_kernel_rad": float(np.nanmedian(d_old)),
        "status_disagreements": [
            {"x": float(X), "xd": float(Y), "kernel": int(a), "diffrax": int(b)}
            for X, Y, a, b in zip(
                *[np.meshgrid(xs, ys)[k][s_new != s_old] for k in (0, 1)],
                s_new[s_new != s_old],
                s_old[s_new != s_old],
            )
        ],
    }
    print(f"event map {n}x{n}, diffrax: run {run_o:.2f} s, first call {first_o:.1f} s; "
          f"max |dphase| vs kernel {np.nanmax(d_old):.1e}, "
          f"{int(np.sum(s_new != s_old))} status disagreements")  # fmt: skip

    # ---- the yardstick: Van der Pol 200 x 200 isochron map (bench_kernel_ab settings) -----
    vdp = jp.VanDerPol(1.0)
    vc = jp.find_limit_cycle(vdp)
    grid = dict(xlim=(-3, 3), ylim=(-3, 3), shape=200, progress=False)
    vkw = dict(rtol=1e-7, atol=1e-7, phase_tol=1e-6)
    _, first_v, run_v = timed(lambda: jp.isochron_map(vdp, vc, **grid, **vkw), 3)
    out["vdp_map"] = {"n": 200, "settings": vkw, "first_call_s": first_v, "run_s": run_v}
    out["ratio_belt_kernel_to_vdp"] = run / run_v
    out["ratio_belt_diffrax_to_vdp"] = run_o / run_v
    print(f"VdP map 200x200: run {run_v:.2f} s; belt/VdP: kernel {run / run_v:.1f}x, "
          f"diffrax {run_o / run_v:.1f}x")  # fmt: skip
    out["fresh_process"] = _fresh_process_first_call(n)
    print("fresh process (cache off):", out["fresh_process"])
    out["uptime_after_maps"] = _uptime()

    sharded = None
    if len(jax.devices()) > 1:  # e.g. XLA_FLAGS=--xla_force_host_platform_device_count=2
        pm_d, first_d, run_d = timed(
            lambda: jp.isochron_map(
                model,
                cyc,
                grid=(xs, ys),
                chunk_size=xs.size * ys.size,
                progress=False,
                devices="all",
            ),
            1,
        )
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
    err = np.abs(wrap(sp - np.asarray(pm.phase)[ii, jj]))
    err_old = np.abs(wrap(sp - np.asarray(pm_old.phase)[ii, jj]))
    ok = np.isfinite(err)
    per_point = sp_t / K
    out["scipy"] = {
        "points": K,
        "s": sp_t,
        "s_per_point": per_point,
        "extrapolated_grid_s": per_point * n * n,
        "max_phase_diff_rad": float(np.max(err[ok])),
        "median_phase_diff_rad": float(np.median(err[ok])),
        "max_phase_diff_diffrax_rad": float(np.nanmax(err_old)),
        "median_phase_diff_diffrax_rad": float(np.nanmedian(err_old)),
    }
    out["speedup_event_vs_scipy"] = per_point * n * n / run
    out["speedup_diffrax_vs_scipy"] = per_point * n * n / run_o
    if sharded is not None:
        sharded["speedup_vs_scipy"] = per_point * n * n / sharded["run_s"]
    print(
        f"scipy: {per_point * 1e3:.1f} ms/point -> {per_point * n * n:.0f} s for the grid "
        f"(extrapolated); speed-up {out['speedup_event_vs_scipy']:.0f}x; "
        f"max |dphase| {np.max(err[ok]):.2e} rad (diffrax path {np.nanmax(err_old):.2e})"
    )
    if args.skip_smooth:
        _write(out, n, K, sharded, [], [], None)
        return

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
    ev_map = jp.isochron_map(
        model, cyc, grid=(xs2, ys2), chunk_size=xs2.size * ys2.size, progress=False
    )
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
        smm = jp.isochron_map(
            sm,
            c,
            grid=(xs2, ys2),
            chunk_size=xs2.size * ys2.size,
            progress=False,
            rtol=1e-8,
            atol=1e-8,
            max_periods=30,
        )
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

    _write(out, n, K, sharded, rows, maps, ns)


def _uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    except OSError:
        return "n/a"


_FRESH = """
import time, numpy as np, jaxphase as jp
model = jp.BeltFriction(); cyc = jp.find_limit_cycle(model, num_points=5000)
xs, ys = np.linspace(0.0, 2.0, {n}), np.linspace(-3.0, 3.0, {n})
t0 = time.perf_counter(); np.asarray(jp.isochron_map(model, cyc, grid=(xs, ys), chunk_size=xs.size * ys.size, progress=False).phase)
first = time.perf_counter() - t0
t0 = time.perf_counter(); np.asarray(jp.isochron_map(model, cyc, grid=(xs, ys), chunk_size=xs.size * ys.size, progress=False).phase)
print(first, time.perf_counter() - t0)
"""


def _fresh_process_first_call(n: int) -> dict:
    """First and second call of the kernel map in a new process with the compilation cache
    off: their difference is the kernel's compile time."""
    root = os.path.dirname(HERE)  # this checkout's jaxphase, not an installed one
    env = dict(os.environ, JAXPHASE_CACHE_DIR="off", PYTHONPATH=root)
    r = subprocess.run(
        ["python3", "-c", _FRESH.format(n=n)], env=env, capture_output=True, text=True
    )
    try:
        first, second = (float(v) for v in r.stdout.split())
    except ValueError:
        return {"error": r.stderr[-500:]}
    return {"first_call_s": first, "run_s": second, "compile_s": first - second}


def _write(out, n, K, sharded, rows, maps, ns):
    ev, old, vdp, sp = out["event_map"], out["event_map_diffrax"], out["vdp_map"], out["scipy"]
    fresh = out["fresh_process"]
    per_point = sp["s_per_point"]
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    with open(os.path.join(HERE, "results", "nonsmooth.json"), "w") as f:
        json.dump(out, f, indent=2, default=str)
    dis = old["status_disagreements"]
    lines = [
        "# Belt-friction stick-slip benchmark",
        "",
        f"jax {out['jax']}, {out['devices']}. Shared machine (2 cores, other work running):",
        "compare ratios within a run. Load (`uptime`) before the event maps: "
        f"`{out['uptime_before']}`; after: `{out['uptime_after_maps']}`.",
        "",
        f"Hybrid cycle: period {out['period']:.12f}, stick fraction {out['stick_fraction']:.6f}.",
        "",
        f"## Event-mode phase map {n}x{n} (x in [0, 2], xd in [-3, 3], rtol = atol = 1e-11)",
        "",
        "Landing kernel (the belt's `asymptotic_phase` default, jaxphase/_nonsmooth/landing.py) against the",
        'diffrax event path (`method="diffrax"`, the default before), in the same run; run = best',
        "of 3 (kernel) / 1 (diffrax), first call in this process (the compilation cache "
        + ("off" if os.environ.get("JAXPHASE_CACHE_DIR") in ("0", "off") else "on")
        + ").",
        "",
        "| path | run (s) | first call (s) | statuses | max / median phase diff vs kernel (rad) "
        "| max / median vs scipy (rad) | speed-up vs scipy |",
        "|---|---|---|---|---|---|---|",
        f"| diffrax event path (before) | {old['run_s']:.2f} | {old['first_call_s']:.1f} | "
        f"{old['status']} | {old['max_phase_diff_vs_kernel_rad']:.1e} / "
        f"{old['median_phase_diff_vs_kernel_rad']:.1e} | {sp['max_phase_diff_diffrax_rad']:.1e} / "
        f"{sp['median_phase_diff_diffrax_rad']:.1e} | {out['speedup_diffrax_vs_scipy']:.0f}x |",
        f"| landing kernel (after) | {ev['run_s']:.2f} | {ev['first_call_s']:.1f} | "
        f"{ev['status']} | 0 | {sp['max_phase_diff_rad']:.1e} / "
        f"{sp['median_phase_diff_rad']:.1e} | {out['speedup_event_vs_scipy']:.0f}x |",
    ]
    if sharded is not None:
        lines.append(
            f"| landing kernel, sharded over {sharded['devices']} devices | "
            f"{sharded['run_s']:.2f} | {sharded['first_call_s']:.1f} | same statuses: "
            f"{sharded['same_status']} | {sharded['max_abs_diff_vs_one_device_rad']:.1e} | | "
            f"{sharded['speedup_vs_scipy']:.0f}x |"
        )
    lines += [
        "",
        f"Speed-up of the kernel over the diffrax path: {old['run_s'] / ev['run_s']:.0f}x (run).",
        f"Status disagreements: {len(dis)}"
        + (
            ": "
            + "; ".join(
                f"({d['x']:.6f}, {d['xd']:.6f}): kernel {d['kernel']}, diffrax {d['diffrax']}"
                for d in dis
            )
            if dis
            else ""
        )  # fmt: skip
        + " (PhaseStatus codes).",
        "",
        "Kernel compile time in a fresh process with the cache off: "
        + (
            f"{fresh['compile_s']:.1f} s (first call {fresh['first_call_s']:.1f} s, "
            f"second {fresh['run_s']:.2f} s)."
            if "compile_s" in fresh
            else f"failed ({fresh.get('error', '')})."
        ),
        "",
        "### Against the Van der Pol map (the issue's yardstick: within 10x)",
        "",
        "| map | run (s) | first call (s) | belt / VdP |",
        "|---|---|---|---|",
        f"| Van der Pol 200x200 `isochron_map` ({vdp['settings']}) | {vdp['run_s']:.2f} | "
        f"{vdp['first_call_s']:.1f} | 1 |",
        f"| belt {n}x{n}, landing kernel | {ev['run_s']:.2f} | {ev['first_call_s']:.1f} | "
        f"{out['ratio_belt_kernel_to_vdp']:.1f}x |",
        f"| belt {n}x{n}, diffrax path | {old['run_s']:.2f} | {old['first_call_s']:.1f} | "
        f"{out['ratio_belt_diffrax_to_vdp']:.0f}x |",
        "",
        f"scipy (DOP853 event loop, rtol = atol = 1e-11) timed on {K} random grid points "
        f"({per_point * 1e3:.1f} ms per point, {per_point * n * n:.0f} s for the grid "
        "extrapolated); it is itself ~1e-10-1e-9 rad from a 1e-13 scipy run on the far states.",
    ]
    if rows:
        lines += [
            "",
            "## Smoothed mode: cycle against eps (Kvaerno5 + Newton, rtol 1e-10)",
            "",
            "| eps | status | period | period error | stick fraction error | |mult 2| | wall (s) |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in rows:
            ok = r["status"] == 0
            name = jp.CycleStatus(r["status"]).name
            # A failed cycle's fields are not a cycle: no numbers for it.
            nums = (
                f"{r['period']:.6f} | {r['period_error']:+.2e} | "
                f"{r['stick_fraction_error']:+.2e} | {r['multiplier_2']:.1e}"
                if ok
                else "- | - | - | -"
            )
            lines.append(f"| {r['eps']:.0e} | {name} | {nums} | {r['wall_s']:.1f} |")
        lines += [
            "",
            "First row includes compilation. MAX_STEPS: Newton converged, but a later solve of",
            "the cycle (monodromy or sampling; not the first guess) hit max_steps (200 000, and",
            "also 10^6 at eps 1e-4): the smoothed field relaxes at ~38 / eps. Until commit d0f964f",
            "a solve's max_steps was not turned into a status, and these rows read SUCCESS.",
        ]
    if maps:
        lines += [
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
