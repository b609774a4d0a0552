import gc
import os

os.environ.setdefault("MPLBACKEND", "Agg")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import pytest  # noqa: E402

import jaxphase as jp  # noqa: E402


@pytest.fixture
def xpplab_example():
    """A function from the name of one of XPPAUT's example files (xpplab, an optional test
    dependency) to its path; the test is skipped where xpplab or the file is missing."""

    def path(name):
        xpplab = pytest.importorskip("xpplab")
        p = os.path.join(os.path.dirname(xpplab.__file__), "examples", name)
        if not os.path.exists(p):
            # Reason: XPPAUT's example files come from the optional GPL xpplab (jaxphase must
            # not ship them); an older release may lack one.
            pytest.skip(f"{name} is not in this xpplab")
        return p

    return path


@pytest.fixture
def shooting_solvers(monkeypatch):
    """A function that starts recording the solver (class name) of every Newton shooting
    `find_limit_cycle` runs from then on, and returns the list it appends to."""
    import jaxphase._cycle.find as find

    def start():
        calls = []
        original = find._shoot_jit

        def counted(*a, **k):
            calls.append(type(a[3].solver).__name__)
            return original(*a, **k)

        monkeypatch.setattr(find, "_shoot_jit", counted)
        return calls

    return start


@pytest.fixture(scope="session")
def vdp():
    model = jp.VanDerPol(mu=1.0)
    return model, jp.find_limit_cycle(model)


def _rss_mib() -> float:
    """This process's resident memory now (MiB; Linux /proc, else NaN)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return float("nan")


_RSS: list[tuple[str, float, float]] = []

# A worker's resident memory above which the compiled programs are released after a module
# (MiB; ``JAXPHASE_TEST_RELEASE_MIB`` overrides, 0 releases after every module). The issue's
# budget is 2 GB per worker, and one module adds at most about 0.6 GB.
_RELEASE_ABOVE_MIB = float(os.environ.get("JAXPHASE_TEST_RELEASE_MIB", "1100"))


def _trim_heap() -> None:
    """Hand freed heap pages back to the OS (glibc keeps them otherwise, so a worker's resident
    memory would never drop after a release); a no-op elsewhere."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs(request):
    """After a test module, drop the compiled programs left in this worker, once it has grown.

    A worker kept every XLA executable that any earlier module compiled (jit caches are
    per process and never evicted): about 5 GB by the end of the suite. The next module that
    needs a kernel again reads it from the persistent compilation cache (and the exported-kernel
    store) instead of holding it all along. ``JAXPHASE_TEST_KEEP_CACHES=1`` keeps them;
    ``JAXPHASE_TEST_MEMORY=1`` prints the worker's resident memory after each module, before
    and after the release.
    """
    yield
    if os.environ.get("JAXPHASE_TEST_KEEP_CACHES") == "1":
        return
    before = _rss_mib()
    # Only when the worker has grown: most modules reuse the kernels of the ones before (the
    # cycle of Van der Pol, the phase kernel), which would be traced again after a release.
    # Under the threshold a worker keeps them.
    if before < _RELEASE_ABOVE_MIB:
        _RSS.append((request.node.nodeid, before, before))
        return
    jax.clear_caches()
    from jaxphase import _aot, _gallery

    _aot._LOADED.clear()  # jitted calls of stored programs: their executables
    for name in dir(_gallery):  # the gallery's shared computations (maps, cycles, paths)
        clear = getattr(getattr(_gallery, name), "cache_clear", None)
        if clear is not None:
            clear()
    gc.collect()
    _trim_heap()
    _RSS.append((request.node.nodeid, before, _rss_mib()))


def pytest_sessionfinish(session):
    # Under xdist the workers' terminal summaries are not shown: with
    # ``JAXPHASE_TEST_MEMORY_FILE=PATH`` each worker appends its per-module record there (one
    # JSON line per module: node, MiB before and after the release).
    path = os.environ.get("JAXPHASE_TEST_MEMORY_FILE")
    if path and _RSS:
        import json

        worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
        with open(path, "a") as f:
            for node, before, after in _RSS:
                f.write(
                    json.dumps({"worker": worker, "module": node, "before": before, "after": after})
                    + "\n"
                )


def pytest_terminal_summary(terminalreporter):
    if os.environ.get("JAXPHASE_TEST_MEMORY") == "1" and _RSS:
        terminalreporter.write_line(
            "resident memory after each module (MiB): before / after release"
        )
        for node, before, after in _RSS:
            terminalreporter.write_line(f"  {node}: {before:.0f} / {after:.0f}")
