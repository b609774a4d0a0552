"""Benchmark: XPPAUT (xpplab) vs jaxphase on every periodic file of XPPAUT's example corpus.

bench_xppaut.py compares period, adjoint PRC and H on five hand-picked models with numpy
transcriptions; this script does the period, Floquet multipliers and adjoint PRC for *every*
file of xpplab's ``examples/`` that is periodic, decided without jaxphase's cycle finder:

1. Candidates: every example file that ``jp.load_ode`` loads (found in one process). Files with
   ``wiener`` noise, maps (``@ meth=discrete``), Volterra integrals (``int{...}``), resets
   (``global``) and right-hand sides that read ``t`` (the translator's ``explicit_time``, or
   XPPAUT's own ``rhs`` changing with ``t``) get a row saying so and are not compared.
2. Periodic means both of:

   - XPPAUT finds a limit cycle: ``limit_cycle()`` with the file's method and dt after the file's
     ``total`` as transient (then ``10 x total`` where XPPAUT says the oscillation has not
     settled), giving ``T0``; then again with 4th-order
     Runge-Kutta at dt = T0/4000 after 20 T0, giving XPPAUT's period ``T_xpp``;
   - scipy's referee agrees (DOP853, transient ``max(total, 20 T_xpp)`` at rtol 1e-10 (up to
     100 times longer where the orbit settles slowly: see ``scipy_referee``), then
     12 T_xpp at rtol = atol = 1e-12 on the loaded vector field): over the last four returns to
     an upward mid-range crossing of the first variable, the return time nearest ``T_xpp``
     varies by <= 1e-6 relative, the state closes to <= 1e-6 of each component's range, no
     crossing in between closes (to 1e-4: ``T_xpp`` is the minimal period), and the return time
     agrees with ``T_xpp`` to 1e-3 (the same orbit; accuracy is a column). Its mean is the
     reference period ``T_ref``.

   The loaded vector field is the jaxphase translation of the file, checked here against
   XPPAUT's own ``rhs`` on the reference cycle (column "rhs vs XPPAUT"; the census checks it to
   1e-12 at other states); nothing of jaxphase's cycle, Floquet or PRC code is used.
3. For each periodic file:

   - jaxphase: ``find_limit_cycle(model, throw=False)`` with the defaults (as a user would); if
     that is not SUCCESS, again with ``period_guess=T_xpp`` (column "guess"); then
     ``phase_response(model, cycle, num_points=256)`` (AdjointPRC);
   - XPPAUT: its adjoint PRC (Numerics > Averaging > Adjoint) along the Runge-Kutta period;
   - scipy references, all on copies integrated as one stacked system (one step sequence, so
     the integration error cancels in the central differences), DOP853 rtol = atol = 1e-12:
     the monodromy by central differences of the flow over ``T_ref`` (kicks 1e-5 and 1e-4 x each
     component's range; their eigenvalues' difference is the reference's own check), and
     ``Z`` at 8 phases by central kicks of 1e-5 x range and the shift of the K-th following
     crossing (K chosen from the reference's own second multiplier so that ``|mu_2|^K <=
     1e-9`` already for K - 1, 3 <= K <= 41; K - 1 vs K is the reference's own check).

Conventions: jaxphase's (Z in rad per unit state, Z . F = omega, phase zero at a maximum of the
first state). XPPAUT's Z (time units, Z . F = 1) is multiplied by omega and its phase is
shifted to the same maximum. Where the first state has several local maxima per period, the
reference's phase zero is the one of its own maxima nearest jaxphase's ``y0`` (a choice of
convention, not a number taken from jaxphase; column "zero").

Columns and tolerances (a jaxphase SUCCESS beyond any of them is **WRONG** and the script exits
1):

- period err: ``|T - T_ref| / T_ref``; WRONG above 1e-8 (the reference's crossings are located
  on a 1e-12 dense output; jaxphase's Newton tolerance is 1e-10).
- mult err: ``max |mu_jp - mu_ref|`` over jaxphase's resolved multipliers, each matched to the
  nearest eigenvalue of the finite-difference monodromy (absolute: multipliers below ~1e-5 are
  not resolved by finite differences and compare as equal); WRONG above 1e-5 + 10 x the
  reference's own check.
- PRC: ``max |Z_k - Z_ref,k| range_k / max_{k,theta} |Z_jp,k range_k|`` (each component in
  radians per kick of its full range on the orbit, so states in different units compare; a
  component with a tiny Z does not inflate the error), at the 8 phases (vs FD) or on jaxphase's
  256-point grid (XPPAUT vs jaxphase); WRONG above 1e-6 + 10 x the reference's error estimate
  (its K - 1 vs K difference times max(1, mu/(1 - mu)), mu = |mu_2|: the geometric tail of the
  kick's transient). A reference whose error estimate (or multiplier check) exceeds 1e-4
  decides nothing.

Each file runs in its own processes with a timeout each (``--timeout``, default 480 s): first
XPPAUT's first stage alone (no JAX import: most files have no XPPAUT period and stop there),
then, where XPPAUT finds a period, everything else. A timeout is no answer within it on a
shared machine, not a wrong answer.

xpplab is GPL and not a jaxphase dependency: ``pip install xpplab``.
Run: python benchmarks/bench_xppaut_periodic.py [--files a.ode b.ode ...] [--jobs N] [--resume]
[--timeout S] [--triage-timeout S] | --table
(writes benchmarks/results/xppaut-periodic.md and .json; named files replace their rows;
``--resume`` skips files that already have a row; ``--table`` rewrites the .md from the .json).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import os
import subprocess
import sys
import threading
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
# The checkout this script is in, not an installed jaxphase (sys.path[0] is benchmarks/).
sys.path.insert(0, os.path.dirname(HERE))
RESULTS = os.path.join(HERE, "results")
TIMEOUT_S = 480

TOL_PERIOD = 1e-8
TOL_MULT = 1e-5
TOL_PRC = 1e-6
REF_CONVERGED = 1e-4  # a reference check above this decides nothing
AGREE_XPP = 1e-3  # XPPAUT's period vs scipy's return time: the same orbit
REGULAR = 1e-6  # spread of the return times, closure (x range)
MINIMAL = 1e-4  # an intermediate crossing closer than this: not the minimal period
N_PHASES = 8
KICK = 1e-5
KICKS_MONODROMY = (1e-5, 1e-4)


def _examples():
    import xpplab

    d = os.path.join(os.path.dirname(xpplab.__file__), "examples")
    return d, sorted(f for f in os.listdir(d) if f.endswith(".ode"))


def periodic_interp(theta, grid, values):
    """Linear interpolation of samples ``values`` at phases ``grid`` (any order, mod 2 pi)."""
    th = np.mod(grid, 2 * np.pi)
    order = np.argsort(th)
    g, v = th[order], values[order]
    g = np.concatenate([g[-1:] - 2 * np.pi, g, g[:1] + 2 * np.pi])
    v = np.concatenate([v[-1:], v, v[:1]])
    return np.interp(np.mod(theta, 2 * np.pi), g, v)


# -- XPPAUT ------------------------------------------------------------------------------------


def _first_line(e):
    return f"{type(e).__name__}: {(str(e).splitlines() or [''])[0][:90]}"


def xppaut_side(path, total, names, first_stage_only=False):
    """XPPAUT's period (file settings, then RK4 at T/4000) and its adjoint PRC."""
    import xpplab

    out = {}
    m = xpplab.load(path)
    try:
        m.set(bound=1e9, maxstor=2_000_000)
        T0 = None
        for tr in (total, 10 * total):
            try:
                T0, _ = m.limit_cycle(transient=tr)
                break
            except Exception as e:  # noqa: BLE001 - XPPAUT's failure is a row of the table
                out["xppaut"] = _first_line(e)
                # Only an oscillation that has not settled gets the longer transient.
                if "not periodic yet" not in str(e):
                    break
        if T0 is None:
            return out
        out.pop("xppaut", None)
        out["xppaut_period_file_settings"] = float(T0)
        if first_stage_only:
            return out
        try:
            m.set(meth="rungekutta", dt=T0 / 4000)
            per, _ = m.limit_cycle(transient=20 * T0)
            m.set(dt=per / 4000)
            tab = m.phase_response(transient=20 * T0, period=per)
            orbit = m.last_run()
        except Exception as e:  # noqa: BLE001
            out["xppaut_period"] = float(T0)
            out["xppaut_prc"] = _first_line(e)
            return out
        out["xppaut_period"] = float(per)
        cols = {c.lower(): c for c in tab.columns}
        ocols = {c.lower(): c for c in orbit.columns} if hasattr(orbit, "columns") else cols
        out["_t"] = np.asarray(tab["T"]) - float(tab["T"][0])
        out["_Z"] = np.stack([np.asarray(tab[cols[v]]) for v in names], axis=1)
        out["_orbit"] = np.stack([np.asarray(orbit[ocols[v]]) for v in names], axis=1)
        out["_orbit_t"] = np.asarray(orbit.t) - float(orbit.t[0])
        out["_rhs"] = lambda y, t=0.0, mm=m: np.asarray(mm.rhs(np.asarray(y, float), t))
        out["_model"] = m
        m = None  # kept open for the rhs check; closed by the caller
        return out
    finally:
        if m is not None:
            m.close()


