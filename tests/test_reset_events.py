"""Reset models with several events (jaxphase/_reset/event.py, multi.py; docs/resets.md).

Truths:

- XPPAUT's ``delta.ode`` (two pulse-coupled phase oscillators, ``x' = 1``, ``y' = w``, resets at
  ``x = 2 pi`` and ``y = 2 pi``): its flow is a translation between events, so an event-driven
  run in numpy is exact (event times in closed form, XPPAUT's cascade rule) and its locked
  1:1 orbit is the fixed point of a scalar map ``d -> F(d)`` whose derivative is the product
  of the two pulses' ``h'(u) = 1 + b cos(u + phi)``: the period and the non-trivial
  multiplier. Tolerance 1e-10 (the segments are located by Newton on a translation: ~1e-15).
- A user-written 2-D model with two resets (an adaptive integrate-and-fire neuron whose
  adaptation is also cut at mid-ramp), against a scipy DOP853 event loop at rtol 1e-13
  (events polished as jaxphase's); 1e-9 (the two solvers' error over a period, ~1e-12, with
  margin).
- The iPRC of both against direct kicks (central finite differences of the asymptotic phase,
  measured by the reference runs' event times after the transient), at phases away from the
  resets: the kick's error is O(eps^2) ~ 1e-8 relative.
"""

from __future__ import annotations

import os

import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp
from jaxphase._reset.multi import _step_multi

TWO_PI = 2 * np.pi

DELTA_ODE = """# delta.ode (XPPAUT's), with locking parameters: b > 0 makes antiphase stable
x'=1
y'=w
global 1 {x-2*pi} {x=0;y=b*r(y)+y}
global 1 {y-2*pi} {y=0;x=b*r(x)+x}
r(x)=sin(x+phi)-sin(phi)
par b=.25,phi=.2,w=1.05
init x=0, y=2
done
"""
DELTA = dict(b=0.25, phi=0.2, w=1.05)


def delta_run(y0, n_events, b, w, phi):
    """Exact event-driven run of delta.ode: [(t, event, y-, y+)] (XPPAUT's cascade rule)."""
    r = lambda u: np.sin(u + phi) - np.sin(phi)
    reset = lambda i, x, y: (0.0, b * r(y) + y) if i == 0 else (b * r(x) + x, 0.0)
    x, y = map(float, y0)
    t, out = 0.0, []
    for _ in range(n_events):
        tx, ty = TWO_PI - x, (TWO_PI - y) / w
        k = 0 if tx <= ty else 1
        dt = min(tx, ty)
        t += dt
        x, y = (TWO_PI, y + w * dt) if k == 0 else (x + dt, TWO_PI)
        ym = (x, y)
        v0 = (x - TWO_PI, y - TWO_PI)
        x, y = reset(k, x, y)
        j = 1 - k
        vj = (x - TWO_PI, y - TWO_PI)[j]
        if v0[j] <= 0 and vj >= 0 and abs(vj - v0[j]) > 1e-10:
            x, y = reset(j, x, y)
        out.append((t, k, np.array(ym), np.array([x, y])))
    return out


def delta_orbit(b, w, phi):
    """The 1:1 locked orbit: y+ after an x reset (Newton on the exact map), its period and the
    non-trivial multiplier ``h'(y at x's reset) h'(x at y's reset)``."""
    hp = lambda u: 1 + b * np.cos(u + phi)

    def period(d):
        ev = delta_run([0.0, d], 2, b, w, phi)
        assert [e[1] for e in ev] == [1, 0]
        return ev

    d = 3.0
    for _ in range(50):
        F = lambda d: period(d)[1][3][1]
        h = 1e-7
        g = (F(d + h) - F(d - h)) / (2 * h)
        d_new = d - (F(d) - d) / (g - 1)
        if abs(d_new - d) < 1e-15:
            break
        d = d_new
    ev = period(d)
    mult = hp(ev[1][2][1]) * hp(ev[0][2][0])
    return d, ev[1][0], mult


