"""Issue 25: a CONVERGED phase is right to its reported error on users' models, next to
repelling sets (an unstable cycle, an unstable focus), on weakly attracting cycles, and where
another cycle coexists; each against an independent truth (closed forms, scipy DOP853)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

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
        0.005,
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
