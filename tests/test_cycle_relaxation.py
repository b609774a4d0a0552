"""Relaxation and stiff limit cycles, failure statuses and Floquet multipliers below round-off
(issue 11, items 2 and 3).

References are independent of jaxphase: scipy ``solve_ivp`` (Radau, rtol = atol = 1e-12, with
its analytic Jacobian) timing the maxima of x by events, the last two periods agreeing to
~2e-10 relative. The values are stored here; ``test_references_against_scipy`` (slow) recomputes
them. The script is the slow test itself.
"""

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp

# Van der Pol periods, scipy Radau at rtol 1e-12 (event-based, from the maxima of x); mu = 0.01
# from the Poincare-Lindstedt series 2 pi (1 + mu^2/16 - 5 mu^4/3072), next term ~1e-13.
VDP_REF = {
    0.01: 2 * np.pi * (1 + 0.01**2 / 16 - 5 * 0.01**4 / 3072),
    1.0: 6.663286859323172,
    30.0: 50.54368648274368,
    100.0: 162.83707109240981,
    200.0: 323.9160418326933,
    1000.0: 1614.401125815266,
}
# int_0^T div F dt on Van der Pol's cycle (Liouville), scipy Radau with the integral as a state.
VDP_DIV = {1.0: -7.058932808799298, 10.0: -311.8442192862}
FHN_REF = {0.01: 226.6479870918679}  # FitzHugh-Nagumo a = 0.7, b = 0.8, I = 0.5, scipy Radau


def _asymptotic(mu):
    """(3 - 2 ln 2) mu + 7.014 mu^(-1/3): the relaxation period to O(ln mu / mu)."""
    return (3 - 2 * np.log(2)) * mu + 7.014 * mu ** (-1 / 3)


@pytest.mark.parametrize("mu", [0.01, 30.0, 100.0, pytest.param(1000.0, marks=pytest.mark.slow)])
def test_van_der_pol_relaxation_periods(mu):
    # mu = 30 used to stop with NO_OSCILLATION (period -125.6 with throw=False): the sampled
    # period guess was off by 0.02, outside Newton's basin ~1/mu; mu = 1000 needs the stiff
    # fallback (Dopri8 hits max_steps). Shooting at rtol 1e-12 against scipy at 1e-12: 1e-10
    # relative leaves room for both (measured: 4e-12 at mu = 30, 3e-11 at mu = 1000).
    cycle = jp.find_limit_cycle(jp.VanDerPol(mu=mu))
    assert int(cycle.status) == jp.CycleStatus.SUCCESS
    T = float(cycle.period)
    assert abs(T - VDP_REF[mu]) < 1e-10 * VDP_REF[mu], (T, VDP_REF[mu])
    if mu >= 100:  # the asymptotic formula's next term is ~ln(mu)/mu: 0.1 % at mu = 100
        assert abs(T / _asymptotic(mu) - 1) < 1e-3
    assert float(cycle.closure_error) < 1e-8 * (1 + mu)
    # The non-trivial multiplier is far below round-off: from the trace, exact, and tiny.
    assert bool(np.all(np.asarray(cycle.floquet_resolved)))
    assert float(np.real(cycle.floquet_exponents[1])) < 0


def test_explicit_solver_at_its_step_limit_is_a_status():
    model = jp.VanDerPol(mu=1000.0)
    cycle = jp.find_limit_cycle(model, solver=dfx.Dopri8(), throw=False)
    assert int(cycle.status) == jp.CycleStatus.MAX_STEPS
    with pytest.raises(RuntimeError, match="max_steps"):
        jp.find_limit_cycle(model, solver=dfx.Dopri8())


# 30-60 s (Kvaerno5's compile): over the default suite's budget.
@pytest.mark.slow
def test_kvaerno5_default_root_finder_returns_a_status():
    # The issue's input: this raised EquinoxRuntimeError (NaN into a linear solve) instead of
    # returning a status. Now it converges; had it not, it would have to be a status.
    cycle = jp.find_limit_cycle(jp.VanDerPol(mu=100.0), solver=dfx.Kvaerno5(), throw=False)
    assert int(cycle.status) in set(jp.CycleStatus)
    if int(cycle.status) == jp.CycleStatus.SUCCESS:
        assert abs(float(cycle.period) - VDP_REF[100.0]) < 1e-8 * VDP_REF[100.0]


