"""Benchmark: gradients of asymptotic phases, implicit rule against central finite differences.

Van der Pol, mu = 1. In one run:

- d theta / d y0 of N_STATE = 10 000 states uniform in [-3, 3]^2: `phase_function`'s implicit
  derivative (jax.vmap(jax.value_and_grad(f)), phases and gradients together) against central
  finite differences of `asymptotic_phase` (2 n = 4 extra batched calls, step h);
- d theta / d mu of the same N_PARAM = 10 000 states, the cycle's dependence included (the cycle
  is found inside the differentiated function): jax.jacfwd over mu of the vmapped phase function
  (one cycle tangent serves all states), against central differences in mu (two cycles and two
  batched phase calls).

Accuracy is measured against a reference: the implicit derivative at rtol = atol = phase_tol =
1e-12 (tests/test_phase_function.py checks it against tight finite differences to ~1e-9).
Finite differences are run at the default tolerances (1e-9, the same as the implicit rule) and
at 1e-12 (their best case). Times are medians of repeated compiled calls, compile apart.

Run: python benchmarks/bench_phase_gradient.py   (writes benchmarks/results/phase_gradient.md/json)
"""

from __future__ import annotations

import json
import os
import platform

import jax
import jax.numpy as jnp
import numpy as np
from _timing import timed  # benchmarks/, the script's folder

import jaxphase as jp

HERE = os.path.dirname(os.path.abspath(__file__))
N_STATE = 10_000
N_PARAM = 10_000
TIGHT = dict(rtol=1e-12, atol=1e-12, phase_tol=1e-12)


def wrap(x):
    return (np.asarray(x) + np.pi) % (2 * np.pi) - np.pi


def rel_err(a, ref):
    ok = np.isfinite(ref).all(axis=-1) if ref.ndim > 1 else np.isfinite(ref)
    a, ref = a[ok], ref[ok]
    num = np.linalg.norm(np.atleast_2d(a - ref), axis=-1)
    den = np.linalg.norm(np.atleast_2d(ref), axis=-1)
    # The worst relative errors sit where the derivative nearly vanishes (d theta / d mu ~ 2e-4
    # at a few states): the absolute error is reported too.
    rel_err.abs_max = float(np.max(num))
    return float(np.median(num / den)), float(np.max(num / den))


