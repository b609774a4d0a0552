"""Stick-slip belt friction, event mode: hybrid cycle, Floquet, event-time gradients, iPRC, phase.

Independent references: scipy's event-driven DOP853 at rtol 1e-12 (period, landing), finite
differences of the event-driven flow (monodromy, gradients, iPRC), and the invariance of the
exact phase along trajectories.
"""

import diffrax as dfx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jaxphase as jp
from jaxphase._nonsmooth.cycle import _arc_flow

TWO_PI = 2 * np.pi


def _scipy_cycle(k=1000.0, m=1.0, v=0.1, mu=100.0, a=-0.3, b=-25.0, g=-0.3):
    """One slip arc from the release point to landing, with scipy (event at u = 0)."""

    def f(t, y):
        u = y[1] - v
        return [y[1], (k * (1 - y[0]) - (g * np.exp(2 * u) + b) - a * u) / m]

    ev = lambda t, y: y[1] - v
    ev.terminal, ev.direction = True, 1
    x_rel = 1 + mu / k
    sol = solve_ivp(
        f, (0, 10), [x_rel, v], events=ev, rtol=1e-12, atol=1e-14, method="DOP853", first_step=1e-6
    )
    t_slip, x_land = sol.t_events[0][0], sol.y_events[0][0][0]
    return t_slip + (x_rel - x_land) / v, x_land, t_slip


@pytest.fixture(scope="module")
def belt():
    model = jp.BeltFriction()
    # through the one verb (issue 29); find_hybrid_cycle's default was 5000 samples
    return model, jp.find_limit_cycle(model, num_points=5000)


def test_cycle_matches_scipy(belt):
    model, cyc = belt
    T, x_land, t_slip = _scipy_cycle()
    # Both integrate the same arc at ~1e-12; event location to solver tolerance.
    assert abs(float(cyc.period) - T) < 1e-9
    assert abs(float(cyc.x_land) - x_land) < 1e-9
    stick = (float(cyc.x_release) - x_land) / 0.1
    assert abs(float(cyc.stick_fraction) - stick / T) < 1e-9
    # The paper reports ~87.32 %; the model as written gives 93.68 % (see docs/stick-slip.md).
    assert 0.93 < float(cyc.stick_fraction) < 0.94
    assert int(cyc.status) == 0 and int(cyc.num_arcs) == 1


def test_samples_and_phase_zero(belt):
    model, cyc = belt
    # Phase zero is the maximum of x (slip, xd = 0), as the core's MaximumOf(0).
    assert abs(float(cyc.y0[1])) < 1e-9
    assert float(cyc.y0[0]) >= float(jnp.max(cyc.states[:, 0])) - 1e-12
    assert cyc.states.shape == (5000, 2)
    # Samples are one period apart in time, T/5000 each: consecutive stick samples differ by
    # v T / 5000 in x.
    stuck = np.asarray(cyc.states[:, 1]) == 0.1
    dx = np.diff(np.asarray(cyc.states[:, 0]))[stuck[:-1] & stuck[1:]]
    np.testing.assert_allclose(dx, 0.1 * float(cyc.period) / 5000, rtol=1e-9)
    # Sampled stick fraction (the paper's method) agrees with the exact one to 1/5000.
    assert abs(stuck.mean() - float(cyc.stick_fraction)) < 2.0 / 5000


def test_floquet_and_monodromy(belt):
    model, cyc = belt
    mults = np.asarray(cyc.floquet_multipliers)
    assert abs(mults[0] - 1) < 1e-9 and abs(mults[1]) < 1e-9
    # Two compositions of the arcs' flow Jacobians: event-time IFT gradient vs saltation-matrix
    # product (the flow Jacobians themselves are checked by finite differences below).
    np.testing.assert_allclose(cyc.monodromy, cyc.monodromy_saltation, atol=1e-6 * 760)
    f0 = model.filippov_field(cyc.y0)
    np.testing.assert_allclose(cyc.monodromy @ f0, f0, atol=1e-9 * np.linalg.norm(f0))


