"""XPPAUT arrays in .ode files: x[a..b]' = ..., [j] index arithmetic, sum(i1,i2)of(...), shift.

Truth: closed-form right-hand sides written out in numpy (the expansion XPPAUT does as text,
form_ode.c's search_array/subsk), at tolerance 1e-14 relative (the same floating-point
operations in another order). When xpplab (XPPAUT's engine, GPL, optional) is installed, the
corpus array files are also compared with XPPAUT's own right-hand side at 1e-12, as
benchmarks/ode_census.py does.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp

jax.config.update("jax_enable_x64", True)


def _f(model, y, t=0.0):
    return np.asarray(jax.jit(lambda t, y: model.vector_field(t, y))(t, jnp.asarray(y)))


def _y(n, seed=0):
    return np.random.default_rng(seed).standard_normal(n)


def test_diffusion_chain_with_boundaries():
    # v[j+1] at the last cell and v[j-1] at the first are the fixed quantities v0, v6:
    # XPPAUT's names, made by gluing the index to the name.
    m = jp.load_ode(
        "par d=0.7\nv0=v1\nv6=2*v5\nv[1..5]'=-v[j]^3+d*(v[j+1]-2*v[j]+v[j-1])+[j]\ndone\n"
    )
    assert m.state_names == ("v1", "v2", "v3", "v4", "v5")
    y = _y(5)
    ext = np.concatenate([[y[0]], y, [2 * y[-1]]])
    want = -(y**3) + 0.7 * (ext[2:] - 2 * y + ext[:-2]) + np.arange(1, 6)
    np.testing.assert_allclose(_f(m, y), want, rtol=1e-14, atol=1e-14)


def test_declarations_order_and_scaled_index():
    # descending range (XPPAUT writes x3, x2, x1 in that order), init/x(0)/par/aux arrays,
    # [j*2] (XPPAUT's subsk: 2 j), literal indices (x[1] is x1)
    m = jp.load_ode(
        "par a[1..3]=0.5\n"
        "x[3..1]'=a[j]*x[j]+[j*2]\n"
        "y'=x[1]-y\n"
        "init x[1..3]=0.25\n"
        "x[2..3](0)=2\n"
        "aux s[1..2]=x[j]+10*[j]\n"
        "done\n"
    )
    assert m.state_names == ("x3", "x2", "x1", "y")
    np.testing.assert_array_equal(m.default_y0, [2.0, 2.0, 0.25, 0.0])
    assert set(m.params) == {"a1", "a2", "a3"}
    y = _y(4, 1)
    x3, x2, x1, yy = y
    np.testing.assert_allclose(
        _f(m, y), [0.5 * x3 + 6, 0.5 * x2 + 4, 0.5 * x1 + 2, x1 - yy], rtol=1e-14, atol=1e-14
    )
    ys = jnp.asarray(np.stack([y, 2 * y]))  # aux with batch axes
    aux = m.aux(0.0, ys)
    np.testing.assert_allclose(aux["s1"], ys[:, 2] + 10, rtol=1e-14)
    np.testing.assert_allclose(aux["s2"], ys[:, 1] + 20, rtol=1e-14)


def test_sum_shift_and_fixed_arrays():
    # Kuramoto-like all-to-all coupling through sum/shift, a fixed array read by shift, a
    # j-dependent sum bound, and a recurrence (an[j] uses an[j-1]: evaluated per element).
    m = jp.load_ode(
        "par k=0.3\n"
        "c[0..3]=cos(x[j])\n"
        "an0=0\n"
        "an[1..3]=an[j-1]+x[j]\n"
        "x[0..3]'=1+[j]/10+k*sum(0,3)of(sin(shift(x0,i')-x[j]))+sum(1,[j])of(i')\n"
        "z'=sum(0,3)of(shift(c0,i'))+an3\n"
        "aux tot=sum(0,4)of(shift(x0,i'))\n"
        "done\n"
    )
    y = _y(5, 2)
    x = y[:4]
    coup = np.sin(x[None, :] - x[:, None]).sum(axis=1)
    tri = np.array([0, 1, 3, 6])
    want = np.concatenate(
        [1 + np.arange(4) / 10 + 0.3 * coup + tri, [np.cos(x).sum() + x[1:].sum()]]
    )
    np.testing.assert_allclose(_f(m, y), want, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(m.aux(0.0, jnp.asarray(y))["tot"], y.sum(), rtol=1e-14)
    ys = np.stack([y, 2 * y, -y])  # aux with batch axes: one sum per state
    np.testing.assert_allclose(m.aux(0.0, jnp.asarray(ys))["tot"], ys.sum(axis=1), rtol=1e-14)
    ys = ys.reshape(1, 3, 5)
    np.testing.assert_allclose(m.aux(0.0, jnp.asarray(ys))["tot"], ys.sum(axis=2), rtol=1e-14)


def test_scalar_sum_first_met_inside_a_template():
    # s (a sum) is first evaluated while the x template runs, then gathered through c0 by the
    # y template: it must keep its scalar shape (a regression: it picked up the j axis).
    m = jp.load_ode(
        "s=sum(0,2)of(shift(x0,i'))\nc0=s\nc1=1\nx[0..2]'=s-x[j]\ny[0..1]'=c[j]\ndone\n"
    )
    np.testing.assert_allclose(_f(m, [1.0, 2, 3, 4, 5]), [5, 4, 3, 6, 1], rtol=1e-15)


def test_vectorized_not_unrolled():
    """A 200-cell chain traces as one template: its jaxpr has a few dozen operations, not
    thousands, and loads, traces and compiles in seconds (measured ~0.4 s)."""
    text = (
        "par d=5,i=0.1\nf(v,w)=i-v^3/3+v-w\nv0=v1\nv201=v200\n"
        "v[1..200]'=f(v[j],w[j])+d*(v[j+1]-2*v[j]+v[j-1])\nw[1..200]'=0.08*(v[j]+0.7-0.8*w[j])\n"
        "done\n"
    )
    t0 = time.perf_counter()
    m = jp.load_ode(text)
    jaxpr = jax.make_jaxpr(lambda y: m.vector_field(0.0, y))(jnp.zeros(400))
    _f(m, np.zeros(400))
    assert time.perf_counter() - t0 < 20.0
    assert len(jaxpr.jaxpr.eqns) < 100, len(jaxpr.jaxpr.eqns)
    y = _y(400, 3)
    v, w = y[:200], y[200:]
    ext = np.concatenate([[v[0]], v, [v[-1]]])
    dv = 0.1 - v**3 / 3 + v - w + 5 * (ext[2:] - 2 * v + ext[:-2])
    np.testing.assert_allclose(
        _f(m, y), np.concatenate([dv, 0.08 * (v + 0.7 - 0.8 * w)]), rtol=1e-13, atol=1e-13
    )


@pytest.mark.parametrize(
    "text, line, message",
    [
        ("x[1..n]'=-x[j]\ndone", 1, "array range [1..n] must be two integers"),
        ("x[0..3]'=-x[j-1]\ndone", 1, "array index -1"),
        ("x'=y[j]\ny'=-x\ndone", 1, "[j] outside an array line"),
        ("x[1..3]'=x[n]\ndone", 1, "array index [n] must be a non-negative integer"),
        ("x[1..3]'=x[j*2+1]\ndone", 1, "is not j, j+n, j-n or j*n"),
        ("x[1..2]'=x[1..2]\ndone", 1, "two array ranges"),
        ("x[1..3]'=-x[j+1]\ndone", 1, "unknown name 'x4'"),
        ("x[1..3]'=-x[j\ndone", 1, "array index without ']'"),
        ("x[1..2]'=shift(x1,i')\ndone", 1, "i' outside sum"),
        ("x[1..2]'=sum(0,5)of(shift(x1,i'))\ndone", 1, "reaches position 2"),
        ("par n=2\nx[1..2]'=sum(0,n)of(i')\ndone", 2, "bounds of sum(0,n)"),
        ("x[1..2]'=sum(0,1)of(sum(0,1)of(i'))\ndone", 1, "nested sum"),
        ("x[1..2]'=shift(x1,x2)\ndone", 1, "offset of shift(x1,x2)"),
        ("x[1..9999]'=0\ndone", 1, "has 9999 elements"),
        ("x[1..2]'=x[j]y\ndone", 1, "a name or number right after ']'"),
        ("%[1..3]\nx[j]'=0\n%\ndone", 1, "for-loop"),
    ],
)
def test_array_refusals_name_line(text, line, message):
    with pytest.raises(jp.ODEFileError) as e:
        jp.load_ode(text)
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith(f"<string>:{line}: "), msg
    assert message in msg, msg


# -- XPPAUT itself (optional) ---------------------------------------------------------------

_CENSUS = os.path.join(os.path.dirname(__file__), "..", "benchmarks", "ode_census.py")


def _compare_with_xppaut(files):
    """Runs the census on ``files`` in a subprocess and returns its rows."""
    pytest.importorskip("xpplab")
    code = (
        "import sys, json; sys.path.insert(0, 'benchmarks'); import ode_census as c, os;"
        "print('@@' + json.dumps([c.census_one(os.path.join(c.EXAMPLES, f)) "
        "for f in sys.argv[1:]]))"
    )
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    p = subprocess.run(
        [sys.executable, "-c", code, *files], capture_output=True, text=True, cwd=root, timeout=600
    )
    import json

    line = next(ln for ln in p.stdout.splitlines() if ln.startswith("@@"))
    return json.loads(line[2:])


@pytest.mark.slow
def test_lecdiff200_matches_xppaut():
    (row,) = _compare_with_xppaut(["lecdiff200.ode"])
    assert row["status"] == "loads" and row["rhs_ok"], row


@pytest.mark.slow
def test_corpus_array_files_match_xppaut():
    files = [
        "chemotax.ode",
        "itoy.ode",
        "lamprey.ode",
        "lecsimp2.ode",
        "lorenz2.ode",
        "toy_ok.ode",
        "waterwheel.ode",
        "wave.ode",
        "wcring.ode",
    ]
    for row in _compare_with_xppaut(files):
        assert row["status"] == "loads" and row["rhs_ok"], row


@pytest.mark.slow
def test_array_model_limit_cycle_closed_form():
    """A ring of three Stuart-Landau oscillators written as arrays, diffusively coupled (the
    ring closed by the fixed quantities x0 = x3, x4 = x1): the in-phase cycle has radius 1 and
    period 2 pi / w exactly. Through load_ode and find_limit_cycle (tolerance 1e-9 relative:
    the shooting solves to ~1e-12)."""
    m = jp.load_ode(
        "par w=1.3,d=0.2\n"
        "x0=x3\nx4=x1\ny0=y3\ny4=y1\n"
        "x[1..3]'=x[j]-(x[j]^2+y[j]^2)*x[j]-w*y[j]+d*(x[j+1]-2*x[j]+x[j-1])\n"
        "y[1..3]'=y[j]-(x[j]^2+y[j]^2)*y[j]+w*x[j]+d*(y[j+1]-2*y[j]+y[j-1])\n"
        "init x[1..3]=1\n"
        "done\n"
    )
    cycle = jp.find_limit_cycle(m, period_guess=5.0)
    assert abs(cycle.period - 2 * np.pi / 1.3) <= 1e-9 * (2 * np.pi / 1.3)
    states = np.asarray(cycle.states)
    np.testing.assert_allclose(states[:, 0] ** 2 + states[:, 3] ** 2, 1.0, atol=1e-8)
