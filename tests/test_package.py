"""The files people expect of a package exist and agree with each other (issue 30): one version
(pyproject.toml), one licence, the typing marker, and the README's test command is CI's."""

import re
from pathlib import Path

import pytest

import jaxphase

ROOT = Path(__file__).resolve().parents[1]

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    tomllib = None


def _project() -> dict:
    if tomllib is None:
        # Reason: reading pyproject needs tomllib (stdlib from 3.11); CI runs 3.11, so it runs.
        pytest.skip("tomllib needs Python >= 3.11")
    with open(ROOT / "pyproject.toml", "rb") as f:
        return tomllib.load(f)["project"]


def test_version_has_one_source():
    # __version__ is read from the installed metadata, whose source is pyproject.toml. An
    # editable install of another checkout reports that checkout's pyproject: compare the
    # numbers, which every checkout of one release shares.
    assert jaxphase.__version__ == _project()["version"]
    # no second, hard-coded version number in the package
    assert not re.search(r'__version__ = "\d+\.\d', (ROOT / "jaxphase" / "__init__.py").read_text())
    cff = (ROOT / "CITATION.cff").read_text()
    assert re.search(r"^version: (\S+)$", cff, re.M).group(1) == _project()["version"]


def test_license_file_matches_pyproject():
    lic = _project()["license"]
    name = lic["text"] if isinstance(lic, dict) else lic
    assert name == "MIT"
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License") and "jaxphase developers" in text
    assert "License :: OSI Approved :: MIT License" in _project()["classifiers"]
    assert re.search(r"^license: MIT$", (ROOT / "CITATION.cff").read_text(), re.M)


def test_typing_marker_shipped():
    assert (ROOT / "jaxphase" / "py.typed").is_file()
    with open(ROOT / "pyproject.toml", "rb") as f:
        if tomllib is None:
            # Reason: as in _project (tomllib is stdlib from 3.11; CI runs 3.11).
            pytest.skip("tomllib needs Python >= 3.11")
        cfg = tomllib.load(f)
    assert "py.typed" in cfg["tool"]["setuptools"]["package-data"]["jaxphase"]


def test_changelog_and_citation_present():
    log = (ROOT / "CHANGELOG.md").read_text()
    assert re.search(r"^## Unreleased", log, re.M)
    assert f"## {_project()['version']}" in log
    cff = (ROOT / "CITATION.cff").read_text()
    assert "Isochronous sets in smooth and non-smooth mechanical oscillators" in cff


def test_readme_test_command_is_ci():
    ci = (ROOT / ".ci" / "run").read_text().strip().splitlines()[-1]
    readme = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```bash\n(.*?)\n```", readme, re.S)
    assert ci in blocks, (ci, blocks)
