import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jaxphase as jp


def circ(a, b):
    return np.abs((np.asarray(a) - np.asarray(b) + np.pi) % (2 * np.pi) - np.pi)


@pytest.fixture(scope="module")
def sl_cases():
    out = []
    for omega, c in [(1.0, 0.0), (2.0, 0.7), (1.0, -1.5)]:
        m = jp.StuartLandau(omega=omega, c=c)
        out.append((m, jp.find_limit_cycle(m)))
    return out


def test_stuart_landau_phases_grid_and_random(sl_cases):
    rng = np.random.default_rng(1)
    g = np.linspace(-2.0, 2.0, 21)
    grid = np.stack(np.meshgrid(g, g), -1)
    grid = grid[np.hypot(grid[..., 0], grid[..., 1]) > 0.05]  # the origin is phaseless
    rand = rng.uniform(-3, 3, (300, 2))
    for model, cycle in sl_cases:
        for pts in (grid, rand):
            res = jp.asymptotic_phase(model, cycle, pts)
            assert np.all(np.asarray(res.status) == jp.PhaseStatus.CONVERGED)
            err = circ(res.phase, model.exact_phase(jnp.asarray(pts)))
            # Defaults promise 1e-6; with rtol 1e-9 / phase_tol 1e-9 they reach ~1e-9.
            assert err.max() < 1e-8, (float(model.c), err.max())
            assert np.all((np.asarray(res.phase) >= 0) & (np.asarray(res.phase) < 2 * np.pi))


def test_batch_shape_is_kept(sl_cases):
    model, cycle = sl_cases[0]
    pts = np.random.default_rng(2).uniform(-2, 2, (3, 4, 2))
    res = jp.asymptotic_phase(model, cycle, pts)
    assert res.phase.shape == (3, 4) and res.status.shape == (3, 4)
    one = jp.asymptotic_phase(model, cycle, pts[1, 2])
    assert one.phase.shape == ()
    assert circ(one.phase, res.phase[1, 2]) < 1e-9


def _vdp(t, y):
    return [y[1], (1 - y[0] ** 2) * y[1] - y[0]]


def _scipy_phase(y0, T_ref, f=_vdp):
    """Independent reference: DOP853 at 1e-12 for 30 periods, then the time of a maximum of the
    first component (an event on its derivative, decreasing through zero)."""
    ev = lambda t, y: f(t, y)[0]
    ev.direction = -1
    sol = solve_ivp(f, (0, 32 * T_ref), y0, method="DOP853", rtol=1e-12, atol=1e-12, events=ev)
    te = sol.t_events[0]
    te = te[te > 30 * T_ref]
    period = te[1] - te[0]
    return (-2 * np.pi * te[0] / period) % (2 * np.pi), period


def test_van_der_pol_against_scipy(vdp):
    model, cycle = vdp
    rng = np.random.default_rng(3)
    pts = np.concatenate([rng.uniform(-3, 3, (6, 2)), [[0.0, 0.5], [-1.0, -0.75], [1.0, 0.75]]])
    res = jp.asymptotic_phase(model, cycle, pts)
    assert np.all(np.asarray(res.status) == jp.PhaseStatus.CONVERGED)
    for p, ph in zip(pts, np.asarray(res.phase)):
        ref, period = _scipy_phase(p, float(cycle.period))
        assert abs(period - float(cycle.period)) < 1e-9
        # scipy's own phase error after 30 periods at 1e-12 is ~1e-9; ours ~2e-9.
        assert circ(ph, ref) < 1e-7, (p, ph, ref)


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_fitzhugh_nagumo_stress_case():
    # Slow-fast relaxation cycle: isochrons crowd near the slow manifolds, and the phase of a
    # point near the fast jump is very sensitive. Checked against the same scipy reference.
    model = jp.FitzHughNagumo()
    cycle = jp.find_limit_cycle(model)
    a, b, eps, current = 0.7, 0.8, 0.08, 0.5
    f = lambda t, y: [y[0] - y[0] ** 3 / 3 - y[1] + current, eps * (y[0] + a - b * y[1])]
    pts = np.array([[-2.0, 0.0], [1.5, 1.5], [0.0, 0.5], [-1.0, 1.8], [2.2, -0.4]])
    res = jp.asymptotic_phase(model, cycle, pts)
    assert np.all(np.asarray(res.status) == jp.PhaseStatus.CONVERGED)
    for p, ph in zip(pts, np.asarray(res.phase)):
        ref, period = _scipy_phase(p, float(cycle.period), f)
        assert abs(period - float(cycle.period)) < 1e-8
        assert circ(ph, ref) < 1e-6, (p, ph, ref)


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_no_recompilation_for_new_parameter_values():
    traces = []

    def fn(t, y, p):
        traces.append(1)  # runs only while JAX traces
        x, v = y
        return jnp.stack([v, p["mu"] * (1 - x**2) * v - x])

    pts = np.random.default_rng(5).uniform(-2, 2, (50, 2))
    out = []
    for mu in (1.0, 1.3):
        model = jp.ODEOscillator(fn, {"mu": mu}, y0=[2.0, 0.0])
        cycle = jp.find_limit_cycle(model)
        before = len(traces)
        out.append(jp.asymptotic_phase(model, cycle, pts))
        if mu == 1.3:
            assert len(traces) == before  # the second model reused the compiled kernels
    assert np.all(np.asarray(out[1].status) == 0)


