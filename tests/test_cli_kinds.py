"""The command line on every kind of model `jp.load_ode` returns: maps, noisy files (their
deterministic part, and return-times on the noisy model), one-variable files on the line
(refused) and on a circle (``@ fold``, a reset model), DAEs (smooth).

The default tests are the cheap ones (a map's cycle, the refusals, which stop before anything
compiles); the cycles and PRCs of the noisy, circle and DAE files compile a shooting program
each and are ``slow``. Every number is checked against a closed form.
"""

import csv
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from jaxphase.cli import main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

R = 3.2  # the logistic map's parameter: a stable 2-cycle (3 < r < 1 + sqrt(6))
FILES = {
    "logistic.ode": f"# the logistic map\npar r={R}\nx(t+1)=r*x*(1-x)\ninit x=0.3\ndone\n",
    # Stuart-Landau (omega = 1, no shear) with isotropic additive noise: the deterministic
    # part's cycle is the unit circle, period 2 pi, PRC (-sin, cos); with isotropic noise the
    # phase is 2 pi-periodic drift 1 plus a martingale, so the mean return time is 2 pi.
    "hopf_noise.ode": (
        "wiener w1,w2\npar sig=0.05\n"
        "x'=x-y-x*(x^2+y^2)+sig*w1\ny'=x+y-y*(x^2+y^2)+sig*w2\n"
        "init x=1,y=0\n@ total=6.3\ndone\n"
    ),
    "line.ode": "x'=1-x\ninit x=0\ndone\n",
    # A theta neuron above threshold on the circle [0, 2 pi): period 2 pi / sqrt(w^2 - 1).
    "circle.ode": "par w=1.5\nth'=w-cos(th)\ninit th=0\n@ fold=th\ndone\n",
    # Stuart-Landau again, written as a semi-explicit DAE: u = x^2 + z^2 is algebraic.
    # An adaptive integrate-and-fire neuron (a 2-D reset model): v -> 0, w -> w + b at v = 1.
    "aif.ode": (
        "par I=2,a=0.1,b=0.2\nv'=I-v-w\nw'=-a*w\nglobal 1 {v-1} {v=0;w=w+b}\ninit v=0,w=0.5\ndone\n"
    ),
    # A leaky integrate-and-fire neuron (a 1-D reset model): tau v' = -v + I, v -> 0 at v = 1.
    "lif.ode": "par I=1.5, tau=2\nv'=(-v+I)/tau\nglobal 1 v-1 {v=0}\ninit v=0\ndone\n",
    "dae.ode": ("x'=x-z-x*u\nz'=x+z-z*u\n0=u-x^2-z^2\nsolv u=1\ninit x=1,z=0\n@ total=6.3\ndone\n"),
}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("kinds")
    for name, text in FILES.items():
        (d / name).write_text(text)
    return {name: str(d / name) for name in FILES}


def _one_line_error(capsys, *needles):
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for n in needles:
        assert n in err, err
    assert "Traceback" not in err
    return err


def _no_computation(monkeypatch):
    """Refusals come before any cycle is computed: make the computing verbs fail loudly."""
    import jaxphase as jp

    def no(*a, **k):
        raise AssertionError("computed before refusing")

    for verb in ("phase_response", "isochron_map", "cycle_sweep", "return_times"):
        monkeypatch.setattr(jp, verb, no)


# -- maps ---------------------------------------------------------------------------------------


