"""`phase_function`: the phase of one state as a JAX function, and its implicit derivative.

Independent references:
- `asymptotic_phase` (the batched driver) for values and statuses;
- central finite differences of `asymptotic_phase` at tight tolerances for the derivative with
  respect to the state and to a parameter;
- on the cycle, the adjoint iPRC `cycle.prc` (a different computation: the periodic adjoint
  equation, normalised Z . F = omega);
- Stuart-Landau's closed form theta = arg z - c ln|z|: its gradient, and d theta / d c = -ln|z|.

Finite-difference tolerance: with phase errors ~1e-12 and step h = 1e-5 the difference quotient
carries ~1e-7 rad/unit of noise plus h^2 theta''' / 6 truncation; measured agreement is ~1e-9
relative away from the focus, 4e-8 at |y| = 0.014 (where |grad| ~ 100).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp

TIGHT = dict(rtol=1e-12, atol=1e-12, phase_tol=1e-12)


def _wrap(x):
    return (np.asarray(x) + np.pi) % (2 * np.pi) - np.pi


@pytest.fixture(scope="module")
def vdp_f(vdp):
    model, cycle = vdp
    return model, cycle, jp.phase_function(model, cycle)


def _fd_gradient(model, cycle, y, h=1e-5):
    pts = []
    for e in np.eye(model.n):
        pts += [y + h * e, y - h * e]
    ph = np.asarray(jp.asymptotic_phase(model, cycle, np.array(pts), **TIGHT).phase)
    return np.array([_wrap(ph[2 * i] - ph[2 * i + 1]) / (2 * h) for i in range(model.n)])


def test_values_and_statuses_equal_asymptotic_phase(vdp_f):
    model, cycle, f = vdp_f
    ys = np.array(
        [
            [0.5, 0.5],
            [2.5, -1.0],
            [0.01, 0.01],  # near the unstable focus
            [5.0, -4.0],  # far out
            [40.0, -30.0],  # a run-away speed (48 000 x the cycle's): DIVERGED
            [0.0, 0.0],  # the focus itself: EQUILIBRIUM
            [np.nan, 1.0],  # INVALID_INPUT
            *np.asarray(cycle.state(jnp.linspace(0, 6, 4))),  # on the cycle
        ]
    )
    ref = jp.asymptotic_phase(model, cycle, ys)
    phase, status = jax.jit(jax.vmap(f))(jnp.asarray(ys))
    np.testing.assert_array_equal(np.asarray(status), np.asarray(ref.status))
    assert int(status[4]) == jp.PhaseStatus.DIVERGED
    assert int(status[5]) == jp.PhaseStatus.EQUILIBRIUM
    assert int(status[6]) == jp.PhaseStatus.INVALID_INPUT
    ok = np.asarray(ref.converged)
    assert ok.sum() == len(ys) - 3
    # Same kernel, same per-point arithmetic: equal to round-off.
    assert np.max(np.abs(_wrap(np.asarray(phase)[ok] - np.asarray(ref.phase)[ok]))) < 1e-12
    assert np.all(np.isnan(np.asarray(phase)[~ok]))
    one = f.solve(jnp.asarray(ys[0]))
    assert float(one.error) == pytest.approx(float(ref.error[0]), rel=1e-6)


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_state_gradient_against_finite_differences(vdp_f):
    model, cycle, f = vdp_f
    grad = jax.jit(jax.vmap(jax.grad(lambda y: f(y)[0])))
    ys = np.array([[0.5, 0.5], [1.0, 0.0], [2.5, -1.0], [0.01, 0.01], [4.0, 3.0], [-0.3, 0.2]])
    g = np.asarray(grad(jnp.asarray(ys)))
    for y, gi in zip(ys, g):
        fd = _fd_gradient(model, cycle, y)
        assert np.linalg.norm(gi - fd) < 1e-6 * np.linalg.norm(fd), (y, gi, fd)
    # jacfwd (forward mode through the same rule) agrees with grad.
    jf = jax.jacfwd(lambda y: f(y)[0])(jnp.asarray(ys[0]))
    np.testing.assert_allclose(np.asarray(jf), g[0], rtol=1e-12)


def test_gradient_on_the_cycle_is_the_iprc(vdp_f):
    _, cycle, f = vdp_f
    theta = jnp.linspace(0.0, 2 * np.pi, 7, endpoint=False) + 0.1
    g = jax.vmap(jax.grad(lambda y: f(y)[0]))(cycle.state(theta))
    z = cycle.prc(theta)
    # Both are accurate to ~1e-9 relative; 1e-7 of max |Z| leaves room for either.
    assert np.max(np.abs(np.asarray(g - z))) < 1e-7 * float(jnp.max(jnp.abs(z)))


def test_non_converged_points_have_nan_gradient(vdp_f):
    _, _, f = vdp_f
    g = jax.grad(lambda y: f(y)[0])(jnp.zeros(2))
    assert np.all(np.isnan(np.asarray(g)))


SL_POINTS = jnp.array([[0.3, 0.1], [0.7, -0.4], [1.5, 0.8], [-2.0, 1.9], [0.05, -0.02]])


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_stuart_landau_gradient_closed_form():
    model = jp.StuartLandau(omega=2.0, c=0.7)
    f = jp.phase_function(model, jp.find_limit_cycle(model))
    g = jax.vmap(jax.grad(lambda y: f(y)[0]))(SL_POINTS)
    exact = jax.vmap(jax.grad(lambda y: model.exact_phase(y)))(SL_POINTS)
    np.testing.assert_allclose(np.asarray(g), np.asarray(exact), rtol=1e-7, atol=1e-9)


@pytest.mark.slow
def test_stuart_landau_parameter_derivative_closed_form():
    ys = SL_POINTS

    def phase(c, y):
        model = jp.StuartLandau(omega=2.0, c=c)
        return jp.phase_function(model, jp.find_limit_cycle(model))(y)[0]

    c0 = 0.7
    # d theta / d c = -ln|z|: the cycle (the unit circle) does not move, its period does, and
    # that dependence enters through find_limit_cycle's implicit derivative.
    exact = -np.log(np.hypot(ys[:, 0], ys[:, 1]))
    dc = jax.jit(jax.vmap(jax.grad(phase), in_axes=(None, 0)))(c0, ys)
    # 2e-7: the cycle's states enter through its sampling solve, differentiated in forward mode
    # with its tangents not under error control. Since the sampling controls the state alone
    # (not the divergence quadrature too: that stalled stiff cycles), the worst point is 1.15e-7
    # off (2.5e-8 absolute at (0.7, -0.4)); it was under 1e-7 before.
    np.testing.assert_allclose(np.asarray(dc), exact, rtol=2e-7, atol=1e-9)
    # Forward mode over the parameter: one cycle tangent for the whole batch.
    dc_fwd = jax.jacfwd(lambda c: jax.vmap(lambda y: phase(c, y))(ys))(c0)
    np.testing.assert_allclose(np.asarray(dc_fwd), exact, rtol=2e-7, atol=1e-9)
    # Forward and reverse mode run different programs (the primal's steps round differently)
    # and the tangents are not under error control: they agree to the tangents' accuracy, not
    # to round-off. Measured 2.6e-9 relative at (0.7, -0.4) on the lean loop (jaxphase/_rk.py),
    # under 1e-9 on diffrax; each is within 2e-7 of the closed form above.
    np.testing.assert_allclose(np.asarray(dc_fwd), np.asarray(dc), rtol=1e-8, atol=1e-12)


@pytest.mark.slow
def test_van_der_pol_parameter_derivative_against_finite_differences():
    ys = jnp.array([[0.5, 0.5], [2.5, -1.0], [-0.3, 0.2]])

    def phase(mu, y):
        model = jp.VanDerPol(mu=mu)
        return jp.phase_function(model, jp.find_limit_cycle(model))(y)[0]

    d = np.asarray(jax.vmap(jax.grad(phase), in_axes=(None, 0))(1.0, ys))
    h = 1e-4
    ph = []
    for mu in (1.0 + h, 1.0 - h):
        model = jp.VanDerPol(mu=mu)
        ph.append(jp.asymptotic_phase(model, jp.find_limit_cycle(model), ys, **TIGHT).phase)
    fd = _wrap(np.asarray(ph[0]) - np.asarray(ph[1])) / (2 * h)
    # Measured: 2e-9 relative (FD: 1e-12 phase noise / 1e-4 plus h^2 truncation ~1e-8).
    np.testing.assert_allclose(d, fd, rtol=1e-6)


def test_bad_input_is_named(vdp_f):
    model, cycle, f = vdp_f
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        f(jnp.zeros((3, 2)))
    with pytest.raises(ValueError, match="rtol"):
        jp.phase_function(model, cycle, rtol=-1.0)
    with pytest.raises(ValueError, match="max_periods"):
        jp.phase_function(model, cycle, max_periods=1)
    # The kinds' own options (t0 of a forced model...) are not a smooth model's.
    with pytest.raises(TypeError, match=r"options \['t0'\]"):
        jp.phase_function(model, cycle, t0=0.0)


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_isochron_map_gradient_field(vdp, tmp_path):
    model, cycle = vdp
    pm = jp.isochron_map(model, cycle, (-3, 3), (-3, 3), (7, 6), gradient=True, progress=False)
    assert pm.gradient.shape == (6, 7, 2)
    ok = np.asarray(pm.status) == jp.PhaseStatus.CONVERGED
    g = np.asarray(pm.gradient)
    assert np.all(np.isfinite(g[ok])) and np.all(np.isnan(g[~ok]))
    # The field is phase_function's derivative at the grid points: spot-check three of them
    # against finite differences of asymptotic_phase.
    for i, j in [(0, 0), (2, 3), (5, 6)]:
        y = np.array([float(pm.x[j]), float(pm.y[i])])
        fd = _fd_gradient(model, cycle, y)
        assert np.linalg.norm(g[i, j] - fd) < 1e-6 * np.linalg.norm(fd)
    pm.save(tmp_path / "m.npz")
    back = jp.PhaseMap.load(tmp_path / "m.npz")
    np.testing.assert_array_equal(np.asarray(back.gradient), g)
    fig = jp.plot.phase_sensitivity(back, cycle, path=tmp_path / "s.png")
    assert (tmp_path / "s.png").stat().st_size > 10_000 and fig is not None
    with pytest.raises(ValueError, match="gradient=True"):
        jp.plot.phase_sensitivity(jp.isochron_map(model, cycle, (0, 1), (0, 1), 2, progress=False))


@pytest.mark.slow
def test_vmap_over_parameters_matches_asymptotic_phase():
    y0 = jnp.array([0.5, 0.5])
    mus = jnp.array([0.8, 1.0, 1.3])

    def phase(mu):
        model = jp.VanDerPol(mu=mu)
        return jp.phase_function(model, jp.find_limit_cycle(model))(y0)

    ph, st = jax.vmap(phase)(mus)
    assert np.all(np.asarray(st) == jp.PhaseStatus.CONVERGED)
    for mu, p in zip(mus, np.asarray(ph)):
        model = jp.VanDerPol(mu=float(mu))
        ref = jp.asymptotic_phase(model, jp.find_limit_cycle(model), y0[None]).phase[0]
        # Cycles found under vmap and alone differ by the shooting's tolerance (~1e-12).
        assert abs(_wrap(p - float(ref))) < 1e-9


def test_other_kinds_go_through_their_own_phase_kernel():
    # A LeakyIntegrateAndFire point on its own cycle came back OTHER_ATTRACTOR from the smooth
    # kernel (the flow without the reset runs to v = I), so the reset kind was refused; it now
    # gets a KernelPhaseFunction over its own asymptotic_phase (tests/test_sweep_kinds.py).
    lif = jp.LeakyIntegrateAndFire(tau=2.0, I=1.5)
    cycle = jp.find_limit_cycle(lif, num_points=64)
    f = jp.phase_function(lif, cycle)
    assert isinstance(f, jp.KernelPhaseFunction)
    phase, status = f(jnp.array([0.0]))
    assert int(status) == jp.PhaseStatus.CONVERGED and abs(_wrap(float(phase))) < 1e-8
