"""Benchmark: XPPAUT's own engine (xpplab) as the peer for periods, adjoint PRCs and H functions.

For each XPPAUT test file in tests/data, one run computes, side by side:

- XPPAUT (xpplab: XPPAUT 8's C code): the period from upward mid-range crossings (its
  ``limit_cycle``), the adjoint PRC (Numerics > Averaging > Adjoint) along one period run with
  4th-order Runge-Kutta at dt = T/4000, and H for diffusive coupling through the first variable
  (``h_function({v: "v'-v"})``, Numerics > Averaging > Make H);
- jaxphase (the same file through jp.load_ode): find_limit_cycle's period and adjoint Z, and
  interaction_function with DiffusiveCoupling(e1 e1^T);
- an independent tight reference with scipy (DOP853 at rtol = atol = 1e-12) on a numpy
  transcription of each file (not the loader): the period from successive maxima of the first
  variable located by events, and Z at 8 phases from symmetric kicks of +-1e-5 x each state's
  range and the shift of the K-th following maximum (K = 4, Hodgkin-Huxley 10; the value
  from maximum K - 1 is reported as the reference's own convergence check, "FD K-1 vs K").
  All kicked copies are integrated as one
  stacked system, so they share one step sequence and the integration error cancels in the
  central difference.

Conventions converted: XPPAUT's Z is in time units with Z . F = 1 and its phase runs from the
start of its run; jaxphase's Z is in rad per unit state with Z . F = omega and phase zero at
the maximum of the first state (MaximumOf(0)). So Z_jp(theta) = omega * Z_xpp(t) with theta =
omega (t - t_max); H_jp(psi) = omega * H_xpp(phi = psi / omega) (XPPAUT's phi is in time units).
XPPAUT stores its runs in single precision (times and values are float32), which limits the
agreement to about 1e-6 to 1e-7 relative.

Settings that matter for XPPAUT: ``bound`` (default 100) also bounds ``aux`` columns, which
stopped Morris-Lecar (ica ~ -100) and Hodgkin-Huxley after 2 ms with "out of bounds", and
``maxstor`` (default 5000 rows) caps the transient; both are raised here.

Timings: each model runs in its own Python process (so "cold" is a real cold start: the
first query, compilation included, after imports) with a per-model timeout. "PRC" is the
limit cycle plus the PRC; H is timed separately. Warm = the same query again.

xpplab is GPL and not a jaxphase dependency: ``pip install xpplab`` (or the ``bench`` extra).
Run: python benchmarks/bench_xppaut.py [model.ode ...]
(writes benchmarks/results/xppaut.md and xppaut.json; named models replace their rows; about
5 minutes for all five on 2 cores). ``--table`` rewrites the .md from the .json.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time

import numpy as np

try:
    import xpplab
except ImportError:  # pragma: no cover
    print("bench_xppaut: skipped: xpplab (XPPAUT's engine) is not installed; pip install xpplab")
    sys.exit(0)

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.path.join(HERE, "..", "tests", "data")
RESULTS = os.path.join(HERE, "results")

#: file -> a period guess (the files' @ total is an integration window, not a period; a guess
#: several times the period can make find_limit_cycle lock onto a multiple of it).
MODELS = {
    "lamomeg.ode": 4.2,
    "van_der_pol.ode": 6.7,
    "fitzhugh_nagumo.ode": 40.0,
    "morris_lecar.ode": 90.0,
    "hodgkin_huxley.ode": 15.0,
}
TIMEOUT_S = 400  # per model
N_PHASES = 8  # phases of the finite-difference reference (on jaxphase's 256-point grid)
#: the reference's Z from the K-th maximum after the kick (K - 1 is its convergence check):
#: enough periods for the kick's transient to decay below 1e-9 (HH's slowest multiplier is
#: ~0.1 per period: K = 4 left 6e-5, K = 10 vs 12 agree to 2e-9).
K_REF = {"hodgkin_huxley.ode": 10}
K_DEFAULT = 4
KICK = 1e-5  # x the state's range


# -- numpy transcriptions of the files (independent of jp.load_ode); y has shape (n, copies) --


def _morris_lecar(y, p):
    v, w = y
    minf = 0.5 * (1 + np.tanh((v - p["v1"]) / p["v2"]))
    winf = 0.5 * (1 + np.tanh((v - p["v3"]) / p["v4"]))
    tauw = 1 / np.cosh((v - p["v3"]) / (2 * p["v4"]))
    ica = p["gca"] * minf * (v - p["vca"])
    dv = (p["i"] - p["gl"] * (v - p["vl"]) - ica - p["gk"] * w * (v - p["vk"])) / p["c"]
    return np.array([dv, p["phi"] * (winf - w) / tauw])


def _hodgkin_huxley(y, p):
    v, m, h, n = y
    am = 0.1 * (v + 40) / (1 - np.exp(-(v + 40) / 10))
    bm = 4 * np.exp(-(v + 65) / 18)
    ah = 0.07 * np.exp(-(v + 65) / 20)
    bh = 1 / (1 + np.exp(-(v + 35) / 10))
    an = 0.01 * (v + 55) / (1 - np.exp(-(v + 55) / 10))
    bn = 0.125 * np.exp(-(v + 65) / 80)
    i_ion = (
        p["gna"] * m**3 * h * (v - p["ena"])
        + p["gk"] * n**4 * (v - p["ek"])
        + p["gl"] * (v - p["el"])
    )
    return np.array(
        [
            (p["i0"] - i_ion) / p["cm"],
            am * (1 - m) - bm * m,
            ah * (1 - h) - bh * h,
            an * (1 - n) - bn * n,
        ]
    )


def _fitzhugh_nagumo(y, p):
    v, w = y
    return np.array([v - v**3 / 3 - w + p["i"], p["eps"] * (v + p["a"] - p["b"] * w)])


def _van_der_pol(y, p):
    x, v = y
    return np.array([v, p["mu"] * (1 - x**2) * v - x])


def _stuart_landau(y, p):
    x, v = y
    r2 = x**2 + v**2
    lam, om = 1 - r2, p["omega"] - p["c"] * r2
    return np.array([lam * x - om * v, om * x + lam * v])


NUMPY_FIELDS = {
    "lamomeg.ode": _stuart_landau,
    "van_der_pol.ode": _van_der_pol,
    "fitzhugh_nagumo.ode": _fitzhugh_nagumo,
    "morris_lecar.ode": _morris_lecar,
    "hodgkin_huxley.ode": _hodgkin_huxley,
}


# -- XPPAUT -----------------------------------------------------------------------------------


def xppaut_side(path, guess):
    t0 = time.perf_counter()
    m = xpplab.load(path)
    try:
        var = m.variables[0]
        # bound also applies to aux columns; maxstor caps the stored (and so the integrated)
        # transient: the defaults stop ML and HH after 2 ms.
        m.set(meth="rungekutta", dt=guess / 4000, bound=1e9, maxstor=1_000_000)
        per, _ = m.limit_cycle(transient=20 * guess)
        m.set(dt=per / 4000)
        tab = m.phase_response(transient=20 * guess, period=per)
        t_prc = time.perf_counter() - t0
        orbit = m.last_run()
        t1 = time.perf_counter()
        h = m.h_function({var: f"{var}'-{var}"})
        t_h = time.perf_counter() - t1
        # Warm: the same query again on the loaded model.
        t1 = time.perf_counter()
        m.set(dt=guess / 4000)
        per2, _ = m.limit_cycle(transient=20 * guess)
        m.set(dt=per2 / 4000)
        m.phase_response(transient=20 * guess, period=per2)
        t_warm = time.perf_counter() - t1
        names = [v for v in tab.columns if v not in ("phase", "T")]
        return {
            "period": float(per),
            "t": np.asarray(tab["T"]) - float(tab["T"][0]),
            "Z": np.stack([np.asarray(tab[v]) for v in names], axis=1),
            "orbit": np.stack([np.asarray(orbit[v]) for v in names], axis=1),
            "orbit_t": np.asarray(orbit.t) - float(orbit.t[0]),
            "h_phi": np.asarray(h["phi"]),
            "H": np.asarray(h["H"]),
            "time_prc_cold": t_prc,
            "time_prc_warm": t_warm,
            "time_h": t_h,
        }
    finally:
        m.close()


# -- jaxphase ---------------------------------------------------------------------------------


def jaxphase_side(jax, jp, model, guess):
    e1 = np.zeros((model.n, model.n))
    e1[0, 0] = 1.0
    coupling = jp.DiffusiveCoupling(e1)

    def prc_query():
        cycle = jp.find_limit_cycle(model, period_guess=guess, num_points=4096)
        return cycle, jp.phase_response(model, cycle, num_points=256)

    times = {}
    for which in ("cold", "warm"):
        t0 = time.perf_counter()
        cycle, prc = jax.block_until_ready(prc_query())
        times[f"prc_{which}"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        H = jax.block_until_ready(jp.interaction_function(model, cycle, prc, coupling=coupling))
        times[f"h_{which}"] = time.perf_counter() - t0
    return cycle, prc, H, times


# -- the independent reference ------------------------------------------------------------------


def scipy_reference(field, p, y0, guess, ks, n_phases=N_PHASES, kick=KICK):
    """Period from maxima (events) and Z(2 pi j / n_phases) by central finite-difference kicks,
    in jaxphase's convention (rad per unit state, phase zero at a maximum of y[0])."""
    from scipy.integrate import solve_ivp

    n = len(y0)
    f1 = lambda t, y: field(y.reshape(n, 1), p).ravel()
    tight = dict(method="DOP853", rtol=1e-12, atol=1e-12)
    y = solve_ivp(f1, (0, 20 * guess), y0, method="DOP853", rtol=1e-10, atol=1e-10).y[:, -1]
    s = solve_ivp(f1, (0, 8 * guess), y, dense_output=True, **tight)
    ys = s.sol(np.linspace(0, 8 * guess, 8001))
    lo, hi = ys.min(axis=1), ys.max(axis=1)
    big = lo[0] + 0.5 * (hi[0] - lo[0])  # maxima above mid-range: the spikes, not ripples

    def ev(t, y):
        return f1(t, y)[0]

    ev.direction = -1
    s = solve_ivp(f1, (0, 8 * guess), y, events=ev, **tight)
    keep = s.y_events[0][:, 0] > big
    te, ye = s.t_events[0][keep], s.y_events[0][keep]
    if len(te) < 3:
        raise RuntimeError(f"reference: only {len(te)} maxima in 8 period guesses")
    T = float(np.mean(np.diff(te)[-3:]))
    ystar = ye[-1]  # on the cycle at phase zero
    omega = 2 * np.pi / T
    phases = 2 * np.pi * np.arange(n_phases) / n_phases
    t_ph = phases / omega
    gam = solve_ivp(
        f1, (0, t_ph[-1] + 1e-9), ystar, t_eval=t_ph, method="DOP853", rtol=1e-13, atol=1e-13
    ).y.T
    gam[0] = ystar
    # copies: (phase i, component k, sign s) -> index ((i * n) + k) * 2 + s
    h = kick * (hi - lo)
    copies = []
    for i in range(n_phases):
        for k in range(n):
            for sgn in (1.0, -1.0):
                c = gam[i].copy()
                c[k] += sgn * h[k]
                copies.append(c)
    Y0 = np.array(copies).T  # (n, m)
    m = Y0.shape[1]
    cache = {}

    def fs(t, y):
        key = (t, y.tobytes())
        if cache.get("key") != key:
            cache["key"], cache["val"] = key, field(y.reshape(n, m), p)
        return cache["val"].ravel()

    def make_event(j):
        def e(t, y):
            return fs(t, y).reshape(n, m)[0, j]

        e.direction = -1
        return e

    events = [make_event(j) for j in range(m)]
    kmax = max(ks)
    s = solve_ivp(fs, (0, (kmax + 0.5) * T), Y0.ravel(), events=events, **tight)
    Zs = {}
    for K in ks:
        shift = np.zeros(m)
        for j in range(m):
            i = j // (2 * n)
            tk = s.t_events[j][s.y_events[j][:, j] > big] if len(s.t_events[j]) else np.array([])
            want = K * T - t_ph[i]
            if len(tk) == 0 or np.min(np.abs(tk - want)) > 0.25 * T:
                raise RuntimeError(f"reference: no maximum near t = {want} for copy {j}")
            shift[j] = -omega * (tk[np.argmin(np.abs(tk - want))] - want)
        shift = shift.reshape(n_phases, n, 2)
        Zs[K] = (shift[..., 0] - shift[..., 1]) / (2 * h)
    return T, phases, Zs