def test_phase_advances_uniformly_along_trajectories(vdp):
    model, cycle = vdp
    pts = np.array([[0.3, -2.0], [-2.5, 1.0], [1.0, 0.2]])
    t = 2.345
    later = np.asarray(jp.simulate(model, pts, t, num_samples=2).ys[:, -1])
    a = jp.asymptotic_phase(model, cycle, pts).phase
    b = jp.asymptotic_phase(model, cycle, later).phase
    assert circ(b, np.asarray(a) + float(cycle.omega) * t).max() < 1e-8


def test_reported_error_and_tolerance_convergence(vdp):
    model, cycle = vdp
    pts = np.random.default_rng(4).uniform(-3, 3, (64, 2))
    ref = jp.asymptotic_phase(model, cycle, pts, rtol=1e-12, atol=1e-12, phase_tol=1e-12)
    errs = []
    for tol in (1e-5, 1e-7, 1e-9):
        res = jp.asymptotic_phase(model, cycle, pts, rtol=tol, atol=tol, phase_tol=tol)
        errs.append(circ(res.phase, ref.phase).max())
    # The error falls as the tolerances tighten and stays below the requested tolerance x 10.
    assert errs[0] > errs[2]
    for tol, e in zip((1e-5, 1e-7, 1e-9), errs):
        assert e < 10 * tol, (tol, e)


def _escape_model():
    # Stable cycle r = 1, unstable cycle r = 2, finite-time blow-up beyond (tests/README.md).
    def fn(t, y, p):
        x, v = y
        r2 = x**2 + v**2
        g = -(r2 - 1) * (4 - r2)
        return jnp.stack([g * x - v, g * v + x])

    return jp.ODEOscillator(fn, None, y0=[0.5, 0.0], period_hint=2 * np.pi)


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_per_point_status():
    model = _escape_model()
    cycle = jp.find_limit_cycle(model)
    assert abs(float(cycle.period) - 2 * np.pi) < 1e-9
    pts = np.array([[1.5, 0.0], [np.nan, 0.0], [0.0, np.inf], [3.0, 0.0], [0.0, 0.0], [0.0, 0.7]])
    res = jp.asymptotic_phase(model, cycle, pts)
    S = jp.PhaseStatus
    assert np.asarray(res.status).tolist() == [
        S.CONVERGED,
        S.INVALID_INPUT,
        S.INVALID_INPUT,
        S.DIVERGED,
        S.EQUILIBRIUM,
        S.CONVERGED,
    ]
    ph = np.asarray(res.phase)
    assert np.isnan(ph[1:5]).all() and np.isfinite(ph[[0, 5]]).all()
    # The angle advances at 1 and the radius does not feed back on it: phase = angle.
    assert circ(ph[5], np.pi / 2) < 1e-8 and circ(ph[0], 0.0) < 1e-8


def test_time_limit_status(vdp):
    # Van der Pol's origin repels at rate mu / 2: from 1e-7 it takes ~5 periods to reach the
    # cycle, so a 3-period limit reports MAX_TIME. With time enough it gets there, but at atol
    # 1e-9 a start 1e-7 from the equilibrium is not resolved to phase_tol (its phase from scipy
    # DOP853 at rtol 1e-13, atol 1e-17..1e-19: 5.05979214182, spread 3e-12): ILL_CONDITIONED,
    # with its best estimate and an error that covers it.
    # From 1e-4 the phase is resolved, and its reported error covers the actual one (scipy
    # DOP853: 6.122549643046, the spread over rtol 3e-14..1e-12, atol 1e-17..1e-13 and
    # readings after 30 and 40 periods 4e-12).
    model, cycle = vdp
    pts = np.array([[1e-7, 0.0], [2.0, 2.0], [1e-4, 0.0]])
    S = jp.PhaseStatus
    slow = jp.asymptotic_phase(model, cycle, pts, max_periods=3)
    assert np.asarray(slow.status).tolist()[:2] == [S.MAX_TIME, S.CONVERGED]
    assert np.isnan(float(slow.phase[0]))
    ok = jp.asymptotic_phase(model, cycle, pts, max_periods=40)
    assert np.asarray(ok.status).tolist() == [S.ILL_CONDITIONED, S.CONVERGED, S.CONVERGED]
    # ILL_CONDITIONED keeps its best estimate and an error bound (issue 25).
    assert circ(ok.phase[0], 5.05979214182) <= float(ok.error[0]) < 1e-3
    assert circ(ok.phase[2], 6.122549643046) <= float(ok.error[2])
    assert float(ok.error[2]) < 1e-5