def reads_t_xppaut(path, y):
    """XPPAUT's own right-hand side at one state and three times: does it depend on t?"""
    import xpplab

    m = xpplab.load(path)
    try:
        f = [np.asarray(m.rhs(np.asarray(y, float), t)) for t in (0.0, 0.731, 2.37)]
    finally:
        m.close()
    scale = 1e-12 * (1 + np.abs(f[0]).max())
    return any(np.abs(g - f[0]).max() > scale for g in f[1:])


# -- scipy ---------------------------------------------------------------------------------------


class _Field:
    """The loaded vector field, evaluated through numpy on stacked copies (n, m)."""

    def __init__(self, model):
        import jax

        one = lambda y: model.vector_field(0.0, y, None)
        self.n = model.n
        self._f1 = jax.jit(one)
        self._fm = jax.jit(jax.vmap(one, in_axes=1, out_axes=1))
        self._cache = (None, None)

    def one(self, t, y):
        return np.asarray(self._f1(y))

    def many(self, t, y):
        key = (t, y.tobytes())
        if self._cache[0] != key:
            self._cache = (key, np.asarray(self._fm(y.reshape(self.n, -1))).ravel())
        return self._cache[1]


TIGHT = dict(method="DOP853", rtol=1e-12, atol=1e-12)


