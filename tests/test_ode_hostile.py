""".ode files as untrusted input (issue 26 section 3, issue 25 section 4): every bad file is one
line of `ODEFileError` naming file:line and the construct; legal files load, however deep or
long; what a file may cost is bounded.

The fuzz test mutates the test files (and grafts hostile lines and random deep or long
expressions into them) and requires that each result either loads, with its vector field and
aux outputs traceable, or raises `ODEFileError` with one line that starts with ``file:line:``
(or ``file:`` for whole-file errors). Nothing else may escape: no RecursionError,
ZeroDivisionError, OverflowError, KeyError, TypeError, nor a ValueError without file:line. The
default suite runs 300 cases (a few seconds); the slow one 3000.
"""

import os
import random

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp
from jaxphase._ode.model import MAX_FILE_BYTES
from jaxphase._ode.translate import MAX_OPERATIONS

DATA = os.path.join(os.path.dirname(__file__), "data")
BASE = "x'=y\ny'=-x\n"


def _refused(tmp_path, text, line, *fragments, construct=None):
    """The file's error: one line, ``file:line: ...``, containing every fragment."""
    f = tmp_path / "hostile.ode"
    f.write_text(text)
    with pytest.raises(jp.ODEFileError) as e:
        jp.load_ode(str(f))
    s = str(e.value)
    assert "\n" not in s, s
    where = f"{f}:{line}: " if line is not None else f"{f}: "
    assert s.startswith(where), s
    for frag in fragments:
        assert frag in s, s
    assert e.value.line == line
    if construct is not None:
        assert e.value.construct == construct, (e.value.construct, s)
    return s


# -- constant arithmetic ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, line, fragment",
    [
        # Declaration values are numbers: XPPAUT reads them with atof, so "1/0" is 1 there.
        ("par a=1/0\nx'=a\ny'=-x\n", 1, "the value of 'a' must be a number, got '1/0'"),
        ("par a=0^-1\nx'=a\ny'=-x\n", 1, "got '0^-1' (XPPAUT would read 0"),
        ("par a=1e308^2\nx'=a\ny'=-x\n", 1, "XPPAUT would read 1e308 and ignore the rest"),
        ("par a=2*pi\nx'=a\ny'=-x\n", 1, "write a derived one, !a = 2*pi"),
        ("x(0)=1/0\n" + BASE, 1, "the value of 'x' must be a number, got '1/0'"),
        ("init x=1/0\n" + BASE, 1, "the value of 'x' must be a number"),
        ("number z=1/0\n" + BASE, 1, "the value of 'z' must be a number"),
        ("par a=1e400\nx'=a\ny'=-x\n", 1, "the value of 'a' is not a finite number: '1e400'"),
        # Constant parts of expressions must be finite.
        ("x'=y+1/0\ny'=-x\n", 1, "in x': the constant (1/0) evaluates to inf"),
        ("x'=y\ny'=-x+0^-1\n", 2, "in y': the constant (0^(-1)) evaluates to inf"),
        ("x'=y+1e308^2\ny'=-x\n", 1, "evaluates to inf"),
        ("x'=y+(-8)^(1/3)\ny'=-x\n", 1, "evaluates to nan"),
        ("x'=y+exp(1000)\ny'=-x\n", 1, "the constant exp(1000) evaluates to inf"),
        ("number z=0\nx'=y+1/z\ny'=-x\n", 2, "the constant (1/z) evaluates to inf"),
        ("f(u)=u+1/0\nx'=f(y)\ny'=-x\n", 1, "in function f: the constant (1/0)"),
        ("x'=y\ny'=-x\naux e=ln(0)\n", 3, "in aux e: the constant ln(0) evaluates to -inf"),
        ("q=1/0*x\nx'=q\ny'=-x\n", 1, "in q: the constant (1/0)"),
    ],
)
def test_constant_arithmetic_refused(tmp_path, text, line, fragment):
    s = _refused(tmp_path, text, line, fragment)
    assert s.count(":") >= 2


def test_run_time_arithmetic_is_ieee():
    """With a parameter or a state involved, nothing is known before the run: IEEE arithmetic,
    as XPPAUT's C (its division guard aside), never a Python exception while tracing. Values
    computed from numbers at trace time (a user function of a constant) follow C too."""
    m = jp.load_ode("f(u)=1/u\ng(u)=u^-1\nx'=y+f(0)\ny'=-x+g(0)*0+1e308*c\npar c=10\n")
    got = np.asarray(m.vector_field(0.0, jnp.zeros(2)))
    assert got[0] == np.inf and np.isnan(got[1])
    m = jp.load_ode("par z=0\nx'=y/z\ny'=-x\n")
    assert np.isnan(np.asarray(m.vector_field(0.0, jnp.zeros(2)))[0])  # 0/0
    m = jp.load_ode("par b=-8\nx'=b^(1/3)+y\ny'=x^0.5\n")  # negative bases, fractional powers
    assert np.isnan(np.asarray(m.vector_field(0.0, jnp.array([-1.0, 1.0])))).all()


