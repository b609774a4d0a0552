"""Exported kernels (jaxphase/_aot.py): a later process reuses the traced kernel, bit for bit,
and nothing that could have changed is ever reused."""

import functools
import os
import subprocess
import sys

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp
from jaxphase import _aot

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture
def store(tmp_path, monkeypatch):
    """Exports on, into a fresh folder, with an empty in-process memo."""
    monkeypatch.setattr(_aot, "_enabled_dir", lambda: str(tmp_path / "exported"))
    monkeypatch.setattr(_aot, "_LOADED", {})
    return tmp_path / "exported"


def _counts():
    return dict(_aot.stats)


def _delta(before):
    return {k: _aot.stats[k] - before[k] for k in before}


def _kernel(y, scale, name):
    # Static leaves of several kinds (an int, a str) and an output that is not all arrays.
    z = jnp.sin(y) * scale + jnp.cumsum(y)
    return {"z": z, "n": scale, "name": name, "total": jnp.sum(z)}


kernel = _aot.exported_jit(_kernel, "tests.kernel")


def test_export_then_load_is_bitwise_the_plain_jit(store):
    y = jnp.linspace(0.0, 3.0, 17)
    plain = eqx.filter_jit(_kernel)(y, 3, "a")
    c = _counts()
    first = kernel(y, 3, "a")
    assert _delta(c)["exported"] == 1 and len(os.listdir(store)) == 1
    _aot._LOADED.clear()  # as a new process would: read the file
    c = _counts()
    second = kernel(y, 3, "a")
    assert _delta(c) == {
        "exported": 0,
        "loaded": 1,
        "reused": 0,
        "bypassed": 0,
        "failed": 0,
        "damaged": 0,
    }
    for out in (first, second):
        assert out["n"] == 3 and out["name"] == "a"
        np.testing.assert_array_equal(out["z"], plain["z"])
        np.testing.assert_array_equal(out["total"], plain["total"])
        # Not committed to a device, as a plain jit output: it can meet a sharded batch.
        assert not out["z"]._committed
    c = _counts()
    kernel(y, 3, "a")
    assert _delta(c)["reused"] == 1


def test_a_new_static_value_or_shape_is_a_new_kernel(store):
    y = jnp.linspace(0.0, 1.0, 8)
    kernel(y, 3, "a")
    kernel(y, 4, "a")
    kernel(y, 3, "b")
    kernel(jnp.linspace(0.0, 1.0, 9), 3, "a")
    kernel(y.astype(jnp.float32), 3, "a")
    assert len(os.listdir(store)) == 5
    np.testing.assert_array_equal(kernel(y, 4, "a")["z"], eqx.filter_jit(_kernel)(y, 4, "a")["z"])


def test_corrupt_file_is_exported_again(store):
    y = jnp.arange(5.0)
    kernel(y, 2, "c")
    (path,) = list(store.iterdir())
    path.write_bytes(b"not a kernel")
    _aot._LOADED.clear()
    c = _counts()
    out = kernel(y, 2, "c")
    assert _delta(c)["exported"] == 1
    np.testing.assert_array_equal(out["z"], eqx.filter_jit(_kernel)(y, 2, "c")["z"])


def test_unexportable_kernel_runs_as_usual(store):
    def noisy(y):
        jax.debug.callback(lambda v: None, y)  # a host callback: jax.export refuses it
        return y * 2

    f = _aot.exported_jit(noisy, "tests.noisy")
    c = _counts()
    np.testing.assert_array_equal(f(jnp.arange(3.0)), jnp.arange(3.0) * 2)
    assert _delta(c)["failed"] == 1 and not any(store.glob("*.jxp"))


