"""Memory of big isochron maps: peak resident memory vs grid size, up to millions of points.

`isochron_map` works chunk by chunk, so its working memory is one chunk's stacked state and
estimates (set by ``chunk_size``), plus the output arrays (phase f8 + status i8 = 16 bytes per
point) and the grid of initial states (16 bytes per point for a 2-D model). Each grid size
runs in a fresh process (peak RSS is per process), sharded over 2 host devices, at the
benchmark settings (rtol 1e-7, phase_tol 1e-6), with checkpoints to disk as in a long sweep.

Usage: python benchmarks/bench_memory.py [--sides 200 500 1000 1414] [--chunk-size 20000]
Writes benchmarks/results/memory.{json,md}.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))

WORKER = r"""
import json, resource, sys, time
import numpy as np, jax, jaxphase as jp
side, chunk, ckpt = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
m = jp.VanDerPol(); c = jp.find_limit_cycle(m)
kw = dict(rtol=1e-7, atol=1e-7, phase_tol=1e-6, progress=False, chunk_size=chunk, devices="all")
# Compile on a small map with the same chunk shape, so the timed run is steady-state.
jp.isochron_map(m, c, (-3, 3), (-3, 3), int(np.ceil(np.sqrt(chunk))) + 1, **kw)
rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
t0 = time.perf_counter()
pm = jp.isochron_map(m, c, (-3, 3), (-3, 3), side, checkpoint_dir=ckpt, **kw)
run = time.perf_counter() - t0
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({"side": side, "points": side * side, "chunk_size": chunk, "run_s": run,
                  "points_per_s": side * side / run, "rss_after_compile_mib": rss_before,
                  "peak_rss_mib": peak, "status": pm.summary()}))
"""


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sides", type=int, nargs="+", default=[200, 500, 1000, 1414])
    ap.add_argument("--chunk-size", type=int, default=20000)
    ap.add_argument("--out", default=os.path.join(HERE, "results"))
    a = ap.parse_args()
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    rows = []
    for s in a.sides:
        with tempfile.TemporaryDirectory() as d:
            r = subprocess.run(
                [sys.executable, "-c", WORKER, str(s), str(a.chunk_size), d],
                env=env,
                capture_output=True,
                text=True,
            )
        if r.returncode != 0:
            sys.exit(r.stderr[-3000:])
        rows.append(json.loads(r.stdout.strip().splitlines()[-1]))
        print(json.dumps(rows[-1]), file=sys.stderr)
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "memory.json"), "w") as f:
        json.dump(rows, f, indent=2)
    lines = [
        "# Isochron-map memory (CPU, 2 host devices)",
        "",
        f"Van der Pol mu = 1 on [-3, 3]^2, rtol 1e-7, phase_tol 1e-6, chunk_size {a.chunk_size},"
        " checkpoints on; one fresh process per grid. Peak RSS includes the JAX runtime and"
        " compiled kernels (the 'after compile' column).",
        "",
        "| grid | points | time | points/s | RSS after compile | peak RSS | growth per point |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        growth = (r["peak_rss_mib"] - r["rss_after_compile_mib"]) * 2**20 / r["points"]
        conv = r["status"].get("CONVERGED", 0)
        lines.append(
            f"| {r['side']} x {r['side']} | {r['points']} ({conv} converged) | {r['run_s']:.1f} s"
            f" | {r['points_per_s']:.0f} | {r['rss_after_compile_mib']:.0f} MiB"
            f" | {r['peak_rss_mib']:.0f} MiB | {growth:.0f} B |"
        )
    md = "\n".join(lines) + "\n"
    with open(os.path.join(a.out, "memory.md"), "w") as f:
        f.write(md)
    print(md)


if __name__ == "__main__":
    main()
