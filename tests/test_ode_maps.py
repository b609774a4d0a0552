"""Maps: `.ode` files XPPAUT iterates (``@ meth=discrete``, ``x(t+1)=``) and `AbstractMap`.

Truths: the logistic map's fixed point ``1 - 1/r`` (multiplier ``2 - r``) and 2-cycle
``(r + 1 +- sqrt((r + 1)(r - 3))) / (2 r)`` (multiplier ``4 + 2 r - r^2``); the Hénon map's
fixed point and the eigenvalues of its Jacobian there (roots of ``l^2 + 2 a x l - b``); a
numpy loop for the iterates.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp

LOGISTIC = "x' = r*x*(1-x)\npar r=3.2\ninit x=0.3\n@ meth=discrete, total=100\ndone\n"


def _two_cycle(r):
    d = np.sqrt((r + 1) * (r - 3))
    return np.sort([(r + 1 - d) / (2 * r), (r + 1 + d) / (2 * r)])


def test_logistic_map_loads_and_iterates():
    m = jp.load_ode(LOGISTIC)
    assert isinstance(m, jp.ODEFileMap) and isinstance(m, jp.AbstractMap)
    assert m.kind == "map" and m.n == 1 and m.state_names == ("x",) and not m.explicit_time
    ys = np.asarray(m.iterate(n=20))
    want = [0.3]
    for _ in range(20):
        want.append(3.2 * want[-1] * (1 - want[-1]))
    np.testing.assert_allclose(ys[:, 0], want, rtol=1e-13)
    # batches, and x(t+1)= means the same map
    both = np.asarray(m.iterate(jnp.array([[0.3], [0.6]]), 5))
    assert both.shape == (2, 6, 1)
    np.testing.assert_allclose(both[0], ys[:6], rtol=0)
    m2 = jp.load_ode("x(t+1) = r*x*(1-x)\npar r=3.2\ninit x=0.3\ndone\n")
    assert isinstance(m2, jp.ODEFileMap)
    np.testing.assert_array_equal(np.asarray(m2.iterate(n=20)), ys)


@pytest.mark.parametrize("r", [2.8, 3.2, 3.4])
def test_logistic_cycles_match_the_closed_forms(r):
    m = eqx.tree_at(lambda m: m.params["r"], jp.load_ode(LOGISTIC), jnp.asarray(r))
    # the stable cycle from the default start, its period found (k = 1 below 3, 2 above)
    c = jp.find_limit_cycle(m)
    assert isinstance(c, jp.MapCycle) and c.status == jp.CycleStatus.SUCCESS
    if r < 3:
        assert float(c.period) == 1.0
        np.testing.assert_allclose(np.asarray(c.states)[:, 0], [1 - 1 / r], rtol=1e-13)
        np.testing.assert_allclose(np.asarray(c.multipliers), [2 - r], rtol=1e-12)
    else:
        assert float(c.period) == 2.0 and c.states.shape == (2, 1)
        np.testing.assert_allclose(np.sort(np.asarray(c.states)[:, 0]), _two_cycle(r), rtol=1e-13)
        np.testing.assert_allclose(np.asarray(c.multipliers), [4 + 2 * r - r**2], rtol=1e-11)
        assert c.closure_error < 1e-12
    assert np.all(np.isnan(np.asarray(c.Z))) and np.all(np.isnan(np.asarray(c.velocities)))
    assert "status=SUCCESS" in repr(c)


def test_unstable_and_shorter_cycles():
    m = jp.load_ode(LOGISTIC)  # r = 3.2: the fixed point is unstable (multiplier -1.2)
    xs = 1 - 1 / 3.2
    c = jp.find_limit_cycle(m, y0=[xs + 1e-3], period_guess=1, throw=False)
    assert c.status == jp.CycleStatus.UNSTABLE and c.status_name == "UNSTABLE"
    np.testing.assert_allclose(np.asarray(c.states)[:, 0], [xs], rtol=1e-13)
    np.testing.assert_allclose(np.asarray(c.multipliers), [2 - 3.2], rtol=1e-12)
    with pytest.raises(RuntimeError, match="not stable .*period 1"):
        jp.find_limit_cycle(m, y0=[xs + 1e-3], period_guess=1)
    # asked for period 2 next to the fixed point: Newton lands on it, returned at period 1
    c = jp.find_limit_cycle(m, y0=[xs + 1e-9], period_guess=2, throw=False)
    assert float(c.period) == 1.0 and c.status == jp.CycleStatus.UNSTABLE
    # r = 3.5: the stable 4-cycle, found without a period guess; period_guess=4 agrees
    m35 = eqx.tree_at(lambda m: m.params["r"], m, jnp.asarray(3.5))
    c4 = jp.find_limit_cycle(m35)
    assert float(c4.period) == 4.0 and c4.status == 0
    x = np.asarray(c4.states)[:, 0]
    np.testing.assert_allclose(3.5 * x * (1 - x), np.roll(x, -1), rtol=1e-13)
    # the multiplier is the product of the derivatives along the cycle
    np.testing.assert_allclose(np.asarray(c4.multipliers), [np.prod(3.5 * (1 - 2 * x))], rtol=1e-11)
    # r = 4: chaos, no period
    m4 = eqx.tree_at(lambda m: m.params["r"], m, jnp.asarray(4.0))
    c = jp.find_limit_cycle(m4, throw=False)
    assert c.status == jp.CycleStatus.NOT_PERIODIC and np.isnan(float(c.closure_error))
    with pytest.raises(RuntimeError, match="did not return"):
        jp.find_limit_cycle(m4)


HENON = "x' = 1 - a*x^2 + y\ny' = b*x\npar a=0.2, b=0.3\ninit x=0.1, y=0.1\n@ meth=disc\ndone\n"


def test_henon_fixed_point_and_multipliers():
    m = jp.load_ode(HENON)
    a, b = 0.2, 0.3
    c = jp.find_limit_cycle(m)
    x = (-(1 - b) + np.sqrt((1 - b) ** 2 + 4 * a)) / (2 * a)
    assert c.status == 0 and float(c.period) == 1.0
    np.testing.assert_allclose(np.asarray(c.y0), [x, b * x], rtol=1e-13)
    lam = np.roots([1.0, 2 * a * x, -b])
    lam = lam[np.argsort(-np.abs(lam))]
    np.testing.assert_allclose(np.asarray(c.multipliers).real, lam, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(c.monodromy), [[-2 * a * x, 1.0], [b, 0.0]], rtol=1e-13)


def test_a_user_map_goes_through_the_verb():
    class Logistic(jp.AbstractMap):
        r: jnp.ndarray = eqx.field(converter=jp.param, default=3.2)
        state_names = ("x",)

        @property
        def default_y0(self):
            return jnp.array([0.3])

        def next_state(self, t, y, args):
            return self.r * y * (1 - y)

    c = jp.find_limit_cycle(Logistic(), y0=[0.5], period_guess=2)
    np.testing.assert_allclose(np.sort(np.asarray(c.states)[:, 0]), _two_cycle(3.2), rtol=1e-13)


def test_maps_have_no_asymptotic_phase():
    m = jp.load_ode(LOGISTIC)
    c = jp.find_limit_cycle(m)
    for call in (
        lambda: jp.asymptotic_phase(m, c, jnp.array([0.3])),
        lambda: jp.phase_response(m, c),
        lambda: jp.isochron_map(m, c, (0, 1), (0, 1), 4),
    ):
        with pytest.raises(ValueError, match="a map has no asymptotic phase in jaxphase"):
            call()
    with pytest.raises(ValueError, match="no vector field"):
        m.vector_field(0.0, jnp.array([0.3]))
    with pytest.raises(ValueError, match="no vector field"):
        jp.simulate(m, jnp.array([0.3]), 10.0)


def test_hostile_map_input(tmp_path):
    m = jp.load_ode(LOGISTIC)
    for bad, match in [
        (dict(period_guess=1.5), "positive integer"),
        (dict(period_guess=0), "positive integer"),
        (dict(period_guess=float("nan")), "positive integer"),
        (dict(y0=[0.1, 0.2]), "shape"),
        (dict(y0=[float("nan")]), "finite"),
        (dict(solver=object()), "solver does not apply"),
        (dict(phase_condition=jp.Section([1.0], 0.5)), "phase_condition does not apply"),
    ]:
        with pytest.raises(ValueError, match=match):
            jp.find_limit_cycle(m, **bad)
    with pytest.raises(ValueError, match="n must be an integer"):
        m.iterate(n=-1)
    # a map that blows up
    blow = jp.load_ode("x' = x*x + 2\ny' = y\ninit x=1\n@ meth=discrete\ndone\n")
    c = jp.find_limit_cycle(blow, throw=False)
    assert c.status == jp.CycleStatus.SOLVER_FAILED
    # a map that reads t (the iteration count) is not autonomous
    cob = jp.load_ode("y(t+1)=if(mod(t,2)<.5)then(a*x*(1-x))else(y)\nx(t+1)=y\npar a=3.2\ndone\n")
    assert cob.explicit_time
    assert np.asarray(cob.iterate(jnp.array([0.1, 0.5]), 3)).shape == (4, 2)
    with pytest.raises(ValueError, match="reads the time t"):
        jp.find_limit_cycle(cob)

    def refused(text, line, match, construct):
        f = tmp_path / "r.ode"
        f.write_text(text)
        with pytest.raises(jp.ODEFileError, match=rf"^{f}:{line}: .*{match}") as e:
            jp.load_ode(str(f))
        assert "\n" not in str(e.value) and e.value.construct == construct

    # random numbers (julia.ode, kohox.ode) are named; a global in a map is refused
    refused(
        "s=sign(ran(1)-.5)\nx'=s*x\ny'=y\n@ meth=disc\ndone\n", 1, r"random numbers \(ran\)", "ran"
    )
    refused(
        "x'=x/2\ny'=y\nglobal 1 x-1 {x=0}\n@ meth=disc\ndone\n",
        3,
        "global event in a map",
        "global",
    )


def test_xppaut_discrete_time():
    """XPPAUT's t in a map is t0 + n (measured with xpplab: @ t0=5 gives t = 5, 6, 7)."""
    m = jp.load_ode("x' = t\ny' = y + 1\n@ meth=discrete, t0=5\ndone\n")
    ys = np.asarray(m.iterate(n=3))
    np.testing.assert_array_equal(ys[:, 0], [0.0, 5.0, 6.0, 7.0])
    np.testing.assert_array_equal(ys[:, 1], [0.0, 1.0, 2.0, 3.0])


