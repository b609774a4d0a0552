"""Keys of stored programs follow the computation (issue 26 section 1, issue 27): two fresh
processes share a stored program exactly when they compute the same thing.

Each case runs a small stored kernel (an explicit Euler loop over the model's vector field,
stored by `jaxphase._aot.exported_jit` like jaxphase's own kernels) in three fresh processes
sharing one cache folder: A (first version: exported), B (the same again: read back, nothing
exported), C (the model edited: a new program, unless only an input parameter changed, which
reuses the program). Every result is compared with the plain ``eqx.filter_jit`` of the same
kernel in the same process (no store): a key collision would hand back another model's
program, whose result differs from the plain one. Counters, not times, tell what was stored
and read (``jaxphase._aot.stats``)."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

_PROBE = r"""
import json, os, sys
sys.path.insert(0, sys.argv[1])
version = sys.argv[2]
import equinox as eqx, jax, jax.numpy as jnp, numpy as np
import jaxphase as jp
from jaxphase import _aot
import usermod, userclass

def _euler(model, y0, h, n):
    def body(i, y):
        return y + h * model.vector_field(i * h, y, None)
    return jax.lax.fori_loop(0, n, body, y0)

euler = _aot.exported_jit(_euler, "tests.store_keys.euler")
v2 = version == "C"

def closure(k):
    def f(t, y, p):
        return jnp.stack([y[1], -k * y[0]])
    return f

table = np.array([1.0, 0.3 if not v2 else 0.5])
def reads_array(t, y, p):
    return jnp.stack([y[1], -table[0] * y[0] - table[1] * y[1]])

ns = {"jnp": jnp}  # a notebook cell: a lambda defined in __main__ by exec'd text
exec("f = lambda t, y, p: jnp.stack([y[1], -y[0] - %s * y[1]])" % ("0.2" if v2 else "0.1"), ns)

def hopf(t, y, p):
    x, v = y
    r2 = x**2 + v**2
    return jnp.stack([x - p["w"] * v - x * r2, p["w"] * x + v - v * r2])

y2 = [1.0, 0.5]
cases = {
    "bound": jp.ODEOscillator(jp.VanDerPol(mu=3.0 if v2 else 1.0).vector_field, None, y0=y2),
    "closure": jp.ODEOscillator(closure(2.0 if v2 else 1.0), None, y0=y2),
    "closure_array": jp.ODEOscillator(reads_array, None, y0=y2),
    "global_class": usermod.Shear(),
    "global_fn": jp.ODEOscillator(usermod.field, None, y0=y2),
    "edited_class": userclass.Osc(),
    "lambda": jp.ODEOscillator(ns["f"], None, y0=y2),
    "ode_par": jp.load_ode(os.path.join(sys.argv[1], "par.ode")),
    "ode_eq": jp.load_ode(os.path.join(sys.argv[1], "eq.ode")),
    "params": jp.ODEOscillator(hopf, {"w": 3.0 if v2 else 2.0}, y0=y2),
}
out = {}
for name in sys.argv[3].split(","):
    model = cases[name]
    y0 = jnp.asarray(model.default_y0, float)
    before = dict(_aot.stats)
    got = np.asarray(euler(model, y0, 0.01, 200))
    delta = {k: _aot.stats[k] - before[k] for k in before}
    plain = np.asarray(euler.jitted(model, y0, 0.01, 200))
    out[name] = {"stats": delta, "got": got.tolist(), "plain": plain.tolist()}
print("OUT " + json.dumps(out))
"""

_USERMOD = """
import jax.numpy as jnp
import equinox as eqx
import jaxphase as jp

SHEAR = {shear}

def field(t, y, p):
    return jnp.stack([y[1] + SHEAR * y[0], -y[0]])

class Shear(jp.AbstractOscillator):
    state_names = ("x", "y")

    def vector_field(self, t, y, args):
        return jnp.stack([y[1], -y[0] - SHEAR * y[1]])

    @property
    def default_y0(self):
        return jnp.array([1.0, 0.0])
"""

_USERCLASS = """
import jax.numpy as jnp
import jaxphase as jp

class Osc(jp.AbstractOscillator):
    state_names = ("x", "y")

    def vector_field(self, t, y, args):
        return jnp.stack([y[1], -{k} * y[0]])
