import numpy as np
import pytest

import jaxphase as jp
from jaxphase import _isochron


def circ(a, b):
    return np.abs((np.asarray(a) - np.asarray(b) + np.pi) % (2 * np.pi) - np.pi)


@pytest.fixture(scope="module")
def vdp_map(vdp):
    model, cycle = vdp
    return jp.isochron_map(model, cycle, (-3, 3), (-3, 3), 60, progress=False)


@pytest.fixture(scope="module")
def vdp_backward(vdp):
    model, cycle = vdp
    return jp.backward_isochrons(model, cycle, 5, periods=6, samples=120)


def test_map_matches_pointwise_phases(vdp, vdp_map):
    model, cycle = vdp
    pm = vdp_map
    assert pm.phase.shape == (60, 60) and pm.summary() == {"CONVERGED": 3600}
    X, Y = np.meshgrid(np.asarray(pm.x), np.asarray(pm.y))
    idx = [(0, 0), (17, 42), (59, 3), (30, 30)]
    pts = np.array([[X[i, j], Y[i, j]] for i, j in idx])
    direct = jp.asymptotic_phase(model, cycle, pts).phase
    assert circ([pm.phase[i, j] for i, j in idx], direct).max() < 1e-9


def test_backward_isochron_points_have_their_phase(vdp, vdp_backward):
    model, cycle = vdp
    pts, want = [], []
    for th, branches in vdp_backward.items():
        for b in branches:
            b = b[np.all(np.isfinite(b), 1)]
            b = b[np.linalg.norm(b, axis=1) > 0.05]  # the origin is phaseless and ill-conditioned
            sel = b[:: max(1, len(b) // 25)]
            pts.append(sel)
            want.append(np.full(len(sel), th))
    pts, want = np.concatenate(pts), np.concatenate(want)
    assert len(pts) > 100
    res = jp.asymptotic_phase(model, cycle, pts)
    assert np.all(np.asarray(res.status) == jp.PhaseStatus.CONVERGED)
    # Two Newton corrections leave O(1e-10) on the seed points; backward flow keeps the phase
    # (measured: median 6e-11, max 5e-9 rad).
    assert circ(res.phase, want).max() < 1e-7


def _distance_to_polylines(pts, curves):
    best = np.full(len(pts), np.inf)
    for c in curves:
        a, b = c[:-1], c[1:]
        ab = b - a
        t = np.clip(
            np.einsum("pkd,kd->pk", pts[:, None, :] - a[None], ab) / np.sum(ab * ab, 1), 0, 1
        )
        proj = a[None] + t[..., None] * ab[None]
        best = np.minimum(best, np.min(np.linalg.norm(pts[:, None, :] - proj, axis=2), axis=1))
    return best


def test_level_sets_match_backward_isochrons(vdp_map, vdp_backward):
    levels = list(vdp_backward)
    iso = vdp_map.isochrons(levels)
    h = 6 / 59  # grid spacing
    for th in levels:
        ref = np.concatenate([b[np.all(np.isfinite(b), 1)] for b in vdp_backward[th]])
        # Away from the phaseless origin (where all isochrons meet) and from the box edge.
        keep = (np.linalg.norm(ref, axis=1) > 0.3) & np.all(np.abs(ref) < 2.9, axis=1)
        ref = ref[keep][::4]
        assert iso[th] and len(ref) > 20, th
        d = _distance_to_polylines(ref, iso[th])
        # Linear contouring of a smooth field on a 60 x 60 grid: within a small fraction of a
        # cell (measured: median 0.002-0.03 h, max 0.02-0.04 h).
        assert np.median(d) < 0.1 * h and d.max() < 0.15 * h, (th, np.median(d) / h, d.max() / h)


def test_isochrons_have_no_spurious_cut(vdp_map):
    # The 0/2pi cut is a jump of the phase field, not an isochron: every vertex of the level-0
    # and level-pi curves must sit where the (nearest-cell) phase is close to the level.
    pm = vdp_map
    x, y, ph = np.asarray(pm.x), np.asarray(pm.y), np.asarray(pm.phase)
    h = x[1] - x[0]
    for lev, curves in pm.isochrons([0.0, np.pi]).items():
        assert curves
        v = np.concatenate(curves)
        v = v[np.linalg.norm(v, axis=1) > 0.3]  # all isochrons meet at the phaseless origin
        j = np.clip(np.round((v[:, 0] - x[0]) / h).astype(int), 0, len(x) - 1)
        i = np.clip(np.round((v[:, 1] - y[0]) / h).astype(int), 0, len(y) - 1)
        assert circ(ph[i, j], lev).max() < 0.5, lev


def test_save_load_roundtrip(vdp_map, tmp_path):
    p = tmp_path / "m.npz"
    vdp_map.save(p)
    back = jp.PhaseMap.load(p)
    np.testing.assert_array_equal(np.asarray(back.phase), np.asarray(vdp_map.phase))
    np.testing.assert_array_equal(np.asarray(back.status), np.asarray(vdp_map.status))
    assert back.labels == ("x", "v") and back.meta["model"] == "VanDerPol"


def test_interrupted_sweep_resumes(vdp, tmp_path, monkeypatch):
    model, cycle = vdp
    calls = []
    real = _isochron.asymptotic_phase

    class Killed(Exception):
        pass

    def flaky(*a, **k):
        calls.append(1)
        if len(calls) == 3:
            raise Killed  # the sweep dies while the third chunk runs
        return real(*a, **k)

    monkeypatch.setattr(_isochron, "asymptotic_phase", flaky)
    kw = dict(chunk_size=300, checkpoint_dir=tmp_path / "ck", progress=False)
    with pytest.raises(Killed):
        jp.isochron_map(model, cycle, (-3, 3), (-3, 3), 30, **kw)
    assert len(list((tmp_path / "ck").glob("chunk_*.npz"))) == 2
    calls.clear()
    monkeypatch.setattr(_isochron, "asymptotic_phase", real)
    counted = []
    monkeypatch.setattr(
        _isochron, "asymptotic_phase", lambda *a, **k: counted.append(1) or real(*a, **k)
    )
    pm = jp.isochron_map(model, cycle, (-3, 3), (-3, 3), 30, **kw)
    assert len(counted) == 1  # only the unfinished chunk is recomputed
    full = jp.isochron_map(model, cycle, (-3, 3), (-3, 3), 30, chunk_size=300, progress=False)
    np.testing.assert_allclose(np.asarray(pm.phase), np.asarray(full.phase), atol=1e-9)
    # A different sweep in the same folder is refused rather than silently mixed.
    with pytest.raises(ValueError, match="holds a different sweep"):
        jp.isochron_map(model, cycle, (-2, 2), (-3, 3), 30, **kw)


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_slice_of_a_three_state_model():
    import jax.numpy as jnp

    # Stuart-Landau in (x, y) with a decoupled, decaying third state: the phase ignores it.
    def fn(t, u, p):
        x, y, w = u
        r2 = x**2 + y**2
        return jnp.stack([x - y - x * r2, x + y - y * r2, -w])

    model = jp.ODEOscillator(fn, None, y0=[0.5, 0.0, 0.3])
    cycle = jp.find_limit_cycle(model)
    pm = jp.isochron_map(
        model,
        cycle,
        (-1.5, 1.5),
        (-0.9, 1.1),
        (9, 8),
        axes=(0, 2),
        base_state=np.array([0.0, 0.8, 0.0]),
        progress=False,
    )
    X, W = np.meshgrid(np.asarray(pm.x), np.asarray(pm.y))
    exact = np.arctan2(0.8, X) % (2 * np.pi)
    assert pm.phase.shape == (8, 9) and pm.labels == ("x0", "x2")
    assert circ(pm.phase, exact).max() < 1e-8


def test_bad_grid_arguments(vdp):
    model, cycle = vdp
    with pytest.raises(ValueError, match="xlim must be"):
        jp.isochron_map(model, cycle, (3, -3), (-3, 3), 10)
    # Grid points where the range belongs: a short message, not the 200 values.
    with pytest.raises(ValueError, match=r"xlim must be a pair .*got shape \(200,\)$") as e:
        jp.isochron_map(model, cycle, np.linspace(-3, 3, 200), (-3, 3), 10)
    assert len(str(e.value)) < 120
    with pytest.raises(ValueError, match="ylim must be a pair"):
        jp.isochron_map(model, cycle, (-3, 3), 3.0, 10)
    with pytest.raises(ValueError, match="shape must be at least 2 x 2"):
        jp.isochron_map(model, cycle, (-3, 3), (-3, 3), 1)
    with pytest.raises(ValueError, match="axes must be two distinct"):
        jp.isochron_map(model, cycle, (-3, 3), (-3, 3), 10, axes=(0, 0))
    with pytest.raises(ValueError, match="increasing"):
        jp.isochron_map(model, cycle, grid=([0.0, 1.0, 0.5], [0.0, 1.0]))
    with pytest.raises(ValueError, match="needs xlim and ylim"):
        jp.isochron_map(model, cycle)


def test_grid_of_given_points(vdp):
    """``grid=(xs, ys)``: the same points as a uniform ``xlim``/``ylim`` grid give the same
    phases (each point is integrated on its own), and a non-uniform grid's points are the
    pointwise phases."""
    model, cycle = vdp
    uni = jp.isochron_map(model, cycle, (-1.0, 1.0), (-1.0, 1.0), (3, 2), progress=False)
    xs, ys = np.linspace(-1.0, 1.0, 3), np.linspace(-1.0, 1.0, 2)
    grid = jp.isochron_map(model, cycle, grid=(xs, ys), progress=False)
    np.testing.assert_array_equal(grid.phase, uni.phase)
    np.testing.assert_array_equal(grid.x, xs)
    odd = jp.isochron_map(model, cycle, grid=([-1.0, 0.3, 0.35], ys), progress=False)
    direct = jp.asymptotic_phase(model, cycle, np.array([[0.35, 1.0]]))
    np.testing.assert_allclose(odd.phase[1, 2], direct.phase[0], atol=1e-12)


@pytest.mark.slow  # 21 s (suite budget); tests/test_sharding.py keeps the fast bitwise check
def test_sharded_map_equals_single_device(tmp_path):
    # Two host devices in a fresh process (the device count is fixed when JAX starts).
    import os
    import subprocess
    import sys
    import textwrap

    script = textwrap.dedent(
        """
        import numpy as np, jax, jaxphase as jp
        assert len(jax.devices()) == 2
        m = jp.VanDerPol(); c = jp.find_limit_cycle(m)
        a = jp.isochron_map(m, c, (-3, 3), (-3, 3), 40, progress=False)
        b = jp.isochron_map(m, c, (-3, 3), (-3, 3), 40, progress=False, devices="all")
        assert np.array_equal(np.asarray(a.status), np.asarray(b.status))
        d = np.nanmax(np.abs(np.asarray(a.phase) - np.asarray(b.phase)))
        print("maxdiff", d)
        assert d <= 1e-12, d
        """
    )
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    r = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert "maxdiff" in r.stdout


@pytest.mark.slow
def test_killed_cli_sweep_resumes(tmp_path):
    # A real kill (SIGKILL) of `jaxphase isochrons --resume` part way, then a rerun.
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "out"
    cmd = [
        sys.executable,
        "-m",
        "jaxphase",
        "isochrons",
        "--grid",
        "60",
        "--chunk-size",
        "300",
        "--resume",
        "--out",
        str(out),
        "--no-progress",
        "--single-device",
        "--xlim",
        "-3",
        "3",
        "--ylim",
        "-3",
        "3",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 600
    while time.time() < deadline and len(list((out / "chunks").glob("chunk_*.npz"))) < 3:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done_before = len(list((out / "chunks").glob("chunk_*.npz")))
    assert 3 <= done_before < 12  # 3600 points in 12 chunks: killed part way
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert len(list((out / "chunks").glob("chunk_*.npz"))) == 12
    with np.load(out / "phase_map.npz") as d:
        phase = d["phase"]
    model = jp.VanDerPol()
    cycle = jp.find_limit_cycle(model)
    ref = jp.isochron_map(model, cycle, (-3, 3), (-3, 3), 60, chunk_size=300, progress=False)
    np.testing.assert_allclose(phase, np.asarray(ref.phase), atol=1e-9)
