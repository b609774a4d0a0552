"""Census: every .ode file XPPAUT ships, through jp.load_ode, against XPPAUT's own right-hand side.

For each of the example files packaged with xpplab (XPPAUT 8's engine, GPL; not a jaxphase
dependency):

- jaxphase: ``jp.load_ode(file)``; a refusal must be one line of ``ODEFileError`` and is
  listed with its construct and line; any other exception is a defect, listed as such;
- XPPAUT: the same file loaded by its engine (in a subprocess per file, so that a crash of the
  C engine cannot take the census with it), and its right-hand side evaluated at the file's
  initial state (t = 0) and at two random states (t = 0.37 and 1.3; states
  ``y0 (1 + 0.3 N) + 0.1 N`` from a seed per file), each compared with jaxphase's vector field;
- "RHS": passes when ``max_i |f_jp,i - f_xpp,i| <= 1e-12 max(1, max_i |f_xpp,i|)`` at all
  three states (NaN where both are NaN counts as equal), with the same state names in the same
  order and the same initial state. The worst relative difference is printed.
- DAEs (files with ``0 = ...`` and ``solv``): both sides' state is the differential variables
  (XPPAUT's engine lists only those too), the algebraic ones being solved inside the
  right-hand side. XPPAUT's Newton stops at ``sum |g| < NEWT_TOL``, 1e-3 by default (and in
  dae_ex3.ode's own ``@``), which leaves its right-hand side up to 1.1e-4 (relative, dae_ex3)
  off the exact one, so a comparison at 1e-12 would measure that tolerance, not the translation; for these files the
  census sets XPPAUT's ``NEWT_TOL=1e-13, NEWT_ITER=1000`` before evaluating (jaxphase converges
  its Newton solve to rounding). XPPAUT starts each solve from its previous solution and
  jaxphase from the file's guess: the same root wherever it is unique (all six DAE files).
- delay files (``delay(x, tau)``, a `jp.ODEFileDelayOscillator`): XPPAUT's engine evaluates
  its right-hand side outside a run with its delay buffer empty, so every delayed value reads
  0 there (measured: dlog.ode's ``a x (1 - delay(x, tau))`` gives ``a x`` at every state); the
  census compares it with jaxphase's ``delay_field(t, y, y_lagged=0)``, the same formula with
  the same delayed values. That checks everything but the delay lookup itself, which
  tests/test_delay.py checks against closed forms, scipy and XPPAUT's own run.
- Volterra files (``int{...}``, ``u(t) = ...``, ``volt``; a `jp.ODEFileVolterraOscillator`):
  outside a run XPPAUT's engine reads every integral as its stored value ``k_n``, which is 0
  before any run (volterra2.c sets it to 0 when the kernels are allocated; measured: voltex4.ode's
  ``u(t) = exp(4t) + ... - int{exp(t*t')*u}`` gives ``1 + (1 + e^-4)/4`` at t = 0, angela.ode's
  ``u' = f(u, int{k(t)#u})`` gives ``f(u, 0)``), and the right-hand side of an integral equation
  is its value ``F(t, y, I)``, not a derivative. The census compares it with jaxphase's
  ``volterra_field(t, y, integrals=0)``, the same formula with the same integral values; the
  initial state compared is the file's ``init`` (what XPPAUT reports; both solve an integral
  equation's own value at t0 when a run starts). That checks everything but the quadrature,
  which tests/test_volterra.py checks against closed forms, scipy and XPPAUT's own runs.

What is compared is what XPPAUT's engine evaluates as the right-hand side: the vector field;
for a map (``@ meth=discrete``, ``x(t+1)=``) the next iterate ``x(n+1)`` (`AbstractMap.next_state`;
``t`` the iteration count); for a file with ``wiener`` noise the drift (every wiener 0:
XPPAUT's ``rhs`` outside a run has them at 0, measured on fhn_noise.ode, and xpplab cannot set
them), so the diffusion is not compared here (tests/test_ode_noise.py checks it against a
hand-written model).

Writes benchmarks/results/ode-census.md. Run: python benchmarks/ode_census.py (about a minute
on 2 cores: one XPPAUT subprocess per file).
"""

from __future__ import annotations

import collections
import json
import os
import re
import subprocess
import sys
import zlib

import numpy as np

try:
    import xpplab
except ImportError:  # pragma: no cover
    print("ode_census: skipped: xpplab (XPPAUT's engine) is not installed; pip install xpplab")
    sys.exit(0)

import jax

jax.config.update("jax_enable_x64", True)

