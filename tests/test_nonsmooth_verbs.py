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
    assert int(cyc.status) == jp.CycleStatus.SUCCESS and cyc.status_enum is jp.CycleStatus


def test_asymptotic_phase_is_the_hybrid_phase(belt):
    model, cyc = belt
    new = jp.asymptotic_phase(model, cyc, PTS)
    assert isinstance(new, jp.HybridPhase) and isinstance(new, jp.AbstractPhaseResult)
    assert new.summary() == {"CONVERGED": 4, "INVALID_INPUT": 1}
    assert list(np.asarray(new.converged)) == [True] * 4 + [False]
    # a tighter phase_tol tightens the slip arcs' tolerance (min(rtol, phase_tol / 100)) ...
    tight = jp.asymptotic_phase(model, cyc, PTS[:4], phase_tol=1e-11)
    ref = jp.asymptotic_phase(model, cyc, PTS[:4], rtol=1e-13, atol=1e-13)
    np.testing.assert_array_equal(tight.phase, ref.phase)
    # ... and the phases at 1e-11 and 1e-13 agree to the documented 1e-9 rad
    d = np.angle(np.exp(1j * (np.asarray(new.phase[:4]) - np.asarray(ref.phase))))
    assert np.max(np.abs(d)) < 1e-9
    # the kind's options pass through the verb
    short = jp.asymptotic_phase(model, cyc, np.array([[1.0, 0.1], [1.0, 1.0]]), t_max=1e-3)
    assert short.summary() == {"CONVERGED": 1, "MAX_TIME": 1}  # (1, v) starts stuck; (1, 1) slips
    with pytest.raises(TypeError, match="capture_radius"):
        jp.asymptotic_phase(*_vdp_small(), PTS[:1, :], capture_radius=0.1)


def _vdp_small():
    # the options check runs before any kernel: no cycle computation needed
    model = jp.VanDerPol()
    return model, None


def test_isochron_map_is_the_hybrid_map(belt):
    model, cyc = belt
    new = jp.isochron_map(model, cyc, (0.0, 2.0), (-3.0, 3.0), (5, 4), progress=False)
    assert new.phase.shape == (4, 5)
    # a non-uniform grid: the same points give the same phases
    xs, ys = np.array([0.0, 0.5, 1.0, 1.5, 2.0]), np.array([-3.0, -1.0, 1.0, 3.0])
    grid = jp.isochron_map(model, cyc, grid=(xs, ys), progress=False)
    np.testing.assert_array_equal(grid.phase, new.phase)
    odd = jp.isochron_map(model, cyc, grid=(np.array([0.9, 1.0, 1.08]), ys[:2]), progress=False)
    direct = jp.asymptotic_phase(model, cyc, np.array([[1.08, -1.0]]))
    np.testing.assert_array_equal(odd.phase[1, 2], direct.phase[0])
    with pytest.raises(ValueError, match="not both"):
        jp.isochron_map(model, cyc, (0, 2), (-3, 3), grid=(xs, ys))
    with pytest.raises(ValueError, match="increasing"):
        jp.isochron_map(model, cyc, grid=(xs[::-1], ys))


