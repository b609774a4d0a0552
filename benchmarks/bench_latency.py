"""Benchmark: time to the first answer (compile latency) of jaxphase's entry points.

Each entry point of issue 14's target list runs in a fresh Python process, twice: first with a
fresh, empty persistent compilation cache (``JAXPHASE_CACHE_DIR`` = a new temporary folder:
"cold", everything is compiled), then again with the same folder ("warm", the kernels are read
back). The wall time is the whole process, interpreter start and ``import jaxphase`` included,
as a user typing the command waits for it.

Inside each process a small probe (no effect on the result) records, from JAX's own hooks:

- the persistent cache's hits and misses (``jax.monitoring`` events, as tests/test_config.py);
- every compiled XLA module that was *not* written to the cache, and why (host callbacks, or
  compiled faster than ``jax_persistent_cache_min_compile_time_secs``), by wrapping JAX's
  private ``jax._src.compiler._cache_write`` (benchmark-only; it is the one place that decides);
- the compile time of every module compiled (the profile of a cold run: which kernels dominate).

The machine is shared (2 cores, other engineers' jobs): ``uptime``'s load average is recorded
before and after every entry, and the times are upper bounds for a quiet machine.

Run: python benchmarks/bench_latency.py [--only NAME,...] [--skip-figures] [--repeat-warm K]
(writes benchmarks/results/latency.md and latency.json; ``--profile`` adds the 8 slowest
modules of each cold run to the Markdown).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

# The probe: runs one entry point, then prints one JSON line "LATENCY {...}" on stdout.
_PROBE = r"""
import json, os, sys, time
import jax, jax.monitoring
from jax._src import compiler as _compiler

stats = {"hits": 0, "misses": 0, "modules": []}

def _listen(event, **kw):
    if event == "/jax/compilation_cache/cache_hits":
        stats["hits"] += 1
    elif event == "/jax/compilation_cache/cache_misses":
        stats["misses"] += 1

jax.monitoring.register_event_listener(_listen)
stats["durations"] = {}

def _duration(event, secs, fun_name="?", **kw):
    if event.startswith("/jax/core/compile/"):
        key = event.rsplit("/", 1)[-1].replace("_duration", "")
        d = stats["durations"].setdefault(key, {})
        d[fun_name] = round(d.get(fun_name, 0.0) + float(secs), 3)

jax.monitoring.register_event_duration_secs_listener(_duration)
_write = _compiler._cache_write

def _cache_write(cache_key, compile_time_secs, module_name, backend, executable, host_callbacks):
    min_t = jax.config.jax_persistent_cache_min_compile_time_secs
    why = ("host callbacks" if host_callbacks
           else "fast" if compile_time_secs < min_t else "stored")
    stats["modules"].append([module_name, round(float(compile_time_secs), 3), why])
    return _write(cache_key, compile_time_secs, module_name, backend, executable, host_callbacks)

_compiler._cache_write = _cache_write
kind, rest = sys.argv[1], sys.argv[2:]
t0 = time.perf_counter()
if kind == "cli":
    from jaxphase.cli import main
    rc = main(rest)
else:  # a Python snippet
    rc = 0
    exec(compile(rest[0], "<entry>", "exec"), {})
stats["rc"] = int(rc or 0)
from jaxphase import _aot
stats["exported_kernels"] = dict(_aot.stats)  # traced and stored / read back / not eligible
stats["in_process_s"] = round(time.perf_counter() - t0, 3)
sys.stdout.flush()
print("LATENCY " + json.dumps(stats))
if kind == "cli":  # as the `jaxphase` command ends (jaxphase.cli.entry): no interpreter teardown
    from jaxphase.cli import end_now
    end_now(stats["rc"])