@pytest.fixture(scope="module")
def delta():
    model = jp.load_ode(DELTA_ODE)
    return model, jp.find_limit_cycle(model)


def test_delta_events_against_exact_run(delta):
    model, _ = delta
    ref = delta_run([0.0, 2.0], 8, **DELTA)
    y, t = jnp.asarray([0.0, 2.0]), 0.0
    # (The arguments find_limit_cycle passes, so the compiled kernel is reused.)
    t1, tol = jnp.asarray(1000.0 * float(model.period_hint)), jnp.asarray(1e-12)
    for t_ref, k_ref, ym_ref, yp_ref in ref:
        s = _step_multi(model, y, t1, tol, tol, 200_000)
        t += float(s["tau"])
        assert int(s["index"]) == k_ref
        assert abs(t - t_ref) <= 1e-10 * max(1.0, t_ref)
        np.testing.assert_allclose(s["y_minus"], ym_ref, rtol=0, atol=1e-10)
        np.testing.assert_allclose(s["P"], yp_ref, rtol=0, atol=1e-10)
        y = s["P"]


def test_delta_cycle_period_and_multipliers(delta):
    _, cycle = delta
    d, T, mult = delta_orbit(**DELTA)
    assert cycle.status_name == "SUCCESS"
    assert abs(float(cycle.period) - T) <= 1e-10 * T
    np.testing.assert_allclose(cycle.y0, [0.0, d], rtol=0, atol=1e-10)
    mu = np.asarray(cycle.floquet_multipliers)
    assert abs(mu[0] - 1) <= 1e-10 and abs(mu[1] - mult) <= 1e-10
    assert list(np.asarray(cycle.event_index)) == [1, 0]
    # The state is piecewise: right-continuous at the interior reset.
    th = float(cycle.jumps.theta[1])
    np.testing.assert_allclose(cycle.state(th), cycle.state_jumps.after[1], rtol=0, atol=1e-12)
    assert float(cycle.state_jumps.after[1][1]) == 0.0  # y was reset to 0 there


def test_delta_prc_against_kicks(delta):
    model, cycle = delta
    prc = jp.phase_response(model, cycle, num_points=64)
    assert bool(jnp.all(prc.ok))
    d, T, _ = delta_orbit(**DELTA)
    omega = TWO_PI / T
    t_y = float(cycle.jumps.theta[1]) / omega  # the interior reset (y's)
    eps, n = 1e-5, 160  # 80 periods: the deviation left is 0.66^80 ~ 1e-14 of the kick
    base = [e[0] for e in delta_run([0.0, d], n, **DELTA) if e[1] == 0][-1]
    for t in (0.3 * t_y, 0.8 * t_y, t_y + 0.5 * (T - t_y)):
        # The cycle at time t (x' = 1, y' = w; one reset of y in between).
        if t >= t_y:
            ev = delta_run([0.0, d], 1, **DELTA)[0]
            x, y = ev[3][0] + (t - t_y), DELTA["w"] * (t - t_y)
        else:
            x, y = t, d + DELTA["w"] * t
        for i in range(2):
            dth = []
            for s in (1, -1):
                z = np.array([x, y])
                z[i] += s * eps
                ev = delta_run(z, n, **DELTA)
                # Index by count: the kicked run's events pair with the unkicked one's.
                tk = [e[0] for e in ev if e[1] == 0][-1]
                dth.append(-omega * (tk + t - base))
            Z_fd = (dth[0] - dth[1]) / (2 * eps)
            Z = float(prc.evaluate(omega * t)[i])
            assert abs(Z - Z_fd) <= 1e-6 * max(1.0, abs(Z_fd)), (t, i, Z, Z_fd)