def test_belt_phases_carry_phase_status(belt, tmp_path):
    """The belt's phases and maps carry `PhaseStatus` (chattering is MAX_SEGMENTS = 8, not
    SOLVER_FAILED), its cycle `CycleStatus`; an event-map checkpoint from before issue 29
    (format 2, HybridStatus codes with MAX_SEGMENTS = 6 = PhaseStatus's OTHER_ATTRACTOR) is
    recomputed, not read."""
    import json

    from jaxphase import _checkpoint as ck
    from jaxphase._files import save_npz

    model, cyc = belt
    assert cyc.status_enum is jp.CycleStatus and jp.HybridCycle.status_enum is jp.CycleStatus
    y = np.array([[0.0, 3.0], [2.0, -3.0], [1.0, 1.0]])  # the first two cross before landing
    ph = jp.asymptotic_phase(model, cyc, y, max_segments=1)
    assert ph.status_enum is jp.PhaseStatus
    assert ph.summary() == {"MAX_SEGMENTS": 2, "CONVERGED": 1}
    xs, ys = np.array([0.0, 1.0, 2.0]), np.array([-3.0, 1.0, 3.0])
    folder = str(tmp_path / "map")
    kw = dict(grid=(xs, ys), progress=False, max_segments=1, checkpoint_dir=folder)
    pm = jp.isochron_map(model, cyc, **kw)
    st = np.asarray(pm.status)
    assert set(np.unique(st).tolist()) == {0, 8}, st  # some land at once, some chatter
    n8 = int(np.sum(st == 8))
    assert pm.meta["hybrid_status"] == {"OK": st.size - n8, "MAX_SEGMENTS": n8}
    # an old chunk of this sweep: format 2, MAX_SEGMENTS written as 6
    fn = ck.chunk_path(folder, 0)
    with np.load(fn) as d:
        meta, phase = json.loads(str(d["meta"])), d["phase"]
    old = np.where(st.ravel() == 8, 6, st.ravel()).astype(np.int64)
    meta.pop("status_codes")
    meta.update(format=2, sha256=ck._checksum(phase, old))
    save_npz(fn, phase=phase, status=old, meta=np.asarray(json.dumps(meta)))
    with pytest.warns(ck.CheckpointWarning, match="format 2"):
        again = jp.isochron_map(model, cyc, **kw)
    assert again.meta["chunks"]["rejected"] == 1 and again.meta["chunks"]["computed"] == 1
    np.testing.assert_array_equal(np.asarray(again.status), st)
    np.testing.assert_array_equal(np.asarray(again.phase), np.asarray(pm.phase))


# -- the deprecated aliases: each warns, naming the new call, and gives the new call's result --


def test_deprecated_find_hybrid_cycle(belt):
    model, cyc = belt
    with pytest.warns(DeprecationWarning, match="find_limit_cycle"):
        old = jp.find_hybrid_cycle(model)
    for name in ("period", "states", "Z", "floquet_multipliers", "monodromy", "t_land"):
        np.testing.assert_array_equal(getattr(old, name), getattr(cyc, name), err_msg=name)


def test_deprecated_hybrid_phase(belt):
    model, cyc = belt
    with pytest.warns(DeprecationWarning, match=r"asymptotic_phase"):
        old = jp.hybrid_phase(model, cyc, PTS)
    new = jp.asymptotic_phase(model, cyc, PTS)
    for name in ("phase", "status", "t_land", "x_land"):
        np.testing.assert_array_equal(getattr(old, name), getattr(new, name), err_msg=name)
    # the old rtol/atol are the slip arcs' own: rtol=1e-13 is phase_tol=1e-11 in the verb
    with pytest.warns(DeprecationWarning):
        old = jp.hybrid_phase(model, cyc, PTS[:4], rtol=1e-13, atol=1e-13, max_segments=1)
    new = jp.asymptotic_phase(model, cyc, PTS[:4], phase_tol=1e-11, max_segments=1)
    np.testing.assert_array_equal(old.phase, new.phase)
    np.testing.assert_array_equal(old.status, new.status)
    # still importable by name, but not in the namespace a newcomer reads
    from jaxphase import hybrid_phase  # noqa: F401

    assert "hybrid_phase" not in dir(jp) and "asymptotic_phase" in dir(jp)


def test_deprecated_hybrid_phase_map(belt):
    model, cyc = belt
    xs, ys = np.linspace(0, 2, 5), np.array([-3.0, -0.5, 0.0, 3.0])
    with pytest.warns(DeprecationWarning, match=r"isochron_map\(model, cycle, grid="):
        old = jp.hybrid_phase_map(model, cyc, xs, ys)
    new = jp.isochron_map(model, cyc, grid=(xs, ys), progress=False)
    np.testing.assert_array_equal(new.phase, old.phase)
    np.testing.assert_array_equal(new.status, old.status)