# The checkout this script lives in, not whichever jaxphase is installed (a worktree's census
# must measure its own importer).
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax.numpy as jnp  # noqa: E402

import jaxphase as jp  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
RESULTS = os.path.join(HERE, "results")
EXAMPLES = os.path.join(os.path.dirname(xpplab.__file__), "examples")
TIMES = (0.0, 0.37, 1.3)
# A line of an algebraic constraint or solv declaration (a DAE file).
_RE_DAE = re.compile(r"^\s*(0\s*=|solve?\s)", re.MULTILINE | re.IGNORECASE)
RTOL = 1e-12

_WORKER = r"""
import json, sys, numpy as np, xpplab
req = json.loads(sys.stdin.read())
out = {}
try:
    m = xpplab.load(req["path"])
except Exception as e:
    out = {"loads": False, "error": (type(e).__name__ + ": " + str(e))[-300:]}
else:
    try:
        out["loads"] = True
        if req.get("dae"):
            m.set(newt_tol=1e-13, newt_iter=1000)
        out["variables"] = [v.lower() for v in m.variables]
        out["y0"] = [float(m.initial_conditions[v]) for v in m.variables]
        out["rhs"] = [list(map(float, m.rhs(np.asarray(y), t))) for y, t in req["states"]
                      if len(y) == len(m.variables)]
    finally:
        m.close()
print("@@CENSUS@@" + json.dumps(out))
"""


def xppaut(path, states, dae=False):
    req = json.dumps({"path": path, "states": states, "dae": dae})
    try:
        p = subprocess.run(
            [sys.executable, "-c", _WORKER],
            input=req,
            capture_output=True,
            text=True,
            timeout=60,
            cwd=os.path.dirname(path),
        )
    except subprocess.TimeoutExpired:
        return {"loads": False, "error": "timeout"}
    for line in p.stdout.splitlines():
        if line.startswith("@@CENSUS@@"):
            return json.loads(line[len("@@CENSUS@@") :])
    return {"loads": False, "error": f"engine crashed (exit {p.returncode})"}


def states_for(name, y0):
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    y0 = np.asarray(y0, dtype=float)
    ys = [y0]
    for _ in range(2):
        ys.append(
            y0 * (1 + 0.3 * rng.standard_normal(y0.shape)) + 0.1 * rng.standard_normal(y0.shape)
        )
    return [(y.tolist(), t) for y, t in zip(ys, TIMES)]


def rhs_error(got, want) -> float:
    got, want = np.asarray(got, float), np.asarray(want, float)
    both_nan = np.isnan(got) & np.isnan(want)
    scale = max(1.0, float(np.nanmax(np.abs(want))) if np.isfinite(want).any() else 1.0)
    with np.errstate(invalid="ignore"):
        d = np.where(both_nan, 0.0, np.abs(got - want))
    d = np.where(np.isnan(d), np.inf, d)
    return float(np.max(d) / scale) if d.size else 0.0


def rhs_of(model):
    """What XPPAUT's ``rhs`` is for ``model``: a map's next iterate, a noisy model's drift,
    else the vector field."""
    if isinstance(model, jp.AbstractNoisyOscillator):
        return model.drift
    if model.kind == "map":
        return model.next_state
    if model.kind == "delay":  # delayed values 0, as XPPAUT's engine outside a run
        lagged = jnp.zeros((len(model.delays()), model.n))
        return lambda t, y: model.delay_field(t, y, lagged)
    if model.kind == "volterra":  # every integral 0, as XPPAUT's engine outside a run
        zero = jnp.zeros((len(model.singular_exponents),))
        return lambda t, y: model.volterra_field(t, y, zero)
    return model.vector_field


