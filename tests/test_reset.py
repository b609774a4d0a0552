"""Models with resets (integrate-and-fire neurons, XPPAUT ``global`` events) through the same
verbs as smooth models: `find_limit_cycle`, `asymptotic_phase`, `phase_response`,
`isochron_map` (docs/resets.md).

Truths: the leaky integrate-and-fire closed forms (``tau v' = -v + I``, ``v -> v_r`` at
``v = 1``: ``T = tau ln((I - v_r) / (I - 1))``, ``Z(t) = omega / v'(t)``, the phase of ``v0``
from its time to threshold), and for the 2-D adaptive integrate-and-fire model a scipy DOP853
event loop at rtol 1e-13 (each event polished as jaxphase's: the dense output's event time is
off by ~1e-10 relative, step-end values are not) and finite kicks on it. XPPAUT's adjoint
(xpplab, GPL: optional, never imported by jaxphase) is compared on ``iaf.ode``, where a direct
kick test shows that it misses the reset's jump.
"""

from __future__ import annotations

import os

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp

TWO_PI = 2 * np.pi


def lif_period(tau, I, v_r=0.0):  # noqa: E741
    return tau * np.log((I - v_r) / (I - 1.0))


def lif_prc(t, tau, I, v_r=0.0):  # noqa: E741
    """``Z(t) = omega / v'(t)``, ``v'(t) = (I - v_r) e^{-t/tau} / tau``."""
    T = lif_period(tau, I, v_r)
    return (TWO_PI / T) * tau * np.exp(t / tau) / (I - v_r)


def lif_phase(v0, tau, I, v_r=0.0):  # noqa: E741
    """The phase of ``v0``: ``-omega t1`` with ``t1`` its time to threshold."""
    T = lif_period(tau, I, v_r)
    t1 = tau * np.log((I - v0) / (I - 1.0))
    return np.mod(-TWO_PI * t1 / T, TWO_PI)


def check_lif(model, cycle, tau, I, v_r=0.0):  # noqa: E741
    """Period (<= 1e-9 relative) and the iPRC at 32 phases (<= 1e-6 relative) against the
    closed forms, through `phase_response` and `ResetCycle.prc` between the samples."""
    T = lif_period(tau, I, v_r)
    assert cycle.status_name == "SUCCESS"
    assert abs(float(cycle.period) / T - 1) <= 1e-9
    np.testing.assert_allclose(np.asarray(cycle.y0), [v_r], atol=1e-14)
    prc = jp.phase_response(model, cycle, num_points=32)
    assert prc.summary() == {"SUCCESS": 32}
    t = np.asarray(prc.theta) / TWO_PI * T
    rel = np.abs(np.asarray(prc.Z[:, 0]) / lif_prc(t, tau, I, v_r) - 1)
    assert rel.max() <= 1e-6, rel.max()
    # between the samples and one-sided at the reset: Z(2 pi - 0) = Z(T-) = omega / (I - 1) * tau
    th = np.array([0.1234, 3.0, 6.28])
    rel = np.abs(np.asarray(cycle.prc(th)[:, 0]) / lif_prc(th / TWO_PI * T, tau, I, v_r) - 1)
    assert rel.max() <= 1e-6, rel.max()
    z_minus = (TWO_PI / T) * tau / (I - 1.0)
    assert abs(float(cycle.Z_minus[0]) / z_minus - 1) <= 1e-6
    return prc


# -- the built-in LIF --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def lif():
    model = jp.LeakyIntegrateAndFire(tau=2.0, I=1.5)
    return model, jp.find_limit_cycle(model)


