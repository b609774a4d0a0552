"""Every notebook in notebooks/ runs top to bottom (they are part of the product).

Executing all five takes ~12 minutes of CPU, more than the default suite's budget: the default
suite executes the shortest one (04) and checks that every committed notebook's outputs belong to
its code (`test_committed_outputs_match_code`; `python scripts/run_notebooks.py` re-executes and
commits them). `pytest -m slow` executes the other four.
"""

import pathlib

import pytest

NOTEBOOKS = sorted((pathlib.Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))


_RUN = [
    # Every notebook's run is slow (default-suite time); their committed outputs are checked
    # against the code in the default suite (test_committed_outputs_match_code).
    pytest.param(p, id=p.stem, marks=pytest.mark.slow)
    for p in NOTEBOOKS
]


@pytest.mark.parametrize("path", _RUN)
def test_notebook_runs(path, tmp_path, monkeypatch):
    nbformat = pytest.importorskip("nbformat", reason="notebook tests need the [test] extra")
    nbclient = pytest.importorskip("nbclient", reason="notebook tests need the [test] extra")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.setenv("JAXPHASE_NOTEBOOK_OUT", str(tmp_path))
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}
    )
    client.execute()
    errors = [
        o
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.get("outputs", [])
        if o.get("output_type") == "error"
    ]
    assert not errors


def _script():
    import importlib.util

    path = pathlib.Path(__file__).parent.parent / "scripts" / "run_notebooks.py"
    spec = importlib.util.spec_from_file_location("run_notebooks", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_committed_outputs_match_code(path):
    """The committed notebook carries the outputs of its current code (cheap: no execution).

    ``scripts/run_notebooks.py`` records the hash of the code cells it ran; a code edit without
    a rerun of the script fails here. Every code cell ran (has an execution count), none failed,
    and the first cell says what the notebook shows and how long it takes."""
    nbformat = pytest.importorskip("nbformat", reason="notebook tests need the [test] extra")
    script = _script()
    nb = nbformat.read(path, as_version=4)
    recorded = nb.metadata.get("jaxphase", {}).get("code_sha256")
    assert recorded == script.code_sha256(nb), (
        f"{path.name}: outputs are stale or missing; run python3 scripts/run_notebooks.py "
        f"{path.stem[:2]}"
    )
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(c.execution_count is not None for c in code)
    assert not [o for c in code for o in c.outputs if o.output_type == "error"]
    first = nb.cells[0]
    assert first.cell_type == "markdown" and first.source.startswith("# ")
    assert script.TIME_PREFIX in first.source
