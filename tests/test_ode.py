"""XPPAUT .ode files (jp.load_ode): each test file in tests/data is checked against the same
model written in Python, bad files against one-line errors naming file and line.

Tolerances: vector fields are compared at random states to 1e-12 relative (the same
floating-point operations in a different order: agreement is ~1e-15); periods to 1e-8 (Newton
shooting at rtol 1e-12 against closed forms or scipy's DOP853 at rtol 1e-12).
"""

import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp

DATA = os.path.join(os.path.dirname(__file__), "data")


def path(name):
    return os.path.join(DATA, name)


# -- Python transcriptions of the test files ------------------------------------------------


def morris_lecar(t, y, p):
    v, w = y
    minf = 0.5 * (1 + np.tanh((v - p["v1"]) / p["v2"]))
    winf = 0.5 * (1 + np.tanh((v - p["v3"]) / p["v4"]))
    tauw = 1 / np.cosh((v - p["v3"]) / (2 * p["v4"]))
    ica = p["gca"] * minf * (v - p["vca"])
    dv = (p["i"] - p["gl"] * (v - p["vl"]) - ica - p["gk"] * w * (v - p["vk"])) / p["c"]
    return np.array([dv, p["phi"] * (winf - w) / tauw])


def hodgkin_huxley(t, y, p):
    v, m, h, n = y
    am = 0.1 * (v + 40) / (1 - np.exp(-(v + 40) / 10))
    bm = 4 * np.exp(-(v + 65) / 18)
    ah = 0.07 * np.exp(-(v + 65) / 20)
    bh = 1 / (1 + np.exp(-(v + 35) / 10))
    an = 0.01 * (v + 55) / (1 - np.exp(-(v + 55) / 10))
    bn = 0.125 * np.exp(-(v + 65) / 80)
    i_ion = (
        p["gna"] * m**3 * h * (v - p["ena"])
        + p["gk"] * n**4 * (v - p["ek"])
        + p["gl"] * (v - p["el"])
    )
    return np.array(
        [
            (p["i0"] - i_ion) / p["cm"],
            am * (1 - m) - bm * m,
            ah * (1 - h) - bh * h,
            an * (1 - n) - bn * n,
        ]
    )


def fitzhugh_nagumo(t, y, p):
    v, w = y
    return np.array([v - v**3 / 3 - w + p["i"], p["eps"] * (v + p["a"] - p["b"] * w)])


def van_der_pol(t, y, p):
    x, v = y
    return np.array([v, p["mu"] * (1 - x**2) * v - x])


def stuart_landau(t, y, p):
    x, v = y
    r2 = x**2 + v**2
    lam, om = 1 - r2, p["omega"] - p["c"] * r2
    return np.array([lam * x - om * v, om * x + lam * v])


def functions_sets(t, y, p):
    x, v = y
    w = p["w0"] + 0.5 * p["k"]
    mu2 = p["mu"] * p["gain"] / 2
    r2 = x * x + v * v
    hyp = math.sqrt(x * x + (v * v))
    return np.array([mu2 * x - w * v - x * hyp * hyp, w * x + mu2 * v - v * r2])


def _xmod(a, b):
    r = math.fmod(a, b)
    return r + b if r < 0 else r