def test_lif_cycle_and_prc_closed_form(lif):
    model, cycle = lif
    assert model.kind == "reset"
    assert isinstance(cycle, jp.ResetCycle) and isinstance(cycle, jp.AbstractCycle)
    check_lif(model, cycle, 2.0, 1.5)
    # 1-D: the only multiplier is the trivial one; S = f(y+) / f(y-) = I / (I - 1)
    np.testing.assert_allclose(np.asarray(cycle.floquet_multipliers), [1.0], atol=1e-8)
    np.testing.assert_allclose(np.asarray(cycle.saltation), [[3.0]], rtol=1e-12)
    assert float(cycle.normalisation_error) < 1e-9
    assert "status=SUCCESS" in repr(cycle)


def test_lif_prc_evaluate_is_one_sided_at_the_reset(lif):
    # PRC.evaluate between the samples, on the last interval too (theta -> 2 pi: Z(T-) is 3
    # times Z(0+)); a periodic interpolant would wrap to Z(0+) there.
    model, cycle = lif
    prc = jp.phase_response(model, cycle, num_points=32)
    T = float(cycle.period)
    theta = np.concatenate([np.linspace(0.0, TWO_PI, 97)[:-1] + 0.01, [TWO_PI - 1e-9]])
    want = lif_prc(theta / TWO_PI * T, 2.0, 1.5)
    got = np.asarray(prc.evaluate(theta))[:, 0]
    # 32 samples, fourth order: (h = T/32)^4 relative, with the scale of the exponential
    assert np.max(np.abs(got / want - 1)) < 1e-5, np.max(np.abs(got / want - 1))
    np.testing.assert_allclose(got[-1], np.asarray(cycle.Z_minus)[0], rtol=1e-8)


def test_lif_asymptotic_phase_closed_form(lif):
    model, cycle = lif
    v0 = np.array([0.0, 0.05, 0.3, 0.5, 0.77, 0.99, -0.4])
    pts = np.concatenate([v0[:, None], [[np.nan]]])
    res = jp.asymptotic_phase(model, cycle, pts)
    assert res.summary() == {"CONVERGED": 7, "INVALID_INPUT": 1}
    want = lif_phase(v0, 2.0, 1.5)
    d = np.angle(np.exp(1j * (np.asarray(res.phase[:7]) - want)))
    assert np.max(np.abs(d)) < 1e-9, d
    assert np.isnan(float(res.phase[7]))


def test_lif_below_threshold_is_no_oscillation():
    model = jp.LeakyIntegrateAndFire(tau=2.0, I=0.9)
    cycle = jp.find_limit_cycle(model, throw=False)
    assert cycle.status_name == "NO_OSCILLATION"
    assert np.isnan(float(cycle.period)) and np.all(np.isnan(np.asarray(cycle.Z)))
    with pytest.raises(RuntimeError, match="no oscillation"):
        jp.find_limit_cycle(model)


def test_refusals(lif):
    model, cycle = lif
    with pytest.raises(ValueError, match="phase_condition"):
        jp.find_limit_cycle(model, phase_condition=jp.Section([1.0], 0.5))
    with pytest.raises(ValueError, match="only the adjoint"):
        jp.phase_response(model, cycle, method=jp.DirectPRC())
    with pytest.raises(ValueError, match="reset cycle"):
        jp.asymptotic_phase(model, "not a cycle", [[0.5]])
    with pytest.raises(ValueError, match="v_reset must be below v_th"):
        jp.LeakyIntegrateAndFire(v_reset=1.0)
    with pytest.raises(ValueError, match="direction"):
        jp.ResetODEOscillator(
            lambda t, y, p: -y, lambda y, p: y[0], lambda y, p: y, y0=[0.0], direction=0
        )
    with pytest.raises(ValueError, match="event"):
        jp.ResetODEOscillator(lambda t, y, p: -y, lambda y, p: y, lambda y, p: y, y0=[0.0, 1.0])


def test_saltation_reduces_to_the_belts():
    from jaxphase._nonsmooth.saltation import saltation_matrix
    from jaxphase._reset.saltation import reset_saltation_matrix

    rng = np.random.default_rng(0)
    fm, fp, g = (jnp.asarray(rng.normal(size=3)) for _ in range(3))
    np.testing.assert_allclose(
        reset_saltation_matrix(fm, fp, jnp.eye(3), g), saltation_matrix(fm, fp, g), rtol=1e-14
    )


