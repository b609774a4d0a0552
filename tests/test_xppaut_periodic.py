"""benchmarks/bench_xppaut_periodic.py: its verdict logic (cheap) and the whole comparison on
two small corpus files and a linear centre (slow, needs xpplab: XPPAUT's engine, GPL, never a
jaxphase dependency)."""

import json
import math
import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "benchmarks"))

import bench_xppaut_periodic as bench  # noqa: E402


def _row(**over):
    row = {
        "file": "x.ode",
        "periodic": True,
        "n": 2,
        "scipy_period": 6.0,
        "xppaut_period": 6.0,
        "status": "SUCCESS",
        "period_rel_err": 1e-13,
        "mult_err": 1e-9,
        "mult_ref_check": 1e-8,
        "prc_err_jaxphase_vs_fd": 1e-9,
        "fd_ref_check": 1e-10,
        "prc_status_ok": True,
    }
    row.update(over)
    bench.judge(row)
    return row


def test_judge_flags_each_disagreement():
    assert _row()["wrong"] == []
    assert "period" in _row(period_rel_err=2e-8)["wrong"][0]
    assert "PRC" in _row(prc_err_jaxphase_vs_fd=2e-6)["wrong"][0]
    assert "multipliers" in _row(mult_err=1e-4)["wrong"][0]
    # The tolerance grows with the reference's own check; an unconverged reference decides
    # nothing (its error, not jaxphase's, could be the difference).
    assert _row(prc_err_jaxphase_vs_fd=5e-5, fd_ref_check=1e-5)["wrong"] == []
    assert _row(prc_err_jaxphase_vs_fd=0.1, fd_ref_check=1e-3)["wrong"] == []
    # Only a SUCCESS can be wrong.
    assert "wrong" not in _row(status="NEWTON_FAILED", period_rel_err=1.0)
    md = bench.table([_row(period_rel_err=1e-3)])
    assert "**WRONG**" in md and "WRONG: 1 (x.ode)" in md


@pytest.mark.slow
def test_periodic_comparison_on_corpus_files(tmp_path):
    pytest.importorskip("xpplab")
    files = ["lamomeg.ode", "vanderpol.ode", "linc.ode"]
    rc = bench.main(["--files", *files, "--out", str(tmp_path), "--timeout", "900"])
    assert rc == 0
    rows = {r["file"]: r for r in json.load(open(tmp_path / "xppaut-periodic.json"))["rows"]}
    for f in ("lamomeg.ode", "vanderpol.ode"):
        r = rows[f]
        assert r["periodic"] and r["status"] == "SUCCESS", r
        assert r["wrong"] == [], r
        # The references are converged, and jaxphase agrees with them to the stated tolerances.
        assert r["fd_ref_check"] < 1e-8 and r["mult_ref_check"] < 1e-6, r
        assert r["period_rel_err"] < bench.TOL_PERIOD, r
        assert r["prc_err_jaxphase_vs_fd"] < bench.TOL_PRC, r
        assert r["mult_err"] < bench.TOL_MULT, r
        # The loaded field is XPPAUT's (its own rhs), and XPPAUT's adjoint (RK4 at T/4000,
        # float32 tables) agrees with both to its ~1e-5 accuracy and no better than jaxphase.
        assert r["rhs_vs_xppaut"] < 1e-12, r
        assert r["prc_err_xppaut_vs_fd"] < 1e-4 and r["prc_err_xppaut_vs_jaxphase"] < 1e-4, r
        assert r["prc_err_jaxphase_vs_fd"] < r["prc_err_xppaut_vs_fd"], r
        assert abs(r["xppaut_period"] - r["scipy_period"]) < 1e-5 * r["scipy_period"], r
    # lamomeg.ode (a Hopf normal form, q = 2, om = 3.14159): on r = 1 the angle turns at
    # q om, so T = 2 pi / (q om); the radial multiplier is exp(-2 om T) = exp(-4 pi / q).
    lam = rows["lamomeg.ode"]
    T = 2 * math.pi / (2 * 3.14159)
    assert abs(lam["period_jaxphase"] - T) < 1e-10 * T
    assert abs(lam["scipy_period"] - T) < 1e-10 * T
    assert abs(lam["mu2_ref"] - math.exp(-2 * math.pi)) < 1e-7
    mu2_jp = complex(*lam["multipliers_jaxphase"][1])
    assert abs(mu2_jp - math.exp(-2 * math.pi)) < 1e-9
    # A linear centre: XPPAUT finds a period and every orbit closes, but it is not a limit
    # cycle (|mu_2| = 1): not periodic in the benchmark's sense, and jaxphase is not asked.
    assert rows["linc.ode"]["periodic"] is False
    assert "not an attracting limit cycle" in rows["linc.ode"]["why"]
    assert "status" not in rows["linc.ode"]
    md = open(tmp_path / "xppaut-periodic.md").read()
    assert "| lamomeg.ode |" in md and "WRONG: 0" in md
