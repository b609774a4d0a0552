"""Nothing read from the program store runs code, and a damaged, foreign or read-only store
never changes an answer (issue 26 section 2): every hostile file is detected, named in one
warning line, ignored and recomputed."""

import io
import json
import os
import pathlib
import pickle
import random
import re
import subprocess
import sys
import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxphase import _aot

ROOT = pathlib.Path(__file__).resolve().parent.parent


@pytest.fixture
def store(tmp_path, monkeypatch):
    """Exports on, into a fresh folder, with an empty memo and no warning given yet."""
    monkeypatch.setattr(_aot, "_enabled_dir", lambda: str(tmp_path / "exported"))
    monkeypatch.setattr(_aot, "_LOADED", {})
    monkeypatch.setattr(_aot, "_WARNED", set())
    return tmp_path / "exported"


def _kernel(y, k):
    return {"z": jnp.sin(y) * k + jnp.cumsum(y**2), "k": k}


kernel = _aot.exported_jit(_kernel, "tests.safety.kernel")
Y = jnp.linspace(0.0, 2.0, 9)
PLAIN = np.asarray(eqx.filter_jit(_kernel)(Y, 3)["z"])
GRAD_PLAIN = np.asarray(jax.grad(lambda y: jnp.sum(_kernel(y, 3)["z"] ** 2))(Y))


def _fresh_call(store, monkeypatch):
    """The kernel as a new process calls it (an empty memo), with the warnings it gave."""
    _aot._LOADED.clear()
    monkeypatch.setattr(_aot, "_WARNED", set())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = kernel(Y, 3)
        grad = jax.grad(lambda y: jnp.sum(kernel(y, 3)["z"] ** 2))(Y)
    mine = [w for w in caught if issubclass(w.category, _aot.StoreWarning)]
    return np.asarray(out["z"]), np.asarray(grad), mine


def test_no_module_of_jaxphase_reads_pickle():
    # No pickle (nor its relatives) on any path of the package; arrays are read with
    # allow_pickle=False only.
    bad = re.compile(r"^\s*(import|from)\s+(pickle|cPickle|dill|cloudpickle|shelve|marshal)\b")
    loads = re.compile(r"\b(np|numpy)\.load\(")
    offenders = []
    for path in (ROOT / "jaxphase").rglob("*.py"):
        for i, line in enumerate(path.read_text().splitlines(), 1):
            if bad.search(line) or "allow_pickle=True" in line:
                offenders.append(f"{path}:{i}: {line.strip()}")
            if loads.search(line) and "allow_pickle=False" not in line:
                offenders.append(f"{path}:{i}: {line.strip()}")
    assert not offenders, offenders


class _Boom:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):  # what a planted pickle does on load: run a command
        return (os.system, (f"touch {self.marker}",))


def test_a_planted_pickle_runs_nothing(store, monkeypatch, tmp_path):
    kernel(Y, 3)
    jax.grad(lambda y: jnp.sum(kernel(y, 3)["z"] ** 2))(Y)
    files = sorted(store.glob("*.jxp"))
    assert len(files) == 3  # the kernel, its VJP pair and its JVP
    marker = tmp_path / "ran"
    for f in files:  # the old format's dict, and a bare object, both executing on load
        obj = (
            {"exported": _Boom(marker), "skeleton": b""}
            if f.name.count(".") == 1
            else _Boom(marker)
        )
        f.write_bytes(pickle.dumps(obj))
    z, g, warned = _fresh_call(store, monkeypatch)
    assert not marker.exists()
    np.testing.assert_array_equal(z, PLAIN)
    np.testing.assert_allclose(g, GRAD_PLAIN, rtol=1e-14)
    assert len(warned) == 3 and all("not a jaxphase program file" in str(w.message) for w in warned)
    assert all("\n" not in str(w.message) for w in warned)
    # ... and the files were recomputed: the next process reads them.
    c = dict(_aot.stats)
    _fresh_call(store, monkeypatch)
    assert _aot.stats["loaded"] - c["loaded"] == 3 and _aot.stats["exported"] == c["exported"]


