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
        # (tests/test_cli_args.py checks every argument error before JAX in a fresh process;
        # these run through main() in this process, as a program embedding the CLI would.)
        (["cycle", "--model", "nope"], "unknown model 'nope'"),
        (["cycle", "--param", "mu=-1"], "mu must be > 0"),
        (["isochrons", "--grid", "1", "--out", "x"], "--grid must be an integer in [2, 20000]"),
        (["prc", "--model", "soft-impact", "--out", "x"], "soft-impact is a forced oscillator"),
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
        assert main([name, "--help"]) == 0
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


def test_models_table_is_plain_aligned_text(capsys):
    # issue 16: a plain-text table (no LaTeX/RST), columns aligned, units where declared.
    assert main(["models"]) == 0
    out = capsys.readouterr().out
    for markup in ("$", "``", "\\", ":math:"):
        assert markup not in out, markup
    lines = out.splitlines()
    heads = [ln for ln in lines if ln.startswith("model ")]
    assert len(heads) == 2 and heads[0] == heads[1]
    col = heads[0].index("python")
    rows = [ln for ln in lines if ln[:1].isalpha() and " jp." in ln]
    assert len(rows) >= 10
    assert all(ln.index(" jp.") + 1 == col for ln in rows), rows
    row = next(ln for ln in rows if ln.startswith("hodgkin-huxley "))
    assert "V [mV], m, h, n" in row
    i = lines.index(row)
    params = " ".join(lines[i + 1 : i + 3])
    assert "I=10 µA/cm²" in params and "gNa=120 mS/cm²" in params
    assert "jp.noisy_stuart_landau" in out and "WhiteNoise" not in out
    assert "jp.MorrisLecar.type_I" in out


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
    assert "max_abs_difference_to" not in data  # only with --compare (issue 16)


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_belt_friction_prc_and_map_by_the_event_model(tmp_path, capsys):
    out = tmp_path / "prc"
    assert main(["prc", "--model", "belt-friction", "--num-points", "32", "--out", str(out)]) == 0
    data = json.loads((out / "prc.json").read_text())
    assert data["status"] == {"SUCCESS": 32}
    assert abs(data["period"] - 1.6136328202475) < 1e-9
    assert data["normalisation_error"] < 1e-6
    out = tmp_path / "map"
    argv = ["isochrons", "--model", "belt-friction", "--grid", "12", "--no-progress"]
    argv += ["--resume", "--chunk-size", "72"]  # issue 12: event-mode maps resume too
    argv += ["--xlim", "0", "2", "--ylim", "-2", "2", "--out", str(out)]
    assert main(argv) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"].get("CONVERGED", 0) >= 0.9 * 144
    assert summary["parameters"]["mu"] == 100.0
    chunks = sorted((out / "chunks").glob("chunk_*.npz"))
    assert len(chunks) == 2 and (out / "chunks" / "cycle.npz").exists()
    with np.load(out / "phase_map.npz") as d:
        ref = {k: d[k] for k in ("phase", "status")}
    chunks[1].unlink()  # as if killed during the second chunk
    assert main(argv) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["resume"]["chunks_loaded"] == 1
    assert summary["resume"]["chunks_computed"] == 1
    with np.load(out / "phase_map.npz") as d:  # each trajectory on its own: bit for bit
        np.testing.assert_array_equal(d["status"], ref["status"])
        np.testing.assert_array_equal(d["phase"], ref["phase"])


@pytest.mark.slow  # (default-suite time: run with -m slow)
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


def test_bad_out_is_refused_before_any_computation(tmp_path, capsys, monkeypatch):
    import jaxphase as jp

    def no(*a, **k):
        raise AssertionError("computed before checking --out")

    monkeypatch.setattr(jp, "find_limit_cycle", no)
    f = tmp_path / "afile"
    f.write_text("")
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "summary.json").mkdir()  # a folder where an output file goes
    for argv in (
        ["isochrons", "--out", str(f / "sub")],
        ["prc", "--out", str(f)],
        ["sweep", "--name", "mu", "--range", "1", "2", "--out", str(f)],
        ["figures", "--only", "fig3", "--out", str(f / "sub")],
        ["isochrons", "--out", str(tmp_path / "o")],
    ):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert "--out" in err and len(err.splitlines()) == 1, (argv, err)
    assert not (f.parent / "x").exists()


def test_resume_with_nothing_left_keeps_cycle_and_timing(tmp_path, capsys, monkeypatch):
    import jaxphase as jp

    out = tmp_path / "r"
    argv = ["isochrons", "--grid", "10", "--chunk-size", "40", "--resume", "--no-progress"]
    argv += ["--xlim", "-3", "3", "--ylim", "-3", "3", "--single-device", "--out", str(out)]
    assert main(argv) == 0
    first = json.loads((out / "summary.json").read_text())
    assert first["chunk_size"] == 40 and "resume" not in first
    with np.load(out / "phase_map.npz") as d:
        phase = d["phase"]

    def no(*a, **k):
        raise AssertionError("the cycle was recomputed on a resume")

    monkeypatch.setattr(jp, "find_limit_cycle", no)
    assert main(argv) == 0
    again = json.loads((out / "summary.json").read_text())
    assert again["seconds_including_compilation"] == first["seconds_including_compilation"]
    assert again["resume"]["chunks_loaded"] == 3 and again["resume"]["chunks_computed"] == 0
    with np.load(out / "phase_map.npz") as d:
        np.testing.assert_array_equal(d["phase"], phase)
    # A changed chunk size is refused, naming the size to resume with.
    assert main([*argv, "--chunk-size", "30"]) == 2
    assert "in chunks of 40 points, not 30" in capsys.readouterr().err