def builtins(t, y, p):
    from math import erf, erfc

    x, v = y
    a, b = p["a"], p["b"]
    f1 = (
        math.exp(0.1 * x)
        + math.log(2 + x**2)
        + math.log(3 + v**2)
        + math.log10(4 + x * v * 0)
        + math.sqrt(1 + x**2)
    )
    f2 = (
        math.sin(x)
        + math.cos(v)
        + math.tan(0.1 * x)
        + math.asin(0.5 * math.tanh(x))
        + math.acos(0.5 * math.tanh(v))
        + math.atan(x)
        + math.atan2(v, x + 3)
    )
    sign = lambda z: float(np.sign(z))
    heav = lambda z: 1.0 if z >= 0 else 0.0
    f3 = (
        math.sinh(0.2 * x)
        + math.cosh(0.2 * v)
        + math.tanh(x * v)
        + abs(x - v)
        + sign(x)
        + heav(v)
        + 1.0
        + 0.0
    )
    f4 = (
        min(x, v)
        + max(x, v)
        + _xmod(x, a)
        + _xmod(v, b)
        + math.floor(2 * x)
        + (0.0 if x > v else 1.0)
        + erf(x)
        + erfc(v)
    )
    inner = x**2 if x > v else (-v if x < -1 else x * v)
    f5 = inner + (2**3) ** 2 + (x**2) ** 0.5
    f6 = (
        1
        + (x < v)
        + (x >= v) * 2
        + (x <= v) * 3
        + 4
        + float(bool(x) and bool(v))
        + float(bool(x))
        + math.pi
    )
    # XPPAUT's precedence (measured): ^ and comparisons tightest, then unary minus, then
    # * / &, then + - |. So 1+2<3 is 1+(2<3), 2*3<4 is 2*(3<4), 2*2&1 is (2*2)&1, ...
    # XPPAUT's precedence (measured): ^ and comparisons tightest, then unary minus, then
    # * / &, then + - |. So f7 = 1+2<3 - 2*3<4 + (-x^2) + 1|0*0 + 1+1&0 + 2*2&1 + ... reads
    # ((1 + (2<3)) - 2*(3<4) + (-x^2) + 1) | (0*0), then + 1 + (1&0) + ((2*2)&1) + ...
    s = 1 + 1.0 - 2 * 1.0 + (-(x**2)) + 1
    s = float(bool(s) or bool(0.0))
    s = s + 1 + 0.0 + 1.0 + (-(1.0)) + 1.0 + 3 - 0.0
    f7 = s
    return np.array(
        [
            -x + f1 - f2 + f3 - f4 + 0.01 * f5 - f6 + f7,
            -v + f1 + f2 - f3 + f4 - 0.01 * f5 + f6 - f7 + a * b + t,
        ]
    )


CASES = {
    "morris_lecar.ode": morris_lecar,
    "hodgkin_huxley.ode": hodgkin_huxley,
    "fitzhugh_nagumo.ode": fitzhugh_nagumo,
    "van_der_pol.ode": van_der_pol,
    "lamomeg.ode": stuart_landau,
    "functions_sets.ode": functions_sets,
    "builtins.ode": builtins,
}


@pytest.fixture(scope="module")
def models():
    return {name: jp.load_ode(path(name)) for name in CASES}


def _random_states(model, k, seed=0):
    rng = np.random.default_rng(seed)
    y0 = np.asarray(model.default_y0)
    return y0 * (1 + 0.3 * rng.standard_normal((k, model.n))) + 0.1 * rng.standard_normal(
        (k, model.n)
    )


@pytest.mark.parametrize("name", sorted(CASES))
def test_vector_field_matches_python(models, name):
    model = models[name]
    params = model.parameters()
    ys = _random_states(model, 20)
    ts = np.linspace(0.0, 3.0, 20)
    got = np.asarray(jax.jit(jax.vmap(model.vector_field))(jnp.asarray(ts), jnp.asarray(ys)))
    want = np.array([CASES[name](t, y, params) for t, y in zip(ts, ys)])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_declarations(models):
    ml = models["morris_lecar.ode"]
    assert ml.state_names == ("v", "w")  # dV/dt: lower-cased, file order
    assert ml.parameters()["i"] == 100.0 and ml.parameters()["phi"] == 0.04
    np.testing.assert_array_equal(ml.default_y0, [-20.0, 0.1])
    assert float(ml.period_hint) == 400.0  # @ total
    assert dict(ml.options)["meth"] == "stiff"
    assert ml.sets == ("low",)
    hh = models["hodgkin_huxley.ode"]
    np.testing.assert_array_equal(hh.default_y0, [-65.0, 0.05, 0.6, 0.32])  # v(0)=...
    assert float(models["builtins.ode"].period_hint) == 20.0  # XPPAUT's default total


