"""DAEs (``0 = g`` with ``solv z=guess``), one-variable files and phase models on a circle
(``@ fold=x``) through jp.load_ode.

Truths and tolerances:

- the algebraic solve against scipy.optimize.brentq (xtol 1e-15) and numpy.linalg.solve: 1e-13
  relative (Newton converged to rounding, both sides ~1e-16);
- a DAE with a closed-form solution (x' = -y, 0 = y + y^3 - x^3 - x^9, so y = x^3 and x(t) =
  x0 / sqrt(1 + 2 x0^2 t)): 1e-8 relative (simulate at rtol 1e-10);
- derivatives of the field against the implicit-function closed form: 1e-12;
- a limit cycle whose algebraic part is implicit against the same model written explicitly:
  period to 1e-9 relative (both shoot at newton_tol 1e-12 on the same field values to
  rounding);
- the circle x' = w + a sin x: T = 2 pi / sqrt(w^2 - a^2) to 1e-9, and its PRC Z = omega / f(x)
  at 32 phases, x(theta) from scipy's quad/brentq inversion of t(x), to 1e-6;
- the corpus files against XPPAUT's engine (optional, xpplab) at 1e-12, XPPAUT's Newton
  tightened as in benchmarks/ode_census.py.
"""

import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp

DAE_FILES = ("dae", "dae_ex1", "dae_ex2", "dae_ex3", "pend-cart1", "pend-cart1-kick")

QUINTIC = "par a=0\nx'=y+a\n0=x+y+y^3+y^5\nsolv y=-1\naux zz=x+y+y^3+y^5\ndone\n"


@pytest.fixture(scope="module")
def quintic():
    # dae.ode's constraint: y + y^3 + y^5 = -x (monotone: one real root)
    return jp.load_ode(QUINTIC)


def test_algebraic_solve_against_scipy(quintic):
    from scipy.optimize import brentq

    xs = np.array([-50.0, -3.0, -0.4, 0.0, 1e-3, 0.7, 3.0, 20.0])
    got = np.asarray(quintic.aux(0.0, xs[:, None])["y"])  # batched: the vmapped solve
    want = [brentq(lambda y, x=x: x + y + y**3 + y**5, -10, 10, xtol=1e-15, rtol=1e-15) for x in xs]
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-15)
    f = jax.jit(lambda y: quintic.vector_field(0.0, y))
    for x, w in zip(xs, want):
        np.testing.assert_allclose(float(f(jnp.array([x]))[0]), w, rtol=1e-13, atol=1e-15)
    # the file's own aux reads the solved value: the residual
    assert np.max(np.abs(np.asarray(quintic.aux(0.0, xs[:, None])["zz"]))) < 1e-12 * 50


def test_linear_algebraic_system_against_numpy():
    """pend-cart1.ode's accelerations: two constraints linear in (xdd, th1dd)."""
    text = (
        "par mc=5,mp=1,l=1,g=9.8,muc=0.3,mup=0.2\n"
        "0=(mc+mp)*xdd+mp*l*cos(th1)*th1dd-mp*l*sin(th1)*th1p^2+muc*xp\n"
        "0=cos(th1)*xdd+l*th1dd+g*sin(th1)+mup*th1p\n"
        "solv xdd=0\nsolv th1dd=0\n"
        "x'=xp\nxp'=xdd\nth1'=th1p\nth1p'=th1dd\ninit th1=1.5\ndone\n"
    )
    m = jp.load_ode(text)
    assert m.state_names == ("x", "xp", "th1", "th1p")
    rng = np.random.default_rng(0)
    ys = rng.normal(size=(6, 4)) * 2
    f = jax.jit(jax.vmap(lambda y: m.vector_field(0.0, y)))
    got = np.asarray(f(jnp.asarray(ys)))
    mc, mp, ll, g, muc, mup = 5, 1, 1, 9.8, 0.3, 0.2
    for y, out in zip(ys, got):
        _, xp, th, thp = y
        A = np.array([[mc + mp, mp * ll * np.cos(th)], [np.cos(th), ll]])
        b = -np.array([-mp * ll * np.sin(th) * thp**2 + muc * xp, g * np.sin(th) + mup * thp])
        xdd, thdd = np.linalg.solve(A, b)
        np.testing.assert_allclose(out, [xp, xdd, thp, thdd], rtol=1e-13, atol=1e-13)