@pytest.mark.slow  # ~20 s (an SDE ensemble compiles)
def test_return_times_counts_oscillator_periods(capsys):
    # Van der Pol (mu = 1) has period 6.663, not period_hint = 2 pi: with the noise nearly off
    # (n = 1e-6), 40 cycles per path give 40 returns to Sigma1 (x = 0, once per cycle) up to
    # the first one's position, not 40 * 2 pi / 6.663 = 37.7 (as before issue 12).
    argv = ["return-times", "--cycles", "40", "--paths", "2", "--param", "n=1e-6", "--json"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert abs(out["period"] - 6.66328685932313) < 1e-8
    assert out["run_time_per_path"] == 40 * out["period"]
    n = next(iter(out["sections"].values()))["num_returns"]
    assert 2 * 39 <= n <= 2 * 40, n


@pytest.mark.parametrize("seed", [0, 5, -1, 2**32 + 7, -(2**63), 2**63 - 1])
def test_seed_key_is_jax_random_key(seed):
    # The CLI builds its key without running a jax program; it must be jax's own key.
    import jax

    from jaxphase.cli._common import seed_key

    a = jax.random.key_data(seed_key(seed))
    b = jax.random.key_data(jax.random.key(seed, impl="threefry2x32"))
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


# ---------------------------------------------------------------------------------------------
# Runtime failures: one line on stderr, a non-zero status, the traceback only with --debug.


def test_bad_ode_file_is_one_line(tmp_path, capsys):
    f = tmp_path / "bad.ode"
    f.write_text("x'=y\ny'=-x+(\ndone\n")
    assert main(["cycle", "--model", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"{f}:2" in err, err
    f.write_text("par a=1\nx'=y\ny'=-a*x\ndone\n")
    assert main(["cycle", "--model", str(f), "--param", "b=2"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "has no parameter 'b'; parameters: ['a']" in err, err


def _raise_runtime_check(*a, **k):
    # A real failed runtime check (eqx.error_if in a compiled program), as the library raises.
    import equinox as eqx
    import jax.numpy as jnp

    return eqx.filter_jit(lambda x: eqx.error_if(x, x > 0, "the shooting left the domain"))(
        jnp.ones(())
    )


@pytest.mark.parametrize(
    "fail, code, msg",
    [
        (_raise_runtime_check, 1, "jaxphase cycle: error: the shooting left the domain"),
        (lambda *a, **k: 1 / 0, 1, "internal error: ZeroDivisionError: division by zero (run "),
        (lambda *a, **k: (_ for _ in ()).throw(MemoryError()), 1, "error: out of memory"),
        (lambda *a, **k: (_ for _ in ()).throw(ValueError("bad\nvalue")), 2, "error: bad"),
    ],
)
def test_runtime_failures_are_one_line(monkeypatch, capsys, fail, code, msg):
    import jaxphase as jp

    monkeypatch.setattr(jp, "find_limit_cycle", fail)
    assert main(["cycle"]) == code
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and msg in err, err
    assert "Traceback" not in err


def test_debug_shows_the_traceback(monkeypatch):
    import jaxphase as jp

    monkeypatch.setattr(jp, "find_limit_cycle", lambda *a, **k: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        main(["cycle", "--debug"])
    with pytest.raises(ZeroDivisionError):
        main(["--debug", "cycle"])


def test_status_lines_only_on_a_terminal(monkeypatch, capsys):
    # issue 27: what the command is doing, on stderr, when stderr is a terminal; nothing
    # when it is not (pipes, logs), nor with --no-progress.
    from jaxphase.cli import _args

    argv = ["cycle", "--model", "stuart-landau", "--json"]
    assert main(argv) == 0
    assert capsys.readouterr().err == ""
    monkeypatch.setattr(_args, "stderr_is_terminal", lambda: True)
    monkeypatch.setattr("jaxphase.cli._progress.stderr_is_terminal", lambda: True)
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert err.startswith("jaxphase cycle: finding the limit cycle of stuart-landau (the first")
    assert len(err.splitlines()) == 1
    assert main([*argv, "--no-progress"]) == 0
    assert capsys.readouterr().err == ""


def test_the_command_ends_without_teardown_but_after_its_exit_handlers():
    """`jaxphase.cli.entry` (the ``jaxphase`` command and ``python -m jaxphase``) leaves with
    ``os._exit``: its exit status is main's, what it printed to a pipe arrives whole, and the
    exit handlers (a background compilation joined, logs flushed) have run first."""
    code = (
        "import atexit, sys; atexit.register(lambda: print('handler ran')); "
        "sys.argv = ['jaxphase'] + sys.argv[1:]; from jaxphase.cli import entry; entry()"
    )
    ok = subprocess.run(
        [sys.executable, "-c", code, "models"], capture_output=True, text=True, timeout=120
    )
    assert ok.returncode == 0, ok.stderr
    assert "van-der-pol" in ok.stdout and ok.stdout.rstrip().endswith("handler ran")
    bad = subprocess.run(
        [sys.executable, "-m", "jaxphase", "cycle", "--model", "no-such-model"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and "no-such-model" in bad.stderr
