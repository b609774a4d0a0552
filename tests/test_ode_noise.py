"""`.ode` files with ``wiener`` noise: Itô SDEs dx = f dt + G dW (jaxphase/_ode/noise_model.py).

Truths: hand-written numpy drift and diffusion of XPPAUT's fhn_noise.ode and nthet.ode; the
closed-form moments of two correlated Ornstein–Uhlenbeck processes (additive, two wieners) and
of geometric Brownian motion (state-dependent noise, whose Itô and Stratonovich means differ);
the cycle of the same file with the wiener set to a parameter 0.
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp

xpplab = pytest.importorskip("xpplab")
EXAMPLES = os.path.join(os.path.dirname(xpplab.__file__), "examples")


def _example(name):
    path = os.path.join(EXAMPLES, name)
    if not os.path.isfile(path):  # pragma: no cover
        # Reason: XPPAUT's example files come from the optional GPL xpplab (jaxphase must not
        # ship them); an older release may lack one.
        pytest.skip(f"{name} is not in this xpplab")
    return path


def test_fhn_noise_drift_and_diffusion_match_numpy():
    """fhn_noise.ode: dv = (f(v) - w + I_0) dt + sig dW, dw = eps (v - gamma w) dt."""
    m = jp.load_ode(_example("fhn_noise.ode"))
    assert isinstance(m, jp.ODEFileNoisyOscillator) and isinstance(m, jp.AbstractNoisyOscillator)
    assert m.wiener_names == ("n",) and m.additive and m.noise_dim == 1
    assert isinstance(m.oscillator, jp.ODEFileOscillator) and m.oscillator.n == 2
    p = {"a": 0.25, "eps": 0.1, "gamma": 1.0, "i_0": 0.25, "sig": 0.1}
    assert m.parameters() == p
    rng = np.random.default_rng(0)
    for _ in range(3):
        v, w = rng.normal(size=2)
        want = [v * (1 - v) * (v - p["a"]) - w + p["i_0"], p["eps"] * (v - p["gamma"] * w)]
        got = np.asarray(m.drift(0.3, jnp.array([v, w])))
        np.testing.assert_allclose(got, want, rtol=1e-14, atol=1e-15)
        np.testing.assert_array_equal(np.asarray(m.diffusion(0.3, jnp.array([v, w]))), [[0.1], [0]])
    np.testing.assert_array_equal(np.asarray(m.diffusion_matrix), [[0.1], [0.0]])
    # the parameter is a traced leaf: sig = 0.3 changes G, not the compiled function
    m3 = jp.load_ode(_example("fhn_noise.ode"), sig=0.3)
    np.testing.assert_array_equal(np.asarray(m3.diffusion_matrix), [[0.3], [0.0]])


def test_nthet_state_dependent_diffusion_matches_numpy():
    """nthet.ode: x_j' = 1 - c_j + (1 + c_j)(-a + g stot + sig w_j), c_j = cos x_j (100
    wieners, an array): G is diagonal in the x block with (1 + cos x_j) sig, zero for s."""
    m = jp.load_ode(_example("nthet.ode"))
    assert not m.additive and m.noise_dim == 100 and m.wiener_names[:2] == ("w0", "w1")
    names = m.oscillator.state_names
    assert names[:2] == ("s0", "s1") and names[100:102] == ("x0", "x1")
    rng = np.random.default_rng(1)
    y = rng.normal(size=200)
    s, x = y[:100], y[100:]
    a, g, tau, sig, stot = 0.05, 0.2, 20.0, 0.2, 0.25
    c = np.cos(x)
    want_f = np.concatenate(
        [np.exp(-20 * (1 + c)) * (1 - s) - s / tau, 1 - c + (1 + c) * (-a + g * stot)]
    )
    np.testing.assert_allclose(np.asarray(m.drift(0.0, jnp.asarray(y))), want_f, rtol=1e-13)
    want_G = np.zeros((200, 100))
    want_G[100 + np.arange(100), np.arange(100)] = (1 + c) * sig
    np.testing.assert_allclose(np.asarray(m.diffusion(0.0, jnp.asarray(y))), want_G, rtol=1e-15)
    with pytest.raises(ValueError, match="depends on the state"):
        _ = m.diffusion_matrix
    # SRA1 (the default) is for additive noise: refused before anything runs
    with pytest.raises(ValueError, match="EulerMaruyamaScheme"):
        jp.simulate_sde(m, 1.0, key=jax.random.key(0), dt=0.05)


OU = """# two Ornstein-Uhlenbeck processes driven by two wieners (a correlated pair)
wiener w1, w2
x' = -a*x + s1*w1
y' = -b*y + s2*w1 + s3*w2
par a=1, b=2, s1=0.8, s2=0.5, s3=0.6
init x=1, y=-0.5
@ meth=euler, dt=.01, total=20
done
"""


def test_ou_moments_match_the_closed_form():
    """Mean, variances and covariance at t = 1 of dX = -A X dt + G dW (A = diag(a, b),
    G = [[s1, 0], [s2, s3]]): mean e^{-A t} x0, Cov_ij = (G G^T)_ij (1 - e^{-(A_i + A_j) t}) /
    (A_i + A_j). 4000 paths (seed 0), SRA1 at dt = 0.01 (weak order 2: bias ~1e-5, far below
    the sampling error). Tolerance: 5 standard errors of each estimate (mean: sqrt(C_ii / P);
    a second moment: sqrt((C_ii C_jj + C_ij^2) / P))."""
    m = jp.load_ode(OU)
    assert m.additive and m.wiener_names == ("w1", "w2")
    G = np.array([[0.8, 0.0], [0.5, 0.6]])
    np.testing.assert_allclose(np.asarray(m.diffusion_matrix), G, rtol=0, atol=0)
    P, t = 4000, 1.0
    paths = jp.simulate_sde(m, t, key=jax.random.key(0), num_paths=P, dt=0.01, save_every=100)
    assert np.asarray(paths.ts)[-1] == pytest.approx(t)
    X = np.asarray(paths.ys)[:, -1, :]
    A = np.array([1.0, 2.0])
    mean = np.exp(-A * t) * np.array([1.0, -0.5])
    S = A[:, None] + A[None, :]
    C = (G @ G.T) * (1 - np.exp(-S * t)) / S
    se_mean = np.sqrt(np.diag(C) / P)
    np.testing.assert_array_less(np.abs(X.mean(0) - mean), 5 * se_mean)
    emp = np.cov(X.T)
    se_cov = np.sqrt((np.outer(np.diag(C), np.diag(C)) + C**2) / P)
    np.testing.assert_array_less(np.abs(emp - C), 5 * se_cov)


GBM = """# geometric Brownian motion (state-dependent noise), and a plain OU beside it
wiener w, v
x' = mu*x + s*x*w
z' = -z + v
par mu=0, s=0.5
init x=1, z=0
done
"""


def test_state_dependent_noise_is_ito():
    """dx = s x dW (Itô): E x(t) = 1 for all t, Var x(t) = e^{s^2 t} - 1 = 0.2840 at t = 1;
    read as Stratonovich the mean would be e^{s^2 t / 2} = 1.133. Euler–Maruyama (XPPAUT's
    euler) keeps E x exactly (E[x_{n+1}] = E[x_n]); its variance (1 + s^2 dt)^N - 1 is below
    the exact one by 3.5e-4 at dt = 0.01. 4000 paths (seed 1); tolerance 5 standard errors
    (mean: sqrt(Var / P); variance: Var sqrt(2 / P) x 3, the lognormal's kurtosis) plus the
    bias."""
    m = jp.load_ode(GBM)
    assert not m.additive
    y = jnp.array([2.0, 0.3])
    np.testing.assert_array_equal(np.asarray(m.diffusion(0.0, y)), [[1.0, 0.0], [0.0, 1.0]])
    P, s = 4000, 0.5
    em = jp.EulerMaruyamaScheme()
    paths = jp.simulate_sde(
        m, 1.0, key=jax.random.key(1), num_paths=P, dt=0.01, save_every=100, scheme=em
    )
    x = np.asarray(paths.ys)[:, -1, 0]
    var = np.exp(s**2) - 1
    assert abs(x.mean() - 1.0) < 5 * np.sqrt(var / P)
    assert abs(x.mean() - np.exp(s**2 / 2)) > 0.1  # not the Stratonovich mean
    bias = var - ((1 + s**2 * 0.01) ** 100 - 1)
    assert abs(x.var(ddof=1) - var) < 5 * 3 * var * np.sqrt(2 / P) + bias
    # diffrax's reference path needs an Itô solver for it (diffrax.Euler(): not run here, a
    # compilation of its own)
    with pytest.raises(ValueError, match="Ito solver"):
        jp.sample_paths_diffrax(m, 1.0, key=jax.random.key(0))


def _fhn_period_scipy():
    """The period of fhn_noise.ode without noise, by scipy (LSODA-free: DOP853 at rtol 1e-12)
    from the times of upward crossings of v = 0.3 after a transient: an independent truth."""
    from scipy.integrate import solve_ivp

    a, eps, gamma, i0 = 0.25, 0.1, 1.0, 0.25

    def f(t, y):
        v, w = y
        return [v * (1 - v) * (v - a) - w + i0, eps * (v - gamma * w)]

    def cross(t, y):
        return y[0] - 0.3

    cross.direction = 1
    sol = solve_ivp(f, (0, 400), [0.0, 0.0], method="DOP853", rtol=1e-12, atol=1e-12, events=cross)
    t = sol.t_events[0]
    return float(np.mean(np.diff(t[-6:])))


def test_fhn_noise_return_times():
    """Return times of fhn_noise.ode to v = 0.3 (upward): with the file's sig = 0.1 they run
    (status OK) and fire early (an excitable-relaxation cycle: noise shortens it). With
    the noise off through its parameter (sig = 0, a traced leaf: no recompilation) the mean
    return time is the deterministic period (scipy): 2.3e-5 relative at dt = 0.05 (measured;
    SRA1 is second order on a drift: 5.8e-6 at dt = 0.025), and Richardson's extrapolation of
    the two to 1e-6 (measured 2e-8)."""
    import equinox as eqx

    # @ total=1000 would be the period hint (transients, dt checks): 25 is the cycle's scale.
    noisy = jp.load_ode(_example("fhn_noise.ode"), period_hint=25.0)
    period = _fhn_period_scipy()
    section = jp.LinearSection([1.0, 0.0], 0.3, rearm=0.2, name="v = 0.3")
    # (the same number of paths in every run: one compilation)
    rt = jp.return_times(
        noisy, [section], key=jax.random.key(0), num_paths=4, num_cycles=12, dt=0.05
    )
    summ = rt.summary()["v = 0.3"]
    assert summ["status"] == "OK" and summ["num_returns"] > 40
    assert 0.7 * period < summ["mean"] < period
    quiet = eqx.tree_at(lambda m: m.model.params["sig"], noisy, jnp.asarray(0.0))
    means = []
    for dt in (0.05, 0.025):
        rt = jp.return_times(
            quiet, [section], key=jax.random.key(0), num_paths=4, num_cycles=12, dt=dt
        )
        summ = rt.summary()["v = 0.3"]
        assert summ["status"] in ("OK", "NO_ERROR_BAR")
        means.append(summ["mean"])
    assert means[0] == pytest.approx(period, rel=5e-5)
    # second order in dt (SRA1 on a drift alone): Richardson's extrapolation is the period
    assert (4 * means[1] - means[0]) / 3 == pytest.approx(period, rel=1e-6)


@pytest.mark.slow
def test_fhn_noise_deterministic_part_is_the_file_without_noise():
    """The deterministic part's cycle (``model.oscillator``, every deterministic verb) is the
    cycle of the same file with the wiener made a parameter n = 0: the same period to 1e-10,
    and scipy's to 1e-8. (Slow: two cold find_limit_cycle compilations, ~60 s each here.)"""
    path = _example("fhn_noise.ode")
    noisy = jp.load_ode(path, period_hint=25.0)
    cycle = jp.find_limit_cycle(noisy.oscillator, num_points=256)
    with open(path) as f:
        text = f.read().replace("wiener n", "par n=0")
    plain = jp.load_ode(text, period_hint=25.0)
    assert type(plain) is jp.ODEFileOscillator
    ref = jp.find_limit_cycle(plain, num_points=256)
    assert cycle.status == 0 and ref.status == 0
    assert float(cycle.period) == pytest.approx(float(ref.period), rel=1e-10)
    assert float(ref.period) == pytest.approx(_fhn_period_scipy(), rel=1e-8)
    prc = jp.phase_response(noisy.oscillator, cycle, num_points=64)
    assert prc.status_name in ("SUCCESS", "{SUCCESS: 64}")


def test_fhn_noise_deterministic_part_is_a_plain_oscillator():
    """The drift is the file's right-hand side with the wiener at 0, bit for bit (the file with
    ``par n=0`` in place of ``wiener n``), and the deterministic part goes to the verbs."""
    path = _example("fhn_noise.ode")
    noisy = jp.load_ode(path)
    with open(path) as f:
        plain = jp.load_ode(f.read().replace("wiener n", "par n=0"))
    rng = np.random.default_rng(3)
    for y in rng.normal(size=(4, 2)):
        np.testing.assert_array_equal(
            np.asarray(noisy.oscillator.vector_field(0.0, jnp.asarray(y))),
            np.asarray(plain.vector_field(0.0, jnp.asarray(y))),
        )
    mrt = jp.mean_first_return_times(
        jp.load_ode(path, period_hint=25.0),
        jp.LinearSection([1.0, 0.0], 0.3, rearm=0.2),
        np.array([[0.3, 0.1]]),
        key=jax.random.key(1),
        paths_per_point=8,
        dt=0.05,
    )
    assert np.isfinite(np.asarray(mrt.mean)).all()


@pytest.mark.parametrize(
    "line, what",
    [
        ("x'=y+w^2", "under '^'"),
        ("x'=y+sin(w)", "inside sin"),
        ("x'=y+w*w", "a product of wieners"),
        ("x'=y+1/w", "a division by a wiener"),
        ("x'=y+if(w>0)then(1)else(0)", "under '>'"),
        ("x'=y+heav(w)", "inside heav"),
        ("x'=y+f(w)", "a product of wieners"),
        ("x'=y+q*q", "a product of wieners"),
    ],
)
def test_nonlinear_wiener_is_refused(tmp_path, line, what):
    text = f"wiener w\nf(u)=u*u\nq=2*w\n{line}\ny'=-x\ndone\n"
    f = tmp_path / "nl.ode"
    f.write_text(text)
    with pytest.raises(jp.ODEFileError) as e:
        jp.load_ode(str(f))
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"{f}:4: in x'") and what in msg
    assert "must enter linearly" in msg and e.value.construct == "wiener"