def test_dae_closed_form_solution():
    """x' = -y with 0 = y + y^3 - x^3 - x^9 (root y = x^3, unique): x(t) = x0/sqrt(1+2x0^2 t),
    and the same as the explicit x' = -x^3 field."""
    dae = jp.load_ode("x'=-y\n0=y+y^3-x^3-x^9\nsolv y=1\ninit x=1.5\ndone\n")
    explicit = jp.load_ode("x'=-x^3\ninit x=1.5\ndone\n")
    for x in (-2.0, -0.3, 0.0, 0.8, 1.5):
        y = jnp.array([x])
        np.testing.assert_allclose(
            dae.vector_field(0.0, y), explicit.vector_field(0.0, y), rtol=1e-13, atol=1e-15
        )
    sim = jp.simulate(dae, dae.default_y0, t1=3.0, num_samples=7)
    assert bool(np.all(sim.ok))
    x0, ts = 1.5, np.asarray(sim.ts)
    np.testing.assert_allclose(
        np.asarray(sim.ys)[:, 0], x0 / np.sqrt(1 + 2 * x0**2 * ts), rtol=1e-8
    )


def test_field_derivatives_are_implicit_function_ones(quintic):
    """d(x')/dx = dy/dx = -1 / (1 + 3y^2 + 5y^4), forward and reverse, and d/da = 1."""
    for x in (-3.0, 0.5, 4.0):
        y0 = jnp.array([x])
        y = float(quintic.aux(0.0, y0)["y"])
        want = -1 / (1 + 3 * y**2 + 5 * y**4)
        jf = jax.jacfwd(lambda s: quintic.vector_field(0.0, s))(y0)
        jr = jax.jacrev(lambda s: quintic.vector_field(0.0, s))(y0)
        np.testing.assert_allclose(float(jf[0, 0]), want, rtol=1e-12)
        np.testing.assert_allclose(float(jr[0, 0]), want, rtol=1e-12)
    ga = jax.grad(lambda p: quintic.fn(0.0, jnp.array([1.0]), p)[0])(quintic.params)
    np.testing.assert_allclose(float(ga["a"]), 1.0, rtol=1e-14)


def test_failed_solve_is_nan_not_a_number():
    """No real root (y^2 + 1 + x^2 = 0) or a singular Jacobian at the guess (y^2 = x at y = 0,
    x = 0 is a double root the solve cannot certify): the field is NaN, and an integration
    through it ends with a failure status."""
    m = jp.load_ode("x'=y\n0=y^2+1+x^2\nsolv y=1\ninit x=0.5\ndone\n")
    assert bool(jnp.all(jnp.isnan(m.vector_field(0.0, m.default_y0))))
    assert bool(jnp.isnan(m.aux(0.0, m.default_y0)["y"]))
    # (diffrax rejects NaN steps until max_steps: keep it small here)
    sim = jp.simulate(m, m.default_y0, t1=1.0, num_samples=3, max_steps=64)
    assert not bool(np.all(sim.ok))
    s = jp.load_ode("x'=-y\n0=y^2-x\nsolv y=0\ninit x=0\ndone\n")
    assert bool(jnp.isnan(s.vector_field(0.0, s.default_y0)[0]))
    # ...while from a guess in the basin of a simple root it is that root
    r = jp.load_ode("x'=-y\n0=y^2-x\nsolv y=1\ninit x=4\ndone\n")
    np.testing.assert_allclose(float(r.vector_field(0.0, r.default_y0)[0]), -2.0, rtol=1e-14)