def test_map_cycle_prints_the_map_cycle(files, capsys):
    # The 2-cycle of x -> r x (1 - x): x = (r + 1 +- sqrt((r - 3)(r + 1))) / (2 r), multiplier
    # f'(x1) f'(x2) = 4 + 2 r - r^2 (closed forms; Newton converges to rounding, 1e-12).
    assert main(["cycle", "--model", files["logistic.ode"], "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["kind"] == "map" and out["k"] == 2 and out["status"] == "SUCCESS"
    s = np.sqrt((R - 3) * (R + 1))
    expected = sorted([(R + 1 - s) / (2 * R), (R + 1 + s) / (2 * R)])
    np.testing.assert_allclose(sorted(p[0] for p in out["points"]), expected, rtol=0, atol=1e-12)
    assert len(out["multipliers"]) == 1
    np.testing.assert_allclose(out["multipliers"][0], 4 + 2 * R - R**2, rtol=0, atol=1e-12)
    assert "omega" not in out and "floquet_multipliers" not in out
    assert out["closure_error"] < 1e-9


def test_map_cycle_text_and_status_line(files, capsys, monkeypatch):
    # issue 27: on a terminal the command says what it computes (and that a first run
    # compiles) before the first compilation.
    monkeypatch.setattr("jaxphase.cli._progress.stderr_is_terminal", lambda: True)
    assert main(["cycle", "--model", files["logistic.ode"]]) == 0
    cap = capsys.readouterr()
    assert cap.err.startswith(
        "jaxphase cycle: finding the cycle of the map logistic.ode (the first"
    )
    lines = {ln.split()[0]: ln.split(None, 1)[1] for ln in cap.out.splitlines()}
    assert lines["k"] == "2" and lines["status"] == "SUCCESS" and lines["kind"] == "map"


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["prc", "--out", "{tmp}/p"], "it has no phase response curve"),
        (["isochrons", "--out", "{tmp}/i"], "it has no asymptotic phase, so no isochrons"),
    ],
)
def test_map_is_refused_by_phase_commands(files, tmp_path, capsys, monkeypatch, argv, needle):
    _no_computation(monkeypatch)
    import jaxphase as jp

    monkeypatch.setattr(jp, "find_limit_cycle", lambda *a, **k: pytest.fail("computed"))
    argv = [a.format(tmp=tmp_path) for a in argv]
    assert main([argv[0], "--model", files["logistic.ode"], *argv[1:]]) == 2
    _one_line_error(capsys, "logistic.ode is a map (kind 'map'", needle, "jaxphase cycle --model")


# -- one variable -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv",
    [
        ["cycle"],
        ["prc", "--out", "{tmp}/p"],
        ["isochrons", "--out", "{tmp}/i"],
        ["sweep", "--name", "x", "--range", "0", "1", "--out", "{tmp}/s"],
    ],
)
def test_line_file_is_refused_by_the_verbs(files, tmp_path, capsys, monkeypatch, argv):
    _no_computation(monkeypatch)
    argv = [a.format(tmp=tmp_path) for a in argv]
    assert main([argv[0], "--model", files["line.ode"], *argv[1:]]) == 2
    _one_line_error(capsys, "line.ode: one state variable (x)", "no periodic orbit")


def test_circle_file_isochrons_are_refused(files, tmp_path, capsys, monkeypatch):
    _no_computation(monkeypatch)
    assert main(["isochrons", "--model", files["circle.ode"], "--out", str(tmp_path / "i")]) == 2
    _one_line_error(capsys, "circle.ode has one state variable (th)", "'jaxphase prc' work")


# -- sweeps of every kind the library sweeps ----------------------------------------------------


def _sweep_csv(folder):
    with open(os.path.join(folder, "sweep.csv")) as f:
        rows = list(csv.reader(f))
    return rows[0], np.array(rows[1:], dtype=float)


def test_reset_file_sweep_against_the_closed_form(files, tmp_path, capsys):
    # A LIF neuron (.ode, global): T = tau ln(I / (I - 1)) for I > 1; I = 0.8 never fires
    # (NO_OSCILLATION: a NaN row, a warning, exit 0). One state: the trivial multiplier only,
    # so no slowest multiplier (NaN, not the trivial 1 or an IndexError). Z(t) = omega tau
    # e^{t/tau} / I is smallest just after the reset (sample 0): omega tau / I. 1e-9 relative
    # (the reset kernel's event location at the sweep's rtol 1e-10), 1e-6 for Z (the adjoint).
    out = tmp_path / "s"
    argv = ["sweep", "--model", files["lif.ode"], "--name", "I", "--range", "0.8", "2"]
    assert main([*argv, "--num", "4", "--out", str(out)]) == 0
    cap = capsys.readouterr()
    assert "1 of 4 values failed" in cap.err
    head, a = _sweep_csv(out)
    assert head == ["I", "period", "slowest_multiplier_modulus", "Z0_max", "Z0_min", "status"]
    drive, tau = a[:, 0], 2.0
    np.testing.assert_allclose(drive, [0.8, 1.2, 1.6, 2.0], rtol=1e-15)
    assert a[0, 5] != 0 and np.all(np.isnan(a[0, 1:5]))
    good = a[1:]
    T = tau * np.log(good[:, 0] / (good[:, 0] - 1))
    np.testing.assert_allclose(good[:, 1], T, rtol=1e-9)
    assert np.all(np.isnan(good[:, 2])) and np.all(good[:, 5] == 0)
    np.testing.assert_allclose(good[:, 4], 2 * np.pi / T * tau / good[:, 0], rtol=1e-6)
    data = json.loads((out / "sweep.json").read_text())
    assert data["kind"] == "reset"
    assert data["status"] == {"SUCCESS": 3, "NO_OSCILLATION": 1}
    assert (out / "sweep.png").stat().st_size > 1000