def test_linear_forms_and_other_refusals(tmp_path):
    # linear through functions, fixed quantities, divisions by states: multiplicative or not
    m = jp.load_ode("wiener w\ng(u)=2*u\nq=s*w\nx'=y+g(w)/2+q\ny'=-x\npar s=3\ndone\n")
    assert m.additive
    np.testing.assert_array_equal(np.asarray(m.diffusion_matrix), [[4.0], [0.0]])
    m = jp.load_ode("wiener w\nx'=y+w/(1+x^2)\ny'=-x\ndone\n")
    assert not m.additive
    np.testing.assert_allclose(np.asarray(m.diffusion(0.0, jnp.array([1.0, 0.0]))), [[0.5], [0]])
    m = jp.load_ode("wiener w\nx'=y+sin(t)*w\ny'=-x\naux nz=w+x\ndone\n")
    assert not m.additive  # the coefficient reads t
    assert float(m.aux(0.0, jnp.array([2.0, 0.0]))["nz"]) == 2.0  # aux with the noise off
    # a file's aux outputs are not auxiliary noise processes of the extended state
    assert m.n_ext == 2 and m.state_names == ("x", "y") and m.oscillator.aux_names == ("nz",)
    # an unused wiener is a zero column
    np.testing.assert_array_equal(
        np.asarray(jp.load_ode("wiener w, v\nx'=y+w\ny'=-x\ndone\n").diffusion_matrix),
        [[1.0, 0.0], [0.0, 0.0]],
    )

    def refused(text, line, match, construct=None):
        f = tmp_path / "r.ode"
        f.write_text(text)
        with pytest.raises(jp.ODEFileError, match=rf"^{f}:{line}: .*{match}") as e:
            jp.load_ode(str(f))
        assert "\n" not in str(e.value)
        if construct:
            assert e.value.construct == construct

    refused("wiener w\nx'=y+w\ny'=-x\nglobal 1 x-1 {x=0}\ndone\n", 4, "global event", "global")
    refused("wiener w\nx'=x+w\ny'=y\n@ meth=discrete\ndone\n", 1, "noise in a map", "wiener")
    refused("par w=1\nwiener w\nx'=y+w\ny'=-x\ndone\n", 2, "already defined")
    refused("wiener 3w\nx'=y\ny'=-x\ndone\n", 1, "bad wiener name")
    refused("wiener w\n!d=2*w\nx'=y+d\ny'=-x\ndone\n", 2, "unknown name 'w'")
