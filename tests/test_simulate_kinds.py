"""`jp.simulate` of models with events: every reset applied (jaxphase/_reset/simulate.py), the
belt in event mode through `hybrid_simulate` (jaxphase/_nonsmooth/simulate.py).

Truths:

- The leaky integrate-and-fire closed form: from ``v0 < 1``, ``v(t) = I - (I - v0) e^{-t/tau}``
  until ``t_1 = tau ln((I - v0) / (I - 1))``, then ``v(t) = I (1 - e^{-(t - t_k)/tau})`` with
  resets ``t_k = t_1 + (k - 1) T``, ``T = tau ln(I / (I - 1))``. Tolerance 1e-9 absolute
  (measured 4.8e-11 at the default rtol 1e-10: the samples are step-end values, the event times
  Newton-polished; an output time within ~1e-9 of a reset would be on either side, and the
  grids here stay > 1e-6 away).
- A sawtooth ``x' = 1``, ``x -> 0`` at ``x = 1`` (a translation: Dopri8 and the event location
  are exact to rounding), sampled at the reset times themselves: the post-reset state (the
  documented side).
- A user model with two resets (an adaptive integrate-and-fire neuron whose adaptation is cut
  at mid-ramp, as tests/test_reset_events.py) against a scipy DOP853 event loop at rtol 1e-12
  (events polished as jaxphase's), sampled by solve_ivp from the last reset: 1e-8 (the two
  solvers' errors over ~6 periods, measured 8.7e-13, with margin).
- The belt in event mode: equal (bit for bit) to `hybrid_simulate` with the same settings, and
  a point on its cycle (`find_limit_cycle`, the event-driven kernel) comes back after one
  period to 1e-8 (measured 5e-9 at phase zero, the cycle's own period error times the slip
  acceleration ~100; 7e-15 on the stick set).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp
from jaxphase._reset.simulate import reset_simulate


def lif_closed(ts, v0, tau, I):  # noqa: E741
    """The LIF trajectory from ``v0 < 1`` (reset to 0 at 1): the closed form above."""
    T = tau * np.log(I / (I - 1.0))
    t1 = tau * np.log((I - v0) / (I - 1.0))
    k = np.floor((ts - t1) / T)
    tk = t1 + k * T
    return np.where(ts < t1, I - (I - v0) * np.exp(-ts / tau), I * (1 - np.exp(-(ts - tk) / tau)))


def _reset_times(v0, tau, I, t1):  # noqa: E741
    T = tau * np.log(I / (I - 1.0))
    first = tau * np.log((I - v0) / (I - 1.0))
    return first + T * np.arange(int((t1 - first) / T) + 1)


@pytest.fixture(scope="module")
def lif():
    return jp.LeakyIntegrateAndFire(tau=2.0, I=1.5)


def test_lif_simulate_closed_form(lif):
    """The issue's case (v climbed to 1.49 without firing): from below threshold (v0 = -0.5, 0)
    and from the middle (0.5), batched as (3, 1); several resets within [0, 40]."""
    tau, I = 2.0, 1.5  # noqa: E741
    v0s = np.array([[-0.5], [0.0], [0.5]])
    sim = jp.simulate(lif, v0s, t1=40.0, num_samples=801)
    assert sim.ys.shape == (3, 801, 1) and sim.ok.shape == (3,)
    assert bool(np.all(sim.ok))
    ts = np.asarray(sim.ts)
    for i, v0 in enumerate(v0s[:, 0]):
        resets = _reset_times(v0, tau, I, 40.0)
        assert resets.size >= 17  # T = 2 ln 3 = 2.197: ~18 resets
        gap = np.min(np.abs(ts[:, None] - resets[None]))
        assert gap > 1e-6  # no output time near a reset (there the side is the rounding's)
        err = np.max(np.abs(np.asarray(sim.ys[i, :, 0]) - lif_closed(ts, v0, tau, I)))
        assert err <= 1e-9, (v0, err)
    assert float(np.max(sim.ys)) < 1.0  # never past the threshold
    # nested batch axes, and t0 != 0 (an autonomous flow: the same trajectory shifted)
    sim2 = jp.simulate(lif, v0s.reshape(1, 3, 1), t0=3.0, t1=43.0, num_samples=801)
    assert sim2.ys.shape == (1, 3, 801, 1)
    np.testing.assert_allclose(sim2.ys[0], sim.ys, rtol=0, atol=1e-9)


def test_lif_simulate_failures(lif):
    """Never a silent wrong state: more resets than allowed, a non-finite start: ``ok`` False,
    NaN from the failing segment on, the samples before it kept (and right)."""
    tau, I = 2.0, 1.5  # noqa: E741
    ts = jnp.linspace(0.0, 40.0, 801)
    y0s = np.array([[0.0], [np.nan], [0.5]])
    # max_steps as jp.simulate's default: the same compiled kernel as the test above
    ys, ok, events = reset_simulate(lif, y0s, ts, rtol=1e-10, atol=1e-10, max_steps=1_000_000)
    assert list(np.asarray(ok)) == [True, False, True]
    assert bool(np.all(np.isnan(ys[1])))
    assert list(np.asarray(events)) == [
        _reset_times(0.0, tau, I, 40.0).size,
        0,
        _reset_times(0.5, tau, I, 40.0).size,
    ]
    ys, ok, events = reset_simulate(
        lif, y0s[[0]], ts, rtol=1e-10, atol=1e-10, max_steps=1_000_000, max_events=3
    )
    assert not bool(ok[0]) and int(events[0]) == 4
    t4 = _reset_times(0.0, tau, I, 40.0)[3]  # the fourth reset's time: NaN from its segment on
    t3 = _reset_times(0.0, tau, I, 40.0)[2]
    t = np.asarray(ts)
    before = t < t3
    np.testing.assert_allclose(ys[0, before, 0], lif_closed(t[before], 0.0, tau, I), atol=1e-9)
    assert bool(np.all(np.isnan(ys[0, t >= t4, 0])))
    with pytest.raises(ValueError, match="forward only"):
        jp.simulate(lif, [0.0], t0=5.0, t1=0.0)
    with pytest.raises(ValueError, match="args does not apply"):
        jp.simulate(lif, [0.0], t1=5.0, args=1.0)


ODE_LIF = """# a leaky integrate-and-fire neuron as an XPPAUT file
par i=1.5, tau=2
v'=(-v+i)/tau
global 1 {v-1} {v=0}
init v=0
done
"""


def test_ode_file_global_simulate():
    """An .ode model with ``global`` (a user model, first-class): the same closed form."""
    model = jp.load_ode(ODE_LIF)
    sim = jp.simulate(model, [[0.0], [0.5]], t1=40.0, num_samples=801)
    assert bool(np.all(sim.ok))
    ts = np.asarray(sim.ts)
    for i, v0 in enumerate((0.0, 0.5)):
        err = np.max(np.abs(np.asarray(sim.ys[i, :, 0]) - lif_closed(ts, v0, 2.0, 1.5)))
        assert err <= 1e-9, (v0, err)


class Sawtooth(jp.AbstractResetOscillator):
    state_names = ("x",)

    def vector_field(self, t, y, args):
        return jnp.ones_like(y)

    def event(self, y):
        return y[0] - 1.0

    def reset(self, y):
        return jnp.zeros_like(y)


def test_state_at_a_reset_time_is_after_it():
    """Output times at the resets (t = 1, 2, 3, ...: exact for a translation) get ``y+``."""
    sim = jp.simulate(Sawtooth(), [0.0], t1=3.5, num_samples=8)  # t = 0, 0.5, ..., 3.5
    assert bool(sim.ok)
    np.testing.assert_allclose(sim.ys[:, 0], [0, 0.5] * 4, rtol=0, atol=1e-13)


# -- two resets against scipy ------------------------------------------------------------------

AIF2 = dict(I=2.0, tw=5.0, a=0.5, c=0.8)
LEVELS = (1.0, 0.5)


def _aif2_field(t, y):
    return [-y[0] + AIF2["I"] - y[1], -y[1] / AIF2["tw"]]


def _aif2_reset(k, y):
    return np.array([0.0, y[1] + AIF2["a"]]) if k == 0 else np.array([y[0], AIF2["c"] * y[1]])


class TwoResetAIF(jp.AbstractResetOscillator):
    """v -> 0, w -> w + a at v = 1 (event 0); w -> c w at v = 1/2 (event 1, leaves v there)."""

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


def _scipy_trajectory(y0, ts):
    """States at ``ts`` of a DOP853 event loop at rtol 1e-12: each event polished (integrated
    to the located time, ending on a step, one Newton step), each sample integrated from the
    last reset's state."""
    from scipy.integrate import solve_ivp

    tol = dict(method="DOP853", rtol=1e-12, atol=1e-12)
    t, y = 0.0, np.asarray(y0, float)
    starts = []  # (time, post-reset state) of each segment
    while t < ts[-1]:
        starts.append((t, y))
        evs = []
        for lv in LEVELS:
            on = abs(y[0] - lv) < 1e-9  # jaxphase's rule: a start on a surface does not fire it
            e = lambda s, z, lv=lv, on=on: 1.0 if on else z[0] - lv
            e.terminal, e.direction = True, 1
            evs.append(e)
        s = solve_ivp(_aif2_field, (0, ts[-1] - t), y, events=evs, **tol)
        times = [te[0] if te.size else np.inf for te in s.t_events]
        k = int(np.argmin(times))
        if not np.isfinite(times[k]):
            break
        te = times[k]
        ye = solve_ivp(_aif2_field, (0, te), y, **tol).y[:, -1]
        fe = np.array(_aif2_field(0, ye))
        dt = -(ye[0] - LEVELS[k]) / fe[0]
        t, y = t + te + dt, _aif2_reset(k, ye + fe * dt)
    out = []
    for tj in ts:
        t_s, y_s = [st for st in starts if st[0] <= tj][-1]
        out.append(y_s if tj == t_s else solve_ivp(_aif2_field, (0, tj - t_s), y_s, **tol).y[:, -1])
    return np.array(out), len(starts) - 1


