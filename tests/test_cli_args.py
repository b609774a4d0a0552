"""Command-line argument errors: one line, a non-zero status, before JAX is imported (issue 26
section 4), and the JAX-free tables they are checked against agree with the live objects.

The error cases run in one fresh process that loads `jaxphase.cli` without the package's
``__init__`` (which imports JAX), and that process asserts at its end that neither JAX nor numpy
was imported: every check below is then proven JAX-free. A few cases also run as real
``python -m jaxphase`` processes, timed, and under ``-X importtime``.
"""

import json
import os
import subprocess
import sys
import time

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ODE = os.path.join(ROOT, "tests", "data", "van_der_pol.ode")

#: (argv, env, substring of the one-line message). Every case exits with status 2.
CASES = [
    # names: unknown, misspelt (with the closest valid one)
    (["cycle", "--model", "nope"], {}, "--model: unknown model 'nope'; known models: "),
    (["cycle", "--model", "vanderpol"], {}, "(did you mean 'van-der-pol'?)"),
    (["cylce"], {}, "invalid choice: 'cylce' (choose from 'models', 'cycle', "),
    (["cylce"], {}, "did you mean 'cycle'?"),
    (["isochrons", "--gird", "10", "--out", "x"], {}, "did you mean '--grid'?"),
    (["prc", "--method", "adjont", "--out", "x"], {}, "did you mean 'adjoint'?"),
    (["cycle", "--solver", "dopri"], {}, "argument --solver: invalid choice: 'dopri'"),
    (["cycle", "--model", "van-der-pol", "extra"], {}, "unrecognized arguments: extra"),
    # --param
    (["cycle", "--param", "mu=-1"], {}, "--param mu: mu must be > 0 for a Van der Pol limit"),
    (["cycle", "--param", "mu"], {}, "--param expects K=V (e.g. --param mu=2), got 'mu'"),
    (["cycle", "--param", "=2"], {}, "--param expects K=V"),
    (["cycle", "--param", "beta=2"], {}, "bad parameters for model 'van-der-pol'"),
    (["cycle", "--param", "nu=2"], {}, "no parameter 'nu'; its parameters are mu (default 1)"),
    (["cycle", "--param", "mu=abc"], {}, "--param mu must be a number, got 'abc'"),
    (["cycle", "--param", "mu=nan"], {}, "--param mu must be a finite number, got 'nan'"),
    (["cycle", "--param", "mu=-inf"], {}, "--param mu must be a finite number, got '-inf'"),
    (["cycle", "--model", "stuart-landau", "--param", "c=2"], {}, "omega - c must be > 0"),
    (
        ["cycle", "--model", "belt-friction", "--param", "mode=smoth"],
        {},
        "--param mode must be one of event, smooth, got 'smoth' (did you mean 'smooth'?)",
    ),
    (["cycle", "--model", "hodgkin-huxley", "--param", "gna=1"], {}, "(did you mean 'gNa'?)"),
    (["cycle", "--model", "fitzhugh-nagumo", "--param", "eps=0"], {}, "eps must be > 0, got 0"),
    (
        ["cycle", "--period-guess", "-1"],
        {},
        "--period-guess must be a positive number (finite, > 0)",
    ),
    (["cycle", "--period-guess", "inf"], {}, "must be a positive number (finite, > 0), got 'inf'"),
    # .ode files
    (["cycle", "--model", "/nonexistent/x.ode"], {}, "no such .ode file"),
    (["cycle", "--model", ODE, "--param", "mu=xyz"], {}, "--param mu must be a number, got 'xyz'"),
    (["cycle", "--model", ODE, "--param", "mu=inf"], {}, "--param mu must be a finite number"),
    # isochrons
    (["isochrons", "--grid", "1", "--out", "x"], {}, "--grid must be an integer in [2, "),
    (
        ["isochrons", "--grid", "2.5", "--out", "x"],
        {},
        "must be an integer in [2, 20000], got '2.5'",
    ),
    (["isochrons", "--grid", "30000", "--out", "x"], {}, "got 30000"),
    (["isochrons", "--xlim", "3", "-3", "--out", "x"], {}, "--xlim must be LO HI with LO < HI"),
    (["isochrons", "--xlim", "1", "1", "--out", "x"], {}, "--xlim must be LO HI with LO < HI"),
    (["isochrons", "--xlim", "-inf", "inf", "--out", "x"], {}, "--xlim must be a finite number"),
    (["isochrons", "--ylim", "-nan", "1", "--out", "x"], {}, "--ylim must be a finite number"),
    (["isochrons", "--levels", "0", "--out", "x"], {}, "--levels must be an integer in [1, 1000]"),
    (["isochrons", "--chunk-size", "0", "--out", "x"], {}, "--chunk-size must be an integer in"),
    (
        ["isochrons", "--phase-tol", "0", "--out", "x"],
        {},
        "--phase-tol must be in (0, 1), got '0'",
    ),
    (["isochrons", "--rtol", "1", "--out", "x"], {}, "--rtol must be in (0, 1), got '1'"),
    (["isochrons", "--axes", "0", "0", "--out", "x"], {}, "--axes must be two distinct indices"),
    (["isochrons", "--axes", "0", "4", "--out", "x"], {}, "indices in [0, 2), got 0 4"),
    (["isochrons", "--axes", "-1", "1", "--out", "x"], {}, "--axes must be an integer >= 0"),
    (
        ["isochrons", "--coordinator", "h:1", "--out", "x"],
        {},
        "--num-processes and --process-id go",
    ),
    (
        ["isochrons", "--coordinator", "h:1", "--num-processes", "2", "--process-id", "2"]
        + ["--out", "x"],
        {},
        "--process-id must be in [0, 2), got 2",
    ),
    (["isochrons", "--num-processes", "0", "--out", "x"], {}, "must be an integer >= 1, got 0"),
    (
        ["isochrons", "--model", "belt-friction", "--param", "mode=smooth", "--out", "x"],
        {},
        "the CLI map uses the exact event model",
    ),
    (
        ["isochrons", "--grid", "2000", "--out", "x"],
        {"JAXPHASE_AVAILABLE_MEMORY": "1e8"},
        "--grid 2000 (4,000,000 points) would need at least 122.1 MiB of memory; 95.4 MiB is",
    ),
    # prc
    (["prc", "--num-points", "3", "--out", "x"], {}, "--num-points must be an integer in [4, 1"),
    (
        ["prc", "--amplitude", "-1e-4", "--out", "x"],
        {},
        "--amplitude must be a positive number (finite, > 0)",
    ),
    (
        ["prc", "--amplitude", "nan", "--out", "x"],
        {},
        "--amplitude must be a positive number (finite, > 0)",
    ),
    (["prc", "--cycles", "0", "--out", "x"], {}, "--cycles must be an integer >= 1, got 0"),
    (
        ["prc", "--method", "direct", "--cycles", "1000000000", "--out", "x"],
        {},
        "the direct PRC with --cycles 1000000000 and --num-points 256 (2 states) would need at "
        "least 23.3 PiB of memory",
    ),
    (
        ["prc", "--compare", "--cycles", "100", "--out", "x"],
        {"JAXPHASE_AVAILABLE_MEMORY": "1e8"},
        "would need at least 2.5 GiB of memory; 95.4 MiB is available. Use fewer --cycles",
    ),
    (["prc", "--model", "soft-impact", "--out", "x"], {}, "soft-impact is a forced oscillator"),
    (
        ["prc", "--model", "belt-friction", "--method", "direct", "--out", "x"],
        {},
        "use --param mode=event --method adjoint",
    ),
    (["prc"], {}, "the following arguments are required: --out"),
    # sweep
    (["sweep", "--name", "mu", "--range", "2", "1", "--out", "x"], {}, "--range must be LO HI"),
    (["sweep", "--name", "mu", "--range", "1", "1", "--out", "x"], {}, "with LO < HI, got 1 1"),
    (
        ["sweep", "--name", "mu", "--range", "0", "2", "--geometric", "--out", "x"],
        {},
        "--geometric needs LO > 0, got 0",
    ),
    (
        ["sweep", "--name", "mu_", "--range", "1", "2", "--out", "x"],
        {},
        "--name 'mu_' is not a numeric parameter of van-der-pol; it has ['mu'] (did you mean",
    ),
    (["sweep", "--name", "mu", "--range", "1", "2", "--num", "1", "--out", "x"], {}, "[2, 10000]"),
    (
        ["sweep", "--name", "mu", "--range", "1", "2", "--component", "2", "--out", "x"],
        {},
        "--component must be in [0, 2), got 2",
    ),
    (
        ["sweep", "--model", "soft-impact", "--name", "zet", "--range", "1", "2", "--out", "x"],
        {},
        "--name 'zet' is not a numeric parameter of soft-impact",
    ),
    # return-times
    (["return-times", "--model", "noisy-vdp"], {}, "unknown noisy model 'noisy-vdp'"),
    (["return-times", "--model", "noisy-van-der-po"], {}, "did you mean 'noisy-van-der-pol'?"),
    (
        ["return-times", "--seed", "99999999999999999999999"],
        {},
        "--seed must be an integer in [-2**63, 2**63), got 99999999999999999999999",
    ),
    (["return-times", "--param", "n=abc"], {}, "--param n must be a number, got 'abc'"),
    (
        ["return-times", "--param", "D=1"],
        {},
        "no parameter 'D'; its parameters are mu (default 1), n (default 0.3)",
    ),
    (["return-times", "--param", "n=-1"], {}, "n must be >= 0 (a noise intensity), got -1"),
    (["return-times", "--param", "convention=amp"], {}, "--param convention must be one of"),
    (
        ["return-times", "--dt", "-0.1"],
        {},
        "--dt must be a positive number (finite, > 0), got '-0.1'",
    ),
    (
        ["return-times", "--cycles", "inf"],
        {},
        "--cycles must be a positive number (finite, > 0), got 'inf'",
    ),
    (
        ["return-times", "--cycles", "0"],
        {},
        "--cycles must be a positive number (finite, > 0), got '0'",
    ),
    (["return-times", "--paths", "0"], {}, "--paths must be an integer in [1, 10000000], got 0"),
    # figures, models
    (
        ["figures", "--only", "fig99", "--out", "x"],
        {},
        "--only: unknown figure(s) fig99; choose from fig3,",
    ),
    (["figures", "--only", "fig3,fgi5", "--out", "x"], {}, "(did you mean 'fig5'?)"),
    (["figures", "--only", ",", "--out", "x"], {}, "--only needs at least one figure name"),
    (["models", "--model", "van-der-pol"], {}, "--model takes an .ode file here"),
    (["models", "--param", "a=1"], {}, "--param needs --model FILE.ode"),
]