def test_del_log_fixed_point_against_closed_form_and_xppaut():
    """XPPAUT's del_log.ode (the delayed logistic map y' = x, x' = r x (1 - y)): its fixed point
    x = y = 1 - 1/r is unstable at r = 2.177, with multipliers 1/2 +- i sqrt(r - 5/4) (roots of
    l^2 - l + r - 1); XPPAUT's own equilibrium of the map agrees (xpplab, where installed), and
    the file's stable 7-cycle contains the points XPPAUT's own iteration settles on."""
    xpplab = pytest.importorskip("xpplab")
    import os

    path = os.path.join(os.path.dirname(xpplab.__file__), "examples", "del_log.ode")
    if not os.path.isfile(path):  # pragma: no cover
        # Reason: del_log.ode comes from the optional GPL xpplab (jaxphase must not ship it);
        # an older release may lack it.
        pytest.skip("del_log.ode is not in this xpplab")
    m = jp.load_ode(path)
    r = 2.177
    xs = 1 - 1 / r
    c = jp.find_limit_cycle(m, y0=[xs + 0.01, xs], period_guess=1, throw=False)
    assert c.status == jp.CycleStatus.UNSTABLE
    np.testing.assert_allclose(np.asarray(c.y0), [xs, xs], rtol=1e-14)
    want = np.array([0.5 + 1j * np.sqrt(r - 1.25), 0.5 - 1j * np.sqrt(r - 1.25)])
    got = np.asarray(c.multipliers)
    np.testing.assert_allclose(got[np.argsort(-got.imag)], want, rtol=1e-13)
    x = xpplab.load(path)
    try:
        e = x.equilibrium({"x": xs + 0.01, "y": xs})
        np.testing.assert_allclose(sorted(e.values.values()), [xs, xs], rtol=1e-6)
        ev = np.asarray(e.eigenvalues)
        np.testing.assert_allclose(ev[np.argsort(-ev.imag)], want, rtol=1e-6)
        assert not e.stable
        # The file's own point: a stable 7-cycle (XPPAUT stores every 7th iterate, njmp=7,
        # so its last stored points are all one point of the cycle).
        tr = x.run(total=3000)
        last = np.stack([np.asarray(tr["y"])[-5:], np.asarray(tr["x"])[-5:]], axis=1)
    finally:
        x.close()
    c7 = jp.find_limit_cycle(m)
    assert c7.status == 0 and float(c7.period) == 7.0
    pts = np.asarray(c7.states)
    assert np.max(np.abs(np.asarray(m.iterate(pts[0], 7))[-1] - pts[0])) < 1e-12
    d = np.min(np.max(np.abs(pts[None, :, :] - last[:, None, :]), axis=2), axis=1)
    assert np.all(d < 1e-7), d  # XPPAUT's points are stored as floats (~1e-8)
    assert np.all(np.abs(np.asarray(c7.multipliers)) < 1)
