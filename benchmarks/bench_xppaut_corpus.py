"""Benchmark: every .ode file of XPPAUT's own example corpus through find_limit_cycle.

For each file shipped in xpplab's ``examples/`` that jp.load_ode accepts, in its own process
with a per-file timeout:

- jaxphase: ``find_limit_cycle(jp.load_ode(file), throw=False)`` with the defaults; its status
  and period (a ValueError, e.g. for a t-dependent right-hand side, is reported as a refusal);
- XPPAUT (xpplab: XPPAUT 8's C engine, the file's own method and dt, ``bound`` and ``maxstor``
  raised): ``limit_cycle()``'s period from upward mid-range crossings of the first variable
  after the file's ``total`` as transient;
- scipy (LSODA, rtol = atol = 1e-10) on the loaded vector field (the jaxphase translation of
  the file, evaluated through numpy: it checks the cycle, not the parser, which XPPAUT checks):
  the intervals of upward mid-range crossings of the first variable after a transient of the
  file's ``total``; "regular" where the last four agree to 1e-6.

A jaxphase SUCCESS is checked independently of jaxphase's own numbers, with scipy at rtol 1e-10
from the returned ``y0``: it must close at ``T`` (``|phi_T(y0) - y0|`` below 1e-6 of each
component's range on the orbit) and not at ``T/k`` for k = 2..64 (minimal period), and the file
must not read ``t``. Any SUCCESS failing this is a *wrong SUCCESS*: the script exits 1.

xpplab is GPL and not a jaxphase dependency: ``pip install xpplab``.
Run: python benchmarks/bench_xppaut_corpus.py [file.ode ...] [--timeout S] [--jobs N] [--resume | --retry] [--jaxphase-only] | --table
(writes benchmarks/results/xppaut-corpus.md and .json; named files replace their rows;
``--resume`` skips files that already have a row, ``--retry`` also reruns timeouts and crashes;
``--table`` rewrites the .md from the .json; ``--jaxphase-only`` skips the XPPAUT and scipy
reference runs, for files whose references alone exceed the limit, keeping those an earlier
run of the file finished; a SUCCESS is still verified by scipy from its y0). Files that
jp.load_ode refuses are found in one process first (one JAX import, not one per file).
"""

from __future__ import annotations

import concurrent.futures
import json
import os
import subprocess
import sys
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
# The checkout this script is in, not an installed jaxphase (sys.path[0] is benchmarks/).
sys.path.insert(0, os.path.dirname(HERE))
RESULTS = os.path.join(HERE, "results")
TIMEOUT_S = 300


def _examples():
    import xpplab

    d = os.path.join(os.path.dirname(xpplab.__file__), "examples")
    return d, sorted(f for f in os.listdir(d) if f.endswith(".ode"))


# -- one file (child process) -------------------------------------------------------------------


def _crossing_periods(ts, x):
    mid = 0.5 * (x.min() + x.max())
    g0, g1 = x[:-1] - mid, x[1:] - mid
    i = (g0 < 0) & (g1 >= 0)
    tc = ts[:-1][i] + (ts[1:] - ts[:-1])[i] * (-g0[i] / (g1[i] - g0[i]))
    return tc


def _scipy_field(model):
    import jax
    import numpy as np

    f = jax.jit(lambda y: model.vector_field(0.0, y, None))
    return lambda t, y: np.asarray(f(y))


def _scipy_side(model, total):
    import numpy as np
    from scipy.integrate import solve_ivp

    fn = _scipy_field(model)
    y0 = np.asarray(model.default_y0)
    # LSODA: stiff files (fieldnoy.ode) switch to BDF; DOP853 took minutes on them.
    tight = dict(method="LSODA", rtol=1e-10, atol=1e-10)
    s = solve_ivp(fn, (0, total), y0, **tight)
    if s.status != 0:
        return {"scipy": f"failed: {s.message}"}, fn
    y = s.y[:, -1]
    s = solve_ivp(fn, (0, total), y, dense_output=True, **tight)
    if s.status != 0:
        return {"scipy": f"failed: {s.message}"}, fn
    ts = np.linspace(0, total, 200_001)
    x = s.sol(ts)[0]
    if np.ptp(x) < 1e-8 * (1 + np.abs(x).max()):
        return {"scipy": "equilibrium"}, fn
    tc = _crossing_periods(ts, x)
    if len(tc) < 6:
        return {"scipy": f"{len(tc)} crossings"}, fn
    d = np.diff(tc)[-4:]
    regular = np.ptp(d) <= 1e-6 * d.mean()
    return {"scipy_period": float(d.mean()), "scipy": "regular" if regular else "irregular"}, fn