def _texts(ax):
    return " ".join(t.get_text() for t in ax.texts)


def test_sweep_plot_says_what_each_kind_lacks(files):
    # The plot's panels per kind: a one-state reset model has no non-trivial multiplier (the
    # panel says so; it used to take [:, -2] of one multiplier), a map's multiplier is its
    # largest (no trivial one) and it has no iPRC. (The same kernels as the CLI tests above.)
    import matplotlib.pyplot as plt

    import jaxphase as jp
    from jaxphase import plot

    sw = jp.cycle_sweep(jp.load_ode(files["lif.ode"]), "I", [1.2, 2.0])
    fig = plot.cycle_sweep_plot(sw)
    assert "no non-trivial multiplier: one state" in _texts(fig.axes[1])
    assert len(fig.axes[2].lines) == 2 and not fig.axes[1].lines
    plt.close(fig)
    r = np.array([3.1, 3.3])
    sw = jp.cycle_sweep(jp.load_ode(files["logistic.ode"]), "r", r)
    np.testing.assert_allclose(sw.slowest_multiplier(), np.abs(4 + 2 * r - r**2), atol=1e-12)
    fig = plot.cycle_sweep_plot(sw)
    np.testing.assert_allclose(fig.axes[1].lines[0].get_ydata(), np.abs(4 + 2 * r - r**2))
    assert "a map has no asymptotic phase" in _texts(fig.axes[2])
    assert fig.axes[0].get_ylabel() == "period [iterates]"
    plt.close(fig)


def test_map_file_sweep_against_the_closed_form(files, tmp_path):
    # The logistic map's 2-cycle for 3 < r < 1 + sqrt(6): period 2 iterates, multiplier
    # f'(x1) f'(x2) = 4 + 2 r - r^2 (no trivial multiplier: the largest modulus is the one).
    out = tmp_path / "s"
    argv = ["sweep", "--model", files["logistic.ode"], "--name", "r", "--range", "3.1", "3.4"]
    assert main([*argv, "--num", "4", "--out", str(out)]) == 0
    _, a = _sweep_csv(out)
    r = a[:, 0]
    assert np.all(a[:, 5] == 0) and np.all(a[:, 1] == 2)
    np.testing.assert_allclose(a[:, 2], np.abs(4 + 2 * r - r**2), rtol=0, atol=1e-12)
    assert np.all(np.isnan(a[:, 3:5]))  # a map has no iPRC
    data = json.loads((out / "sweep.json").read_text())
    assert data["kind"] == "map" and data["units"].startswith("period in iterates")


# -- noise --------------------------------------------------------------------------------------


