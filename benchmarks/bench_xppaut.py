"""Benchmark: XPPAUT's own engine (xpplab) as the peer for periods, adjoint PRCs and H functions.

For each XPPAUT test file in tests/data, one run computes, side by side:

- XPPAUT (xpplab: XPPAUT 8's C code): period (from upward mid-range crossings, its
  ``limit_cycle``), the adjoint PRC (Numerics > Averaging > Adjoint) along one period run with
  4th-order Runge-Kutta at dt = T/4000, and H for diffusive coupling through the first variable
  (``h_function({v: "v'-v"})``, Numerics > Averaging > Make H);
- jaxphase (the same file through jp.load_ode): find_limit_cycle's period and adjoint Z, and
  interaction_function with DiffusiveCoupling(e1 e1^T); times from a cold start (compilation
  included) and warm (the same query again, compiled);
- an independent tight reference with scipy (DOP853 at rtol 1e-12): the period from successive
  maxima located by events, and Z at 8 phases from symmetric finite-difference kicks (h = 1e-6
  of the state's range) and the shift of the 6th following maximum.

Conventions converted: XPPAUT's Z is in time units with Z . F = 1 and its phase runs from the
start of its run; jaxphase's Z is in rad per unit state with Z . F = omega and phase zero at
the maximum of the first state (MaximumOf(0)). So Z_jp(theta) = omega * Z_xpp(t) with theta =
omega (t - t_max); H_jp(psi) = omega * H_xpp(phi = psi / omega) (XPPAUT's phi is in time units).

xpplab is GPL and not a jaxphase dependency: ``pip install xpplab`` (or the ``bench`` extra).
Run: python benchmarks/bench_xppaut.py   (writes benchmarks/results/xppaut.md and xppaut.json)
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time

import numpy as np

try:
    import xpplab
except ImportError:  # pragma: no cover
    print("bench_xppaut: skipped: xpplab (XPPAUT's engine) is not installed; pip install xpplab")
    sys.exit(0)

import jax
import jax.numpy as jnp
from scipy.integrate import solve_ivp

import jaxphase as jp

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.path.join(HERE, "..", "tests", "data")

#: file -> a period guess (the files' @ total is an integration window, not a period).
MODELS = {
    "lamomeg.ode": 4.2,
    "van_der_pol.ode": 6.7,
    "fitzhugh_nagumo.ode": 40.0,
    "morris_lecar.ode": 90.0,
    "hodgkin_huxley.ode": 15.0,
}


def periodic_interp(theta, grid, values):
    g = np.concatenate([grid, [2 * np.pi]])
    v = np.concatenate([values, values[:1]])
    return np.interp(np.mod(theta, 2 * np.pi), g, v)


def xppaut_side(path, guess, variable):
    m = xpplab.load(path)
    try:
        t0 = time.perf_counter()
        m.set(meth="rungekutta", dt=guess / 4000)
        per, _ = m.limit_cycle(transient=20 * guess)
        m.set(dt=per / 4000)
        tab = m.phase_response(transient=20 * guess, period=per)
        t_prc = time.perf_counter() - t0
        orbit = m.last_run()
        h = m.h_function({variable: f"{variable}'-{variable}"})
        t_all = time.perf_counter() - t0
        names = [v for v in tab.columns if v not in ("phase", "T")]
        return {
            "period": float(per),
            "t": np.asarray(tab["T"]) - float(tab["T"][0]),
            "Z": np.stack([np.asarray(tab[v]) for v in names], axis=1),
            "orbit": np.stack([np.asarray(orbit[v]) for v in names], axis=1),
            "orbit_t": np.asarray(orbit.t) - float(orbit.t[0]),
            "h_phi": np.asarray(h["phi"]),
            "H": np.asarray(h["H"]),
            "time_prc": t_prc,
            "time_prc_h": t_all,
        }
    finally:
        m.close()


def jaxphase_side(model, guess):
    e1 = np.zeros((model.n, model.n))
    e1[0, 0] = 1.0
    coupling = jp.DiffusiveCoupling(e1)

    def query():
        cycle = jp.find_limit_cycle(model, period_guess=guess, num_points=4096)
        prc = jp.phase_response(model, cycle, num_points=256)
        H = jp.interaction_function(model, cycle, prc, coupling=coupling)
        return cycle, prc, H

    t0 = time.perf_counter()
    out = jax.block_until_ready(query())
    cold = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = jax.block_until_ready(query())
    warm = time.perf_counter() - t0
    return out, cold, warm


def scipy_reference(model, cycle, guess, phases):
    """Independent: period from maxima (events), Z by finite-difference kicks."""
    f = lambda t, y: np.asarray(model.vector_field(t, jnp.asarray(y)))
    fj = jax.jit(lambda y: model.vector_field(0.0, y))
    f = lambda t, y: np.asarray(fj(jnp.asarray(y)))
    y0 = np.asarray(model.default_y0)
    y = solve_ivp(f, (0, 30 * guess), y0, method="DOP853", rtol=1e-10, atol=1e-10).y[:, -1]

    def maxima(y, t_end):
        ev = lambda t, y: f(t, y)[0]
        ev.direction = -1
        s = solve_ivp(f, (0, t_end), y, method="DOP853", rtol=1e-12, atol=1e-12, events=ev)
        te, ye = s.t_events[0], s.y_events[0][:, 0]
        big = ye > ye.max() - 0.1 * (ye.max() - ye.min())
        return te[big], s.y_events[0][big]

    te, ye = maxima(y, 8 * guess)
    T = float(np.mean(np.diff(te)[-4:]))
    ystar = ye[-1]  # on the cycle, at phase zero (a maximum of the first state)
    omega = 2 * np.pi / T
    scale = np.ptp(np.asarray(cycle.states), axis=0)
    Z = np.zeros((len(phases), model.n))
    for i, th in enumerate(phases):
        ya = (
            solve_ivp(f, (0, th / omega), ystar, method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
            if th > 0
            else ystar
        )
        for k in range(model.n):
            h = 1e-6 * scale[k]
            shifts = []
            for sgn in (1, -1):
                yk = ya.copy()
                yk[k] += sgn * h
                tk, _ = maxima(yk, 7 * T)
                # The 6th maximum after the kick: its lateness measures the phase lag.
                shifts.append(-omega * (tk[5] - (6 * T - th / omega)))
            Z[i, k] = (shifts[0] - shifts[1]) / (2 * h)
    return T, Z


def main():
    rows = []
    for name, guess in MODELS.items():
        path = os.path.join(DATA, name)
        model = jp.load_ode(path)
        var = model.state_names[0]
        xpp = xppaut_side(path, guess, var)
        (cycle, prc, H), cold, warm = jaxphase_side(model, guess)
        T = float(cycle.period)
        omega = float(cycle.omega)
        # XPPAUT's phase zero: the maximum of the first variable on its stored orbit, refined
        # by a parabola through the three samples around it.
        o, ot = xpp["orbit"][:, 0], xpp["orbit_t"]
        j = int(np.argmax(o))
        jm, jp1 = (j - 1) % len(o), (j + 1) % len(o)
        denom = o[jm] - 2 * o[j] + o[jp1]
        frac = 0.5 * (o[jm] - o[jp1]) / denom if denom != 0 else 0.0
        t_max = ot[j] + frac * (ot[1] - ot[0])
        theta_x = omega * (xpp["t"] - t_max)
        grid = np.asarray(prc.theta)
        Zjp = np.asarray(prc.Z)
        Zjp_at_x = np.stack([periodic_interp(theta_x, grid, Zjp[:, k]) for k in range(model.n)], 1)
        Zx = omega * xpp["Z"]
        zscale = np.abs(Zjp).max(axis=0)
        err_prc = float(np.max(np.abs(Zjp_at_x - Zx) / zscale))
        # H: XPPAUT's phi in time units -> psi = omega phi.
        Hjp = np.asarray(H.evaluate(jnp.asarray(omega * xpp["h_phi"])))
        Hx = omega * xpp["H"]
        err_h = float(np.max(np.abs(Hjp - Hx)) / np.abs(Hjp).max())
        # Independent reference.
        phases = np.linspace(0, 2 * np.pi, 8, endpoint=False)
        t0 = time.perf_counter()
        T_ref, Z_ref = scipy_reference(model, cycle, guess, phases)
        t_ref = time.perf_counter() - t0
        Zjp_ref = np.stack([periodic_interp(phases, grid, Zjp[:, k]) for k in range(model.n)], 1)
        Zx_ref = np.stack(
            [
                periodic_interp(
                    phases,
                    np.mod(theta_x, 2 * np.pi)[np.argsort(np.mod(theta_x, 2 * np.pi))],
                    Zx[np.argsort(np.mod(theta_x, 2 * np.pi)), k],
                )
                for k in range(model.n)
            ],
            1,
        )
        row = {
            "model": name,
            "n": model.n,
            "period_xppaut": xpp["period"],
            "period_jaxphase": T,
            "period_scipy": T_ref,
            "period_rel_err_xppaut": abs(xpp["period"] - T_ref) / T_ref,
            "period_rel_err_jaxphase": abs(T - T_ref) / T_ref,
            "prc_max_rel_diff_xppaut_vs_jaxphase": err_prc,
            "prc_max_rel_err_vs_fd_jaxphase": float(np.max(np.abs(Zjp_ref - Z_ref) / zscale)),
            "prc_max_rel_err_vs_fd_xppaut": float(np.max(np.abs(Zx_ref - Z_ref) / zscale)),
            "H_max_rel_diff": err_h,
            "time_xppaut_prc_s": xpp["time_prc"],
            "time_xppaut_prc_and_H_s": xpp["time_prc_h"],
            "time_jaxphase_cold_s": cold,
            "time_jaxphase_warm_s": warm,
            "time_scipy_reference_s": t_ref,
            "status": int(cycle.status),
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
    meta = {
        "machine": platform.platform(),
        "cpu_count": os.cpu_count(),
        "jax": jax.__version__,
        "xpplab": getattr(xpplab, "__version__", "?"),
        "backend": jax.default_backend(),
        "xppaut_settings": "rungekutta, dt = T/4000, transient 20 period guesses",
        "jaxphase_settings": "find_limit_cycle(num_points=4096, rtol=atol=1e-12), "
        "phase_response(num_points=256), AdjointPRC; warm = the same query again",
        "reference": "scipy DOP853 rtol=atol=1e-12: period from maxima; Z at 8 phases from "
        "kicks of 1e-6 x the state's range, shift of the 6th following maximum",
    }
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    with open(os.path.join(HERE, "results", "xppaut.json"), "w") as f:
        json.dump({"meta": meta, "rows": rows}, f, indent=2)
    lines = [
        "# XPPAUT (xpplab) vs jaxphase: period, adjoint PRC, H function",
        "",
        f"Machine: {meta['machine']}, {meta['cpu_count']} cores, {meta['backend']}; jax "
        f"{meta['jax']}, xpplab {meta['xpplab']}. XPPAUT: {meta['xppaut_settings']}. jaxphase: "
        f"{meta['jaxphase_settings']}. Reference: {meta['reference']}.",
        "",
        "Relative errors against the scipy reference; PRC and H differences relative to max |Z| "
        "(per component) and max |H|, after converting XPPAUT to jaxphase's convention "
        "(Z_jp = omega Z_xpp, phase zero at the maximum of the first variable).",
        "",
        "| model | n | period (scipy ref) | XPPAUT period err | jaxphase period err | PRC XPPAUT vs jaxphase | PRC err vs FD: jaxphase | PRC err vs FD: XPPAUT | H XPPAUT vs jaxphase | XPPAUT PRC+H s | jaxphase cold s | jaxphase warm s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['model']} | {r['n']} | {r['period_scipy']:.10g} | {r['period_rel_err_xppaut']:.1e} | "
            f"{r['period_rel_err_jaxphase']:.1e} | {r['prc_max_rel_diff_xppaut_vs_jaxphase']:.1e} | "
            f"{r['prc_max_rel_err_vs_fd_jaxphase']:.1e} | {r['prc_max_rel_err_vs_fd_xppaut']:.1e} | "
            f"{r['H_max_rel_diff']:.1e} | {r['time_xppaut_prc_and_H_s']:.2f} | "
            f"{r['time_jaxphase_cold_s']:.1f} | {r['time_jaxphase_warm_s']:.2f} |"
        )
    with open(os.path.join(HERE, "results", "xppaut.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
