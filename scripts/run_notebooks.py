"""Execute the notebooks in notebooks/ and commit-ready save them with their outputs.

    python3 scripts/run_notebooks.py            # all notebooks
    python3 scripts/run_notebooks.py 03         # those whose name contains "03"

Each notebook is run top to bottom in notebooks/ (as a reader would run it), its figures files
going to a temporary folder (``JAXPHASE_NOTEBOOK_OUT``), and written back in place with its
outputs, so that a reader browsing the repository sees the figures. The script also records

- the wall time of the run, in the first (markdown) cell's line starting with ``*Run time:``
  (so the notebook says how long it takes, measured, not guessed), and in the metadata;
- ``metadata["jaxphase"]["code_sha256"]``: the hash of the code cells it ran. The test
  ``tests/test_notebooks.py::test_committed_outputs_match_code`` checks it against the committed
  code cells, so a notebook whose code changed after its outputs were made fails until this
  script is rerun.

Needs the ``[notebooks]`` extra (nbformat, nbclient, ipykernel).
"""

from __future__ import annotations

import hashlib
import os
import pathlib
import platform
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
NOTEBOOKS = ROOT / "notebooks"
TIME_PREFIX = "*Run time:"


def code_sha256(nb) -> str:
    """The hash of a notebook's code cells (their sources, in order): what its outputs come
    from."""
    h = hashlib.sha256()
    for c in nb.cells:
        if c.cell_type == "code":
            h.update(c.source.encode())
            h.update(b"\0")
    return h.hexdigest()


def _time_line(seconds: float) -> str:
    cores = os.cpu_count() or 1
    return (
        f"{TIME_PREFIX} about {seconds:.0f} s on a {cores}-core CPU ({platform.machine()}), "
        "measured by `scripts/run_notebooks.py`, which also wrote the outputs below.*"
    )


def set_time_line(nb, seconds: float) -> None:
    """Put (or replace) the run-time line at the end of the first markdown cell."""
    first = next(c for c in nb.cells if c.cell_type == "markdown")
    lines = [ln for ln in first.source.rstrip().splitlines() if not ln.startswith(TIME_PREFIX)]
    while lines and not lines[-1].strip():
        lines.pop()
    first.source = "\n".join(lines + ["", _time_line(seconds)])


def run(path: pathlib.Path, timeout: int = 1200) -> float:
    import nbclient
    import nbformat

    nb = nbformat.read(path, as_version=4)
    with tempfile.TemporaryDirectory() as out:
        os.environ["JAXPHASE_NOTEBOOK_OUT"] = out
        # The inline backend, so that figures are saved in the notebook (jaxphase.plot falls
        # back to Agg, which shows nothing, where no display and no MPLBACKEND is set).
        os.environ["MPLBACKEND"] = "module://matplotlib_inline.backend_inline"
        client = nbclient.NotebookClient(
            nb,
            timeout=timeout,
            kernel_name="python3",
            resources={"metadata": {"path": str(path.parent)}},
        )
        t0 = time.perf_counter()
        client.execute()
        seconds = time.perf_counter() - t0
    for c in nb.cells:  # per-cell timestamps change on every run: keep the diff to the outputs
        c.metadata.pop("execution", None)
    set_time_line(nb, seconds)
    nb.metadata["jaxphase"] = {"code_sha256": code_sha256(nb), "run_seconds": round(seconds, 1)}
    nbformat.write(nb, path)
    return seconds


def main(argv: list[str]) -> int:
    paths = sorted(NOTEBOOKS.glob("*.ipynb"))
    if argv:
        paths = [p for p in paths if any(a in p.name for a in argv)]
    for p in paths:
        s = run(p)
        print(f"{p.name}: {s:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
