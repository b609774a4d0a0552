"""Phase response curves: every method against the Stuart–Landau closed forms and each other.

Tolerances, with their reasons:
- Stuart–Landau closed forms (``Z = (-sin - c cos, cos - c sin)``): 1e-7 for the adjoint and
  autodiff methods (measured ~3e-10; they are limited by the solver tolerance 1e-11 and the
  cycle's own error), and for the symmetric direct method with A = 1e-4 (O(A^2) ~ 1e-8).
- Van der Pol adjoint vs autodiff: 1e-6 (the issue's requirement; measured ~6e-10).
- Direct method: error proportional to the amplitude, so halving A halves the error (ratio in
  [1.8, 2.2]); the symmetric variant is O(A^2) (ratio in [3.5, 4.5]).
- Hermite interpolant of Z: fourth order, error ~ h^4/384 |Z''''|: ratio ~16 per halving.
- Finite-amplitude response: the closed-form asymptotic phase of the kicked Stuart–Landau
  state, to 1e-8 (asymptotic_phase converges to 1e-9 rad).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp

TWO_PI = 2 * np.pi


def wrap(x):
    return np.mod(np.asarray(x) + np.pi, TWO_PI) - np.pi


@pytest.fixture(scope="module")
def sl():
    model = jp.StuartLandau(omega=1.0, c=0.5)
    return model, jp.find_limit_cycle(model)


@pytest.fixture(scope="module")
def vdp_prc(vdp):
    model, cycle = vdp
    return jp.phase_response(model, cycle, num_points=256)


@pytest.mark.parametrize(
    "method",
    [
        jp.AdjointPRC(),
        jp.AdjointPRC(reuse_cycle=False),
        jp.AutodiffPRC(),
        jp.AutodiffPRC(periods=2),
        jp.DirectPRC(amplitude=1e-4, cycles=2, symmetric=True),
    ],
    ids=[
        "adjoint-cycle-samples",
        "adjoint-integrated",
        "autodiff-floquet",
        "autodiff-phase-gradient",
        "direct-symmetric",
    ],
)
def test_stuart_landau_closed_form(sl, method):
    model, cycle = sl
    prc = jp.phase_response(model, cycle, method=method, num_points=128)
    assert prc.summary() == {"SUCCESS": 128}
    np.testing.assert_allclose(prc.Z, model.exact_prc(prc.theta), rtol=0, atol=1e-7)
    assert float(prc.normalisation_error) < 1e-7
    assert prc.method == type(method).__name__


def test_adjoint_matches_autodiff_and_core_on_van_der_pol(vdp, vdp_prc):
    model, cycle = vdp
    auto = jp.phase_response(model, cycle, method=jp.AutodiffPRC(), num_points=256)
    assert vdp_prc.summary() == {"SUCCESS": 256} and auto.summary() == {"SUCCESS": 256}
    assert np.max(np.abs(vdp_prc.Z - auto.Z)) < 1e-6
    # The default serves the cycle's own 8192-point adjoint samples (reuse_cycle) ...
    np.testing.assert_array_equal(vdp_prc.Z, np.asarray(cycle.Z)[::32])
    # ... which a second integration of the same equation along the cycle's interpolant, at
    # AdjointPRC's own rtol 1e-11, matches (measured 5e-10 of max |Z|).
    again = jp.phase_response(model, cycle, method=jp.AdjointPRC(reuse_cycle=False), num_points=256)
    assert again.summary() == {"SUCCESS": 256}
    assert np.max(np.abs(vdp_prc.Z - again.Z)) < 1e-8
    # Residual of Z . F = omega before renormalisation, reported, and small.
    assert 0 < float(vdp_prc.normalisation_error) < 1e-8
    # The PRC of Van der Pol is not trivial: Z_v has both signs (Fig. 6b shape).
    assert np.min(vdp_prc.Z[:, 1]) < -0.5 and np.max(vdp_prc.Z[:, 1]) > 0.5


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_direct_error_is_first_order_in_amplitude(vdp, vdp_prc):
    model, cycle = vdp
    ref = vdp_prc.Z[::4, 1]  # the 64-point grid is every 4th phase of the 256-point one
    errs, errs_sym = [], []
    for a in (2e-4, 1e-4):  # the amplitude is an array field: one compile for both
        d = jp.phase_response(
            model, cycle, num_points=64, method=jp.DirectPRC(amplitude=a, direction=1, cycles=3)
        )
        assert d.summary() == {"SUCCESS": 64}
        assert np.all(np.isnan(d.Z[:, 0])) and np.isnan(float(d.normalisation_error))
        errs.append(np.max(np.abs(d.Z[:, 1] - ref)))
    for a in (1e-2, 5e-3):  # larger kicks, so O(A^2) stands above the ~1e-6 transient floor
        s = jp.phase_response(
            model, cycle, num_points=64, method=jp.DirectPRC(amplitude=a, cycles=3, symmetric=True)
        )
        errs_sym.append(np.max(np.abs(s.Z[:, 1] - ref)))
    assert errs[1] < 2e-4
    assert 1.8 < errs[0] / errs[1] < 2.2
    assert 3.5 < errs_sym[0] / errs_sym[1] < 4.5
    # XPPAUT's one-cycle measurement keeps part of the transient (|lambda_2|^(1/4) ~ 0.17 after a
    # quarter period): far worse than three cycles, which is why `cycles` exists.
    one = jp.phase_response(
        model, cycle, num_points=64, method=jp.DirectPRC(amplitude=1e-4, direction=1)
    )
    assert np.max(np.abs(one.Z[:, 1] - ref)) > 1e-2


def test_evaluate_converges_at_fourth_order(sl):
    model, cycle = sl
    th = jnp.linspace(0.0, TWO_PI, 997)
    errs = []
    for m in (64, 128):  # 128 is compiled already by the closed-form test
        prc = jp.phase_response(model, cycle, num_points=m)
        errs.append(np.max(np.abs(prc.evaluate(th) - model.exact_prc(th))))
    assert errs[1] < 5e-8
    assert 10 < errs[0] / errs[1] < 22  # 2^4 = 16


def test_finite_response_kick_closed_form(sl):
    model, cycle = sl
    amps = jnp.array([0.05, 0.3, 0.8])
    theta = jnp.linspace(0.0, 6.0, 5)
    d = jnp.array([0.6, -0.8])
    res = jp.finite_phase_response(model, cycle, jp.Kick(d), amps, theta=theta)
    assert res.summary() == {"CONVERGED": 15}
    z = jnp.exp(1j * theta)[:, None] + amps[None, :] * (d[0] + 1j * d[1])
    exact = np.angle(z) - 0.5 * np.log(np.abs(z))
    assert np.max(np.abs(wrap(res.phase - exact))) < 1e-8
    assert np.max(np.abs(wrap(res.shift - (exact - theta[:, None])))) < 1e-8
    # The paper's reset x -> eta x (Fig. 3, Fig. 11), also against the closed form.
    res = jp.finite_phase_response(model, cycle, jp.Scale(0), [0.6, 0.9, 1.0], times=[0.0, 5.0])
    assert np.max(np.abs(wrap(res.phase - model.exact_phase(res.states)))) < 1e-8
    assert np.max(np.abs(res.shift[:, 2])) < 1e-8  # eta = 1 changes nothing


def test_finite_response_small_amplitude_tends_to_prc(vdp, vdp_prc):
    model, cycle = vdp
    theta = vdp_prc.theta[::32]
    res = jp.finite_phase_response(model, cycle, jp.Kick(1), [1e-3, -1e-3], theta=theta)
    assert res.summary() == {"CONVERGED": 16}
    central = (res.shift[:, 0] - res.shift[:, 1]) / 2e-3
    # Central difference: O(A^2) ~ 1e-6 plus the phase tolerance 1e-9 / 1e-3.
    np.testing.assert_allclose(central, vdp_prc.Z[::32, 1], atol=1e-5)


def test_amplitude_response_closed_form():
    model = jp.StuartLandau(omega=3.0, c=0.5)  # multiplier exp(-2 T) ~ 7e-3: well resolved
    cycle = jp.find_limit_cycle(model)
    amp = jp.amplitude_response(model, cycle, num_points=64)
    assert int(amp.status) == 0
    assert abs(float(amp.exponent) + 2.0) < 1e-8
    th, c = amp.theta, 0.5
    radial = jnp.stack([jnp.cos(th), jnp.sin(th)], -1)
    tangent = jnp.stack([-jnp.sin(th), jnp.cos(th)], -1)
    v = (radial + c * tangent) / np.sqrt(1 + c**2)
    sign = np.sign(np.sum(amp.direction[0] * v[0]))
    np.testing.assert_allclose(amp.direction, sign * v, atol=1e-8)
    np.testing.assert_allclose(amp.irc, sign * np.sqrt(1 + c**2) * radial, atol=1e-8)
    # I is orthogonal to F: amplitude kicks along the cycle do nothing.
    F = jax.vmap(lambda y: model.vector_field(0.0, y))(cycle.state(th))
    assert np.max(np.abs(np.sum(amp.irc * F, 1))) < 1e-8
    assert abs(float(amp.periods_to_decay(1e-3)) - np.log(1e-3) / (-2 * float(cycle.period))) < 1e-6


def test_amplitude_response_van_der_pol(vdp):
    model, cycle = vdp
    amp = jp.amplitude_response(model, cycle, num_points=64)
    lam = float(np.real(cycle.floquet_multipliers[1]))
    assert abs(float(amp.multiplier) - lam) < 1e-12
    assert abs(float(amp.exponent) - np.log(lam) / float(cycle.period)) < 1e-9
    assert float(amp.normalisation_error) < 1e-6


def test_interaction_function_closed_form(sl):
    # Stuart-Landau, G = x_other - x_self: Z . (gamma(theta + psi) - gamma(theta)) =
    # Re[(-c - i)(e^{i psi} - 1)], so H(psi) = sin psi + c (1 - cos psi) (c = 0.5).
    model, cycle = sl
    prc = jp.phase_response(model, cycle, num_points=128)
    H = jp.interaction_function(model, cycle, prc)
    psi = jnp.linspace(0.0, TWO_PI, 37)
    exact = jnp.sin(psi) + 0.5 * (1 - jnp.cos(psi))
    np.testing.assert_allclose(H.evaluate(psi), exact, atol=1e-8)
    np.testing.assert_allclose(H.H, jnp.sin(H.psi) + 0.5 * (1 - jnp.cos(H.psi)), atol=1e-8)
    # D(phi) = H(-phi) - H(phi) = -2 sin phi: in-phase stable, anti-phase unstable.
    lock = H.locked_states(epsilon=0.1)
    np.testing.assert_allclose(lock.phi, [0.0, np.pi], atol=1e-9)
    np.testing.assert_allclose(lock.slope, [-2.0, 2.0], atol=1e-8)
    # A custom coupling (a plain callable): G = x_other, H(psi) = Re[(-c - i) e^{i psi}].
    H2 = jp.interaction_function(model, cycle, prc, coupling=lambda xs, xo: xo)
    np.testing.assert_allclose(H2.evaluate(psi), jnp.sin(psi) - 0.5 * jnp.cos(psi), atol=1e-8)


def test_interaction_function_van_der_pol(vdp, vdp_prc):
    model, cycle = vdp
    H = jp.interaction_function(model, cycle, vdp_prc)
    # Identity diffusive coupling: H(0) = 0 and H'(0) = <Z . F> / omega = 1 exactly.
    assert abs(float(H.evaluate(0.0))) < 1e-12
    assert abs(float(H.evaluate(0.0, derivative=True)) - 1.0) < 1e-9
    lock = H.locked_states(epsilon=0.02)
    np.testing.assert_allclose(lock.phi, [0.0, np.pi], atol=1e-9)
    assert list(np.asarray(lock.stable)) == [True, False]


@pytest.mark.slow
def test_coupled_pair_simulation_follows_the_phase_model(vdp, vdp_prc):
    model, cycle = vdp
    H = jp.interaction_function(model, cycle, vdp_prc)
    eps = 0.02
    pair = jp.CoupledPair(model, jp.DiffusiveCoupling(), eps)
    phi0 = jnp.array([1.0, 2.5])
    y0 = jnp.concatenate([jnp.broadcast_to(cycle.y0, (2, 2)), cycle.state(phi0)], axis=1)
    sim = jp.simulate(pair, y0, 150.0, num_samples=151)
    phi_sim = np.asarray(jp.pair_phase_difference(cycle, sim.ys))
    from scipy.integrate import solve_ivp

    for i in range(2):
        ref = solve_ivp(
            lambda t, p: eps * np.asarray(H.phase_difference_rate(jnp.asarray(p))),
            (0.0, 150.0),
            [float(phi0[i])],
            t_eval=np.asarray(sim.ts),
            rtol=1e-10,
            atol=1e-10,
        ).y[0]
        # First-order averaging: O(eps) error in phi (measured 0.03-0.05 rad at eps = 0.02).
        assert np.max(np.abs(wrap(phi_sim[i] - ref))) < 0.1
        assert abs(wrap(phi_sim[i, -1])) < 0.1  # approaching the stable in-phase state


def _features(mu):
    # The default num_points (cycle) and 256 (PRC) reuse the forward compiles of the fixtures.
    model = jp.VanDerPol(mu)
    cycle = jp.find_limit_cycle(model)
    prc = jp.phase_response(model, cycle, num_points=256)
    return jnp.stack([cycle.period, jnp.max(prc.Z[:, 1]), prc.Z[10, 0]])


@pytest.mark.slow  # the default suite checks a PRC gradient in notebooks/02 (same compile)
def test_gradient_of_prc_feature_against_finite_differences():
    # One reverse pass through find_limit_cycle and the adjoint solve: d/dmu of a combination
    # of the period, max Z_v and Z_x(theta_10). Central differences: O(h^2) + O(1e-11 / h).
    w = jnp.array([1.0, 3.0, -2.0])
    f = lambda mu: jnp.dot(w, _features(mu))
    g = jax.grad(f)(jnp.asarray(1.0))
    h = 1e-4
    fd = (f(1.0 + h) - f(1.0 - h)) / (2 * h)
    assert abs(float(g) - float(fd)) < 1e-5 * (1 + abs(float(fd)))


@pytest.mark.slow
def test_gradients_of_each_feature_against_finite_differences():
    grads = jax.jacrev(_features)(jnp.asarray(1.0))
    h = 1e-4
    fd = (_features(1.0 + h) - _features(1.0 - h)) / (2 * h)
    np.testing.assert_allclose(grads, fd, rtol=1e-4, atol=1e-6)


def test_bad_input_raises(sl):
    model, cycle = sl
    with pytest.raises(ValueError, match="method"):
        jp.phase_response(model, cycle, method="adjoint")
    with pytest.raises(ValueError, match="num_points"):
        jp.phase_response(model, cycle, num_points=2)
    with pytest.raises(ValueError, match="amplitude"):
        jp.DirectPRC(amplitude=-1.0)
    with pytest.raises(ValueError, match="cycles"):
        jp.DirectPRC(cycles=0)
    with pytest.raises(ValueError, match="direction"):
        jp.phase_response(model, cycle, method=jp.DirectPRC(direction=5))
    with pytest.raises(ValueError, match="periods"):
        jp.AutodiffPRC(periods=0)
    with pytest.raises(ValueError, match="theta or times"):
        jp.finite_phase_response(model, cycle, jp.Kick(0), [0.1], theta=[0.0], times=[0.0])


def test_cli_prc_writes_figure_and_data(tmp_path, sl):
    import json

    from jaxphase.cli import main

    out = tmp_path / "prc"
    rc = main(
        [
            "prc",
            "--model",
            "stuart-landau",
            "--param",
            "c=0.5",
            "--method",
            "adjoint",
            "--num-points",
            "128",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    assert (out / "prc.png").stat().st_size > 0
    data = json.loads((out / "prc.json").read_text())
    model, _ = sl
    np.testing.assert_allclose(
        np.array(data["Z"]), model.exact_prc(jnp.array(data["theta"])), atol=1e-7
    )
    assert data["status"] == {"SUCCESS": 128}
    csv = np.loadtxt(out / "prc.csv", delimiter=",", skiprows=1)
    assert csv.shape == (128, 4)
    assert main(["prc", "--model", "stuart-landau", "--num-points", "2", "--out", str(out)]) == 2