def test_aux_outputs(models):
    ml = models["morris_lecar.ode"]
    p = ml.parameters()
    ys = _random_states(ml, 5)
    aux = ml.aux(0.0, jnp.asarray(ys))  # batched states
    v, w = ys[:, 0], ys[:, 1]
    minf = 0.5 * (1 + np.tanh((v - p["v1"]) / p["v2"]))
    np.testing.assert_allclose(aux["ica"], p["gca"] * minf * (v - p["vca"]), rtol=1e-13)
    np.testing.assert_allclose(aux["ik"], p["gk"] * w * (v - p["vk"]), rtol=1e-13)
    fs = models["functions_sets.ode"]
    a = fs.aux(0.0, jnp.array([0.3, 0.4]))
    assert abs(float(a["r"]) - 0.5) < 1e-15
    assert abs(float(a["e"]) - (0.25 - 1.0)) < 1e-15


def test_sets_and_overrides():
    m = jp.load_ode(path("functions_sets.ode"), set="FAST")  # set names ignore case
    assert m.parameters()["w0"] == 3.0 and m.parameters()["k"] == 0.0
    m = jp.load_ode(path("functions_sets.ode"), set="big", MU=2.5)  # override after the set
    assert m.parameters()["mu"] == 2.5
    np.testing.assert_array_equal(m.default_y0, [1.5, 0.1])  # x from the set
    m = jp.load_ode(path("functions_sets.ode"), y=0.7)  # a state's initial value
    np.testing.assert_array_equal(m.default_y0, [0.3, 0.7])
    with pytest.raises(ValueError, match=r"no set 'nope' \(sets: big, fast\)"):
        jp.load_ode(path("functions_sets.ode"), set="nope")
    with pytest.raises(ValueError, match="has no parameter 'beta'"):
        jp.load_ode(path("functions_sets.ode"), beta=1.0)
    with pytest.raises(ValueError, match="'twopi' is a 'number'"):
        jp.load_ode(path("functions_sets.ode"), twopi=1.0)
    with pytest.raises(ValueError, match="mu must be a number"):
        jp.load_ode(path("functions_sets.ode"), mu="x")
    with pytest.raises(ValueError, match="no such .ode file"):
        jp.load_ode(path("missing.ode"))


def test_builtin_models_agree(models):
    """The files that transcribe jaxphase's own models give the same vector field."""
    pairs = [
        ("fitzhugh_nagumo.ode", jp.FitzHughNagumo()),
        ("van_der_pol.ode", jp.VanDerPol(mu=1.0)),
        ("lamomeg.ode", jp.StuartLandau(omega=2.0, c=0.5)),
        ("morris_lecar.ode", jp.MorrisLecar()),
        # The file rounds the leak reversal to -54.4 mV (the class: -54.387).
        ("hodgkin_huxley.ode", jp.HodgkinHuxley(EL=-54.4)),
    ]
    for name, ref in pairs:
        ys = jnp.asarray(_random_states(models[name], 10, seed=3))
        got = jax.vmap(lambda y, m=models[name]: m.vector_field(0.0, y))(ys)
        want = jax.vmap(lambda y, r=ref: r.vector_field(0.0, y))(ys)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-13)


def test_parameters_are_traced_not_baked(models):
    """A new parameter value reuses the compiled function (params are array leaves)."""
    import equinox as eqx

    model = models["van_der_pol.ode"]
    traces = []

    @eqx.filter_jit
    def f(m, y):
        traces.append(1)
        return m.vector_field(0.0, y)

    y = jnp.array([1.0, 2.0])
    for mu in (1.0, 2.0, 3.0):
        m = eqx.tree_at(lambda m: m.params["mu"], model, jnp.asarray(mu))
        np.testing.assert_allclose(f(m, y), [2.0, mu * (1 - 1) * 2 - 1.0])
    assert len(traces) == 1
    # And the gradient with respect to a parameter is the analytic one: d(y')/d(mu) = (1-x^2) v.
    g = jax.grad(
        lambda mu: eqx.tree_at(lambda m: m.params["mu"], model, mu).vector_field(
            0.0, jnp.array([0.5, 2.0])
        )[1]
    )(1.0)
    assert abs(float(g) - 0.75 * 2.0) < 1e-14


# -- XPPAUT semantics: precedence and built-ins, as measured on XPPAUT 8's engine -----------

