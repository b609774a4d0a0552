"""The persistent compilation cache (jaxphase/_config.py)."""

import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

_PROBE = r"""
import json, sys, jax.monitoring
counts = {"hits": 0, "misses": 0}
def listen(event, **kw):
    if event == "/jax/compilation_cache/cache_hits":
        counts["hits"] += 1
    elif event == "/jax/compilation_cache/cache_misses":
        counts["misses"] += 1
jax.monitoring.register_event_listener(listen)
from jaxphase.cli import main
rc = main(sys.argv[1:])
from jaxphase import _aot
counts.update(exported=_aot.stats["exported"], loaded=_aot.stats["loaded"])
print("COUNTS", json.dumps(counts))
"""


def _run(cache, out, *extra):
    env = dict(os.environ, JAXPHASE_CACHE_DIR=str(cache), PYTHONPATH=ROOT)
    args = ["isochrons", "--grid", "12", "--no-progress", "--out", str(out), *extra]
    p = subprocess.run(
        [sys.executable, "-c", _PROBE, *args], env=env, capture_output=True, text=True, cwd=ROOT
    )
    assert p.returncode == 0, p.stderr[-2000:]
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("COUNTS")][-1]
    return json.loads(line.split(" ", 1)[1])


@pytest.mark.slow
def test_second_process_hits_the_cache_for_the_main_job(tmp_path):
    # The main job (a Van der Pol isochron map, here on a small grid) in two fresh processes
    # sharing a cache folder: the first compiles and writes every kernel, the second reads them.
    first = _run(tmp_path / "cache", tmp_path / "a")
    second = _run(tmp_path / "cache", tmp_path / "b")
    assert first["misses"] > 0 and first["hits"] == 0, first
    assert second["hits"] >= first["misses"] - 2, (first, second)
    assert second["misses"] <= 2, second
    # ... and reads the traced kernels back instead of tracing them (jaxphase/_aot.py).
    assert first["exported"] >= 2 and second["exported"] == 0, (first, second)
    assert second["loaded"] >= 2, second


def test_cache_can_be_turned_off(tmp_path):
    env = dict(os.environ, JAXPHASE_CACHE_DIR="off", PYTHONPATH=ROOT)
    code = "import jax, jaxphase; print(repr(jax.config.jax_compilation_cache_dir))"
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert p.stdout.strip() in ("None", "''"), p.stdout
    env["JAXPHASE_CACHE_DIR"] = str(tmp_path / "c")
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert p.stdout.strip() == repr(str(tmp_path / "c")), p.stdout