@pytest.mark.slow  # Kvaerno5's compile, 30-60 s
def test_stiff_cycle_whose_monodromy_misses_one_is_shot_again_tighter(monkeypatch):
    """On an autonomous flow a closed orbit always has the multiplier 1: a NOT_PERIODIC there is
    the monodromy's inaccuracy, which on a stiff cycle is far above the orbit's. Van der Pol at
    mu = 100 with Kvaerno5 at rtol = atol = 1e-8 misses 1 by more than TRIVIAL_TOL (the raw
    status, with the re-check switched off, is NOT_PERIODIC); shot again at 1e-10 it is the
    cycle, to the tolerance of that solve (1e-7 relative leaves 10x room over the 1e-8
    measured)."""
    from jaxphase._cycle import find

    model, solver = jp.VanDerPol(mu=100.0), find.stiff_solver()
    cycle = jp.find_limit_cycle(model, rtol=1e-8, atol=1e-8, solver=solver, throw=False)
    assert int(cycle.status) == jp.CycleStatus.SUCCESS
    assert abs(float(cycle.period) / VDP_REF[100.0] - 1) < 1e-7
    assert abs(float(np.real(cycle.floquet_multipliers[0])) - 1) <= jp._cycle.TRIVIAL_TOL
    monkeypatch.setattr(find, "_TIGHTEST", np.inf)  # no re-check: the raw verdict
    raw = jp.find_limit_cycle(model, rtol=1e-8, atol=1e-8, solver=solver, throw=False)
    assert int(raw.status) == jp.CycleStatus.NOT_PERIODIC


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_slow_stuart_landau_from_the_issue():
    # z' = (lam + i omega) z - (1 + i c)|z|^2 z: cycle |z| = sqrt(lam), angular speed
    # omega - c lam, multiplier exp(-2 lam T). With the default 2 pi hint the first window held
    # less than two periods of a still-converging spiral ("no oscillation"); it now grows.
    lam, omega, c = 0.02, 0.3, -2.5

    def sl(t, y, p):
        x, v = y
        r2 = x * x + v * v
        return jnp.stack(
            [lam * x - omega * v - (x - c * v) * r2, omega * x + lam * v - (v + c * x) * r2]
        )

    cycle = jp.find_limit_cycle(jp.ODEOscillator(sl, None, y0=[0.5, 0.1]))
    T = 2 * np.pi / (omega - c * lam)
    assert abs(float(cycle.period) - T) < 1e-9
    assert abs(complex(cycle.floquet_multipliers[1]) - np.exp(-2 * lam * T)) < 1e-9
    np.testing.assert_allclose(np.linalg.norm(cycle.states, axis=1), np.sqrt(lam), atol=1e-10)


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_fitzhugh_nagumo_relaxation():
    eps = 0.01
    cycle = jp.find_limit_cycle(jp.FitzHughNagumo(eps=eps))
    assert int(cycle.status) == jp.CycleStatus.SUCCESS
    assert abs(float(cycle.period) - FHN_REF[eps]) < 1e-9 * FHN_REF[eps]


def test_floquet_below_round_off_from_the_trace():
    # Van der Pol mu = 10: the monodromy's second eigenvalue is round-off (-8.9e-15 before this
    # fix); Liouville gives exp(int div F dt) = exp(-311.84), exponent -16.35. The trace
    # integral against scipy's quadrature of the divergence along the cycle: 1e-8 relative.
    cycle = jp.find_limit_cycle(jp.VanDerPol(mu=10.0))
    div = float(cycle.divergence_integral)
    assert abs(div - VDP_DIV[10.0]) < 1e-8 * abs(VDP_DIV[10.0])
    m2 = complex(cycle.floquet_multipliers[1])
    assert m2.imag == 0 and abs(np.log(m2.real) - VDP_DIV[10.0]) < 1e-7
    kappa = complex(cycle.floquet_exponents[1])
    assert (
        abs(kappa - VDP_DIV[10.0] / float(cycle.period)) < 1e-9 and round(kappa.real, 2) == -16.35
    )
    assert bool(np.all(np.asarray(cycle.floquet_resolved)))


