"""Fault injection: checkpoints and output files that cannot lie or be lost (issue 12).

Every test ends with a correct map (bit for bit the uninterrupted one: the same kernel on the
same chunks) or a clear refusal, and no finished work lost. One 12 x 12 Van der Pol map in
chunks of 40 points (4 chunks, the last padded, so a single compilation serves every test).
"""

import errno
import json
import os
import shutil
import threading
import warnings

import equinox as eqx
import numpy as np
import pytest

import jaxphase as jp
from jaxphase import _checkpoint, _files
from jaxphase._checkpoint import CheckpointWarning

GRID = dict(xlim=(-3, 3), ylim=(-3, 3), shape=12)
CHUNK = 40  # 144 points: chunks of 40, 40, 40 and 24


def _map(model, cycle, folder=None, **kw):
    return jp.isochron_map(
        model,
        cycle,
        GRID["xlim"],
        GRID["ylim"],
        GRID["shape"],
        chunk_size=kw.pop("chunk_size", CHUNK),
        checkpoint_dir=folder,
        progress=False,
        **kw,
    )


@pytest.fixture(scope="module")
def reference(vdp, tmp_path_factory):
    """The uninterrupted map, and a checkpoint folder of it."""
    model, cycle = vdp
    folder = tmp_path_factory.mktemp("ref") / "chunks"
    pm = _map(model, cycle, folder)
    assert pm.meta["chunks"]["computed"] == 4
    return pm, folder


def _same(a, b):
    np.testing.assert_array_equal(np.asarray(a.status), np.asarray(b.status))
    np.testing.assert_array_equal(np.asarray(a.phase), np.asarray(b.phase))


def _copy(folder, tmp_path):
    dst = tmp_path / "chunks"
    shutil.copytree(folder, dst)
    return dst


def _rewrite(path, **arrays):
    os.remove(path)
    np.savez(path, **arrays)