def test_what_is_never_reused():
    leaves = lambda *a: jax.tree_util.tree_flatten((a, {}))
    y = jnp.ones(3)
    key = lambda *a: _aot._key("k", *leaves(*a))
    assert key(y, 1.0) is not None and key(y, 1.0) == key(y, 1.0)
    assert key(y, 1.0) != key(y, 1.0 + 1e-15)  # floats keyed exactly
    assert key(y, jp.MaximumOf(0)) != key(y, jp.MaximumOf(1))
    assert key(jnp.asarray(1.0), 1) != key(jnp.ones((), float), 1)  # weak type
    assert key(y, jnp.sin) is not None  # a top-level function of a known package
    # A user's own function or class: its code could change between sessions under one name.
    assert key(y, lambda x: x) is None
    assert key(y, np.random.default_rng) is not None
    # A partial is keyed by its function, arguments and keywords.
    part = lambda **kw: functools.partial(jnp.clip, **kw)
    assert key(y, part(min=0.0)) is not None
    assert key(y, part(min=0.0)) != key(y, part(min=1.0))
    assert key(y, functools.partial(jnp.clip, 0.0)) != key(y, functools.partial(jnp.clip, 1.0))
    assert key(y, functools.partial(jnp.clip, min=np.zeros(3))) is None  # an array inside

    class MyVanDerPol(jp.VanDerPol):
        pass

    # A user's model is keyed by what it computes (tests/test_store_keys.py): the same
    # computation as the built-in, under another class, is still another key.
    assert key(y, MyVanDerPol()) is not None
    assert key(y, MyVanDerPol()) != key(y, jp.VanDerPol())
    assert key(y, jp.VanDerPol()) is not None
    # A user's vector field inside jaxphase's own ODEOscillator: keyed by its traced jaxpr.
    user = jp.ODEOscillator(lambda t, y, p: -y, {}, y0=[1.0, 0.0])
    other = jp.ODEOscillator(lambda t, y, p: -2 * y, {}, y0=[1.0, 0.0])
    assert key(y, user) is not None and key(y, user) != key(y, other)
    # A built-in's bound method is not told by its name: mu is a value of the computation.
    bound = lambda mu: jp.ODEOscillator(jp.VanDerPol(mu=mu).vector_field, y0=[2.0, 0.0])
    assert key(y, bound(1.0)) != key(y, bound(3.0)) and key(y, bound(1.0)) == key(y, bound(1.0))

    class Holder(eqx.Module):  # an array in a static field: its repr is summarized
        a: object = eqx.field(static=True)

    Holder.__module__ = "jaxphase.fake"  # as if it were jaxphase's own
    with pytest.warns(UserWarning, match="static"):  # equinox warns against it too
        held = Holder(np.arange(2000.0))
    assert key(y, held) is None

    @jax.jit
    def traced(z):
        assert key(z, 1) == key(y, 1)  # a tracer is keyed by its shape, dtype and weak type
        return z

    traced(y)
    if len(jax.devices()) > 1:
        mesh = jax.sharding.Mesh(np.array(jax.devices()[:2]), ("b",))
        spread = jax.device_put(jnp.ones(4), jax.sharding.NamedSharding(mesh, jax.P("b")))
        assert key(spread, 1) is None


def test_key_holds_versions_and_source():
    env = _aot._environment()
    for part in ("jax=", "jaxlib=", "diffrax=", "equinox=", "x64=True", "src="):
        assert part in env


_PROBE = r"""
import json, sys
import jax.numpy as jnp, numpy as np
import jaxphase as jp
from jaxphase import _aot, _phase
pts = jnp.array([[0.01, -0.02], [1e-3, 2e-3]])
g = np.asarray(_phase._classify_rest(jp.VanDerPol(mu=1.3), pts, None))
print("OUT", json.dumps({"stats": _aot.stats, "g": g.tobytes().hex()}))
"""