def test_floquet_trace_agrees_with_the_monodromy_where_resolved(vdp):
    # mu = 1: the multiplier 8.597e-4 is well resolved by the monodromy; the trace value (now
    # reported) must agree with its eigenvalue to the monodromy's accuracy (~1e-12 abs).
    _, cycle = vdp
    eig = np.sort(np.abs(np.linalg.eigvals(np.asarray(cycle.monodromy))))[0]
    assert abs(abs(complex(cycle.floquet_multipliers[1])) - eig) < 1e-10
    assert abs(float(cycle.divergence_integral) - VDP_DIV[1.0]) < 1e-9 * abs(VDP_DIV[1.0])


def _hopf_with_contracting(rates):
    """A unit-circle Hopf cycle (period 2 pi) times z_i' = -rate_i z_i: exact multipliers
    exp(-2 * 2 pi), exp(-rate_i * 2 pi)."""
    rates = jnp.asarray(rates, dtype=float)

    def f(t, y, p):
        x, v, z = y[0], y[1], y[2:]
        r2 = x * x + v * v
        return jnp.concatenate([jnp.stack([x - v - x * r2, x + v - v * r2]), -rates * z])

    return jp.ODEOscillator(f, None, y0=[0.7, 0.0] + [0.1] * len(rates))


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_floquet_one_unresolved_recovered_in_three_dimensions():
    # exp(-50 * 2 pi) = 3e-137 is far below round-off; with every other multiplier resolved it
    # is det(M) / (product of the others) = exp(int tr J dt - log exp(-4 pi)).
    cycle = jp.find_limit_cycle(_hopf_with_contracting([50.0]))
    logs = np.asarray(cycle.floquet_log_multipliers)
    assert bool(np.all(np.asarray(cycle.floquet_resolved)))
    assert abs(logs[1].real + 4 * np.pi) < 1e-8
    assert abs(logs[2].real + 100 * np.pi) < 1e-8 * 100 * np.pi


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_floquet_two_unresolved_are_flagged_bounds():
    cycle = jp.find_limit_cycle(_hopf_with_contracting([50.0, 60.0]))
    res = np.asarray(cycle.floquet_resolved)
    mults = np.abs(np.asarray(cycle.floquet_multipliers))
    assert res.tolist() == [True, True, False, False]
    # The flagged entries are an upper bound, not round-off eigenvalues: above the truth...
    assert np.all(mults[2:] > np.exp(-50 * 2 * np.pi)) and np.all(mults[2:] < 1e-9)
    # ...and their product is still known exactly from the trace.
    assert abs(float(cycle.divergence_integral) - (-4 * np.pi - 220 * np.pi)) < 1e-8 * 224 * np.pi


@pytest.mark.slow  # 35 s (suite budget)
def test_long_period_guess_finds_the_minimal_period():
    # Hodgkin-Huxley with period_guess=100 (or an .ode file's `@ total=50`) paired crossings
    # several periods apart and Newton converged to 6 x 14.636 (87.817) with SUCCESS; 50 gave
    # 3 x on older code. The minimal period is checked after shooting (phi_{T/k}(y) = y).
    # Reference 14.6362: scipy DOP853 at 1e-12 (tests/test_zoo.py, 4 decimals there); the two
    # guesses must agree with each other to shooting accuracy (1e-9).
    model = jp.HodgkinHuxley()
    periods = [float(jp.find_limit_cycle(model, period_guess=g).period) for g in (50.0, 100.0)]
    assert abs(periods[0] - 14.6362) < 1e-4 and abs(periods[1] - periods[0]) < 1e-9, periods
    # A guess k periods long on a simple cycle: Van der Pol mu = 1 from 3 x its period.
    cycle = jp.find_limit_cycle(jp.VanDerPol(mu=1.0), period_guess=20.0)
    assert abs(float(cycle.period) - 6.663286859323) < 1e-9


# 84 s on a quiet machine: over the default suite's budget.
@pytest.mark.slow
def test_sweep_geometric_keeps_every_value_cli(tmp_path):
    # The issue's input lost mu = 67, 133, 200 (NaN rows); now every value converges, the last
    # ones with the stiff fallback.
    import json

    from jaxphase.cli import main

    out = tmp_path / "sw"
    rc = main(["sweep", "--name", "mu", "--range", "1", "200", "--num", "4", "--out", str(out)])
    assert rc == 0
    summary = json.loads((out / "sweep.json").read_text())
    assert summary["status"] == {"SUCCESS": 4}
    periods = np.array(summary["columns"]["period"], dtype=float)
    # mu = 200 came back as 2 x 323.9 with SUCCESS before the minimal-period check. The sweep
    # integrates at rtol 1e-10 (newton_tol 1e-9): 1e-8 relative against scipy at 1e-12.
    for mu, T in ((1.0, periods[0]), (200.0, periods[-1])):
        assert abs(T / VDP_REF[mu] - 1) < 1e-8, (mu, T, VDP_REF[mu])


