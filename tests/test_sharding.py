"""``devices=``: every batched sweep sharded across two host devices equals the one-device run.

The device count is fixed when JAX starts, so the two-device checks run in one fresh process
with ``XLA_FLAGS=--xla_force_host_platform_device_count=2``. What "equal" means depends on how
the batch is coupled:

- `jax.shard_map` over independent members (noisy paths drawn from per-path keys, per-phase
  autodiff monodromies): each device runs the same per-member arithmetic, bit for bit;
- `asymptotic_phase` (and, for the belt in event mode, its landing kernel): every point has its own step
  size and the batch is split with `jax.shard_map`: bit for bit, bad points included;
- batches partitioned by layout (GSPMD: vmapped event-driven belt trajectories of
  `hybrid_simulate`, forced trajectories,
  sample paths): the same step sequence, but XLA may
  block reductions such as the nearest-cycle-point matmul differently, so equal to round-off
  (bound 1e-12 rad; measured 0 to 2e-15), and for event-driven trajectories to the event
  tolerance (bound 1e-9: round-off can move an event time within its 1e-11 tolerance);
- `DirectPRC`, whose kicked trajectories share one adaptive step per device: to the solver
  tolerance, amplified by 1 / amplitude (rtol 1e-11 / A 1e-4 -> ~1e-8 in Z; bound 1e-6).
"""

import os
import subprocess
import sys
import textwrap

import jax
import pytest

import jaxphase as jp
from jaxphase._sharding import resolve_devices, shard_batch

_HEAD = """
import numpy as np, jax, jax.numpy as jnp, jaxphase as jp
assert len(jax.devices()) == 2

def same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape, (a.shape, b.shape)
    assert np.array_equal(a, b, equal_nan=True), np.nanmax(np.abs(a - b))

def close(a, b, tol=1e-12):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape, (a.shape, b.shape)
    assert np.array_equal(np.isnan(a), np.isnan(b))
    d = np.nanmax(np.abs(a - b)) if a.size else 0.0
    assert d <= tol, d

m = jp.VanDerPol(); c = jp.find_limit_cycle(m)
"""

# The default suite: the asymptotic phase (per-point steps, so sharding changes nothing: bit for
# bit, bad points included) and a shard_map sweep.
FAST = (
    _HEAD
    + """
good = np.array([[0, .5], [-1, -.75], [2, 0]])
pts = np.concatenate([good, [[1000.0, 0.0], [np.nan, 0.0], [1e5, 1e5]], good + 0.1])
a = jp.asymptotic_phase(m, c, pts); b = jp.asymptotic_phase(m, c, pts, devices="all")
same(a.phase, b.phase); same(a.status, b.status)
# The error bound's sums may be fused differently per shard: equal to round-off (1e-16 relative).
close(a.error, b.error, 1e-15 * float(np.nanmax(np.asarray(a.error))))
alone = [jp.asymptotic_phase(m, c, p, devices="all") for p in pts[[0, 3, 6]]]
same([float(r.phase) for r in alone], np.asarray(a.phase)[[0, 3, 6]])
meth = jp.AutodiffPRC()
a = jp.phase_response(m, c, method=meth, num_points=37)
b = jp.phase_response(m, c, method=meth, num_points=37, devices="all")
same(a.Z, b.Z); same(a.status, b.status); same(a.normalisation_error, b.normalisation_error)
print("all equal")
"""
)