#: expression -> XPPAUT's value (x = 3), measured with xpplab (tests/test_ode.py's optional
#: test re-measures them where xpplab is installed).
XPP_VALUES = {
    "2^3^2": 64.0,
    "2**3**2": 64.0,
    "-2^2": -4.0,
    "1+2<3": 2.0,
    "2*3<4": 2.0,
    "2>1+1": 2.0,
    "5-2<1": 5.0,
    "-1<0": -0.0,
    "1|1&0": 1.0,
    "0|0&1": 0.0,
    "1+1&0": 1.0,
    "2*2&1": 1.0,
    "1|0*0": 1.0,
    "0&1<2": 0.0,
    "2==2<3": 1.0,
    "3>2>1": 0.0,
    "-1&1": 1.0,
    "-2^2<5": -1.0,
    "-x^2": -9.0,
    "10-4-3": 3.0,
    "8/2/2": 2.0,
    "heav(0)": 1.0,
    "sign(0)": 0.0,
    "mod(-1,3)": 2.0,
    "mod(1,-3)": 1.0,
    "mod(-1,-3)": -4.0,
    "mod(5.5,2)": 1.5,
    "flr(-1.5)": -2.0,
    "not(2)": 0.0,
    "not(0)": 1.0,
    "atan2(1,2)": math.atan2(1, 2),
    "log(2)": math.log(2),
    "if(x>2)then(1)else(2)": 1.0,
    "X": 3.0,
}


def _expr_model(exprs):
    text = (
        "\n".join(f"e{i}'={e}" for i, e in enumerate(exprs))
        + "\ninit "
        + ", ".join(f"e{i}=0" for i in range(len(exprs)))
    )
    text += "\nx=3\ndone\n"
    return jp.load_ode(text)


def test_xppaut_precedence_and_builtins():
    exprs = list(XPP_VALUES)
    got = np.asarray(_expr_model(exprs).vector_field(0.0, jnp.zeros(len(exprs))))
    for e, g in zip(exprs, got):
        assert g == pytest.approx(XPP_VALUES[e], abs=1e-15), e


def test_superset_of_xppaut_syntax():
    """What XPPAUT refuses but means one thing here: unary minus after an operator, !=."""
    got = np.asarray(
        _expr_model(["2*-3", "2^-1", "2+-x", "1!=2", "- - 2"]).vector_field(0.0, jnp.zeros(5))
    )
    np.testing.assert_array_equal(got, [-6.0, 0.5, -1.0, 1.0, 2.0])


# -- bad files: one line naming file, line and construct -------------------------------------

