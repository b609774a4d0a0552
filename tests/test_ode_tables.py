"""XPPAUT tables in .ode files: ``table name % n xlo xhi formula`` and ``table name file``.

Truth: numpy's ``np.interp`` on the same grid inside ``[xlo, xhi]`` and the straight line
through the first or last two points outside it (XPPAUT's tabular.c ``lookup``), at 1e-13
(the same arithmetic in another order).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp

jax.config.update("jax_enable_x64", True)


def _f(model, y):
    return np.asarray(jax.jit(lambda y: model.vector_field(0.0, y))(jnp.asarray(y, dtype=float)))


def _xpp_lookup(xs, ys, x):
    x = np.asarray(x, dtype=float)
    inside = np.interp(x, xs, ys)
    left = ys[0] + (ys[1] - ys[0]) * (x - xs[0]) / (xs[1] - xs[0])
    right = ys[-1] + (ys[-1] - ys[-2]) * (x - xs[-1]) / (xs[-1] - xs[-2])
    return np.where(x < xs[0], left, np.where(x > xs[-1], right, inside))


def test_formula_table_interpolates_and_follows_parameters():
    m = jp.load_ode("par a=2\ntable w % 11 0 1 a*t^2+sin(3*t)\nx'=w(x)\ny'=w(y)-y\ndone\n")
    xs = np.linspace(0, 1, 11)
    for x in [0.0, 0.3, 0.35, 0.999, 1.0, -0.25, 1.7, 0.05]:
        want = _xpp_lookup(xs, 2 * xs**2 + np.sin(3 * xs), x)
        np.testing.assert_allclose(_f(m, [x, 0.0])[0], want, rtol=1e-13, atol=1e-15)
    m3 = eqx.tree_at(lambda m: m.params["a"], m, jnp.asarray(3.0))  # the table follows a
    want = _xpp_lookup(xs, 3 * xs**2 + np.sin(3 * xs), 0.35)
    np.testing.assert_allclose(_f(m3, [0.35, 0.0])[0], want, rtol=1e-13)


def test_table_over_an_array():
    m = jp.load_ode("table w % 4 0 3 10*t+1\nx[0..3]'=w([j]+0.5)-x[j]\ndone\n")
    y = np.arange(4.0) / 7
    np.testing.assert_allclose(_f(m, y), 10 * (np.arange(4) + 0.5) + 1 - y, rtol=1e-14)


def test_file_table_relative_to_ode_file(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "v.tab").write_text("5\n0\n2\n1\n4\n2\n-1\n0.5\n")
    (tmp_path / "m.ode").write_text("table f sub/v.tab\nx'=f(x)\ny'=-y\ndone\n")
    (tmp_path / "s.tab").write_text("i5\n0\n2\n1\n4\n2\n-1\n0.5\n")
    (tmp_path / "s.ode").write_text("table g s.tab\nx'=g(x)\ny'=-y\ndone\n")
    m = jp.load_ode(str(tmp_path / "m.ode"))
    s = jp.load_ode(str(tmp_path / "s.ode"))
    xs, ys = np.linspace(0, 2, 5), np.array([1, 4, 2, -1, 0.5])
    for x in [0.1, 0.75, 1.9, -0.5, 2.5]:
        np.testing.assert_allclose(_f(m, [x, 0])[0], _xpp_lookup(xs, ys, x), rtol=1e-13)
    # 'i' files: XPPAUT's step lookup inside the range (the value at the left grid point)
    np.testing.assert_allclose(_f(s, [0.75, 0])[0], 4.0, rtol=0)
    np.testing.assert_allclose(_f(s, [1.9, 0])[0], -1.0, rtol=0)


@pytest.mark.parametrize(
    "content, line, message",
    [
        ("3\n0\n1\n1\nabc\n2\n", 5, "not a number"),
        ("3\n0\n1\n1\n2\n", 5, "ends after 2 of its 3 values"),
        ("3\n1\n1\n1\n2\n3\n", 3, "xlo must be below xhi"),
        ("xyvals\n3\n0 1\n", 1, "first line must be the number of points"),
        ("3\n0\n1\n1\n2\n3\n4\n", 7, "more lines than the 3 values"),
        ("999999999\n0\n1\n", 1, "points (from 2 to"),
    ],
)
def test_bad_table_files_name_their_line(tmp_path, content, line, message):
    (tmp_path / "t.tab").write_text(content)
    (tmp_path / "m.ode").write_text("table f t.tab\nx'=f(x)\ny'=-y\ndone\n")
    with pytest.raises(jp.ODEFileError) as e:
        jp.load_ode(str(tmp_path / "m.ode"))
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"{tmp_path / 't.tab'}:{line}: "), msg
    assert message in msg, msg


@pytest.mark.parametrize(
    "text, message",
    [
        ("table f nofile.tab\nx'=f(x)\ny'=-y\ndone", "table file"),
        ("table f % 1 0 1 t\nx'=f(x)\ny'=-y\ndone", "1 points"),
        ("table f % 5 1 0 t\nx'=f(x)\ny'=-y\ndone", "xlo must be below xhi"),
        ("table f % 5 0 1 t+x\nx'=f(x)\ny'=-y\ndone", "unknown name 'x' in table f"),
        ("table f @ g.tab\nx'=f(x)\ny'=-y\ndone", "two-variable tables"),
        ("table f % 5 0 1 t\nx'=f\ny'=-y\ndone", "used without arguments"),
        ("table f % 5 0 1 t\nx'=f(x,y)\ny'=-y\ndone", "f takes 1 argument"),
    ],
)
def test_table_refusals(text, message):
    with pytest.raises(jp.ODEFileError) as e:
        jp.load_ode(text)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("<string>:"), msg
    assert message in msg, msg


@pytest.mark.slow
def test_corpus_table_files_match_xppaut():
    from test_ode_arrays import _compare_with_xppaut

    for row in _compare_with_xppaut(["kuramot100.ode", "kuramot100w.ode"]):
        assert row["status"] == "loads" and row["rhs_ok"], row
