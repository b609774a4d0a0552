import json
import subprocess
import sys

import numpy as np
import pytest

from jaxphase.cli import main


def test_models_lists_builtins(capsys):
    assert main(["models", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["van-der-pol"]["parameters"] == {"mu": 1.0}
    assert "stuart-landau" in out and "fitzhugh-nagumo" in out


def test_cycle_json(capsys):
    assert main(["cycle", "--model", "van-der-pol", "--param", "mu=1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert abs(out["period"] - 6.66328685932313) < 1e-9
    assert abs(out["omega"] - 2 * np.pi / 6.66328685932313) < 1e-9
    assert abs(out["floquet_multipliers"][1] - 8.597e-4) < 1e-6


@pytest.mark.parametrize(
    "argv, msg",
    [
        (["cycle", "--model", "nope"], "unknown model 'nope'"),
        (["cycle", "--param", "mu=-1"], "mu must be > 0"),
        (["cycle", "--param", "mu"], "--param expects K=V"),
        (["cycle", "--param", "beta=2"], "bad parameters for model 'van-der-pol'"),
        (["isochrons", "--grid", "1", "--out", "x"], "--grid must be in"),
    ],
)
def test_bad_arguments_give_one_line_errors(argv, msg, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert msg in err and len(err.splitlines()) == 1


def test_isochrons_end_to_end(tmp_path):
    # A real subprocess, as a user runs it.
    out = tmp_path / "out"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "jaxphase.cli",
            "isochrons",
            "--model",
            "van-der-pol",
            "--grid",
            "24",
            "--xlim",
            "-3",
            "3",
            "--ylim",
            "-3",
            "3",
            "--out",
            str(out),
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    for f in ("isochrons.png", "phase_surface.png", "phase_map.npz", "summary.json"):
        assert (out / f).stat().st_size > 1000 or f == "summary.json"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == {"CONVERGED": 576}
    with np.load(out / "phase_map.npz") as d:
        assert d["phase"].shape == (24, 24) and np.all(np.isfinite(d["phase"]))


def test_help_for_every_subcommand(capsys):
    from jaxphase.cli import build_parser

    parser = build_parser()
    names = parser._subparsers._group_actions[0].choices
    for name in names:
        with pytest.raises(SystemExit) as e:
            main([name, "--help"])
        assert e.value.code == 0
    assert {"models", "cycle", "isochrons"} <= set(names)