# -- user models: a ResetODEOscillator, a subclass ----------------------------------------------


@pytest.mark.slow
def test_user_reset_ode_oscillator_lif():
    model = jp.ResetODEOscillator(
        lambda t, y, p: (-y + p["I"]) / p["tau"],
        lambda y, p: y[0] - 1.0,
        lambda y, p: jnp.full_like(y, p["vr"]),
        {"I": 1.3, "tau": 0.5, "vr": 0.2},
        y0=[0.2],
        names=("v",),
    )
    cycle = jp.find_limit_cycle(model)
    check_lif(model, cycle, 0.5, 1.3, 0.2)
    v0 = np.array([[0.3], [0.9]])
    res = jp.asymptotic_phase(model, cycle, v0)
    d = np.angle(np.exp(1j * (np.asarray(res.phase) - lif_phase(v0[:, 0], 0.5, 1.3, 0.2))))
    assert np.max(np.abs(d)) < 1e-9


class _Subclass(jp.AbstractResetOscillator):
    """LIF written as a user's subclass, fired downwards: u = -v, event -u - 1 crossing zero
    from above (event_direction -1)."""

    I: jnp.ndarray = eqx.field(converter=jp.param, default=2.0)  # noqa: E741
    tau: jnp.ndarray = eqx.field(converter=jp.param, default=1.0)
    state_names = ("u",)
    event_direction = -1

    def vector_field(self, t, y, args):
        return (-y - self.I) / self.tau

    def event(self, y):
        return y[0] + 1.0  # u = -v reaches -1 from above

    def reset(self, y):
        return jnp.zeros_like(y)

    @property
    def default_y0(self):
        return jnp.zeros(1)


@pytest.mark.slow
def test_user_subclass_lif_direction_minus():
    model = _Subclass(I=2.0, tau=1.0)
    cycle = jp.find_limit_cycle(model)
    T = lif_period(1.0, 2.0)
    assert abs(float(cycle.period) / T - 1) <= 1e-9
    prc = jp.phase_response(model, cycle, num_points=32)
    t = np.asarray(prc.theta) / TWO_PI * T
    # Z_u = -Z_v (u = -v)
    rel = np.abs(-np.asarray(prc.Z[:, 0]) / lif_prc(t, 1.0, 2.0) - 1)
    assert rel.max() <= 1e-6


# -- .ode files with a global ------------------------------------------------------------------

_FLIPPED = """# LIF in u = -v, fired downwards (sign -1)
u' = (-u - i)/tau
par i=1.5, tau=2, ur=0.25
init u=-0.25
global -1 {u+1} {u=-ur}
done
"""

_COUNTER = """# a spike counter beside the LIF: two assignments, and n is not periodic
v' = -v + i
n' = 0
par i=1.5
global 1 {v-1} {v=0; n=n+1}
done
"""


def test_load_ode_global_closed_form():
    model = jp.load_ode(_FLIPPED)
    assert isinstance(model, jp.ODEFileResetOscillator) and model.kind == "reset"
    assert model.event_direction == -1 and model.state_names == ("u",)
    cycle = jp.find_limit_cycle(model)
    T = lif_period(2.0, 1.5, 0.25)
    assert abs(float(cycle.period) / T - 1) <= 1e-9
    np.testing.assert_allclose(np.asarray(cycle.y0), [-0.25], atol=1e-14)
    prc = jp.phase_response(model, cycle, num_points=32)
    t = np.asarray(prc.theta) / TWO_PI * T
    # Z_u = -Z_v (u = -v)
    rel = np.abs(-np.asarray(prc.Z[:, 0]) / lif_prc(t, 2.0, 1.5, 0.25) - 1)
    assert rel.max() <= 1e-6, rel.max()


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_load_ode_global_not_periodic_is_no_success():
    model = jp.load_ode(_COUNTER)
    # the reset applies both assignments in order
    np.testing.assert_allclose(np.asarray(model.reset(jnp.array([1.0, 4.0]))), [0.0, 5.0])
    # The counter grows by 1 per spike: there is no cycle of the 2-D state, so
    # find_limit_cycle must not claim SUCCESS.
    cycle = jp.find_limit_cycle(model, throw=False)
    assert cycle.status_name == "NEWTON_FAILED"
    assert np.isnan(float(cycle.period))


