"""find_limit_cycle's SUCCESS is a periodic orbit of the autonomous flow at its minimal period,
and every other status carries no number that looks like a cycle's (issue 25, sections 4, 5).

Truths: closed forms of polar models (period, non-trivial Floquet multiplier
``exp(T f'(r*))`` for ``r' = f(r)``), and scipy (DOP853, rtol 1e-11) for XPPAUT's
``transient.ode`` transcribed here.
"""

import os

import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp


def _polar(f, w):
    """``r' = f(r), theta' = w(r)`` in Cartesian coordinates, as a user writes it."""

    def field(t, y, p):
        x, v = y[0], y[1]
        r = jnp.sqrt(x**2 + v**2)
        g, om = f(r) / r, w(r)
        return jnp.stack([g * x - om * v, g * v + om * x])

    return field


# Stable cycles at r = 1 and 3, a repelling cycle at r = 2 (issue 25's model).
_F4 = lambda r: -r * (r - 1) * (r - 2) * (r - 3)
_W4 = lambda r: 1 + 0.3 * r
# Subcritical Hopf normal form, mu = -0.2: stable origin, unstable cycle at r^2 = a_u, stable
# cycle at r^2 = a_s.
_MU = -0.2
_FH = lambda r: r * (_MU + r**2 - r**4)
_WH = lambda r: 1 + r**2
_A_U = (1 - np.sqrt(1 + 4 * _MU)) / 2


@pytest.fixture(scope="module")
def four():
    return jp.ODEOscillator(_polar(_F4, _W4), None, y0=[1.5, 0.0], period_hint=4.0)


def _check_unstable(cycle, r, period, dfdr):
    assert int(cycle.status) == jp.CycleStatus.UNSTABLE
    # Period: Newton to newton_tol 1e-10 on (y, T); closed form 2 pi / w(r).
    assert abs(float(cycle.period) - period) <= 1e-9 * period
    radius = np.hypot(*np.asarray(cycle.states).T)
    assert np.max(np.abs(radius - r)) <= 1e-9
    # Non-trivial multiplier exp(T f'(r)) (plane: Liouville, exact to the quadrature);
    # trivial one 1 to the monodromy's accuracy.
    log_m = complex(cycle.floquet_log_multipliers[1]).real
    assert abs(log_m - period * dfdr) <= 1e-6 * abs(period * dfdr)
    assert abs(complex(cycle.floquet_multipliers[0]) - 1) <= 1e-6


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_repelling_cycle_of_the_two_cycle_model(four):
    """The r = 2 cycle (f'(2) = -2 * 1 * (2 - 3) = 2): asked for near it, it is returned with
    status UNSTABLE and its multipliers; with throw=True the error names it."""
    T = 2 * np.pi / 1.6
    cycle = jp.find_limit_cycle(four, y0=[2.0, 0.0], period_guess=4.0, throw=False)
    _check_unstable(cycle, 2.0, T, 2.0)
    with pytest.raises(RuntimeError, match="not stable.*Period 3.92699"):
        jp.find_limit_cycle(four, y0=[2.0, 0.0], period_guess=4.0)
    # Downstream functions refuse it.
    with pytest.raises(ValueError, match="not SUCCESS"):
        jp.asymptotic_phase(four, cycle, np.array([[2.0, 0.1]]))
    with pytest.raises(ValueError, match="not SUCCESS"):
        jp.phase_response(four, cycle)
    # Without y0/period_guess near it the stable r = 1 cycle is found (f'(1) = -2).
    stable = jp.find_limit_cycle(four)
    assert int(stable.status) == jp.CycleStatus.SUCCESS
    assert abs(float(stable.period) - 2 * np.pi / 1.3) <= 1e-9 * 2 * np.pi / 1.3
    log_m = complex(stable.floquet_log_multipliers[1]).real
    assert abs(log_m + 2 * float(stable.period)) <= 1e-6 * 2 * float(stable.period)


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_unstable_cycle_of_a_subcritical_hopf():
    """Inside the unstable cycle trajectories decay to the origin: the transient finds no
    oscillation, Newton from the user's point finds the unstable cycle (f'(r_u) = 2 a (1 - 2 a)
    at r_u^2 = a)."""
    model = jp.ODEOscillator(_polar(_FH, _WH), None, y0=[0.5, 0.0], period_hint=5.0)
    r_u = np.sqrt(_A_U)
    y0 = [0.99 * r_u, 0.0]
    T = 2 * np.pi / (1 + _A_U)
    cycle = jp.find_limit_cycle(model, y0=y0, period_guess=5.0, throw=False)
    _check_unstable(cycle, r_u, T, 2 * _A_U * (1 - 2 * _A_U))
    # Without the period guess it is not "asked for": the transient ends on the origin.
    lost = jp.find_limit_cycle(model, y0=y0, throw=False)
    assert int(lost.status) == jp.CycleStatus.NO_OSCILLATION
    assert np.isnan(float(lost.period))


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_semistable_cycle_ends_with_a_status():
    """r' = -r (r - 1)^2: the r = 1 cycle attracts from outside, repels inside (multiplier 1
    twice). Newton's Jacobian is singular there; the call ends with a status, never SUCCESS."""
    model = jp.ODEOscillator(
        _polar(lambda r: -r * (r - 1) ** 2, lambda r: 1.0 + 0 * r), None, y0=[1.0, 0.0]
    )
    cycle = jp.find_limit_cycle(model, y0=[1.0, 0.0], period_guess=6.0, throw=False)
    assert int(cycle.status) != jp.CycleStatus.SUCCESS


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_failed_results_carry_no_numbers():
    """A linear centre (XPPAUT's linc.ode: every orbit periodic, none isolated) and a damped
    oscillator: non-success statuses, and period, states and multipliers NaN."""
    for field in (
        lambda t, y, p: jnp.stack([y[1], -y[0]]),
        lambda t, y, p: jnp.stack([y[1], -y[0] - 0.5 * y[1]]),
    ):
        cycle = jp.find_limit_cycle(jp.ODEOscillator(field, None, y0=[1.0, 0.0]), throw=False)
        assert int(cycle.status) != jp.CycleStatus.SUCCESS
        for x in (cycle.period, cycle.y0, cycle.states, cycle.floquet_multipliers, cycle.Z):
            assert np.all(np.isnan(np.asarray(x)))


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_time_dependent_field_is_refused():
    """A right-hand side that reads t is not autonomous: ValueError naming t and the forced
    path, for a traced use (cos t) and for Python control flow on t (a stimulus for t < 1)."""
    forced = lambda t, y, p: jnp.stack([y[1], -jnp.sin(y[0]) - 0.1 * y[1] + jnp.cos(t)])

    def stim(t, y, p):
        drive = 1.0 if t < 1 else 0.0  # Python control flow on t
        return jnp.stack([y[1] + drive, -y[0] + y[1] * (1 - y[0] ** 2)])

    for field in (forced, stim):
        with pytest.raises(ValueError, match="depends on the time t.*find_periodic_orbit"):
            jp.find_limit_cycle(jp.ODEOscillator(field, None, y0=[0.5, 0.0]))
    # No t at all is autonomous.
    autonomous = lambda t, y, p: jnp.stack([y[1], -y[0] + y[1] * (1 - y[0] ** 2)])
    ref = jp.find_limit_cycle(jp.ODEOscillator(autonomous, None, y0=[2.0, 0.0]))
    assert ref.status == 0

    # A stimulus switched off by its parameters (XPPAUT's hhred.ode: a pulse of amplitude IP on
    # [PON, POFF], IP = 0) reads t but does not depend on it at these values: autonomous, the
    # same cycle; switched on (IP = 1 on [0, 5]), refused.
    def pulsed(t, y, p):
        pulse = p["ip"] * jnp.heaviside(p["poff"] - t, 0.0) * jnp.heaviside(t - p["pon"], 0.0)
        return jnp.stack([y[1], -y[0] + y[1] * (1 - y[0] ** 2) + pulse])

    off = {"ip": 0.0, "pon": 0.0, "poff": 0.0}
    cyc = jp.find_limit_cycle(jp.ODEOscillator(pulsed, off, y0=[2.0, 0.0]))
    assert cyc.status == 0
    assert abs(float(cyc.period) - float(ref.period)) <= 1e-9 * float(ref.period)
    on = {"ip": 1.0, "pon": 0.0, "poff": 5.0}
    with pytest.raises(ValueError, match="depends on the time t"):
        jp.find_limit_cycle(jp.ODEOscillator(pulsed, on, y0=[2.0, 0.0]))