"""

_ODE_PAR = """# par line edited between runs
x' = y
y' = -w^2*x - c*y
par w={w}, c=0.1
init x=1, y=0
done
"""

_ODE_EQ = """# an equation edited between runs
x' = y
y' = -w^2*x - {eq}
par w=1.5
init x=1, y=0
done
"""


def _write(folder, v2):
    (folder / "usermod.py").write_text(_USERMOD.format(shear=3.0 if v2 else 0.0))
    (folder / "userclass.py").write_text(_USERCLASS.format(k=4.0 if v2 else 1.0))
    (folder / "par.ode").write_text(_ODE_PAR.format(w=2.5 if v2 else 1.5))
    (folder / "eq.ode").write_text(_ODE_EQ.format(eq="0.3*y^3" if v2 else "0.3*y"))
    for p in folder.glob("__pycache__"):  # an edited module is re-read, not its old bytecode
        for f in p.iterdir():
            f.unlink()


def _run(folder, cache, version, cases):
    env = dict(os.environ, JAXPHASE_CACHE_DIR=str(cache), PYTHONPATH=ROOT, JAXPHASE_EXPORT="1")
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    p = subprocess.run(
        [sys.executable, "-c", _PROBE, str(folder), version, ",".join(cases)],
        env=env,
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("OUT ")][-1]
    return json.loads(line[4:])


#: Cases whose edit changes only an input of the stored program (a parameter's value): the
#: program is reused, with the new value.
_REUSED = {"ode_par", "params"}


_ALL = (
    "bound",
    "closure",
    "closure_array",
    "global_class",
    "global_fn",
    "edited_class",
    "lambda",
    "ode_par",
    "ode_eq",
    "params",
)
#: The default suite's share (about 20 s on 2 busy cores); the slow test runs every case.
_DEFAULT = ("bound", "global_class", "ode_par")


@pytest.mark.parametrize(
    "cases", [_DEFAULT, pytest.param(_ALL, marks=pytest.mark.slow)], ids=["default", "all"]
)
def test_stored_user_programs_follow_the_computation(tmp_path, cases):
    src = tmp_path / "user"
    src.mkdir()
    cache = tmp_path / "cache"
    _write(src, v2=False)
    a = _run(src, cache, "A", cases)
    b = _run(src, cache, "B", cases)
    _write(src, v2=True)
    c = _run(src, cache, "C", cases)
    assert set(a) == set(cases)
    for name in a:
        for run in (a, b, c):  # every answer is the plain computation's (no store)
            np.testing.assert_allclose(run[name]["got"], run[name]["plain"], rtol=1e-13, atol=0)
        # A stores the program; B, a fresh process, reads it and exports nothing.
        assert a[name]["stats"]["exported"] == 1, (name, a[name])
        assert b[name]["stats"]["loaded"] >= 1 and b[name]["stats"]["exported"] == 0, (name, b)
        np.testing.assert_array_equal(b[name]["got"], a[name]["got"])
        # C computes something else (the test can fail: its answer differs from A's) ...
        assert not np.allclose(c[name]["got"], a[name]["got"], rtol=1e-6), name
        if name in _REUSED:  # ... from the same program, a parameter being an input,
            assert c[name]["stats"]["exported"] == 0 and c[name]["stats"]["loaded"] >= 1, name
        else:  # ... or from a new program: never the stored one of A.
            assert c[name]["stats"]["exported"] == 1 and c[name]["stats"]["loaded"] == 0, name


def test_checkpoint_fingerprint_follows_globals_and_class_edits(tmp_path, monkeypatch):
    # In one process, as a notebook would re-import an edited module: the fingerprint of a
    # sweep (isochron_map's checkpoints) sees a module global, an edited method, a changed
    # parameter value and an edited .ode par line.
    import importlib

    import jaxphase as jp
    from jaxphase._checkpoint import fingerprint

    monkeypatch.syspath_prepend(str(tmp_path))
    prints = {}
    for v2 in (False, True):
        _write(tmp_path, v2)
        for mod in ("usermod", "userclass"):
            sys.modules.pop(mod, None)
        usermod = importlib.import_module("usermod")
        userclass = importlib.import_module("userclass")
        prints[v2] = (
            fingerprint(usermod.Shear()),
            fingerprint(jp.ODEOscillator(usermod.field, None, y0=[1.0, 0.0])),
            fingerprint(userclass.Osc()),
            fingerprint(jp.load_ode(str(tmp_path / "par.ode"))),
        )
        # The same value is the same fingerprint, in a new object.
        assert fingerprint(usermod.Shear()) == prints[v2][0]
    for before, after in zip(prints[False], prints[True]):
        assert before != after


_SLOW_PROBE = textwrap.dedent(
    r"""
    import json, sys
    import jaxphase as jp
    from jaxphase import _aot
    mu = float(sys.argv[1])
    m = jp.ODEOscillator(jp.VanDerPol(mu=mu).vector_field, None, y0=[2, 0], period_hint=7)
    c = jp.find_limit_cycle(m)
    print("OUT " + json.dumps({"T": float(c.period), "status": int(c.status), **_aot.stats}))
    """
)


@pytest.mark.slow
def test_bound_methods_of_builtins_never_share_a_cycle(tmp_path):
    # Issue 26's case: a second process with mu = 3 got mu = 1's period (6.663, not 8.859).
    # Periods checked against the built-in models' cycles (an independent path: jaxphase's
    # own classes, keyed by their configuration).
    import jaxphase as jp

    env = dict(os.environ, JAXPHASE_CACHE_DIR=str(tmp_path / "c"), PYTHONPATH=ROOT)
    out = {}
    for tag, mu in (("a", 1.0), ("b", 1.0), ("c", 3.0)):
        p = subprocess.run(
            [sys.executable, "-c", _SLOW_PROBE, str(mu)],
            env=env,
            capture_output=True,
            text=True,
            cwd=ROOT,
        )
        assert p.returncode == 0, p.stderr[-3000:]
        out[tag] = json.loads([ln for ln in p.stdout.splitlines() if ln.startswith("OUT ")][-1][4:])
    assert out["a"]["exported"] >= 2 and out["b"]["exported"] == 0 and out["b"]["loaded"] >= 2
    assert out["c"]["exported"] >= 2
    for tag, mu in (("a", 1.0), ("c", 3.0)):
        ref = float(jp.find_limit_cycle(jp.VanDerPol(mu=mu)).period)
        assert out[tag]["status"] == 0
        assert abs(out[tag]["T"] - ref) < 1e-8 * ref, (tag, out[tag]["T"], ref)
    assert abs(out["c"]["T"] - 8.859) < 1e-3
