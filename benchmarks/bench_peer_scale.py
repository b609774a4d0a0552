"""jaxphase against the hand-written C peer (benchmarks/peer_kernel.c) on bigger grids, in the
same process, interleaved: Van der Pol mu = 1 on [-3, 3]^2 at the benchmark settings.

Usage: PYTHONPATH=. python benchmarks/bench_peer_scale.py [--sides 200 800] [--repeats 2]
Prints one JSON line per grid (times are minima over the repeats; load = 1-minute average).
"""

import argparse
import json
import os
import sys
import time

import numpy as np

import jaxphase as jp

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _peer import Peer  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sides", type=int, nargs="+", default=[200, 800])
    ap.add_argument("--repeats", type=int, default=2)
    a = ap.parse_args()
    model = jp.VanDerPol(1.0)
    cycle = jp.find_limit_cycle(model)
    peer = Peer(model, cycle)
    kw = dict(rtol=1e-7, atol=1e-7, phase_tol=1e-6)
    jp.isochron_map(model, cycle, (-3, 3), (-3, 3), 200, progress=False, **kw)  # compile
    for side in a.sides:
        g = np.linspace(-3, 3, side)
        grid = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
        tj, tp = [], []
        for _ in range(a.repeats):
            t0 = time.perf_counter()
            pm = jp.isochron_map(model, cycle, (-3, 3), (-3, 3), side, progress=False, **kw)
            tj.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            ph, st, _, _ = peer(grid, **kw)
            tp.append(time.perf_counter() - t0)
        mine = np.asarray(pm.phase).reshape(-1)
        ok = np.isfinite(mine) & np.isfinite(ph)
        diff = np.abs((mine[ok] - ph[ok] + np.pi) % (2 * np.pi) - np.pi)
        out = {
            "side": side,
            "jaxphase_s": min(tj),
            "c_peer_s": min(tp),
            "ratio": min(tj) / min(tp),
            "max_diff_rad": float(diff.max()),
            "jaxphase_status": pm.summary(),
            "c_peer_converged": int(np.sum(st == 0)),
            "load_1min": os.getloadavg()[0],
        }
        print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