# -- depth and length ---------------------------------------------------------------------------


def _jit_field(m, y):
    return np.asarray(jax.jit(lambda y: m.vector_field(0.0, y))(jnp.asarray(y)))


def test_deep_and_long_expressions_load():
    """300 nested parentheses, a 2000-term sum and a chain of 1500 user functions are legal:
    they load, trace under jit and differentiate (jacfwd) with the right values."""
    m = jp.load_ode("x'=" + "(" * 300 + "y" + "+1)" * 300 + "\ny'=-x\n")
    np.testing.assert_array_equal(_jit_field(m, [1.0, 2.0]), [302.0, -1.0])
    m = jp.load_ode("x'=" + "+".join(["y"] * 2000) + "\ny'=" + "-x" * 3 + "\n")
    np.testing.assert_array_equal(_jit_field(m, [1.0, 2.0]), [4000.0, -3.0])
    chain = "f0(u)=u\n" + "".join(f"f{i}(u)=f{i - 1}(u)+0\n" for i in range(1, 1501))
    m = jp.load_ode(chain + "x'=f1500(y)\ny'=-x\n")
    y = jnp.array([1.0, 2.0])
    np.testing.assert_array_equal(_jit_field(m, y), [2.0, -1.0])
    jac = jax.jit(jax.jacfwd(lambda y: m.vector_field(0.0, y)))(y)
    np.testing.assert_array_equal(jac, [[0.0, 1.0], [-1.0, 0.0]])
    # 10^4 unary minus and 10^4 parentheses: a tree 10^4 deep, evaluated without recursion.
    m = jp.load_ode("x'=" + "-" * 10000 + "y\ny'=" + "(" * 10000 + "x" + ")" * 10000 + "\n")
    np.testing.assert_array_equal(_jit_field(m, [3.0, 2.0]), [2.0, 3.0])


def test_deep_fixed_quantities_and_if():
    """Fixed quantities chained 1000 deep and nested if()then()else() (each evaluated once)."""
    fixed = "q0=x\n" + "".join(f"q{i}=q{i - 1}*1\n" for i in range(1, 1001))
    m = jp.load_ode(fixed + "x'=q1000+y\ny'=-x\n")
    np.testing.assert_array_equal(_jit_field(m, [1.0, 2.0]), [3.0, -1.0])
    nest = "y"
    for _ in range(200):
        nest = f"if(x>0)then({nest})else(0)"
    m = jp.load_ode(f"x'={nest}\ny'=-x\n")
    np.testing.assert_array_equal(_jit_field(m, [1.0, 2.0]), [2.0, -1.0])


