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
        # Checked before any computation, named by their flags:
        (["isochrons", "--xlim", "3", "-3", "--out", "x"], "--xlim must be LO HI with LO < HI"),
        (["isochrons", "--levels", "0", "--out", "x"], "--levels must be >= 1"),
        (["isochrons", "--chunk-size", "0", "--out", "x"], "--chunk-size must be >= 1"),
        (["isochrons", "--phase-tol", "0", "--out", "x"], "--phase-tol must be in (0, 1)"),
        (["cycle", "--param", "mu=abc"], "--param mu must be a number, got 'abc'"),
        (
            ["prc", "--method", "direct", "--amplitude", "-1e-4", "--out", "x"],
            "--amplitude must be > 0",
        ),
        (["prc", "--model", "soft-impact", "--out", "x"], "soft-impact is a forced oscillator"),
        (
            ["isochrons", "--model", "belt-friction", "--param", "mode=smooth", "--out", "x"],
            "the CLI map uses the exact event model",
        ),
        (
            ["prc", "--model", "belt-friction", "--method", "direct", "--out", "x"],
            "use --param mode=event --method adjoint",
        ),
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


def test_out_that_is_a_file_is_a_one_line_error(tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("")
    assert main(["isochrons", "--out", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert "exists and is not a folder" in err and len(err.splitlines()) == 1
    # An OSError deeper down (here: a folder that cannot be created) is one line too.
    assert main(["prc", "--num-points", "8", "--out", str(f / "sub")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "error" in err


def test_json_is_strict():
    from jaxphase.cli._common import dump_json

    text = dump_json({"a": np.array([1.0, np.nan]), "b": float("inf"), "c": np.arange(2)})
    assert json.loads(text, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}")) == {
        "a": [1.0, None],
        "b": None,
        "c": [0, 1],
    }


def test_models_lists_noisy_models(capsys):
    assert main(["models", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["noisy-van-der-pol"]["command"].startswith("jaxphase return-times")
    assert out["belt-friction"]["options"] == {"mode": ["event", "smooth"]}


def test_broken_pipe_is_quiet():
    cmd = f"{sys.executable} -m jaxphase models | head -n 1"
    r = subprocess.run(cmd, shell=True, capture_output=True, text=True, timeout=120)
    assert "Traceback" not in r.stderr, r.stderr


def test_direct_prc_that_fails_everywhere_exits_1(tmp_path, capsys):
    # A kick of 10 state units wipes out the peaks: every phase is NO_EVENT.
    argv = ["prc", "--method", "direct", "--amplitude", "10", "--num-points", "8"]
    assert main([*argv, "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "no phase succeeded" in err and "smaller --amplitude" in err
    data = json.loads((tmp_path / "prc.json").read_text())
    assert data["settings"] == {"num_points": 8, "amplitude": 10.0, "cycles": 3}
    assert data["normalisation_error"] is None  # nothing was checked: null, not 0


def test_belt_friction_prc_and_map_by_the_event_model(tmp_path, capsys):
    out = tmp_path / "prc"
    assert main(["prc", "--model", "belt-friction", "--num-points", "32", "--out", str(out)]) == 0
    data = json.loads((out / "prc.json").read_text())
    assert data["status"] == {"SUCCESS": 32}
    assert abs(data["period"] - 1.6136328202475) < 1e-9
    assert data["normalisation_error"] < 1e-6
    out = tmp_path / "map"
    argv = ["isochrons", "--model", "belt-friction", "--grid", "12", "--no-progress"]
    assert main([*argv, "--xlim", "0", "2", "--ylim", "-2", "2", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"].get("CONVERGED", 0) >= 0.9 * 144
    assert summary["parameters"]["mu"] == 100.0


def test_sweep_writes_figure_and_table(tmp_path, capsys):
    out = tmp_path / "sw"
    argv = ["sweep", "--name", "mu", "--range", "0.5", "2", "--num", "4", "--out", str(out)]
    assert main(argv) == 0
    data = json.loads((out / "sweep.json").read_text())
    assert data["status"] == {"SUCCESS": 4}
    rows = np.loadtxt(out / "sweep.csv", delimiter=",", skiprows=1)
    assert rows.shape == (4, 6)
    assert abs(rows[1, 1] - float(jp_period(1.0))) < 1e-8  # mu = 1 is the second value
    assert (out / "sweep.png").stat().st_size > 1000
    assert main(["sweep", "--name", "nu", "--range", "1", "2", "--out", str(out)]) == 2
    assert "not a numeric parameter" in capsys.readouterr().err
    assert main(["sweep", "--name", "mu", "--range", "0", "2", "--geometric", "--out", "x"]) == 2


def jp_period(mu):
    import jaxphase as jp

    return jp.find_limit_cycle(jp.VanDerPol(mu=mu)).period