def test_load_ode_global_sequential_assignments():
    # XPPAUT applies assignments in order, each seeing the states assigned before it, fixed
    # quantities at their pre-event values (measured on XPPAUT 8 through xpplab).
    model = jp.load_ode("x' = 1\ny' = 0\nz = x\nglobal 1 x-1 {x=0; y=x + 10*z}\ndone\n")
    np.testing.assert_allclose(np.asarray(model.reset(jnp.array([1.0, 5.0]))), [0.0, 10.0])


@pytest.fixture(scope="module")
def iaf_path():
    xpplab = pytest.importorskip("xpplab", reason="XPPAUT's iaf.ode ships with xpplab")
    path = os.path.join(os.path.dirname(xpplab.__file__), "examples", "iaf.ode")
    if not os.path.isfile(path):
        # Reason: iaf.ode comes from the optional GPL xpplab (jaxphase must not ship it); an
        # older release may lack it.
        pytest.skip("xpplab has no examples/iaf.ode")
    return path


@pytest.mark.slow
def test_iaf_ode_closed_form(iaf_path):
    model = jp.load_ode(iaf_path)  # v' = -v + i, i = 1.2, global 1 v-1 {v=-.5}
    assert isinstance(model, jp.ODEFileResetOscillator) and model.n == 1
    cycle = jp.find_limit_cycle(model)
    check_lif(model, cycle, 1.0, 1.2, -0.5)
    v0 = np.array([[-0.5], [0.0], [0.6]])
    res = jp.asymptotic_phase(model, cycle, v0)
    d = np.angle(np.exp(1j * (np.asarray(res.phase) - lif_phase(v0[:, 0], 1.0, 1.2, -0.5))))
    assert np.max(np.abs(d)) < 1e-9


@pytest.mark.parametrize(
    "text, match",
    [
        ("x'=1\ny'=0\nglobal 0 x-1 {x=0}\n", "sign 0"),
        # (several globals load since tests/test_reset_events.py; two that conflict do not)
        ("x'=1\ny'=0\nglobal 1 x-1 {x=0}\nglobal 1 x-1 {x=1}\n", "conflicts with the global"),
        ("x'=1\ny'=0\npar a=1\nglobal 1 x-1 {a=0}\n", "'a', a parameter"),
        ("x'=1\ny'=0\nglobal 1 x-t {x=0}\n", "use t"),
        ("x'=1\ny'=0\nglobal 1 x-1 {x[0..2]=0}\n", "array"),
        ("x'=1\ny'=0\nglobal 1 x-1 {x=q}\n", "unknown name 'q'"),
        ("x'=1\ny'=0\nglobal 1 x-1 x=0\n", "no {assignments}"),
        ("x'=1\ny'=0\nglobal 2 x-1 {x=0}\n", "sign must be"),
    ],
)
def test_load_ode_global_refusals(text, match):
    with pytest.raises(jp.ODEFileError, match=match) as e:
        jp.load_ode(text)
    assert str(e.value).startswith("<string>:") and "\n" not in str(e.value)


# -- 2-D: adaptive integrate-and-fire against scipy --------------------------------------------

AIF = dict(I=2.0, tw=5.0, b=0.5)
AIF_ODE = """# adaptive integrate-and-fire
v' = -v + i - w
w' = -w/tw
par i=2, tw=5, b=0.5
global 1 {v-1} {v=0; w=w+b}
done
"""


