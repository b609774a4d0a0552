"""XPPAUT's ``special`` network operators in .ode files (jaxphase/_ode/special.py).

Truth: numpy references written here as XPPAUT's loops (simplenet.c ``evaluate_network``,
element by element, read independently of the vectorized gathers), at 1e-13 relative (the same
sums in another order). When xpplab (XPPAUT's engine, GPL, optional) is installed, the same
model and the corpus files that use ``special`` are compared with XPPAUT's own right-hand side
at 1e-12 (the census's criterion), which also pins the conventions the C comments get wrong
(fconv's and fmmult's argument order).
"""

from __future__ import annotations

import os
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp

jax.config.update("jax_enable_x64", True)

# Inputs a0..a4 (states) and s0..s4 (fixed, s = a^2 + 1/2); each operator's output drives an
# array of states so that every element is visible in the vector field. The sparse index table
# reaches index 5, one past a4: XPPAUT reads the next variable of its table (p0).
MODEL = """
par g=1.5
f(x,y)=x*y+2*x-y^2
table w % 13 -6 6 1+0.3*t+0.1*t^2
table sw % 10 0 9 g*(t+1)/10
table ci % 10 0 9 mod(3*t+1,7)-1
table mw % 15 0 14 sin(t+1)
s[0..4]=a[j]^2+0.5
special ce=conv(even,5,6,w,a0)
special cz=conv(zero,5,2,w,a0)
special cp=conv(Periodic,5,6,w,a0)
special cs=conv(e,5,2,w,s0)
special fe=fconv(even,5,2,w,a0,s0,f)
special fz=fconv(0,5,6,w,s0,a0,f)
special sp=sparse(5,2,sw,ci,a0)
special fs=fsparse(5,2,sw,ci,s0,a0,f)
special mm=mmult(5,3,mw,a0)
special fm=fmmult(5,3,mw,a0,s0,f)
special fx=findext(0,5,2,s0)
special fmax=findext(1,5,1,a0)
a[0..4]'=-a[j]
p[0..4]'=ce([j])
q[0..4]'=cz([j])
r[0..4]'=cp([j])
c[0..4]'=cs([j])
e[0..4]'=fe([j])
z[0..4]'=fz([j])
v[0..4]'=sp([j])
o[0..4]'=fs([j])
m[0..2]'=mm([j])
h[0..2]'=fm([j])
x[0..3]'=fx([j])
k[0..3]'=fmax([j])
u'=cz(-0.5)+10*cz(5)+100*cz(4.9)+1000*ce(-1)
done
"""


def _f(model, y):
    return np.asarray(jax.jit(lambda y: model.vector_field(0.0, y))(jnp.asarray(y, dtype=float)))


def _conv_index(kind, n, i, j):
    """XPPAUT's k for term j of output i, or None where the term is dropped."""
    if kind == "even":
        k = abs(i + j)
        if k >= 2 * n:
            return None
        return abs(2 * n - 2 - k) if k >= n else k
    if kind == "zero":
        return i + j if 0 <= i + j < n else None
    return (2 * n + i + j) % n  # non-negative here, so Python's % is C's


def _conv_ref(kind, n, ncon, w, elem):
    out = np.zeros(n)
    for i in range(n):
        for j in range(-ncon, ncon + 1):
            k = _conv_index(kind, n, i, j)
            if k is not None:
                out[i] += w[j + ncon] * elem(i, k)
    return out


def _fref(x, y):
    return x * y + 2 * x - y**2