def test_monodromy_vs_finite_differences(belt):
    model, cyc = belt
    T = float(cyc.period)
    d = 1e-6
    y0 = np.asarray(cyc.y0)
    pts = np.array([y0 + d * e for e in np.eye(2)] + [y0 - d * e for e in np.eye(2)])
    run = jp.hybrid_simulate(model, pts, T, rtol=1e-12, atol=1e-12)
    fd = (np.asarray(run.y[:2]) - np.asarray(run.y[2:])).T / (2 * d)
    # Central differences with step 1e-6 on a flow solved to 1e-12: error ~1e-5 relative.
    np.testing.assert_allclose(fd, cyc.monodromy, atol=1e-5 * 760)


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_period_gradient_vs_finite_differences():
    names = ("k", "mu", "alpha", "v")
    p0 = jnp.array([1000.0, 100.0, -0.3, 0.1])
    period = lambda p: jp.hybrid_period(jp.BeltFriction(**dict(zip(names, p))))
    g = np.asarray(jax.jit(jax.grad(period))(p0))
    per = jax.jit(period)
    for i in range(4):
        h = 1e-4 * abs(float(p0[i]))
        e = jnp.zeros(4).at[i].set(h)
        fd = float((per(p0 + e) - per(p0 - e)) / (2 * h))
        # Central difference, h = 1e-4 p: truncation ~1e-8 relative, round-off ~1e-12 / h.
        assert abs(g[i] - fd) < 1e-6 * abs(fd) + 1e-9, (names[i], g[i], fd)


def test_iprc_normalisation_and_stick_value(belt):
    model, cyc = belt
    np.testing.assert_allclose(np.sum(cyc.Z * cyc.velocities, 1), cyc.omega, rtol=1e-7)
    stuck = np.asarray(cyc.states[:, 1]) == 0.1
    np.testing.assert_allclose(
        np.asarray(cyc.Z)[stuck],
        [[float(cyc.omega) / 0.1, 0.0]] * int(stuck.sum()),
        rtol=1e-12,
        atol=1e-12,
    )


def _wrap(a):
    return (np.asarray(a) + np.pi) % TWO_PI - np.pi