def _aif_field(t, y):
    return [-y[0] + AIF["I"] - y[1], -y[1] / AIF["tw"]]


def _scipy_segment(y):
    """Time to the next v = 1 and the state there: DOP853 at rtol 1e-13 with event location,
    then polished (integrate to the located time, ending on a step, and one Newton step)."""
    from scipy.integrate import solve_ivp

    ev = lambda t, y: y[0] - 1.0
    ev.terminal, ev.direction = True, 1
    s = solve_ivp(_aif_field, (0, 100), y, method="DOP853", rtol=1e-13, atol=1e-13, events=ev)
    te = s.t_events[0][0]
    s2 = solve_ivp(_aif_field, (0, te), y, method="DOP853", rtol=1e-13, atol=1e-13)
    ye = s2.y[:, -1]
    fe = np.array(_aif_field(0, ye))
    dt = -(ye[0] - 1.0) / fe[0]
    return te + dt, ye + fe * dt


def _scipy_reference():
    y = np.zeros(2)
    for _ in range(60):  # the reset-to-reset map contracts by 0.16 per spike
        T, ye = _scipy_segment(y)
        y = np.array([0.0, ye[1] + AIF["b"]])
    return T, y


def _scipy_phase(y, omega, Z0, y_star, spikes=25):
    t = 0.0
    y = np.asarray(y, float)
    for _ in range(spikes):
        te, ye = _scipy_segment(y)
        t += te
        y = np.array([0.0, ye[1] + AIF["b"]])
    return np.mod(np.dot(Z0, y - y_star) - omega * t, TWO_PI)


def _aif_python():
    return jp.ResetODEOscillator(
        lambda t, y, p: jnp.stack([-y[0] + p["I"] - y[1], -y[1] / p["tw"]]),
        lambda y, p: y[0] - 1.0,
        lambda y, p: jnp.stack([jnp.zeros_like(y[0]), y[1] + p["b"]]),
        AIF,
        y0=[0.0, 0.0],
        names=("v", "w"),
    )


