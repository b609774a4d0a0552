"""Noisy oscillators: SDE schemes, sections, streaming return times (issue 5).

Independent references: diffrax's own SRA1/Euler driven by the very same Brownian increments
(agreement to rounding), the deterministic period from Newton shooting (zero noise), a
fine-step solution of the same Brownian path (strong order), and closed forms.
"""

import json

import diffrax as dfx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp
from jaxphase._stochastic import IncrementPath, sde_terms
from jaxphase._stochastic._engine import chunk_noise, path_keys

KEY = jax.random.key(0)


@pytest.mark.parametrize(
    "scheme, solver", [(jp.SRA1Scheme(), dfx.SRA1()), (jp.EulerMaruyamaScheme(), dfx.Euler())]
)
def test_scheme_matches_diffrax_same_noise(scheme, solver):
    # Strong noise (n = 1, sigma = 2) so that the noise terms matter; same increments and Lévy
    # areas for both: the results must agree to rounding (1e-12 over 500 steps).
    model = jp.NoisyVanDerPol(n=1.0, sigma=2.0)
    dt, N = 0.01, 500
    dW, H = chunk_noise(path_keys(jax.random.key(3), 1), 0, N, 1, dt)
    y0 = jnp.array([2.0, 0.0, 0.5])

    def body(y, xs):
        i, w, h = xs
        return scheme.step(model, i * dt, y, dt, w, h, None), None

    y, _ = jax.lax.scan(body, y0[None], (jnp.arange(N), dW, H))
    bm = IncrementPath(W=dW[:, 0], H=H[:, 0], dt=dt)
    sol = dfx.diffeqsolve(
        sde_terms(model, bm),
        solver,
        0.0,
        N * dt,
        dt,
        y0,
        adjoint=dfx.ForwardMode(),
        max_steps=N + 5,
    )
    np.testing.assert_allclose(y[0], sol.ys[-1], atol=1e-12, rtol=0)