VDP_EXPLICIT = "par mu=1.5\nx'=y\ny'=mu*(1-x^2)*y-x\ninit x=2,y=0\n@ total=8\ndone\n"
# The same oscillator with its x read through an implicit constraint z + z^3 = x + x^3
# (unique real root z = x).
VDP_DAE = (
    "par mu=1.5\nx'=y\ny'=mu*(1-z^2)*y-z\n0=z+z^3-x-x^3\nsolv z=0\ninit x=2,y=0\n@ total=8\ndone\n"
)


@pytest.mark.slow
def test_dae_limit_cycle_matches_explicit_model():
    """~80 s cold on 2 cores (the Newton loop in each of Dopri8's stages and their Jacobians
    compiles; the explicit model ~30 s); measured agreement 1e-15."""
    a = jp.find_limit_cycle(jp.load_ode(VDP_EXPLICIT))
    b = jp.find_limit_cycle(jp.load_ode(VDP_DAE))
    assert int(a.status) == 0 and int(b.status) == 0
    np.testing.assert_allclose(float(b.period), float(a.period), rtol=1e-9)


@pytest.mark.parametrize(
    "text, line, msg",
    [
        ("x'=y\ny'=-x\n0=x+y\ndone\n", 3, "without a solv variable"),
        ("x'=y\ny'=-x+z\nsolv z=1\ndone\n", 3, "solv z without an algebraic constraint"),
        ("x'=z\ny'=w\n0=z-x\nsolv z\nsolv w\ndone\n", 3, "1 algebraic constraints (0 = ...) but 2"),
        # a pendulum in Cartesian coordinates: the position constraint holds no solv variable
        ("x'=u\ny'=v\nu'=-l*x\nv'=-l*y-1\n0=x^2+y^2-1\nsolv l=0\ndone\n", 5, "index 2 or higher"),
        ("x'=y+z+w\ny'=-x\n0=z-x\n0=x+y\nsolv z\nsolv w\ndone\n", 4, "no solv variable"),
        ("x'=y+z\ny'=-x\n0=z-x\nsolv z=x\ndone\n", 4, "unknown name 'x' in the guess of solv z"),
        ("x'=y+z\ny'=-x\n0=z-x\nsolv z=1\nglobal 1 z-1 {x=0}\ndone\n", 5, "algebraic variable"),
        ("x'=y+z\ny'=-x\n0=z-x+\nsolv z=1\ndone\n", 3, "syntax error"),
        ("x'=y+z\ny'=-x\n0=z-x\npar z=1\nsolv z=1\ndone\n", 5, "'z' is already defined"),
        ("x'=y+z\ny'=-x\n0=z-x\nsolv\ndone\n", 4, "expected 'solv name=guess'"),
        ("x'=y+z\ny'=-x\n0=z-x\nsolv z=1/0\ndone\n", 4, "not finite"),
    ],
)
def test_bad_dae_files_one_line_errors(tmp_path, text, line, msg):
    f = tmp_path / "bad.ode"
    f.write_text(text)
    with pytest.raises(jp.ODEFileError) as e:
        jp.load_ode(str(f))
    s = str(e.value)
    assert "\n" not in s and s.startswith(f"{f}:{line}: "), s
    if msg is not None:
        assert msg in s, s


def test_structurally_singular_constraints_refused():
    # three constraints, but z and w are the only variables the first two read and the third
    # also reads only z: q is in none -> no matching covers all three
    text = "x'=q+z+w\n0=z+w-x\n0=z-w\n0=z-1\nsolv z\nsolv w\nsolv q\ndone\n"
    with pytest.raises(jp.ODEFileError, match="structurally singular"):
        jp.load_ode(text)