def test_bad_arguments(vdp):
    model, cycle = vdp
    with pytest.raises(ValueError, match=r"y0s must have shape \(\.\.\., 2\)"):
        jp.asymptotic_phase(model, cycle, np.zeros((4, 3)))
    with pytest.raises(ValueError, match="phase_tol must be a positive number"):
        jp.asymptotic_phase(model, cycle, np.zeros((4, 2)), phase_tol=-1.0)
    with pytest.raises(ValueError, match="max_periods must be an integer >= 2"):
        jp.asymptotic_phase(model, cycle, np.zeros((4, 2)), max_periods=1.5)
    with pytest.raises(ValueError, match="cycle has 2 states but the model has 3"):
        m3 = jp.ODEOscillator(lambda t, y, p: -y, None, y0=[1.0, 0.0, 0.0])
        jp.asymptotic_phase(m3, cycle, np.zeros((4, 3)))


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_isolation_batch_equals_each_point_alone(vdp):
    # One adaptive step per point: a point's result does not depend on what shares its batch.
    # Far (forces tiny explicit steps: SOLVER_FAILED alone), blow-up scale, NaN input beside good
    # points; and a model whose vector field is NaN beyond r = 2 (issue 11's inputs).
    model, cycle = vdp
    good = np.array([[0.0, 0.5], [-1.0, -0.75], [2.0, 0.0]])
    ref = jp.asymptotic_phase(model, cycle, good)
    assert np.all(np.asarray(ref.status) == 0)
    S = jp.PhaseStatus
    for bad, code in (
        ([1000.0, 0.0], S.SOLVER_FAILED),
        ([2000.0, 0.0], S.SOLVER_FAILED),
        ([1e5, 1e5], S.DIVERGED),
        ([np.nan, 0.0], S.INVALID_INPUT),
    ):
        res = jp.asymptotic_phase(model, cycle, np.vstack([good, [bad]]))
        assert np.array_equal(np.asarray(res.phase)[:3], np.asarray(ref.phase)), bad
        assert np.asarray(res.status).tolist() == [0, 0, 0, code], (bad, res.status)
        alone = jp.asymptotic_phase(model, cycle, np.asarray(bad))
        assert int(alone.status) == code

    def nan_outside(t, y, p):
        x, v = y
        r2 = x * x + v * v
        f = jnp.stack([x - v - x * r2, x + v - v * r2])
        return jnp.where(r2 > 4, jnp.nan, f)

    m2 = jp.ODEOscillator(nan_outside, None, y0=[0.5, 0.0])
    c2 = jp.find_limit_cycle(m2)
    pts = np.array([[0.5, 0.2], [3.0, 0.0], [0.1, -0.9]])
    res = jp.asymptotic_phase(m2, c2, pts)
    assert np.asarray(res.status).tolist() == [S.CONVERGED, S.SOLVER_FAILED, S.CONVERGED]
    # Radius and angle decouple here: the phase is the angle.
    ph = np.asarray(res.phase)
    assert circ(ph[[0, 2]], np.arctan2(pts[[0, 2], 1], pts[[0, 2], 0])).max() < 1e-8
    for i in (0, 2):
        assert float(jp.asymptotic_phase(m2, c2, pts[i]).phase) == ph[i]


def test_repeated_batches_compile_only_kernels(vdp, caplog):
    # A straggler batch of another size each time was once gathered by eager jnp ops, whose
    # shapes changed with every batch: each call compiled ~40 new small XLA programs, kept for
    # the life of the process (a 2000 x 2000 map in chunks grew to 3.6 GiB resident and spent
    # 0.7 s per chunk compiling). A repeated call compiles nothing but jaxphase's own kernels.
    import logging
    import re

    import jax

    model, cycle = vdp
    rng = np.random.default_rng(11)
    jp.asymptotic_phase(model, cycle, rng.uniform(-3, 3, (1500, 2)))  # warm-up
    names = []
    with caplog.at_level(logging.WARNING), jax.log_compiles(True):
        for _ in range(2):
            res = jp.asymptotic_phase(model, cycle, rng.uniform(-3, 3, (1500, 2)))
            assert np.mean(np.asarray(res.status) == 0) > 0.95
    for rec in caplog.records:
        m = re.match(r"Finished XLA compilation of jit\((\w+)\)", rec.getMessage())
        if m:
            names.append(m.group(1))
    assert set(names) <= {"_advance", "call", "_finish", "_classify_rest"}, names
