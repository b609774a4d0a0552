"""Benchmark: the user's own model against built-ins and XPPAUT, in fresh processes (issue 27).

Every row of issue 27's target table runs in a fresh Python process, first with an empty
persistent cache (``JAXPHASE_CACHE_DIR`` = a new folder: "cold", everything is traced, compiled
and stored), then again with the same folder ("warm"). Times are whole processes (interpreter
start and ``import jaxphase`` included), divided by a bare ``python -c "import jaxphase"``
measured in the same run (the minimum of 3). The ``.ode`` rows are compared with XPPAUT 8's
engine (``xpplab``, GPL, a benchmark peer only) on the same file in the same run: its cycle and
adjoint PRC in a fresh process, import included, as a user of XPPAUT waits for it.

Each jaxphase process also reports ``jaxphase._aot.stats`` (programs exported / loaded): a warm
row with ``exported > 0`` retraced something.

Rows (targets are ratios to the import, from issue 27):

- ``jaxphase prc --model ml1.ode`` (Morris–Lecar from XPPAUT's corpus): cold <= 5x, warm <= 2x;
- the same file with one ``par`` value edited, run after the original: <= 2x (no retracing);
- a script with the user's own ``ODEOscillator`` (a Hopf normal form): cycle + PRC, cold <= 5x,
  warm <= 2.5x; the same with a user subclass of ``AbstractOscillator``;
- the main job (``jaxphase isochrons --grid 200``): cold <= 5x, warm <= 2x;
- built-in ``jaxphase cycle --model van-der-pol``: cold <= 4x, warm <= 1.5x.

Run: python benchmarks/bench_user_models.py [--only NAME,...] [--repeat-warm K]
(writes benchmarks/results/user-models.md and user-models.json). The machine is shared: the load
average is recorded with every row, and times are upper bounds for a quiet machine.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)

from bench_latency import load1, run_entry, uptime  # noqa: E402

_HOPF_FN = r"""
import jax.numpy as jnp, jaxphase as jp
def hopf(t, y, p):
    x, v = y
    r2 = x * x + v * v
    return jnp.stack([x - p["w"] * v - r2 * x, p["w"] * x + v - r2 * v])
m = jp.ODEOscillator(hopf, {"w": 2.0}, y0=[0.5, 0.0])
c = jp.find_limit_cycle(m)
p = jp.phase_response(m, c)
assert int(c.status) == 0, c.status
print("period", float(c.period), "Z0 max", float(abs(p.Z).max()))
"""

_HOPF_CLASS = r"""
import jax.numpy as jnp, jaxphase as jp
class Hopf(jp.AbstractOscillator):
    omega: float = 2.0
    state_names = ("x", "v")
    def vector_field(self, t, y, args):
        x, v = y
        r2 = x * x + v * v
        return jnp.stack([x - self.omega * v - r2 * x, self.omega * x + v - r2 * v])
    @property
    def default_y0(self):
        return jnp.array([1.0, 0.0])
    @property
    def period_hint(self):
        return 2 * jnp.pi / self.omega
m = Hopf()
c = jp.find_limit_cycle(m)
p = jp.phase_response(m, c)
assert int(c.status) == 0, c.status
print("period", float(c.period), "Z0 max", float(abs(p.Z).max()))
"""

# XPPAUT on the same file, in a fresh process: load, limit cycle, adjoint PRC (the settings of
# benchmarks/bench_xppaut.py: RK4 at T/4000 after a 20-period transient).
_XPP = r"""
import sys, time
t0 = time.perf_counter()
import xpplab
m = xpplab.load(sys.argv[1])
try:
    guess = float(sys.argv[2])
    m.set(meth="rungekutta", dt=guess / 4000, bound=1e9, maxstor=1_000_000)
    per, _ = m.limit_cycle(transient=20 * guess)
    m.set(dt=per / 4000)
    m.phase_response(transient=20 * guess, period=per)
finally:
    m.close()