def _crossings(sol, t0, t1, mid, npts=20001):
    """Upward crossings of sol(t)[0] through mid on [t0, t1], refined by brentq."""
    from scipy.optimize import brentq

    ts = np.linspace(t0, t1, npts)
    x = sol(ts)[0] - mid
    idx = np.nonzero((x[:-1] < 0) & (x[1:] >= 0))[0]
    g = lambda t: sol(t)[0] - mid
    return np.array([brentq(g, ts[i], ts[i + 1], xtol=1e-14, rtol=1e-15) for i in idx])


def scipy_referee(field, y0, total, T_x):
    """Is there a regular oscillation with XPPAUT's period? Returns a dict (see the docstring).

    Where the return time already agrees with XPPAUT's and varies by < 1e-4 but the orbit has
    not settled to 1e-6 (a slowly contracting direction: evelyn.ode's sodium, tau = 200), the
    transient is extended tenfold, twice (up to 100 x the first)."""
    from scipy.integrate import solve_ivp

    tr = max(total, 20 * T_x)
    y, done = np.asarray(y0, float), 0.0
    for factor in (1, 9, 90):
        s = solve_ivp(field.one, (0, factor * tr), y, method="DOP853", rtol=1e-10, atol=1e-10)
        if s.status != 0:
            return {"scipy": f"failed: {s.message[:60]}"}
        y, done = s.y[:, -1], done + factor * tr
        out = _referee_once(field, y, T_x)
        out["scipy_transient"] = done
        if out.get("scipy") == "regular" or not (
            out.get("scipy_agree", 1.0) <= AGREE_XPP and out.get("scipy_spread", 1.0) < 1e-4
        ):
            return out
    return out


def _referee_once(field, y, T_x):
    from scipy.integrate import solve_ivp

    out = {}
    span = 12 * T_x
    s = solve_ivp(field.one, (0, span), y, dense_output=True, **TIGHT)
    if s.status != 0:
        return {"scipy": f"failed: {s.message[:60]}"}
    ys = s.sol(np.linspace(0, span, 20001))
    lo, hi = ys.min(axis=1), ys.max(axis=1)
    rng = hi - lo
    if rng[0] < 1e-8 * (1 + np.abs(hi[0])):
        return {"scipy": "no oscillation of the first variable"}
    scale = np.where(rng > 1e-9 * rng.max(), rng, rng.max())
    mid = lo[0] + 0.5 * rng[0]
    tc = _crossings(s.sol, 0, span, mid)
    yc = s.sol(tc).T if len(tc) else np.zeros((0, len(y)))
    P, clos, inner = [], [], []
    for i in range(len(tc)):
        j = int(np.argmin(np.abs(tc - (tc[i] + T_x))))
        if j <= i or abs(tc[j] - tc[i] - T_x) > 0.25 * T_x:
            continue
        P.append(tc[j] - tc[i])
        clos.append(float(np.max(np.abs(yc[j] - yc[i]) / scale)))
        inner += [float(np.max(np.abs(yc[k] - yc[i]) / scale)) for k in range(i + 1, j)]
    if len(P) < 4:
        return {"scipy": f"{len(P)} returns near T_xpp"}
    P, clos = np.array(P[-4:]), max(clos[-4:])
    T = float(P.mean())
    out.update(
        scipy_period=T,
        scipy_spread=float(np.ptp(P) / T),
        scipy_closure=clos,
        scipy_agree=abs(T - T_x) / T,
    )
    why = []
    if np.ptp(P) > REGULAR * T:
        why.append(f"return times vary by {np.ptp(P) / T:.1e}")
    if clos > REGULAR:
        why.append(f"closes to {clos:.1e} of the range only")
    if inner and min(inner) < MINIMAL:
        why.append("closes before T_xpp (XPPAUT's period is a multiple)")
    if out["scipy_agree"] > AGREE_XPP:
        why.append(f"return time {T:.8g} vs XPPAUT {T_x:.8g}")
    out["scipy"] = "regular" if not why else "; ".join(why)
    out["_sol"], out["_span"], out["_range"], out["_scale"], out["_mid"] = (
        s.sol,
        span,
        rng,
        scale,
        mid,
    )
    return out


def _maxima(field, sol, t0, T):
    """Local maxima of the first state on [t0, t0 + T): times (refined on x0' = 0)."""
    from scipy.optimize import brentq

    ts = np.linspace(t0, t0 + T, 8001)
    d = np.array([field.one(0, sol(t))[0] for t in ts])
    idx = np.nonzero((d[:-1] > 0) & (d[1:] <= 0))[0]
    g = lambda t: field.one(0, sol(t))[0]
    return np.array([brentq(g, ts[i], ts[i + 1], xtol=1e-14, rtol=1e-15) for i in idx])


def _on_cycle(field, ystar, times):
    from scipy.integrate import solve_ivp

    if times[-1] <= 0:
        return np.array([ystar])
    s = solve_ivp(field.one, (0, times[-1]), ystar, t_eval=times, **TIGHT)
    out = s.y.T
    out[0] = ystar
    return out