def test_beyond_limits_one_line(tmp_path):
    """An expansion past MAX_OPERATIONS (an exponential function chain: 2^60 operations) and a
    file past MAX_FILE_BYTES are refused in one line, quickly."""
    expo = "f0(u)=u\n" + "".join(f"f{i}(u)=f{i - 1}(u)*f{i - 1}(u)\n" for i in range(1, 61))
    s = _refused(
        tmp_path, expo + BASE.replace("y'=-x", "y'=f60(x)"), 63, "operations", construct="size"
    )
    assert f"limit {MAX_OPERATIONS}" in s
    big = "x'=y\ny'=-x\n" + "# padding\n" * (MAX_FILE_BYTES // 10 + 1)
    _refused(tmp_path, big, None, "bytes; .ode files are read up to")


# -- paths, methods, constructs -----------------------------------------------------------------


def test_path_with_equals_sign_is_a_path(tmp_path, capsys):
    d = tmp_path / "runs" / "dir=1"
    d.mkdir(parents=True)
    f = d / "vdp.ode"
    f.write_text(open(os.path.join(DATA, "van_der_pol.ode")).read())
    m = jp.load_ode(str(f), mu=2.0)
    assert m.source == str(f) and m.parameters()["mu"] == 2.0
    assert jp.load_ode(f).source == str(f)  # a PathLike too
    with pytest.raises(ValueError, match=r"no such \.ode file: .*dir=1/nope\.ode"):
        jp.load_ode(str(d / "nope.ode"))
    # The CLI reads --model the same way (no name=value override is taken from the path).
    import json

    from jaxphase.cli import main

    assert main(["models", "--model", str(f), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["states"] == ["x", "y"]


@pytest.mark.parametrize(
    "option, line",
    [("@ meth=discrete", 3), ("@ total=50, meth=disc", 3), ("@ METHOD=Discrete", 3)],
)
def test_maps_load_as_maps(tmp_path, option, line):
    """`@ meth=discrete` files are maps (XPPAUT iterates them): loaded as maps (kind "map",
    tests/test_ode_maps.py), never run as flows."""
    m = jp.load_ode(BASE + option + "\n")
    assert isinstance(m, jp.ODEFileMap) and m.kind == "map" and m.xpp_method == "discrete"


def test_methods_read_as_xppaut(tmp_path):
    """XPPAUT reads the method by its first letter, from any option name starting with meth
    (measured with xpplab); stiff methods load and say so."""
    m = jp.load_ode(BASE + "@ total=40,method=gear,dt=.25\n")
    assert m.xpp_method == "gear" and m.stiff
    assert any("stiff" in n and "Kvaerno5" in n for n in m.notes)
    assert jp.load_ode(BASE + "@ meth=y\n").xpp_method == "ymp"
    assert jp.load_ode(BASE + "@ meth=r\n").xpp_method == "rungekutta"
    assert not jp.load_ode(BASE).stiff and jp.load_ode(BASE).xpp_method == "rungekutta"
    _refused(tmp_path, BASE + "@ meth=h\n", 3, "unknown method", construct="meth")
    # a set that switches to discrete makes the file a map when applied (as in XPPAUT)
    f = tmp_path / "s.ode"
    f.write_text(BASE + "set map {meth=discrete}\n")
    assert not isinstance(jp.load_ode(str(f)), jp.ODEFileMap)
    assert isinstance(jp.load_ode(str(f), set="map"), jp.ODEFileMap)


def test_refusals_name_the_real_construct(tmp_path):
    """A delay model with an unsupported delay is refused for it (not for the t in its history
    x(0)=1-t), a
    tabulated function for the table (`tabular` is XPPAUT's spelling too)."""
    delay = "p tau=3\ndx/dt = -x + delay(x,y)\nx(0)=1-t\ny'=-y\n"
    _refused(tmp_path, delay, 2, "state- or time-dependent delays", construct="delay")
    _refused(tmp_path, "x(0)=1-t\n" + BASE, 1, "history of a delay equation", construct="delay")
    _refused(tmp_path, "tabular w @ f.tab\n" + BASE, 1, "two-variable tables", construct="table")
    assert jp.load_ode("tabular w % 3 0 2 t\n" + BASE).state_names  # XPPAUT's spelling
    _refused(tmp_path, "parfoo a=1\n" + BASE, 1, "unknown statement 'parfoo'", "write 'par'")


def test_explicit_time_flag():
    """`explicit_time`: the right-hand side uses t, directly or through fixed quantities and
    functions; a function argument named t shadows it."""
    assert not jp.load_ode(BASE).explicit_time
    assert jp.load_ode("x'=y+cos(t)\ny'=-x\n").explicit_time
    assert jp.load_ode("s=heav(1-t)\nx'=y+s\ny'=-x\n").explicit_time
    assert jp.load_ode("f(u)=u*t\ng(v)=f(v)\nx'=y\ny'=-g(x)\n").explicit_time
    assert not jp.load_ode("f(t)=t^2\nx'=y\ny'=-f(x)\n").explicit_time
    assert not jp.load_ode(BASE + "aux e=t\n").explicit_time  # aux outputs do not drive it
    # functions_sets.ode passes t to a function that multiplies it by 0: syntactic, it counts.
    files = {"functions_sets.ode": True, "van_der_pol.ode": False, "builtins.ode": True}
    for name, want in files.items():
        assert jp.load_ode(os.path.join(DATA, name)).explicit_time is want, name


# -- fuzz ---------------------------------------------------------------------------------------

_ALPHABET = list("()+-*/^,=' []{}!#@$.0123456789eExyztpaq\n\\\t<>&|\"%;:~") + [
    "sin(",
    "if(",
    ")then(",
    ")else(",
    "delay(",
    "**",
    "1e308",
    "1/0",
    "0^-1",
    "par ",
    "init ",
    "aux ",
    "x(0)=",
    "@ meth=",
    "table ",
    "global ",
    "x[1..3]",
    "sum(1,2)of(",
    "int{",
    "[j]",
    "[j+1]",
    "[j-1]",
    "[0..4]",
    "shift(x,",
    "i'",
    "table w % 3 0 1 t",
]

_HOSTILE_LINES = [
    "par a=1/0",
    "par a=0^-1",
    "par a=1e308^2",
    "x(0)=1/0",
    "init y=1e999",
    "number nn=0",
    "w=1/nn+x",
    "q=1e308^2*x",
    "aux e=1/0",
    "@ meth=discrete",
    "@ method=gear",
    "@ meth=zz",
    "@ total=1e999",
    "@ total=abc",
    "@ " + " " * 5000 + "1",
    "set s1 {meth=d, total=1/0}",
    "f(u)=f(u)+1",
    "g(u,u)=u",
    "h(a,b,c,d,e,f,g,h,i,j)=a",
    "x(t+1)=x",
    "x[1..3]'=x[j+1]-x[j-1]+sum(0,2)of(shift(x1,i'))",
    "v[0..2]=y+[j]",
    "u[1..4000]'=-u[j]",
    "z[3..1]'=shift(z1,[j])",
    "table w % 100000 0 1 t*x",
    "table w % 5 0 1 1/0",
    "x(t)=int{exp(-t)#x}",
    "0=x+y",
    "x[1..3]'=-x[j]",
    "tabular w % 3 0 2 t",
    "export {x} {y}",
    "#include foo.ode",
    "p tau=1",
    "z'=delay(x,tau)",
    "z'=x(t-1)",
    "u(0)=1-t",
    "pxyz a=1",
    "done",
]


def _random_expr(rng, depth, names):
    """A random expression as text, up to ``depth`` levels (built iteratively)."""
    parts = [rng.choice(names + ["1", "2.5", "0", "1e-3"])]
    for _ in range(depth):
        kind = rng.randrange(7)
        e = parts[-1]
        if kind == 0:
            e = f"({e})"
        elif kind == 1:
            e = f"-{e}"
        elif kind == 2:
            e = f"{e}{rng.choice('+-*/^<>&|')}{rng.choice(names + ['2', '0'])}"
        elif kind == 3:
            e = f"{rng.choice(['sin', 'exp', 'abs', 'ln', 'sqrt'])}({e})"
        elif kind == 4:
            e = f"if({e}>0)then({e[:20] or '1'})else(1)"
        elif kind == 5:
            e = f"max({e},{rng.choice(names)})"
        else:
            e = f"{e}+{rng.choice(names)}"
        parts.append(e)
    return parts[-1]


def _mutate(rng, text):
    lines = text.splitlines()
    for _ in range(rng.randrange(1, 4)):
        op = rng.randrange(9)
        if not lines:
            lines = ["x'=y"]
        k = rng.randrange(len(lines))
        s = lines[k]
        if op == 0 and s:  # delete a character
            i = rng.randrange(len(s))
            lines[k] = s[:i] + s[i + 1 :]
        elif op == 1:  # insert a token
            i = rng.randrange(len(s) + 1)
            lines[k] = s[:i] + rng.choice(_ALPHABET) + s[i:]
        elif op == 2 and s:  # replace a character
            i = rng.randrange(len(s))
            lines[k] = s[:i] + rng.choice(_ALPHABET) + s[i + 1 :]
        elif op == 3:  # duplicate a line
            lines.insert(k, s)
        elif op == 4:  # drop a line
            del lines[k]
        elif op == 5:  # a hostile line
            lines.insert(k, rng.choice(_HOSTILE_LINES))
        elif op == 6:  # a random deep expression as a fixed quantity or an equation
            e = _random_expr(rng, rng.choice([5, 50, 400]), ["x", "y", "t", "pi"])
            lines.insert(k, rng.choice(["zz=", "aux zz=", "x'=", "ff(x)="]) + e)
        elif op == 7:  # a long sum or a deep function chain
            n = rng.choice([10, 300, 2000])
            if rng.random() < 0.5:
                lines.insert(k, "zz=" + "+".join(rng.choice(["x", "y", "1"]) for _ in range(n)))
            else:
                lines[k:k] = ["g0(u)=u"] + [f"g{i}(u)=g{i - 1}(u)+0" for i in range(1, n // 4)]
        else:  # truncate the line
            lines[k] = s[: rng.randrange(len(s) + 1)]
    return "\n".join(lines) + rng.choice(["\n", "", "\\"])


def _check_one(path, sets=True):
    """Load ``path``; anything but a loaded model or a one-line ODEFileError fails."""
    try:
        m = jp.load_ode(path)
    except jp.ODEFileError as e:
        s = str(e)
        assert "\n" not in s, s
        n_lines = open(path).read().count("\n") + 2
        if e.line is None:
            assert s.startswith(f"{path}: "), s
        else:
            assert 1 <= e.line <= n_lines and s.startswith(f"{path}:{e.line}: "), s
        return "refused"
    jax.eval_shape(lambda y: m.aux(0.0, y), m.default_y0)
    if sets:
        for name in m.sets:
            _check_one_set(path, name)
    return "loaded"


def _check_one_set(path, name):
    try:
        jp.load_ode(path, set=name)
    except jp.ODEFileError as e:
        assert "\n" not in str(e) and str(e).startswith(f"{path}:{e.line}: "), str(e)
    except ValueError as e:  # a set's own complaint (unknown set): not a file error
        assert "no set" in str(e), str(e)


def _fuzz(tmp_path, n, seed):
    rng = random.Random(seed)
    sources = [open(os.path.join(DATA, f)).read() for f in sorted(os.listdir(DATA))]
    outcomes = {"loaded": 0, "refused": 0}
    for k in range(n):
        text = _mutate(rng, rng.choice(sources))
        f = tmp_path / f"m{k % 7}.ode"
        f.write_text(text)
        try:
            outcomes[_check_one(str(f))] += 1
        except AssertionError:
            raise
        except Exception as e:  # pragma: no cover (the failure this test exists to catch)
            raise AssertionError(
                f"case {k}: {type(e).__name__}: {str(e)[:300]}\n--- file ---\n{text[:2000]}"
            ) from e
    return outcomes


def test_fuzz_mutated_files(tmp_path):
    out = _fuzz(tmp_path, 300, seed=2026)
    # Both outcomes occur (the mutations are neither all fatal nor all harmless).
    assert out["loaded"] > 20 and out["refused"] > 100, out


@pytest.mark.slow
def test_fuzz_mutated_files_many(tmp_path):
    out = _fuzz(tmp_path, 3000, seed=7)
    assert out["loaded"] > 200 and out["refused"] > 1000, out


def test_fuzz_corpus_files():
    """Every file XPPAUT ships (xpplab's examples): loaded or one ODEFileError."""
    xpplab = pytest.importorskip("xpplab", reason="xpplab (XPPAUT's engine) is not installed")
    d = os.path.join(os.path.dirname(xpplab.__file__), "examples")
    names = sorted(f for f in os.listdir(d) if f.endswith(".ode"))
    assert len(names) > 100
    for name in names:
        _check_one(os.path.join(d, name), sets=False)


@pytest.mark.slow
def test_corpus_census_against_xppaut():
    """benchmarks/ode_census.py's census as a test: no exception but ODEFileError, every
    refusal one line with its construct, and every loaded file's right-hand side equal to
    XPPAUT's to 1e-12 at three states except crazy.ode (sin(1/x) at x = 0: XPPAUT's division
    guard, documented). About 2 minutes (one XPPAUT subprocess per file)."""
    pytest.importorskip("xpplab", reason="xpplab (XPPAUT's engine) is not installed")
    import importlib.util

    here = os.path.join(os.path.dirname(__file__), "..", "benchmarks", "ode_census.py")
    spec = importlib.util.spec_from_file_location("ode_census", here)
    census = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(census)
    names = sorted(f for f in os.listdir(census.EXAMPLES) if f.endswith(".ode"))
    rows = [census.census_one(os.path.join(census.EXAMPLES, f)) for f in names]
    assert not [r["file"] for r in rows if r["status"] == "EXCEPTION"]
    refused = [r for r in rows if r["status"] == "refused"]
    assert all(r["one_line"] and r["construct"] != "-" for r in refused)
    wrong = [r["file"] for r in rows if r["status"] == "loads" and not r.get("rhs_ok")]
    assert wrong == ["crazy.ode"], wrong
    assert sum(r["status"] == "loads" for r in rows) >= 78  # 58 before resets, arrays, tables


@pytest.mark.slow
def test_run_time_inf_ends_with_a_failure_status():
    """An infinite right-hand side at run time (a user function of a constant, 1/0) is no
    exception: find_limit_cycle ends with a failure status (MAX_STEPS when measured)."""
    m = jp.load_ode("f(u)=1/u\nx'=y+f(0)*x\ny'=-x\n")
    c = jp.find_limit_cycle(m, throw=False, period_guess=6.0)
    assert c.status != jp.CycleStatus.SUCCESS