def test_period_guess_and_solver_flags(capsys):
    from jaxphase.cli import main

    assert main(["cycle", "--param", "mu=30", "--period-guess", "5", "--json"]) == 0
    import json

    out = json.loads(capsys.readouterr().out)
    assert abs(out["period"] - VDP_REF[30.0]) < 1e-9 * VDP_REF[30.0]
    assert main(["cycle", "--period-guess", "-1"]) == 2
    assert "--period-guess must be a positive number" in capsys.readouterr().err


@pytest.mark.slow
def test_van_der_pol_every_mu_and_cli_sweep(tmp_path):
    """Every mu of a geometric grid over [0.01, 1000] against scipy, and the CLI sweep over
    [0.1, 1000] returns every value."""
    from scipy.integrate import solve_ivp

    def ref(mu):
        f = lambda t, y: [y[1], mu * (1 - y[0] ** 2) * y[1] - y[0]]
        jac = lambda t, y: [[0, 1], [-2 * mu * y[0] * y[1] - 1, mu * (1 - y[0] ** 2)]]
        ev = lambda t, y: y[1] if y[0] > 0 else 1.0
        ev.direction = -1
        if mu < 0.05:  # Poincare-Lindstedt; next term 193 mu^6 / 884736: 1e-12 at mu = 0.042
            return 2 * np.pi * (1 + mu**2 / 16 - 5 * mu**4 / 3072)
        # The amplitude relaxes like exp(-mu t) for small mu: 8 periods from [2, 0] left the
        # period 7e-9 off at mu = 0.042 (it depends on the amplitude); 50 / mu leaves e^-50.
        T0 = max(2 * np.pi, 1.614 * mu + 2)
        t1 = max(8 * T0, 50 / mu)
        s = solve_ivp(f, (0, t1), [2.0, 0.0], "Radau", jac=jac, rtol=1e-12, atol=1e-12, events=ev)
        return s.t_events[0][-1] - s.t_events[0][-2]

    for mu in np.geomspace(0.01, 1000, 9):
        cycle = jp.find_limit_cycle(jp.VanDerPol(mu=mu))
        assert int(cycle.status) == 0
        assert abs(float(cycle.period) / ref(mu) - 1) < 1e-9, mu
    import json

    from jaxphase.cli import main

    out = tmp_path / "sw"
    args = ["sweep", "--name", "mu", "--range", "0.1", "1000", "--geometric", "--out", str(out)]
    assert main(args) == 0
    summary = json.loads((out / "sweep.json").read_text())
    assert summary["status"] == {"SUCCESS": 30}


@pytest.mark.slow
def test_references_against_scipy():
    from scipy.integrate import solve_ivp

    def run(f, jac, div, y0, t1, ev_fn):
        g = lambda t, y: np.concatenate([f(y[:-1]), [div(y[:-1])]])
        ev = lambda t, y: ev_fn(y[:-1])
        ev.direction = -1
        J = lambda t, y: np.pad(jac(y[:-1]), ((0, 1), (0, 1)))
        s = solve_ivp(g, (0, t1), [*y0, 0.0], "Radau", jac=J, rtol=1e-12, atol=1e-12, events=ev)
        te, ye = s.t_events[0], s.y_events[0]
        return te[-1] - te[-2], ye[-1][-1] - ye[-2][-1]

    for mu, T in VDP_REF.items():
        if mu < 0.1:  # the series value; Radau at 1e-12 over its slow transient is too slow
            continue
        f = lambda y, mu=mu: np.array([y[1], mu * (1 - y[0] ** 2) * y[1] - y[0]])
        jac = lambda y, mu=mu: np.array([[0, 1], [-2 * mu * y[0] * y[1] - 1, mu * (1 - y[0] ** 2)]])
        div = lambda y, mu=mu: mu * (1 - y[0] ** 2)
        ev = lambda y: y[1] if y[0] > 0 else 1.0
        Tr, D = run(f, jac, div, [2.0, 0.0], 10 * max(2 * np.pi, 1.614 * mu + 2), ev)
        assert abs(Tr - T) < 1e-9 * T
        if mu in VDP_DIV:
            assert abs(D - VDP_DIV[mu]) < 1e-8 * abs(D)
    a, b, I = 0.7, 0.8, 0.5  # noqa: E741
    for eps, T in FHN_REF.items():
        f = lambda y, e=eps: np.array([y[0] - y[0] ** 3 / 3 - y[1] + I, e * (y[0] + a - b * y[1])])
        jac = lambda y, e=eps: np.array([[1 - y[0] ** 2, -1], [e, -e * b]])
        div = lambda y, e=eps: 1 - y[0] ** 2 - e * b
        ev = lambda y: (y[0] - y[0] ** 3 / 3 - y[1] + I) if y[0] > 0 else 1.0
        Tr, _ = run(f, jac, div, [-1.0, 1.0], 12 * 3 / eps, ev)
        assert abs(Tr - T) < 1e-9 * T