def _reference(y, g=1.5):
    """The whole model's right-hand side, from XPPAUT's loops."""
    names = (
        [f"a{i}" for i in range(5)]
        + [f"{b}{i}" for b in "pqrcezvo" for i in range(5)]
        + [f"m{i}" for i in range(3)]
        + [f"h{i}" for i in range(3)]
        + [f"x{i}" for i in range(4)]
        + [f"k{i}" for i in range(4)]
        + ["u"]
    )
    assert len(names) == len(y)
    a = y[:5]
    s = a**2 + 0.5
    table = list(y) + list(s)  # XPPAUT's variable table: the states, then the fixed
    tw = np.linspace(-6, 6, 13)
    w = 1 + 0.3 * tw + 0.1 * tw**2
    t10 = np.arange(10.0)
    sw = g * (t10 + 1) / 10
    ci = np.fmod(3 * t10 + 1, 7) - 1
    mw = np.sin(np.arange(15.0) + 1)
    ce = _conv_ref("even", 5, 6, w, lambda i, k: a[k])
    cz = _conv_ref("zero", 5, 2, w, lambda i, k: a[k])
    cp = _conv_ref("periodic", 5, 6, w, lambda i, k: a[k])
    cs = _conv_ref("even", 5, 2, w, lambda i, k: s[k])
    fe = _conv_ref("even", 5, 2, w, lambda i, k: _fref(s[k], a[i]))  # f(root2[k], root1[i])
    fz = _conv_ref("zero", 5, 6, w, lambda i, k: _fref(a[k], s[i]))
    sp, fs = np.zeros(5), np.zeros(5)
    for i in range(5):
        for j in range(2):
            c = int(ci[i * 2 + j])
            if c >= 0:
                sp[i] += sw[i * 2 + j] * table[c]  # index 5 reads the 6th variable, p0
                fs[i] += sw[i * 2 + j] * _fref(table[c], s[i])
    mm, fm = np.zeros(3), np.zeros(3)
    for j in range(3):
        for i in range(5):
            mm[j] += mw[j * 5 + i] * a[i]
            fm[j] += mw[j * 5 + i] * _fref(s[i], a[j])

    def findext(kind, vals, skip):
        imax, ymax, imin, ymin = 0, vals[0], 0, vals[0]
        for i in range(0, len(vals), skip):
            if kind in (0, 1) and vals[i] > ymax:
                imax, ymax = i, vals[i]
            if kind in (0, -1) and vals[i] < ymin:
                imin, ymin = i, vals[i]
        return np.array([ymax, imax, ymin, imin], dtype=float)

    fx = findext(0, s, 2)
    fmax = findext(1, a, 1)
    u = cz[0] + 10 * 0.0 + 100 * cz[4] + 1000 * 0.0
    return np.concatenate([-a, ce, cz, cp, cs, fe, fz, sp, fs, mm, fm, fx, fmax, [u]]), names


@pytest.fixture(scope="module")
def model():
    return jp.load_ode(MODEL)


def _states(n, seed):
    rng = np.random.default_rng(seed)
    y = rng.standard_normal(n)
    y[:5] = [0.3, -1.2, 0.7, 0.7, -0.1]  # a repeated maximum: findext keeps the first
    return y + 0.01 * rng.standard_normal(n) * (np.arange(n) >= 5)


def test_operators_match_xppaut_loops(model):
    n = len(model.state_names)
    for seed in (0, 1):
        y = _states(n, seed)
        want, names = _reference(y)
        assert list(model.state_names) == names
        np.testing.assert_allclose(_f(model, y), want, rtol=1e-13, atol=1e-13)


def test_weights_follow_parameters(model):
    import equinox as eqx

    y = _states(len(model.state_names), 2)
    m2 = eqx.tree_at(lambda m: m.params["g"], model, jnp.asarray(-0.4))
    want, _ = _reference(y, g=-0.4)
    np.testing.assert_allclose(_f(m2, y), want, rtol=1e-13, atol=1e-13)


def test_batched_states_scalar_path(model):
    """A batch of states, shape (n, B), goes through the per-element (scalar) evaluation;
    every operator must give the same numbers as one state at a time."""
    n = len(model.state_names)
    ys = np.stack([_states(n, s) for s in (3, 4, 5)], axis=1)
    got = np.asarray(jax.jit(lambda y: model.vector_field(0.0, y))(jnp.asarray(ys)))
    for b in range(3):
        np.testing.assert_allclose(got[:, b], _reference(ys[:, b])[0], rtol=1e-13, atol=1e-13)