"""

# Notebook 02's gradient query: d/dmu of max_theta Z_x(theta) through find_limit_cycle and the
# adjoint PRC, one jitted value_and_grad (the notebook's cell, N = 64 phases): throw=False with
# the statuses returned beside the value (has_aux) and checked after the call, as the notebook
# does. The throw=True variant (a host callback inside the caller's jit, which the persistent
# cache does not keep) is timed too.
_GRAD = r"""
import jax, jax.numpy as jnp, jaxphase as jp
N = 64
THETA_FINE = jnp.linspace(0.0, 2 * jnp.pi, 1025)[:-1]
def max_zx(mu):
    m = jp.VanDerPol(mu)
    c = jp.find_limit_cycle(m, throw=False)
    prc = jp.phase_response(m, c, num_points=N)
    return jnp.max(prc.evaluate(THETA_FINE)[:, 0]), (c.status, prc.status)
(f, (cs, ps)), g = jax.jit(jax.value_and_grad(max_zx, has_aux=True))(jnp.asarray(1.0))
assert int(cs) == 0 and bool((ps == 0).all())
print("max Z_x", float(f), "d/dmu", float(g))
"""
_GRAD_THROW = r"""
import jax, jax.numpy as jnp, jaxphase as jp
N = 64
THETA_FINE = jnp.linspace(0.0, 2 * jnp.pi, 1025)[:-1]
def max_zx(mu):
    m = jp.VanDerPol(mu)
    c = jp.find_limit_cycle(m)
    return jnp.max(jp.phase_response(m, c, num_points=N).evaluate(THETA_FINE)[:, 0])