# -- one model (in its own process) --------------------------------------------------------------


def _sorted_periodic(theta, values):
    th = np.mod(theta, 2 * np.pi)
    order = np.argsort(th)
    return th[order], values[order]


def periodic_interp(theta, grid, values):
    """Linear interpolation of samples ``values`` at phases ``grid`` (any order, mod 2 pi)."""
    g, v = _sorted_periodic(grid, values)
    g = np.concatenate([g[-1:] - 2 * np.pi, g, g[:1] + 2 * np.pi])
    v = np.concatenate([v[-1:], v, v[:1]])
    return np.interp(np.mod(theta, 2 * np.pi), g, v)


def run_one(name):
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    import jaxphase as jp

    guess = MODELS[name]
    path = os.path.join(DATA, name)
    log = lambda msg: print(f"[{name}] {msg}", file=sys.stderr, flush=True)
    model = jp.load_ode(path)
    log("xppaut ...")
    xpp = xppaut_side(path, guess)
    log(f"xppaut T = {xpp['period']:.10g} ({xpp['time_prc_cold']:.2f} s); jaxphase ...")
    cycle, prc, H, times = jaxphase_side(jax, jp, model, guess)
    T, omega = float(cycle.period), float(cycle.omega)
    log(f"jaxphase T = {T:.12g} (cold {times['prc_cold']:.1f} s); scipy reference ...")
    # XPPAUT's phase zero: the maximum of the first variable on its stored orbit, refined by a
    # parabola through the three samples around it.
    o, ot = xpp["orbit"][:, 0], xpp["orbit_t"]
    j = int(np.argmax(o))
    jm, jp1 = (j - 1) % len(o), (j + 1) % len(o)
    denom = o[jm] - 2 * o[j] + o[jp1]
    frac = 0.5 * (o[jm] - o[jp1]) / denom if denom != 0 else 0.0
    t_max = ot[j] + frac * (ot[1] - ot[0])
    theta_x = omega * (xpp["t"] - t_max)
    Zx = omega * xpp["Z"][:, : model.n]
    grid = np.asarray(prc.theta)
    Zjp = np.asarray(prc.Z)
    zscale = np.abs(Zjp).max(axis=0)
    # XPPAUT's table is dense (4001 points per period): interpolate it onto jaxphase's grid.
    # The last row repeats the first (one full period): drop it.
    Zx_on_grid = np.stack(
        [periodic_interp(grid, theta_x[:-1], Zx[:-1, k]) for k in range(model.n)], 1
    )
    err_prc = np.abs(Zx_on_grid - Zjp) / zscale
    # H: XPPAUT's phi in time units -> psi = omega phi.
    Hjp = np.asarray(H.evaluate(jnp.asarray(omega * xpp["h_phi"])))
    Hx = omega * xpp["H"]
    hscale = np.abs(Hjp).max()
    err_h = float(np.max(np.abs(Hjp - Hx)) / hscale)
    # XPPAUT's H recomputed in double precision from its own tables (adjoint and orbit, one
    # period of 4000 steps): separates the error of its H quadrature from that of its PRC.
    Z0, x0 = xpp["Z"][:-1, 0], xpp["orbit"][:-1, 0]
    nh = len(x0)
    if len(xpp["h_phi"]) >= nh and np.allclose(xpp["h_phi"][:nh], xpp["orbit_t"][:nh], atol=1e-5):
        H_tab = np.array([np.mean(Z0 * (np.roll(x0, -i) - x0)) for i in range(nh)])
        err_h_tables = float(np.max(np.abs(Hx[:nh] - omega * H_tab)) / hscale)
        err_h_tables_jp = float(np.max(np.abs(Hjp[:nh] - omega * H_tab)) / hscale)
    else:  # pragma: no cover - a grid we do not recognise
        err_h_tables = err_h_tables_jp = float("nan")
    # XPPAUT's own algorithm (adj2.c make_h, read from its source) replayed on its tables: the
    # sum runs over all nt = N + 1 stored rows, the repeated end point included, and is divided
    # by nt (an O(1/N) quadrature error), accumulated in float32. Where this reproduces its H,
    # the H discrepancy is explained.
    nt = len(xpp["Z"])
    Z32, x32 = xpp["Z"][:, 0].astype(np.float32), xpp["orbit"][:, 0].astype(np.float32)
    k = np.arange(nt)
    sel = np.arange(0, nt, max(1, nt // 40))
    replay = []
    for jj in sel:
        k2 = np.where(k + jj >= nt, k + jj - nt + 1, k + jj)
        terms = (x32[k2].astype(float) - x32[k].astype(float)).astype(np.float32) * Z32
        replay.append(np.cumsum(terms, dtype=np.float32)[-1] / nt)  # sequential float32 sum
    err_h_replay = float(np.max(np.abs(np.array(replay) - xpp["H"][sel])) / np.abs(xpp["H"]).max())
    if name == "lamomeg.ode":  # closed form: H(psi) = (sin psi - c (cos psi - 1)) / 2
        c = model.parameters()["c"]
        psi = omega * xpp["h_phi"]
        H_exact = 0.5 * (np.sin(psi) - c * (np.cos(psi) - 1))
        err_h_exact_jp = float(np.max(np.abs(Hjp - H_exact)) / hscale)
        err_h_exact_x = float(np.max(np.abs(Hx - H_exact)) / hscale)
    else:
        err_h_exact_jp = err_h_exact_x = None
    t0 = time.perf_counter()
    K = K_REF.get(name, K_DEFAULT)
    T_ref, phases, Zs = scipy_reference(
        NUMPY_FIELDS[name], model.parameters(), np.asarray(model.default_y0), guess, (K - 1, K)
    )
    t_ref = time.perf_counter() - t0
    log(f"scipy T = {T_ref:.12g} ({t_ref:.1f} s)")
    Z_ref = Zs[K]
    idx = np.round(phases / (2 * np.pi) * len(grid)).astype(int)
    Zjp_ref = Zjp[idx]
    Zx_ref = Zx_on_grid[idx]
    row = {
        "model": name,
        "n": model.n,
        "period_xppaut": xpp["period"],
        "period_jaxphase": T,
        "period_scipy": T_ref,
        "period_rel_err_xppaut": abs(xpp["period"] - T_ref) / T_ref,
        "period_rel_err_jaxphase": abs(T - T_ref) / T_ref,
        "prc_max_rel_diff_xppaut_vs_jaxphase": float(err_prc.max()),
        "prc_max_rel_diff_per_component": err_prc.max(axis=0).tolist(),
        "prc_max_rel_err_vs_fd_jaxphase": float(np.max(np.abs(Zjp_ref - Z_ref) / zscale)),
        "prc_max_rel_err_vs_fd_xppaut": float(np.max(np.abs(Zx_ref - Z_ref) / zscale)),
        "fd_K": K,
        "fd_reference_Kminus1_vs_K": float(np.max(np.abs(Zs[K - 1] - Z_ref) / zscale)),
        "H_max_rel_diff": err_h,
        "H_xppaut_vs_its_tables": err_h_tables,
        "H_jaxphase_vs_xppaut_tables": err_h_tables_jp,
        "H_xppaut_vs_replay_of_its_algorithm": err_h_replay,
        "H_closed_form_err_jaxphase": err_h_exact_jp,
        "H_closed_form_err_xppaut": err_h_exact_x,
        "time_xppaut_prc_cold_s": xpp["time_prc_cold"],
        "time_xppaut_prc_warm_s": xpp["time_prc_warm"],
        "time_xppaut_h_s": xpp["time_h"],
        "time_jaxphase_prc_cold_s": times["prc_cold"],
        "time_jaxphase_prc_warm_s": times["prc_warm"],
        "time_jaxphase_h_cold_s": times["h_cold"],
        "time_jaxphase_h_warm_s": times["h_warm"],
        "time_scipy_reference_s": t_ref,
        "cycle_status": int(cycle.status),
        "prc_status_ok": bool(np.all(np.asarray(prc.status) == 0)),
    }
    print("ROW " + json.dumps(row), flush=True)


# -- driver ---------------------------------------------------------------------------------------


def _table(rows, meta):
    lines = [
        "# XPPAUT (xpplab) vs jaxphase: period, adjoint PRC, H function",
        "",
        f"Machine: {meta['machine']}, {meta['cpu_count']} cores (shared), CPU; jax {meta['jax']}, "
        f"xpplab {meta['xpplab']}. XPPAUT: {meta['xppaut_settings']}. jaxphase: "
        f"{meta['jaxphase_settings']}. Reference: {meta['reference']}.",
        "",
        "Period errors relative to the scipy reference. PRC columns: max over phases and "
        "components of |Z - Z_other| / max|Z_jaxphase| per component, after converting XPPAUT "
        "to jaxphase's convention (Z_jp = omega Z_xpp, phase zero at the maximum of the first "
        "variable); 'vs jaxphase' on jaxphase's 256-point grid, 'vs FD' at the reference's 8 "
        "phases. 'FD K-1 vs K': the reference's own convergence (its Z from the "
        "maxima K - 1 and K periods after the kick, K in brackets). H: max |H_xpp - H_jp| / max |H_jp| (diffusive coupling through the first "
        "variable). Times in seconds: PRC = limit cycle + PRC; cold = first query in a fresh "
        "process (jaxphase: compilation included; XPPAUT: loading the file included), warm = "
        "the same query again.",
        "",
        "| model | n | period (scipy) | period err XPPAUT | period err jaxphase | PRC XPPAUT vs "
        "jaxphase | PRC vs FD: XPPAUT | PRC vs FD: jaxphase | FD K-1 vs K | H XPPAUT vs jaxphase "
        "| XPPAUT PRC cold / warm | jaxphase PRC cold / warm | XPPAUT H | jaxphase H warm |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['model']} | {r['n']} | {r['period_scipy']:.10g} | "
            f"{r['period_rel_err_xppaut']:.1e} | {r['period_rel_err_jaxphase']:.1e} | "
            f"{r['prc_max_rel_diff_xppaut_vs_jaxphase']:.1e} | "
            f"{r['prc_max_rel_err_vs_fd_xppaut']:.1e} | {r['prc_max_rel_err_vs_fd_jaxphase']:.1e} | "
            f"{r['fd_reference_Kminus1_vs_K']:.0e} ({r['fd_K']}) | {r['H_max_rel_diff']:.1e} | "
            f"{r['time_xppaut_prc_cold_s']:.2f} / {r['time_xppaut_prc_warm_s']:.2f} | "
            f"{r['time_jaxphase_prc_cold_s']:.1f} / {r['time_jaxphase_prc_warm_s']:.3f} | "
            f"{r['time_xppaut_h_s']:.2f} | {r['time_jaxphase_h_warm_s']:.4f} |"
        )
    lines += [
        "",
        "H in detail (max differences / max |H_jp|): XPPAUT's H against a double-precision "
        "periodic mean over its own adjoint and orbit tables (N = 4000 distinct rows), "
        "jaxphase's H against that same quadrature, and XPPAUT's H against a replay of its "
        "algorithm (adj2.c make_h: the sum runs over all N + 1 stored rows, the repeated end "
        "point included, divided by N + 1, accumulated in float32) on its tables; lamomeg: "
        "both against the closed form H(psi) = (sin psi - c (cos psi - 1)) / 2.",
        "",
        "| model | H XPPAUT vs its tables | H jaxphase vs XPPAUT's tables | H XPPAUT vs replay "
        "of its algorithm | closed form: XPPAUT | closed form: jaxphase |",
        "|---|---|---|---|---|---|",
    ]
    fmt = lambda v: "-" if v is None else f"{v:.1e}"
    for r in rows:
        lines.append(
            f"| {r['model']} | {fmt(r['H_xppaut_vs_its_tables'])} | "
            f"{fmt(r['H_jaxphase_vs_xppaut_tables'])} | "
            f"{fmt(r.get('H_xppaut_vs_replay_of_its_algorithm'))} | "
            f"{fmt(r['H_closed_form_err_xppaut'])} | {fmt(r['H_closed_form_err_jaxphase'])} |"
        )
    lines += [
        "",
        "## Reading the tables",
        "",
        "- Periods and PRCs: where XPPAUT and jaxphase differ, the independent finite-difference "
        "reference sides with jaxphase (compare the two 'vs FD' columns; the reference's own "
        "convergence column bounds its error). XPPAUT's adjoint is an implicit-trapezoid "
        "backward sweep with a finite-difference Jacobian on its float32-stored orbit, and its "
        "period comes from linearly interpolated crossings of a fixed-step run: both limit it to "
        "~1e-5 (PRC) and ~1e-7 (period) at dt = T/4000.",
        "- H: XPPAUT's Make H differs from a correct quadrature of its own adjoint and orbit by "
        "a few 1e-4 of max |H|, while jaxphase agrees with that quadrature to the tables' "
        "precision and with the closed form (lamomeg) to ~1e-11. Replaying XPPAUT's make_h on "
        "its tables reproduces its H exactly: the sum counts the repeated end point of the "
        "one-period run (N + 1 rows, divided by N + 1), an O(1/N) error, and is accumulated in "
        "float32. The discrepancy is XPPAUT's and first order in dt (lamomeg against the closed "
        "form, measured separately: 6.8e-4, 3.4e-4, 1.7e-4 at N = 2000, 4000, 8000 steps per "
        "period).",
        "- XPPAUT settings that matter: `bound` (default 100) also bounds `aux` columns, and "
        "stopped Morris-Lecar (ica ~ -100) and Hodgkin-Huxley after 2 ms with 'out of bounds' "
        "(the first version of this benchmark then found no oscillation); `maxstor` (default "
        "5000 rows) caps the stored transient. Both are raised here.",
        "- Times: on a shared 2-core machine (load ~7 during the run, so cold times vary by "
        "tens of percent between runs). jaxphase's cold time is dominated by compiling the "
        "file's vector field into the shooting, Floquet and adjoint kernels (once per model and "
        "process); a parameter change reuses them (parameters are traced arrays).",
    ]
    return lines


def main(names):
    import jax

    json_path = os.path.join(RESULTS, "xppaut.json")
    old = {}
    if os.path.exists(json_path):
        with open(json_path) as f:
            old = {r["model"]: r for r in json.load(f).get("rows", [])}
    for name in names:
        if name not in MODELS:
            raise SystemExit(f"bench_xppaut: unknown model {name!r}; choose from {list(MODELS)}")
    rows = dict(old)
    failed = []
    for name in names:
        t0 = time.perf_counter()
        try:
            out = subprocess.run(
                [sys.executable, os.path.abspath(__file__), "--one", name],
                capture_output=True,
                text=True,
                timeout=TIMEOUT_S,
            )
        except subprocess.TimeoutExpired:
            print(f"[{name}] TIMEOUT after {TIMEOUT_S} s", flush=True)
            failed.append(name)
            continue
        row = [ln[4:] for ln in out.stdout.splitlines() if ln.startswith("ROW ")]
        if out.returncode != 0 or not row:
            print(f"[{name}] FAILED (rc {out.returncode}):\n{out.stderr[-3000:]}", flush=True)
            failed.append(name)
            continue
        rows[name] = json.loads(row[0])
        print(f"[{name}] done in {time.perf_counter() - t0:.1f} s: {row[0]}", flush=True)
    ordered = [rows[n] for n in MODELS if n in rows]
    meta = {
        "machine": platform.platform(),
        "cpu_count": os.cpu_count(),
        "jax": jax.__version__,
        "xpplab": getattr(xpplab, "__version__", "?"),
        "xppaut_settings": "rungekutta, dt = T/4000, transient 20 period guesses, bound 1e9, "
        "maxstor 1e6",
        "jaxphase_settings": "find_limit_cycle(period_guess, num_points=4096, rtol=atol=1e-12), "
        "phase_response(num_points=256) (AdjointPRC)",
        "reference": f"scipy DOP853 rtol=atol=1e-12 on numpy transcriptions: period from maxima; "
        f"Z at {N_PHASES} phases from central kicks of {KICK:g} x the state's range, shift of the "
        f"K-th following maximum (K = {K_DEFAULT}; "
        + ", ".join(f"{k.removesuffix('.ode')} {v}" for k, v in K_REF.items())
        + ")",
    }
    os.makedirs(RESULTS, exist_ok=True)
    with open(json_path, "w") as f:
        json.dump({"meta": meta, "rows": ordered}, f, indent=2)
    lines = _table(ordered, meta)
    with open(os.path.join(RESULTS, "xppaut.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    if failed:
        raise SystemExit(f"bench_xppaut: failed: {failed}")


def rewrite_table():
    """Rewrite xppaut.md from xppaut.json (after editing the table layout; no new runs)."""
    with open(os.path.join(RESULTS, "xppaut.json")) as f:
        data = json.load(f)
    with open(os.path.join(RESULTS, "xppaut.md"), "w") as f:
        f.write("\n".join(_table(data["rows"], data["meta"])) + "\n")


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--one":
        run_one(sys.argv[2])
    elif sys.argv[1:] == ["--table"]:
        rewrite_table()
    else:
        main(sys.argv[1:] or list(MODELS))