def _coarsen(W, H, delta, r):
    """Brownian increments and space-time Lévy areas of steps r times longer, exactly."""
    N, P, m = W.shape
    W = W.reshape(N // r, r, P, m)
    H = H.reshape(N // r, r, P, m)
    cum = jnp.cumsum(W, axis=1) - W  # W(s_k) - W(s) at the start of each sub-step
    integral = delta * jnp.sum(cum + W / 2 + H, axis=1)  # int (W_u - W_s) du over the step
    Wc = W.sum(1)
    return Wc, integral / (r * delta) - Wc / 2


def _final_states(scheme, model, y0, W, H, dt):
    def body(y, xs):
        i, w, h = xs
        return scheme.step(model, i * dt, y, dt, w, h, None), None

    y, _ = jax.lax.scan(body, y0, (jnp.arange(W.shape[0]), W, H))
    return y


@pytest.mark.parametrize(
    "scheme, lo, hi", [(jp.SRA1Scheme(), 1.3, 2.6), (jp.EulerMaruyamaScheme(), 0.8, 1.3)]
)
def test_strong_order_in_dt(scheme, lo, hi):
    # Pathwise error at t = 1.5 against dt_ref = 1/1280 on the same Brownian path (increments
    # and Lévy areas aggregated exactly), 64 paths, white noise on both Van der Pol states so
    # that the noise enters the nonlinearity. Additive noise: EM has strong order 1, SRA1 1.5
    # (slope bounds leave room for the Monte-Carlo scatter of the fitted slope).
    model = jp.WhiteNoise(jp.VanDerPol(mu=1.0), D=0.05)
    P, dref, t = 64, 1 / 1280, 1.5
    N = int(round(t / dref))
    keys = path_keys(jax.random.key(7), P)
    W, H = chunk_noise(keys, 0, N, 2, dref)
    y0 = jnp.broadcast_to(jnp.array([2.0, 0.0]), (P, 2))
    ref = _final_states(jp.SRA1Scheme(), model, y0, W, H, dref)
    dts, errs = [], []
    for r in (16, 32, 64):
        Wc, Hc = _coarsen(W, H, dref, r)
        y = _final_states(scheme, model, y0, Wc, Hc, dref * r)
        dts.append(dref * r)
        errs.append(float(jnp.mean(jnp.linalg.norm(y - ref, axis=1))))
    slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert lo < slope < hi, (slope, errs)


def test_coarsened_noise_is_brownian():
    # The aggregation above must give N(0, dt) increments and N(0, dt/12) Lévy areas.
    W, H = chunk_noise(path_keys(jax.random.key(1), 4000), 0, 16, 1, 0.01)
    Wc, Hc = _coarsen(W, H, 0.01, 16)
    assert abs(float(jnp.var(Wc)) / 0.16 - 1) < 0.1  # 4000 samples: 4 sigma ~ 0.09
    assert abs(float(jnp.var(Hc)) / (0.16 / 12) - 1) < 0.1


@pytest.fixture(scope="module")
def zero_noise():
    model = jp.NoisyVanDerPol(n=0.0)
    rt = jp.return_times(model, key=KEY, num_paths=8, num_cycles=15, max_store=64)
    return model, rt


def test_zero_noise_returns_the_period(zero_noise, vdp):
    # Without noise every section returns after exactly T; the fixed-step SRA1 (2nd order for
    # ODEs) at dt = 0.005 shifts the discrete period by O(dt^2) ~ 5e-5 (measured 4.3e-5).
    _, cycle = vdp
    _, rt = zero_noise
    s = rt.summary()
    for name, v in s.items():
        assert v["status"] == "OK", name
        assert abs(v["mean"] - float(cycle.period)) < 1e-4, (name, v)
        assert v["std"] < 1e-4
    # Interpolated crossing points lie on the cycle and on the section.
    pts = np.asarray(rt.points)[0, 0]
    pts = pts[np.isfinite(pts[:, 0])]
    np.testing.assert_allclose(pts[:, 0], 0.0, atol=1e-12)
    assert np.all(pts[:, 1] > 0)
    _, dist = jp.phase_estimate(cycle, jnp.asarray(pts))
    assert float(jnp.max(dist)) < 1e-4


def test_zero_noise_period_converges_in_dt(vdp):
    # Discrete period error of the scheme: order 2 in dt.
    _, cycle = vdp
    model = jp.NoisyVanDerPol(n=0.0)
    errs = []
    for dt in (0.02, 0.01):
        rt = jp.return_times(model, key=KEY, num_paths=8, num_cycles=15, dt=dt, max_store=64)
        errs.append(abs(rt.mean[1] - float(cycle.period)))
    assert 3.0 < errs[0] / errs[1] < 5.0, errs


def test_reproducible_and_ensemble_independent():
    model = jp.NoisyVanDerPol()
    a = jp.return_times(model, key=KEY, num_paths=16, num_cycles=10, max_store=64)
    b = jp.return_times(model, key=KEY, num_paths=16, num_cycles=10, max_store=64)
    c = jp.return_times(model, key=KEY, num_paths=8, num_cycles=10, max_store=64)
    d = jp.return_times(model, key=jax.random.key(1), num_paths=16, num_cycles=10, max_store=64)
    np.testing.assert_array_equal(np.asarray(a.buffer), np.asarray(b.buffer))
    # path p's noise depends only on (key, p): the first 8 paths are the same in c
    np.testing.assert_array_equal(np.asarray(a.buffer)[:8], np.asarray(c.buffer))
    assert not np.allclose(np.nan_to_num(a.times), np.nan_to_num(d.times))


def test_noisy_return_times_are_shifted_and_consistent():
    # With the paper's noise, the return times scatter (std > 0.1) and all three sections see
    # the same number of cycles up to a few per path. (The full 1200-cycle comparison with
    # T = 6.6632 is in benchmarks/ and docs/noise.md.)
    model = jp.NoisyVanDerPol()
    rt = jp.return_times(model, key=KEY, num_paths=16, num_cycles=30, max_store=64)
    s = rt.summary()
    n = rt.num_returns
    assert n.min() > 16 * 25
    assert n.max() - n.min() < 0.05 * n.max()
    for v in s.values():
        assert v["status"] == "OK"
        assert v["std"] > 0.1
        assert np.isfinite(v["stderr"]) and 0 < v["stderr"] < v["std"]
    counts, edges = rt.histogram(0, bins=20)
    assert counts.sum() == np.isfinite(np.asarray(rt.times)[:, 0]).sum()


def test_ou_stationary_initial_law():
    # lambda(0) ~ N(alpha, s^2 / (2 theta)) for each convention (4000 draws: 3 sigma ~ 7 %).
    for conv, var in [
        ("amplitude", 0.36 / 0.2),
        ("increment-variance", 0.6 / 0.2),
        ("stationary-variance", 0.6),
    ]:
        m = jp.NoisyVanDerPol(convention=conv)
        keys = jax.random.split(KEY, 4000)
        lam = jax.vmap(lambda k, m=m: m.initial_state(k, m.default_y0))(keys)[:, 2]
        assert abs(float(jnp.var(lam)) / var - 1) < 0.07, conv
        assert float(m.stationary_std) ** 2 == pytest.approx(var)


def test_white_noise_diffusion_convention():
    m = jp.WhiteNoise(jp.StuartLandau(), D=0.08)
    np.testing.assert_allclose(m.diffusion_matrix, np.sqrt(0.16) * np.eye(2))
    m2 = jp.WhiteNoise.from_amplitude(jp.StuartLandau(), 0.4)
    np.testing.assert_allclose(m2.diffusion_matrix, m.diffusion_matrix)
    m3 = jp.WhiteNoise(jp.VanDerPol(), D=0.02, components=(1,))
    np.testing.assert_allclose(m3.diffusion_matrix, [[0.0], [0.2]])


def test_ou_noise_on_user_model_matches_builtin():
    # The generic OU wrapper on the velocity equation is the paper's noisy Van der Pol.
    a = jp.OUNoise(jp.VanDerPol(), gain=0.3, theta=0.1, sigma=0.6, component=1)
    b = jp.NoisyVanDerPol()
    y = jnp.array([0.3, -1.2, 0.7])
    np.testing.assert_allclose(a.drift(0.0, y), b.drift(0.0, y))
    np.testing.assert_allclose(a.diffusion_matrix, b.diffusion_matrix)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: jp.NoisyVanDerPol(n=-0.1), "n must be >= 0"),
        (lambda: jp.NoisyVanDerPol(theta=-1.0), "theta must be > 0"),
        (lambda: jp.NoisyVanDerPol(sigma=-0.6), "sigma must be >= 0"),
        (lambda: jp.NoisyVanDerPol(convention="var"), "convention"),
        (lambda: jp.WhiteNoise(jp.VanDerPol(), D=-1.0), "D must be >= 0"),
        (lambda: jp.OUNoise(jp.VanDerPol(), theta=0.0), "theta must be > 0"),
        (lambda: jp.return_times(jp.NoisyVanDerPol(), key=KEY, num_cycles=2, dt=0.2), "dt"),
        (
            lambda: jp.return_times(jp.NoisyVanDerPol(theta=50.0), key=KEY, num_cycles=2, dt=0.01),
            "noise process",
        ),
        (lambda: jp.return_times(jp.VanDerPol(), key=KEY, num_cycles=2), "noisy oscillator"),
        (lambda: jp.return_times(jp.NoisyVanDerPol(), key=KEY), "exactly one"),
    ],
)
def test_bad_input(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_section_never_crossed_is_a_status_not_a_number():
    far = jp.LinearSection([1.0, 0.0], 10.0, name="x = 10")  # beyond the cycle
    rt = jp.return_times(
        jp.NoisyVanDerPol(), (far,), key=KEY, num_paths=8, num_cycles=5, max_store=64
    )
    s = rt.summary()["x = 10"]
    assert s["status"] == "NO_RETURNS" and s["num_returns"] == 0
    assert np.isnan(s["mean"]) and np.isnan(s["stderr"])


def test_cli_return_times(capsys):
    from jaxphase.cli import main

    rc = main(["return-times", "--cycles", "10", "--paths", "8", "--seed", "3", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["sections"]) == 3
    for s in out["sections"].values():
        assert set(s) >= {"mean", "std", "stderr", "num_returns"}
        assert 6.0 < s["mean"] < 8.0
    assert main(["return-times", "--cycles", "10", "--param", "n=-1"]) == 2
    assert "n must be >= 0" in capsys.readouterr().err


def test_diffrax_driver_vmapped_keys():
    # The diffrax reference driver: several keys in one compiled call; SRA1 and ShARK (both
    # strong order 1.5 for additive noise) on the same Brownian path agree pathwise to O(dt^1.5)
    # (measured 2.6e-5 at dt = 0.005 over t = 5; bound 1e-3), and different keys differ.
    model = jp.NoisyVanDerPol(n=1.0)
    kw = dict(key=jax.random.key(5), num_paths=4, dt=0.005, num_saves=11)
    ts, a = jp.sample_paths_diffrax(model, 5.0, solver=dfx.SRA1(), **kw)
    _, b = jp.sample_paths_diffrax(model, 5.0, solver=dfx.ShARK(), **kw)
    assert a.shape == (4, 11, 3) and ts.shape == (11,)
    assert float(jnp.max(jnp.abs(a - b))) < 1e-3
    assert float(jnp.max(jnp.abs(a[0] - a[1]))) > 1e-2


def _reference_counts(ys, dt, sections, transient, max_store, strobe_period, max_strobe):
    """The engine's counting rules, step by step in numpy on saved states (every step): the
    independent reference for its chunked bookkeeping (which only visits steps where some
    section function changes sign)."""
    P, N1, _ = ys.shape
    X = ys[:, :, :2]
    S, dim = len(sections), 2
    G = np.stack([np.asarray(jax.vmap(jax.vmap(s.g))(jnp.asarray(X))) for s in sections], -1)
    rearm = np.array([float(s.rearm) for s in sections])
    winding = np.array([bool(s.winding) for s in sections])

    def admissible(j, y):
        s = sections[j]
        w = getattr(s, "where_normal", None)
        return True if w is None else float(np.dot(np.asarray(w), y)) > float(s.where_offset)

    armed = np.zeros((P, S), bool)
    wind = np.zeros((P, S), int)
    wmax = np.zeros((P, S), int)
    last = np.zeros((P, S))
    count = np.zeros((P, S), int)
    total = np.zeros((P, S))
    ncross = np.zeros((P, S), int)
    first = np.full((P, S), np.nan)
    buffer = np.full((P, S, max_store, 1 + dim), np.nan)
    strobe = np.full((P, max_strobe, dim), np.nan)
    for i in range(N1 - 1):
        t = i * dt
        g0, g1 = G[:, i], G[:, i + 1]
        jump = winding[None, :] & (np.abs(g1 - g0) > np.pi)
        cross = (g0 < 0) & (g1 >= 0) & ~jump
        down = (g0 >= 0) & (g1 < 0) & ~jump
        wind = wind + cross - down
        record = wind > wmax
        for p, j in zip(*np.nonzero(cross)):
            s = g0[p, j] / (g0[p, j] - g1[p, j])
            tc = t + s * dt
            yc = X[p, i] + s * (X[p, i + 1] - X[p, i])
            gate = record[p, j] if winding[j] else armed[p, j]
            if gate and admissible(j, yc) and tc >= transient:
                if ncross[p, j] > 0:
                    count[p, j] += 1
                    total[p, j] += tc - last[p, j]
                if ncross[p, j] < max_store:
                    rt = tc - last[p, j] if ncross[p, j] > 0 else np.nan
                    buffer[p, j, ncross[p, j]] = [rt, *yc]
                if ncross[p, j] == 0:
                    first[p, j] = tc
                ncross[p, j] += 1
                last[p, j] = tc
                armed[p, j] = False
        armed = armed | (g1 < -rearm)
        wmax = np.maximum(wmax, wind)
        k1 = np.floor((t + dt) / strobe_period)
        if k1 > np.floor(t / strobe_period) and k1 <= max_strobe:
            sk = (k1 * strobe_period - t) / dt
            strobe[:, int(k1) - 1] = X[:, i] + sk * (X[:, i + 1] - X[:, i])
    return dict(count=count, total=total, ncross=ncross, first=first, buffer=buffer, strobe=strobe)


@pytest.mark.parametrize("which, num_paths", [("all", 3), ("sigma3", 1)])
def test_engine_bookkeeping_matches_a_step_by_step_reference(which, num_paths):
    # The engine skips the bookkeeping of steps where no section function changes sign; here
    # its counts, sums, stored crossings and strobe points are checked against the rules
    # applied at every step (numpy) on the very same states (simulate_sde follows
    # return_times' paths). Sections: the paper's three (hysteresis; Sigma3 restricted to
    # x' > 0) and an angle-like section counted by net winding (wrap jumps); and Sigma3 alone
    # on one path, where the re-arming between visited steps comes only from the running
    # counts (with more lanes, other lanes' sign changes visit most steps anyway).
    from jaxphase._stochastic.isophases import PolarSection

    model = jp.NoisyVanDerPol()
    sections = (*jp.paper_sections(), PolarSection([0.5, 3.0], [2.0, 2.0], orientation=-1.0))
    if which == "sigma3":
        sections = sections[2:3]
    # dt = 0.02: a noise chunk (512 steps) spans 1.5 periods, so re-arming and counting meet
    # inside chunks.
    kw = dict(key=jax.random.key(5), num_paths=num_paths, dt=0.02)
    rt = jp.return_times(
        model,
        sections,
        t1=150.0,
        transient=7.0,
        max_store=8,
        strobe_period=1.7,
        max_strobe=12,
        **kw,
    )
    paths = jp.simulate_sde(model, rt.t_end, save_every=1, **kw)
    np.testing.assert_allclose(np.asarray(paths.ys[:, -1]), np.asarray(rt.final_state), atol=1e-12)
    ref = _reference_counts(np.asarray(paths.ys), 0.02, sections, 7.0, 8, 1.7, 12)
    assert ref["ncross"].min() >= 8  # every section was crossed and counted many times
    np.testing.assert_array_equal(np.asarray(rt.count), ref["count"])
    np.testing.assert_array_equal(np.asarray(rt.ncross), ref["ncross"])
    np.testing.assert_allclose(np.asarray(rt.total), ref["total"], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(rt.first), ref["first"], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(rt.buffer), ref["buffer"], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.asarray(rt.strobe), ref["strobe"], rtol=1e-10, atol=1e-12)


def test_simulate_sde_follows_return_times_paths():
    # Same key: the same noise chunk by chunk, whatever save_every is (to rounding between
    # differently compiled programs).
    model = jp.NoisyVanDerPol()
    kw = dict(key=jax.random.key(2), num_paths=2)
    rt = jp.return_times(model, t1=8.0, transient=0.0, max_store=2, **kw)
    one = jp.simulate_sde(model, rt.t_end, save_every=1, **kw)
    np.testing.assert_allclose(np.asarray(one.ys[:, -1]), np.asarray(rt.final_state), atol=1e-12)
    for every in (7, 600):
        p = jp.simulate_sde(model, 6.0, save_every=every, **kw)
        k = p.ys.shape[1]
        assert (k - 1) * every * 0.005 >= 6.0 - 1e-12
        np.testing.assert_allclose(np.asarray(p.ts), np.asarray(one.ts)[::every][:k])
        np.testing.assert_allclose(
            np.asarray(p.ys), np.asarray(one.ys)[:, ::every][:, :k], atol=1e-12
        )