def _probe(cache, export="1"):
    env = dict(os.environ, JAXPHASE_CACHE_DIR=str(cache), JAXPHASE_EXPORT=export, PYTHONPATH=ROOT)
    p = subprocess.run(
        [sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, cwd=ROOT
    )
    assert p.returncode == 0, p.stderr[-2000:]
    import json

    return json.loads([ln for ln in p.stdout.splitlines() if ln.startswith("OUT")][-1][4:])


def test_second_process_loads_the_exported_kernel(tmp_path):
    # One of jaxphase's own kernels in three fresh processes: exports off, then on twice with a
    # shared cache folder. The second exporting process traces nothing and gets the same bits.
    plain = _probe(tmp_path / "plain", export="0")
    first = _probe(tmp_path / "cache")
    second = _probe(tmp_path / "cache")
    assert plain["stats"]["exported"] == 0 and plain["stats"]["loaded"] == 0
    assert first["stats"]["exported"] == 1, first
    assert second["stats"]["loaded"] == 1 and second["stats"]["exported"] == 0, second
    assert plain["g"] == first["g"] == second["g"]


def _smooth(y, p, k):
    return {"v": jnp.sin(p * y) ** k + jnp.cumsum(y) * p, "n": jnp.sum(y > 0)}


smooth = _aot.exported_jit(_smooth, "tests.smooth")


def test_transformations_of_a_stored_kernel(store):
    # Inside jit the stored program stands in; vmap goes through the Python function, first
    # derivatives through the stored JVP/VJP programs, higher ones through the Python
    # function: every result equals the plain function's.
    y, p = jnp.linspace(-1.0, 2.0, 7), jnp.asarray(1.3)
    ref = _smooth(y, p, 3)
    smooth(y, p, 3)  # stored
    c = _counts()
    out = jax.jit(lambda y, p: smooth(y, p, 3))(y, p)
    assert _delta(c)["reused"] == 1  # the jitted caller used the stored program
    np.testing.assert_allclose(out["v"], ref["v"], rtol=1e-15, atol=0)
    assert int(out["n"]) == int(ref["n"])

    loss = lambda p: jnp.sum(smooth(y, p, 3)["v"] ** 2)
    plain = lambda p: jnp.sum(_smooth(y, p, 3)["v"] ** 2)
    np.testing.assert_allclose(jax.grad(loss)(p), jax.grad(plain)(p), rtol=1e-14)
    np.testing.assert_allclose(jax.jit(jax.grad(loss))(p), jax.jit(jax.grad(plain))(p), rtol=1e-14)
    np.testing.assert_allclose(jax.grad(jax.jit(loss))(p), jax.grad(plain)(p), rtol=1e-14)
    ps = jnp.array([0.5, 1.0, 1.7])
    batched = jax.vmap(lambda p: smooth(y, p, 3)["v"])(ps)
    np.testing.assert_allclose(batched, jax.vmap(lambda p: _smooth(y, p, 3)["v"])(ps), rtol=1e-15)
    np.testing.assert_allclose(
        jax.vmap(jax.jit(lambda p: smooth(y, p, 3)["v"]))(ps), batched, rtol=1e-15
    )
    np.testing.assert_allclose(
        jax.vmap(jax.grad(loss))(ps), jax.vmap(jax.grad(plain))(ps), rtol=1e-14
    )
    jf = jax.jacfwd(lambda p: smooth(y, p, 3)["v"])(p)
    np.testing.assert_allclose(jf, jax.jacfwd(lambda p: _smooth(y, p, 3)["v"])(p), rtol=1e-14)


def _mixed(x, z, k, name):
    # Float, complex and integer inputs and outputs (a cycle's Floquet multipliers are
    # complex, its status an integer).
    w = jnp.sin(x) * k + jnp.sum(x**2) * jnp.cos(x[::-1])
    c = z * jnp.exp(1j * x[: z.shape[0]]) + z**2
    return {
        "w": w,
        "c": c,
        "k2": k * 2,
        "name": name,
        "total": jnp.sum(w * w) + jnp.sum(c * c).real,
    }


mixed = _aot.exported_jit(_mixed, "tests.mixed")


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_first_derivatives_use_stored_programs(store):
    # Reverse mode transposes the stored JVP into the stored VJP (lax.custom_linear_solve), so
    # a later process traces neither: grad, jacrev, jacfwd, jvp, linearize then vmap, vmap of
    # grad and the Hessian (second order: the Python function) all equal the plain function's.
    x = jnp.linspace(-1.0, 2.0, 6)
    z = jnp.array([0.3 + 0.2j, -1.1 + 0.5j])
    k = jnp.asarray(3)

    def losses(f):
        total = lambda x, z: f(x, z, k, "a")["total"]
        cabs = lambda x, z: jnp.sum(jnp.abs(f(x, z, k, "a")["c"]) ** 2)
        w = lambda x: f(x, z, k, "a")["w"]
        return total, cabs, w

    (t_s, a_s, w_s), (t_p, a_p, w_p) = losses(mixed), losses(_mixed)
    mixed(x, z, k, "a")  # stored
    before = _counts()
    close = functools.partial(np.testing.assert_allclose, rtol=1e-13, atol=1e-14)
    for fs, fp in ((t_s, t_p), (a_s, a_p)):  # cotangents of the float and the complex input
        gs = jax.grad(fs, argnums=(0, 1))(x, z)
        gp = jax.grad(fp, argnums=(0, 1))(x, z)
        jax.tree_util.tree_map(close, gs, gp)
    jax.tree_util.tree_map(close, jax.jit(jax.grad(a_s, argnums=(0, 1)))(x, z), gp)
    assert _delta(before)["exported"] == 2  # the JVP and the VJP programs, once
    close(jax.jacrev(w_s)(x), jax.jacrev(w_p)(x))
    close(jax.jacfwd(w_s)(x), jax.jacfwd(w_p)(x))
    ts, vs = jax.jvp(w_s, (x,), (jnp.cos(x),))
    tp, vp = jax.jvp(w_p, (x,), (jnp.cos(x),))
    close(ts, tp)
    close(vs, vp)
    _, lin = jax.linearize(w_s, x)
    _, lin_p = jax.linearize(w_p, x)
    basis = jnp.eye(6)
    close(jax.vmap(lin)(basis), jax.vmap(lin_p)(basis))
    xs = jnp.stack([x, 2 * x, x - 1])
    close(
        jax.vmap(jax.grad(t_s))(xs, jnp.stack([z] * 3)),
        jax.vmap(jax.grad(t_p))(xs, jnp.stack([z] * 3)),
    )
    close(jax.hessian(lambda x: t_s(x, z))(x), jax.hessian(lambda x: t_p(x, z))(x))
    # The programs are per set of differentiated inputs (the others are constants of them):
    # w in x alone (z has no tangent) has its own JVP and VJP.
    assert _delta(before)["exported"] == 4 and _delta(before)["failed"] == 0
    # A new process (an empty memo) reads both programs instead of tracing them.
    _aot._LOADED.clear()
    before = _counts()
    jax.tree_util.tree_map(
        close, jax.grad(t_s, argnums=(0, 1))(x, z), jax.grad(t_p, argnums=(0, 1))(x, z)
    )
    assert _delta(before)["loaded"] == 3 and _delta(before)["exported"] == 0
    # Batching the read backward program (jacrev) traces the Python function for its residuals.
    close(jax.jacrev(w_s)(x), jax.jacrev(w_p)(x))


def _reads_two_of_three(a, b, c):
    return {"v": jnp.sum(a**2) + b, "c_shape": c.shape[0]}


reads_two = _aot.exported_jit(_reads_two_of_three, "tests.reads_two")


def test_inputs_the_outputs_do_not_read_stay_out_of_the_derivative(store):
    # Dead-code analysis of the kernel's jaxpr: c is never read, so it is not differentiated
    # (its cotangent stays JAX's symbolic zero: whatever computes c's tangent upstream is dead).
    a, b, c = jnp.arange(3.0), jnp.asarray(0.5), jnp.ones(4)
    flat = lambda a, b, c: [_reads_two_of_three(a, b, c)["v"]]
    avals = [jax.ShapeDtypeStruct(x.shape, x.dtype) for x in (a, b, c)]
    assert _aot._live_inputs(flat, avals, [True]) == [True, True, False]
    reads_two(a, b, c)  # stored
    g = jax.grad(lambda a, b, c: reads_two(a, b, c)["v"], argnums=(0, 1, 2))(a, b, c)
    np.testing.assert_allclose(g[0], 2 * a, rtol=1e-15)
    assert float(g[1]) == 1.0 and np.all(np.asarray(g[2]) == 0.0)
    # c's tangent still reaches nothing: forward mode gives the same.
    _, t = jax.jvp(lambda c: reads_two(a, b, c)["v"], (c,), (jnp.ones(4),))
    assert float(t) == 0.0


@jax.custom_vjp
def _square(x):
    return x**2


_square.defvjp(lambda x: (x**2, x), lambda x, g: (2 * x * g,))


def _with_custom_vjp(x):
    return {"y": jnp.sin(_square(x))}


with_custom_vjp = _aot.exported_jit(_with_custom_vjp, "tests.with_custom_vjp")


def test_a_kernel_without_forward_mode(store):
    # Like diffrax's checkpointed adjoint: reverse mode only. grad uses its stored VJP; forward
    # mode fails as it does without the store (never a silent number).
    x = jnp.linspace(0.1, 1.0, 5)
    with_custom_vjp(x)
    g = jax.grad(lambda x: jnp.sum(with_custom_vjp(x)["y"]))(x)
    np.testing.assert_allclose(g, jnp.cos(x**2) * 2 * x, rtol=1e-14)
    assert any(p.name.endswith(".jvp.jxp.none") for p in store.iterdir())
    with pytest.raises(Exception, match="forward-mode|jvp"):
        jax.block_until_ready(jax.jvp(lambda x: with_custom_vjp(x)["y"], (x,), (x,)))


def test_prefetch_traces_once_and_the_call_finds_it(store):
    # A prefetch with arrays of the call's shapes and dtypes (values unused, nothing run)
    # stores and compiles the program; the call then reuses it, and its result is the plain
    # jit's bit for bit.
    y = jnp.linspace(0.0, 3.0, 17)
    c = _counts()
    thread = kernel.prefetch(jnp.zeros(17), 3, "p")
    assert thread is not None
    thread.join(60)
    assert _delta(c)["exported"] == 1
    out = kernel(y, 3, "p")
    assert _delta(c) == {
        "exported": 1,
        "loaded": 0,
        "reused": 1,
        "bypassed": 0,
        "failed": 0,
        "damaged": 0,
    }
    plain = eqx.filter_jit(_kernel)(y, 3, "p")
    np.testing.assert_array_equal(out["z"], plain["z"])
    # Already in this process: nothing to do.
    assert kernel.prefetch(jnp.zeros(17), 3, "p") is None


def test_a_call_during_a_prefetch_of_its_key_waits_and_traces_nothing_again(store, monkeypatch):
    import threading

    started, release = threading.Event(), threading.Event()
    real = _aot._load_or_export

    def slow(*a):
        started.set()
        release.wait(30)
        return real(*a)

    monkeypatch.setattr(_aot, "_load_or_export", slow)
    c = _counts()
    thread = kernel.prefetch(jnp.zeros(5), 2, "w")
    assert started.wait(30)
    got = {}
    caller = threading.Thread(target=lambda: got.setdefault("out", kernel(jnp.ones(5), 2, "w")))
    caller.start()
    caller.join(0.5)
    assert caller.is_alive()  # waiting for the prefetch's trace, not tracing its own
    release.set()
    thread.join(60)
    caller.join(60)
    assert _delta(c)["exported"] == 1 and _delta(c)["reused"] == 1
    np.testing.assert_array_equal(
        got["out"]["z"], eqx.filter_jit(_kernel)(jnp.ones(5), 2, "w")["z"]
    )


def _user_hopf():
    """A user's ODEOscillator: a Hopf normal form of frequency 1.5 (period 2 pi / 1.5)."""
    return jp.ODEOscillator(
        lambda t, y, p: jnp.stack(
            [
                y[0] - p * y[1] - (y[0] ** 2 + y[1] ** 2) * y[0],
                p * y[0] + y[1] - (y[0] ** 2 + y[1] ** 2) * y[1],
            ]
        ),
        1.5,
        y0=[0.5, 0.0],
    )


def test_find_limit_cycle_prefetches_the_shooting_with_its_own_key(store):
    # The shooting is traced and compiled while the guess runs: with the dummy arguments'
    # key equal to the real call's, it is exported once and reused (a wrong dtype or weak type
    # would export a second shooting program).
    from jaxphase._cycle import find

    c = _counts()
    model = _user_hopf()
    cycle = jp.find_limit_cycle(model, num_points=64)
    d = _delta(c)
    assert int(cycle.status) == 0 and abs(float(cycle.period) - 2 * np.pi / 1.5) < 1e-9
    # The guess, the shooting and the two programs inside it (Newton's, and Newton's with the
    # samples): four, as without the prefetch; the shooting found by the call (reused).
    assert d["exported"] == 4 and d["reused"] >= 1, d
    assert find._PREFETCH_MAX_N >= model.n


def test_the_prc_commands_prefetch_has_the_real_calls_key(store):
    # `jaxphase prc` compiles the PRC program while the cycle is found, from the cycle's shapes
    # alone: the call on the real cycle must find it (exported once, reused), not trace another.
    from jaxphase.cli.prc import prefetch_prc

    model = jp.StuartLandau(omega=1.0, c=0.5)
    c = _counts()
    prefetch_prc(model, 64)
    for t in list(_aot._PREFETCHES):
        t.join(60)
    assert _delta(c)["exported"] == 1
    cycle = jp.find_limit_cycle(model)
    c = _counts()
    prc = jp.phase_response(model, cycle, num_points=64)
    assert prc.summary() == {"SUCCESS": 64}
    d = _delta(c)
    assert d["exported"] == 0 and d["reused"] == 1, d


@pytest.mark.parametrize("user", [False, True])
def test_the_map_kernel_prefetched_before_the_cycle_has_the_real_calls_key(store, user):
    # `jaxphase isochrons` traces and compiles the map's kernel from the cycle's shapes alone,
    # while the cycle is found: the map's call on the real cycle must find it (exported once,
    # reused), for a built-in and for a user's ODEOscillator.
    from jaxphase._phase import prefetch_phase_kernel

    if user:
        model = _user_hopf()
    else:
        model = jp.VanDerPol()
    settings = dict(rtol=1e-6, atol=1e-6, phase_tol=1e-5)
    c = _counts()
    thread = prefetch_phase_kernel(model, 40, **settings)
    thread.join(120)
    assert _delta(c)["exported"] == 1
    cycle = jp.find_limit_cycle(model)
    c = _counts()
    pts = np.asarray(cycle.state(np.linspace(0, 2 * np.pi, 40, endpoint=False))) * 1.2
    res = jp.asymptotic_phase(model, cycle, pts, **settings)
    d = _delta(c)
    assert d["exported"] == 0 and d["reused"] >= 1, d
    assert np.all(np.asarray(res.status) == jp.PhaseStatus.CONVERGED)
    # Another model kind has its own phase kernel: nothing is prefetched.
    assert prefetch_phase_kernel(jp.LeakyIntegrateAndFire(), 40) is None


def test_another_tolerance_reuses_the_cycles_programs(store):
    # rtol and atol are inputs of the shooting's programs (ShootingOptions): the stiff
    # fallback's looser tolerances and the tighter re-check of a NOT_PERIODIC orbit reuse them.
    model = jp.StuartLandau(omega=1.0, c=0.5)
    c = _counts()
    a = jp.find_limit_cycle(model, rtol=1e-10, atol=1e-10, num_points=64)
    assert _delta(c)["exported"] == 4
    c = _counts()
    b = jp.find_limit_cycle(model, rtol=1e-11, atol=1e-11, num_points=64)
    assert _delta(c)["exported"] == 0
    for cyc in (a, b):  # the closed form: period 2 pi / (omega - c) = 4 pi
        assert int(cyc.status) == 0 and abs(float(cyc.period) - 4 * np.pi) < 1e-8
    # Not the same computation: the tolerance reached the integration.
    assert float(a.closure_error) != float(b.closure_error)


_SHARDED = r"""
import json, os, sys
import numpy as np
import jaxphase as jp
from jaxphase import _aot
model = jp.VanDerPol(mu=1.0)
cycle = jp.find_limit_cycle(model, num_points=256)
pts = np.random.default_rng(3).uniform(-2.5, 2.5, (1000, 2))
before = dict(_aot.stats)
res = jp.asymptotic_phase(model, cycle, pts, devices=sys.argv[1] if sys.argv[1] != "none" else None)
d = {k: _aot.stats[k] - before[k] for k in before}
print("OUT", json.dumps({"stats": d, "phase": np.asarray(res.phase).tobytes().hex(),
      "status": np.asarray(res.status).tolist()}))
"""


def _two_device_processes(tmp_path, snippet):
    """``snippet``'s OUT line from three fresh processes with two CPU devices and one cache
    folder: ``devices="all"`` twice (cold, then warm), then one device."""
    import json

    env = dict(
        os.environ,
        JAXPHASE_CACHE_DIR=str(tmp_path / "cache"),
        PYTHONPATH=ROOT,
        XLA_FLAGS="--xla_force_host_platform_device_count=2",
    )

    def run(devices):
        p = subprocess.run(
            [sys.executable, "-c", snippet, devices],
            env=env,
            capture_output=True,
            text=True,
            cwd=ROOT,
        )
        assert p.returncode == 0, p.stderr[-2000:]
        return json.loads([ln for ln in p.stdout.splitlines() if ln.startswith("OUT")][-1][4:])

    return run("all"), run("all"), run("none")


def test_a_sharded_map_kernel_is_stored_and_read_back(tmp_path):
    # The map's kernel on two devices (the command line's default) is a stored program like any
    # other, keyed by its placement: a second process reads it back (it was traced in every
    # process before, about 0.3-0.5 s of a warm `jaxphase isochrons`), with the same bits as
    # the one-device run (each point's arithmetic is its own).
    first, second, one = _two_device_processes(tmp_path, _SHARDED)
    assert first["stats"]["exported"] >= 1 and first["stats"]["bypassed"] == 0, first["stats"]
    assert second["stats"]["exported"] == 0 and second["stats"]["loaded"] >= 1, second["stats"]
    assert second["stats"]["bypassed"] == 0
    # One device is another program (another key): traced, not the two-device one read back.
    assert one["stats"]["exported"] >= 1
    assert first["phase"] == second["phase"] == one["phase"]
    assert first["status"] == second["status"] == one["status"]
    assert sum(s == 0 for s in first["status"]) > 950


_SHARDED_PATHS = r"""
import json, sys
import jax, numpy as np, jaxphase as jp
from jaxphase import _aot
assert jax.device_count() == 2
devices = None if sys.argv[1] == "none" else "all"
rt = jp.return_times(jp.NoisyVanDerPol(), key=jax.random.key(3), num_paths=6, num_cycles=3,
                     dt=0.01, max_store=2, devices=devices)
print("OUT " + json.dumps({"stats": dict(_aot.stats), "count": np.asarray(rt.count).tolist(),
                           "total": np.asarray(rt.total).tolist()}))
"""


def test_a_program_that_shards_inside_is_called_on_its_devices(tmp_path):
    # return_times(devices="all") stores a program whose inputs sit on one device and which
    # runs a shard_map over two inside: its stored program must be called in a two-device
    # context (jax.export refused the one-device call: `jaxphase return-times` failed on the
    # command line, which gives a process one device per core), cold and warm, with the same
    # numbers as on one device.
    first, second, one = _two_device_processes(tmp_path, _SHARDED_PATHS)
    assert first["stats"]["exported"] >= 1 and second["stats"]["loaded"] >= 1, second["stats"]
    assert second["stats"]["exported"] == 0
    assert first["count"] == second["count"] == one["count"]
    assert np.sum(first["count"]) > 0
    assert first["total"] == second["total"] == one["total"]


def _on_a_terminal(cache, quiet):
    """_PROBE with its stderr on a pseudo-terminal: what a user at a terminal sees."""
    import pty

    env = dict(os.environ, JAXPHASE_CACHE_DIR=str(cache), PYTHONPATH=ROOT, JAXPHASE_QUIET=quiet)
    leader, follower = pty.openpty()
    p = subprocess.run(
        [sys.executable, "-c", _PROBE],
        env=env,
        stdout=subprocess.PIPE,
        stderr=follower,
        text=True,
        cwd=ROOT,
    )
    os.close(follower)
    chunks = []
    while True:
        try:
            data = os.read(leader, 4096)
        except OSError:  # the terminal's other end is closed: all was read
            break
        if not data:
            break
        chunks.append(data)
    os.close(leader)
    assert p.returncode == 0
    return b"".join(chunks).decode(errors="replace")


def test_a_first_compilation_says_so_on_a_terminal_only(tmp_path):
    line = "jaxphase: compiling the equilibrium test of VanDerPol (first run only"
    first = _on_a_terminal(tmp_path / "a", "0")
    assert line in first
    # Stored now: the second process reads it back and says nothing.
    assert "compiling" not in _on_a_terminal(tmp_path / "a", "0")
    # JAXPHASE_QUIET=1, and any stderr that is not a terminal (_probe's pipe), say nothing.
    assert "compiling" not in _on_a_terminal(tmp_path / "b", "1")
    env = dict(os.environ, JAXPHASE_CACHE_DIR=str(tmp_path / "c"), PYTHONPATH=ROOT)
    p = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True)
    assert p.returncode == 0 and "compiling" not in p.stderr