def test_deprecated_type_aliases():
    with pytest.warns(DeprecationWarning, match="jaxtyping"):
        f = jp.Float
    import jaxtyping

    assert f is jaxtyping.Float and "Float" not in dir(jp)
    from jaxphase._deprecated import DEPRECATED

    for name in DEPRECATED:  # importable, not listed
        assert callable(getattr(jp, name)) and name not in dir(jp), name
    with pytest.raises(AttributeError):
        jp.no_such_name  # noqa: B018


def test_verbs_refuse_what_does_not_apply(belt):
    model, cyc = belt
    with pytest.raises(ValueError, match="solver"):
        jp.find_limit_cycle(model, solver=dfx.Kvaerno5())
    with pytest.raises(ValueError, match="escape_radius"):
        jp.asymptotic_phase(model, cyc, PTS, escape_radius=5.0)
    with pytest.raises(ValueError, match="hybrid cycle"):
        jp.asymptotic_phase(model, cyc.as_limit_cycle(), PTS)
    with pytest.raises(ValueError, match="only the adjoint"):
        jp.phase_response(model, cyc, method=jp.DirectPRC())
    with pytest.raises(ValueError, match="devices"):
        jp.phase_response(model, cyc, devices="all")
    with pytest.raises(ValueError, match="gradient does not apply to BeltFriction in event mode"):
        jp.isochron_map(model, cyc, (0, 2), (-3, 3), 4, gradient=True)
    with pytest.raises(ValueError, match="axes does not apply"):
        jp.isochron_map(model, cyc, (0, 2), (-3, 3), 4, axes=(1, 0))
    # an option that is neither the verb's nor the kind's: one line naming it and the kind
    with pytest.raises(ValueError, match="option 'capture_radius' is not supported by Belt"):
        jp.asymptotic_phase(model, cyc, PTS, capture_radius=0.1)


def test_smooth_mode_stays_a_smooth_model():
    model = jp.BeltFriction(mode="smooth")
    assert model.kind == "smooth" and jp.BeltFriction().kind == "hybrid"
    assert model._find_limit_cycle() is NotImplemented
    assert jp.SoftImpactOscillator().kind == "forced" and jp.VanDerPol().kind == "smooth"


def test_statuses_print_their_names(belt, vdp):
    model, cyc = belt
    assert "status=SUCCESS" in repr(cyc) and cyc.status_name == "SUCCESS"
    _, vcyc = vdp
    r = repr(vcyc)
    assert r.startswith("LimitCycle(period=6.66328685") and "status=SUCCESS" in r, r
    assert "Array(0" not in r
    res = jp.asymptotic_phase(*vdp, np.array([[1.0, 0.5], [np.nan, 0.0]]))
    assert "status={CONVERGED: 1, INVALID_INPUT: 1}" in repr(res)
    ph = jp.asymptotic_phase(model, cyc, PTS)
    assert "status={CONVERGED: 4, INVALID_INPUT: 1}" in repr(ph)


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