def test_one_variable_loads_and_cycle_verbs_refuse():
    m = jp.load_ode("param k=1\na'=-k*a\ninit a=1\ndone\n")  # greg.ode
    sim = jp.simulate(m, m.default_y0, t1=2.0, num_samples=5, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(sim.ys)[:, 0], np.exp(-np.asarray(sim.ts)), rtol=1e-9)
    with pytest.raises(
        ValueError,
        match=r"^<string>: one state variable \(a\): a' = f\(a\) is a "
        "flow on the line",
    ) as e:
        jp.find_limit_cycle(m)
    assert "no periodic orbit" in str(e.value) and "\n" not in str(e.value)


CIRCLE = "par w=1.3, a=0.7\nx'=w+a*sin(x)\n@ fold=x\ninit x=7\ndone\n"


@pytest.mark.slow
def test_circle_phase_model_period_and_prc():
    from scipy.integrate import quad
    from scipy.optimize import brentq

    w, a = 1.3, 0.7
    T = 2 * math.pi / math.sqrt(w * w - a * a)
    m = jp.load_ode(CIRCLE)
    np.testing.assert_allclose(float(m.default_y0[0]), 7 - 2 * math.pi, rtol=1e-15)
    cycle = jp.find_limit_cycle(m)
    assert int(cycle.status) == 0
    np.testing.assert_allclose(float(cycle.period), T, rtol=1e-9)
    prc = jp.phase_response(m, cycle, num_points=32)
    assert bool(np.all(np.asarray(prc.status) == 0))
    f = lambda x: w + a * math.sin(x)
    xs = [
        brentq(
            lambda x, s=s: quad(lambda u: 1 / f(u), 0, x, epsabs=1e-13, epsrel=1e-13)[0] - s,
            0,
            2 * math.pi,
            xtol=1e-14,
        )
        for s in np.asarray(prc.theta) * T / (2 * math.pi)
    ]
    Z = (2 * math.pi / T) / np.array([f(x) for x in xs])
    np.testing.assert_allclose(np.asarray(prc.Z)[:, 0], Z, rtol=1e-6)
    # rotating the other way: the event is x = 0 downwards
    m2 = jp.load_ode(CIRCLE.replace("w=1.3", "w=-1.3"))
    c2 = jp.find_limit_cycle(m2)
    np.testing.assert_allclose(float(c2.period), T, rtol=1e-9)


def test_circle_refusals():
    with pytest.raises(jp.ODEFileError, match=r"^<string>:2: .*no direction of rotation"):
        jp.load_ode("par w=0\nx'=w*sin(x)\n@ fold=x\ndone\n")
    with pytest.raises(jp.ODEFileError, match=r"^<string>:1: a phase model on a circle .* reads t"):
        jp.load_ode("x'=1+sin(t)\n@ fold=x\ndone\n")
    with pytest.raises(jp.ODEFileError, match=r"^<string>:1: @ tor_per=-1.0"):
        jp.load_ode("x'=1+sin(x)/2\n@ fold=x, tor_per=-1\ndone\n")


def test_pHtools_refusal_names_the_module():
    with pytest.raises(jp.ODEFileError, match=r"^<string>:1: 'mksol' is a statement of pHtools"):
        jp.load_ode("mksol mysol\nx'=-x\ndone\n")


def test_corpus_daes_against_xppaut():
    """The six DAE files and the two one-variable ones: the right-hand side equals XPPAUT's at
    1e-12 at the initial state and two random states (XPPAUT's Newton at NEWT_TOL=1e-13, the
    census's comparison: benchmarks/ode_census.py)."""
    pytest.importorskip("xpplab", reason="xpplab (XPPAUT's engine) is not installed")
    import importlib.util

    here = os.path.join(os.path.dirname(__file__), "..", "benchmarks", "ode_census.py")
    spec = importlib.util.spec_from_file_location("ode_census", here)
    census = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(census)
    for name in DAE_FILES + ("greg", "tst"):
        row = census.census_one(os.path.join(census.EXAMPLES, name + ".ode"))
        assert row["status"] == "loads" and row["rhs_ok"], row