def test_iprc_vs_direct_method(belt):
    """Adjoint + saltation iPRC against finite differences of the exact event-mode phase."""
    model, cyc = belt
    M = cyc.num_points
    stuck = np.asarray(cyc.states[:, 1]) == 0.1
    slip_idx = np.nonzero(~stuck)[0]
    idx = np.concatenate([slip_idx[:: max(1, slip_idx.size // 12)], np.nonzero(stuck)[0][::900]])
    d = 1e-6
    y = np.asarray(cyc.states)[idx]
    pts = np.concatenate([y + d * e for e in np.eye(2)] + [y - d * e for e in np.eye(2)])
    ph = np.asarray(jp.asymptotic_phase(model, cyc, pts, phase_tol=1e-10).phase).reshape(4, -1)
    fd = np.stack([_wrap(ph[0] - ph[2]), _wrap(ph[1] - ph[3])], 1) / (2 * d)
    z = np.asarray(cyc.Z)[idx]
    st = stuck[idx]
    # Slip: smooth phase; FD truncation + 1e-12 phase noise / 1e-6 -> ~1e-5 relative of |Z|.
    np.testing.assert_allclose(fd[~st], z[~st], atol=2e-5 * np.abs(z).max())
    # Stick, x direction: exactly omega / v. (xd kicks are one-sided there: see docs.)
    np.testing.assert_allclose(fd[st, 0], z[st, 0], rtol=1e-5)
    del M


def test_phase_is_exact_along_trajectories(belt):
    """theta(phi_t(y)) = theta(y) + omega t, and the cycle's own samples have phase theta."""
    model, cyc = belt
    th = jp.asymptotic_phase(model, cyc, cyc.states[::250]).phase
    np.testing.assert_allclose(_wrap(th - cyc.theta[::250]), 0.0, atol=1e-8)
    y0 = jnp.array([[0.5, 0.0], [1.0, 1.0], [1.3, -2.0], [0.8, 3.0]])
    t = 0.37 * float(cyc.period)
    yt = jp.hybrid_simulate(model, y0, t).y
    p0 = jp.asymptotic_phase(model, cyc, y0)
    pt = jp.asymptotic_phase(model, cyc, yt)
    assert np.all(np.asarray(p0.status) == 0)
    np.testing.assert_allclose(_wrap(pt.phase - p0.phase - float(cyc.omega) * t), 0.0, atol=1e-8)


def test_paper_reference_convention(belt):
    model, cyc = belt
    paper = jp.find_limit_cycle(model, phase_condition=jp.PaperReference(), num_points=5000)
    y_ref = jp.hybrid_simulate(model, jnp.array([[1.0, 1.0]]), 200.0).y
    # 124 cycles at rtol 1e-11 here vs 1e-12 inside find_hybrid_cycle: ~1e-7 rad apart.
    ph = float(_wrap(jp.asymptotic_phase(model, paper, y_ref).phase[0]))
    assert ph == pytest.approx(0, abs=1e-6)
    np.testing.assert_allclose(paper.period, cyc.period, rtol=1e-13)


def test_bad_input():
    with pytest.raises(ValueError, match="eps"):
        jp.BeltFriction(mode="smooth", eps=0.0)
    with pytest.raises(ValueError, match="mode"):
        jp.BeltFriction(mode="filippov")
    with pytest.raises(ValueError, match="mu must exceed"):
        jp.BeltFriction(mu=20.0)
    with pytest.raises(ValueError, match="v must be"):
        jp.BeltFriction(v=-0.1)
    with pytest.raises(ValueError, match="beta"):
        jp.BeltFriction(beta=5.0)
    with pytest.raises(ValueError, match="shape"):
        jp.hybrid_simulate(jp.BeltFriction(), jnp.zeros(3), 1.0)


def test_per_point_status(belt):
    model, cyc = belt
    y0 = jnp.array([[jnp.nan, 0.0], [1.0, 1.0], [1.0, 300.0], [1.0, 1.0]])
    res = jp.asymptotic_phase(model, cyc, y0)
    S = jp.PhaseStatus  # the belt's phases carry PhaseStatus, its runs HybridStatus
    assert res.status_enum is S
    assert list(np.asarray(res.status)) == [S.INVALID_INPUT, S.CONVERGED, S.DIVERGED, S.CONVERGED]
    assert np.isnan(res.phase[0]) and np.isnan(res.phase[2]) and np.isfinite(res.phase[1])
    short = jp.hybrid_simulate(model, y0[1:2], 50.0, max_segments=3)
    assert int(short.status[0]) == jp.HybridStatus.MAX_SEGMENTS == 8


def test_cli_reports_stick_fraction(capsys):
    import json

    from jaxphase.cli import main

    main(["cycle", "--model", "belt-friction", "--param", "mode=event", "--json"])
    out = json.loads(capsys.readouterr().out)
    for key in ("period", "omega", "floquet_multipliers", "stick_fraction"):
        assert key in out
    assert out["period"] == pytest.approx(_scipy_cycle()[0], abs=1e-9)


@pytest.mark.slow
def test_arc_flow_forward_and_reverse_agree():
    """The fixed-interval arc flow (the only thing autodiff sees) agrees in both modes."""
    model = jp.BeltFriction()
    y = jnp.array([1.1, 0.1])
    jf = jax.jacfwd(lambda yy: _arc_flow(model, yy, -1.0, 0.05, 4096, dfx.ForwardMode()))(y)
    jr = jax.jacrev(lambda yy: _arc_flow(model, yy, -1.0, 0.05, 4096))(y)
    np.testing.assert_allclose(jf, jr, rtol=1e-9, atol=1e-12)


def test_period_from_crossings_agrees_with_return_map(belt):
    """The paper's method (crossings of (1.04, 0.1) over 100 cycles) vs the return map."""
    model, cyc = belt
    T = float(jp.period_from_crossings(model, num_cycles=100))
    # Each crossing time is exact to the event tolerance (~1e-11); the mean of 100 intervals too.
    assert abs(T - float(cyc.period)) < 1e-9


def test_smoothing_keeps_the_static_limit():
    """The smoothed friction law peaks at mu (static friction survives); the naive smoothing of
    Eqs. 6 and 8 peaks at the kinetic 25.3, so it could never hold the block."""
    from jaxphase._nonsmooth.smoothing import STATIC_WIDTH

    def friction(model, u):
        # Friction force alone: xd'' at x = 1 (spring relaxed), m = 1.
        return model.smooth_field(jnp.array([1.0, 0.1 + u]))[1]

    for eps in (1e-2, 1e-4):
        model = jp.BeltFriction(mode="smooth", eps=eps)
        u = jnp.linspace(-20 * eps, 20 * eps, 40001)
        fr = jax.vmap(friction, in_axes=(None, 0))(model, u)
        # Grid spacing 1e-3 eps resolves the peak to ~1e-6 relative; the construction is exact
        # to ~1e-4 N (the tanh(4) < 1 tail, see smoothing.py).
        # At the peak |u| = 4 eps the viscous (|alpha| u) and Stribeck (2 |gamma| u) terms of the
        # slip law add O(eps): 0.030 N at eps = 1e-2 (measured), so allow 1.5 x 4 eps x 0.9 + 1e-3.
        assert abs(float(jnp.max(-fr)) - 100.0) < 1.5 * 4 * eps * 0.9 + 1e-3
        assert float(u[jnp.argmax(-fr)]) == pytest.approx(STATIC_WIDTH * eps, rel=0.02)
        naive = jnp.tanh(u / eps) * (25.0 + 0.3 * jnp.exp(-2 * jnp.abs(u)))
        assert float(jnp.max(naive)) < 25.31


def test_straggler_compaction_matches_one_batch(belt, monkeypatch):
    """The diffrax event path (method="diffrax"): big batches run a few segments together, then
    only the trajectories still running, in smaller batches. Every trajectory is integrated on its own either way, so the phases agree
    with one uncompacted batch to the event tolerance (1e-11 rtol; bound 1e-9 rad; the batch
    shapes differ, so XLA may round differently)."""
    from jaxphase._nonsmooth import events

    model, cyc = belt
    pts = np.random.default_rng(7).uniform([0.0, -3.0], [2.0, 3.0], (600, 2))
    a = jp.asymptotic_phase(model, cyc, pts, method="diffrax")
    monkeypatch.setattr(events, "_COMPACT_MIN", 10**9)  # one batch, run to the end
    b = jp.asymptotic_phase(model, cyc, pts, method="diffrax")
    np.testing.assert_array_equal(np.asarray(a.status), np.asarray(b.status))
    assert np.mean(np.asarray(a.status) == 0) > 0.99
    np.testing.assert_allclose(_wrap(np.asarray(a.phase) - np.asarray(b.phase)), 0.0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(a.t_land), np.asarray(b.t_land), rtol=0, atol=1e-9)


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_output_times_are_saved_in_windows_exactly_as_in_full(monkeypatch):
    # Each slip segment's solve saves only the output times it can hold (`_output_window`);
    # saving all of them (clipped into the segment, the earlier form) must give the very same
    # numbers: saving interpolates, it does not move the steps or the events.
    from jaxphase._nonsmooth import events

    model = jp.BeltFriction()
    rng = np.random.default_rng(1)
    y0 = jnp.asarray(rng.uniform([0.5, -0.5], [1.8, 0.6], (9, 2)))
    ts = jnp.asarray(np.sort(np.concatenate([rng.uniform(0, 4, 150), np.linspace(1, 1.2, 50)])))
    assert events._output_window(model, ts) < ts.shape[0]  # the case under test: a real window
    windowed = jp.hybrid_simulate(model, y0, 4.5, ts=ts)
    monkeypatch.setattr(events, "_output_window", lambda model, ts: None)
    full = jp.hybrid_simulate(model, y0, 4.5, ts=ts)
    assert np.all(np.asarray(full.status) == jp.HybridStatus.OK)
    assert np.isfinite(np.asarray(full.ys)).all()
    np.testing.assert_array_equal(np.asarray(windowed.ys), np.asarray(full.ys))
    np.testing.assert_array_equal(np.asarray(windowed.t), np.asarray(full.t))
    with pytest.raises(ValueError, match="sorted"):
        jp.hybrid_simulate(model, y0, 4.5, ts=ts[::-1])
