"""Forced oscillators: the soft impact oscillator in event mode, its periodic response, phase
relative to the forcing, and the reset of paper Fig. 3.

Independent references: scipy's solve_ivp (DOP853 with terminal events, restarted at each contact
switch, rtol = atol = 1e-13), central finite differences of the stroboscopic map, the closed-form
steady state and multipliers of the linear oscillator (no contact), and Liouville's formula
det(dP/dy) = exp(-2 zeta T) (the saltation matrix of a soft impact is the identity).
"""

import json

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jaxphase as jp
from jaxphase._forced.integrate import OK, TOO_MANY_CROSSINGS


def scipy_soft_impact(model, y0, t0, t1, rtol=1e-13, atol=1e-13, t_eval=None):
    """Event-driven reference: one solve_ivp per smooth piece, restarted at each crossing."""
    z, b, e, a, w = (
        float(model.zeta),
        float(model.beta),
        float(model.gap),
        float(model.amplitude),
        float(model.forcing_frequency),
    )

    def rhs(contact):
        def f(t, y):
            return [
                y[1],
                a * w * w * np.sin(w * t)
                - 2 * z * y[1]
                - y[0]
                - (b * (y[0] - e) if contact else 0.0),
            ]

        return f

    def event(t, y):
        return y[0] - e

    event.terminal = True
    t, y, contact, crossings, samples = t0, np.asarray(y0, float), y0[0] > e, [], {}
    while t < t1:
        # The direction excludes the crossing we restart from.
        event.direction = -1 if contact else 1
        sol = solve_ivp(
            rhs(contact),
            (t, t1),
            y,
            method="DOP853",
            rtol=rtol,
            atol=atol,
            events=event,
            dense_output=True,
        )
        t_end = sol.t_events[0][0] if sol.status == 1 else t1
        for s in t_eval or []:
            if t <= s <= t_end:
                samples[float(s)] = sol.sol(s)
        if sol.status == 1:
            t, y = sol.t_events[0][0], sol.y_events[0][0]
            contact = not contact
            crossings.append(t)
        else:
            t, y = t1, sol.y[:, -1]
    return y, np.array(crossings), samples


@pytest.fixture(scope="module")
def soft():
    model = jp.SoftImpactOscillator()
    return model, jp.find_periodic_orbit(model)


@pytest.fixture(scope="module")
def period2():
    model = jp.SoftImpactOscillator(amplitude=0.7)
    return model, jp.find_periodic_orbit(model)


def test_event_mode_matches_scipy(soft):
    model, _ = soft
    y0 = jnp.array([0.5, 0.3])
    y3, _, status = jp.stroboscopic_map(model, y0, periods=jnp.asarray(3))
    ref, crossings, _ = scipy_soft_impact(
        model, np.asarray(y0), 0.0, 3 * float(model.forcing_period)
    )
    assert int(status) == OK and len(crossings) == 4
    # Both integrate smooth pieces at 1e-12..1e-13 local tolerance over ~24 time units.
    np.testing.assert_allclose(np.asarray(y3), ref, atol=1e-9)


def test_orbit_closes_and_crossings_match_scipy(soft):
    model, orbit = soft
    T = float(orbit.period)
    ref, crossings, samples = scipy_soft_impact(
        model, np.asarray(orbit.fixed_point), 0.0, T, t_eval=list(np.linspace(0, T, 9)[1:-1])
    )
    assert orbit.multiple == 1 and int(orbit.status) == 0
    assert int(orbit.num_crossings) == 2 == len(crossings)  # one contact: entry and exit
    np.testing.assert_allclose(np.asarray(orbit.crossing_times[:2]), crossings, atol=1e-9)
    np.testing.assert_allclose(ref, np.asarray(orbit.fixed_point), atol=1e-9)
    # The sampled response (Hermite interpolant of event-driven samples) against scipy.
    cycle = orbit.cycle
    for t, y in samples.items():
        np.testing.assert_allclose(np.asarray(cycle.state(cycle.omega * t)), y, atol=1e-8)


