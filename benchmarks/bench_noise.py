"""Benchmark and paper check for noisy oscillators (issue 5). Run: python benchmarks/bench_noise.py

1. Return-time statistics of the paper's noisy Van der Pol oscillator on its three sections,
   32 paths x 40 cycles (1280 cycles) at dt = 0.005: jaxphase (scan engine, Euler-Maruyama and
   SRA1) against a numpy Euler-Maruyama loop (vectorised over paths, same crossing logic), in
   the same run. Compile time is reported separately.
2. The paper's claim that the mean return times match T = 6.6632 "to two decimals": 32 paths x
   1200 cycles for each reading of sigma, a dt/2 check, one single 1200-cycle trajectory, and a
   quasi-static estimate (the period under a frozen forcing F = n lambda, averaged over the
   stationary law of lambda).
Writes benchmarks/results/noise.md and noise.json.
"""

import json
import math
import os
import platform
import sys
import time

import jax
import numpy as np

import jaxphase as jp

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "results")


def numpy_em_return_times(P, t_total, dt, seed, transient, n=0.3, mu=1.0, theta=0.1, sigma=0.6):
    """The peer: Euler-Maruyama in numpy, vectorised over P paths, same sections, same rule
    (upward crossing, hysteresis 0.5, linear interpolation)."""
    rng = np.random.default_rng(seed)
    x = np.full(P, 2.0)
    v = np.zeros(P)
    lam = rng.normal(0, sigma / math.sqrt(2 * theta), P)
    normals = np.array([[1.0, 0.0], [0.0, -1.0], [1.0, 1.0]])
    offsets = np.array([0.0, 0.0, 0.1])

    def g(x, v):
        return x[:, None] * normals[None, :, 0] + v[:, None] * normals[None, :, 1] - offsets

    g0 = g(x, v)
    armed = np.zeros((P, 3), bool)
    last = np.full((P, 3), np.nan)
    tot = np.zeros((P, 3))
    cnt = np.zeros((P, 3))
    nsteps = int(math.ceil(t_total / dt))
    sq = math.sqrt(dt)
    for i in range(nsteps):
        t = i * dt
        dW = rng.normal(0, sq, P)
        v_old = v
        x, v, lam = (
            x + dt * v,
            v + dt * (mu * (1 - x**2) * v - x + n * lam),
            lam - dt * theta * lam + sigma * dW,
        )
        g1 = g(x, v)
        cross = (g0 < 0) & (g1 >= 0)
        if cross.any():
            s = g0 / np.where(cross, g0 - g1, 1.0)
            tc = t + s * dt
            vc = v_old + s[:, 2] * (v - v_old)  # v at the Sigma3 crossing
            adm = np.ones((P, 3), bool)
            adm[:, 2] = vc > 0
            c = cross & armed & adm & (tc >= transient)
            ok = c & np.isfinite(last)
            tot += np.where(ok, tc - last, 0.0)
            cnt += ok
            last = np.where(c, tc, last)
            armed &= ~c
        armed |= g1 < -0.5
        g0 = g1
    return tot.sum(0) / cnt.sum(0), cnt.sum(0)


def timed(f):
    t = time.perf_counter()
    out = f()
    jax.block_until_ready(jax.tree_util.tree_leaves(out))
    return out, time.perf_counter() - t


