"""XPPAUT's large networks through find_limit_cycle in bounded time, with honest statuses
(issue 25, item 4: lecdiff200.ode, kuramot100*.ode, itoy.ode ran past the corpus benchmark's
240 s limit).

What made them slow, and what is tested here in its place (not wall time):

- lecdiff200.ode (a 400-state Morris-Lecar cable that goes to rest): the first guess sees no
  oscillation in 10-20 s, and the shooting then ran for minutes (401 tangents through Dopri8, a
  400 x 400 variational matrix) to the same NO_OSCILLATION. Now no shooting is compiled or run
  where the guess saw no oscillation (its status could only be NO_OSCILLATION).
- kuramot100*.ode (100 phase oscillators locked into one rotation: unbounded, no cycle in
  R^100): no crossing of the phase condition, so the guess doubled its window 9 times (2^9 x
  the hint, 10^4 sines per evaluation). Now a window with no crossing and a constant velocity
  (a straight-line drift) ends the guess: NO_OSCILLATION.
- itoy.ode (4 states, a chaotic orbit; XPPAUT "not periodic yet", scipy irregular): the field's
  1054 traced operations (gathers of small arrays) made each kernel's XLA compile long, and the
  stiff fallback's guess ran Kvaerno5 to 200 000 steps to find the model not stiff. Now 538
  operations (the same values: checked against the element-by-element translation), and the
  fallback's guess stops one step after the explicit guess's count (the same decision).

Truths: the element-by-element (scalar) translation of the same file, scipy at rtol 1e-10.
"""

from __future__ import annotations

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp
import jaxphase._cycle.find as find

jax.config.update("jax_enable_x64", True)


# -- the translation: fast gathers give the element-by-element values -------------------------

_FIXED_ARRAYS = (
    "num q1=0,q2=2.1,q3=4.2\n"
    "par a=0.3\n"
    "u[1..3]=cos(t1+a+q[j])\n"
    "s[1..3]=sin(t2-q[j])\n"
    "d[1..3]=(u1-s[j])^2+(t1-u[j])^2+1\n"
    "f[1..3]=(u[j]-s[j])/d[j]^1.5\n"
    "g=f1+f2+f3-d3\n"
    "t1'=t1p\nt1p'=-0.1*t1p+g+s1\n"
    "t2'=t2p\nt2p'=-0.1*t2p-g+u[2]*s[3]\n"
    "done\n"
)


@pytest.mark.parametrize(
    "source",
    [
        "text:fixed-arrays",
        "itoy.ode",
        "lecdiff200.ode",
        "kuramot100.ode",
        "kuramot100m.ode",
        "kuramot100w.ode",
    ],
)
def test_vectorized_field_matches_scalar_translation(source, xpplab_example):
    """The vectorized field (array templates, fast gathers) against the element-by-element
    evaluation of the same file (the scalar path: every name its own scalar, XPPAUT's text
    expansion), at random states, to 1e-14 relative (absolute 1e-14 where terms ~1 cancel)."""
    if source.startswith("text:"):
        m = jp.load_ode(_FIXED_ARRAYS)
    else:
        m = jp.load_ode(xpplab_example(source))
    rng = np.random.default_rng(7)
    f_vec = jax.jit(lambda y: m.vector_field(0.0, y))
    f_sca = jax.jit(lambda y: m.vector_field(0.0, y[:, None])[:, 0])
    for k in range(3):
        y = np.asarray(m.default_y0) + rng.standard_normal(m.n) * (0.3 if k else 1e-3)
        a, b = np.asarray(f_vec(jnp.asarray(y))), np.asarray(f_sca(jnp.asarray(y)))
        assert np.all(np.isfinite(a))
        # Round-off: the components are sums of O(1) terms that cancel (itoy's forces: 4e-5
        # from terms ~1), so the absolute error is ~1e-16 of the terms, not of the sum.
        np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-14 * max(1.0, np.max(np.abs(b))))


def test_fixed_array_field_is_small():
    """The fixed arrays gather without a pool: the 4-state field above traces to fewer
    operations than with one (a concatenate, index arithmetic and a gather per [j] read)."""
    m = jp.load_ode(_FIXED_ARRAYS)
    eqns = jax.make_jaxpr(lambda y: m.vector_field(0.0, y))(m.default_y0).jaxpr.eqns
    prims = [e.primitive.name for e in eqns]
    assert prims.count("gather") == 0 and prims.count("concatenate") <= 1, prims


# -- no shooting where the guess saw no oscillation --------------------------------------------