def monodromy_fd(field, ystar, T, scale):
    """Central-difference monodromy over T, for each kick size (one stacked integration)."""
    from scipy.integrate import solve_ivp

    n = len(ystar)
    copies = []
    for kick in KICKS_MONODROMY:
        for k in range(n):
            for sgn in (1.0, -1.0):
                c = ystar.copy()
                c[k] += sgn * kick * scale[k]
                copies.append(c)
    Y0 = np.array(copies).T
    s = solve_ivp(field.many, (0, T), Y0.ravel(), **TIGHT)
    if s.status != 0:
        raise RuntimeError(f"monodromy: {s.message}")
    Y = s.y[:, -1].reshape(n, -1)
    Ms = []
    for a, kick in enumerate(KICKS_MONODROMY):
        blk = Y[:, a * 2 * n : (a + 1) * 2 * n]
        Ms.append((blk[:, 0::2] - blk[:, 1::2]) / (2 * kick * scale[None, :]))
    return Ms


def _sorted_eigs(M):
    mu = np.linalg.eigvals(M)
    return mu[np.argsort(-np.abs(mu))]


def _match_err(a, b):
    """max over a of the distance to the nearest element of b."""
    return float(max(np.min(np.abs(b - x)) for x in a)) if len(a) else 0.0


def prc_fd(field, ystar, T, mid, scale, ks):
    """Z at N_PHASES phases from central kicks and the shift of the K-th following crossing."""
    from scipy.integrate import solve_ivp

    n = len(ystar)
    omega = 2 * np.pi / T
    phases = 2 * np.pi * np.arange(N_PHASES) / N_PHASES
    t_ph = phases / omega
    gam = _on_cycle(field, ystar, t_ph)
    h = KICK * scale
    copies = []
    for i in range(N_PHASES):
        for k in range(n):
            for sgn in (1.0, -1.0):
                c = gam[i].copy()
                c[k] += sgn * h[k]
                copies.append(c)
    Y0 = np.array(copies).T
    m = Y0.shape[1]
    # Unperturbed crossing times after phase zero (the reference's own, on the cycle).
    s0 = solve_ivp(field.one, (0, (max(ks) + 1.5) * T), ystar, dense_output=True, **TIGHT)
    tc0 = _crossings(s0.sol, 0, (max(ks) + 1.5) * T, mid, npts=int(200 * (max(ks) + 1.5)))

    def make_event(j):
        def e(t, y):
            return y[j] - mid  # component 0 of copy j (y is (n, m) raveled)

        e.direction = 1
        return e

    events = [make_event(j) for j in range(m)]
    s = solve_ivp(field.many, (0, (max(ks) + 1) * T), Y0.ravel(), events=events, **TIGHT)
    if s.status != 0:
        raise RuntimeError(f"PRC reference: {s.message}")
    Zs = {}
    for K in ks:
        shift = np.zeros(m)
        for j in range(m):
            i = j // (2 * n)
            # the unperturbed crossing about K periods after the kick, in the copy's time
            want_abs = tc0[np.argmin(np.abs(tc0 - (t_ph[i] + K * T)))]
            want = want_abs - t_ph[i]
            tk = s.t_events[j]
            if len(tk) == 0 or np.min(np.abs(tk - want)) > 0.25 * T:
                raise RuntimeError(f"PRC reference: no crossing near t = {want:.6g} (copy {j})")
            shift[j] = -omega * (tk[np.argmin(np.abs(tk - want))] - want)
        shift = shift.reshape(N_PHASES, n, 2)
        Zs[K] = (shift[..., 0] - shift[..., 1]) / (2 * h)
    return phases, Zs


# -- one file (child process) ------------------------------------------------------------------