def test_noisy_file_runs_on_its_deterministic_part(files, tmp_path, capsys, monkeypatch):
    # Which model reaches the verb, and the note that says so (the cycle itself: slow test).
    import jaxphase as jp
    from jaxphase._ode.model import ODEFileOscillator

    seen = []

    def record(model, *a, **k):
        seen.append(model)
        raise ValueError("stop here")

    monkeypatch.setattr(jp, "find_limit_cycle", record)
    monkeypatch.setattr(jp, "cycle_sweep", record)
    for argv in (
        ["cycle"],
        ["prc", "--out", str(tmp_path / "p")],
        ["isochrons", "--out", str(tmp_path / "i")],
        ["sweep", "--name", "sig", "--range", "0", "1", "--out", str(tmp_path / "s")],
    ):
        assert main([argv[0], "--model", files["hopf_noise.ode"], *argv[1:]]) == 2
        err = capsys.readouterr().err.splitlines()
        what = {"cycle": "the cycle", "prc": "the PRC", "isochrons": "the isochrons"}
        assert err[0] == (
            f"jaxphase {argv[0]}: note: hopf_noise.ode has wiener noise: "
            f"{what.get(argv[0], 'the cycles')} of its deterministic part (noise off)"
        )
        assert err[1:] == [f"jaxphase {argv[0]}: error: stop here"]
    assert len(seen) == 4
    assert all(type(m) is ODEFileOscillator and m.n == 2 for m in seen)


def test_return_times_refuses_a_file_without_noise(files, capsys, monkeypatch):
    _no_computation(monkeypatch)
    assert main(["return-times", "--model", files["logistic.ode"]]) == 2
    _one_line_error(capsys, "logistic.ode has no wiener noise (kind 'map')", "noisy-van-der-pol")