def test_flipped_bits_are_detected_and_recomputed(store, monkeypatch):
    # The issue: a flipped bit gave a traceback in 14 of 40 trials. Here every flip anywhere in
    # any of the three stored files (header, skeleton, program bytes) is caught by the
    # checksum: the answer is the plain one, with one warning line naming the file.
    kernel(Y, 3)
    jax.grad(lambda y: jnp.sum(kernel(y, 3)["z"] ** 2))(Y)
    files = sorted(store.glob("*.jxp"))
    rng = random.Random(26)
    for trial in range(24):
        f = files[trial % len(files)]
        blob = bytearray(f.read_bytes())
        for _ in range(rng.choice([1, 1, 3])):
            i = rng.randrange(len(blob))
            blob[i] ^= 1 << rng.randrange(8)
        f.write_bytes(bytes(blob))
        before = dict(_aot.stats)
        z, g, warned = _fresh_call(store, monkeypatch)
        np.testing.assert_array_equal(z, PLAIN)
        np.testing.assert_allclose(g, GRAD_PLAIN, rtol=1e-14)
        assert len(warned) == 1 and str(f) in str(warned[0].message), (trial, warned)
        assert "\n" not in str(warned[0].message)
        assert _aot.stats["damaged"] - before["damaged"] == 1
        assert _aot.stats["exported"] - before["exported"] == 1  # rewritten, whole again


def test_foreign_truncated_and_empty_files(store, monkeypatch):
    kernel(Y, 3)
    kernel(Y, 4)  # another static value: another key
    a, b = sorted(store.glob("*.jxp"), key=lambda p: p.stat().st_mtime)
    cases = {
        "another computation": lambda: a.write_bytes(b.read_bytes()),  # valid, foreign
        "not a jaxphase program file": lambda: a.write_bytes(b""),
        "checksum": lambda: a.write_bytes(a.read_bytes()[:-100]),
        # A link to an endless device and a FIFO: never read (reading would never end).
        "not a regular file": lambda: (a.unlink(), a.symlink_to("/dev/zero")),
        "not a regular file ": lambda: (a.unlink(), os.mkfifo(a)),
    }
    for why, damage in cases.items():
        kernel(Y, 3)  # (rewrites a good file where the last case left it damaged)
        _aot._LOADED.clear()
        damage()
        z, _, warned = _fresh_call(store, monkeypatch)
        np.testing.assert_array_equal(z, PLAIN)
        assert len(warned) == 1 and why.strip() in str(warned[0].message), (why, warned)
        if not a.is_file() or a.is_symlink():
            a.unlink()  # (a recomputed file could not replace it: the store stopped writing)
            monkeypatch.setattr(_aot, "_READ_ONLY", {})


def _named_callback(y):
    return jnp.cos(y)


def test_a_valid_file_that_calls_back_into_python_is_refused(store, monkeypatch):
    # A foreign file with a valid checksum whose program names a host callback (jax.export
    # never writes one): refused before it is deserialized. Made here by a kernel whose inner
    # function is named like one.
    inner = jax.jit(_named_callback)
    f = _aot.exported_jit(lambda y: {"z": inner(y) * 2}, "tests.safety.named")
    f(Y)
    (path,) = store.glob("*.jxp")
    assert b"_named_callback" in path.read_bytes()
    _aot._LOADED.clear()
    with pytest.warns(_aot.StoreWarning, match="calls back into Python"):
        out = f(Y)
    np.testing.assert_array_equal(out["z"], np.cos(np.asarray(Y)) * 2)


_RO_PROBE = r"""
import json, sys, warnings
import jax, jax.numpy as jnp, numpy as np
import jaxphase as jp
from jaxphase import _aot
def _k(y, k):
    return {"z": jnp.sin(y) * k + jnp.cumsum(y ** 2)}
kernel = _aot.exported_jit(_k, "tests.safety.ro")
out = {}
for n in (9, int(sys.argv[1])):
    y = jnp.linspace(0.0, 2.0, n)
    z = kernel(y, 3)["z"]
    g = jax.grad(lambda y: jnp.sum(kernel(y, 3)["z"] ** 2))(y)
    gp = jax.grad(lambda y: jnp.sum(_k(y, 3)["z"] ** 2))(y)
    assert np.array_equal(np.asarray(z), np.asarray(_k(y, 3)["z"]))
    assert np.allclose(np.asarray(g), np.asarray(gp), rtol=1e-13, atol=0)
print("OUT " + json.dumps(_aot.stats))
"""


def _tree(folder):
    return {
        str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
        for p in folder.rglob("*")
    }


def _ro_run(cache, n):
    env = dict(os.environ, JAXPHASE_CACHE_DIR=str(cache), PYTHONPATH=str(ROOT))
    env.pop("PYTHONWARNINGS", None)
    p = subprocess.run(
        [sys.executable, "-c", _RO_PROBE, str(n)], env=env, capture_output=True, text=True
    )
    assert p.returncode == 0, p.stderr[-3000:]
    stats = json.loads([ln for ln in p.stdout.splitlines() if ln.startswith("OUT ")][-1][4:])
    return stats, [ln for ln in p.stderr.splitlines() if ln.strip()]