BAD = [
    ("x'=y\ny'=-x+\ndone", 2, "syntax error: expected a number, name or '(', got end of line"),
    ("x'=y\ny'=-x)\ndone", 2, "syntax error: unexpected ')'"),
    ("x'=y\ny'=-x*q\ndone", 2, "unknown name 'q' in y'"),
    ("x'=y\ny'=foo(x)\ndone", 2, "unknown function 'foo' in y'"),
    ("x'=y\ny'=sin(x,y)\ndone", 2, "sin takes 1 argument(s), got 2"),
    ("x'=y\ny'=-x\nx(t+1)=x\ndone", 3, "'x' is already defined (line 1)"),
    ("x'=y\ny'=-x(t-1)\ndone", 2, "delayed value x(...) is not supported"),
    ("x'=y\ny'=delay(x,x)\ndone", 2, "state- or time-dependent delays are not supported"),
    ("wiener w\nx'=y+w^2\ny'=-x\ndone", 2, "the wiener noise must enter linearly"),
    ("table f no-such.tab\nx'=y\ny'=-x\ndone", 1, "table file"),
    ("x'=y\ny'=-x\nmarkov z 2\ndone", 3, "markov (Markov-chain variables) is not supported"),
    ("x'=y\ny'=-x\nglobal 0 x {y=0}\ndone", 3, "global with sign 0 (an event where the"),
    ("x[1..n]'=-x[j]\ndone", 1, "array range [1..n] must be two integers"),
    ("x'=y\ny'=-x\nspecial k=gill(0,x)\ndone", 3, "special gill (Gillespie's stochastic"),
    ("x'=y\ny'=ran(1)\ndone", 2, "random numbers (ran) are not supported"),
    ("x'=y\ny'=-x\n0=x+y\ndone", 3, "algebraic constraint (0 = ...) without a solv variable"),
    ("#include other.ode\nx'=y\ny'=-x\ndone", 1, "#include is not supported"),
    ("x'=y\ny'=-x\npar a=1, a=2\ndone", 3, "'a' is already defined (line 3)"),
    ("x'=y\ny'=-x\npar sin=1\ndone", 3, "'sin' is a built-in name"),
    ("x'=y\ny'=-x\nfrob a=1\ndone", 3, "unknown statement 'frob'"),
    ("x'=y\ny'=f(x)\nf(u)=g(u)\ng(u)=f(u)\ndone", 3, "recursive function (not supported)"),
    (
        "x'=y\ny'=-x\nf(u)=g(u)\naux a=f(x)\ng(u)=f(u)\ndone",
        3,
        "recursive function (not supported)",
    ),
    # A recursive function that nothing calls is ignored, as XPPAUT does (its test.ode):
    ("x'=y\ny'=-x\nfact(u)=if(u<=0)then(1)else(u*fact(u-1))\ndone", None, None),
    ("x'=y\ny'=q\nq=r\nr=q+x\ndone", 3, "circular definition (not supported): q -> r -> q"),
    ("x'=y\ny'=-x\n!d=2*x\ndone", 3, "unknown name 'x' in !d (derived parameters use"),
    ("x'=y\ny'=-x\ninit z=1\ndone", 3, "init of 'z', which is not a state variable"),
    ("x'=y\ny'=if(x>0)then(1)\ndone", 2, "expected 'else', got end of line"),
    ("x'=y\ny'=-x\npar a=1 b\ndone\n", None, None),  # fine: b = 0, as XPPAUT
    ("x'=-x\ndone", None, None),  # loads: a flow on the line (tests/test_ode_dae.py)
    ("x'=t*sin(x)\n@ fold=x\ndone", 1, "a phase model on a circle (@ fold=x) whose right-hand"),
    ("par a=1\ndone", None, "no differential equations"),
    ("x'=y\ny'=-x $ 2\ndone", 2, "unexpected character '$'"),
]


@pytest.mark.parametrize("text, line, msg", BAD)
def test_bad_files_one_line_errors(tmp_path, text, line, msg):
    f = tmp_path / "bad.ode"
    f.write_text(text)
    if msg is None:
        jp.load_ode(str(f))
        return
    with pytest.raises(jp.ODEFileError) as e:
        jp.load_ode(str(f))
    s = str(e.value)
    assert "\n" not in s
    where = f"{f}:{line}: " if line is not None else f"{f}: "
    assert s.startswith(where), s
    assert msg in s, s
    assert isinstance(e.value, ValueError) and e.value.line == line


def test_text_source_is_named_string():
    with pytest.raises(jp.ODEFileError, match=r"^<string>:2: unknown name 'q'"):
        jp.load_ode("x'=y\ny'=q\ndone\n")


# -- XPPAUT itself as the peer (optional: xpplab is GPL and not a dependency) ----------------


def test_vector_fields_match_xppaut_engine(models):
    xpplab = pytest.importorskip("xpplab", reason="xpplab (XPPAUT's engine) is not installed")
    for name, model in models.items():
        x = xpplab.load(path(name))
        try:
            assert [v.lower() for v in x.variables] == list(model.state_names), name
            ys = _random_states(model, 10, seed=5)
            for k, y in enumerate(ys):
                t = 0.3 * k
                got = np.asarray(model.vector_field(t, jnp.asarray(y)))
                np.testing.assert_allclose(got, x.rhs(y, t), rtol=1e-12, atol=1e-12, err_msg=name)
        finally:
            x.close()


def test_precedence_table_matches_xppaut_engine():
    xpplab = pytest.importorskip("xpplab", reason="xpplab (XPPAUT's engine) is not installed")
    exprs = list(XPP_VALUES)
    text = "\n".join(f"e{i}'={e}" for i, e in enumerate(exprs)) + "\nx=3\ndone\n"
    x = xpplab.Model.from_text(text)
    try:
        measured = x.rhs(np.zeros(len(exprs)))
    finally:
        x.close()
    for e, v in zip(exprs, measured):
        assert v == XPP_VALUES[e], e