def test_map_jacobian_against_finite_differences(soft):
    model, orbit = soft
    y0 = jnp.array([0.5, 0.3])
    _, J, _ = jp.stroboscopic_map(model, y0, periods=jnp.asarray(3))
    h = 1e-4
    fd = np.zeros((2, 2))
    for i in range(2):
        e = jnp.zeros(2).at[i].set(h)
        yp = jp.stroboscopic_map(model, y0 + e, periods=jnp.asarray(3))[0]
        ym = jp.stroboscopic_map(model, y0 - e, periods=jnp.asarray(3))[0]
        fd[:, i] = (np.asarray(yp) - np.asarray(ym)) / (2 * h)
    # Central differences: truncation ~h^2 |P'''| ~ 1e-8, but the map carries ~1e-10 of noise
    # from the restart states (Dopri8's dense output at each located contact), i.e. ~1e-6 in
    # the quotient at h = 1e-4 (measured: 2e-6; without contact the match is 3e-10).
    np.testing.assert_allclose(np.asarray(J), fd, atol=1e-5 * np.max(np.abs(fd)))
    # The orbit's multipliers against the eigenvalues of a finite-difference map Jacobian.
    yf = orbit.fixed_point
    fd = np.zeros((2, 2))
    for i in range(2):
        e = jnp.zeros(2).at[i].set(h)
        fd[:, i] = (
            np.asarray(jp.stroboscopic_map(model, yf + e, periods=jnp.asarray(1))[0])
            - np.asarray(jp.stroboscopic_map(model, yf - e, periods=jnp.asarray(1))[0])
        ) / (2 * h)
    ev = np.linalg.eigvals(fd)
    ev = ev[np.argsort(-np.abs(ev) - 1e-3 * np.angle(ev))]
    mine = np.asarray(orbit.map_multipliers)
    mine = mine[np.argsort(-np.abs(mine) - 1e-3 * np.angle(mine))]
    np.testing.assert_allclose(mine, ev, atol=1e-5)


@pytest.mark.parametrize("which", ["soft", "period2"])
def test_liouville_determinant(which, request):
    model, orbit = request.getfixturevalue(which)
    expected = np.exp(-2 * float(model.zeta) * float(orbit.period))
    # The variational equation is integrated at rtol 1e-12 over up to two forcing periods.
    np.testing.assert_allclose(np.prod(np.asarray(orbit.map_multipliers)).real, expected, rtol=1e-8)
    assert float(orbit.contraction) < 1


def test_non_impacting_response_is_the_linear_closed_form():
    model = jp.SoftImpactOscillator(gap=10.0)
    orbit = jp.find_periodic_orbit(model)
    z, a, w = 0.01, 1.0, 0.8
    amp = a * w * w / np.hypot(1 - w * w, 2 * z * w)
    lag = np.arctan2(2 * z * w, 1 - w * w)
    # x(t) = amp sin(w t - lag): the state at t = 0.
    np.testing.assert_allclose(
        np.asarray(orbit.fixed_point), [-amp * np.sin(lag), amp * w * np.cos(lag)], atol=1e-9
    )
    T = 2 * np.pi / w
    lam = np.exp((-z + 1j * np.sqrt(1 - z * z)) * T)
    got = np.sort_complex(np.asarray(orbit.map_multipliers))
    np.testing.assert_allclose(got, np.sort_complex(np.array([lam, np.conj(lam)])), atol=1e-9)
    assert int(orbit.num_crossings) == 0