def run_one(path):
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxphase as jp

    name = os.path.basename(path)
    log = lambda msg: print(f"[{name}] {msg}", file=sys.stderr, flush=True)
    row = {"file": name}
    model = jp.load_ode(path)
    row["n"] = model.n
    total = float(model.period_hint)
    names = [v.lower() for v in model.state_names]
    t0 = time.perf_counter()
    xpp = xppaut_side(path, total, names)
    row.update({k: v for k, v in xpp.items() if not k.startswith("_")})
    row["xppaut_s"] = round(time.perf_counter() - t0, 2)
    if "xppaut_period" not in xpp:
        row["periodic"] = False
        row["why"] = f"XPPAUT: {xpp.get('xppaut', 'no period')}"
        return row
    T_x = xpp["xppaut_period"]
    log(f"XPPAUT T = {T_x:.10g}; scipy referee ...")
    field = _Field(model)
    t0 = time.perf_counter()
    try:
        ref = scipy_referee(field, np.asarray(model.default_y0, float), total, T_x)
    except Exception as e:  # noqa: BLE001
        ref = {"scipy": _first_line(e)}
    row.update({k: v for k, v in ref.items() if not k.startswith("_")})
    row["scipy_s"] = round(time.perf_counter() - t0, 1)
    if ref.get("scipy") != "regular":
        row["periodic"] = False
        row["why"] = f"scipy: {ref.get('scipy')}"
        if "_model" in xpp:
            xpp["_model"].close()
        return row
    T_ref, sol, rng, scale, mid = (
        ref[k] for k in ("scipy_period", "_sol", "_range", "_scale", "_mid")
    )
    # A limit cycle, not a centre (linc.ode: every orbit closes): the non-trivial multipliers of
    # the monodromy (central differences of scipy flows) must be inside the unit circle.
    t0 = time.perf_counter()
    try:
        tm = _maxima(field, sol, 0.0, T_ref)
        if len(tm) == 0:
            raise RuntimeError("no maximum of the first state on the reference cycle")
        ym = sol(tm).T
        Ms = monodromy_fd(field, ym[int(np.argmax(ym[:, 0]))], T_ref, scale)
    except Exception as e:  # noqa: BLE001
        Ms = None
        row["periodic"], row["why"] = False, f"scipy monodromy: {_first_line(e)}"
    if Ms is not None:
        mus = [_sorted_eigs(M) for M in Ms]
        row["multipliers_ref"] = [[float(z.real), float(z.imag)] for z in mus[0]]
        row["mult_ref_check"] = _match_err(mus[0], mus[1])
        triv = int(np.argmin(np.abs(mus[0] - 1)))
        others = np.delete(mus[0], triv)
        mu2 = float(np.abs(others).max()) if len(others) else 0.0
        row["mu2_ref"], row["mu1_ref_minus_1"] = mu2, float(abs(mus[0][triv] - 1))
        row["monodromy_s"] = round(time.perf_counter() - t0, 1)
        if mu2 >= 1 - 1e-6:
            row["periodic"] = False
            row["why"] = (
                f"not an attracting limit cycle: scipy's monodromy has |mu_2| = {mu2:.10g} "
                "(a centre, or neutral)"
            )
    if row.get("periodic") is False:
        if "_model" in xpp:
            xpp["_model"].close()
        return row
    row["periodic"] = True
    print(json.dumps(row), file=sys.stderr, flush=True)  # the reference sides, if jaxphase hangs
    # jaxphase: the defaults first, as a user would; XPPAUT's period as the guess if needed.
    log("jaxphase ...")
    t0 = time.perf_counter()
    try:
        cycle = jp.find_limit_cycle(model, throw=False)
        row["guess"] = "default"
        if int(cycle.status) != 0:
            row["status_default"] = jp.CycleStatus(int(cycle.status)).name
            cycle = jp.find_limit_cycle(model, period_guess=T_x, throw=False)
            row["guess"] = "T_xpp"
        row["status"] = jp.CycleStatus(int(cycle.status)).name
    except ValueError as e:
        row["status"] = "REFUSED"
        row["message"] = (str(e).splitlines() or [""])[0][:120]
        cycle = None
    row["jaxphase_cycle_s"] = round(time.perf_counter() - t0, 1)
    prc = None
    if row["status"] == "SUCCESS":
        row["period_jaxphase"] = float(cycle.period)
        row["period_rel_err"] = abs(float(cycle.period) - T_ref) / T_ref
        t0 = time.perf_counter()
        prc = jp.phase_response(model, cycle, num_points=256)
        row["jaxphase_prc_s"] = round(time.perf_counter() - t0, 1)
        row["prc_status_ok"] = bool(np.all(np.asarray(prc.status) == 0))
        mu = np.asarray(cycle.floquet_multipliers).astype(complex)
        res = (
            np.asarray(cycle.floquet_resolved, bool)
            if cycle.floquet_resolved is not None
            else np.ones(len(mu), bool)
        )
        row["multipliers_jaxphase"] = [[float(z.real), float(z.imag)] for z in mu]
        row["multipliers_resolved"] = res.tolist()
    # The reference cycle's phase zero: a maximum of the first state (the global one, or the one
    # nearest jaxphase's y0 where there are several: the same convention point).
    log("scipy references ...")
    t0 = time.perf_counter()
    try:
        if cycle is not None and row["status"] == "SUCCESS" and len(tm) > 1:
            pick = int(np.argmin(np.max(np.abs(ym - np.asarray(cycle.y0)) / scale, axis=1)))
        else:
            pick = int(np.argmax(ym[:, 0]))
        row["zero"] = "max" if len(tm) == 1 else f"max {pick + 1} of {len(tm)}"
        ystar = sol(tm[pick])
        if row["status"] == "SUCCESS":
            row["y0_distance"] = float(np.max(np.abs(ystar - np.asarray(cycle.y0)) / scale))
        # XPPAUT's own rhs at the reference's phase-zero state
        if "_rhs" in xpp:
            fx, fj = xpp["_rhs"](ystar), field.one(0, ystar)
            row["rhs_vs_xppaut"] = float(np.max(np.abs(fx - fj)) / (np.abs(fj).max() + 1e-300))
        # K - 1 periods already bring the kick's transient below 1e-9 (so K - 1 vs K checks
        # the reference, not the transient).
        K = 41
        if mu2 < 1:
            K = int(np.clip(np.ceil(np.log(1e-9) / np.log(max(mu2, 1e-30))) + 1, 3, 41))
        row["fd_K"] = K
        phases, Zs = prc_fd(field, ystar, T_ref, mid, scale, (K - 1, K))
        Z_ref = Zs[K]
        row["time_ref_s"] = round(time.perf_counter() - t0, 1)
    except Exception as e:  # noqa: BLE001 - a failed reference decides nothing
        row["reference"] = _first_line(e)
        log(f"reference failed: {row['reference']}")
        Z_ref = None
    omega_ref = 2 * np.pi / T_ref
    if Z_ref is not None:
        # the reference's own check, in the comparison's units
        zs = np.abs(Z_ref * scale).max()
        row["fd_ref_check"] = float(np.max(np.abs(Zs[K - 1] - Z_ref) * scale) / zs)
    # XPPAUT's PRC in jaxphase's convention (phase zero at the reference's chosen maximum)
    Zx_on = None
    if "_Z" in xpp and Z_ref is not None:
        o, ot = xpp["_orbit"], xpp["_orbit_t"]
        dist = np.max(np.abs(o - ystar) / scale, axis=1)
        j = int(np.argmin(dist[:-1]))
        x0 = o[:, 0]
        jm, jp1 = (j - 1) % (len(o) - 1), (j + 1) % (len(o) - 1)
        den = x0[jm] - 2 * x0[j] + x0[jp1]
        frac = 0.5 * (x0[jm] - x0[jp1]) / den if den != 0 else 0.0
        t_max = ot[j] + frac * (ot[1] - ot[0])
        om_x = 2 * np.pi / xpp["xppaut_period"]
        theta_x = om_x * (xpp["_t"] - t_max)
        Zx = om_x * xpp["_Z"]

        def on(theta):
            return np.stack(
                [periodic_interp(theta, theta_x[:-1], Zx[:-1, k]) for k in range(model.n)], 1
            )

        Zx_ref = on(phases)
        zs = np.abs(Z_ref * scale).max()
        row["prc_err_xppaut_vs_fd"] = float(np.max(np.abs(Zx_ref - Z_ref) * scale) / zs)
        Zx_on = on
    if "_model" in xpp:
        xpp["_model"].close()
    if prc is not None:
        grid = np.asarray(prc.theta)
        Zjp = np.asarray(prc.Z)
        zs = np.abs(Zjp * scale).max()
        if Z_ref is not None:
            idx = np.round(phases / (2 * np.pi) * len(grid)).astype(int)
            row["prc_err_jaxphase_vs_fd"] = float(np.max(np.abs(Zjp[idx] - Z_ref) * scale) / zs)
            mu_jp = np.array([complex(*z) for z in row["multipliers_jaxphase"]])
            res = np.array(row["multipliers_resolved"])
            row["mult_err"] = _match_err(mu_jp[res], mus[0])
        if Zx_on is not None:
            row["prc_err_xppaut_vs_jaxphase"] = float(
                np.max(np.abs(Zx_on(grid) - Zjp) * scale) / zs
            )
    row["omega_ref"] = omega_ref
    judge(row)
    return row


