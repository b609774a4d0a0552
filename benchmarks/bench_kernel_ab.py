"""A/B timing of the 200 x 200 Van der Pol map at the benchmark settings in a fresh process: run it from the root of each checkout to compare (PYTHONPATH=. python benchmarks/bench_kernel_ab.py [all]); prints first call, steady time and max error against a 1e-12 map."""

import time, sys, json, numpy as np

t0 = time.perf_counter()
import jaxphase as jp

m = jp.VanDerPol(1.0)
c = jp.find_limit_cycle(m)
kw = dict(rtol=1e-7, atol=1e-7, phase_tol=1e-6)
dev = sys.argv[1] if len(sys.argv) > 1 else None
if dev == "all":
    kw["devices"] = "all"
t1 = time.perf_counter()
pm = jp.isochron_map(m, c, (-3, 3), (-3, 3), 200, progress=False, **kw)
t2 = time.perf_counter()
ts = []
for _ in range(3):
    a = time.perf_counter()
    pm = jp.isochron_map(m, c, (-3, 3), (-3, 3), 200, progress=False, **kw)
    ts.append(time.perf_counter() - a)
ref = jp.isochron_map(
    m, c, (-3, 3), (-3, 3), 200, progress=False, rtol=1e-12, atol=1e-12, phase_tol=1e-12
)
ok = np.isfinite(pm.phase) & np.isfinite(ref.phase)
err = np.abs((np.asarray(pm.phase) - np.asarray(ref.phase) + np.pi) % (2 * np.pi) - np.pi)[ok]
print(
    json.dumps(
        {
            "first_call": t2 - t1,
            "steady_min": min(ts),
            "steady": ts,
            "max_err": float(err.max()),
            "summary": pm.summary(),
            "ref_summary": ref.summary(),
            "file": jp.__file__,
        }
    )
)