SLOW = _HEAD + textwrap.dedent(
    """
    meth = jp.DirectPRC(amplitude=1e-4, cycles=2)
    a = jp.phase_response(m, c, method=meth, num_points=21)
    b = jp.phase_response(m, c, method=meth, num_points=21, devices=jax.devices())
    same(a.status, b.status)
    d = float(np.nanmax(np.abs(np.asarray(a.Z) - np.asarray(b.Z))))
    assert d < 1e-6, d
    print("direct_diff", d)
    try:
        jp.phase_response(m, c, devices="all")
        raise AssertionError("AdjointPRC with devices must raise")
    except ValueError as e:
        assert "AdjointPRC" in str(e)

    a = jp.finite_phase_response(m, c, jp.Scale(0), [0.5, 0.9, 1.2], num_points=7)
    b = jp.finite_phase_response(m, c, jp.Scale(0), [0.5, 0.9, 1.2], num_points=7, devices="all")
    close(a.phase, b.phase); same(a.status, b.status)

    bm = jp.BeltFriction(); cyc = jp.find_limit_cycle(bm, num_points=5000)
    pts = np.random.default_rng(0).uniform([0.0, -2.0], [2.0, 2.0], (33, 2))
    # The landing kernel (shard_map over points, each with its own step): bit for bit.
    pts[3] = np.nan
    a = jp.asymptotic_phase(bm, cyc, pts); b = jp.asymptotic_phase(bm, cyc, pts, devices="all")
    same(a.phase, b.phase); same(a.status, b.status)
    # The diffrax event path (by layout): round-off can move an event time by up to the event
    # tolerance (1e-11).
    a = jp.asymptotic_phase(bm, cyc, pts, method="diffrax")
    b = jp.asymptotic_phase(bm, cyc, pts, method="diffrax", devices="all")
    close(a.phase, b.phase, 1e-9); same(a.status, b.status)
    a = jp.eta_response(bm, cyc, np.linspace(0.8, 1.05, 9))
    b = jp.eta_response(bm, cyc, np.linspace(0.8, 1.05, 9), devices="all")
    same(a.phase, b.phase)

    sm = jp.SoftImpactOscillator(); sc = jp.find_limit_cycle(sm)
    p = np.random.default_rng(1).uniform(-1.0, 1.0, (19, 2))
    a = jp.asymptotic_phase(sm, sc, p); b = jp.asymptotic_phase(sm, sc, p, devices="all")
    close(a.phase, b.phase); same(a.status, b.status)

    nm = jp.NoisyVanDerPol(); key = jax.random.key(3)
    a = jp.return_times(nm, key=key, num_paths=7, num_cycles=12)
    b = jp.return_times(nm, key=key, num_paths=7, num_cycles=12, devices="all")
    for k in ("count", "total", "total_sq", "buffer", "first", "final_state", "alive"):
        same(getattr(a, k), getattr(b, k))
    a = jp.simulate_sde(nm, 20.0, key=key, num_paths=3)
    b = jp.simulate_sde(nm, 20.0, key=key, num_paths=3, devices="all")
    close(a.ys, b.ys); same(a.ts, b.ts)
    sl = jp.noisy_stuart_landau(2.0, 1.0, 0.15)
    sec = jp.PolarSection(jnp.array([0.8, 1.0, 1.2]), jnp.zeros(3))
    a = jp.mean_first_return_times(sl, sec, sec.nodes(), key=key, paths_per_point=5)
    b = jp.mean_first_return_times(sl, sec, sec.nodes(), key=key, paths_per_point=5,
                                   devices="all")
    same(a.mean, b.mean); same(a.returned, b.returned)
    print("all equal")
    """
)


def _run(script):
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    r = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=900
    )
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-4000:]
    assert "all equal" in r.stdout


@pytest.mark.slow  # (default-suite time: run with -m slow)
@pytest.mark.skipif(sys.platform == "win32", reason="host device count flag")
def test_sharded_phases_equal_single_device():
    _run(FAST)


@pytest.mark.slow
@pytest.mark.skipif(sys.platform == "win32", reason="host device count flag")
def test_sharded_sweeps_equal_single_device():
    _run(SLOW)


def test_resolve_devices_errors():
    for bad in ("gpu", 3, [0, 1], []):
        with pytest.raises(ValueError, match="devices"):
            resolve_devices(bad)
    d = jax.local_devices()[0]
    with pytest.raises(ValueError, match="distinct"):
        resolve_devices([d, d])
    # One device: nothing to shard.
    assert resolve_devices([d]) is None
    assert resolve_devices(None) is None


def test_shard_batch_without_placement_is_plain_call():
    import jax.numpy as jnp

    out = shard_batch(lambda b, r: b * r, jnp.arange(3.0), 2.0, place=None)
    assert out.tolist() == [0.0, 2.0, 4.0]


def test_bad_devices_argument_is_a_clear_error():
    m = jp.VanDerPol()
    c = jp.find_limit_cycle(m)
    with pytest.raises(ValueError, match="devices must be"):
        jp.asymptotic_phase(m, c, [[0.5, 0.5]], devices="everything")
    with pytest.raises(ValueError, match="devices must be"):
        jp.return_times(jp.NoisyVanDerPol(), key=jax.random.key(0), num_cycles=5, devices="x")