def main():
    res = {
        "machine": f"{platform.machine()} CPU, {os.cpu_count()} cores (shared)",
        "jax": jax.__version__,
    }
    model = jp.NoisyVanDerPol()
    P, cyc, dt = 32, 40, 0.005
    T = float(model.period_hint)
    key = jax.random.key(0)

    only_iso = "--isophases-only" in sys.argv
    # Recompute the phase diffusion rows only (section 4's D_phi), keep everything else.
    only_diff = "--diffusion-only" in sys.argv
    if only_diff:
        with open(os.path.join(OUT, "noise.json")) as fh:
            prev = json.load(fh)
        res.update({k: prev[k] for k in ("benchmark", "paper_check", "almost_isophases")})
        cycle = jp.find_limit_cycle(jp.VanDerPol())
        check = res["paper_check"]
        runs = check["runs"]
        m = jp.NoisyVanDerPol()
    if only_iso:  # recompute section 3 only, keep the other sections of the last full run
        with open(os.path.join(OUT, "noise.json")) as fh:
            prev = json.load(fh)
        res.update({k: prev[k] for k in ("benchmark", "paper_check", "phase_diffusion", "locking")})
        cycle = jp.find_limit_cycle(jp.VanDerPol())
        check = res["paper_check"]
        runs = check["runs"]
        m = jp.NoisyVanDerPol()
    if not (only_iso or only_diff):
        # ---- 1. benchmark -------------------------------------------------------------------
        bench = {}
        for name, scheme in [
            ("jaxphase EM", jp.EulerMaruyamaScheme()),
            ("jaxphase SRA1", jp.SRA1Scheme()),
        ]:
            run = lambda s=scheme: (
                jp.return_times(
                    model, key=key, num_paths=P, num_cycles=cyc, dt=dt, scheme=s, max_store=64
                ).total
            )
            _, first = timed(run)
            _, second = timed(run)
            rt = jp.return_times(
                model, key=key, num_paths=P, num_cycles=cyc, dt=dt, scheme=scheme, max_store=64
            )
            bench[name] = {
                "run_s": second,
                "compile_s": max(first - second, 0.0),
                "means": [float(m) for m in rt.mean],
            }
        transient = 3 * T
        (means, cnt), t_np = timed(
            lambda: numpy_em_return_times(P, cyc * T + transient, dt, 0, transient)
        )
        bench["numpy EM"] = {"run_s": t_np, "compile_s": 0.0, "means": [float(m) for m in means]}
        for k in ("jaxphase EM", "jaxphase SRA1"):
            bench[k]["speedup_vs_numpy"] = t_np / bench[k]["run_s"]
        res["benchmark"] = {
            "paths": P,
            "cycles_per_path": cyc,
            "dt": dt,
            "total_cycles": P * cyc,
            "steps_per_path": int(math.ceil((cyc * T + transient) / dt)),
            **bench,
        }
        print(json.dumps(res["benchmark"], indent=1))

        # ---- 2. paper check -----------------------------------------------------------------
        cycle = jp.find_limit_cycle(jp.VanDerPol())
        check = {"deterministic_period": float(cycle.period), "paper_T": 6.6632}
        runs = []
        for conv, ddt in [
            ("amplitude", 0.005),
            ("amplitude", 0.0025),
            ("increment-variance", 0.005),
            ("stationary-variance", 0.005),
        ]:
            m = jp.NoisyVanDerPol(convention=conv)
            rt, secs = timed(
                lambda m=m, ddt=ddt: jp.return_times(
                    m, key=jax.random.key(1), num_paths=32, num_cycles=1200, dt=ddt, max_store=2
                )
            )
            s = rt.summary()
            runs.append(
                {
                    "convention": conv,
                    "lambda_std": float(m.stationary_std),
                    "dt": ddt,
                    "paths": 32,
                    "cycles_per_path": 1200,
                    "seconds": secs,
                    "sections": s,
                }
            )
            print(
                conv, ddt, {k: (round(v["mean"], 4), round(v["stderr"], 4)) for k, v in s.items()}
            )
        m = jp.NoisyVanDerPol()
        rt, secs = timed(
            lambda: jp.return_times(
                m, key=jax.random.key(2), num_paths=1, num_cycles=1200, max_store=1300
            )
        )
        runs.append(
            {
                "convention": "amplitude",
                "dt": 0.005,
                "paths": 1,
                "cycles_per_path": 1200,
                "seconds": secs,
                "sections": rt.summary(),
                "note": "single trajectory as in the paper; standard error from 20 batch means",
            }
        )
        print("single", rt.summary())
        check["runs"] = runs

        # quasi-static: frozen forcing F = n lambda, lambda ~ N(0, s^2 / (2 theta))
        def vdp_F(t, y, p):
            x, v = y[0], y[1]
            return jax.numpy.stack([v, (1 - x**2) * v - x + p["F"]])

        Fs = np.linspace(-0.9, 0.9, 19)
        periods = []
        for F in Fs:
            c = jp.find_limit_cycle(
                jp.ODEOscillator(vdp_F, {"F": F}, y0=[2.0 + F, 0.0]), period_guess=7.0
            )
            periods.append(float(c.period))
        sF = 0.3 * float(m.stationary_std)
        w = np.exp(-(Fs**2) / (2 * sF**2))
        check["quasi_static"] = {
            "F": Fs.tolist(),
            "period": periods,
            "F_std": sF,
            "mean_period_|F|<0.9": float(np.sum(w * periods) / np.sum(w)),
            "P(|F|>1)": float(math.erfc(1 / (sF * math.sqrt(2)))),
        }
        print(
            "quasi-static",
            check["quasi_static"]["mean_period_|F|<0.9"],
            check["quasi_static"]["P(|F|>1)"],
        )
        res["paper_check"] = check

    # ---- 3. almost-isophases: residual spread against curve order (noisy Van der Pol) -------
    orders = []
    for order in () if only_diff else (0, 1, 2, 3):
        f, secs = timed(
            lambda order=order: jp.fit_almost_isophase(
                model,
                1.5,
                2.5,
                order=order,
                key=jax.random.key(3),
                orientation=-1.0,
                num_points=10,
                paths_per_point=64,
                num_steps=40,
                learning_rate=0.03,
                dt=0.01,
            )
        )
        orders.append(
            {
                "order": order,
                "coef": np.asarray(f.coef).tolist(),
                "residual_std": float(f.residual_std),
                "mc_floor": float(f.residual_se),
                "mean_return_time": float(f.mean_period),
                "seconds": secs,
                "early_fraction": float(f.early_fraction),
            }
        )
        print("order", orders[-1])
    if not only_diff:
        res["almost_isophases"] = orders

    if not only_iso:
        # ---- 4. phase diffusion and locking against noise intensity n ---------------------------
        diff, lock = [], []
        for n in (0.05, 0.1, 0.2, 0.3):
            pd = jp.phase_diffusion(
                jp.NoisyVanDerPol(n=n), cycle, 400.0, key=jax.random.key(4), num_paths=64
            )
            diff.append(
                {
                    "n": n,
                    "D_phi": pd.diffusion,
                    "D_phi_stderr": pd.diffusion_stderr,
                    "ambiguous_steps": pd.ambiguous_steps,
                    "phase_var_t400": float(pd.phase_variance[-1]),
                    "amplitude_var_t400": float(pd.amplitude_variance[-1]),
                    "amplitude_diffusion": pd.amplitude_diffusion,
                    "frequency": pd.frequency,
                }
            )
            if only_diff:
                continue
            f = jp.HarmonicForcing(
                jp.NoisyVanDerPol(n=n), amplitude=0.5, frequency=float(cycle.omega)
            )
            pl = jp.phase_locking(f, cycle, 500.0, key=jax.random.key(5), num_paths=32)
            lock.append(
                {
                    "n": n,
                    "bound95": pl.bound,
                    "max": pl.max_deviation,
                    "slips": pl.slips,
                    "paths": 32,
                }
            )
            print(diff[-1], lock[-1])
        res["phase_diffusion"] = diff
        res["locking"] = prev["locking"] if only_diff else lock

    os.makedirs(OUT, exist_ok=True)
    with open(os.path.join(OUT, "noise.json"), "w") as f:
        json.dump(res, f, indent=1)
    b = res["benchmark"]
    lines = [
        "# Noisy oscillators: benchmark and paper check",
        "",
        f"Machine: {res['machine']}, jax {res['jax']}. Times are wall seconds in one run.",
        "",
        f"## Return-time statistics, {b['paths']} paths x {b['cycles_per_path']} cycles "
        f"({b['total_cycles']} cycles), dt = {b['dt']}, three sections",
        "",
        "| method | run (s) | compile (s) | speed-up vs numpy | mean return times (S1, S2, S3) |",
        "|---|---|---|---|---|",
    ]
    for k in ("numpy EM", "jaxphase EM", "jaxphase SRA1"):
        r = b[k]
        lines.append(
            f"| {k} | {r['run_s']:.2f} | {r['compile_s']:.1f} | "
            f"{r.get('speedup_vs_numpy', 1.0):.1f} | "
            + ", ".join(f"{x:.3f}" for x in r["means"])
            + " |"
        )
    lines += [
        "",
        f"## Mean return times vs the paper's T = 6.6632 (deterministic "
        f"{check['deterministic_period']:.6f})",
        "",
        "| sigma reading | std(lambda) | dt | paths x cycles | S1 | S2 | S3 |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        cells = [f"{v['mean']:.4f} ± {v['stderr']:.4f}" for v in r["sections"].values()]
        lines.append(
            f"| {r['convention']} | {r.get('lambda_std', float(m.stationary_std)):.3f} | "
            f"{r['dt']} | {r['paths']} x {r['cycles_per_path']} | " + " | ".join(cells) + " |"
        )
    q = check["quasi_static"]
    lines += [
        "",
        f"Quasi-static estimate (frozen F = n lambda, std {q['F_std']:.3f}, |F| < 0.9): "
        f"mean period {q['mean_period_|F|<0.9']:.4f}; P(|F| > 1, oscillation quenched) = "
        f"{q['P(|F|>1)']:.4f}.",
        "",
    ]
    lines += [
        "## Almost-isophases of the noisy Van der Pol oscillator (optax fit)",
        "",
        "10 nodes on r in [1.5, 2.5] around the origin through the x > 0 axis, 64 paths per "
        "node, 40 Adam steps; residual = std of node mean return times with fresh noise "
        "(256 paths per node), floor = its Monte-Carlo error.",
        "",
        "| order | residual std | MC floor | mean return time | coefficients |",
        "|---|---|---|---|---|",
    ]
    for o in res["almost_isophases"]:
        lines.append(
            f"| {o['order']} | {o['residual_std']:.3f} | {o['mc_floor']:.3f} | "
            f"{o['mean_return_time']:.3f} | {np.round(o['coef'], 3).tolist()} |"
        )
    lines += [
        "",
        "## Phase diffusion and noisy locking against intensity n",
        "",
        "64 paths from the cycle, t = 400 (diffusion); forcing 0.5 cos(omega t) on x', "
        "32 paths, t = 500 (locking; deviation from the noise-free forced trajectory).",
        "",
        "| n | D_phi ± standard error (rad²/t) | Var phase (t=400) | Var amplitude (t=400) | ratio | "
        "locking bound 95 % (rad) | max | slips |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for d, lk in zip(res["phase_diffusion"], res["locking"], strict=True):
        lines.append(
            f"| {d['n']} | {d['D_phi']:.3g} ± {d.get('D_phi_stderr', float('nan')):.2g} | "
            f"{d['phase_var_t400']:.3g} | "
            f"{d['amplitude_var_t400']:.3g} | "
            f"{d['phase_var_t400'] / d['amplitude_var_t400']:.0f} | {lk['bound95']:.3f} | "
            f"{lk['max']:.3f} | {lk['slips']}/{lk['paths']} |"
        )
    lines.append("")
    with open(os.path.join(OUT, "noise.md"), "w") as f:
        f.write("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
