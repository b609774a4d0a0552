"""The per-point landing kernel of `asymptotic_phase` for the belt in event mode
(jaxphase/_nonsmooth/landing.py).

Independent references: the diffrax event path (``method="diffrax"``: diffrax Dopri8 solves with
a diffrax ``Event`` root-found by Newton on dense output), a scipy DOP853 event loop at tighter
tolerance (below), and the kernel itself at a much tighter tolerance (convergence in rtol).
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jaxphase as jp
from jaxphase._nonsmooth import landing

TWO_PI = 2 * np.pi
S = jp.PhaseStatus  # the belt's phases (the landing kernel's codes) are PhaseStatus codes


def _wrap(a):
    return (np.asarray(a) + np.pi) % TWO_PI - np.pi


def _scipy_landing(y0, k=1000.0, m=1.0, v=0.1, mu=100.0, a=-0.3, b=-25.0, g=-0.3, tol=1e-13):
    """``(t_land, x_land)`` by an event-driven DOP853 loop (slip arcs until the first landing)."""
    x, xd, t = float(y0[0]), float(y0[1]), 0.0
    u = xd - v
    if u == 0 and abs(k * (1 - x)) < mu:
        return 0.0, x
    side = np.sign(u) if u != 0 else (1.0 if k * (1 - x) >= 0 else -1.0)
    while True:

        def f(tt, y, s=side):
            uu = y[1] - v
            return [y[1], (k * (1 - y[0]) + s * (g * np.exp(-2 * s * uu) + b) - a * uu) / m]

        def ev(tt, y, s=side):
            return s * (y[1] - v)

        ev.terminal, ev.direction = True, -1
        sol = solve_ivp(
            f, (0.0, 200.0), [x, xd], method="DOP853", rtol=tol, atol=tol, events=ev,
            first_step=1e-6,
        )  # fmt: skip
        t += sol.t_events[0][0]
        x, xd = sol.y_events[0][0][0], v
        if abs(k * (1 - x)) < mu:
            return t, x
        side = -side


def _phase_from_landing(cyc, t_land, x_land, v=0.1):
    th = float(cyc.theta_land) + float(cyc.omega) * ((x_land - float(cyc.x_land)) / v - t_land)
    return th % TWO_PI


@pytest.fixture(scope="module")
def belt():
    model = jp.BeltFriction()
    return model, jp.find_limit_cycle(model, num_points=5000)


def _x_eq(model):
    """The unstable slip equilibrium (xd = 0, side -1): k (1 - x) = friction at u = -v."""
    v = float(model.v)
    fric = -(float(model.gamma) * np.exp(-2 * v) + float(model.beta)) + float(model.alpha) * v
    return 1.0 + fric / float(model.k)


def _hard_cases(model):
    x_eq, x_rel = _x_eq(model), float(model.x_release)
    return np.array(
        [
            [x_eq + 1e-3, 0.0],  # spirals out of the unstable equilibrium
            [x_eq + 1e-6, 0.0],
            [1.2, 0.1],  # on the surface, |spring| >= mu: crosses at once (side -1)
            [x_rel, 0.1],  # the release point: |spring| = mu exactly, slips
            [0.8, 0.1],  # on the surface, spring >= mu: side +1
            [1.05, 0.1 - 1e-14],  # just off the surface inside the stick band: lands at once
            [0.95, 0.1 + 1e-12],
            [1.0, 0.1 + 1e-9],
            [1.3, -2.0],
            [0.0, 3.0],
            [2.0, -3.0],
            [-1.5, 0.0],  # far, inside the large unstable oscillation (amplitude 2.5 < 3.4)
        ]
    )


@pytest.fixture(scope="module")
def grid_and_hard(belt):
    model, cyc = belt
    xs, ys = np.linspace(0.0, 2.0, 9), np.linspace(-3.0, 3.0, 9)
    X, Y = np.meshgrid(xs, ys)
    pts = np.concatenate(
        [
            np.stack([X, Y], -1).reshape(-1, 2),
            _hard_cases(model),
            [[np.nan, 0.0], [1.0, np.inf], [1.0, 0.1], [1.0, 300.0], [5.0, 0.0]],
        ]
    )
    new = jp.asymptotic_phase(model, cyc, pts)
    old = jp.asymptotic_phase(model, cyc, pts, method="diffrax")
    return pts, new, old


def test_kernel_matches_diffrax_path(grid_and_hard):
    """Same statuses and phases within 1e-9 rad (both at rtol = atol = 1e-11: each event time is
    located to ~1e-11, and the 200 x 200 map measured 2e-9 at most between the two), except
    the ill-conditioned state 1e-6 from the unstable equilibrium (see the next test; measured
    1.1e-8 apart), which gets 1e-7."""
    pts, new, old = grid_and_hard
    np.testing.assert_array_equal(np.asarray(new.status), np.asarray(old.status))
    ok = np.asarray(new.status) == 0
    assert ok.sum() >= pts.shape[0] - 5
    d = np.abs(_wrap(np.asarray(new.phase) - np.asarray(old.phase)))
    tol = np.full(pts.shape[0], 1e-9)
    tol[pts.shape[0] - 5 - _hard_cases(jp.BeltFriction()).shape[0] + 1] = 1e-7
    assert np.all(d[ok] < tol[ok]), (d[ok].max(), pts[ok][np.argmax(d[ok] / tol[ok])])
    assert np.all(np.isnan(np.asarray(new.phase)[~ok]))
    assert (
        list(np.asarray(new.status)[-5:])
        == [S.INVALID_INPUT, S.INVALID_INPUT, S.CONVERGED] + [S.DIVERGED] * 2
    )
    # A state that starts stuck lands where it is, at t = 0.
    assert float(new.t_land[-3]) == 0.0 and float(new.x_land[-3]) == 1.0


def test_hard_cases_match_scipy(belt, grid_and_hard):
    """Landing time/position and phase of the hard cases against scipy DOP853 at 1e-13 (the
    kernel at 1e-11: event times to ~1e-11; phase within 1e-9 rad). The last case, (-1.5, 0),
    slips for 8.9 time units near the unstable large oscillation, which amplifies integration
    errors: the kernel and the diffrax path at 1e-11 are both 9e-9 rad from scipy, the kernel
    at 1e-13 4e-10 (measured); it gets 2e-8. The state 1e-6 from the unstable equilibrium slips
    for 20 time units and its phase is ill-conditioned (errors grow by ~1/distance): both paths
    are 3.3e-7 rad from scipy, the kernel at 1e-13 3e-9; it gets 1e-6."""
    model, cyc = belt
    pts, new, _ = grid_and_hard
    n_hard = _hard_cases(model).shape[0]
    i0 = pts.shape[0] - 5 - n_hard
    for i in range(i0, i0 + n_hard):
        assert int(new.status[i]) == S.CONVERGED, (pts[i], int(new.status[i]))
        t_land, x_land = _scipy_landing(pts[i])
        tol = {i0 + 1: 1e-6, i0 + n_hard - 1: 2e-8}.get(i, 1e-9)
        assert abs(float(new.t_land[i]) - t_land) < tol, (pts[i], float(new.t_land[i]), t_land)
        assert abs(float(new.x_land[i]) - x_land) < tol, (pts[i], float(new.x_land[i]), x_land)
        d = _wrap(float(new.phase[i]) - _phase_from_landing(cyc, t_land, x_land))
        assert abs(d) < tol, (pts[i], d)


def test_convergence_in_rtol(belt):
    """The phase error against the kernel at rtol = atol = 1e-13 falls with the tolerance and is
    below 1e-9 rad at the default 1e-11 (measured ~1e-10)."""
    model, cyc = belt
    pts = np.random.default_rng(3).uniform([0.0, -3.0], [2.0, 3.0], (48, 2))
    ref = jp.asymptotic_phase(model, cyc, pts, phase_tol=1e-11)
    assert np.all(np.asarray(ref.status) == 0)
    errs = []
    for tol in (1e-7, 1e-9, 1e-11):
        res = jp.asymptotic_phase(model, cyc, pts, rtol=tol, atol=tol, phase_tol=100 * tol)
        assert np.all(np.asarray(res.status) == 0)
        errs.append(np.max(np.abs(_wrap(np.asarray(res.phase) - np.asarray(ref.phase)))))
    assert errs[0] > errs[1] > errs[2], errs
    assert errs[2] < 1e-9, errs
    # Dopri8's local error ~ tol: two decades of tolerance buy at least one of phase.
    assert errs[1] < 0.1 * errs[0] and errs[2] < 0.1 * errs[1], errs


def test_status_cases(belt):
    """Each status from its own cause, the same as the diffrax path where the settings
    mean the same; never CONVERGED with non-finite arithmetic."""
    model, cyc = belt
    y = np.array([[0.0, 3.0], [2.0, -3.0], [1.3, -2.0]])  # each crosses before it lands
    for kw, want in (
        (dict(t_max=0.02), S.MAX_TIME),
        (dict(max_segments=1), S.MAX_SEGMENTS),
        (dict(escape_amplitude=0.01), S.DIVERGED),
    ):
        new = jp.asymptotic_phase(model, cyc, y, **kw)
        old = jp.asymptotic_phase(model, cyc, y, method="diffrax", **kw)
        assert np.all(np.asarray(new.status) == want), (kw, new.status)
        np.testing.assert_array_equal(np.asarray(new.status), np.asarray(old.status))
        assert np.all(np.isnan(np.asarray(new.phase)))
    # max_steps counts trials per slip arc here (per chunk of an arc in the diffrax path).
    assert np.all(
        np.asarray(jp.asymptotic_phase(model, cyc, y, max_steps=3).status) == S.SOLVER_FAILED
    )
    # The spring force overflows: the field is inf, every trial fails, the step underflows.
    res = jp.asymptotic_phase(model, cyc, np.array([[1e306, 0.0], [1.0, 1.0]]))
    assert list(np.asarray(res.status)) == [S.SOLVER_FAILED, S.CONVERGED]
    assert np.isnan(float(res.phase[0]))


def test_bad_settings(belt):
    model, cyc = belt
    y = np.array([[1.0, 1.0]])
    for kw, word in (
        (dict(rtol=0.0), "rtol"),
        (dict(atol=np.nan), "atol"),
        (dict(t_max=-1.0), "t_max"),
        (dict(max_segments=0), "max_segments"),
        (dict(max_steps=1.5), "max_steps"),
        (dict(method="scipy"), "method"),
    ):
        with pytest.raises(ValueError, match=word):
            jp.asymptotic_phase(model, cyc, y, **kw)
    with pytest.raises(ValueError, match="shape"):
        jp.asymptotic_phase(model, cyc, np.zeros(3))


def test_queue_refill_equals_plain_batch(belt):
    """Above 1024 points the lanes are refilled from a queue; a point's result does not depend on
    its lane or batch: the same points in batches of 1000 (no queue) give identical results."""
    model, cyc = belt
    pts = np.random.default_rng(5).uniform([0.0, -3.0], [2.0, 3.0], (3000, 2))
    pts[17] = np.nan
    assert landing._lane_count(4096) == 1024 and landing._lane_count(1024) == 1024
    big = jp.asymptotic_phase(model, cyc, pts)
    parts = [jp.asymptotic_phase(model, cyc, pts[a : a + 1000]) for a in (0, 1000, 2000)]
    for name in ("status", "phase", "t_land", "x_land"):
        b = np.asarray(getattr(big, name))
        p = np.concatenate([np.asarray(getattr(r, name)) for r in parts])
        np.testing.assert_array_equal(b, p, err_msg=name)
    assert int(big.status[17]) == S.INVALID_INPUT
    assert np.mean(np.asarray(big.status) == 0) > 0.99


@pytest.mark.slow
def test_200x200_map_matches_diffrax_path_and_scipy(belt):
    """The benchmark's map: statuses equal to the diffrax path's but for points the diffrax path
    fails on (checked against scipy), phases within 3e-9 rad (the diffrax path's own results move
    by ~2e-9 between batch layouts: its compaction), and 40 random points within 1e-9 rad of
    scipy at 1e-13."""
    model, cyc = belt
    xs, ys = np.linspace(0.0, 2.0, 200), np.linspace(-3.0, 3.0, 200)
    new = jp.isochron_map(model, cyc, grid=(xs, ys), progress=False)
    old = jp.isochron_map(model, cyc, grid=(xs, ys), progress=False, method="diffrax")
    sn, so = np.asarray(new.status), np.asarray(old.status)
    both = (sn == 0) & (so == 0)
    d = np.abs(_wrap(np.asarray(new.phase)[both] - np.asarray(old.phase)[both]))
    assert d.max() < 3e-9, d.max()
    X, Y = np.meshgrid(xs, ys)
    for i, j in zip(*np.nonzero(sn != so)):
        assert so[i, j] == jp.PhaseStatus.SOLVER_FAILED and sn[i, j] == 0
        t_land, x_land = _scipy_landing((X[i, j], Y[i, j]))
        ref = _phase_from_landing(cyc, t_land, x_land)
        assert abs(_wrap(float(new.phase[i, j]) - ref)) < 1e-9
    assert np.sum(sn != so) <= 4
    rng = np.random.default_rng(0)
    for i, j in zip(rng.integers(0, 200, 40), rng.integers(0, 200, 40)):
        ref = _phase_from_landing(cyc, *_scipy_landing((X[i, j], Y[i, j])))
        assert abs(_wrap(float(new.phase[i, j]) - ref)) < 1e-9, (X[i, j], Y[i, j])


def test_kernel_has_no_host_callback():
    """The kernel can be stored in the persistent compilation cache (no host callbacks; see
    tests/test_hostchecks.py for the detector's negative controls)."""
    import re

    import jax.numpy as jnp

    model = jp.BeltFriction()
    settings = tuple(jnp.asarray(v) for v in (10.0, 1e-11, 1e-11, 100, 10, 10.0))
    pts = jnp.zeros((64, 2))
    text = landing._run.lower(model, pts, settings, jnp.asarray(0.0), None).as_text()
    assert re.findall(r"custom_call @(\w*callback\w*)", text) == []