@pytest.mark.slow  # (~21 s cold: the several-events kernel's compilation)
def test_two_resets_against_scipy():
    model = TwoResetAIF()
    ts = np.linspace(0.0, 12.0, 61)
    y0s = np.array([[0.0, 0.0], [0.7, 0.3]])
    sim = jp.simulate(model, y0s, t1=12.0, num_samples=61, rtol=1e-12, atol=1e-12)
    assert bool(np.all(sim.ok))
    for i in range(2):
        ref, num_resets = _scipy_trajectory(y0s[i], ts)
        assert num_resets >= 10  # both events fire several times
        err = np.max(np.abs(np.asarray(sim.ys[i]) - ref))
        assert err <= 1e-8, (i, err)


# -- the belt in event mode -------------------------------------------------------------------


def test_belt_event_mode_is_hybrid_simulate():
    """Not the Filippov field under a plain solver: the run of `hybrid_simulate` with the same
    settings, bit for bit (from slip on either side and from the stick set)."""
    model = jp.BeltFriction()
    y = np.array([[1.0, 1.0], [0.9, -0.5], [1.05, 0.1]])
    sim = jp.simulate(model, y, t1=5.0, num_samples=401)
    assert bool(np.all(sim.ok))
    run = jp.hybrid_simulate(
        model,
        y,
        5.0,
        ts=sim.ts,
        rtol=1e-10,
        atol=1e-10,
        max_segments=100_000,
        escape_amplitude=np.inf,
    )
    assert bool(np.all(np.asarray(run.status) == 0)) and bool(np.all(run.num_events >= 3))
    assert np.array_equal(np.asarray(run.ys), np.asarray(sim.ys))
    # stuck samples move with the belt exactly (the Filippov field under diffrax does not stick)
    assert int(np.sum(np.asarray(sim.ys[..., 1]) == float(model.v))) > 100
    # the smooth mode stays an ODE for diffrax
    smooth = jp.BeltFriction(mode="smooth", eps=1e-2)
    none = smooth._simulate(y, sim.ts, args=None, solver=None, rtol=1e-8, atol=1e-8, max_steps=9)
    assert none is NotImplemented