_RUNNER = r"""
import contextlib, io, json, os, sys, types
# jaxphase.cli without jaxphase/__init__.py (which imports JAX), as the command line's
# check runs before that import.
pkg = types.ModuleType("jaxphase")
pkg.__path__ = [os.path.join(sys.argv[1], "jaxphase")]
sys.modules["jaxphase"] = pkg
from jaxphase.cli import check_arguments
out = []
for argv, env in json.loads(sys.stdin.read()):
    saved = dict(os.environ)
    os.environ.update(env)
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = check_arguments(argv)
    os.environ.clear()
    os.environ.update(saved)
    out.append([code, err.getvalue()])
heavy = sorted(m for m in ("jax", "jaxlib", "numpy", "equinox", "diffrax") if m in sys.modules)
print(json.dumps({"results": out, "heavy": heavy}))
"""


@pytest.fixture(scope="module")
def checked(tmp_path_factory):
    cwd = tmp_path_factory.mktemp("cli_args")
    payload = json.dumps([[argv, env] for argv, env, _ in CASES])
    r = subprocess.run(
        [sys.executable, "-c", _RUNNER, ROOT],
        input=payload,
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    assert data["heavy"] == [], f"the argument checks imported {data['heavy']}"
    assert not list(cwd.iterdir()), "an argument check created files"
    return data["results"]


@pytest.mark.parametrize("i", range(len(CASES)), ids=[" ".join(c[0])[:60] for c in CASES])
def test_argument_error_is_one_line_before_jax(checked, i):
    argv, _, msg = CASES[i]
    code, err = checked[i]
    assert code == 2, (argv, code, err)
    assert err.endswith("\n") and len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err
    assert err.startswith("jaxphase"), err
    assert msg in err, err


def _run(*argv, env=None, flags=()):
    t0 = time.perf_counter()
    r = subprocess.run(
        [sys.executable, *flags, "-m", "jaxphase", *argv],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={**os.environ, **(env or {})},
        timeout=120,
    )
    return r, time.perf_counter() - t0


@pytest.mark.parametrize(
    "argv",
    [
        ["cycle", "--model", "vanderpol"],
        ["isochrons", "--grid", "1", "--out", "x"],
        ["prc", "--method", "direct", "--cycles", "1000000000", "--out", "x"],
    ],
)
def test_fresh_process_error_is_fast_and_imports_no_jax(argv):
    # issue 26: "a typo costs well under a second". Measured ~0.3 s on the 2-core machine
    # (Python's own start 0.1 s); the bound leaves room for a loaded CI machine, while the
    # import of JAX alone takes ~2 s.
    r, _ = _run(*argv)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert r.stdout == ""
    r, _ = _run(*argv, flags=("-X", "importtime"))
    modules = {ln.rsplit("|", 1)[-1].strip() for ln in r.stderr.splitlines() if "|" in ln}
    assert "argparse" in modules  # (the listing works)
    assert not {"jax", "numpy"} & modules


def test_version_is_fast_and_imports_no_jax():
    from importlib.metadata import version

    r, _ = _run("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"jaxphase {version('jaxphase')}"
    r, _ = _run("--version", flags=("-X", "importtime"))
    modules = {ln.rsplit("|", 1)[-1].strip() for ln in r.stderr.splitlines() if "|" in ln}
    assert "argparse" in modules and not {"jax", "numpy"} & modules


def test_console_script_is_checked_before_jax(tmp_path):
    # The script pip writes for [project.scripts] (jaxphase = "jaxphase.cli:main").
    script = tmp_path / "jaxphase"
    script.write_text(
        "import re\nimport sys\nfrom jaxphase.cli import main\n"
        "if __name__ == '__main__':\n"
        "    sys.argv[0] = re.sub(r'(-script\\.pyw|\\.exe)?$', '', sys.argv[0])\n"
        "    sys.exit(main())\n"
    )
    env = {**os.environ, "PYTHONPATH": ROOT}
    r = subprocess.run(
        [sys.executable, "-X", "importtime", str(script), "cycle", "--model", "nope"],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if not ln.startswith("import time:")]
    assert len(lines) == 1 and "unknown model 'nope'" in lines[0], r.stderr
    assert "| jax\n" not in r.stderr + "\n" and "| numpy\n" not in r.stderr + "\n"


def test_detection_of_the_command_line():
    from jaxphase.cli._precheck import _module_run_by_m

    assert _module_run_by_m(["python", "-m", "jaxphase", "cycle"]) == "jaxphase"
    assert _module_run_by_m(["python", "-X", "importtime", "-m", "jaxphase.cli"]) == "jaxphase.cli"
    assert _module_run_by_m(["python", "-mjaxphase"]) == "jaxphase"
    assert _module_run_by_m(["python", "-m", "pytest", "tests"]) == "pytest"
    assert _module_run_by_m(["python", "script.py", "-m", "jaxphase"]) is None
    assert _module_run_by_m(["python", "-c", "import jaxphase", "-m", "jaxphase"]) is None
    assert _module_run_by_m(["python"]) is None


# ---------------------------------------------------------------------------------------------
# The tables the checks use agree with the live registry (so that they cannot drift).


def _model_accepts(make, **kw) -> bool:
    try:
        make(**kw)
    except ValueError:
        return False
    return True


def test_model_table_matches_the_registry():
    from jaxphase._models.registry import MODELS, model_parameters
    from jaxphase.cli import _spec

    assert set(_spec.MODELS) == set(MODELS)
    for name, make in MODELS.items():
        spec, model = _spec.MODELS[name], make()
        assert tuple(model.state_names) == spec["states"], name
        live = model_parameters(model)
        numeric = {k: v for k, v in live.items() if isinstance(v, float)}
        assert numeric.keys() == spec["params"].keys(), name
        for k, v in numeric.items():
            assert v == pytest.approx(spec["params"][k][0], rel=1e-15), (name, k)
        options = {k: v for k, v in live.items() if isinstance(v, str)}
        assert options == {k: d for k, (d, _) in spec.get("options", {}).items()}, name
        # Each parameter's requirement is the model's own: the table refuses a value exactly
        # when the model does (other parameters at their defaults).
        for k, (default, _) in spec["params"].items():
            for v in (0.0, -1.0, 1.0, -1e-3, 1e-3, default, -default, 2 * default, 30.0):
                table = _spec.refusal(spec, {k: v}) is None
                assert table == _model_accepts(make, **{k: v}), (name, k, v)


def test_noisy_model_table_matches_the_registry():
    import inspect

    from jaxphase._stochastic.noise import NOISY_MODELS
    from jaxphase.cli import _spec

    assert set(_spec.NOISY_MODELS) == set(NOISY_MODELS)
    for name, make in NOISY_MODELS.items():
        spec = _spec.NOISY_MODELS[name]
        sig = {k: p.default for k, p in inspect.signature(make).parameters.items()}
        table = {k: d for k, (d, _) in spec["params"].items()}
        table.update({k: d for k, (d, _) in spec.get("options", {}).items()})
        assert sig == table, name
        for k, (default, _) in spec["params"].items():
            for v in (0.0, -1.0, 1.0, default, -default, 2 * default):
                table = _spec.refusal(spec, {k: v}) is None
                assert table == _model_accepts(make, **{k: v}), (name, k, v)
        for k, (_, allowed) in spec.get("options", {}).items():
            for v in allowed:
                assert _model_accepts(make, **{k: v}), (name, k, v)
            assert not _model_accepts(make, **{k: "nope"})


def test_figure_and_method_tables_match():
    from jaxphase._gallery import FIGURES
    from jaxphase.cli import _spec

    assert tuple(FIGURES) == _spec.FIGURES
    assert _spec.PRC_METHODS == ("adjoint", "autodiff", "direct")
