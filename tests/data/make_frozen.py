"""Record the frozen fixture (tests/data/frozen.json): outputs of the code as it was before the
one-verb redesign (issue 29), which the redesigned calls must reproduce (tests/test_frozen.py).

Run from the repository root: ``python3 tests/data/make_frozen.py``. It records, per case,
the inputs (so the test can recompute through the new calls) and the outputs, as JSON (never
pickle): periods, Floquet multipliers, cycle samples, asymptotic phases on a small grid, PRCs
at a few phases and phase-map statistics for Van der Pol, Hodgkin-Huxley, Morris-Lecar, the
belt in both modes, the soft impact oscillator and an ``.ode`` model.

Only ordinary, well-conditioned quantities are frozen (converged points, success statuses,
values that are the arithmetic's and not a diagnostic's): error estimates, closure errors and
the statuses of edge cases (near equilibria, multiples, t-dependent models) are being changed
on purpose by other work and are left out.

The "old" calls (find_hybrid_cycle, hybrid_phase, find_periodic_orbit ...) are used where the
code of the time had no other way; tests/test_frozen.py computes every case through the new
verbs (find_limit_cycle, asymptotic_phase, phase_response, isochron_map).
"""

from __future__ import annotations

import json
import pathlib
import sys
import warnings

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # for frozen_cases
sys.path.insert(0, str(HERE.parent.parent))  # this checkout's jaxphase

from frozen_cases import CASES, compute  # noqa: E402


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    a = np.asarray(x)
    if np.iscomplexobj(a):
        return {"re": a.real.tolist(), "im": a.imag.tolist()}
    return a.tolist()


def main(names=None):
    out_path = HERE / "frozen.json"
    old = json.loads(out_path.read_text()) if out_path.exists() else {}
    for name in names or CASES:
        print("case", name, flush=True)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            old[name] = _jsonable(compute(name, old=True))
    out_path.write_text(json.dumps(old, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main(sys.argv[1:])