def fd_ref_error(row):
    """The FD PRC reference's error estimate: its K - 1 vs K difference, times mu/(1 - mu) for
    a kick transient decaying like mu = |mu_2|^K per period (the geometric tail after K: for
    slowly contracting cycles the difference alone underestimates it)."""
    mu = row.get("mu2_ref", 0.0)
    return row["fd_ref_check"] * max(1.0, mu / max(1.0 - mu, 1e-12))


def judge(row):
    """WRONG where a jaxphase SUCCESS disagrees with the reference beyond the stated tolerance."""
    if row.get("status") != "SUCCESS":
        return
    bad = []
    if row.get("period_rel_err", 0.0) > TOL_PERIOD:
        bad.append(f"period {row['period_rel_err']:.1e} > {TOL_PERIOD:g}")
    if "mult_err" in row:
        tol = TOL_MULT + 10 * row["mult_ref_check"]
        if row["mult_ref_check"] <= REF_CONVERGED and row["mult_err"] > tol:
            bad.append(f"multipliers {row['mult_err']:.1e} > {tol:.1e}")
    if "prc_err_jaxphase_vs_fd" in row:
        err = fd_ref_error(row)
        tol = TOL_PRC + 10 * err
        if err <= REF_CONVERGED and row["prc_err_jaxphase_vs_fd"] > tol:
            bad.append(f"PRC {row['prc_err_jaxphase_vs_fd']:.1e} > {tol:.1e}")
    if not row.get("prc_status_ok", True):
        bad.append("PRC status not all SUCCESS")
    row["wrong"] = bad


# -- the table (parent) -------------------------------------------------------------------------


def _e(x, fmt=".1e"):
    return "" if x is None else format(x, fmt)