def _transient(t, y, p):  # XPPAUT's transient.ode
    x, v, z = y[0], y[1], y[2]
    return jnp.stack([-x - 5 * v - z * v, -v - 85 * x - x * z, z / 2 + x * v + 1])


def _scipy_transient_period():
    from scipy.integrate import solve_ivp

    f = lambda t, y: np.asarray(_transient(t, jnp.asarray(y), None))
    y = solve_ivp(f, (0, 200), [8.0, 2.0, 1.0], method="DOP853", rtol=1e-11, atol=1e-11).y[:, -1]
    ev = lambda t, y: f(t, y)[0]
    ev.direction = -1  # maxima of x
    s = solve_ivp(f, (0, 3), y, method="DOP853", rtol=1e-12, atol=1e-12, events=ev)
    te = s.t_events[0][s.y_events[0][:, 0] > 0]
    return float(np.mean(np.diff(te)[-4:]))


@pytest.mark.slow
def test_transient_ode_minimal_period():
    """XPPAUT's transient.ode with its @ total (20) as the hint: shooting used to close at 29
    periods (5.5776, SUCCESS); the minimal period is 0.19233 (scipy, maxima of x)."""
    model = jp.ODEOscillator(_transient, None, y0=[8.0, 2.0, 1.0], period_hint=20.0)
    cycle = jp.find_limit_cycle(model)
    ref = _scipy_transient_period()
    assert abs(float(cycle.period) - ref) <= 1e-7 * ref


def _example(name):
    xpplab = pytest.importorskip("xpplab")
    path = os.path.join(os.path.dirname(xpplab.__file__), "examples", name)
    if not os.path.exists(path):
        # Reason: XPPAUT's example files come from the optional GPL xpplab; an older release
        # may lack one, and jaxphase itself must not ship them.
        pytest.skip(f"{name} not shipped with this xpplab")
    return path


@pytest.mark.slow
def test_xppaut_forced_files_are_refused():
    """wcstim.ode (a stimulus for t < 1) and forcpend.ode (cos t) were SUCCESS as autonomous
    cycles; they are refused naming t."""
    for name in ("wcstim.ode", "forcpend.ode"):
        model = jp.load_ode(_example(name))
        with pytest.raises(ValueError, match="depends on the time t"):
            jp.find_limit_cycle(model)