def test_specials_are_vectorized_not_unrolled():
    """A conv of 400 cells and 201 weights traces to a handful of operations (one gather, one
    contraction), not 400 x 201 terms: the jaxpr stays small."""
    text = (
        "table w % 201 -100 100 exp(-abs(t)/10)/20\n"
        "special z=conv(even,400,100,w,u0)\n"
        "u[0..399]'=-u[j]+z([j])\ndone\n"
    )
    m = jp.load_ode(text)
    jaxpr = jax.make_jaxpr(lambda y: m.vector_field(0.0, y))(jnp.zeros(400))
    assert len(jaxpr.jaxpr.eqns) < 200, len(jaxpr.jaxpr.eqns)


_PRE = "table w % 5 -2 2 1+t\ntable ix % 10 0 9 flr(t/2)\ntable q % 10 0 9 pp*t\n"
_PRE += "table big % 100000 0 1 t\nf(x,y)=x-y\ng(x)=x\npar pp=1\n"
_POST = "x[0..4]'=-x[j]\ny'=-y\n"


@pytest.mark.parametrize(
    "special, line, message",
    [
        ("special z=conv(odd,5,2,w,x0)", 8, "is not a convolution type"),
        ("special z=conv(even,5,n,w,x0)", 8, "positive integer literal"),
        ("special z=conv(even,5,2.5,w,x0)", 8, "positive integer literal"),
        ("special z=conv(even,5,-2,w,x0)", 8, "positive integer literal"),
        ("special z=conv(even,5,2,nosuch,x0)", 8, "'nosuch' is not a table"),
        ("special z=conv(even,5,3,w,x0)", 8, "table w has 5 values, conv with ncon=3 reads 7"),
        ("special z=conv(even,50,2,w,x0)", 8, "past the end of XPPAUT's variable table"),
        ("special z=conv(even,5,2,w,nosuch)", 8, "is not a state variable or fixed"),
        ("special z=conv(even,1,1,w,y)", 8, "reads outside the 1 variables"),
        ("special z=conv(even,5,2,w)", 8, "takes 5 arguments"),
        ("special z=conv(even,5,300000,w,x0)", 8, "table w has 5 values, conv with ncon"),
        ("special z=conv(even,3000,49000,big,x0)", 8, "3000 x 98001 terms (limit"),
        ("special z conv(even,5,2,w,x0)", 8, "syntax error"),
        ("special z=foo(1,2)", 8, "unknown special operator 'foo'"),
        ("special z=sparse(5,2,w,ix,x0)", 8, "table w has 5 values, sparse of 5 x 2 reads"),
        ("special z=sparse(2,2,w,w,x0)", 8, ""),  # w as indices: static, reaches x3: loads
        ("special z=sparse(2,2,w,q,x0)", 8, "must not depend on"),
        ("special z=fconv(even,5,2,w,x0,x0,nof)", 8, "not a function of two arguments"),
        ("special z=fmmult(2,2,w,x0,x0,g)", 8, "not a function of two arguments"),
        ("special z=fmmult(2,2,w,x0,x0,exp)", 8, "exp takes one argument"),
        ("special z=findext(2,5,1,x0)", 8, "findext's type must be -1, 0 or 1"),
        ("special z=mmult(3,2,w,x0)", 8, "table w has 5 values, mmult of 3 x 2 reads 6"),
        ("special z=delmmult(2,2,w,w,x0)", 8, "special delmmult (network coupling"),
        ("special z=delspar(2,2,w,ix,w,x0)", 8, "special delspar (sparse coupling"),
        ("special z=gill(0,y)", 8, "special gill (Gillespie's stochastic"),
        ("special z=fftcon(0,5,w,x0)", 8, "special fftcon"),
        ("special z=interp(0,5,x0)", 8, "special interp"),
        ("special z=import(a.so,f,1,x0)", 8, "special import (C-coded"),
        ("special y=conv(even,5,2,w,x0)", 10, "'y' is already defined"),
    ],
)
def test_special_refusals_name_line(special, line, message):
    text = _PRE + special + "\n" + _POST + "done\n"
    if not message:
        jp.load_ode(text)
        return
    with pytest.raises(jp.ODEFileError) as e:
        jp.load_ode(text)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"<string>:{line}: "), msg
    assert message in msg, msg


