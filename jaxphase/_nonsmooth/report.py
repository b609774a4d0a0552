"""``cycle_report`` of `BeltFriction` (what ``jaxphase cycle --model belt-friction`` prints)."""

from __future__ import annotations

import math

import diffrax as dfx
import numpy as np
import optimistix as optx

from .._cycle.find import find_limit_cycle
from .cycle import hybrid_cycle
from .smoothing import STATIC_WIDTH


def smooth_stick_fraction(model, cycle) -> float:
    """Fraction of a smoothed-mode cycle on the rising branch of the friction law,
    ``|xd - v| < STATIC_WIDTH * eps`` (the smooth image of sticking; see smoothing.py)."""
    u = np.asarray(cycle.states[:, 1]) - float(model.v)
    return float(np.mean(np.abs(u) < STATIC_WIDTH * float(model.eps)))


def cycle_report(model, **kwargs) -> dict:
    params = {k: v for k, v in model.parameters().items() if isinstance(v, float)}
    if model.mode == "event":
        cyc = hybrid_cycle(model, **kwargs)
        return {
            "model": "BeltFriction",
            "mode": "event",
            "parameters": params,
            "period": float(cyc.period),
            "omega": 2 * math.pi / float(cyc.period),  # numpy-side: no eager jax op
            "stick_fraction": float(cyc.stick_fraction),
            "floquet_multipliers": [complex(z) for z in np.asarray(cyc.floquet_multipliers)],
            "y0": np.asarray(cyc.y0).tolist(),
            "x_land": float(cyc.x_land),
            "x_release": float(cyc.x_release),
            "t_land": float(cyc.t_land),
            "t_release": float(cyc.t_release),
            "num_slip_arcs": int(cyc.num_arcs),
        }
    # The smoothed model is stiff (relaxation ~38 / eps): the core's default Dopri8 fails for
    # eps <= 1e-3. These settings converged for eps = 1e-2 ... 1e-4 (benchmarks/bench_nonsmooth.py).
    settings = dict(
        y0=np.array([1.05, 0.1]),
        transient_periods=2.0,
        solver=dfx.Kvaerno5(root_finder=dfx.with_stepsize_controller_tols(optx.Newton)()),
        rtol=1e-10,
        atol=1e-10,
        num_points=4096,
    )
    settings.update(kwargs)
    cyc = find_limit_cycle(model, **settings)
    return {
        "model": "BeltFriction",
        "mode": "smooth",
        "parameters": params,
        "period": float(cyc.period),
        "omega": float(cyc.omega),
        "stick_fraction": smooth_stick_fraction(model, cyc),
        "floquet_multipliers": [complex(z) for z in np.asarray(cyc.floquet_multipliers)],
        "y0": [float(a) for a in cyc.y0],
        "closure_error": float(cyc.closure_error),
    }
