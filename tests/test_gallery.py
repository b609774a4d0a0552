"""The figure gallery (`jaxphase figures`) end to end on two cheap figures, plus its failure path.

The figures themselves are computed by the library functions tested elsewhere; here we check
that the command writes readable PNGs and an index whose numbers agree with independent
computations (stated tolerances below).
"""

import json
import struct

import numpy as np
import pytest

from jaxphase import _gallery
from jaxphase.cli import main


def _png_size(path):
    with open(path, "rb") as f:
        head = f.read(24)
    assert head[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    return struct.unpack(">II", head[16:24])


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("gallery")
    rc = main(["figures", "--out", str(out), "--quick", "--only", "fig4,fig6b"])
    return rc, out, json.loads((out / "figures.json").read_text())


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_quick_figures_written(quick_run):
    rc, out, index = quick_run
    assert rc == 0
    assert index["quick"] is True
    assert list(index["figures"]) == ["fig4", "fig6b"]
    for name, entry in index["figures"].items():
        assert entry["status"] == "ok", entry
        assert entry["seconds"] > 0
        w, h = _png_size(out / entry["png"])
        # Readable size at 150 dpi, and small enough for the README (< 300 kB).
        assert w >= 600 and h >= 400, (name, w, h)
        assert 10_000 < (out / entry["png"]).stat().st_size < 300_000


def test_index_numbers(quick_run, vdp):
    _, _, index = quick_run
    model, cycle = vdp
    n4 = index["figures"]["fig4"]["numbers"]
    # The period is the Newton-shooting period (tolerance 1e-12); the paper states 6.6632.
    assert abs(n4["period"] - float(cycle.period)) < 1e-9
    assert abs(n4["period"] - 6.6632) < 1e-3
    assert n4["status"] == ["CONVERGED"] * 3
    # Phases of the three initial states: recompute them independently with scipy (DOP853,
    # rtol 1e-11): integrate each state and the cycle's phase-zero point for 20 periods, and
    # read the phase lag from the first maximum of x after t = 15 T (error ~1e-6 rad).
    from scipy.integrate import solve_ivp

    T = float(cycle.period)

    def f(t, y):
        return [y[1], (1 - y[0] ** 2) * y[1] - y[0]]

    def last_peak_time(y0):
        s = solve_ivp(
            f,
            (0, 16 * T),
            y0,
            method="DOP853",
            rtol=1e-11,
            atol=1e-11,
            dense_output=True,
            events=lambda t, y: y[1],
        )
        t = s.t_events[0]
        ydd = [f(0, y)[1] for y in s.y_events[0]]
        peaks = [ti for ti, a in zip(t, ydd, strict=True) if a < 0 and ti > 15 * T]
        return peaks[0]

    t_ref = last_peak_time(list(np.asarray(cycle.y0)))
    for y0, got in zip(n4["initial_conditions"], n4["asymptotic_phase_rad"], strict=True):
        lag = (t_ref - last_peak_time(y0)) * 2 * np.pi / T
        d = (got - lag + np.pi) % (2 * np.pi) - np.pi
        assert abs(d) < 1e-5, (y0, got, lag)
    n6 = index["figures"]["fig6b"]["numbers"]
    # Adjoint and autodiff PRCs are independent computations of the same Floquet vector.
    assert n6["max_abs_adjoint_minus_autodiff"] < 1e-6
    # Direct kicks of amplitude 1e-3 carry an O(A) bias (measured ~7e-4 at A = 1e-3).
    assert n6["max_abs_adjoint_minus_direct"] < 5e-3
    assert n6["Zx_max"] > 1.0 and n6["Zx_min"] < -1.0


def test_failure_reported_and_others_run(tmp_path, monkeypatch, capsys):
    def broken(out, *, quick=False):
        raise RuntimeError("no limit cycle found\nsecond line")

    def tiny(out, *, quick=False):
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots()
        ax.plot([0, 1], [0, 1])
        fig.savefig(f"{out}/tiny.png")
        plt.close(fig)
        return {"value": 1.5}

    monkeypatch.setattr(_gallery, "FIGURES", {"broken": broken, "tiny": tiny})
    rc = main(["figures", "--out", str(tmp_path), "--only", "broken,tiny"])
    assert rc == 1
    outp = capsys.readouterr().out
    assert "broken: FAILED" in outp and "RuntimeError: no limit cycle found" in outp
    assert "second line" not in outp
    index = json.loads((tmp_path / "figures.json").read_text())
    assert index["figures"]["broken"]["status"] == "failed"
    assert index["figures"]["tiny"] == {
        **index["figures"]["tiny"],
        "status": "ok",
        "numbers": {"value": 1.5},
    }
    assert (tmp_path / "tiny.png").exists()
    # A partial rerun keeps the other figures' entries of the same mode.
    assert main(["figures", "--out", str(tmp_path), "--only", "tiny"]) == 0
    index = json.loads((tmp_path / "figures.json").read_text())
    assert index["figures"]["broken"]["status"] == "failed"
    assert index["figures"]["tiny"]["status"] == "ok"
    # ... but not those of a run in the other mode.
    assert main(["figures", "--out", str(tmp_path), "--only", "tiny", "--quick"]) == 0
    assert list(json.loads((tmp_path / "figures.json").read_text())["figures"]) == ["tiny"]


def test_unknown_figure_is_a_one_line_error(tmp_path, capsys):
    rc = main(["figures", "--out", str(tmp_path), "--only", "fig99"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "unknown figure(s) fig99" in err and err.count("\n") == 1
    with pytest.raises(ValueError, match="fig99"):
        _gallery.make_gallery(tmp_path, only=["fig99"])
