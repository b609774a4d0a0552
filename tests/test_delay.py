"""Delay models (jaxphase/_delay, jaxphase/_ode/delays.py): the method of steps against closed
forms and an independent scipy method of steps, the verified cycle, .ode files and hostile input.

Tolerances: RK4 with a cubic Hermite history has global error ~C h^4; the closed-form checks
use measured errors with a factor ~5 of margin; the scipy reference (DOP853 per segment at
rtol 1e-12, the previous segments' dense output as the delayed term) is good to ~1e-11.
"""

from __future__ import annotations

import math
import os

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp

try:
    import xpplab

    EXAMPLES = os.path.join(os.path.dirname(xpplab.__file__), "examples")
except ImportError:  # pragma: no cover
    xpplab = None
    EXAMPLES = None

needs_xpplab = pytest.mark.skipif(xpplab is None, reason="xpplab (XPPAUT's examples) not installed")


def steps_solution(history, t):
    """The closed form of ``x' = -x(t - 1)`` with a polynomial history on [-1, 0]: on each
    [k, k + 1] the solution is a polynomial, ``x(t) = x(k) - int_k^t x(s - 1) ds`` (the method
    of steps done exactly with numpy polynomials)."""
    P = np.polynomial.Polynomial
    pieces = [P(history)]  # on [-1, 0]: the history, in t
    t = np.asarray(t, dtype=float)
    k_max = int(np.ceil(t.max())) + 1
    x0 = pieces[0](0.0)
    for k in range(k_max):
        prev = pieces[-1]
        # x(s - 1) on [k, k+1] is prev evaluated at s - 1
        lag = prev(P([-1.0, 1.0]))
        anti = (-lag).integ()
        piece = anti - anti(float(k)) + x0
        pieces.append(piece)
        x0 = piece(float(k + 1))
    out = np.empty_like(t)
    for i, tt in enumerate(t):
        k = min(int(np.floor(tt)), k_max - 1)
        out[i] = pieces[k + 1](tt)
    return out


def _linear_model(step, history=None, y0=(1.0,)):
    return jp.DelayODEOscillator(
        lambda t, y, yl, p: -yl[0], [1.0], y0=list(y0), step=step, history=history
    )


def test_closed_form_and_order():
    # x' = -x(t - 1), history 1: x = 1 - t on [0, 1], 1 - t + (t - 1)^2 / 2 on [1, 2], ...
    ts = np.linspace(0.0, 5.0, 21)
    exact = steps_solution([1.0], ts)
    assert np.allclose(exact[[0, 4, 8]], [1.0, 0.0, 1 - 2 + 0.5])  # the first pieces by hand
    errs = []
    for k in (8, 16):
        sim = jp.simulate(_linear_model(1.0 / k), [1.0], 5.0, num_samples=21)
        assert bool(sim.ok)
        errs.append(np.max(np.abs(np.asarray(sim.ys[:, 0]) - exact)))
    # measured 3.4e-7 and 2.1e-8 (h = 1/8, 1/16): order 4 (the Hermite history keeps RK4's)
    assert errs[1] < 1e-7
    order = math.log2(errs[0] / errs[1])
    assert 3.7 < order < 4.3, (errs, order)


def test_history_function():
    # a history x(t) = 1 - t on [-1, 0]: x(t - 1) = 2 - t on [0, 1]
    ts = np.linspace(0.0, 4.0, 17)
    exact = steps_solution([1.0, -1.0], ts)
    assert np.isclose(exact[4], 1 - 2 + 0.5)
    # through an .ode file, with XPPAUT's x(0)=1-t (delay.ode's form)
    text = "x'=-delay(x,1)\nx(0)=1-t\ninit x=1\n@ delay=2\ndone\n"
    m = jp.load_ode(text)
    assert isinstance(m, jp.ODEFileDelayOscillator) and m.max_delay == 2.0
    assert float(m.history(-0.5, m.default_y0)[0]) == 1.5
    sim = jp.simulate(m, m.default_y0, 4.0, num_samples=17)
    assert np.max(np.abs(np.asarray(sim.ys[:, 0]) - exact)) < 1e-7
    # without init, the initial value is the history's at 0 (XPPAUT: x(0)=2-t starts at 2)
    m2 = jp.load_ode("x'=-delay(x,1)\nx(0)=2-t\n@ delay=2\ndone\n")
    assert float(m2.default_y0[0]) == 2.0


