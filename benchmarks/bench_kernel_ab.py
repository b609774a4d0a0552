"""A/B timing of the 200 x 200 Van der Pol map at the benchmark settings in a fresh process.

Run it from the root of each checkout to compare two versions of jaxphase in the same window:
``PYTHONPATH=. python benchmarks/bench_kernel_ab.py [all]`` (``all``: shard over the devices).
Prints the first call, the steady time (best of 3) and the max error against a 1e-12 map.
"""

import json
import sys
import time

import numpy as np

import jaxphase as jp


def main():
    m = jp.VanDerPol(1.0)
    c = jp.find_limit_cycle(m)
    kw = dict(rtol=1e-7, atol=1e-7, phase_tol=1e-6)
    if len(sys.argv) > 1 and sys.argv[1] == "all":
        kw["devices"] = "all"
    grid = dict(xlim=(-3, 3), ylim=(-3, 3), shape=200, progress=False)
    t1 = time.perf_counter()
    pm = jp.isochron_map(m, c, **grid, **kw)
    first = time.perf_counter() - t1
    ts = []
    for _ in range(3):
        a = time.perf_counter()
        pm = jp.isochron_map(m, c, **grid, **kw)
        ts.append(time.perf_counter() - a)
    ref = jp.isochron_map(m, c, **grid, rtol=1e-12, atol=1e-12, phase_tol=1e-12)
    ok = np.isfinite(pm.phase) & np.isfinite(ref.phase)
    err = np.abs((np.asarray(pm.phase) - np.asarray(ref.phase) + np.pi) % (2 * np.pi) - np.pi)
    out = {
        "first_call_s": first,
        "steady_min_s": min(ts),
        "max_err_rad": float(err[ok].max()),
        "summary": pm.summary(),
        "jaxphase": jp.__file__,
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
