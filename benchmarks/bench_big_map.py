"""A large isochron map on this machine: time and peak memory (resident set size).

Van der Pol mu = 1 on [-3, 3]^2 at the benchmark settings (rtol = atol = 1e-7, phase_tol
1e-6), ``isochron_map`` with its default chunking (20 000 points per compiled call), one
process. The time includes compilation (one small warm-up map first compiles the kernel; the
last, padded chunk reuses it). Peak memory is the process's maximum resident set size.

Usage: python benchmarks/bench_big_map.py [--side 2000] [--devices 1]
Writes benchmarks/results/big-map.{json,md}.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import time

import jax
import numpy as np

import jaxphase as jp

HERE = os.path.dirname(os.path.abspath(__file__))


def rss_mib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--side", type=int, default=2000)
    ap.add_argument("--out", default=os.path.join(HERE, "results"))
    a = ap.parse_args()
    model = jp.VanDerPol(1.0)
    cycle = jp.find_limit_cycle(model)
    kw = dict(rtol=1e-7, atol=1e-7, phase_tol=1e-6, progress=False)
    jp.isochron_map(model, cycle, (-3, 3), (-3, 3), 200, **kw)  # compile
    before = rss_mib()
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    pm = jp.isochron_map(model, cycle, (-3, 3), (-3, 3), a.side, **kw)
    wall = time.perf_counter() - t0
    phase = np.asarray(pm.phase)
    out = {
        "side": a.side,
        "points": a.side**2,
        "run_s": wall,
        "points_per_s": a.side**2 / wall,
        "peak_rss_mib": rss_mib(),
        "rss_before_mib": before,
        "status": pm.summary(),
        "finite_phases": int(np.isfinite(phase).sum()),
        "load_1min": [load0, os.getloadavg()[0]],
        "jax": jax.__version__,
        "cpus": os.cpu_count(),
    }
    print(json.dumps(out, indent=1))
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "big-map.json"), "w") as f:
        json.dump(out, f, indent=2)
    md = f"""# A {a.side} x {a.side} isochron map ({a.side**2:,} points), one process

Van der Pol mu = 1 on [-3, 3]^2, benchmark settings (rtol = atol = 1e-7, phase_tol 1e-6),
`isochron_map` defaults (chunks of 20 000 points), {os.cpu_count()} CPU cores, 1 device, jax
{jax.__version__}. The machine is shared (1-minute load {load0:.1f} at the start, {out["load_1min"][1]:.1f}
at the end): the time is an upper bound.

| time | points/s | peak RSS | RSS before the map | status |
|---|---|---|---|---|
| {wall:.1f} s | {out["points_per_s"]:.0f} | {out["peak_rss_mib"]:.0f} MiB | {before:.0f} MiB | {out["status"]} |
"""
    with open(os.path.join(a.out, "big-map.md"), "w") as f:
        f.write(md)
    print(md)


if __name__ == "__main__":
    main()