def _verify(fn, cycle):
    """scipy at rtol 1e-10 from the returned y0: closes at T, not at T/k (k = 2..64)."""
    import numpy as np
    from scipy.integrate import solve_ivp

    T, y0 = float(cycle.period), np.asarray(cycle.y0)
    st = np.asarray(cycle.states)
    ptp = np.ptp(st, axis=0)
    scale = np.where(ptp > 1e-9 * ptp.max(), ptp, ptp.max())
    ks = np.arange(64, 1, -1)
    s = solve_ivp(fn, (0, T), y0, method="LSODA", rtol=1e-10, atol=1e-10, t_eval=np.r_[T / ks, T])
    if s.status != 0:
        return False, f"scipy failed: {s.message}"
    d = np.max(np.abs(s.y.T - y0) / scale, axis=1)
    if d[-1] > 1e-6:
        return False, f"does not close at T (scaled {d[-1]:.2e})"
    if np.any(d[:-1] <= 1e-6):
        k = int(ks[np.argmax(d[:-1] <= 1e-6)])
        return False, f"closes at T/{k}: not the minimal period"
    return True, f"closes to {d[-1]:.1e}"


def _xppaut_side(path, total):
    import xpplab

    m = xpplab.load(path)
    try:
        m.set(bound=1e9, maxstor=2_000_000)
        per, _ = m.limit_cycle(transient=total)
        return {"xppaut_period": float(per)}
    except Exception as e:  # noqa: BLE001 - XPPAUT's own failure is a row of the table
        return {"xppaut": f"{type(e).__name__}: {str(e).splitlines()[0][:80]}"}
    finally:
        m.close()


def run_one(path, references=True):
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxphase as jp

    row = {"file": os.path.basename(path)}
    try:
        model = jp.load_ode(path)
    except Exception as e:  # noqa: BLE001
        row["load"] = f"{type(e).__name__}: {str(e).splitlines()[0][:100]}"
        return row
    row["load"] = "ok"
    # Not flows with a cycle to compare: a map (its MapCycle: tests/test_ode_maps.py), a file
    # with wiener noise (XPPAUT's runs are noisy; its deterministic part: test_ode_noise.py).
    if isinstance(model, jp.AbstractNoisyOscillator):
        row["status"] = "SKIPPED (wiener noise)"
        return row
    if model.kind == "map":
        row["status"] = "SKIPPED (map)"
        return row
    # Kinds whose cycle is not a closed orbit of the smooth field, so the scipy referee below
    # (the loaded vector field, no events) cannot check them: resets (their own reference is a
    # scipy event loop: tests/test_reset.py) and delay equations (scipy per segment and
    # XPPAUT's own runs: tests/test_delay.py), Volterra models (no cycle: tests/test_volterra.py).
    if model.kind in ("reset", "delay", "volterra"):
        row["status"] = f"SKIPPED ({model.kind} kind)"
        return row
    total = float(model.period_hint)
    if references:
        t0 = time.perf_counter()
        row.update(_xppaut_side(path, total))
        row["xppaut_s"] = round(time.perf_counter() - t0, 1)
        t0 = time.perf_counter()
        try:
            ref, fn = _scipy_side(model, total)
        except Exception as e:  # noqa: BLE001
            ref, fn = {"scipy": f"{type(e).__name__}"}, None
        row.update(ref)
        row["scipy_s"] = round(time.perf_counter() - t0, 1)
    else:
        # --jaxphase-only: files whose reference sides alone take longer than the per-file
        # limit (kuramot100*.ode); a SUCCESS is still checked with scipy from its y0 below.
        row["xppaut"] = row["scipy"] = "not run (--jaxphase-only)"
        fn = _scipy_field(model)
    print(json.dumps(row), file=sys.stderr, flush=True)  # the reference sides, if jaxphase hangs
    t0 = time.perf_counter()
    try:
        cycle = jp.find_limit_cycle(model, throw=False)
        row["status"] = jp.CycleStatus(int(cycle.status)).name
        row["period"] = float(cycle.period)
        row["multipliers"] = [abs(complex(m)) for m in cycle.floquet_multipliers[:3]]
        row["norm_err"] = float(cycle.normalisation_error)
    except ValueError as e:
        row["status"] = "REFUSED"
        row["message"] = str(e).splitlines()[0][:120]
    row["time_s"] = round(time.perf_counter() - t0, 1)
    if row.get("status") == "SUCCESS":
        ok, why = _verify(fn, cycle) if fn is not None else (False, "no scipy field")
        row["verified"], row["check"] = ok, why
    return row