@pytest.mark.parametrize(
    "body, line, message",
    [
        ("s=z(0)\nx[0..4]'=s-x[j]\ny'=-y\n", 7, "fixed quantity s reads special z"),
        ("h(u)=z(u)\ns=h(1)\nx[0..4]'=s-x[j]\ny'=-y\n", 8, "fixed quantity s reads special z"),
        ("x[0..4]'=z-x[j]\ny'=-y\n", 7, "used without arguments"),
        ("x[0..4]'=z(1,2)-x[j]\ny'=-y\n", 7, "z takes 1 argument(s), got 2"),
        ("x[0..4]'=m(4)-x[j]\ny'=-y\n", 7, "of a findext special must be a number 0..3"),
        ("x[0..4]'=m(y)-x[j]\ny'=-y\n", 7, "of a findext special must be a number 0..3"),
        ("x[0..4]'=-x[j]\ny'=-y\nglobal 1 y-1 {y=set(x0,1,17)}\n", 9, "set(x, k, value)"),
    ],
)
def test_special_use_refusals(body, line, message):
    text = (
        "table w % 5 -2 2 1+t\nspecial z=conv(even,5,2,w,x0)\n"
        "special m=findext(0,5,1,x0)\nf(a)=a\npar q=1\nnumber nn=2\n" + body + "done\n"
    )
    with pytest.raises(jp.ODEFileError) as e:
        jp.load_ode(text)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"<string>:{line}: "), msg
    assert message in msg, msg


def test_special_reading_t_makes_the_model_time_dependent():
    text = "table w % 3 -1 1 1\ns[0..2]=x[j]*t\nspecial z=conv(zero,3,1,w,s0)\n"
    text += "x[0..2]'=z([j])-x[j]\ndone\n"
    assert jp.load_ode(text).explicit_time
    assert not jp.load_ode(text.replace("*t", "*2")).explicit_time


def test_network_file_simulates_like_a_scipy_reference():
    """nnet2.ode's network (51 cells, an even convolution of 25 weights), written here as a
    matrix from XPPAUT's loop, integrated by scipy's DOP853 at 1e-11: jp.simulate of the loaded
    file agrees to 1e-7 at t = 10 from a bump (both solve to ~1e-10; the flow is contracting)."""
    from scipy.integrate import solve_ivp

    text = (
        "tabular wgt % 25 -12 12 1/25\nf(u)=1/(1+exp(-beta*u))\n"
        "special k=conv(even,51,12,wgt,u0)\nu[0..50]'=-u[j]+f(a*k([j])-thr)\n"
        "par c=2,a=4,beta=10,thr=1\ndone\n"
    )
    m = jp.load_ode(text)
    n, ncon = 51, 12
    wmat = np.zeros((n, n))
    for i in range(n):
        for j in range(-ncon, ncon + 1):
            k = _conv_index("even", n, i, j)
            if k is not None:
                wmat[i, k] += 1 / 25

    def rhs(t, u):
        return -u + 1 / (1 + np.exp(-10 * (4 * (wmat @ u) - 1)))

    u0 = np.where(np.abs(np.arange(n) - 20) < 6, 0.9, 0.05)
    ref = solve_ivp(rhs, (0, 10), u0, method="DOP853", rtol=1e-11, atol=1e-12).y[:, -1]
    sim = jp.simulate(m, u0, t1=10.0, num_samples=3)
    assert bool(sim.ok)
    got = np.asarray(sim.ys[-1])
    np.testing.assert_allclose(got, ref, rtol=1e-7, atol=1e-8)
    # the bump persists and spreads, bounded in (0, 1): a sensible network, not a trivial one
    assert 0.5 < got.max() < 1 and got.min() > 0 and got[20] > 0.9


# -- XPPAUT itself (optional) ---------------------------------------------------------------


def test_model_matches_xppaut_engine(tmp_path):
    """The model above, every boundary type and argument order, against XPPAUT's engine."""
    pytest.importorskip("xpplab")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    sys.path.insert(0, os.path.join(root, "benchmarks"))
    import ode_census

    path = tmp_path / "special.ode"
    path.write_text(MODEL)
    m = jp.load_ode(str(path))
    n = len(m.state_names)
    ys = [_states(n, s) for s in (6, 7)]
    out = ode_census.xppaut(str(path), [(y.tolist(), 0.0) for y in ys])
    assert out.get("loads"), out
    assert out["variables"] == list(m.state_names)
    for y, want in zip(ys, out["rhs"]):
        assert ode_census.rhs_error(_f(m, y), want) <= 1e-12