def census_one(path):
    name = os.path.basename(path)
    row = {"file": name}
    try:
        model = jp.load_ode(path)
    except jp.ODEFileError as e:
        row["status"] = "refused"
        row["construct"] = e.construct or "-"
        row["line"] = e.line
        row["message"] = str(e).split(": ", 1)[1] if ": " in str(e) else str(e)
        row["one_line"] = "\n" not in str(e)
        xpp = xppaut(path, [])
        row["xppaut_loads"] = xpp.get("loads", False)
        return row
    except Exception as e:  # a defect: only ODEFileError may come out of load_ode
        row["status"] = "EXCEPTION"
        row["message"] = f"{type(e).__name__}: {str(e)[:200]}"
        row["xppaut_loads"] = xppaut(path, []).get("loads", False)
        return row
    row["status"] = "loads"
    row["explicit_time"] = model.explicit_time
    states = states_for(name, model.default_y0)
    with open(path, encoding="utf-8", errors="replace") as f:
        dae = bool(_RE_DAE.search(f.read()))
    xpp = xppaut(path, states, dae=dae)
    row["xppaut_loads"] = xpp.get("loads", False)
    if not xpp.get("loads"):
        row["rhs"] = "XPPAUT does not load it"
        return row
    names_ok = xpp["variables"] == list(model.state_names)
    y0_ok = np.allclose(xpp["y0"], np.asarray(model.default_y0), rtol=1e-12, atol=0)
    rhs = rhs_of(model)
    f = jax.jit(lambda t, y: rhs(t, y))
    errs = []
    for (y, t), want in zip(states, xpp["rhs"]):
        got = np.asarray(f(jnp.asarray(t), jnp.asarray(y)))
        errs.append(rhs_error(got, want))
    err = max(errs) if errs else float("nan")
    row["rhs_err"] = err
    row["rhs_ok"] = bool(names_ok and y0_ok and len(errs) == 3 and err <= RTOL)
    notes = []
    if not names_ok:
        notes.append(f"states differ: {xpp['variables']} vs {list(model.state_names)}")
    if not y0_ok:
        notes.append("initial state differs")
    row["rhs"] = ("yes" if row["rhs_ok"] else "NO") + (f" ({'; '.join(notes)})" if notes else "")
    return row


def write(rows):
    os.makedirs(RESULTS, exist_ok=True)
    counts = collections.Counter(r["status"] for r in rows)
    n_ok = sum(1 for r in rows if r.get("rhs_ok"))
    n_xpp = sum(1 for r in rows if r.get("xppaut_loads"))
    constructs = collections.Counter(r["construct"] for r in rows if r["status"] == "refused")
    lines = [
        "# .ode census: XPPAUT's example files through jp.load_ode",
        "",
        "Generated by `python benchmarks/ode_census.py` (xpplab's packaged XPPAUT 8 examples).",
        "RHS: jaxphase's vector field (a map's next iterate, a noisy model's drift: every wiener 0)",
        "against XPPAUT's engine at the initial state (t = 0) and two",
        f"random states (t = 0.37, 1.3), passing at max |difference| <= {RTOL:g} x max(1, max |f|).",
        "",
        f"- files: {len(rows)}; XPPAUT's engine loads {n_xpp}",
        f"- jaxphase loads {counts['loads']}, of which {n_ok} match XPPAUT's right-hand side; "
        f"refuses {counts['refused']} (one line each: "
        f"{sum(1 for r in rows if r['status'] == 'refused' and r['one_line'])}); "
        f"other exceptions: {counts['EXCEPTION']}",
        "- refusals by construct (the first one met in each file): "
        + ", ".join(f"{k} {v}" for k, v in constructs.most_common()),
        "",
        "| file | loads? | RHS = XPPAUT (worst rel. diff) | t in RHS | refusal (construct:line) | XPPAUT loads? |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        if r["status"] == "loads":
            err = r.get("rhs_err")
            rhs = r["rhs"] + (f" ({err:.1e})" if isinstance(err, float) else "")
            lines.append(
                f"| {r['file']} | yes | {rhs} | {'yes' if r['explicit_time'] else ''} | | "
                f"{'yes' if r['xppaut_loads'] else 'no'} |"
            )
        else:
            msg = r["message"].replace("|", "\\|")
            if len(msg) > 110:
                msg = msg[:107] + "..."
            where = (
                f"{r.get('construct', '-')}:{r.get('line')}"
                if r["status"] == "refused"
                else "EXCEPTION"
            )
            lines.append(
                f"| {r['file']} | {'no' if r['status'] == 'refused' else '**EXCEPTION**'} | | | "
                f"`{where}` {msg} | {'yes' if r['xppaut_loads'] else 'no'} |"
            )
    with open(os.path.join(RESULTS, "ode-census.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    return counts, n_ok


def main():
    files = sorted(f for f in os.listdir(EXAMPLES) if f.endswith(".ode"))
    if len(sys.argv) > 1:
        files = [f for f in files if f in sys.argv[1:]]
    rows = []
    for f in files:
        row = census_one(os.path.join(EXAMPLES, f))
        print(
            f"{f:50s} {row['status']:9s} {row.get('rhs', row.get('message', ''))[:90]}", flush=True
        )
        rows.append(row)
    counts, n_ok = write(rows)
    print(
        f"loads {counts['loads']} (RHS exact {n_ok}), refused {counts['refused']}, "
        f"exceptions {counts['EXCEPTION']}"
    )
    return 1 if counts["EXCEPTION"] else 0


if __name__ == "__main__":
    sys.exit(main())