def main():
    model = jp.VanDerPol(mu=1.0)
    cycle = jp.find_limit_cycle(model)
    rng = np.random.default_rng(0)
    ys = rng.uniform(-3, 3, (N_STATE, 2))
    yj = jnp.asarray(ys)
    rows, out = [], {"N_state": N_STATE, "N_param": N_PARAM}

    # --- d theta / d y0 ---------------------------------------------------------------------
    f = jp.phase_function(model, cycle)
    vg = jax.jit(jax.vmap(jax.value_and_grad(lambda y: f(y)[0])))
    (phase, grad), t_imp, c_imp = timed(lambda: vg(yj))
    f_ref = jp.phase_function(model, cycle, **TIGHT)
    vg_ref = jax.jit(jax.vmap(jax.value_and_grad(lambda y: f_ref(y)[0])))
    _, g_ref = jax.block_until_ready(vg_ref(yj))
    g_ref, grad = np.asarray(g_ref), np.asarray(grad)
    med, worst = rel_err(grad, g_ref)
    rows.append(
        (
            "d theta / d y0",
            N_STATE,
            "implicit (phase_function)",
            t_imp,
            c_imp,
            med,
            worst,
            rel_err.abs_max,
        )
    )
    out["state_implicit"] = dict(
        run_s=t_imp, compile_s=c_imp, rel_err_median=med, rel_err_max=worst
    )

    def fd_state(settings, h):
        pts = np.concatenate([ys + h * e for e in np.eye(2)] + [ys - h * e for e in np.eye(2)])
        ph = np.asarray(jp.asymptotic_phase(model, cycle, pts, **settings).phase)
        ph = ph.reshape(4, N_STATE)
        return np.stack([wrap(ph[i] - ph[i + 2]) / (2 * h) for i in range(2)], axis=1)

    for name, settings, h in (
        ("central FD, default tolerances (1e-9)", {}, 1e-4),
        ("central FD, tolerances 1e-12", TIGHT, 1e-5),
    ):
        g_fd, t_fd, c_fd = timed(lambda s=settings, h=h: fd_state(s, h), repeats=1)
        med, worst = rel_err(g_fd, g_ref)
        rows.append(
            (
                "d theta / d y0",
                N_STATE,
                f"{name}, h = {h:g}",
                t_fd,
                c_fd,
                med,
                worst,
                rel_err.abs_max,
            )
        )
        out[f"state_fd_{h:g}"] = dict(
            run_s=t_fd, compile_s=c_fd, rel_err_median=med, rel_err_max=worst
        )

    # --- d theta / d mu (cycle included) ------------------------------------------------------
    yp = yj[:N_PARAM]

    def phases(settings):
        def of(mu, y):
            m = jp.VanDerPol(mu=mu)
            f_mu = jp.phase_function(m, jp.find_limit_cycle(m), **settings)
            return jax.vmap(lambda yy: f_mu(yy)[0])(y)

        return jax.jacfwd(of)

    d_imp = jax.jit(phases({}))
    d, t_dm, c_dm = timed(lambda: d_imp(1.0, yp), repeats=3)
    d_ref = np.asarray(jax.jit(phases(TIGHT))(1.0, yp))
    med, worst = rel_err(np.asarray(d)[:, None], d_ref[:, None])
    rows.append(
        (
            "d theta / d mu",
            N_PARAM,
            "implicit, jax.jacfwd (cycle included)",
            *(t_dm, c_dm, med, worst, rel_err.abs_max),
        )
    )
    out["param_implicit"] = dict(run_s=t_dm, compile_s=c_dm, rel_err_median=med, rel_err_max=worst)

    def fd_mu(settings, h):
        ph = []
        for mu in (1.0 + h, 1.0 - h):
            m = jp.VanDerPol(mu=mu)
            ph.append(
                jp.asymptotic_phase(m, jp.find_limit_cycle(m), ys[:N_PARAM], **settings).phase
            )
        return wrap(np.asarray(ph[0]) - np.asarray(ph[1])) / (2 * h)

    for name, settings, h in (
        ("central FD, default tolerances (1e-9)", {}, 1e-4),
        ("central FD, tolerances 1e-12", TIGHT, 1e-4),
    ):
        d_fd, t_fd, c_fd = timed(lambda s=settings, h=h: fd_mu(s, h), repeats=1)
        med, worst = rel_err(d_fd[:, None], d_ref[:, None])
        rows.append(
            (
                "d theta / d mu",
                N_PARAM,
                f"{name}, h = {h:g}",
                t_fd,
                c_fd,
                med,
                worst,
                rel_err.abs_max,
            )
        )
        out[f"param_fd_{h:g}_{settings.get('rtol', 1e-9):g}"] = dict(
            run_s=t_fd, compile_s=c_fd, rel_err_median=med, rel_err_max=worst
        )

    load = os.getloadavg()[0]
    lines = [
        "# Phase-gradient benchmark (Van der Pol, mu = 1)",
        "",
        f"Machine: {os.cpu_count()} CPUs ({platform.machine()}), jax {jax.__version__}, load "
        f"{load:.1f} at the end of the run (shared machine: times are upper bounds). Reference: "
        "the implicit derivative at rtol = atol = phase_tol = 1e-12. Run time: median of "
        "compiled calls (FD: one call, which includes the finite-difference batches' own "
        "compilation only on first use, reported apart).",
        "",
        "| derivative | points | method | run [s] | compile [s] | rel. error median | rel. error max "
        "| abs. error max |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r[0]} | {r[1]} | {r[2]} | {r[3]:.3g} | {r[4]:.3g} | {r[5]:.1e} | {r[6]:.1e} "
            f"| {r[7]:.1e} |"
        )
    text = "\n".join(lines) + "\n"
    print(text)
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    with open(os.path.join(HERE, "results", "phase_gradient.md"), "w") as fh:
        fh.write(text)
    with open(os.path.join(HERE, "results", "phase_gradient.json"), "w") as fh:
        json.dump({**out, "load": load}, fh, indent=1)


if __name__ == "__main__":
    main()