def test_xppaut_prc_and_h_in_jaxphase_convention():
    """The conversion docs/coming-from-xppaut.md states, checked on XPPAUT's own numbers for
    lamomeg (Stuart-Landau, omega = 2, c = 0.5, so omega_cycle = 1.5 and r = 1), whose
    jaxphase-convention PRC and H are closed forms: with theta = omega_cycle (t - t_max),
    Z_jp(theta) = omega_cycle Z_xpp(t) = (-sin theta - c cos theta, cos theta - c sin theta) and
    H_jp(psi) = omega_cycle H_xpp(psi / omega_cycle) = (sin psi - c (cos psi - 1)) / 2.
    Tolerances: XPPAUT at dt = T/4000 with float32 storage gives Z to ~7e-6 and H to ~3.4e-4
    (its O(dt) Make H; see benchmarks/results/xppaut.md), so 1e-4 and 1e-3 of the maxima."""
    xpplab = pytest.importorskip("xpplab", reason="xpplab (XPPAUT's engine) is not installed")
    x = xpplab.load(path("lamomeg.ode"))
    try:
        x.set(meth="rungekutta", dt=4.2 / 4000)
        per, _ = x.limit_cycle(transient=84.0)
        x.set(dt=per / 4000)
        tab = x.phase_response(transient=84.0, period=per)
        orbit = x.last_run()
        h = x.h_function({"X": "X'-X"})
    finally:
        x.close()
    omega, c = 2 * np.pi / per, 0.5
    t = np.asarray(tab["T"]) - tab["T"][0]
    # Phase zero: the maximum of x on XPPAUT's orbit. x = cos(theta) on the unit circle, so the
    # phase of each sample is atan2(y, x): no peak interpolation needed.
    theta = np.arctan2(np.asarray(orbit["Y"]), np.asarray(orbit["X"]))
    # ... and it advances as omega t (the run starts anywhere on the cycle).
    drift = np.mod(theta - theta[0] - omega * t + np.pi, 2 * np.pi) - np.pi
    assert np.max(np.abs(drift)) < 1e-5
    z = omega * np.stack([np.asarray(tab["X"]), np.asarray(tab["Y"])], 1)
    want = np.stack([-np.sin(theta) - c * np.cos(theta), np.cos(theta) - c * np.sin(theta)], 1)
    assert np.max(np.abs(z - want)) < 1e-4 * np.abs(want).max()
    psi = omega * np.asarray(h["phi"])
    H_want = 0.5 * (np.sin(psi) - c * (np.cos(psi) - 1))
    assert np.max(np.abs(omega * np.asarray(h["H"]) - H_want)) < 1e-3 * np.abs(H_want).max()


# -- limit cycles ----------------------------------------------------------------------------


@pytest.mark.slow
def test_lamomeg_period_closed_form():
    """Stuart-Landau in lambda-omega form: period 2 pi / (omega - c), Floquet exp(-2 T)."""
    m = jp.load_ode(path("lamomeg.ode"))
    c = jp.find_limit_cycle(m, num_points=256)
    T = 2 * math.pi / 1.5
    assert abs(float(c.period) - T) < 1e-9
    assert abs(abs(complex(c.floquet_multipliers[1])) - math.exp(-2 * T)) < 1e-8


def _scipy_period(fn, p, y0, T_guess, comp=0, t_end=None):
    """Period from the spacing of successive maxima of component ``comp`` (DOP853, rtol 1e-12,
    maxima located by an event on dy/dt = 0 going down), after a long transient."""
    from scipy.integrate import solve_ivp

    f = lambda t, y: fn(t, y, p)
    y = solve_ivp(f, (0, 30 * T_guess), y0, method="DOP853", rtol=1e-10, atol=1e-10).y[:, -1]
    ev = lambda t, y: f(t, y)[comp]
    ev.direction = -1
    sol = solve_ivp(f, (0, 6 * T_guess), y, method="DOP853", rtol=1e-12, atol=1e-12, events=ev)
    te = sol.t_events[0]
    ye = sol.y_events[0][:, comp]
    big = te[ye > ye.max() - 0.1 * (ye.max() - ye.min())]  # the spikes, not small wiggles
    return float(np.mean(np.diff(big)[-3:]))