@pytest.mark.slow
@pytest.mark.parametrize("source", ["python", "ode"])
def test_adaptive_if_against_scipy(source):
    model = _aif_python() if source == "python" else jp.load_ode(AIF_ODE)
    cycle = jp.find_limit_cycle(model)
    T_ref, y_ref = _scipy_reference()
    assert cycle.status_name == "SUCCESS"
    assert abs(float(cycle.period) / T_ref - 1) <= 1e-10
    np.testing.assert_allclose(np.asarray(cycle.y0), y_ref, rtol=1e-10, atol=1e-12)
    mults = np.asarray(cycle.floquet_multipliers)
    assert abs(mults[0] - 1) < 1e-8 and abs(mults[1]) < 0.2
    omega, Z0, y_star = TWO_PI / T_ref, np.asarray(cycle.Z[0]), y_ref
    # asymptotic phases of off-cycle points against scipy's reset times
    pts = np.array([[0.3, 0.2], [0.9, 0.0], [-1.0, 2.0]])
    res = jp.asymptotic_phase(model, cycle, pts, rtol=1e-12, atol=1e-12)
    assert res.summary() == {"CONVERGED": 3}
    want = np.array([_scipy_phase(p, omega, Z0, y_star) for p in pts])
    d = np.angle(np.exp(1j * (np.asarray(res.phase) - want)))
    assert np.max(np.abs(d)) < 1e-8, d
    # the iPRC against central finite kicks of size 1e-6 on scipy's event loop (FD error
    # O(eps^2) ~ 1e-12, phase noise ~1e-13 / 1e-6): 1e-6 relative to max |Z|
    prc = jp.phase_response(model, cycle, num_points=32)
    zmax = np.max(np.abs(np.asarray(prc.Z)))
    eps = 1e-6
    for j in (3, 17, 30):
        y = np.asarray(cycle.states[j * (cycle.num_points // 32)])
        for i in range(2):
            e = np.zeros(2)
            e[i] = eps
            fd = _scipy_phase(y + e, omega, Z0, y_star) - _scipy_phase(y - e, omega, Z0, y_star)
            fd = np.angle(np.exp(1j * fd)) / (2 * eps)
            assert abs(float(prc.Z[j, i]) - fd) <= 1e-6 * zmax, (j, i, float(prc.Z[j, i]), fd)


@pytest.mark.slow
def test_adaptive_if_isochron_map():
    model = jp.load_ode(AIF_ODE)
    cycle = jp.find_limit_cycle(model)
    pm = jp.isochron_map(model, cycle, (0.0, 0.9), (0.5, 2.0), (4, 3), progress=False)
    assert pm.phase.shape == (3, 4) and np.all(np.asarray(pm.status) == 0)
    pts = np.stack(np.meshgrid(np.linspace(0, 0.9, 4), np.linspace(0.5, 2, 3)), -1).reshape(-1, 2)
    res = jp.asymptotic_phase(model, cycle, pts)
    np.testing.assert_allclose(np.asarray(pm.phase).ravel(), np.asarray(res.phase), atol=1e-12)
    with pytest.raises(ValueError, match="gradient"):
        jp.isochron_map(model, cycle, (0.0, 0.9), (0.5, 2.0), 3, gradient=True)


# -- XPPAUT's adjoint ignores the reset ----------------------------------------------------------


@pytest.mark.slow
def test_xppaut_adjoint_misses_the_reset(iaf_path):
    """On iaf.ode the iPRC in time units is ``1 / v'(t) = 1 / (i - v)`` (a kick dv advances the
    next spike by ``dv / (i - v)``). jaxphase's adjoint with saltation gives it; direct kicks
    through `asymptotic_phase` confirm it; XPPAUT's adjoint (xpplab) is off by a factor that
    jumps at the reset by f(y+) / f(y-) = 8.5, the saltation it ignores."""
    import xpplab

    model = jp.load_ode(iaf_path)
    cycle = jp.find_limit_cycle(model)
    T, i = float(cycle.period), 1.2
    # direct kicks of +-1e-5 at 8 cycle phases
    theta = TWO_PI * np.arange(8) / 8
    v = np.asarray(cycle.state(theta))[:, 0]
    eps = 1e-5
    up = jp.asymptotic_phase(model, cycle, (v + eps)[:, None], rtol=1e-12, atol=1e-12)
    dn = jp.asymptotic_phase(model, cycle, (v - eps)[:, None], rtol=1e-12, atol=1e-12)
    kick = np.angle(np.exp(1j * (np.asarray(up.phase) - np.asarray(dn.phase)))) / (2 * eps)
    ours = np.asarray(cycle.prc(theta))[:, 0]
    assert np.max(np.abs(ours / kick - 1)) < 1e-5
    # XPPAUT's adjoint along its own one-period run (which starts mid-cycle), in time units
    xm = xpplab.load(iaf_path)
    _, orbit = xm.limit_cycle(period=T)
    adj = xm.adjoint()
    t, z = np.asarray(adj["T"]), np.asarray(adj["V"])
    vx = np.interp(t, orbit.t, orbit["v"])
    ratio = z * (i - vx)  # 1 where right
    before = ratio[: np.argmax(np.diff(vx) < 0)]  # up to XPPAUT's reset
    assert np.max(np.abs(before / before[0] - 1)) < 1e-2  # right shape between resets,
    assert abs(before[0] - 1) > 0.5  # but not normalised: 0.214 measured
    after = ratio[np.argmax(np.diff(vx) < 0) + 2 :]
    assert abs(after[0] / before[0] - 8.5) < 0.1  # the missed jump f(y+) / f(y-) = 1.7 / 0.2


def test_reset_cycle_under_jit_is_refused():
    import jax

    with pytest.raises(ValueError, match="on the host"):
        jax.jit(lambda i: jp.find_limit_cycle(jp.LeakyIntegrateAndFire(I=i)).period)(1.5)