print("XPP", per, time.perf_counter() - t0)
"""


def _ml1() -> str | None:
    try:
        import xpplab
    except ImportError:
        return None
    p = os.path.join(os.path.dirname(xpplab.__file__), "examples", "ml1.ode")
    return p if os.path.exists(p) else None


def _bare_import(workdir, repeat=3):
    env = dict(os.environ, PYTHONPATH=ROOT, JAXPHASE_CACHE_DIR=os.path.join(workdir, "imp"))
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "import jaxphase"], env=env, check=True, cwd=ROOT)
        times.append(time.perf_counter() - t0)
    return min(times), times


def _xppaut(path, guess):
    t0 = time.perf_counter()
    p = subprocess.run(
        [sys.executable, "-c", _XPP, path, str(guess)], capture_output=True, text=True
    )
    wall = time.perf_counter() - t0
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("XPP ")]
    if p.returncode or not line:
        return {"wall_s": round(wall, 2), "error": p.stderr[-500:]}
    _, per, inner = line[-1].split()
    return {"wall_s": round(wall, 2), "period": float(per), "in_process_s": round(float(inner), 2)}


def _edit_in_place(path):
    """Edit one ``par`` value of the file in place, as a user does between two runs: ``i=.2`` ->
    ``i=.21`` (issue 27's case) where present, else the first parameter's value times 1.01.
    (The file keeps its name: the model's name is part of its stored program's key.)"""
    with open(path) as f:
        text = f.read()
    if "i=.2," in text:
        text = text.replace("i=.2,", "i=.21,", 1)
    else:
        out, done = [], False
        for line in text.splitlines():
            s = line.strip()
            if not done and s.lower().startswith(("par ", "p ", "param ")):
                name, eq, val = s.partition(" ")[2].split(",")[0].partition("=")
                if eq:
                    new = repr(float(val) * 1.01 if float(val) else 0.01)
                    line = line.replace(f"{name}={val}", f"{name}={new}", 1)
                    done = True
            out.append(line)
        text = "\n".join(out) + "\n"
    with open(path, "w") as f:
        f.write(text)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", help="comma-separated row names (substring match)")
    ap.add_argument("--repeat-warm", type=int, default=2, help="warm runs per row (min kept)")
    a = ap.parse_args()
    ml1 = _ml1()
    rows = []
    with tempfile.TemporaryDirectory() as work:
        imp, imp_all = _bare_import(work)
        print(f"bare import {imp:.2f} s ({', '.join(f'{t:.2f}' for t in imp_all)})", flush=True)
        entries = []
        if ml1:
            local = os.path.join(work, "ml1.ode")
            shutil.copy(ml1, local)
            entries.append(
                ("prc ml1.ode", "cli", ["prc", "--model", local, "--out", "{out}"], 5, 2)
            )
        entries += [
            ("own ODEOscillator: cycle + PRC", "py", [_HOPF_FN], 5, 2.5),
            ("own subclass: cycle + PRC", "py", [_HOPF_CLASS], 5, 2.5),
            (
                "main job: isochrons --grid 200",
                "cli",
                ["isochrons", "--model", "van-der-pol", "--grid", "200", "--xlim", "-3", "3"]
                + ["--ylim", "-3", "3", "--no-progress", "--out", "{out}"],
                5,
                2,
            ),
            ("built-in cycle van-der-pol", "cli", ["cycle", "--model", "van-der-pol"], 4, 1.5),
        ]
        if a.only:
            keys = a.only.split(",")
            entries = [e for e in entries if any(k in e[0] for k in keys)]
        for name, kind, args, cold_t, warm_t in entries:
            cache = tempfile.mkdtemp(dir=work, prefix="cache-")
            up = uptime()
            cold = run_entry(kind, args, cache, work)
            warms = [run_entry(kind, args, cache, work) for _ in range(a.repeat_warm)]
            warm = min(warms, key=lambda s: s["wall_s"])
            row = dict(
                name=name,
                command=("jaxphase " + " ".join(args)) if kind == "cli" else "python snippet",
                cold=cold,
                warm=warm,
                cold_target_x=cold_t,
                warm_target_x=warm_t,
                uptime=up,
                import_s=round(imp, 3),
            )
            if name.startswith("prc ml1"):
                row["xppaut"] = _xppaut(args[2], 40.0)
                _edit_in_place(args[2])
                row["edited"] = run_entry("cli", args, cache, work)
                row["edited_target_x"] = 2
            rows.append(row)
            msg = f"{name:34s} cold {cold['wall_s']:6.1f} s  warm {warm['wall_s']:6.1f} s"
            if "edited" in row:
                msg += f"  edited {row['edited']['wall_s']:6.1f} s"
                msg += f"  XPPAUT {row['xppaut']['wall_s']:6.1f} s"
            print(msg + f"  load {load1():.2f}", flush=True)
    base = os.path.join(HERE, "results", "user-models")
    if a.only and os.path.exists(base + ".json"):
        # A partial rerun keeps the other rows of the last full run (each with its own import).
        with open(base + ".json") as f:
            old = json.load(f)["rows"]
        names = {r["name"] for r in rows}
        order = [r["name"] for r in old]
        rows = [r for r in old if r["name"] not in names] + rows
        rows.sort(key=lambda r: order.index(r["name"]) if r["name"] in order else len(order))
        for r in rows:
            r.setdefault("import_s", old[0].get("import_s", imp) if old else imp)
    res = dict(
        machine=f"{platform.machine()}, {os.cpu_count()} cores, {platform.system()}",
        python=platform.python_version(),
        import_s=round(imp, 3),
        import_all_s=[round(t, 3) for t in imp_all],
        rows=rows,
    )
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    with open(base + ".json", "w") as f:
        json.dump(res, f, indent=1)
    with open(base + ".md", "w") as f:
        f.write(markdown(res))
    print("wrote", base + ".md")


def _cell(s, imp, target):
    # The probe runs the CLI in-process: its exit code is stats["rc"], the process's is 0.
    if s.get("returncode") or s.get("rc"):
        return f"failed (rc {s.get('rc') or s['returncode']})"
    x = s["wall_s"] / imp
    verdict = "met" if x <= target else f"missed, target {target:g}x"
    ex = s.get("exported_kernels", {})
    return (
        f"{s['wall_s']:.1f} s = {x:.1f}x ({verdict}; exported {ex.get('exported', '?')}, "
        f"loaded {ex.get('loaded', '?')})"
    )


def markdown(res):
    imp = res["import_s"]  # this run's; each row is divided by the import of its own run
    out = [
        "# The user's own model: time to the answer in fresh processes",
        "",
        "Written by `python benchmarks/bench_user_models.py` (issue 27). Each cell is a fresh",
        "process (wall time, interpreter start and `import jaxphase` included), cold = empty",
        "persistent cache, warm = the same cache again (the best of the warm runs), as a ratio to a",
        f"bare `import jaxphase` in the same run (each row's own run; the last: **{imp:.2f} s**, min of "
        + ", ".join(f"{t:.2f}" for t in res["import_all_s"])
        + "). `exported`/`loaded`: stored programs traced and written / read back in that",
        f"process. Machine: {res['machine']}, Python {res['python']}; shared, so the load average",
        "is given per row and times are upper bounds for a quiet machine.",
        "",
        "| query | cold | warm | one `par` edited, after the original | XPPAUT 8 (xpplab) on the"
        " same file | load |",
        "|---|---|---|---|---|---|",
    ]
    for r in res["rows"]:
        imp = r.get("import_s", res["import_s"])
        ed = _cell(r["edited"], imp, r["edited_target_x"]) if "edited" in r else "—"
        xp = "—"
        if "xppaut" in r:
            x = r["xppaut"]
            xp = (
                f"{x['wall_s']:.1f} s (period {x['period']:.6g}); jaxphase warm / XPPAUT "
                f"{r['warm']['wall_s'] / x['wall_s']:.1f}x"
                if "period" in x
                else "failed"
            )
        out.append(
            f"| {r['name']} | {_cell(r['cold'], imp, r['cold_target_x'])} | "
            f"{_cell(r['warm'], imp, r['warm_target_x'])} | {ed} | {xp} | "
            f"{r['uptime'].split('load average:')[-1].strip()} |"
        )
    out += ["", "Commands:", ""]
    out += [f"- {r['name']}: `{r['command']}`" for r in res["rows"]]
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    main()