def test_failed_cycle_shapes_match_the_shooting():
    """The status-only result's skeleton (built without tracing the shooting) is the
    shooting's own."""
    from jaxphase._cycle.problem import ShootingOptions
    from jaxphase._cycle.shooting import _cycle_shapes, _shoot_jit

    m = jp.VanDerPol(mu=1.0)
    opts = ShootingOptions(jp.MaximumOf(0), None, dfx.Dopri8(), 1e-10, 1e-10, 64, 1000, 1e-10)
    z0, osc, code = jnp.zeros(3), jnp.asarray(True), jnp.asarray(0)
    traced = eqx.filter_eval_shape(_shoot_jit, m, z0, osc, opts, code)
    built = _cycle_shapes(2, 64)
    assert jax.tree_util.tree_structure(traced) == jax.tree_util.tree_structure(built)
    same = lambda a, b: a.shape == b.shape and a.dtype == b.dtype
    assert all(jax.tree_util.tree_leaves(jax.tree_util.tree_map(same, traced, built)))


def _damped(t, y, p):
    x, v = y
    return jnp.stack([v, -x - p["c"] * v])


def test_rest_is_no_oscillation_without_shooting(shooting_solvers):
    """A user's damped oscillator (every trajectory spirals into the origin): NO_OSCILLATION,
    every number NaN, and the shooting is never run."""
    calls = shooting_solvers()
    model = jp.ODEOscillator(_damped, {"c": 0.5}, y0=[1.0, 0.0], period_hint=6.0)
    cycle = jp.find_limit_cycle(model, throw=False)
    assert int(cycle.status) == jp.CycleStatus.NO_OSCILLATION
    assert np.isnan(float(cycle.period)) and np.all(np.isnan(np.asarray(cycle.states)))
    assert calls == []
    with pytest.raises(RuntimeError, match="oscillat"):
        jp.find_limit_cycle(model)


@pytest.mark.slow  # the shooting kernel compiled (~20-30 s)
def test_shooting_kernel_skips_newton_where_not_oscillating():
    """Inside the kernel (as cycle_sweep runs it) a guess that saw no oscillation gives
    NO_OSCILLATION, as `_verified_status` ranks it, with every number NaN."""
    from jaxphase._cycle.problem import ShootingOptions
    from jaxphase._cycle.shooting import _shoot_jit

    m = jp.VanDerPol(mu=1.0)
    opts = ShootingOptions(jp.MaximumOf(0), None, dfx.Dopri8(), 1e-10, 1e-10, 64, 100_000, 1e-10)
    z0 = jnp.array([2.0, 0.0, 6.66])
    for osc, want in ((False, jp.CycleStatus.NO_OSCILLATION), (True, jp.CycleStatus.SUCCESS)):
        c = _shoot_jit(m, z0, jnp.asarray(osc), opts, jnp.asarray(0))
        assert int(c.status) == want
        assert np.isnan(float(c.period)) == (not osc)
    assert abs(float(c.period) - 6.663286859323130) < 1e-8


# -- a uniform drift ends the guess ------------------------------------------------------------


def _locked_pair(t, y, p):
    # Two Kuramoto phases, frequencies 1 and 1.2, coupling 0.5: locked (|dw| < 2 k), the pair
    # rotates at 1.1 with a constant phase difference; and a decaying third state.
    x1, x2, z = y
    return jnp.stack([1.0 + p["k"] * jnp.sin(x2 - x1), 1.2 + p["k"] * jnp.sin(x1 - x2), -z])


def test_locked_rotation_is_no_oscillation_without_shooting(shooting_solvers):
    """Phases locked into a rotation are unbounded in R^n (no cycle there; a cycle on the torus
    is a phase model's, `@ fold`): NO_OSCILLATION, after one window past the transient, not
    after 2^9 window doublings. Truth: the closed form, x1 = x2 - asin(0.2) at rate 1.1."""
    from jaxphase._cycle.guess import _guess_jit

    calls = shooting_solvers()
    model = jp.ODEOscillator(_locked_pair, {"k": 0.5}, y0=[0.0, 0.0, 1.0], period_hint=5.0)
    cycle = jp.find_limit_cycle(model, throw=False)
    assert int(cycle.status) == jp.CycleStatus.NO_OSCILLATION and calls == []
    y, T, osc, code, steps = _guess_jit(
        model,
        model.default_y0,
        None,
        jp.MaximumOf(0),
        None,
        dfx.Dopri8(),
        200_000,
        20.0,
    )
    assert not bool(osc) and int(code) == 0
    # The transient (100) and one window (20) of a rotation at 1.1 rad per unit: the end state
    # is near t = 120 (the doublings would have run to 120 + 20 * (2^10 - 2) ~ 2e4).
    assert float(y[0]) < 1.1 * 200
    np.testing.assert_allclose(float(y[1] - y[0]), np.arcsin(0.2), atol=1e-8)


# -- the corpus files ------------------------------------------------------------------------


def _scipy(model, t_span, y0, t_eval, method="DOP853"):
    from scipy.integrate import solve_ivp

    f = jax.jit(lambda y: model.vector_field(0.0, y))
    s = solve_ivp(
        lambda t, y: np.asarray(f(y)),
        t_span,
        np.asarray(y0),
        method=method,
        rtol=1e-10,
        atol=1e-10,
        t_eval=t_eval,
    )
    assert s.status == 0, s.message
    return s.y.T


