"""Scaling of isochron maps: grid side 50..800, wall time and points/s, 1 vs 2 devices.

Each device count runs in its own process (JAX fixes the device count at start-up; on CPU,
`--xla_force_host_platform_device_count=N` exposes N host devices). Van der Pol mu = 1 on
[-3, 3]^2 at the benchmark settings (rtol = atol = 1e-7, phase_tol 1e-6, as bench_isochrons.py;
max error 2.5e-9 rad). Compile time is excluded: each
size is run once to compile, then timed.

Usage: python benchmarks/bench_scaling.py [--sides 50 100 200 400 800] [--devices 1 2]
Writes benchmarks/results/scaling.{json,md}.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))

WORKER = r"""
import json, sys, time
import numpy as np, jax, jaxphase as jp
sides = json.loads(sys.argv[1])
m = jp.VanDerPol(); c = jp.find_limit_cycle(m)
kw = dict(rtol=1e-7, atol=1e-7, phase_tol=1e-6, progress=False, chunk_size=40000)
if len(jax.devices()) > 1:
    kw["devices"] = "all"
out = []
for s in sides:
    t0 = time.perf_counter(); jp.isochron_map(m, c, (-3, 3), (-3, 3), s, **kw); first = time.perf_counter() - t0
    t0 = time.perf_counter(); pm = jp.isochron_map(m, c, (-3, 3), (-3, 3), s, **kw); run = time.perf_counter() - t0
    out.append({"side": s, "points": s * s, "run_s": run, "first_s": first,
                "points_per_s": s * s / run, "status": pm.summary()})
    print(json.dumps(out[-1]), file=sys.stderr)
print(json.dumps({"devices": len(jax.devices()), "platform": jax.devices()[0].platform, "rows": out}))
"""


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sides", type=int, nargs="+", default=[50, 100, 200, 400, 800])
    ap.add_argument("--devices", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--out", default=os.path.join(HERE, "results"))
    ap.add_argument("--tag", default="cpu")
    a = ap.parse_args()
    runs = []
    for d in a.devices:
        env = dict(os.environ)
        if env.get("JAX_PLATFORMS", "cpu") == "cpu" or a.tag == "cpu":
            env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={d}"
        t0 = time.perf_counter()
        r = subprocess.run(
            [sys.executable, "-c", WORKER, json.dumps(a.sides)],
            env=env,
            capture_output=True,
            text=True,
        )
        if r.returncode != 0:
            sys.exit(r.stderr[-3000:])
        runs.append(json.loads(r.stdout.strip().splitlines()[-1]))
        print(f"{d} device(s): {time.perf_counter() - t0:.1f} s total", file=sys.stderr)
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, f"scaling-{a.tag}.json"), "w") as f:
        json.dump(runs, f, indent=2)
    head = "| grid | points | " + " | ".join(f"{r['devices']} dev: time, points/s" for r in runs)
    lines = [
        f"# Isochron-map scaling ({a.tag}: {runs[0]['platform']})",
        "",
        "Van der Pol mu = 1 on [-3, 3]^2, benchmark settings (rtol = atol = 1e-7, phase_tol 1e-6),"
        " steady runs (compile excluded).",
        "",
        head + " |",
        "|---|---|" + "---|" * len(runs),
    ]
    for i, s in enumerate(a.sides):
        cells = [f"{r['rows'][i]['run_s']:.2f} s, {r['rows'][i]['points_per_s']:.0f}" for r in runs]
        lines.append(f"| {s} x {s} | {s * s} | " + " | ".join(cells) + " |")
    md = "\n".join(lines) + "\n"
    with open(os.path.join(a.out, f"scaling-{a.tag}.md"), "w") as f:
        f.write(md)
    print(md)


if __name__ == "__main__":
    main()