@pytest.mark.slow  # (~45 s cold: the hybrid cycle's kernels)
def test_belt_event_mode_returns_on_its_cycle():
    """A point on the belt's cycle (`find_limit_cycle`, event-driven) comes back after one
    period to 1e-8."""
    model = jp.BeltFriction()
    cycle = jp.find_limit_cycle(model)
    assert int(cycle.status) == 0
    T = float(cycle.period)
    M = cycle.states.shape[0]
    # phase zero (slip, x maximal), two more slip points and two on the stick set
    y = np.asarray(cycle.states)[[0, M // 100, M // 30, M // 3, int(0.99 * M)]]
    sim = jp.simulate(model, y, t1=T, num_samples=401, rtol=1e-12, atol=1e-12)
    assert bool(np.all(sim.ok))
    err = np.max(np.abs(np.asarray(sim.ys[:, -1]) - y), axis=1)
    assert err.max() <= 1e-8, err


@pytest.mark.slow  # (a second compilation of the reset kernel, for max_steps)
def test_reset_simulate_solver_failure(lif):
    """A segment that runs out of steps: ``ok`` False and NaN, not a state."""
    ts = jnp.linspace(0.0, 40.0, 801)
    ys, ok, _ = reset_simulate(lif, np.zeros((1, 1)), ts, rtol=1e-10, atol=1e-10, max_steps=2)
    assert not bool(ok[0]) and bool(np.all(np.isnan(ys[0])))


@pytest.mark.slow  # (a traced compilation of the reset kernel, ~25 s cold)
def test_lif_simulate_under_vmap_of_a_parameter(lif):
    """`jax.vmap` over the drive (coming-from-xppaut.md's recipe for a range of runs): each
    run through its resets, against the closed form (1e-9)."""
    import equinox as eqx
    import jax

    drives = jnp.array([1.5, 2.0])
    run = lambda d: jp.simulate(eqx.tree_at(lambda m: m.I, lif, d), [0.0], 10.0, num_samples=101)
    sim = jax.vmap(run)(drives)
    assert bool(jnp.all(sim.ok))
    ts = np.linspace(0.0, 10.0, 101)
    for k, I in enumerate(np.asarray(drives)):  # noqa: E741
        err = np.max(np.abs(np.asarray(sim.ys[k, :, 0]) - lif_closed(ts, 0.0, 2.0, I)))
        assert err <= 1e-9, (I, err)
