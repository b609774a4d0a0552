"""Committed figures are fresh (issue 30): every PNG in docs/figures/ has an entry in
docs/figures/manifest.json, written by scripts/regenerate_figures.py when it drew the figure,
and the entry still matches the code (the gallery function, its helpers and the modules they
name), the figure's numbers in figures.json and the PNG file. Cheap: hashes only, nothing is
recomputed. When this fails, redraw the figure: `python3 scripts/regenerate_figures.py --only
NAME`."""

import hashlib
import json
from pathlib import Path

import pytest

from jaxphase._gallery import figure_code_hash, figure_owner, numbers_hash

FIGDIR = Path(__file__).resolve().parents[1] / "docs" / "figures"
PNGS = sorted(p.relative_to(FIGDIR).as_posix() for p in FIGDIR.rglob("*.png"))


def _manifest() -> dict:
    path = FIGDIR / "manifest.json"
    return json.loads(path.read_text())["figures"] if path.exists() else {}


def _gallery_numbers() -> dict:
    index = json.loads((FIGDIR / "gallery" / "figures.json").read_text())
    return {k: v.get("numbers") for k, v in index["figures"].items()}


def test_every_committed_figure_has_a_drawing_function():
    assert PNGS, "no figures found"
    for rel in PNGS:
        assert figure_owner(Path(rel).stem) is not None, rel


@pytest.mark.parametrize("rel", PNGS)
def test_figure_matches_its_code_and_data(rel):
    entry = _manifest().get(rel)
    hint = f"redraw it: python3 scripts/regenerate_figures.py --only {figure_owner(Path(rel).stem)}"
    assert entry is not None, f"{rel} has no manifest entry; {hint}"
    png = hashlib.sha256((FIGDIR / rel).read_bytes()).hexdigest()
    assert png == entry["png_sha256"], f"{rel} was replaced without the manifest; {hint}"
    code, parts = figure_code_hash(entry["drawn_by"])
    assert code == entry["code_sha256"], (
        f"the code that draws {rel} changed since it was drawn ({', '.join(parts)}); {hint}"
    )
    if rel.startswith("gallery/"):
        numbers = _gallery_numbers().get(entry["drawn_by"])
        assert numbers is not None and numbers_hash(numbers) == entry["numbers_sha256"], (
            f"{rel}: figures.json's numbers are not the ones it was drawn with; {hint}"
        )


def test_code_hash_sees_a_change(monkeypatch):
    # The hash must move when the drawing code does (else the test above could never fail):
    # a changed source of the gallery function itself.
    import inspect

    import jaxphase._gallery as g

    before, _ = figure_code_hash("fig4")
    real = inspect.getsource
    monkeypatch.setattr(
        inspect,
        "getsource",
        lambda obj: real(obj) + ("# changed\n" if obj is g.fig4 else ""),
    )
    assert figure_code_hash("fig4")[0] != before
    assert figure_code_hash("fig3")[0] == figure_code_hash("fig3")[0]


def test_timing_table_is_figures_json():
    # docs/reproduction.md's gallery timing table is copied from figures.json (one source of
    # each number): a regenerated gallery with a stale table fails here.
    import re

    doc = (FIGDIR.parent / "reproduction.md").read_text()
    section = doc.split("## Timing of the gallery", 1)[1].split("\n## ", 1)[0]
    rows = dict(re.findall(r"^\| (\w+) \| ([\d.]+) \|", section, flags=re.M))
    index = json.loads((FIGDIR / "gallery" / "figures.json").read_text())["figures"]
    assert set(rows) == set(index)
    for name, entry in index.items():
        assert rows[name] == f"{entry['seconds']:.1f}", name