def test_prc_is_nan_where_the_samples_are_not_a_prc(vdp):
    # A cycle whose adjoint samples miss Z . F = omega by more than 1e-6 serves no PRC (NaN),
    # never a wrong one; the threshold is the field's.
    _, cycle = vdp
    th = np.linspace(0.0, 6.0, 5)
    assert float(cycle.normalisation_error) < 1e-9
    assert np.all(np.isfinite(np.asarray(cycle.prc(th))))
    bad = eqx.tree_at(lambda c: c.normalisation_error, cycle, jnp.asarray(2e-6))
    assert np.all(np.isnan(np.asarray(bad.prc(th))))
    assert np.all(np.isnan(np.asarray(jax.jit(lambda c: c.prc(th))(bad))))
    phase, _ = jp.phase_estimate(bad, np.asarray(cycle.state(th)) + 0.01)
    assert np.all(np.isnan(np.asarray(phase)))


@pytest.mark.slow  # ~1 min: the stiff fallback's first compile
def test_relaxation_cycle_prc_not_served_but_phase_right_and_autodiff_prc_right():
    # Van der Pol mu = 100: 8192 uniform phase samples do not resolve the jumps, and the cycle's
    # adjoint samples miss the normalisation by 1e7. prc() is NaN; asymptotic_phase, which
    # does not need them, stays right (on-cycle points: their own phase, to its error bound).
    m = jp.VanDerPol(100.0)
    cycle = jp.find_limit_cycle(m)
    assert float(cycle.normalisation_error) > 1e-6
    th = np.linspace(0.0, 2 * np.pi, 9)[:-1]
    assert np.all(np.isnan(np.asarray(cycle.prc(th))))
    res = jp.asymptotic_phase(m, cycle, np.asarray(cycle.state(th)))
    assert np.all(np.asarray(res.status) == jp.PhaseStatus.CONVERGED)
    d = (np.asarray(res.phase) - th + np.pi) % (2 * np.pi) - np.pi
    assert np.all(np.abs(d) <= np.asarray(res.error))

    # The default AdjointPRC rides on the same samples: every phase NOT_NORMALISED (NaN), never
    # a wrong Z. AutodiffPRC (a monodromy from each phase, no interpolant) is a PRC, checked
    # against central differences of the exact asymptotic phase after kicks of +-1e-5: their
    # noise is ~phase_tol / 1e-5 = 1e-4 rad per unit state (measured: 8e-6), max |Z| = 5.8.
    adj = jp.phase_response(m, cycle, num_points=64)
    assert np.all(np.asarray(adj.status) == jp.PRCStatus.NOT_NORMALISED)
    assert np.all(np.isnan(np.asarray(adj.Z)))
    prc = jp.phase_response(m, cycle, num_points=256, method=jp.AutodiffPRC())
    assert np.all(np.asarray(prc.status) == jp.PRCStatus.SUCCESS)
    Z = np.asarray(prc.evaluate(th))
    for i in range(2):
        r = jp.finite_phase_response(m, cycle, jp.Kick(i), np.array([-1e-5, 1e-5]), theta=th)
        ok = np.all(np.asarray(r.status) == 0, axis=1)
        assert ok.sum() >= 6  # (the kicks at the jumps' phases may not converge: a status)
        fd = (np.asarray(r.shift)[:, 1] - np.asarray(r.shift)[:, 0]) / 2e-5
        np.testing.assert_allclose(Z[ok, i], fd[ok], rtol=0, atol=2e-4)