def test_models_names_the_kind(files, capsys):
    kinds = {
        "logistic.ode": "map",
        "hopf_noise.ode": "noisy (deterministic part: smooth)",
        "line.ode": "smooth",
        "circle.ode": "reset",
        "aif.ode": "reset",
        "dae.ode": "smooth",
    }
    for name, kind in kinds.items():
        assert main(["models", "--model", files[name], "--json"]) == 0
        out = json.loads(capsys.readouterr().out)
        assert out["kind"] == kind, name
    assert main(["models", "--model", files["hopf_noise.ode"], "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["wiener"] == ["w1", "w2"]


_PRECHECK = r"""
import contextlib, io, os, sys, types
pkg = types.ModuleType("jaxphase")
pkg.__path__ = [os.path.join(sys.argv[1], "jaxphase")]
sys.modules["jaxphase"] = pkg
from jaxphase.cli import check_arguments
err = io.StringIO()
with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
    bad = check_arguments(["return-times", "--model", sys.argv[2] + ".missing.ode"])
    good = check_arguments(["return-times", "--model", sys.argv[2], "--param", "sig=0.1"])
heavy = [m for m in ("jax", "jaxlib", "numpy") if m in sys.modules]
print(bad, good, heavy, err.getvalue().strip())
"""


def test_return_times_takes_ode_files_in_the_precheck_without_jax(files):
    # The pre-check (before JAX starts) accepts an .ode file for return-times and checks it as
    # the other commands do; whether it has noise is known once it is read.
    r = subprocess.run(
        [sys.executable, "-c", _PRECHECK, ROOT, files["hopf_noise.ode"]],
        capture_output=True,
        text=True,
        timeout=60,
    )
    bad, good, rest = r.stdout.split(" ", 2)
    assert (bad, good) == ("2", "None"), r.stdout + r.stderr
    assert rest.startswith("[] ") and "no such .ode file" in rest, rest


# -- the slow ones: a shooting program each ------------------------------------------------------


def _prc_csv(folder):
    with open(os.path.join(folder, "prc.csv")) as f:
        rows = list(csv.reader(f))
    return rows[0], np.array(rows[1:], dtype=float)


@pytest.mark.slow
def test_noisy_file_cycle_and_prc(files, tmp_path, capsys):
    # Stuart-Landau, omega = 1, c = 0 (tests/README.md): T = 2 pi, Z = (-sin, cos) at phase phi.
    path = files["hopf_noise.ode"]
    assert main(["cycle", "--model", path, "--json"]) == 0
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    assert "wiener noise: the cycle of its deterministic part (noise off)" in cap.err
    assert out["noise"].startswith("off") and out["status"] == "SUCCESS"
    assert abs(out["period"] - 2 * np.pi) < 1e-9
    assert abs(out["floquet_multipliers"][1] - np.exp(-4 * np.pi)) < 1e-8
    assert main(["prc", "--model", path, "--num-points", "32", "--out", str(tmp_path)]) == 0
    head, a = _prc_csv(tmp_path)
    assert head == ["theta_rad", "Z_x", "Z_y", "status"]
    assert np.all(a[:, 3] == 0)
    np.testing.assert_allclose(a[:, 1], -np.sin(a[:, 0]), atol=1e-6)
    np.testing.assert_allclose(a[:, 2], np.cos(a[:, 0]), atol=1e-6)
    with open(tmp_path / "prc.json") as f:
        assert json.load(f)["noise"].startswith("off")


@pytest.mark.slow
def test_noisy_file_return_times(files, capsys):
    # Isotropic noise on a shear-free cycle: the unwrapped phase is t plus a martingale, so the
    # mean time between first passages through the phase-zero section is 2 pi exactly; the
    # tolerance is 4 standard errors.
    argv = ["return-times", "--model", files["hopf_noise.ode"], "--cycles", "100", "--paths", "8"]
    assert main([*argv, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    (s,) = out["sections"].values()
    assert s["status"] == "OK" and s["num_returns"] > 700
    assert abs(s["mean"] - 2 * np.pi) < 4 * s["stderr"], s
    assert abs(out["period"] - 2 * np.pi) < 1e-9


@pytest.mark.slow
def test_circle_file_sweep(files, tmp_path):
    # th' = w - cos th on [0, 2 pi) (@ fold, a reset model with one state): T = 2 pi /
    # sqrt(w^2 - 1); no non-trivial multiplier.
    out = tmp_path / "s"
    argv = ["sweep", "--model", files["circle.ode"], "--name", "w", "--range", "1.2", "1.5"]
    assert main([*argv, "--num", "3", "--out", str(out)]) == 0
    _, a = _sweep_csv(out)
    assert np.all(a[:, 5] == 0) and np.all(np.isnan(a[:, 2]))
    np.testing.assert_allclose(a[:, 1], 2 * np.pi / np.sqrt(a[:, 0] ** 2 - 1), rtol=1e-9)


@pytest.mark.slow
def test_belt_sweep(tmp_path):
    # The belt in event mode (HybridStatus, success printed OK): each value's period is
    # find_limit_cycle's at the sweep's settings; the non-trivial multiplier is 0 (the stick
    # set), reported below the round-off floor.
    import jaxphase as jp

    out = tmp_path / "s"
    argv = ["sweep", "--model", "belt-friction", "--name", "v", "--range", "0.08", "0.12"]
    assert main([*argv, "--num", "3", "--out", str(out)]) == 0
    _, a = _sweep_csv(out)
    assert np.all(a[:, 5] == 0) and np.all(a[:, 2] < 1e-13)
    alone = jp.find_limit_cycle(jp.BeltFriction(v=0.1))
    assert abs(a[1, 1] - float(alone.period)) <= 1e-9 * a[1, 1]
    assert json.loads((out / "sweep.json").read_text())["kind"] == "hybrid"


DLOG = "x'=a*x*(1-delay(x,tau))\npar tau={tau},a={a}\n@ delay=5\ninit x=.5\nd\n"


@pytest.mark.slow
def test_delay_file_sweep_over_a_rate(tmp_path):
    # The delayed logistic x' = a x (1 - x(t - tau)) swept over a (which changes the method of
    # steps' step, once a static field that kept the cycles from stacking). Time scaling
    # s = a t: T(a, tau) = T(1, a tau) / a; the delay cycles are verified to ~1e-8, 1e-7 here.
    import jaxphase as jp

    path = tmp_path / "dlog.ode"
    path.write_text(DLOG.format(tau=1, a=2))
    out = tmp_path / "s"
    argv = ["sweep", "--model", str(path), "--name", "a", "--range", "1.8", "2", "--num", "2"]
    assert main([*argv, "--out", str(out)]) == 0
    _, a = _sweep_csv(out)
    assert np.all(a[:, 5] == 0) and np.all(np.isnan(a[:, 2:5]))  # no multipliers, no iPRC
    for a_k, T in a[:, :2]:
        scaled = jp.find_limit_cycle(jp.load_ode(DLOG.format(tau=a_k, a=1)))
        assert abs(T - float(scaled.period) / a_k) <= 1e-7 * T, (a_k, T)


@pytest.mark.slow
def test_circle_file_cycle_and_prc(files, tmp_path, capsys):
    # th' = w - cos th on [0, 2 pi): omega = sqrt(w^2 - 1); from th = 0 (phase zero),
    # tan(th / 2) = sqrt((w - 1) / (w + 1)) tan(omega t / 2); Z = omega / th'.
    w = 1.5
    om = np.sqrt(w**2 - 1)
    path = files["circle.ode"]
    assert main(["cycle", "--model", path, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["kind"] == "reset" and out["status"] == "SUCCESS"
    assert abs(out["period"] - 2 * np.pi / om) < 1e-9 * out["period"]
    assert main(["prc", "--model", path, "--num-points", "32", "--out", str(tmp_path)]) == 0
    head, a = _prc_csv(tmp_path)
    assert head == ["theta_rad", "Z_th", "status"] and np.all(a[:, 2] == 0)
    theta = a[:, 0]
    th = 2 * np.arctan2(np.sqrt((w - 1) / (w + 1)) * np.sin(theta / 2), np.cos(theta / 2))
    np.testing.assert_allclose(a[:, 1], om / (w - np.cos(th)), rtol=1e-6)


@pytest.mark.slow
def test_dae_file_cycle_and_prc(files, tmp_path, capsys):
    # The DAE form of Stuart-Landau: the same cycle and PRC as the ODE (tests/README.md).
    path = files["dae.ode"]
    assert main(["cycle", "--model", path, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["kind"] == "smooth" and out["status"] == "SUCCESS"
    assert abs(out["period"] - 2 * np.pi) < 1e-9
    assert main(["prc", "--model", path, "--num-points", "32", "--out", str(tmp_path)]) == 0
    _, a = _prc_csv(tmp_path)
    np.testing.assert_allclose(a[:, 1], -np.sin(a[:, 0]), atol=1e-6)
    np.testing.assert_allclose(a[:, 2], np.cos(a[:, 0]), atol=1e-6)


def _aif_phase(v, w, current=2.0, a=0.1, b=0.2, spikes=40):
    """scipy reference (DOP853 at 1e-12, event-located resets): the phase of ``(v, w)`` is
    ``-omega t_K mod 2 pi``, ``t_K`` the time of its K-th reset (phase zero just after a
    reset; the adaptation's multiplier ~0.47 per period leaves 1e-13 after 40), and ``T``
    the last interval."""
    from scipy.integrate import solve_ivp

    def spike(t, y):
        return y[0] - 1.0

    spike.terminal, spike.direction = True, 1
    t, y, times = 0.0, np.array([v, w]), []
    for _ in range(spikes):
        sol = solve_ivp(
            lambda t, y: [current - y[0] - y[1], -a * y[1]],
            (t, t + 100.0),
            y,
            method="DOP853",
            rtol=1e-12,
            atol=1e-12,
            events=spike,
        )
        t = float(sol.t_events[0][0])
        y = np.array([0.0, sol.y_events[0][0][1] + b])
        times.append(t)
    T = times[-1] - times[-2]
    return float(np.mod(-2 * np.pi / T * times[-1], 2 * np.pi)), T


@pytest.mark.slow
def test_reset_file_isochrons(files, tmp_path, capsys):
    # A 2-D reset model through isochrons (one device: the reset kind's phase kernel is not
    # sharded), against the scipy reference at 1e-6 rad (the map runs at 1e-9).
    argv = ["isochrons", "--model", files["aif.ode"], "--grid", "3", "--xlim", "0", "0.9"]
    assert main([*argv, "--ylim", "0.8", "1.1", "--out", str(tmp_path)]) == 0
    capsys.readouterr()
    d = np.load(tmp_path / "phase_map.npz", allow_pickle=False)
    assert np.all(d["status"] == 0)
    T = None
    for iy, w in enumerate(d["y"]):
        for ix, v in enumerate(d["x"]):
            ref, T = _aif_phase(float(v), float(w))
            err = np.angle(np.exp(1j * (d["phase"][iy, ix] - ref)))
            assert abs(err) < 1e-6, (v, w, d["phase"][iy, ix], ref)
    with open(tmp_path / "summary.json") as f:
        assert abs(json.load(f)["period"] - T) < 1e-8 * T