def _quick_kernel(y):
    return jnp.cumsum(jnp.sin(y))


quick_kernel = _aot.exported_jit(_quick_kernel, "tests.quick_kernel", quick=True)


def test_quick_programs_compile_with_llvms_passes_off(store, monkeypatch):
    """``exported_jit(..., quick=True)`` compiles its stored program (loaded or just
    exported, called or prefetched) with `QUICK_COMPILE`; another program, and the same
    function's plain jit, keep XLA's default (the map kernels run long and need LLVM's passes);
    which of jaxphase's programs are quick, by their rules. Seen in the options XLA is given."""
    from jax._src import compiler

    levels = []
    orig = compiler.compile_or_get_cached

    # Before the persistent cache's lookup (an earlier session may have stored these).
    def spy(backend, module, devices, options, *rest, **kw):
        if str(module.operation.attributes["sym_name"]) == '"jit_call"':  # a stored program
            overrides = dict(options.env_option_overrides)
            levels.append(int(overrides.get("xla_backend_optimization_level", -1)))
        return orig(backend, module, devices, options, *rest, **kw)

    monkeypatch.setattr(compiler, "compile_or_get_cached", spy)
    y = jnp.linspace(0.0, 1.0, 7)
    np.testing.assert_array_equal(quick_kernel(y), _quick_kernel(y))  # exported, compiled
    _aot._LOADED.clear()
    quick_kernel(y)  # read back, compiled again
    plain = kernel(y, 2, "b")  # not quick
    _aot._LOADED.clear()
    quick_kernel.prefetch(jnp.linspace(0.0, 1.0, 9)).join()
    assert levels == [0, 0, -1, 0], levels  # -1: not set (XLA's default)
    assert float(plain["total"]) == pytest.approx(float(jnp.sum(jnp.sin(y) * 2 + jnp.cumsum(y))))
    from jaxphase._cycle import guess, shooting
    from jaxphase._prc import base

    def options(fn, *args):
        leaves, treedef = jax.tree_util.tree_flatten((args, {}))
        return _aot._compiler_options(fn.__wrapped__, leaves, treedef)

    # The cycle's programs of a small model, and its adjoint PRC, are quick; a network of more
    # than QUICK_MAX_STATES states, and the vectorised PRC methods, keep XLA's default.
    quick, small = _aot.QUICK_COMPILE, jp.VanDerPol()
    n = _aot.QUICK_MAX_STATES + 1
    big = jp.ODEOscillator(lambda t, y, p: -y, None, y0=np.ones(n), period_hint=1.0)
    for fn in (guess._guess_jit, shooting._shoot_jit, shooting._newton_jit):
        assert options(fn, small) == quick and options(fn, big) is None
    assert options(shooting._jacobian_jit, (small,)) == quick
    assert options(base._phase_response, small, None, jp.AdjointPRC()) == quick
    assert options(base._phase_response, big, None, jp.AdjointPRC()) is None
    for method in (jp.DirectPRC(), jp.AutodiffPRC()):
        assert options(base._phase_response, small, None, method) is None
    assert _aot.QUICK_COMPILE == {"xla_backend_optimization_level": 0}