def test_delta_simultaneous_cycle_is_not_success():
    # XPPAUT's own parameters (b = -0.25, w = 1): synchrony attracts, so both events fire at
    # the same instant on the cycle, where the return map is not differentiable.
    text = DELTA_ODE.replace("par b=.25,phi=.2,w=1.05", "par b=-.25,phi=0,w=1")
    model = jp.load_ode(text)
    cycle = jp.find_limit_cycle(model, throw=False)
    assert cycle.status_name != "SUCCESS"  # (NEWTON_FAILED from (0, 2): the map is not smooth)
    # From the synchronous state itself (XPPAUT's init): the cycle is found and refused.
    with pytest.raises(RuntimeError, match="two events cross at the same instant"):
        jp.find_limit_cycle(model, y0=jnp.zeros(2))


def test_delta_ode_from_xppaut_loads():
    xpplab = pytest.importorskip("xpplab")
    path = os.path.join(os.path.dirname(xpplab.__file__), "examples", "delta.ode")
    if not os.path.exists(path):
        pytest.skip("delta.ode not shipped with this xpplab")
    model = jp.load_ode(path)
    assert model.num_events == 2 and model.state_names == ("x", "y")
    # lorknead.ode: XPPAUT's out_put/arret (write a point, halt the run) are refused by name.
    path = os.path.join(os.path.dirname(xpplab.__file__), "examples", "lorknead.ode")
    if os.path.exists(path):
        with pytest.raises(jp.ODEFileError, match="'out_put' and 'arret'") as e:
            jp.load_ode(path)
        assert "\n" not in str(e.value) and "lorknead.ode:" in str(e.value)


# -- a user model with two resets against scipy ------------------------------------------------

AIF2 = dict(I=2.0, tw=5.0, a=0.5, c=0.8)


def _aif2_field(t, y):
    return [-y[0] + AIF2["I"] - y[1], -y[1] / AIF2["tw"]]


def _aif2_resets():
    return (
        lambda y: np.array([0.0, y[1] + AIF2["a"]]),  # event 0: v = 1 upwards (a spike)
        lambda y: np.array([y[0], AIF2["c"] * y[1]]),  # event 1: v = 0.5 upwards (a cut)
    )


def _scipy_run(y, n_events):
    """[(t, event, y-, y+)] from a DOP853 event loop at rtol 1e-13, each event polished (as
    jaxphase's: integrate to the located time, ending on a step, one Newton step)."""
    from scipy.integrate import solve_ivp

    levels = (1.0, 0.5)
    resets = _aif2_resets()
    tol = dict(method="DOP853", rtol=1e-13, atol=1e-13)
    t, out, y = 0.0, [], np.asarray(y, float)
    for _ in range(n_events):
        evs = []
        for lv in levels:
            # A segment that starts on a surface (the cut leaves v at 1/2) does not fire it
            # (jaxphase's rule, event.py); here v then stays above 1/2 until the spike.
            on = abs(y[0] - lv) < 1e-9
            e = lambda t, y, lv=lv, on=on: 1.0 if on else y[0] - lv
            e.terminal, e.direction = True, 1
            evs.append(e)
        s = solve_ivp(_aif2_field, (0, 100), y, events=evs, **tol)
        k = int(np.argmin([te[0] if te.size else np.inf for te in s.t_events]))
        te = s.t_events[k][0]
        ye = solve_ivp(_aif2_field, (0, te), y, **tol).y[:, -1]
        fe = np.array(_aif2_field(0, ye))
        dt = -(ye[0] - levels[k]) / fe[0]
        t += te + dt
        ym = ye + fe * dt
        y = resets[k](ym)
        out.append((t, k, ym, y))
    return out


class TwoResetAIF(jp.AbstractResetOscillator):
    state_names = ("v", "w")

    def vector_field(self, t, y, args):
        return jnp.stack([-y[0] + AIF2["I"] - y[1], -y[1] / AIF2["tw"]])

    def events(self):
        return (
            jp.ResetEvent(lambda y: y[0] - 1.0, lambda y: jnp.stack([0.0 * y[0], y[1] + 0.5])),
            jp.ResetEvent(lambda y: y[0] - 0.5, lambda y: jnp.stack([y[0], 0.8 * y[1]])),
        )

    @property
    def default_y0(self):
        return jnp.zeros(2)