f, g = jax.jit(jax.value_and_grad(max_zx))(jnp.asarray(1.0))
print("max Z_x", float(f), "d/dmu", float(g))
"""

# Issue 14's own map measurement ("the 200 x 200 Van der Pol map 8-13 s first call"): the map's
# first call in a fresh process, after the import and the limit cycle, timed inside the process
# (the "INNER_S" line; the table shows it, and the whole process beside it).
_MAP_FIRST = r"""
import time
import numpy as np, jaxphase as jp
m = jp.VanDerPol(1.0)
c = jp.find_limit_cycle(m)
t = time.perf_counter()
pm = jp.isochron_map(m, c, (-3.0, 3.0), (-3.0, 3.0), 200, progress=False)
np.asarray(pm.phase)
print("INNER_S", time.perf_counter() - t)
"""

# name, kind, arguments ("{out}" is a fresh temporary folder), warm target (s), today's cold
# time from issue 14 (s, upper end of the range; the cold target is a third of it).
ENTRIES = [
    ("cycle van-der-pol", "cli", ["cycle", "--model", "van-der-pol", "--json"], 3.0, None),
    (
        "isochrons --grid 200 (the README's main job)",
        "cli",
        [
            "isochrons",
            "--model",
            "van-der-pol",
            "--grid",
            "200",
            "--xlim",
            "-3",
            "3",
            "--ylim",
            "-3",
            "3",
            "--no-progress",
            "--out",
            "{out}",
        ],
        6.0,
        13.0,
    ),
    ("isochron_map 200 x 200: the map's own first call", "py", [_MAP_FIRST], None, 13.0),
    (
        "cycle belt-friction mode=event",
        "cli",
        ["cycle", "--model", "belt-friction", "--param", "mode=event", "--json"],
        4.0,
        36.0,
    ),
    (
        "return-times --cycles 1200",
        "cli",
        ["return-times", "--cycles", "1200", "--json"],
        4.0,
        16.0,
    ),
    (
        "PRC gradient query (notebook 02: throw=False, statuses checked after)",
        "py",
        [_GRAD],
        5.0,
        81.0,
    ),
    ("PRC gradient query, find_limit_cycle(throw=True) inside jit", "py", [_GRAD_THROW], 5.0, 81.0),
    ("figures --quick", "cli", ["figures", "--quick", "--out", "{out}"], 60.0, 168.0),
]
# The gradient query's cold target is absolute (issue 14: <= 20 s), not a third of today's.
COLD_TARGET = {
    "PRC gradient query (notebook 02: throw=False, statuses checked after)": 20.0,
    "PRC gradient query, find_limit_cycle(throw=True) inside jit": 20.0,
}


def uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    except OSError:
        return "?"


def load1() -> float:
    return os.getloadavg()[0]


def run_entry(kind, args, cache, workdir):
    out = tempfile.mkdtemp(dir=workdir)
    args = [a.replace("{out}", out) for a in args]
    env = dict(os.environ, JAXPHASE_CACHE_DIR=cache, PYTHONPATH=ROOT)
    env.pop("XLA_FLAGS", None)
    before = load1()
    t0 = time.perf_counter()
    p = subprocess.run(
        [sys.executable, "-c", _PROBE, kind, *args],
        env=env,
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - t0
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("LATENCY ")]
    stats = json.loads(lines[-1][8:]) if lines else {"rc": p.returncode}
    inner = [float(ln.split()[1]) for ln in p.stdout.splitlines() if ln.startswith("INNER_S ")]
    stats["inner_s"] = round(inner[-1], 2) if inner else None
    if p.returncode != 0:
        stats["stderr_tail"] = p.stderr[-1500:]
    mods = stats.get("modules", [])
    stats.update(
        wall_s=round(wall, 2),
        load1_before=round(before, 2),
        load1_after=round(load1(), 2),
        returncode=p.returncode,
        compile_s=round(sum(m[1] for m in mods), 2),
        phase_s={k: round(sum(v.values()), 2) for k, v in stats.get("durations", {}).items()},
        not_stored={why: sum(1 for m in mods if m[2] == why) for why in ("host callbacks", "fast")},
        not_stored_host_callback_modules=sorted({m[0] for m in mods if m[2] == "host callbacks"}),
    )
    return stats


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", help="comma-separated entry names (substring match)")
    ap.add_argument("--skip-figures", action="store_true")
    ap.add_argument("--repeat-warm", type=int, default=1, help="warm runs per entry (min kept)")
    ap.add_argument("--profile", action="store_true", help="list each cold run's slowest modules")
    ap.add_argument("--tag", default="", help="suffix of the result files (latency<tag>.md)")
    a = ap.parse_args()
    entries = ENTRIES
    if a.skip_figures:
        entries = [e for e in entries if not e[0].startswith("figures")]
    if a.only:
        keys = a.only.split(",")
        entries = [e for e in entries if any(k in e[0] for k in keys)]
    rows = []
    with tempfile.TemporaryDirectory() as work:
        for name, kind, args, warm_target, today in entries:
            cache = tempfile.mkdtemp(dir=work, prefix="cache-")
            up_before = uptime()
            cold = run_entry(kind, args, cache, work)
            warms = [run_entry(kind, args, cache, work) for _ in range(a.repeat_warm)]
            warm = min(warms, key=lambda s: s["wall_s"])
            cold_target = COLD_TARGET.get(name, today / 3 if today else None)
            row = dict(
                name=name,
                command=("jaxphase " + " ".join(args)) if kind == "cli" else "python snippet",
                cold=cold,
                warm=warm,
                warm_all_s=[w["wall_s"] for w in warms],
                warm_target_s=warm_target,
                cold_target_s=None if cold_target is None else round(cold_target, 1),
                uptime_before=up_before,
                uptime_after=uptime(),
            )
            rows.append(row)
            print(
                f"{name:36s} cold {cold['wall_s']:7.1f} s (rc {cold['returncode']}, "
                f"misses {cold.get('misses')}, host-callback modules "
                f"{cold['not_stored']['host callbacks']})   warm {warm['wall_s']:6.1f} s "
                f"(hits {warm.get('hits')}, misses {warm.get('misses')})   "
                f"load {cold['load1_before']}..{warm['load1_after']}",
                flush=True,
            )
    res = dict(
        machine=f"{platform.machine()}, {os.cpu_count()} cores, {platform.system()}",
        python=platform.python_version(),
        note="wall time of a fresh process incl. import; shared machine: upper bounds",
        entries=rows,
    )
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    base = os.path.join(HERE, "results", f"latency{a.tag}")
    with open(base + ".json", "w") as f:
        json.dump(res, f, indent=1)
    with open(base + ".md", "w") as f:
        f.write(markdown(res, a.profile))
    print("wrote", base + ".md")


def _ok(value, target):
    if target is None:
        return ""
    return " (met)" if value <= target else f" (target {target:g} s: missed)"


def markdown(res, profile):
    out = [
        "# Compile latency: time to the first answer",
        "",
        "Written by `python benchmarks/bench_latency.py`. Each entry is a fresh process (wall time",
        "including interpreter start and `import jaxphase`), first with an empty persistent",
        "compilation cache (cold), then again with the same cache folder (warm). Machine: "
        + res["machine"]
        + ", Python "
        + res["python"]
        + ".",
        "",
        "**The machine is shared** (2 cores, other people's jobs running): the 1-minute load",
        "average is given with each row and every time is an upper bound for a quiet machine.",
        "",
        "| entry point | cold (s) | warm (s) | compiled (s, cold) | cache misses cold / hits"
        " warm / misses warm | not cacheable (host callbacks) | exported kernels read warm"
        " | tracing warm (s) | load (1 min) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in res["entries"]:
        c, w = r["cold"], r["warm"]

        def cell(s, target):
            # An entry timed inside its process: that time (checked), the process's beside it.
            if s.get("inner_s") is not None:
                return f"{s['inner_s']:.1f}{_ok(s['inner_s'], target)} (process {s['wall_s']:.1f})"
            return f"{s['wall_s']:.1f}{_ok(s['wall_s'], target)}"

        out.append(
            f"| {r['name']} | {cell(c, r['cold_target_s'])} | "
            f"{cell(w, r['warm_target_s'])} | {c['compile_s']:.1f} | "
            f"{c.get('misses')} / {w.get('hits')} / {w.get('misses')} | "
            f"{c['not_stored']['host callbacks']} | "
            f"{w.get('exported_kernels', {}).get('loaded', '?')} | "
            f"{w.get('phase_s', {}).get('jaxpr_trace', 0):.1f} | "
            f"{c['load1_before']:.2f}-{w['load1_after']:.2f} |"
        )
    out += ["", "Commands:", ""]
    for r in res["entries"]:
        out.append(f"- {r['name']}: `{r['command']}`; `uptime` before: {r['uptime_before']}")
    failed = [r for r in res["entries"] if r["cold"]["returncode"] or r["warm"]["returncode"]]
    for r in failed:
        out += ["", f"**{r['name']} failed**: ```{r['cold'].get('stderr_tail', '')[-500:]}```"]
    if profile:
        out += ["", "## Profile of the cold runs (slowest compiled modules)", ""]
        out += [
            "Per cold run: the number of XLA modules compiled, the seconds spent in JAX tracing",
            "(jaxpr_trace; nested traces counted in each enclosing one too), lowering to MLIR",
            "and XLA compilation (backend_compile), and the slowest XLA compilations.",
            "",
        ]
        for r in res["entries"]:
            c = r["cold"]
            mods = sorted(c.get("modules", []), key=lambda m: -m[1])
            ph = c.get("phase_s", {})
            traces = sorted(
                c.get("durations", {}).get("jaxpr_trace", {}).items(), key=lambda kv: -kv[1]
            )
            out.append(
                f"- **{r['name']}**: {len(mods)} modules; trace {ph.get('jaxpr_trace', 0):.1f} s, "
                f"lower {ph.get('jaxpr_to_mlir_module', 0):.1f} s, "
                f"XLA {ph.get('backend_compile', 0):.1f} s. Slowest XLA: "
                + ", ".join(f"`{m[0]}` {m[1]:.1f} s" for m in mods[:6])
                + ". Slowest traces: "
                + ", ".join(f"`{k}` {v:.1f} s" for k, v in traces[:4])
            )
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    main()
