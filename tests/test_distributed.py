"""Several processes on one isochron map (`jax.distributed`, two processes on this host).

The CPU stands in for a cluster: two `jaxphase isochrons` processes talk through a local
coordinator (gloo collectives), split the chunks, and all-gather them. The merged map must be
bit-for-bit the single-process map (each point is computed by exactly one process, with the
same kernel), and a killed-then-restarted distributed run resumes from the shared chunks.
"""

import json
import os
import socket
import subprocess
import sys

import numpy as np
import pytest

from jaxphase._distributed import gather_owned, process_split

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GRID = ["--grid", "24", "--xlim", "-3", "3", "--ylim", "-3", "3", "--chunk-size", "100"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cli(*args, env=None):
    return [sys.executable, "-m", "jaxphase", "isochrons", *GRID, "--no-progress", *args]


def _env():
    # One device per process keeps the two processes from competing for the two cores.
    return dict(os.environ, JAXPHASE_CLI_DEVICES="1")


def _run_pair(out, extra=()):
    port = _free_port()
    common = ["--out", str(out), "--coordinator", f"127.0.0.1:{port}", "--num-processes", "2"]
    procs = [
        subprocess.Popen(
            _cli(*common, "--process-id", str(i), *extra),
            env=_env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in (1, 0)
    ]
    outs = [p.communicate(timeout=600) for p in procs]
    for p, (_o, e) in zip(procs, outs):
        assert p.returncode == 0, e[-3000:]
    return outs


@pytest.mark.slow  # 64 s (suite budget); sharding within a process stays in tests/test_sharding.py
def test_two_processes_equal_one(tmp_path):
    import jaxphase as jp

    model = jp.VanDerPol()
    ref = jp.isochron_map(
        model, jp.find_limit_cycle(model), (-3, 3), (-3, 3), 24, chunk_size=100, progress=False
    )
    a = {"phase": np.asarray(ref.phase), "status": np.asarray(ref.status)}
    two = tmp_path / "two"
    (o1, _), (o0, _) = _run_pair(two, ["--resume"])
    assert '"process": 1' in o1
    summary = json.loads((two / "summary.json").read_text())
    assert summary["processes"] == 2
    b = np.load(two / "phase_map.npz")
    assert np.array_equal(a["status"], b["status"])
    assert np.array_equal(a["phase"], b["phase"], equal_nan=True)
    # Each process wrote its own chunks (0, 2, 4 and 1, 3, 5) into the shared folder.
    chunks = sorted(p.name for p in (two / "chunks").glob("chunk_*.npz"))
    assert len(chunks) == 6

    # Resume: drop two chunks (one of each process) and rerun; only they are recomputed.
    for i in (1, 4):
        (two / "chunks" / f"chunk_{i:05d}.npz").unlink()
    stamp = {p.name: p.stat().st_mtime_ns for p in (two / "chunks").glob("chunk_*.npz")}
    _run_pair(two, ["--resume"])
    again = np.load(two / "phase_map.npz")
    assert np.array_equal(a["phase"], again["phase"], equal_nan=True)
    for name, t in stamp.items():
        assert (two / "chunks" / name).stat().st_mtime_ns == t, f"{name} was recomputed"


_IDLE_SCRIPT = """
import sys, time
import numpy as np
import jaxphase as jp
from jaxphase import _isochron

rank, size = jp.distributed_initialize(sys.argv[1], 2, int(sys.argv[2]))
delay = float(sys.argv[3])
real = _isochron.asymptotic_phase

def slow(*a, **k):  # process 0's one chunk takes longer than gloo's fixed 30 s deadline
    time.sleep(delay)
    return real(*a, **k)

_isochron.asymptotic_phase = slow
model = jp.VanDerPol()
cycle = jp.find_limit_cycle(model)
# 10 x 10 grid in one chunk of 100 points: process 1 has no chunk and waits for process 0.
pm = jp.isochron_map(model, cycle, (-3, 3), (-3, 3), 10, chunk_size=100, progress=False)
np.savez(sys.argv[4], phase=np.asarray(pm.phase), status=np.asarray(pm.status))
print("ok", rank, pm.meta["chunks"])
"""


@pytest.mark.slow
def test_idle_process_waits_for_a_slow_one(tmp_path):
    # issue 12: before the barrier, process 1 (idle) reached the all-gather 30+ s before
    # process 0 and failed in gloo's context setup (DEADLINE_EXCEEDED), then both aborted.
    port = _free_port()
    script = tmp_path / "idle.py"
    script.write_text(_IDLE_SCRIPT)
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                str(script),
                f"127.0.0.1:{port}",
                str(i),
                "40" if i == 0 else "0",
                str(tmp_path / f"map{i}.npz"),
            ],
            env=dict(
                os.environ,
                XLA_FLAGS="--xla_force_host_platform_device_count=1",
                PYTHONPATH=ROOT,  # this checkout's jaxphase, not an installed one
            ),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )  # fmt: skip
        for i in (1, 0)
    ]
    outs = [p.communicate(timeout=600) for p in procs]
    for p, (o, e) in zip(procs, outs):
        assert p.returncode == 0, e[-3000:]
        assert any(line.startswith("ok") for line in o.splitlines()), o
    a, b = (np.load(tmp_path / f"map{i}.npz") for i in (0, 1))
    assert np.array_equal(a["status"], b["status"])
    assert np.array_equal(a["phase"], b["phase"], equal_nan=True)
    assert np.all(a["status"] == 0)


def test_gather_timeout_setting(monkeypatch):
    from jaxphase._distributed import GATHER_TIMEOUT, gather_timeout

    assert gather_timeout() == GATHER_TIMEOUT
    monkeypatch.setenv("JAXPHASE_GATHER_TIMEOUT", "120")
    assert gather_timeout() == 120.0
    assert gather_timeout(5) == 5.0
    monkeypatch.setenv("JAXPHASE_GATHER_TIMEOUT", "soon")
    with pytest.raises(ValueError, match="JAXPHASE_GATHER_TIMEOUT must be seconds, got 'soon'"):
        gather_timeout()
    with pytest.raises(ValueError, match="gather_timeout must be > 0"):
        gather_timeout(-1.0)


def test_cli_distributed_flags_must_go_together(tmp_path):
    r = subprocess.run(
        _cli("--out", str(tmp_path), "--num-processes", "2"),
        env=_env(),
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2
    assert "go together" in r.stderr
    r = subprocess.run(
        _cli(
            "--out",
            str(tmp_path),
            "--coordinator",
            "127.0.0.1:1",
            "--num-processes",
            "2",
            "--process-id",
            "5",
        ),
        env=_env(),
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2
    assert "--process-id must be in [0, 2)" in r.stderr


def test_single_process_split_is_trivial():
    assert process_split(None) == (0, 1)
    assert process_split(False) == (0, 1)
    arrays = {"phase": np.arange(4.0)}
    assert gather_owned(arrays, np.ones(4, bool), 1) is arrays


@pytest.mark.parametrize("bad", [0, -1])
def test_initialize_rejects_bad_counts(bad):
    import jaxphase as jp

    with pytest.raises(ValueError, match="num_processes"):
        jp.distributed_initialize("127.0.0.1:1", bad, 0)
