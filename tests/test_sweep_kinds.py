"""`cycle_sweep`, `cycle_grid` and `phase_function` for every kind of model (issue 29).

A kind with its own cycle kernel (reset, hybrid, map, forced) is swept by continuation over
that kernel (each value from the last good cycle); a kind with its own asymptotic phase gets a
`KernelPhaseFunction` over it. Independent references:

- the leaky integrate-and-fire neuron's closed forms: period ``T = tau ln(I / (I - 1))``
  (threshold 1, reset 0) and phase ``theta(v) = omega tau ln(I / (I - v))`` (the time from the
  reset to ``v``), for the Python model and for an ``.ode`` file with ``global``;
- the belt (event mode): `find_limit_cycle` run alone at each value (the sweep's points must be
  those cycles, not their neighbours'), and the project's period 1.6136328 at the defaults;
- the logistic map's 2-cycle ``x = ((r + 1) +- sqrt((r - 3)(r + 1))) / (2 r)`` with multiplier
  ``4 + 2 r - r^2``, and its fixed point ``1 - 1 / r``;
- a harmonically forced linear oscillator's periodic response (its phasor, exact);
- `asymptotic_phase` at the same states for the phase functions (the same kernel: equal).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp

FLOATS = ("period", "y0", "states", "velocities", "Z", "floquet_multipliers", "monodromy")


def _lif_period(drive, tau):
    return tau * np.log(drive / (drive - 1.0))


def _assert_failed_point_is_nan(sweep, k):
    for name in FLOATS:
        assert np.all(np.isnan(np.asarray(getattr(sweep.cycles, name))[k])), name


def test_lif_sweep_matches_closed_form_and_a_point_below_threshold_fails():
    """The period over the drive I (rtol 1e-9: the reset kernel locates the event to the
    integration tolerance, 1e-10 in the sweep's defaults). I = 0.9 < 1 never fires: its point
    is NO_OSCILLATION with NaN numbers, and the next point continues from the last good one."""
    drive = np.array([1.2, 1.5, 0.9, 2.0, 3.0])
    sw = jp.cycle_sweep(jp.LeakyIntegrateAndFire(tau=2.0), "I", drive)
    assert isinstance(sw.cycles, jp.ResetCycle)
    status = np.asarray(sw.status)
    assert list(status) == [0, 0, jp.CycleStatus.NO_OSCILLATION, 0, 0]
    good = status == 0
    np.testing.assert_allclose(
        np.asarray(sw.period)[good], _lif_period(drive[good], 2.0), rtol=1e-9
    )
    _assert_failed_point_is_nan(sw, 2)
    assert sw.summary() == {"SUCCESS": 4, "NO_OSCILLATION": 1}
    # A point is the cycle find_limit_cycle gives alone with the sweep's settings.
    alone = jp.find_limit_cycle(
        jp.LeakyIntegrateAndFire(tau=2.0, I=2.0), rtol=1e-10, atol=1e-10, num_points=1024
    )
    np.testing.assert_allclose(np.asarray(sw.cycle(3).Z), np.asarray(alone.Z), rtol=1e-12)


def test_lif_grid_matches_closed_form():
    Is, taus = np.array([1.5, 2.0]), np.array([1.0, 2.5])
    sw = jp.cycle_grid(jp.LeakyIntegrateAndFire(), ("I", "tau"), (Is, taus), num_points=64)
    assert sw.period.shape == (2, 2) and sw.values.shape == (2, 2, 2)
    drive, tau = np.meshgrid(Is, taus, indexing="ij")
    np.testing.assert_allclose(np.asarray(sw.period), _lif_period(drive, tau), rtol=1e-9)


IAF = """# leaky integrate-and-fire: tau v' = -v + I, v -> 0 at v = 1
par I=1.5, tau=2
v'=(-v+I)/tau
global 1 v-1 {v=0}
init v=0
done
"""


def test_ode_file_with_global_sweeps_like_the_python_model(tmp_path):
    path = tmp_path / "iaf.ode"
    path.write_text(IAF)
    model = jp.load_ode(str(path))
    assert model.kind == "reset"
    drive = np.array([1.2, 0.9, 1.5])
    sw = jp.cycle_sweep(model, "I", drive, num_points=64)  # XPPAUT's names ignore case
    status = np.asarray(sw.status)
    assert list(status) == [0, jp.CycleStatus.NO_OSCILLATION, 0]
    good = status == 0
    np.testing.assert_allclose(
        np.asarray(sw.period)[good], _lif_period(drive[good], 2.0), rtol=1e-9
    )
    _assert_failed_point_is_nan(sw, 1)
    with pytest.raises(ValueError, match=r"no scalar parameter 'iapp' in its params"):
        jp.cycle_sweep(model, "iapp", [1.0])


def test_lif_phase_function_matches_asymptotic_phase_and_closed_form():
    model = jp.LeakyIntegrateAndFire(tau=2.0, I=1.5)
    cycle = jp.find_limit_cycle(model)
    f = jp.phase_function(model, cycle)
    assert isinstance(f, jp.KernelPhaseFunction) and isinstance(f, jp.AbstractPhaseFunction)
    v = jnp.array([[0.0], [0.3], [0.6], [0.9], [0.999]])
    phase, status = jax.jit(jax.vmap(f))(v)
    ref = jp.asymptotic_phase(model, cycle, v)
    # The same kernel on the same batch: equal.
    np.testing.assert_array_equal(np.asarray(phase), np.asarray(ref.phase))
    np.testing.assert_array_equal(np.asarray(status), np.asarray(ref.status))
    assert np.all(np.asarray(status) == jp.PhaseStatus.CONVERGED)
    # theta(v) = omega * (time from the reset to v); phase_tol 1e-9, measured ~2e-10.
    T = _lif_period(1.5, 2.0)
    closed = 2 * np.pi / T * 2.0 * np.log(1.5 / (1.5 - np.asarray(v)[:, 0]))
    gap = (np.asarray(phase) - closed + np.pi) % (2 * np.pi) - np.pi  # 0 and 2 pi are one phase
    np.testing.assert_array_less(np.abs(gap), 1e-8)
    # One state, eagerly and with f as an argument of a jitted function; the whole record.
    one = f(jnp.array([0.3]))
    assert float(one[0]) == float(phase[1])
    assert float(jax.jit(lambda g, y: g(y)[0])(f, jnp.array([0.3]))) == float(phase[1])
    rec = f.solve(jnp.array([0.3]))
    assert isinstance(rec, jp.AsymptoticPhase) and float(rec.error) < 1e-8
    with pytest.raises(ValueError, match="has no derivative"):
        jax.grad(lambda y: f(y)[0])(jnp.array([0.3]))
    with pytest.raises(ValueError, match=r"shape \(1,\)"):
        f(jnp.array([0.3, 0.1]))


class Logistic(jp.AbstractMap):
    r: jnp.ndarray = eqx.field(converter=jp.param, default=3.2)
    state_names = ("x",)

    def next_state(self, t, y, args):
        return self.r * y * (1 - y)


def test_logistic_two_cycle_sweep_closed_form():
    """Continued with k = 2 past the period doubling at r = 1 + sqrt(6) = 3.449: at r = 3.5
    the 2-cycle exists but is unstable (multiplier -1.25), its point UNSTABLE with the unstable
    cycle's own numbers (as find_limit_cycle returns them). Newton on F^2(x) = x: 1e-12."""
    rs = np.array([3.1, 3.2, 3.3, 3.4, 3.5])
    sw = jp.cycle_sweep(Logistic(), "r", rs, y0=[0.3], period_guess=2)
    assert isinstance(sw.cycles, jp.MapCycle)
    assert list(np.asarray(sw.status)) == [0, 0, 0, 0, jp.CycleStatus.UNSTABLE]
    np.testing.assert_array_equal(np.asarray(sw.period), 2.0)
    root = np.sqrt((rs - 3) * (rs + 1))
    lo, hi = ((rs + 1) - root) / (2 * rs), ((rs + 1) + root) / (2 * rs)
    pts = np.sort(np.asarray(sw.cycles.states)[:, :, 0], axis=1)
    np.testing.assert_allclose(pts, np.stack([lo, hi], 1), rtol=1e-12)
    mult = np.asarray(sw.floquet_multipliers)[:, 0]
    np.testing.assert_allclose(mult.real, 4 + 2 * rs - rs**2, rtol=1e-10, atol=1e-12)


def test_map_sweep_whose_period_changes_pads_with_nan():
    """Without period_guess every value finds its attracting cycle: the fixed point 1 - 1/r
    (k = 1), the 2-cycle, the 4-cycle (checked by iterating F four times); the states are
    padded with NaN rows to the longest cycle."""
    rs = np.array([2.5, 3.2, 3.5])
    sw = jp.cycle_sweep(Logistic(), "r", rs)
    assert list(np.asarray(sw.status)) == [0, 0, 0]
    assert list(np.asarray(sw.period)) == [1.0, 2.0, 4.0]
    x = np.asarray(sw.cycles.states)[:, :, 0]  # (3, 4)
    assert x.shape == (3, 4)
    assert abs(x[0, 0] - (1 - 1 / 2.5)) < 1e-12 and np.all(np.isnan(x[0, 1:]))
    assert np.all(np.isnan(x[1, 2:]))
    y = x[2, 0]
    for _ in range(4):
        y = 3.5 * y * (1 - y)
    assert abs(y - x[2, 0]) < 1e-12 and np.all(np.isfinite(x[2]))


def test_phase_function_refuses_a_map():
    model = Logistic()
    cycle = jp.find_limit_cycle(model, y0=[0.3], period_guess=2)
    with pytest.raises(ValueError, match="phase_function of Logistic.*no asymptotic phase"):
        jp.phase_function(model, cycle)


class ForcedLinear(jp.AbstractForcedOscillator):
    """x'' + 2 zeta x' + x = a cos(W t): the periodic response is Re(a H e^{i W t}),
    H = 1 / (1 - W^2 + 2 i zeta W)."""

    a: jnp.ndarray = eqx.field(converter=jp.param, default=1.0)
    zeta: jnp.ndarray = eqx.field(converter=jp.param, default=0.2)
    forcing_frequency: jnp.ndarray = eqx.field(converter=jp.param, default=1.3)
    state_names = ("x", "v")

    def vector_field(self, t, y, args):
        x, v = y
        force = self.a * jnp.cos(self.forcing_frequency * t)
        return jnp.stack([v, -2 * self.zeta * v - x + force])

    @property
    def default_y0(self):
        return jnp.zeros(2)


@pytest.mark.slow  # ~25 s: three forced orbits, each after a 200-forcing-period transient
def test_forced_sweep_matches_the_phasor():
    """Phase zero of a forced orbit is t = 0: y0 = (Re(a H), Re(i W a H)), to 1e-9 (the
    integration tolerance, 1e-10)."""
    a = np.array([0.5, 1.0, 2.0])
    sw = jp.cycle_sweep(ForcedLinear(), "a", a, num_points=64)
    assert list(np.asarray(sw.status)) == [0, 0, 0]
    W = 1.3
    np.testing.assert_allclose(np.asarray(sw.period), 2 * np.pi / W, rtol=1e-12)
    H = a / (1 - W**2 + 2j * 0.2 * W)
    want = np.stack([H.real, (1j * W * H).real], 1)
    np.testing.assert_allclose(np.asarray(sw.cycles.y0), want, atol=1e-9)


def test_belt_sweep_matches_find_limit_cycle_at_each_value():
    """The belt in event mode over its velocity v: each point is the cycle find_limit_cycle
    finds alone with the same settings (rtol 1e-12: the same event kernel), and v = 0.1 is the
    project's period 1.6136328 (7 digits)."""
    vs = np.array([0.09, 0.1, 0.11])
    sw = jp.cycle_sweep(jp.BeltFriction(), "v", vs)
    assert isinstance(sw.cycles, jp.HybridCycle)
    assert list(np.asarray(sw.status)) == [0, 0, 0]
    assert abs(float(sw.period[1]) - 1.6136328) < 1e-7
    assert float(sw.period[0]) > float(sw.period[1]) > float(sw.period[2])
    for k, v in enumerate(vs):
        alone = jp.find_limit_cycle(
            jp.BeltFriction(v=float(v)), rtol=1e-10, atol=1e-10, num_points=1024
        )
        np.testing.assert_allclose(float(sw.period[k]), float(alone.period), rtol=1e-12)
        np.testing.assert_allclose(
            np.asarray(sw.cycle(k).states), np.asarray(alone.states), rtol=1e-12, atol=1e-14
        )


@pytest.mark.slow  # the event-phase kernel's compile (~20 s cold)
def test_belt_phase_function_matches_asymptotic_phase():
    model = jp.BeltFriction()
    cycle = jp.find_limit_cycle(model, num_points=1024)
    f = jp.phase_function(model, cycle)
    ys = jnp.array([[0.5, 0.0], [0.2, 0.3], [-0.3, 0.1]])
    phase, status = jax.jit(jax.vmap(f))(ys)
    ref = jp.asymptotic_phase(model, cycle, ys)
    np.testing.assert_array_equal(np.asarray(phase), np.asarray(ref.phase))
    np.testing.assert_array_equal(np.asarray(status), np.asarray(ref.status))
    assert np.all(np.asarray(status) == 0)
    assert isinstance(f.solve(ys[0]), jp.HybridPhase)
    # On the cycle: the sample's own phase (the exact landing phase; 1e-8 rad).
    theta = 2 * np.pi * np.arange(0, 1024, 128) / 1024
    on, st = jax.vmap(f)(jnp.asarray(np.asarray(cycle.states)[::128]))
    gap = (np.asarray(on) - theta + np.pi) % (2 * np.pi) - np.pi
    assert np.all(np.asarray(st) == 0) and np.max(np.abs(gap)) < 1e-8


class Hutchinson(jp.AbstractDelayOscillator):
    """x' = a x (1 - x(t - tau)): with s = t / tau it is dx/ds = (a tau) x (1 - x(s - 1)), so
    its period is T(a, tau) = tau T(a tau, 1)."""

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


@pytest.mark.slow  # ~30 s with a cold compile cache: delay cycles by the method of steps
def test_delay_sweep_matches_the_time_scaling():
    sw = jp.cycle_sweep(Hutchinson(), "tau", [1.0, 0.9], rtol=1e-8, num_points=128)
    assert isinstance(sw.cycles, jp.DelayCycle)
    assert list(np.asarray(sw.status)) == [0, 0]
    scaled = jp.find_limit_cycle(Hutchinson(a=1.8), rtol=1e-8, num_points=128)
    # The delay cycles' own verification is to ~1e-8 (rtol); the test allows 1e-7.
    assert abs(float(sw.period[1]) - 0.9 * float(scaled.period)) < 1e-7 * float(sw.period[1])
    with pytest.raises(ValueError, match="phase_function of Hutchinson.*delay model"):
        jp.phase_function(Hutchinson(), scaled)