def test_find_limit_cycle_dispatch(soft):
    model, orbit = soft
    cycle = jp.find_limit_cycle(model)
    assert isinstance(cycle, jp.LimitCycle) and int(cycle.status) == 0
    np.testing.assert_allclose(float(cycle.period), float(model.forcing_period), rtol=1e-14)
    np.testing.assert_allclose(np.asarray(cycle.y0), np.asarray(orbit.fixed_point), atol=1e-12)
    mults = np.asarray(cycle.floquet_multipliers)
    assert mults.shape == (3,) and mults[0] == 1.0  # trivial multiplier of the forcing phase
    assert np.all(np.asarray(cycle.Z) == 0.0)
    # velocities are the non-autonomous field at the sample times.
    t = np.asarray(cycle.theta) / float(cycle.omega)
    f = np.array(
        [
            np.asarray(model.vector_field(tt, yy))
            for tt, yy in zip(t[::512], np.asarray(cycle.states)[::512])
        ]
    )
    np.testing.assert_allclose(np.asarray(cycle.velocities)[::512], f, atol=1e-14)


def test_asymptotic_phase_relative_to_forcing(soft, period2):
    model, orbit = soft
    cycle = orbit.cycle
    y0s = jnp.array([[0.0, 0.0], [0.5, -1.0], [np.nan, 0.0], [-1.0, 1.0], [1e4, 0.0]])
    res = jp.asymptotic_phase(model, cycle, y0s)
    status = np.asarray(res.status)
    # Per-point statuses in one batch: a NaN row and a start beyond the escape radius
    # (1e3 times the response's size) do not disturb the others.
    bad, far = int(jp.PhaseStatus.INVALID_INPUT), int(jp.PhaseStatus.DIVERGED)
    assert status.tolist() == [0, 0, bad, 0, far]
    # Period-1 response: every state of the basin ends in phase with the forcing.
    np.testing.assert_array_equal(np.asarray(res.phase)[[0, 1, 3]], 0.0)
    # Period 2: the response shifted by one forcing period has phase pi.
    model2, orbit2 = period2
    c2 = orbit2.cycle
    assert orbit2.multiple == 2
    y2 = jnp.stack([c2.y0, c2.state(np.pi), c2.state(np.pi) + 0.05, c2.y0 + 0.05])
    res2 = jp.asymptotic_phase(model2, c2, y2)
    assert np.asarray(res2.status).tolist() == [0, 0, 0, 0]
    np.testing.assert_allclose(np.asarray(res2.phase), [0.0, np.pi, np.pi, 0.0], atol=1e-15)


def test_asymptotic_phase_forced_options_and_deprecated_alias(soft):
    """``t0``, ``capture_radius`` and ``max_crossings`` are the verb's options for forced
    models; the deprecated `forced_asymptotic_phase` warns and gives the verb's result."""
    model, orbit = soft
    cycle = orbit.cycle
    # t0 is the time of the cycle's phase zero: one forcing period later the response is back
    # at cycle.y0, so these states are on it (and near it) at t0 = T_f ...
    t0 = float(model.forcing_period)
    y0s = jnp.stack([cycle.y0, cycle.y0 + 0.05])
    new = jp.asymptotic_phase(model, cycle, y0s, t0=t0, capture_radius=0.02)
    assert np.asarray(new.status).tolist() == [0, 0]
    np.testing.assert_array_equal(np.asarray(new.phase), 0.0)
    # ... while half a period off, the reference runs half a forcing period out of step with
    # the response the trajectories lock to: never captured (so the option reached the kernel)
    off = jp.asymptotic_phase(model, cycle, y0s[:1], t0=0.5 * t0, capture_radius=0.02)
    assert np.asarray(off.status).tolist() == [int(jp.PhaseStatus.MAX_TIME)]
    with pytest.warns(DeprecationWarning, match="asymptotic_phase"):
        old = jp.forced_asymptotic_phase(model, cycle, y0s, t0=t0, capture_radius=0.02)
    for name in ("phase", "status", "error", "time", "distance"):
        np.testing.assert_array_equal(getattr(old, name), getattr(new, name), err_msg=name)
    # the other kinds do not take them
    with pytest.raises(TypeError, match="t0"):
        jp.asymptotic_phase(jp.VanDerPol(), None, y0s, t0=t0)