# -- phase_response: the hybrid iPRC as a PRC that jumps at the events ---------------------------


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def test_phase_response_is_the_cycle_iprc_piecewise(belt):
    """`phase_response` returns the cycle's adjoint iPRC (its own samples where num_points
    divides the cycle's), and `PRC.evaluate` is piecewise between the event phases: at the
    cycle's 5000 phases the 250-point interpolant meets the cycle's adjoint samples to its
    fourth-order error, while a periodic interpolant across the jumps is off by O(|Z|)."""
    model, cyc = belt
    prc = jp.phase_response(model, cyc, num_points=250)
    assert prc.method == "hybrid-adjoint" and prc.summary() == {"SUCCESS": 250}
    assert float(prc.normalisation_error) < 1e-8  # Z . F = omega (measured 1.7e-9)
    np.testing.assert_array_equal(prc.Z, cyc.Z[::20])
    jt = np.asarray(cyc.jumps.theta)
    events = jt[np.isfinite(jt)]
    assert events.size == int(cyc.num_arcs) + 1 == 2  # the release and the landing
    np.testing.assert_allclose(events[1], float(cyc.theta_land), atol=1e-12)
    # Interpolation error at h = 2 pi / 250 (measured 1.8e-4 next to the landing, 4.5e-6 of
    # max |Z| = 39.5; it falls 15x per halving of h: fourth order, nothing smeared).
    Zc = np.asarray(cyc.Z)
    err = np.abs(np.asarray(prc.evaluate(cyc.theta)) - Zc)
    assert err.max() < 1e-5 * np.abs(Zc).max(), err.max()
    naive = jp._interp.hermite(prc.Z, prc.dZ, cyc.theta)
    assert np.abs(np.asarray(naive) - Zc).max() > 1.0  # what the jumps would do unsplit
    # Next to each event: the one-sided values, not a mixture; at the event, the value after.
    for k, th in enumerate(events):
        for side, ref in ((-1e-9, cyc.jumps.before[k]), (0.0, cyc.jumps.after[k])):
            np.testing.assert_allclose(prc.evaluate(th + side), ref, rtol=1e-7, atol=1e-7)
        np.testing.assert_allclose(prc.evaluate(th + 1e-9), cyc.jumps.after[k], atol=1e-6)
    # the release jumps by O(|Z|): x kicks before it advance, after it delay the phase
    assert float(cyc.jumps.before[0, 0]) > 38 and float(cyc.jumps.after[0, 0]) < -39
    # non-dividing grid: interpolated the same piecewise way, same accuracy
    p256 = jp.phase_response(model, cyc)
    assert p256.num_points == 256 and p256.summary() == {"SUCCESS": 256}
    err = np.abs(np.asarray(p256.evaluate(cyc.theta)) - Zc)
    assert err.max() < 1e-5 * np.abs(Zc).max(), err.max()


def test_phase_response_against_finite_kicks(belt):
    """Independent truth: central differences of the exact event-mode phase of kicked cycle
    states, ``(theta(gamma + e) - theta(gamma - e)) / 2 |e|``, |e| = 1e-5, at phases on the slip
    arc and on the stick segment, some 0.002-0.01 rad from an event on either side.

    Tolerance 3e-4 rad per unit state (7.6e-6 of max |Z|): the 256-point interpolant's error
    (<= 1.8e-4 next to the landing) plus the difference's (phase error ~1e-11 / 1e-5 and
    truncation ~|e|^2: < 1e-5, measured 3e-6 away from the landing). On the stick segment
    only the x direction is differentiable both ways: a velocity kick away from the belt at
    |k (1 - x)| > -(beta + gamma) slips off and moves the phase by O(1) (the hybrid iPRC there
    is the response of kicks that re-stick; docs/stick-slip.md)."""
    model, cyc = belt
    prc = jp.phase_response(model, cyc)
    t_rel, t_land = (float(t) for t in np.asarray(cyc.jumps.theta)[:2])
    slip = np.array([0.05, 0.2, 0.35, t_rel + 0.002, t_land - 0.01])
    stick = np.array([1.0, 3.0, 5.5, t_rel - 0.01, t_land + 0.01])
    ths = np.concatenate([slip, stick])
    y = np.asarray(cyc.state(ths))
    e = 1e-5
    pts = np.concatenate([y + e * d for d in np.eye(2)] + [y - e * d for d in np.eye(2)])
    res = jp.asymptotic_phase(model, cyc, pts, phase_tol=1e-11)
    assert res.summary() == {"CONVERGED": pts.shape[0]}
    ph = np.asarray(res.phase).reshape(4, -1)
    fd = np.stack([_wrap(ph[0] - ph[2]), _wrap(ph[1] - ph[3])], 1) / (2 * e)
    z = np.asarray(prc.evaluate(ths))
    ns = slip.size
    np.testing.assert_allclose(fd[:ns], z[:ns], atol=3e-4)
    np.testing.assert_allclose(fd[ns:, 0], z[ns:, 0], atol=3e-4)
    # theta = 3 has |k (1 - x)| < 25.3: both velocity kicks re-stick, Z_xd = 0 both ways
    assert abs(fd[ns + 1, 1]) < 3e-4 and float(z[ns + 1, 1]) == 0.0