def test_delay_ode_loads_with_history():
    if EXAMPLES is None:
        pytest.skip("xpplab not installed")
    m = jp.load_ode(os.path.join(EXAMPLES, "delay.ode"))
    assert m.kind == "delay" and m.delay_names == ("tau",) and m.max_delay == 20.0
    assert float(m.history(-2.0, m.default_y0)[0]) == 3.0  # x(0)=1-t
    assert float(m.default_y0[0]) == 1.0


def test_array_delays_per_element():
    # x[1..3]' = -delay(x[j], 1): each element its own closed form, scaled by its init
    text = "x[1..3]'=-delay(x[j],1)\ninit x1=1,x2=2,x3=3\n@ delay=1\ndone\n"
    m = jp.load_ode(text)
    assert m.n == 3
    ts = np.linspace(0.0, 3.0, 13)
    sim = jp.simulate(m, m.default_y0, 3.0, num_samples=13)
    exact = steps_solution([1.0], ts)
    assert np.max(np.abs(np.asarray(sim.ys) - exact[:, None] * np.array([1.0, 2.0, 3.0]))) < 1e-6


def scipy_dde(a, tau, x0, t_end, rtol=1e-12):
    """Hutchinson's ``x' = a x (1 - x(t - tau))`` with history ``x0`` by scipy: DOP853 on each
    segment [k tau, (k + 1) tau], the delayed term from the previous segment's dense output."""
    from scipy.integrate import solve_ivp

    segments = []
    x = x0
    n = int(math.ceil(t_end / tau))
    for k in range(n):
        prev = segments[-1] if segments else None

        def rhs(t, y, prev=prev):
            lag = x0 if prev is None else prev(t - tau)[0]
            return [a * y[0] * (1 - lag)]

        sol = solve_ivp(
            rhs, (k * tau, (k + 1) * tau), [x], method="DOP853", rtol=rtol, atol=1e-14,
            dense_output=True,
        )  # fmt: skip
        segments.append(sol.sol)
        x = sol.y[0, -1]

    def at(t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        k = np.minimum((t / tau).astype(int), n - 1)
        return np.array([segments[ki](ti)[0] for ki, ti in zip(k, t)])

    return at


@pytest.fixture(scope="module")
def dlog():
    text = "x'=a*x*(1-delay(x,tau))\npar tau=1,a=2\n@ delay=5\n@ total=200\ninit x=.5\nd\n"
    return jp.load_ode(text)


@pytest.fixture(scope="module")
def reference():
    return scipy_dde(2.0, 1.0, 0.5, 120.0)


def test_dlog_against_scipy(dlog, reference):
    ts = np.linspace(0.0, 20.0, 41)
    sim = jp.simulate(dlog, dlog.default_y0, 20.0, num_samples=41)
    err = np.max(np.abs(np.asarray(sim.ys[:, 0]) - reference(ts)))
    # measured 2e-9 (default step at rtol 1e-10: h = 1/633)
    assert err < 2e-8, err


def _period_from(at, t0, t1, level=1.0):
    from scipy.optimize import brentq

    ts = np.linspace(t0, t1, int((t1 - t0) * 200))
    x = at(ts) - level
    idx = np.nonzero((x[:-1] < 0) & (x[1:] >= 0))[0]
    roots = [brentq(lambda s: at(s)[0] - level, ts[i], ts[i + 1], xtol=1e-14) for i in idx]
    return np.diff(roots)


@pytest.fixture(scope="module")
def dlog_cycle(dlog):
    return jp.find_limit_cycle(dlog, rtol=1e-8, num_points=128)


def test_dlog_cycle_period(dlog_cycle, reference):
    cycle = dlog_cycle
    assert cycle.status_name == "SUCCESS"
    periods = _period_from(reference, 80.0, 120.0)
    assert np.ptp(periods[-3:]) < 1e-9 * periods[-1]  # the reference has settled
    assert abs(float(cycle.period) - periods[-1]) < 1e-7 * periods[-1], (cycle.period, periods)
    assert float(cycle.period_error) <= 1e-8 and float(cycle.closure_error) <= 1e-8
    # the states are the reference's over a period (aligned at the maximum, phase zero)
    assert np.isnan(np.asarray(cycle.floquet_multipliers)).all()
    assert isinstance(cycle, jp.AbstractCycle) and "status=SUCCESS" in repr(cycle)
    # velocities are the field on the stored history: x' = a x (1 - x(t - 1)) vs finite diffs
    s = np.asarray(cycle.states[:, 0])
    v = np.asarray(cycle.velocities[:, 0])
    h = float(cycle.period) / cycle.num_points
    fd = (np.roll(s, -1) - np.roll(s, 1)) / (2 * h)
    assert np.max(np.abs(fd - v)) < 1e-2 * np.max(np.abs(v))
    assert abs(float(np.max(s)) - float(s[0])) < 1e-9  # phase zero at the maximum


class Hutchinson(jp.AbstractDelayOscillator):
    a: jnp.ndarray = eqx.field(converter=jp.param, default=2.0)
    tau: jnp.ndarray = eqx.field(converter=jp.param, default=1.0)
    state_names = ("x",)

    def delays(self):
        return jnp.stack([self.tau])

    def delay_field(self, t, y, y_lagged, args):
        return self.a * y * (1 - y_lagged[0])

    @property
    def default_y0(self):
        return jnp.array([0.5])


def test_user_subclass(dlog_cycle):
    model = Hutchinson()
    assert model.kind == "delay" and model.max_delay == 1.0
    cycle = jp.find_limit_cycle(model, rtol=1e-8, num_points=128)
    assert cycle.status_name == "SUCCESS"
    assert abs(float(cycle.period) - float(dlog_cycle.period)) < 1e-8 * float(cycle.period)
    with pytest.raises(ValueError, match="delay model"):
        model.vector_field(0.0, jnp.array([0.5]))
    for verb in (
        lambda: jp.asymptotic_phase(model, cycle, jnp.array([[0.5]])),
        lambda: jp.phase_response(model, cycle),
        lambda: jp.isochron_map(model, cycle, (0, 1), (0, 1), 4),
    ):
        with pytest.raises(ValueError, match="Hutchinson.*delay model"):
            verb()


@pytest.mark.slow
def test_equilibrium_is_no_oscillation():
    # a tau = 1 < pi / 2: the equilibrium x = 1 is stable
    cycle = jp.find_limit_cycle(Hutchinson(a=1.0), throw=False, rtol=1e-6)
    assert cycle.status_name == "NO_OSCILLATION" and np.isnan(float(cycle.period))


@pytest.mark.parametrize(
    "text, match",
    [
        ("x'=-delay(x,-1)\n@ delay=2\ndone\n", r"<string>:1: delay \(-1\) = -1.0 is negative"),
        ("x'=-delay(x,tau)\npar tau=30\n@ delay=10\ndone\n", r"<string>:1: delay tau = 30.* above"),
        ("x'=-delay(x+1,1)\n@ delay=2\ndone\n", r"<string>:1: .*must be a state variable"),
        ("x'=-delay(a,1)\npar a=1\n@ delay=2\ndone\n", r"<string>:1: .*must be a state variable"),
        ("x'=-delay(x,x)\n@ delay=2\ndone\n", r"<string>:1: .*state- or time-dependent"),
        ("x'=-delay(x,t)\n@ delay=2\ndone\n", r"<string>:1: .*state- or time-dependent"),
        ("x'=-delay(x)\n@ delay=2\ndone\n", r"<string>:1: delay takes 2"),
        ("x'=-x\ny'=x\nx(0)=1-t\ndone\n", r"<string>:3: .*has no delay"),
        ("x'=-delay(x,1)\nx(0)=1-t*y\n@ delay=2\ndone\n", r"<string>:2: .*reads 'y'"),
        ("x'=-delay(x,1)\n@ delay=-3\ndone\n", r"<string>:2: @ delay must be a positive"),
        ("x'=-x\naux q=delay(x,1)\n@ delay=2\ndone\n", r"<string>:2: delay in aux"),
    ],
)
def test_hostile(text, match):
    with pytest.raises(jp.ODEFileError, match=match) as e:
        jp.load_ode(text)
    assert "\n" not in str(e.value)


def test_overrides_and_runtime_status():
    text = "x'=-delay(x,tau)\npar tau=1\n@ delay=2\ndone\n"
    with pytest.raises(jp.ODEFileError, match="above the maximal delay"):
        jp.load_ode(text, tau=3.0)
    m = jp.load_ode(text)
    # a delay moved past the buffer after loading (no load-time check): NaN and ok False, as
    # XPPAUT stops ("Delay negative or too large")
    bad = eqx.tree_at(lambda mm: mm.params["tau"], m, jnp.asarray(5.0))
    sim = jp.simulate(bad, bad.default_y0, 2.0, num_samples=5)
    assert not bool(sim.ok) and np.isnan(np.asarray(sim.ys)).all()


@pytest.mark.slow
def test_cycle_of_bad_delay_is_solver_failed():
    m = jp.load_ode("x'=-delay(x,tau)\npar tau=1\n@ delay=2\ndone\n")
    bad = eqx.tree_at(lambda mm: mm.params["tau"], m, jnp.asarray(5.0))
    cycle = jp.find_limit_cycle(bad, throw=False, rtol=1e-6)
    assert cycle.status_name == "SOLVER_FAILED"


@needs_xpplab
@pytest.mark.parametrize("name", ["dde.ode", "dlog.ode", "delay.ode", "myret.ode", "junk.ode"])
def test_corpus_files_load(name):
    m = jp.load_ode(os.path.join(EXAMPLES, name))
    assert isinstance(m, jp.ODEFileDelayOscillator)
    lagged = jnp.zeros((len(m.delays()), m.n))
    assert np.all(np.isfinite(np.asarray(m.delay_field(0.0, m.default_y0, lagged))))


@needs_xpplab
@pytest.mark.parametrize(
    "name, construct",
    [("sine-circel.ode", "del_shft"), ("tstdel.ode", "delay"), ("tstdelsp.ode", "delay")],
)
def test_corpus_refusals(name, construct):
    with pytest.raises(jp.ODEFileError) as e:
        jp.load_ode(os.path.join(EXAMPLES, name))
    assert e.value.construct == construct and "\n" not in str(e.value)


@needs_xpplab
@pytest.mark.slow
def test_dlog_against_xppaut(dlog_cycle):
    """XPPAUT's own runs of dlog.ode (its RK4 and delay buffer) converge to our period at first
    order in dt (measured: 4.5820, 4.4910, 4.4466 at dt = 0.05, 0.025, 0.0125, the differences
    halving); Richardson's extrapolation of the three to dt = 0 is 4.40275, ours 4.4027437."""
    periods = []
    for dt in (0.05, 0.025, 0.0125):
        m = xpplab.Model.from_text(
            "x'=a*x*(1-delay(x,tau))\npar tau=1,a=2\n@ delay=5\n"
            f"@ total=200, dt={dt}, maxstor=100000\ninit x=.5\nd\n"
        )
        try:
            tr = m.run()
            t, x = tr.t, tr.to_numpy()[:, 1]
        finally:
            m.close()
        up = np.nonzero((x[:-1] < 1) & (x[1:] >= 1))[0]
        tc = t[up] + (1 - x[up]) / (x[up + 1] - x[up]) * (t[up + 1] - t[up])
        periods.append(float(np.mean(np.diff(tc[-5:]))))
    p = np.array(periods)
    e1, e2 = 2 * p[1] - p[0], 2 * p[2] - p[1]  # first-order extrapolations
    p0 = (4 * e2 - e1) / 3  # and the second-order one
    ours = float(dlog_cycle.period)
    assert abs(p[2] - ours) < abs(p[1] - ours) < abs(p[0] - ours)  # XPPAUT converges to ours
    assert abs(p0 - ours) < 1e-4 * ours, (p, p0, ours)