@pytest.mark.slow
@pytest.mark.parametrize(
    "name, guess",
    [("morris_lecar.ode", 90.0), ("hodgkin_huxley.ode", 15.0), ("fitzhugh_nagumo.ode", 40.0)],
)
def test_period_against_scipy(name, guess):
    m = jp.load_ode(path(name))
    c = jp.find_limit_cycle(m, period_guess=guess)
    want = _scipy_period(CASES[name], m.parameters(), np.asarray(m.default_y0), guess)
    assert abs(float(c.period) - want) < 1e-7 * want, (float(c.period), want)


# -- the command line ------------------------------------------------------------------------


def test_cli_models_describes_file(capsys):
    import json

    from jaxphase.cli import main

    argv = ["models", "--model", path("functions_sets.ode"), "--param", "set=fast", "--json"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["states"] == ["x", "y"]
    assert out["parameters"] == {"gain": 2.0, "k": 0.0, "mu": 1.0, "w0": 3.0}
    assert out["aux"] == ["r", "e"] and out["sets"] == ["fast", "big"]
    assert main(["cycle", "--model", path("van_der_pol.ode"), "--param", "mu=abc"]) == 2
    assert "--param mu must be a number, got 'abc'" in capsys.readouterr().err
    assert main(["cycle", "--model", path("bad_name.ode")]) == 2
    assert "no such .ode file" in capsys.readouterr().err
    assert main(["models", "--model", "van-der-pol"]) == 2


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_cli_cycle_from_ode_file(capsys):
    """The one default-suite limit cycle of a loaded file: the CLI path, against VanDerPol."""
    import json

    from jaxphase.cli import main

    assert main(["cycle", "--model", path("van_der_pol.ode"), "--param", "MU=1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert abs(out["period"] - 6.66328685932313) < 1e-9  # tests/test_cli.py's VanDerPol(1)
    assert out["parameters"] == {"mu": 1.0}


def test_cli_sweep_names_file_parameters(tmp_path, capsys):
    """jaxphase sweep --model f.ode: a name that is not one of the file's parameters is a
    one-line error listing them (before anything is compiled)."""
    from jaxphase.cli import main

    argv = ["sweep", "--model", path("lamomeg.ode"), "--range", "2", "2.6", "--out"]
    assert main([*argv[:3], "--name", "hint", *argv[3:], str(tmp_path / "a")]) == 2
    assert "has ['c', 'omega']" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_sweep_of_ode_file(tmp_path, capsys):
    """jaxphase sweep over a loaded file's parameter (case-insensitive): lamomeg's period is
    2 pi / (omega - c) with c = 0.5."""
    from jaxphase.cli import main

    out = tmp_path / "sw"
    argv = ["sweep", "--model", path("lamomeg.ode"), "--name", "OMEGA", "--range", "2", "2.6"]
    assert main([*argv, "--num", "3", "--period-guess", "4.2", "--out", str(out)]) == 0
    rows = np.loadtxt(out / "sweep.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(rows[:, 1], 2 * np.pi / (rows[:, 0] - 0.5), rtol=1e-8)


def test_fold_is_noted_only_where_it_is_ignored(tmp_path):
    # A one-variable file with @ fold is a phase model on a circle (the fold is read); on a
    # file with more variables (XPPAUT's torus.ode) it is ignored, and the notes say which.
    circle = tmp_path / "circle.ode"
    circle.write_text("th'=2-cos(th)\n@ fold=th\ndone\n")
    assert not any("fold" in n for n in jp.load_ode(str(circle)).notes)
    plane = tmp_path / "plane.ode"
    plane.write_text("x'=y\ny'=-x\n@ fold=x\ndone\n")
    assert any(n.startswith("ignored @ fold=x") for n in jp.load_ode(str(plane)).notes)