@pytest.mark.slow  # ~20-30 s cold (the 400-state guess compiled; scipy's reference ~10 s)
def test_lecdiff200_no_oscillation_without_shooting(shooting_solvers, xpplab_example):
    """XPPAUT's 200-cell Morris-Lecar cable goes to rest (XPPAUT: no oscillation found; scipy
    below: the state at t = 400 and t = 500 agree to 1e-8). NO_OSCILLATION from the guess, no
    shooting run."""
    model = jp.load_ode(xpplab_example("lecdiff200.ode"))
    assert model.n == 400
    calls = shooting_solvers()
    cycle = jp.find_limit_cycle(model, throw=False)
    assert int(cycle.status) == jp.CycleStatus.NO_OSCILLATION and calls == []
    assert np.isnan(float(cycle.period))
    ys = _scipy(model, (0.0, 500.0), model.default_y0, [400.0, 500.0], method="LSODA")
    assert np.max(np.abs(ys[1] - ys[0])) <= 1e-8


@pytest.mark.slow  # ~30 s cold
def test_kuramot100_locked_rotation_is_no_oscillation(shooting_solvers, xpplab_example):
    """XPPAUT's 100 Kuramoto phases (linear frequency gradient, coupling 1) lock into one
    rotation: unbounded in R^100, no periodic orbit there. NO_OSCILLATION from the guess, no
    shooting. Truth (scipy DOP853, rtol 1e-10): after the transient every phase advances at one
    rate (to 1e-6 over 200 time units), x0 grows monotonically by ~90 rad per 200 time units
    (no return: no cycle), and the phase differences stay put (to 1e-5 over 400 time units;
    the locking still converges slowly there, at ~7e-6 relative in the velocities)."""
    model = jp.load_ode(xpplab_example("kuramot100.ode"))
    calls = shooting_solvers()
    cycle = jp.find_limit_cycle(model, throw=False)
    assert int(cycle.status) == jp.CycleStatus.NO_OSCILLATION and calls == []
    ts = np.linspace(2000.0, 2400.0, 401)
    ys = _scipy(model, (0.0, 2400.0), model.default_y0, ts)
    assert np.all(np.diff(ys[:, 0]) > 0.4)  # monotone, ~0.466 per time unit
    rates = (ys[[200, 400]] - ys[[0, 200]]) / 200.0
    assert np.ptp(rates) <= 1e-6 * np.mean(rates) and np.mean(rates) > 0.1
    np.testing.assert_allclose(ys[-1] - ys[-1, 0], ys[0] - ys[0, 0], atol=1e-5)


@pytest.mark.slow  # ~2-3 min cold (Dopri8 guess and shooting, Kvaerno5's guess, scipy)
def test_itoy_irregular_is_not_success(shooting_solvers, xpplab_example):
    """XPPAUT's itoy.ode (two rotors with 36 pairwise forces; XPPAUT: "not periodic yet"):
    scipy (LSODA, rtol 1e-10) sees crossing intervals of t1 that do not repeat, so there is no
    cycle near the guess; find_limit_cycle says NEWTON_FAILED, and the stiff shooting is not
    run (Kvaerno5's guess needs more steps than Dopri8's)."""
    model = jp.load_ode(xpplab_example("itoy.ode"))
    calls = shooting_solvers()
    cycle = jp.find_limit_cycle(model, throw=False)
    assert int(cycle.status) == jp.CycleStatus.NEWTON_FAILED, jp.CycleStatus(int(cycle.status))
    assert calls == ["Dopri8"], calls
    ts = np.linspace(100.0, 600.0, 200_001)
    x = _scipy(model, (0.0, 600.0), model.default_y0, ts, method="LSODA")[:, 0]
    mid = 0.5 * (x.min() + x.max())
    up = np.flatnonzero((x[:-1] < mid) & (x[1:] >= mid))
    d = np.diff(ts[up])
    assert len(d) >= 10 and np.ptp(d[-10:]) > 1e-3 * np.mean(d[-10:])


@pytest.mark.slow  # two Kvaerno5 guess kernels compiled (~30 s)
def test_capped_stiff_guess_is_the_same_guess():
    """The stiff fallback's guess runs with max_steps one past the explicit guess's count: a
    guess that stays within it is bit for bit the full one (max_steps only stops a solve), and
    one that needs more per solve says MAX_STEPS (then "not stiff", as its total would)."""
    from jaxphase._cycle.guess import _guess_jit

    model = jp.VanDerPol(mu=30.0)
    run = lambda steps: _guess_jit(
        model, model.default_y0, None, jp.MaximumOf(0), None, find.stiff_solver(), steps, 20.0
    )
    full = run(200_000)
    assert int(full[3]) == jp.CycleStatus.SUCCESS and bool(full[2])
    capped = run(int(full[4]) + 1)
    for a, b in zip(full, capped):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert int(run(50)[3]) == jp.CycleStatus.MAX_STEPS
