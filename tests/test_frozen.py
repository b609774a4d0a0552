"""The frozen fixture: the redesigned calls reproduce the outputs recorded before the one-verb
redesign (issue 29), tests/data/frozen.json (made by tests/data/make_frozen.py from the code of
the time; the cases are in tests/frozen_cases.py).

Every case is recomputed through the new verbs (``find_limit_cycle``, ``asymptotic_phase``,
``isochron_map`` for the belt in event mode and the soft impact oscillator, where the fixture
used ``find_hybrid_cycle``, ``hybrid_phase``, ``hybrid_phase_map``, ``find_periodic_orbit``,
``forced_asymptotic_phase``). Tolerance: 1e-12 relative (with a 1e-13 absolute floor for values
that are ~0, e.g. a Floquet multiplier of 1e-9 or a phase near 0): the redesign moved code but
did not change its arithmetic, so the values agree to round-off (in practice bit for bit on
the machine that made the fixture; 1e-12 leaves room for another CPU's libm and XLA's
instruction selection). Since stop 28 the cycle's integrations run on the lean loop, which
changed the arithmetic by up to 5.4e-10 of an output's magnitude: floats are compared to 1e-12
relative or 2e-9 of the output's largest magnitude, whichever is larger (see `_compare`). Integer outputs (which points converged, map shapes and counts) must
be equal.
"""

from __future__ import annotations

import json
import pathlib
import sys

import numpy as np
import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from frozen_cases import CASES, FAST, compute  # noqa: E402

FROZEN = json.loads((pathlib.Path(__file__).parent / "data" / "frozen.json").read_text())
RTOL, ATOL = 1e-12, 1e-13
LEAN = 2e-9  # of an output's largest magnitude (`_compare`)


def _array(v):
    if isinstance(v, dict) and set(v) == {"re", "im"}:
        return np.asarray(v["re"]) + 1j * np.asarray(v["im"])
    return np.asarray(v, dtype=float if not isinstance(v, bool) else bool)


def _compare(got, want, path=""):
    if isinstance(want, dict) and set(want) != {"re", "im"}:
        assert set(got) == set(want), f"{path}: keys {sorted(got)} != {sorted(want)}"
        for k in want:
            _compare(got[k], want[k], f"{path}.{k}")
        return
    w = _array(want)
    g = np.asarray(got)
    assert g.shape == w.shape, f"{path}: shape {g.shape} != {w.shape}"
    if g.dtype == bool or path.endswith((".ok", ".shape", ".num_converged")):
        np.testing.assert_array_equal(g, w, err_msg=path)
    else:
        # Stop 28 moved the cycle's integrations (the shooting's flow, the variational
        # equation, the adjoint samples of Z) from diffeqsolve to the lean loop
        # (jaxphase/_rk.py): a change of arithmetic, not only of code. Measured against the
        # fixture, as a fraction of each output's largest magnitude: Z 6.6e-12 (HH) to 1.5e-10
        # (the smoothed belt), the PRC 2.2e-11 to 5.4e-10 (lamomeg.ode), the cycle's states
        # 1.3e-11, phases near the cycle 1.5e-11 (Morris-Lecar: they are finished with Z),
        # the smoothed belt's multipliers 2.3e-10. 2e-9 of the largest magnitude leaves 3.7x
        # room over the worst; integer outputs stay exact.
        scale = float(np.nanmax(np.abs(w))) if np.any(np.isfinite(w)) else 0.0
        if path.endswith((".mean_cos", ".mean_sin")):
            # A map's mean of cos / sin of its phases: a mean of values in [-1, 1] that can be
            # ~0 itself (Van der Pol's mean sin: -8.2e-13), so its scale is 1, not its value.
            # Stop 30's quick compilation of the cycle's programs (LLVM's passes off) moved it
            # by 1.9e-13.
            scale = max(scale, 1.0)
        atol = max(ATOL, LEAN * scale)
        np.testing.assert_allclose(g, w, rtol=RTOL, atol=atol, equal_nan=True, err_msg=path)


@pytest.mark.parametrize(
    "name", [n if n in FAST else pytest.param(n, marks=pytest.mark.slow) for n in CASES]
)
def test_frozen(name):
    got = compute(name, old=False)
    _compare(got, FROZEN[name], name)


def test_fixture_is_not_trivial():
    # the fixture holds real values: converged phases, a period, non-zero PRCs
    for name in CASES:
        case = FROZEN[name]
        assert np.isfinite(_array(case["period"])) and _array(case["period"]) > 0, name
        if "ok" in case:
            assert np.asarray(case["ok"]).sum() >= 3, name
    np.testing.assert_allclose(FROZEN["belt_event"]["period"], 1.6136328, atol=1e-7)
    np.testing.assert_allclose(FROZEN["van_der_pol"]["period"], 6.663286859323, rtol=1e-12)


def test_comparison_can_fail():
    want = FROZEN["van_der_pol"]
    bumped = json.loads(json.dumps(want))
    bumped["period"] = want["period"] * (1 + 1e-11)
    with pytest.raises(AssertionError):
        _compare(bumped, want, "van_der_pol")
