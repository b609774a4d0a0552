"""One verb per concept for the belt in event mode (issue 29): `find_limit_cycle`,
`asymptotic_phase` and `isochron_map` go to the model kind's event-driven kernels, and give
exactly (bit for bit: the same kernels, the same settings) what the kind's own functions give;
the deprecated alias warns; statuses print their names.

The kernels themselves are checked against independent truth (scipy's event-driven DOP853,
finite differences of the event-driven flow) in tests/test_nonsmooth.py, whose fixture now
goes through `find_limit_cycle`.
"""

import diffrax as dfx
import numpy as np
import pytest

import jaxphase as jp

PTS = np.array([[0.5, 0.0], [1.0, 1.0], [1.08, 0.1], [0.9, -0.5], [np.nan, 0.0]])


@pytest.fixture(scope="module")
def belt():
    model = jp.BeltFriction()
    return model, jp.find_limit_cycle(model, num_points=5000)


def test_find_limit_cycle_is_the_hybrid_cycle(belt):
    model, cyc = belt
    assert isinstance(cyc, jp.HybridCycle) and isinstance(cyc, jp.AbstractCycle)
    # the number; the period itself is checked against scipy in test_nonsmooth.py
    assert abs(float(cyc.period) - 1.6136328) < 1e-7
    assert int(cyc.status) == jp.HybridStatus.SUCCESS
    with pytest.warns(DeprecationWarning, match="find_limit_cycle"):
        old = jp.find_hybrid_cycle(model)
    for name in ("period", "states", "Z", "floquet_multipliers", "monodromy", "t_land"):
        np.testing.assert_array_equal(getattr(old, name), getattr(cyc, name), err_msg=name)


def test_asymptotic_phase_is_the_hybrid_phase(belt):
    model, cyc = belt
    new = jp.asymptotic_phase(model, cyc, PTS)
    old = jp.hybrid_phase(model, cyc, PTS)
    assert isinstance(new, jp.HybridPhase) and isinstance(new, jp.AbstractPhaseResult)
    for name in ("phase", "status", "t_land", "x_land"):
        np.testing.assert_array_equal(getattr(new, name), getattr(old, name), err_msg=name)
    assert new.summary() == {"OK": 4, "INVALID_INPUT": 1}
    assert list(np.asarray(new.converged)) == [True] * 4 + [False]
    # a tighter phase_tol tightens the slip arcs' tolerance (min(rtol, phase_tol / 100))
    tight = jp.asymptotic_phase(model, cyc, PTS[:4], phase_tol=1e-11)
    ref = jp.hybrid_phase(model, cyc, PTS[:4], rtol=1e-13, atol=1e-13)
    np.testing.assert_array_equal(tight.phase, ref.phase)
    # and the phases at 1e-11 and 1e-13 agree to the documented 1e-9 rad
    d = np.angle(np.exp(1j * (np.asarray(new.phase[:4]) - np.asarray(ref.phase))))
    assert np.max(np.abs(d)) < 1e-9


def test_isochron_map_is_the_hybrid_map(belt):
    model, cyc = belt
    new = jp.isochron_map(model, cyc, (0.0, 2.0), (-3.0, 3.0), (5, 4), progress=False)
    old = jp.hybrid_phase_map(model, cyc, np.linspace(0, 2, 5), np.linspace(-3, 3, 4))
    assert new.phase.shape == (4, 5)
    np.testing.assert_array_equal(new.phase, old.phase)
    np.testing.assert_array_equal(new.status, old.status)


def test_verbs_refuse_what_does_not_apply(belt):
    model, cyc = belt
    with pytest.raises(ValueError, match="solver"):
        jp.find_limit_cycle(model, solver=dfx.Kvaerno5())
    with pytest.raises(ValueError, match="escape_radius"):
        jp.asymptotic_phase(model, cyc, PTS, escape_radius=5.0)
    with pytest.raises(ValueError, match="hybrid cycle"):
        jp.asymptotic_phase(model, cyc.as_limit_cycle(), PTS)
    with pytest.raises(ValueError, match="cycle.Z"):
        jp.phase_response(model, cyc)
    with pytest.raises(ValueError, match="axes"):
        jp.isochron_map(model, cyc, (0, 2), (-3, 3), 4, gradient=True)


def test_smooth_mode_stays_a_smooth_model():
    model = jp.BeltFriction(mode="smooth")
    assert model.kind == "smooth" and jp.BeltFriction().kind == "hybrid"
    assert model._find_limit_cycle() is NotImplemented
    assert jp.SoftImpactOscillator().kind == "forced" and jp.VanDerPol().kind == "smooth"


def test_statuses_print_their_names(belt, vdp):
    model, cyc = belt
    assert "status=OK" in repr(cyc) and cyc.status_name == "OK"
    _, vcyc = vdp
    r = repr(vcyc)
    assert r.startswith("LimitCycle(period=6.66328685") and "status=SUCCESS" in r, r
    assert "Array(0" not in r
    res = jp.asymptotic_phase(*vdp, np.array([[1.0, 0.5], [np.nan, 0.0]]))
    assert "status={CONVERGED: 1, INVALID_INPUT: 1}" in repr(res)
    ph = jp.asymptotic_phase(model, cyc, PTS)
    assert "status={OK: 4, INVALID_INPUT: 1}" in repr(ph)


def test_one_spelling_of_success():
    enums = (jp.CycleStatus, jp.PhaseStatus, jp.PRCStatus, jp.HybridStatus, jp.ReturnStatus)
    for e in enums:
        assert issubclass(e, jp.StatusEnum), e
        assert e.SUCCESS == 0 and e(0) is e.SUCCESS, e
    # the printed names that files and summaries use are unchanged
    assert [e(0).name for e in enums] == ["SUCCESS", "CONVERGED", "SUCCESS", "OK", "OK"]
    assert jp.PhaseStatus.describe(np.array([0, 0, 4])) == "{CONVERGED: 2, EQUILIBRIUM: 1}"
    assert jp.CycleStatus.describe(np.int64(3)) == "UNSTABLE"
    assert jp.CycleStatus.name_of(77) == "UNKNOWN(77)"