def table(rows, meta=None):
    lines = [
        "# XPPAUT (xpplab) vs jaxphase on every periodic file of XPPAUT's corpus",
        "",
        "Generated by benchmarks/bench_xppaut_periodic.py (its docstring states the method). "
        "Periodic = XPPAUT's `limit_cycle()` finds a period (file settings, then RK4 at "
        "dt = T/4000: `T_xpp`) and scipy's referee (DOP853 at 1e-12 on the loaded field, "
        "checked against XPPAUT's `rhs`) sees a regular oscillation returning at T_xpp to 1e-3 "
        "(spread and closure <= 1e-6, minimal). T_ref: scipy's return time.",
        "",
        "Columns: *period err* `|T - T_ref|/T_ref` (WRONG > 1e-8); *mult err* max |mu_jp - "
        "mu_ref| over jaxphase's resolved multipliers, mu_ref the eigenvalues of a "
        "central-difference monodromy of scipy flows (WRONG > 1e-5 + 10 x the reference's own "
        "check, kicks 1e-5 vs 1e-4 x range); *PRC* `max |Z_k - Z_ref,k| range_k / max |Z_jp,k "
        "range_k|` in jaxphase's convention (XPPAUT's Z x omega, phase zero at the same "
        "maximum of the first variable): vs FD at 8 phases from direct central kicks of 1e-5 x "
        "range (WRONG > 1e-6 + 10 x the reference's error estimate: FD K-1 vs K times max(1, mu_2/(1 - mu_2)); none where that exceeds 1e-4), XPPAUT vs jaxphase on 256 phases. *rhs*: "
        "max |F_jaxphase - F_XPPAUT| / max |F| at the reference's phase zero. *guess*: "
        "jaxphase's defaults, or XPPAUT's period as `period_guess` where the defaults failed "
        "(their status in brackets). Times in seconds (jaxphase: cycle + PRC, compilation "
        "included).",
        "",
        "| file | n | T_ref (scipy) | T_xpp err | jaxphase | guess | period err | |mu_2| "
        "(ref) | mult err | ref check | PRC jaxphase vs FD | PRC XPPAUT vs FD | PRC XPPAUT vs "
        "jaxphase | FD K-1 vs K (K) | zero | rhs | s | verdict |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    periodic = [r for r in rows if r.get("periodic")]
    for r in periodic:
        st = r.get("status", r.get("error", ""))
        if st == "REFUSED":
            st = f"REFUSED: {r.get('message', '')}"
        guess = r.get("guess", "")
        if "status_default" in r:
            guess += f" ({r['status_default']})"
        T_ref = r["scipy_period"]
        xerr = abs(r["xppaut_period"] - T_ref) / T_ref
        verdict = ""
        if r.get("status") == "SUCCESS":
            verdict = "**WRONG**: " + "; ".join(r["wrong"]) if r.get("wrong") else "ok"
            if "reference" in r:
                verdict += f" (reference: {r['reference']})"
            unchecked = []
            if "fd_ref_check" in r and fd_ref_error(r) > REF_CONVERGED:
                unchecked.append(f"PRC (reference error ~{fd_ref_error(r):.0e})")
            if r.get("mult_ref_check", 0.0) > REF_CONVERGED:
                unchecked.append(f"multipliers (reference check {r['mult_ref_check']:.0e})")
            if unchecked:
                verdict += "; not decided: " + ", ".join(unchecked)
        secs = (r.get("jaxphase_cycle_s") or 0) + (r.get("jaxphase_prc_s") or 0)
        fdk = f"{_e(r.get('fd_ref_check'), '.0e')} ({r.get('fd_K', '')})" if "fd_K" in r else ""
        lines.append(
            f"| {r['file']} | {r.get('n', '')} | {T_ref:.10g} | {xerr:.1e} | {st} | {guess} | "
            f"{_e(r.get('period_rel_err'))} | {_e(r.get('mu2_ref'), '.3g')} | "
            f"{_e(r.get('mult_err'))} | {_e(r.get('mult_ref_check'), '.0e')} | "
            f"{_e(r.get('prc_err_jaxphase_vs_fd'))} | {_e(r.get('prc_err_xppaut_vs_fd'))} | "
            f"{_e(r.get('prc_err_xppaut_vs_jaxphase'))} | {fdk} | {r.get('zero', '')} | "
            f"{_e(r.get('rhs_vs_xppaut'), '.0e')} | {secs:.0f} | {verdict} |"
        )
    wrong = [r["file"] for r in periodic if r.get("wrong")]
    succ = [r for r in periodic if r.get("status") == "SUCCESS"]
    lines += [
        "",
        f"{len(periodic)} periodic files; jaxphase SUCCESS on {len(succ)}; WRONG: {len(wrong)}"
        + (f" ({', '.join(wrong)})" if wrong else "")
        + ".",
        "",
        "## Not compared",
        "",
        "| file | why |",
        "|---|---|",
    ]
    for r in rows:
        if r.get("periodic"):
            continue
        why = r.get("why") or r.get("skip") or r.get("load") or r.get("error", "")
        lines.append(f"| {r['file']} | {why} |")
    if meta:
        lines += ["", f"Machine: {meta}"]
    return "\n".join(lines) + "\n"


def _prefilter(d, files, rows):
    """Rows for files not compared (refused, noisy, maps, resets, reading t); the rest back."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxphase as jp

    keep = []
    for f in files:
        path = os.path.join(d, f)
        try:
            model = jp.load_ode(path)
        except Exception as e:  # noqa: BLE001 - a refusal is a row of the table
            msg = (str(e).splitlines() or [""])[0].replace(d + os.sep, "")[:140]
            rows[f] = {"file": f, "load": f"load_ode refuses: {type(e).__name__}: {msg}"}
            continue
        skip = None
        if isinstance(model, jp.AbstractNoisyOscillator):
            skip = "wiener noise (a noisy model)"
        elif getattr(model, "kind", None) == "map":
            skip = "a map (@ meth=discrete)"
        elif getattr(model, "kind", None) == "volterra":
            skip = "Volterra integrals (memory from t0: not an autonomous flow)"
        elif isinstance(model, jp.ResetODEOscillator):
            skip = "resets (global): the scipy referee has no events"
        else:
            try:
                xpp_t = reads_t_xppaut(path, np.asarray(model.default_y0, float) + 0.1)
            except Exception as e:  # noqa: BLE001
                xpp_t = None
                skip = f"XPPAUT: {_first_line(e)}"
            if getattr(model, "explicit_time", False):
                skip = "the right-hand side reads t (the translator's explicit_time; " + (
                    "XPPAUT's rhs changes with t)"
                    if xpp_t
                    else "XPPAUT's rhs does not change with t at the file's parameters)"
                )
            elif xpp_t:
                skip = "the right-hand side reads t (XPPAUT's rhs changes with t)"
        if skip:
            rows[f] = {"file": f, "skip": skip}
            continue
        keep.append((f, float(model.period_hint), ",".join(v.lower() for v in model.state_names)))
    return keep


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--files", nargs="+", help="only these example files (rows replaced)")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--timeout", type=float, default=TIMEOUT_S)
    ap.add_argument(
        "--triage-timeout", type=float, default=120, help="for XPPAUT's first stage alone"
    )
    ap.add_argument("--resume", action="store_true", help="skip files that have a row")
    ap.add_argument("--table", action="store_true", help="rewrite the .md from the .json")
    ap.add_argument("--one", help=argparse.SUPPRESS)
    ap.add_argument("--xpp-only", nargs=3, help=argparse.SUPPRESS)
    ap.add_argument("--out", default=RESULTS, help="results folder")
    a = ap.parse_args(argv)
    if a.one:
        print("ROW " + json.dumps(run_one(a.one)), flush=True)
        return 0
    if a.xpp_only:  # XPPAUT's first stage alone, without importing JAX (a quick triage)
        path, total, names = a.xpp_only[0], float(a.xpp_only[1]), a.xpp_only[2].split(",")
        out = xppaut_side(path, total, names, first_stage_only=True)
        print("ROW " + json.dumps({k: v for k, v in out.items() if not k.startswith("_")}))
        return 0
    out_json = os.path.join(a.out, "xppaut-periodic.json")
    out_md = os.path.join(a.out, "xppaut-periodic.md")
    if a.table:
        data = json.load(open(out_json))
        for r in data["rows"]:
            if r.get("periodic"):
                judge(r)
        with open(out_md, "w") as fh:
            fh.write(table(data["rows"], data.get("meta")))
        return 0
    try:
        d, files = _examples()
    except ImportError:
        print("bench_xppaut_periodic: skipped: xpplab is not installed; pip install xpplab")
        return 0
    if a.files:
        files = [os.path.basename(f) for f in a.files]
    os.makedirs(a.out, exist_ok=True)
    rows = {}
    if os.path.exists(out_json):
        rows = {r["file"]: r for r in json.load(open(out_json))["rows"]}
    if a.resume:
        files = [f for f in files if f not in rows]
    files = _prefilter(d, files, rows)
    import platform

    import jax
    import xpplab

    meta = (
        f"{platform.platform()}, {os.cpu_count()} cores (shared), CPU; jax {jax.__version__}, "
        f"xpplab {getattr(xpplab, '__version__', '?')}"
    )
    lock = threading.Lock()

    def save():
        for r in rows.values():  # the verdicts with this script's tolerances
            if r.get("periodic"):
                judge(r)
        out = sorted(rows.values(), key=lambda r: r["file"])
        json.dump({"meta": meta, "rows": out}, open(out_json, "w"), indent=1)
        with open(out_md, "w") as fh:
            fh.write(table(out, meta))

    def one(item):
        f, total, names = item
        t0 = time.perf_counter()
        path = os.path.join(d, f)
        try:  # triage: no XPPAUT period, no periodic file (and no JAX process needed)
            p = subprocess.run(
                [sys.executable, __file__, "--xpp-only", path, repr(total), names],
                capture_output=True,
                text=True,
                timeout=a.triage_timeout,
            )
            got = [ln[4:] for ln in p.stdout.splitlines() if ln.startswith("ROW ")]
            first = json.loads(got[-1]) if got else {"xppaut": "crash"}
        except subprocess.TimeoutExpired:
            first = {"xppaut": f"timeout ({a.triage_timeout:.0f} s)"}
        if "xppaut_period_file_settings" not in first:
            row = {"file": f, **first, "periodic": False, "why": f"XPPAUT: {first['xppaut']}"}
            with lock:
                rows[f] = row
                print(f, row["why"], f"{time.perf_counter() - t0:.0f}s", flush=True)
                save()
            return
        try:
            p = subprocess.run(
                [sys.executable, __file__, "--one", path],
                capture_output=True,
                text=True,
                timeout=a.timeout,
            )
            got = [ln[4:] for ln in p.stdout.splitlines() if ln.startswith("ROW ")]
            if got:
                row = json.loads(got[-1])
            else:
                tail = (p.stderr.strip().splitlines() or [""])[-1][:120]
                row = {"file": f, "error": f"crash: {tail}"}
        except subprocess.TimeoutExpired as e:
            row = {"file": f, "error": f"timeout ({a.timeout:.0f} s)"}
            err = e.stderr.decode() if isinstance(e.stderr, bytes) else (e.stderr or "")
            done = [ln for ln in err.splitlines() if ln.startswith("{")]
            if done:  # the reference sides, where the child got past them
                row = {**json.loads(done[-1]), **row, "status": row["error"]}
        with lock:
            rows[f] = row
            st = row.get("status") or row.get("why") or row.get("error")
            print(f, st, row.get("wrong", ""), f"{time.perf_counter() - t0:.0f}s", flush=True)
            save()

    save()
    with concurrent.futures.ThreadPoolExecutor(max_workers=a.jobs) as pool:
        list(pool.map(one, files))
    save()
    wrong = [r["file"] for r in rows.values() if r.get("wrong")]
    if wrong:
        print("WRONG:", ", ".join(wrong))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