@pytest.fixture(scope="module")
def aif2():
    model = TwoResetAIF()
    return model, jp.find_limit_cycle(model)


@pytest.fixture(scope="module")
def aif2_reference():
    ev = _scipy_run([0.0, 0.0], 80)  # the map contracts: 40 periods leave ~1e-16
    spikes = [e for e in ev if e[1] == 0]
    return spikes[-1][3], spikes[-1][0] - spikes[-2][0]


def test_user_two_resets_against_scipy(aif2, aif2_reference):
    _, cycle = aif2
    y_ref, T_ref = aif2_reference
    assert cycle.status_name == "SUCCESS"
    assert abs(float(cycle.period) - T_ref) <= 1e-9 * T_ref
    np.testing.assert_allclose(cycle.y0, y_ref, rtol=0, atol=1e-9)
    assert list(np.asarray(cycle.event_index)) == [1, 0]
    # The monodromy's non-trivial multiplier against the reference map's derivative.
    h = 1e-6
    F = lambda w: [e for e in _scipy_run([0.0, w], 2) if e[1] == 0][0][3][1]
    dF = (F(y_ref[1] + h) - F(y_ref[1] - h)) / (2 * h)
    assert abs(float(np.real(cycle.floquet_multipliers[1])) - dF) <= 1e-7


def test_user_two_resets_prc_against_kicks(aif2, aif2_reference):
    model, cycle = aif2
    y_ref, T_ref = aif2_reference
    prc = jp.phase_response(model, cycle, num_points=64)
    assert bool(jnp.all(prc.ok))
    omega = TWO_PI / T_ref
    t_cut = float(cycle.jumps.theta[1]) / omega
    base = _scipy_run(y_ref, 2)  # one period: [cut, spike]
    from scipy.integrate import solve_ivp

    tol = dict(method="DOP853", rtol=1e-13, atol=1e-13)
    eps, n = 1e-5, 44  # 22 periods: the deviation left is 0.33^22 ~ 3e-11 of the kick
    T_spikes = base[1][0]
    for t in (0.5 * t_cut, t_cut + 0.4 * (T_spikes - t_cut)):
        if t < t_cut:
            y = solve_ivp(_aif2_field, (0, t), y_ref, **tol).y[:, -1]
        else:
            y = solve_ivp(_aif2_field, (0, t - base[0][0]), base[0][3], **tol).y[:, -1]
        for i in range(2):
            dth = []
            for s in (1, -1):
                z = y.copy()
                z[i] += s * eps
                spikes = [e[0] for e in _scipy_run(z, n) if e[1] == 0]
                k = len(spikes)
                dth.append(-omega * (spikes[-1] + t - k * T_ref))
            Z_fd = (dth[0] - dth[1]) / (2 * eps)
            Z = float(prc.evaluate(omega * t)[i])
            assert abs(Z - Z_fd) <= 1e-6 * max(1.0, abs(Z_fd)), (t, i, Z, Z_fd)


@pytest.mark.slow  # (a second model type: ~30 s of compilation)
def test_reset_ode_oscillator_with_tuples_matches_subclass(aif2):
    _, cycle = aif2
    model = jp.ResetODEOscillator(
        lambda t, y, p: jnp.stack([-y[0] + p["I"] - y[1], -y[1] / p["tw"]]),
        (lambda y, p: y[0] - 1.0, lambda y, p: y[0] - 0.5),
        (
            lambda y, p: jnp.stack([0.0 * y[0], y[1] + p["a"]]),
            lambda y, p: jnp.stack([y[0], p["c"] * y[1]]),
        ),
        AIF2,
        y0=[0.0, 0.0],
        period_hint=1.0,
    )
    assert model.num_events == 2
    other = jp.find_limit_cycle(model)
    assert abs(float(other.period) - float(cycle.period)) <= 1e-12 * float(cycle.period)