def test_corpus_special_files_match_xppaut():
    """The corpus files that special makes loadable: the census's check (1e-12 relative at
    the initial state and two random states, same names and initial state)."""
    from test_ode_arrays import _compare_with_xppaut

    files = ["amari.ode", "amarig.ode", "amari2.ode", "nnet2.ode", "kuramot100m.ode"]
    for row in _compare_with_xppaut(files):
        assert row["status"] == "loads" and row["rhs_ok"], row


def test_fuzz_mutated_special_files(tmp_path):
    """Mutations of the model above (test_ode_hostile's mutator, plus hostile special lines):
    every outcome is a model whose vector field and aux outputs trace, or one line of
    ODEFileError naming the file and a line inside it."""
    import random

    from test_ode_hostile import _mutate

    hostile = [
        "special zz=conv(even,5,2,w,a0",
        "special zz=conv(even,99999999999,2,w,a0)",
        "special zz=sparse(5,2,sw,ci,zz)",
        "special zz=fmmult(5,3,mw,a0,s0,zz)",
        "special zz=findext(0,5,0,s0)",
        "special =conv(even,5,2,w,a0)",
        "aux az=ce(1.5)+fx(3)+sp(t)",
        "s9=ce(1)",
        "special ce=conv(even,5,2,w,a0)",
    ]
    rng = random.Random(28)
    outcomes = {"loaded": 0, "refused": 0}
    for k in range(200):
        text = MODEL.strip()
        if rng.random() < 0.4:
            lines = text.splitlines()
            lines.insert(rng.randrange(len(lines)), rng.choice(hostile))
            text = "\n".join(lines)
        text = _mutate(rng, text)
        path = tmp_path / f"f{k % 5}.ode"
        path.write_text(text)
        try:
            m = jp.load_ode(str(path))
        except jp.ODEFileError as e:
            s = str(e)
            assert "\n" not in s and s.startswith(f"{path}:"), s
            outcomes["refused"] += 1
            continue
        except Exception as e:  # pragma: no cover (the failure this test exists to catch)
            raise AssertionError(f"case {k}: {type(e).__name__}: {e}\n--- file ---\n{text}") from e
        y = m.default_y0
        # A mutation may make the file a map (a `meth=discrete` or `x(t+1)=` line) or a delay
        # equation: its step, or its field on a constant history.
        if m.kind == "map":
            step = m.next_state
        elif m.kind == "delay":
            step = m.constant_history_field
        else:
            step = m.vector_field
        jax.eval_shape(lambda y, step=step: step(0.0, y), y)
        jax.eval_shape(lambda y, m=m: m.aux(0.0, y), y)
        outcomes["loaded"] += 1
    assert outcomes["loaded"] > 10 and outcomes["refused"] > 100, outcomes


@pytest.mark.slow
def test_amari_bump_matches_xppaut_run():
    """amari.ode (200 cells, a Mexican-hat convolution of a Heaviside): jp.simulate to t = 100
    reaches the same stationary bump as XPPAUT's own run (its Euler steps, dt = 0.05), to
    1e-6 (both are at the bump to ~1e-8 by then: measured 1.5e-8)."""
    xpplab = pytest.importorskip("xpplab")
    path = os.path.join(os.path.dirname(xpplab.__file__), "examples", "amari.ode")
    m = jp.load_ode(path)
    sim = jp.simulate(m, m.default_y0, t1=100.0, num_samples=3)
    assert bool(sim.ok)
    u = np.asarray(sim.ys[-1])
    x = xpplab.load(path)
    try:
        run = x.run(total=100)
        want = np.array([np.asarray(run[f"U{i}"])[-1] for i in range(200)])
    finally:
        x.close()
    np.testing.assert_allclose(u, want, atol=1e-6)
    active = np.flatnonzero(u > 0)
    assert 10 < active.size < 60 and 80 < active.mean() < 120  # one bump around the start
