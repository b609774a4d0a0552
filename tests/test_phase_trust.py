"""Issue 25: a CONVERGED phase is right to its reported error on users' models, next to
repelling sets (an unstable cycle, an unstable focus), on weakly attracting cycles, and where
another cycle coexists; each against an independent truth (closed forms, scipy DOP853)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import fsolve

import jaxphase as jp

S = jp.PhaseStatus


def circ(a, b):
    return np.abs((np.asarray(a) - np.asarray(b) + np.pi) % (2 * np.pi) - np.pi)


# --- the two-cycle model: r' = -r (r-1)(r-2)(r-3), theta' = 1 + 0.3 r -------------------------
# Stable cycles r = 1 (omega 1.3) and r = 3 (omega 1.9), a repelling cycle r = 2 between them.
def _two(t, y, p):
    x, v = y
    r = jnp.sqrt(x * x + v * v)
    rd = -r * (r - 1) * (r - 2) * (r - 3)
    w = 1 + 0.3 * r
    return jnp.stack([rd * x / r - v * w, rd * v / r + x * w])


def psi1(r, th, xp=np):
    """Asymptotic phase of the r = 1 cycle for 0 < r < 2 (zero at the maximum of x)."""
    return th + 0.3 * (xp.log(r) / 6 - xp.log(2 - r) / 2 + xp.log(3 - r) / 3 - np.log(2) / 3)


def psi3(r, th, xp=np):
    """Asymptotic phase of the r = 3 cycle for r > 2: d psi / dr = 0.3 / (r (r-1) (r-2))."""
    return th + 0.3 * (
        xp.log(r) / 2 - xp.log(r - 1) + xp.log(r - 2) / 2 - np.log(3) / 2 + np.log(2)
    )


@pytest.fixture(scope="module")
def two_cycles():
    model = jp.ODEOscillator(_two, {}, y0=[1.0, 0.0], period_hint=2 * np.pi / 1.3)
    c1 = jp.find_limit_cycle(model)
    c3 = jp.find_limit_cycle(model, y0=np.array([3.0, 0.0]), period_guess=2 * np.pi / 1.9)
    return model, c1, c3


def test_closed_forms_advance_at_the_cycle_frequency():
    # The closed forms are phases: d psi / dt = grad psi . F equals the cycle's frequency
    # everywhere in the basin (to round-off), and psi = theta on the cycle itself.
    rng = np.random.default_rng(0)
    for psi, omega, lo, hi in ((psi1, 1.3, 0.05, 1.98), (psi3, 1.9, 2.02, 4.5)):
        r = rng.uniform(lo, hi, 50)
        th = rng.uniform(-np.pi, np.pi, 50)
        ys = np.stack([r * np.cos(th), r * np.sin(th)], 1)

        def phase(y, psi=psi):
            return psi(jnp.hypot(y[0], y[1]), jnp.arctan2(y[1], y[0]), jnp)

        rate = jax.vmap(lambda y, phase=phase: jax.grad(phase)(y) @ _two(0.0, y, None))(ys)
        assert np.max(np.abs(np.asarray(rate) - omega)) < 1e-12
    assert abs(psi1(1.0, 0.3) - 0.3) < 1e-15 and abs(psi3(3.0, 0.3) - 0.3) < 1e-15


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_repelling_cycle_error_is_a_bound(two_cycles):
    # Points at r = 2 -/+ d, d = 1e-14 .. 1e-1, on the x axis (issue 25's table). Inside, the
    # phase of the r = 1 cycle has |grad psi| ~ 0.15 / d: integration errors are amplified by
    # it. Every CONVERGED or ILL_CONDITIONED point's reported error covers its actual error;
    # the amplification is measured, so the well-conditioned ones stay CONVERGED.
    model, c1, c3 = two_cycles
    ds = 10.0 ** -np.arange(1, 15)
    inside = np.stack([2 - ds, 0 * ds], 1)
    res = jp.asymptotic_phase(model, c1, inside)
    st, ph, er = (np.asarray(v) for v in (res.status, res.phase, res.error))
    act = circ(ph, psi1(2 - ds, 0.0))
    has = (st == S.CONVERGED) | (st == S.ILL_CONDITIONED)
    assert has.all(), st
    assert np.all(act[has] <= er[has]), np.stack([ds, st, act, er], 1)
    # d >= 1e-5: CONVERGED (d <= 1e-4 after the second solve at 1e-3 times the tolerances).
    assert np.all(st[:5] == S.CONVERGED) and np.all(act[:5] < 1e-7)
    assert st[-1] == S.ILL_CONDITIONED
    # Outside, the point goes to the r = 3 cycle: not CONVERGED against r = 1 (OTHER_ATTRACTOR,
    # or ILL_CONDITIONED where the integration error exceeds d and its estimate says so).
    outside = np.stack([2 + ds, 0 * ds], 1)
    res = jp.asymptotic_phase(model, c1, outside)
    st = np.asarray(res.status)
    assert not np.any(st == S.CONVERGED), st
    assert np.all(st[:8] == S.OTHER_ATTRACTOR), st
    # ... and against r = 3 it converges, right to its reported error.
    res = jp.asymptotic_phase(model, c3, outside)
    st, ph, er = (np.asarray(v) for v in (res.status, res.phase, res.error))
    act = circ(ph, psi3(2 + ds, 0.0))
    has = (st == S.CONVERGED) | (st == S.ILL_CONDITIONED)
    assert np.all(act[has] <= er[has]), np.stack([ds, st, act, er], 1)
    assert np.all(st[:5] == S.CONVERGED), st


@pytest.mark.slow
def test_map_of_two_cycles(two_cycles, tmp_path):
    # Both isochron families on one grid: cycle_index is 0 inside r = 2 and 1 outside, and the
    # phases agree with each cycle's closed form.
    model, c1, c3 = two_cycles
    pm = jp.isochron_map(model, [c1, c3], (-3.5, 3.5), (-3.5, 3.5), 14, progress=False)
    X, Y = np.meshgrid(np.asarray(pm.x), np.asarray(pm.y))
    R, TH = np.hypot(X, Y), np.arctan2(Y, X)
    st, ix, ph = np.asarray(pm.status), np.asarray(pm.cycle_index), np.asarray(pm.phase)
    with np.errstate(all="ignore"):
        truth = np.where(R < 2, psi1(R, TH), psi3(R, TH))
    ok = st == S.CONVERGED
    assert ok.sum() >= 0.95 * ok.size
    assert np.all(ix[ok] == np.where(R < 2, 0, 1)[ok])
    # Default tolerances: the phases carry ~1e-8 (the reported errors of these points).
    assert np.max(circ(ph[ok], truth[ok])) < 1e-7
    assert len(pm.meta["cycles"]) == 2
    pm.save(tmp_path / "two.npz")
    back = jp.PhaseMap.load(tmp_path / "two.npz")
    assert np.array_equal(np.asarray(back.cycle_index), ix)
    with pytest.raises(ValueError, match="gradient"):
        jp.isochron_map(model, [c1, c3], (-1, 1), (-1, 1), 4, gradient=True, progress=False)


# --- weakly attracting cycles -----------------------------------------------------------------
def _sl(t, y, p):
    x, v = y
    r2 = x * x + v * v
    lam = p["lam"]
    return jnp.stack([lam * x - v - r2 * (x - v), lam * v + x - r2 * (v + x)])


@pytest.mark.parametrize(
    "lam",
    [
        pytest.param(0.005, marks=pytest.mark.slow),  # (default-suite time)
        pytest.param(0.0024, marks=pytest.mark.slow),
        pytest.param(0.0004, marks=pytest.mark.slow),
    ],
)
def test_weak_cycle_on_cycle_points_converge_at_once(lam):
    # z' = (lam + i) z - (1 + i) |z|^2 z: r' = lam r - r^3, theta' = 1 - r^2, so the cycle
    # r0 = sqrt(lam) has omega = 1 - lam and multiplier exp(-2 lam T) (0.94, 0.97, 0.995), and
    # the asymptotic phase is arg z - ln(r / r0) (d/dt: 1 - r^2 - (lam - r^2) = 1 - lam).
    model = jp.ODEOscillator(_sl, {"lam": lam}, y0=[np.sqrt(lam), 0.0])
    cycle = jp.find_limit_cycle(model)
    rho = float(np.abs(cycle.floquet_multipliers[1]))
    assert abs(rho - np.exp(-2 * lam * 2 * np.pi / (1 - lam))) < 1e-6
    r0 = np.sqrt(lam)
    th0 = np.arctan2(float(cycle.y0[1]), float(cycle.y0[0]))
    ths = np.linspace(0, 2 * np.pi, 6, endpoint=False)
    on = np.stack([r0 * np.cos(ths), r0 * np.sin(ths)], 1)
    res = jp.asymptotic_phase(model, cycle, on)
    assert np.all(np.asarray(res.status) == S.CONVERGED)
    # At once: two periods (two readings).
    assert np.all(np.asarray(res.time) <= 2.01 * float(cycle.period))
    act = circ(res.phase, ths - th0)
    assert np.all(act <= 1e-6) and np.all(act <= np.asarray(res.error))
    if rho < 0.96:  # off the cycle too (the contraction takes ~ln(1e-9) / ln(rho^2) periods)
        off = 1.2 * on
        res = jp.asymptotic_phase(model, cycle, off, max_periods=600)
        assert np.all(np.asarray(res.status) == S.CONVERGED)
        truth = ths - np.log(1.2) - th0
        assert np.all(circ(res.phase, truth) <= np.asarray(res.error))


# --- next to unstable foci, against scipy -----------------------------------------------------
def _scipy_phase(model, cycle, y0, periods, rtol):
    """Independent truth: scipy's DOP853 flow over whole periods, read on the linear isochron of
    the final state (within ~rho^periods of the cycle)."""
    f = lambda t, y: np.asarray(model.vector_field(0.0, jnp.asarray(y)))
    _, scale = jp.cycle_scales(cycle)
    T = float(cycle.period)
    sol = solve_ivp(
        f, (0, periods * T), y0, method="DOP853", rtol=rtol, atol=rtol * np.asarray(scale)
    )
    th, _ = jp.phase_estimate(cycle, jnp.asarray(sol.y[:, -1])[None])
    return (float(th[0]) - float(cycle.omega) * periods * T) % (2 * np.pi)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["fhn", "ml1"])
def test_near_unstable_equilibrium_against_scipy(name):
    # Points at distances 1e-1 .. 1e-6 (in cycle units) from the unstable equilibrium inside the
    # cycle, where |grad phase| grows as the distance falls. Truth: scipy at rtol 1e-12, its own
    # error estimated from a second run at 1e-11.
    model = jp.FitzHughNagumo() if name == "fhn" else jp.MorrisLecar.type_I()
    cycle = jp.find_limit_cycle(model)
    f = lambda y: model.vector_field(0.0, y)
    eq = jnp.asarray(cycle.states.mean(axis=0))
    for _ in range(30):
        eq = eq - jnp.linalg.solve(jax.jacfwd(f)(eq), f(eq))
    _, scale = jp.cycle_scales(cycle)
    ds = 10.0 ** -np.arange(1, 7)
    pts = np.asarray(eq) + ds[:, None] * np.asarray(scale) * np.array([1.0, 0.5])
    res = jp.asymptotic_phase(model, cycle, pts)
    st, ph, er = (np.asarray(v) for v in (res.status, res.phase, res.error))
    periods = int(np.ceil(float(np.max(res.time)) / float(cycle.period))) + 8
    for i, y0 in enumerate(pts):
        if st[i] not in (S.CONVERGED, S.ILL_CONDITIONED):
            continue
        a = _scipy_phase(model, cycle, y0, periods, 1e-12)
        b = _scipy_phase(model, cycle, y0, periods, 1e-11)
        assert circ(ph[i], a) <= er[i] + 10 * circ(a, b), (i, st[i], circ(ph[i], a), er[i])


# --- next to a saddle's stable manifold and an unstable focus, default suite -------------------
# Independent truth: the vector field written again in numpy (not jaxphase's), integrated by
# scipy's DOP853 at rtol 1e-12 / atol 1e-14 (scaled) for whole periods past jaxphase's own time,
# read on the linear isochron of the end state (after enough extra periods for the cycle's
# multiplier, 0.035 on the Morris-Lecar cycle and 0.0052 on FitzHugh-Nagumo's, to leave < 1e-12). The truth is itself
# ill-conditioned there, so its error is estimated from a second run at rtol 1e-11 and allowed
# ten times over (measured: 2e-12 .. 2e-5 rad, growing as 1/d).
def _ml_np(m):
    p = {k: float(getattr(m, k)) for k in ("I", "C", "gL", "gCa", "gK", "VL", "VCa", "VK")}
    p.update({k: float(getattr(m, k)) for k in ("V1", "V2", "V3", "V4", "phi")})

    def f(t, y):
        V, w = y
        minf = 0.5 * (1 + np.tanh((V - p["V1"]) / p["V2"]))
        winf = 0.5 * (1 + np.tanh((V - p["V3"]) / p["V4"]))
        cur = p["I"] - p["gL"] * (V - p["VL"]) - p["gCa"] * minf * (V - p["VCa"])
        cur = cur - p["gK"] * w * (V - p["VK"])
        return [cur / p["C"], p["phi"] * np.cosh((V - p["V3"]) / (2 * p["V4"])) * (winf - w)]

    return f


def _fhn_np(m):
    a, b, eps, i_ = (float(getattr(m, k)) for k in ("a", "b", "eps", "I"))
    return lambda t, y: [y[0] - y[0] ** 3 / 3 - y[1] + i_, eps * (y[0] + a - b * y[1])]


def _end_state(f, cycle, y0, periods, rtol):
    _, scale = jp.cycle_scales(cycle)
    t1 = periods * float(cycle.period)
    sol = solve_ivp(f, (0, t1), y0, method="DOP853", rtol=rtol, atol=1e-14 * np.asarray(scale))
    return sol.y[:, -1]


def _equilibrium(f, guess):
    """The equilibrium near ``guess`` and its Jacobian, both from the numpy field (fsolve,
    central differences): independent of jaxphase, and no per-step JAX dispatch."""
    eq = fsolve(lambda y: f(0.0, y), guess, xtol=1e-14)
    h = 1e-6 * (1 + np.abs(eq))
    cols = [(np.subtract(f(0, eq + e), f(0, eq - e))) / (2 * hi) for e, hi in zip(np.diag(h), h)]
    return eq, np.array(cols).T


def _check_against_truth(f, cycle, pts, res):
    """Every CONVERGED and ILL_CONDITIONED point's actual error is within its reported error
    (plus the truth's own); returns the statuses and the truths' end states."""
    st, ph, er = (np.asarray(v) for v in (res.status, res.phase, res.error))
    T = float(cycle.period)
    tmax = np.nanmax(np.where(np.isfinite(np.asarray(res.time)), np.asarray(res.time), 0.0))
    # Past jaxphase's own time, until the multiplier leaves < 1e-12 off the cycle.
    m2 = float(np.max(np.abs(np.asarray(cycle.floquet_multipliers)[1:])))
    periods = int(np.ceil(tmax / T)) + int(np.ceil(np.log(1e-12) / np.log(m2)))
    phased = [i for i in range(len(pts)) if st[i] in (S.CONVERGED, S.ILL_CONDITIONED)]
    ends = [_end_state(f, cycle, y0, periods, 1e-12) for y0 in pts]
    ends += [_end_state(f, cycle, pts[i], periods, 1e-11) for i in phased]
    th, _ = jp.phase_estimate(cycle, jnp.asarray(np.array(ends)))  # one call: one compilation
    th = (np.asarray(th) - float(cycle.omega) * periods * T) % (2 * np.pi)
    for k, i in enumerate(phased):
        a, b = th[i], th[len(pts) + k]
        assert circ(ph[i], a) <= er[i] + 10 * circ(a, b), (i, st[i], circ(ph[i], a), er[i])
    for i in set(range(len(pts))) - set(phased):
        assert np.isnan(ph[i]) and np.isnan(er[i])
    return st, np.array(ends[: len(pts)])


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_near_a_saddle_stable_manifold_against_scipy():
    # Morris-Lecar in its type I parameters with phi = 0.23, I = 36: a stable cycle (period
    # 40.83, multiplier 0.035), a stable node (V = -36.79) and a saddle (V = -23.03, eigenvalues
    # 0.0741, -0.3167) whose stable manifold separates their basins; the cycle passes 2.7 mV from
    # the saddle. Points at scaled distance d from the stable manifold along the saddle's unstable
    # direction: |grad phase| ~ 1/d on the cycle side; the node side is another attractor.
    # Measured (actual / reported): d = 1e-2: CONVERGED 2.8e-8 / 5.5e-6; 1e-6: CONVERGED
    # 1.2e-8 / 7.7e-7; 1e-10: ILL_CONDITIONED 1.3e-5 / 1.7e-3; -1e-4: OTHER_ATTRACTOR.
    model = jp.MorrisLecar.type_I(I=36.0, phi=0.23)
    cycle = jp.find_limit_cycle(model)
    f = _ml_np(model)
    eq, J = _equilibrium(f, [-23.0, 0.0175])
    lam, vec = np.linalg.eig(J)
    assert lam.min() < 0 < lam.max()  # a saddle
    _, scale = jp.cycle_scales(cycle)
    u = vec[:, np.argmax(lam)] / np.asarray(scale)
    u = np.sign(u[0]) * u / np.linalg.norm(u) * np.asarray(scale)  # +V: toward the cycle
    ds = np.array([1e-2, 1e-6, 1e-10, -1e-4])
    pts = np.asarray(eq) + ds[:, None] * u
    res = jp.asymptotic_phase(model, cycle, pts)
    st, ends = _check_against_truth(f, cycle, pts, res)
    assert st[0] == S.CONVERGED  # far enough: a success, right to its error
    assert st[2] != S.CONVERGED  # 1e-10: amplified ~1e10, not a success
    assert np.isfinite(np.asarray(res.phase)[2]) or st[2] != S.ILL_CONDITIONED
    # The node side: jaxphase says another attractor, and scipy ends on the stable node.
    assert st[3] == S.OTHER_ATTRACTOR
    node, _ = _equilibrium(f, [-36.8, 0.0])
    assert np.all(np.abs(ends[3] - np.asarray(node)) <= 1e-6 * np.asarray(scale))


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_near_an_unstable_focus_against_scipy():
    # FitzHugh-Nagumo (defaults, period 39.47): points at scaled distances 1e-2, 1e-5, 1e-9 from
    # the unstable focus inside the cycle. The slow test_near_unstable_equilibrium_against_scipy
    # covers 1e-1 .. 1e-6 on this model and Morris-Lecar type I; this one is the default-suite
    # guard, closer in.
    model = jp.FitzHughNagumo()
    cycle = jp.find_limit_cycle(model)
    f = _fhn_np(model)
    eq, J = _equilibrium(f, np.asarray(cycle.states).mean(axis=0))
    assert np.all(np.linalg.eigvals(J).real > 0)  # repelling
    _, scale = jp.cycle_scales(cycle)
    ds = np.array([1e-2, 1e-5, 1e-9])
    pts = np.asarray(eq) + ds[:, None] * np.asarray(scale) * np.array([1.0, 0.5])
    res = jp.asymptotic_phase(model, cycle, pts)
    st, _ = _check_against_truth(f, cycle, pts, res)
    assert st[0] == S.CONVERGED