def test_reset_response_paper_fig3(soft):
    model, orbit = soft
    resp = jp.reset_response(model, orbit, t_reset=5.0, factor=0.9, num_cycles=80)
    assert int(resp.status) == OK
    x5 = float(orbit.cycle.state(orbit.cycle.omega * 5.0)[0])
    # The reset moves only x, by 10 %.
    np.testing.assert_allclose(float(resp.deviation[0]), 0.1 * abs(x5), rtol=1e-12)
    # The deviation vectors e_k at the stroboscopic times follow e_{k+1} = M e_k once small: a
    # least-squares fit of M over cycles 50..100 (|e| < 1e-4, so second-order terms are ~1e-4
    # relative) has the orbit's multipliers.
    e = np.asarray(resp.ys - resp.ys_ref)[::64]
    fit = e[51:81].T @ np.linalg.pinv(e[50:80].T)
    got = np.sort_complex(np.linalg.eigvals(fit))
    np.testing.assert_allclose(got, np.sort_complex(np.asarray(orbit.map_multipliers)), atol=1e-3)
    # For a complex pair the contraction is exactly exp(-zeta T_f) (Liouville).
    rate = -float(model.zeta) * float(model.forcing_period)
    np.testing.assert_allclose(float(resp.contraction), np.exp(rate), rtol=1e-8)
    n10 = resp.cycles_to_recover(0.1)
    assert n10 is not None and n10 < resp.cycles_to_recover(0.01)
    assert abs(float(resp.phase_lag[-1])) < 1e-2 * abs(float(resp.phase_lag[1]))


def test_bad_input(soft):
    model, orbit = soft
    for kw, name in [
        ({"zeta": -0.1}, "zeta"),
        ({"zeta": 0.0}, "zeta"),
        ({"beta": -1.0}, "beta"),
        ({"amplitude": -1.0}, "amplitude"),
        ({"forcing_frequency": 0.0}, "forcing_frequency"),
        ({"gap": np.nan}, "gap"),
    ]:
        with pytest.raises(ValueError, match=name):
            jp.SoftImpactOscillator(**kw)
    with pytest.raises(ValueError, match="y0"):
        jp.find_periodic_orbit(model, jnp.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="y0"):
        jp.find_periodic_orbit(model, jnp.zeros(3))
    with pytest.raises(ValueError, match="forced oscillator"):
        jp.find_periodic_orbit(jp.VanDerPol())
    with pytest.raises(ValueError, match="multiple of the forcing period"):
        jp.asymptotic_phase(
            jp.SoftImpactOscillator(forcing_frequency=0.7), orbit.cycle, jnp.zeros((1, 2))
        )
    # Too many switchings: a per-solve status, not a crash (64 allowed, ~80 in 40 periods).
    _, _, status = jp.stroboscopic_map(model, orbit.fixed_point, periods=jnp.asarray(40))
    assert int(status) == TOO_MANY_CROSSINGS


def test_cli_cycle(soft, capsys):
    from jaxphase.cli import main

    model, orbit = soft
    assert main(["cycle", "--model", "soft-impact", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(out["period"], float(model.forcing_period), rtol=1e-14)
    assert len(out["floquet_multipliers"]) == 3
    assert out["period_multiple"] == 1 and out["switchings_per_period"] == 2
    assert main(["cycle", "--model", "soft-impact", "--param", "zeta=-1"]) == 2
    assert "zeta" in capsys.readouterr().err


@pytest.mark.slow
def test_orbit_converges_with_tolerance():
    """The fixed point converges as rtol = atol -> 0 (each ~100x tighter than the last)."""
    model = jp.SoftImpactOscillator()
    pts = [
        np.asarray(jp.find_periodic_orbit(model, rtol=tol, atol=tol, num_points=256).fixed_point)
        for tol in (1e-8, 1e-10, 1e-12)
    ]
    e1, e2 = np.linalg.norm(pts[0] - pts[2]), np.linalg.norm(pts[1] - pts[2])
    assert e2 < e1 and e2 < 1e-8