def test_a_read_only_store_in_process(store, monkeypatch):
    # The program store's folder made read-only (bits honoured even for root): the stored
    # kernel is read, a new shape and its gradient are computed and not stored, and one
    # warning line says so.
    kernel(Y, 3)
    monkeypatch.setattr(_aot, "_READ_ONLY", {})
    mode = store.stat().st_mode
    store.chmod(mode & ~0o222)
    try:
        before = _tree(store)
        z, g, warned = _fresh_call(store, monkeypatch)
        y2 = jnp.linspace(0.0, 1.0, 5)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            z2 = kernel(y2, 3)["z"]
            g2 = jax.grad(lambda y: jnp.sum(kernel(y, 3)["z"] ** 2))(y2)
        assert _tree(store) == before
    finally:
        store.chmod(mode)
    np.testing.assert_array_equal(z, PLAIN)
    np.testing.assert_allclose(g, GRAD_PLAIN, rtol=1e-14)
    np.testing.assert_array_equal(z2, eqx.filter_jit(_kernel)(y2, 3)["z"])
    g2p = jax.grad(lambda y: jnp.sum(_kernel(y, 3)["z"] ** 2))(y2)
    np.testing.assert_allclose(g2, g2p, rtol=1e-14)
    ro = [w for w in [*warned, *caught] if "read-only" in str(w.message)]
    assert len(ro) == 1, [str(w.message) for w in [*warned, *caught]]


@pytest.mark.slow
def test_a_read_only_cache_is_read_and_never_written(tmp_path):
    # A cache filled by one process, then made read-only (as a shared or mounted one; the
    # permission bits are honoured even for root). A second process reads the stored kernel
    # and its derivative programs, computes what is not stored (another shape, its gradient)
    # without storing it, writes nothing at all (nor JAX's compilation cache), and says so in
    # one line: no traceback, no wall of JAX warnings.
    cache = tmp_path / "cache"
    first, _ = _ro_run(cache, 9)
    assert first["exported"] == 3
    for p in [cache, *cache.rglob("*")]:
        p.chmod(p.stat().st_mode & ~0o222)
    try:
        before = _tree(cache)
        stats, err = _ro_run(cache, 13)
        assert _tree(cache) == before
    finally:
        for p in [cache, *cache.rglob("*")]:
            p.chmod(p.stat().st_mode | 0o200)
    assert stats["loaded"] == 3 and stats["exported"] == 0, stats
    assert len(err) == 1 and "read-only" in err[0], err


@pytest.mark.slow
def test_a_cache_that_cannot_be_made_is_no_cache_with_one_line(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    stats, err = _ro_run(blocker / "cache", 9)
    assert stats["exported"] == 0 and stats["loaded"] == 0
    assert len(err) == 1 and "running without a cache" in err[0], err


def test_read_write_of_the_container_roundtrips():
    blob = _aot._pack("k.jxp", "kernel", {"a": 1}, [("x", b"abc"), ("y", b"")])
    meta, sections = _aot._unpack(blob, "k.jxp", "kernel")
    assert meta == {"a": 1} and sections == {"x": b"abc", "y": b""}
    with pytest.raises(_aot._Damaged, match="another computation"):
        _aot._unpack(blob, "other.jxp", "kernel")
    with pytest.raises(_aot._Damaged, match="another computation"):
        _aot._unpack(blob, "k.jxp", "vjp")
    # The skeleton is JSON: node classes by name, resolved only in known packages.
    import jaxphase as jp

    sk = {"c": jp.MaximumOf(0), "s": jp.CycleStatus(0), "t": (1, 2.5, "a", None), "a": _aot._Slot()}
    enc = _aot._encode_skeleton(sk)
    text = json.dumps(enc)
    leaves, td = _aot._decode_skeleton(json.loads(text))
    back = jax.tree_util.tree_unflatten(td, leaves)
    assert back["c"] == jp.MaximumOf(0) and back["s"] is jp.CycleStatus(0)
    assert back["t"] == (1, 2.5, "a", None) and isinstance(back["a"], _aot._Slot)
    where = f'"{jp.MaximumOf.__module__}", "MaximumOf"'
    assert where in text
    hostile = text.replace(where, '"os", "system"')
    with pytest.raises(_aot._Damaged, match="not of a known package"):
        _aot._decode_skeleton(json.loads(hostile))
    with pytest.raises(_aot._Unstorable):
        _aot._encode_skeleton({"f": io.StringIO()})