# -- the table (parent) -------------------------------------------------------------------------


def _fmt(x):
    return f"{x:.8g}" if isinstance(x, float) else ("" if x is None else str(x))


def table(rows):
    lines = [
        "# XPPAUT's example corpus through find_limit_cycle (defaults)",
        "",
        "Generated by benchmarks/bench_xppaut_corpus.py. XPPAUT: xpplab's `limit_cycle()` after "
        "the file's `total` as transient; scipy: LSODA rtol 1e-10 on the loaded field, mean of "
        "the last four mid-crossing intervals of the first variable. A SUCCESS is verified with "
        "scipy from its y0 (closes at T, not at T/k, k <= 64).",
        "",
        "| file | XPPAUT period | scipy | jaxphase status | jaxphase period | check | s |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if r.get("load") != "ok":
            continue
        xpp = _fmt(r.get("xppaut_period", r.get("xppaut")))
        sp = r.get("scipy", "")
        if "scipy_period" in r:
            sp = f"{r['scipy_period']:.8g} ({sp})"
        status = r.get("status", r.get("error", ""))
        if status == "REFUSED":
            status = f"REFUSED: {r.get('message', '')}"
        check = r.get("check", "")
        if r.get("verified") is False:
            check = f"**WRONG SUCCESS**: {check}"
        per = r.get("period") if r.get("status") not in (None, "REFUSED") else None
        lines.append(
            f"| {r['file']} | {xpp} | {sp} | {status} | {_fmt(per)} | {check} | "
            f"{_fmt(r.get('time_s'))} |"
        )
    loaded = [r for r in rows if r.get("load") == "ok"]
    counts = {}
    for r in loaded:
        key = r.get("status") or ("timeout" if "timeout" in r.get("error", "") else "crash")
        counts[key] = counts.get(key, 0) + 1
    wrong = [r["file"] for r in loaded if r.get("verified") is False]
    lines += [
        "",
        f"{len(loaded)} files load: "
        + ", ".join(f"{k} {v}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1]))
        + f". Wrong SUCCESS: {len(wrong)}"
        + (f" ({', '.join(wrong)})" if wrong else "")
        + ".",
        "A timeout is this run's per-file limit on a shared, loaded machine (every file in its own "
        "process, compilation included): no answer within it, which is not a wrong answer.",
    ]
    skipped = [r for r in rows if r.get("load") != "ok"]
    lines += ["", f"{len(skipped)} files do not load (jp.load_ode refuses them):", ""]
    lines += [f"- {r['file']}: {r.get('load', r.get('error', ''))}" for r in skipped]
    return "\n".join(lines) + "\n"


def _prefilter(d, files, rows):
    """Rows for the files that jp.load_ode refuses, in this process; the loadable ones back."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxphase as jp

    keep = []
    for f in files:
        try:
            jp.load_ode(os.path.join(d, f))
        except Exception as e:  # noqa: BLE001 - a refusal is a row of the table
            rows[f] = {"file": f, "load": f"{type(e).__name__}: {str(e).splitlines()[0][:100]}"}
            continue
        keep.append(f)
    return keep


def main(argv):
    timeout = TIMEOUT_S
    if "--timeout" in argv:
        i = argv.index("--timeout")
        timeout = float(argv[i + 1])
        argv = argv[:i] + argv[i + 2 :]
    jobs = 1
    if "--jobs" in argv:
        i = argv.index("--jobs")
        jobs = int(argv[i + 1])
        argv = argv[:i] + argv[i + 2 :]
    resume, retry = "--resume" in argv, "--retry" in argv
    argv = [a for a in argv if a not in ("--resume", "--retry")]
    if argv and argv[0] == "--table":  # re-render the .md from the .json, nothing run
        out_json = os.path.join(RESULTS, "xppaut-corpus.json")
        rows = sorted(json.load(open(out_json)), key=lambda r: r["file"])
        with open(os.path.join(RESULTS, "xppaut-corpus.md"), "w") as fh:
            fh.write(table(rows))
        return 0
    only = "--jaxphase-only" in argv
    argv = [a for a in argv if a != "--jaxphase-only"]
    if argv and argv[0] == "--one":
        print(json.dumps(run_one(argv[1], references=not only)))
        return 0
    try:
        d, files = _examples()
    except ImportError:
        print("bench_xppaut_corpus: skipped: xpplab is not installed; pip install xpplab")
        return 0
    if argv:
        files = [os.path.basename(a) for a in argv]
    os.makedirs(RESULTS, exist_ok=True)
    out_json = os.path.join(RESULTS, "xppaut-corpus.json")
    rows = {}
    if os.path.exists(out_json):
        rows = {r["file"]: r for r in json.load(open(out_json))}
    rows.pop("--help", None)  # an early run read its options as a file name
    if resume or retry:
        files = [f for f in files if f not in rows or (retry and "error" in rows[f])]
    files = _prefilter(d, files, rows)
    lock = threading.Lock()

    def one(f):
        t0 = time.perf_counter()
        try:
            p = subprocess.run(
                [sys.executable, __file__, "--one", os.path.join(d, f)]
                + (["--jaxphase-only"] if only else []),
                capture_output=True,
                text=True,
                timeout=timeout,
            )
            lines = [ln for ln in p.stdout.splitlines() if ln.startswith("{")]
            row = json.loads(lines[-1]) if lines else {"file": f, "load": "ok", "error": "crash"}
            if not lines:
                row["error"] = "crash: " + (p.stderr.strip().splitlines() or [""])[-1][:100]
        except subprocess.TimeoutExpired as e:
            row = {"file": f, "load": "ok", "error": f"timeout ({timeout:.0f} s)"}
            # The reference sides' row, where the child got past them (jaxphase timed out).
            err = e.stderr.decode() if isinstance(e.stderr, bytes) else (e.stderr or "")
            done = [ln for ln in err.splitlines() if ln.startswith("{")]
            if done:
                row = {**json.loads(done[-1]), **row}
        with lock:
            if only:
                # The reference sides an earlier full run of this file did finish (its row,
                # even a timed-out one, keeps them) stand in for those not run now.
                ref = ("xppaut", "xppaut_period", "xppaut_s", "scipy", "scipy_period", "scipy_s")
                old = {k: v for k, v in rows.get(f, {}).items() if k in ref}
                ran = lambda v: not (isinstance(v, str) and v.startswith("not run"))
                if old and all(ran(v) for v in old.values()):
                    row = {**{k: v for k, v in row.items() if k not in ref}, **old}
                    row["references"] = "from an earlier full run"
            rows[f] = row
            print(
                f,
                row.get("status", row.get("error", row.get("load"))),
                f"{time.perf_counter() - t0:.0f}s",
                flush=True,
            )
            out = sorted(rows.values(), key=lambda r: r["file"])
            json.dump(out, open(out_json, "w"), indent=1)
            with open(os.path.join(RESULTS, "xppaut-corpus.md"), "w") as fh:
                fh.write(table(out))

    # Each file in its own process; --jobs N runs N at a time.
    with concurrent.futures.ThreadPoolExecutor(max_workers=jobs) as pool:
        list(pool.map(one, files))
    wrong = [r["file"] for r in rows.values() if r.get("verified") is False]
    if wrong:
        print("WRONG SUCCESS:", ", ".join(wrong))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