def _corrupt(kind, fn):
    with np.load(fn) as d:
        phase, status, meta = d["phase"], d["status"], json.loads(str(d["meta"]))
    if kind == "issue-example":  # the hand-written chunk: one value, no metadata
        _rewrite(fn, phase=[1.234], status=[0])
    elif kind == "phase-99":  # a chunk that lies consistently: right metadata and checksum
        phase = phase.copy()
        phase[3] = 99.0
        meta["sha256"] = _checkpoint._checksum(phase, status)
        _rewrite(fn, phase=phase, status=status, meta=np.asarray(json.dumps(meta)))
    elif kind == "status-77":
        status = status.copy()
        status[0] = 77
        meta["sha256"] = _checkpoint._checksum(phase, status)
        _rewrite(fn, phase=phase, status=status, meta=np.asarray(json.dumps(meta)))
    elif kind == "bit-rot":  # arrays changed, metadata (checksum) not
        _rewrite(fn, phase=phase + 1e-3, status=status, meta=np.asarray(json.dumps(meta)))
    elif kind == "wrong-index":  # chunk 2's file under chunk 1's name
        shutil.copy(fn.parent / "chunk_00002.npz", fn)
    elif kind == "truncated":
        data = fn.read_bytes()
        fn.write_bytes(data[: len(data) // 2])
    elif kind == "empty":
        fn.write_bytes(b"")
    elif kind == "garbage":
        fn.write_bytes(os.urandom(700))
    elif kind == "pickled":
        _rewrite(fn, phase=np.array([object()]), status=status, meta=np.asarray("{}"))
    else:
        raise AssertionError(kind)


@pytest.mark.parametrize(
    "kind, reason",
    [
        ("issue-example", "has arrays"),
        ("phase-99", "outside [0, 2 pi)"),
        ("status-77", "unknown status code(s) [77]"),
        ("bit-rot", "checksum does not match"),
        ("wrong-index", "has index 2, expected 1"),
        ("truncated", "unreadable"),
        ("empty", "unreadable"),
        ("garbage", "unreadable"),
        ("pickled", "unreadable"),
    ],
)
def test_bad_chunk_is_named_and_recomputed(vdp, reference, tmp_path, kind, reason):
    model, cycle = vdp
    ref, folder = reference
    ck = _copy(folder, tmp_path)
    fn = ck / "chunk_00001.npz"
    _corrupt(kind, fn)
    untouched = {p.name: p.stat().st_mtime_ns for p in ck.glob("chunk_*.npz") if p != fn}
    with pytest.warns(CheckpointWarning) as rec:
        pm = _map(model, cycle, ck)
    msgs = [str(w.message) for w in rec if w.category is CheckpointWarning]
    assert len(msgs) == 1 and str(fn) in msgs[0] and reason in msgs[0], msgs
    assert "\n" not in msgs[0]
    assert pm.meta["chunks"] == {**pm.meta["chunks"], "computed": 1, "loaded": 3, "rejected": 1}
    _same(pm, ref)
    # The recomputed chunk is valid now; the good ones were not rewritten.
    with warnings.catch_warnings():
        warnings.simplefilter("error", CheckpointWarning)
        _same(_map(model, cycle, ck), ref)
    for name, t in untouched.items():
        assert (ck / name).stat().st_mtime_ns == t


def test_foreign_chunk_from_another_sweep_is_recomputed(vdp, reference, tmp_path):
    model, cycle = vdp
    ref, folder = reference
    other = tmp_path / "other"
    jp.isochron_map(model, cycle, (-2, 2), (-3, 3), 12, chunk_size=CHUNK, checkpoint_dir=other,
                    progress=False)  # fmt: skip
    ck = _copy(folder, tmp_path)
    shutil.copy(other / "chunk_00002.npz", ck / "chunk_00002.npz")
    with pytest.warns(CheckpointWarning, match="chunk_00002.npz belongs to another sweep"):
        pm = _map(model, cycle, ck)
    _same(pm, ref)


def test_other_model_or_chunk_size_is_refused_before_anything_is_rewritten(
    vdp, reference, tmp_path
):
    model, cycle = vdp
    _, folder = reference
    ck = _copy(folder, tmp_path)
    stamp = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in ck.iterdir()}
    # The case: another parameter value with the same cycle (the repr prints f64[]).
    with pytest.raises(ValueError, match=r"holds a different sweep \(parameters differ\)"):
        _map(jp.VanDerPol(mu=1.2), cycle, ck)
    # A cycle of another model (here: the same cycle, shifted in time) is another sweep too.
    shifted = eqx.tree_at(lambda c: c.y0, cycle, np.asarray(cycle.states[5]))
    with pytest.raises(ValueError, match="holds a different sweep"):
        _map(model, shifted, ck)
    with pytest.raises(ValueError, match="in chunks of 40 points, not 50"):
        _map(model, cycle, ck, chunk_size=50)
    with pytest.raises(ValueError, match="holds a different sweep"):
        _map(model, cycle, ck, rtol=1e-8)
    assert {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in ck.iterdir()} == stamp


def test_damaged_manifest_is_replaced_and_chunks_still_checked(vdp, reference, tmp_path):
    model, cycle = vdp
    ref, folder = reference
    ck = _copy(folder, tmp_path)
    (ck / "manifest.json").write_text('{"key": ')
    with pytest.warns(CheckpointWarning, match="manifest.json is unreadable"):
        pm = _map(model, cycle, ck)
    assert pm.meta["chunks"]["loaded"] == 4
    _same(pm, ref)
    assert json.loads((ck / "manifest.json").read_text())["chunk_size"] == CHUNK


def test_kill_during_a_chunk_write_leaves_no_partial_chunk(vdp, reference, tmp_path, monkeypatch):
    # The process dies (here: an exception no handler catches) half-way through writing chunk
    # 2: the partial bytes are in a temp file, which is removed; chunk 2 does not exist.
    model, cycle = vdp
    ref, _ = reference
    ck = tmp_path / "ck"
    real = np.savez
    calls = []

    class Killed(BaseException):
        pass

    def dying(f, **arrays):
        calls.append(1)
        if len(calls) == 3:
            f.write(b"PK\x03\x04 partial")
            raise Killed
        return real(f, **arrays)

    monkeypatch.setattr(np, "savez", dying)
    with pytest.raises(Killed):
        _map(model, cycle, ck)
    monkeypatch.setattr(np, "savez", real)
    assert sorted(p.name for p in ck.iterdir()) == [
        "chunk_00000.npz",
        "chunk_00001.npz",
        "manifest.json",
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("error", CheckpointWarning)
        pm = _map(model, cycle, ck)
    assert pm.meta["chunks"]["loaded"] == 2 and pm.meta["chunks"]["computed"] == 2
    _same(pm, ref)


def test_full_disk_keeps_the_old_file_and_names_it(reference, tmp_path, monkeypatch):
    ref, _ = reference
    path = tmp_path / "out" / "phase_map.npz"
    ref.save(path)
    good = path.read_bytes()
    real = np.savez_compressed

    def full(f, **arrays):
        f.write(b"PK\x03\x04" + b"\0" * 100)  # some bytes made it before the disk filled up
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np, "savez_compressed", full)
    with pytest.raises(OSError, match="No space left on device") as e:
        ref.save(path)
    assert e.value.filename == str(path) and e.value.errno == errno.ENOSPC
    monkeypatch.setattr(np, "savez_compressed", real)
    assert path.read_bytes() == good
    assert os.listdir(path.parent) == ["phase_map.npz"]  # no temp file left behind
    _same(jp.PhaseMap.load(path), ref)

    # Text outputs and figures go through the same helper.
    def no_space(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", no_space)
    (tmp_path / "out" / "summary.json").write_text("{}")
    with pytest.raises(OSError, match="summary.json"):
        _files.write_text(tmp_path / "out" / "summary.json", '{"new": 1}')
    assert (tmp_path / "out" / "summary.json").read_text() == "{}"


def test_concurrent_writers_never_expose_a_partial_file(tmp_path):
    # Two writers replace one chunk file over and over while a reader loads it: every load
    # sees one writer's whole file (unique temp names; rename is atomic).
    path = tmp_path / "chunk.npz"
    payload = {w: np.full(20_000, float(w)) for w in (1, 2)}
    _files.save_npz(path, phase=payload[1])
    stop = threading.Event()
    errors = []

    def writer(w):
        try:
            for _ in range(30):
                _files.save_npz(path, phase=payload[w])
        except Exception as e:  # pragma: no cover - reported below
            errors.append(e)

    seen = set()

    def reader():
        while not stop.is_set():
            with np.load(path) as d:
                v = d["phase"]
            assert v.shape == (20_000,) and np.all(v == v[0])
            seen.add(float(v[0]))

    threads = [threading.Thread(target=writer, args=(w,)) for w in (1, 2)]
    r = threading.Thread(target=reader)
    r.start()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    stop.set()
    r.join()
    assert not errors
    assert seen <= {1.0, 2.0}
    assert [p.name for p in tmp_path.iterdir()] == ["chunk.npz"]


def test_two_sweeps_on_one_folder_agree(vdp, reference, tmp_path):
    # Two writers of the same sweep into one folder (threads of one process; the two-process
    # CLI case is tests/test_distributed.py): both give the reference map, every chunk valid.
    model, cycle = vdp
    ref, _ = reference
    ck = tmp_path / "shared"
    out = [None, None]

    def run(k):
        out[k] = _map(model, cycle, ck)

    ts = [threading.Thread(target=run, args=(k,)) for k in (0, 1)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    for pm in out:
        _same(pm, ref)
    with warnings.catch_warnings():
        warnings.simplefilter("error", CheckpointWarning)
        pm = _map(model, cycle, ck)
    assert pm.meta["chunks"]["loaded"] == 4


def test_fingerprint_sees_parameter_values():
    fp = _checkpoint.fingerprint
    assert fp(jp.StuartLandau(2.0, 1.0)) != fp(jp.StuartLandau(1.0, 0.0))
    assert fp(jp.StuartLandau(2.0, 1.0)) == fp(jp.StuartLandau(2.0, 1.0))
    assert fp(jp.VanDerPol(mu=1.0)) != fp(jp.VanDerPol(mu=1.0 + 1e-15))

    def f(t, u, p):
        return -u

    def g(t, u, p):
        return -2 * u

    import jax
    import jax.numpy as jnp

    assert fp(jax.jit(jnp.sin)) != fp(jax.jit(jnp.cos))
    a = jp.ODEOscillator(f, None, y0=[1.0, 0.0])
    assert fp(a) == fp(jp.ODEOscillator(f, None, y0=[1.0, 0.0]))
    assert fp(a) != fp(jp.ODEOscillator(g, None, y0=[1.0, 0.0]))


@pytest.mark.parametrize(
    "change, msg",
    [
        (lambda a: a.pop("status"), "missing array(s) status"),
        (lambda a: a.update(phase=a["phase"] + 7.0), "outside [0, 2 pi)"),
        (lambda a: a.update(status=a["status"] * 0 + 77), "unknown status code(s) [77]"),
        (lambda a: a.update(phase=a["phase"][:-1]), "must have shape (ny, nx) = (12, 12)"),
        (lambda a: a.update(x=a["x"][::-1]), "x must be finite and increasing"),
        (lambda a: a.update(meta=np.asarray("{nope")), "meta is not JSON"),
    ],
)
def test_load_validates(reference, tmp_path, change, msg):
    ref, _ = reference
    path = tmp_path / "m.npz"
    ref.save(path)
    with np.load(path) as d:
        a = {k: d[k] for k in d.files}
    change(a)
    np.savez(path, **a)
    with pytest.raises(ValueError) as e:
        jp.PhaseMap.load(path)
    text = str(e.value)
    assert text.startswith(str(path)) and msg in text and "\n" not in text


def test_load_of_damaged_files_is_one_line(reference, tmp_path):
    ref, _ = reference
    path = tmp_path / "m.npz"
    ref.save(path)
    data = path.read_bytes()
    for damaged in (data[: len(data) // 3], b"", os.urandom(300)):
        path.write_bytes(damaged)
        with pytest.raises(ValueError, match="is not a valid phase map: unreadable") as e:
            jp.PhaseMap.load(path)
        assert "\n" not in str(e.value)


def test_plot_refuses_a_cycle_of_another_model(vdp, reference):
    model, cycle = vdp
    ref, _ = reference
    other = eqx.tree_at(lambda c: c.period, cycle, cycle.period * 1.01)  # another model's
    with pytest.raises(ValueError, match="computed for a cycle of period 6.663"):
        ref.plot(other)
    fig = ref.plot(cycle)  # its own cycle is fine
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_summary_counts_unknown_codes():
    assert jp.PhaseStatus.summary(np.array([0, 0, 77])) == {"CONVERGED": 2, "UNKNOWN(77)": 1}


@pytest.mark.slow
def test_killed_cli_sweep_resumes_bitwise(tmp_path):
    # A real `jaxphase isochrons --resume`, SIGKILLed three times at random moments (during
    # compilation, a chunk or a write), then run to the end: bit for bit the uninterrupted map.
    import random
    import signal
    import subprocess
    import sys
    import time

    def cmd(out):
        return [sys.executable, "-m", "jaxphase", "isochrons", "--grid", "24", "--chunk-size",
                "16", "--xlim", "-3", "3", "--ylim", "-3", "3", "--single-device",
                "--no-progress", "--resume", "--out", str(out)]  # fmt: skip

    ref_out, out = tmp_path / "ref", tmp_path / "killed"
    r = subprocess.run(cmd(ref_out), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    rng = random.Random(12)
    kills = 0
    for _ in range(3):
        before = len(list((out / "chunks").glob("chunk_*.npz")))
        proc = subprocess.Popen(cmd(out), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        target = min(before + rng.randint(1, 3), 28)  # 36 chunks: room for three kills
        deadline = time.time() + 600
        while time.time() < deadline and proc.poll() is None:
            if len(list((out / "chunks").glob("chunk_*.npz"))) >= target:
                time.sleep(rng.uniform(0.0, 0.1))  # somewhere inside the next chunk or write
                break
            time.sleep(0.01)
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
            kills += 1
        proc.wait()
    assert kills == 3
    done = len(list((out / "chunks").glob("chunk_*.npz")))
    assert 3 <= done < 36  # killed part way
    r = subprocess.run(cmd(out), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "warning" not in r.stderr  # no damaged chunk: a kill never leaves a partial file
    # A SIGKILL during a write can leave its temp file (nothing can remove it); it is never
    # read, and the chunk it was becoming was recomputed.
    for p in (out / "chunks").iterdir():
        assert (
            p.name.startswith("chunk_")
            or p.name in ("manifest.json", "cycle.npz")
            or (p.name.startswith(".") and p.name.endswith(".tmp"))
        ), p.name
    with np.load(ref_out / "phase_map.npz") as a, np.load(out / "phase_map.npz") as b:
        np.testing.assert_array_equal(a["status"], b["status"])
        np.testing.assert_array_equal(a["phase"], b["phase"])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["resume"]["chunks_loaded"] == done