@pytest.mark.slow  # (~30-50 s: the phase kernel's compilation for a second kernel set)
def test_delta_asymptotic_phase_against_exact_run(delta):
    model, cycle = delta
    d, T, _ = delta_orbit(**DELTA)
    omega = TWO_PI / T
    pts = np.array([[0.0, 2.0], [1.0, 5.0], [3.0, 0.5], [6.0, 6.0]])
    ph = jp.asymptotic_phase(model, cycle, jnp.asarray(pts))
    assert list(np.asarray(ph.status)) == [int(jp.PhaseStatus.CONVERGED)] * 4
    for p, got in zip(pts, np.asarray(ph.phase)):
        t_last = [e[0] for e in delta_run(p, 160, **DELTA) if e[1] == 0][-1]
        want = np.mod(-omega * t_last, TWO_PI)
        assert abs(np.angle(np.exp(1j * (got - want)))) <= 1e-8
    # isochron_map is the grid of the same phases.
    pm = jp.isochron_map(model, cycle, (0.5, 5.5), (0.5, 5.5), shape=(3, 2), progress=False)
    xs, ys = np.linspace(0.5, 5.5, 3), np.linspace(0.5, 5.5, 2)
    grid = np.stack(np.meshgrid(xs, ys), axis=-1)
    direct = jp.asymptotic_phase(model, cycle, jnp.asarray(grid))
    np.testing.assert_allclose(np.asarray(pm.phase), np.asarray(direct.phase), rtol=0, atol=1e-12)


def test_several_events_refusals():
    with pytest.raises(ValueError, match="reset must be a tuple"):
        jp.ResetODEOscillator(
            lambda t, y, p: -y, (lambda y, p: y[0], lambda y, p: y[0]), lambda y, p: y, y0=[0.0]
        )

    class Bad(TwoResetAIF):
        def events(self):
            return (jp.ResetEvent(lambda y: y[0], lambda y: y, 0),) * 2

    with pytest.raises(ValueError, match="direction must be"):
        jp.find_limit_cycle(Bad())


@pytest.mark.parametrize(
    "text, match, line",
    [
        (
            "x'=1\ny'=1\nglobal 1 {x-1} {x=0}\nglobal 1 { x - 1 } {x=0.5}\n",
            "conflicts with the global at line 3",
            4,
        ),
        ("x'=1\ny'=1\nglobal 1 {x-1} {x=0}\nglobal 0 {y-1} {y=0}\n", "sign 0", 4),
        ("x'=1\ny'=1\nglobal 1 {x-1} {x=0;arret=1}\n", "arret", 3),
        ("x'=1\ny'=1\nglobal 1 {x-1} {x=0}\nglobal -1 {y-1} {out_put=1}\n", "out_put", 4),
    ],
)
def test_load_ode_several_globals_refusals(text, match, line):
    with pytest.raises(jp.ODEFileError, match=match) as e:
        jp.load_ode(text)
    assert str(e.value).startswith(f"<string>:{line}:") and "\n" not in str(e.value)


@pytest.mark.parametrize("kind", ["one-event", "two-event"])
def test_reset_cycles_under_jit_are_refused_by_name(kind):
    # Both reset-cycle kernels run Newton on the host: under jit a user gets this ValueError,
    # not numpy's tracer conversion error deep inside (multi_cycle lacked the check).
    import jax

    def cycle_of(p):
        if kind == "one-event":
            model = jp.LeakyIntegrateAndFire(I=p)
            return jp.find_limit_cycle(model).period
        model = TwoResetAIF()  # no parameter fields: a traced start instead
        y0 = jnp.asarray(model.default_y0) + 0.0 * p
        return jp.find_limit_cycle(model, y0=y0).period

    with pytest.raises(ValueError, match="cannot be called under jax.jit"):
        jax.jit(cycle_of)(2.0)
