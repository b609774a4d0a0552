"""The cases of the frozen fixture (tests/data/frozen.json; see tests/data/make_frozen.py).

``compute(name, old=True)`` runs a case through the calls that existed before the one-verb
redesign (issue 29: find_hybrid_cycle, hybrid_phase, find_periodic_orbit, ...);
``old=False`` through the one verb per concept (find_limit_cycle, asymptotic_phase,
phase_response, isochron_map) for every kind of model. Both return the same dict of arrays.
"""

from __future__ import annotations

import pathlib

import diffrax as dfx
import numpy as np
import optimistix as optx

import jaxphase as jp

DATA = pathlib.Path(__file__).resolve().parent / "data"

#: Cases in the default suite (cheap: a few seconds each once compiled); the rest are slow.
FAST = ("van_der_pol",)  # the others are `slow` (default-suite time)
CASES = FAST + ("hodgkin_huxley", "morris_lecar", "belt_smooth", "soft_impact")

_PRC_THETA = np.linspace(0.0, 2 * np.pi, 6, endpoint=False) + 0.1


def _cycle_part(cycle, every):
    return {
        "period": cycle.period,
        "floquet_multipliers": np.asarray(cycle.floquet_multipliers),
        "y0": cycle.y0,
        "states": np.asarray(cycle.states)[::every],
        "Z": np.asarray(cycle.Z)[::every],
    }


def _phases(res):
    # Converged points only: statuses of edge cases and error estimates are not frozen.
    ok = np.asarray(res.status) == 0
    return {"phase": np.where(ok, np.asarray(res.phase), np.nan), "ok": ok}


def _grid(cycle, n, pad=0.3):
    lo = np.asarray(cycle.states).min(0)
    hi = np.asarray(cycle.states).max(0)
    span = hi - lo
    xs = np.linspace(lo[0] - pad * span[0], hi[0] + pad * span[0], n)
    ys = np.linspace(lo[1] - pad * span[1], hi[1] + pad * span[1], n)
    return np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)


def _near_cycle(cycle, k=6, size=0.05):
    """States near the cycle (a relative kick off the cycle at ``k`` phases)."""
    theta = np.linspace(0.0, 2 * np.pi, k, endpoint=False) + 0.3
    ys = np.asarray(cycle.state(theta))
    span = np.ptp(np.asarray(cycle.states), axis=0)
    kick = size * span * np.where(np.arange(ys.shape[1]) % 2 == 0, 1.0, -1.0)
    return ys + kick


def _map_stats(pm):
    phase = np.asarray(pm.phase)
    ok = np.asarray(pm.status) == 0
    return {
        "shape": np.asarray(phase.shape),
        "num_converged": np.asarray(int(ok.sum())),
        "mean_cos": np.mean(np.cos(phase[ok])),
        "mean_sin": np.mean(np.sin(phase[ok])),
    }


def _smooth(model, cycle, every, y_phase, prc=True, map_n=None, **cycle_kw):
    out = _cycle_part(cycle, every)
    out.update(_phases(jp.asymptotic_phase(model, cycle, y_phase)))
    if prc:
        out["prc"] = np.asarray(jp.phase_response(model, cycle).evaluate(_PRC_THETA))
    if map_n:
        lo = np.asarray(cycle.states).min(0)
        hi = np.asarray(cycle.states).max(0)
        pm = jp.isochron_map(model, cycle, (lo[0], hi[0]), (lo[1], hi[1]), map_n, progress=False)
        out["map"] = _map_stats(pm)
    return out


def _belt_smooth_settings():
    # as BeltFriction.cycle_report's smooth mode (a stiff model: Kvaerno5)
    return dict(
        y0=np.array([1.05, 0.1]),
        transient_periods=2.0,
        solver=dfx.Kvaerno5(root_finder=dfx.with_stepsize_controller_tols(optx.Newton)()),
        rtol=1e-10,
        atol=1e-10,
        num_points=2048,
    )


def compute(name: str, old: bool) -> dict:
    if name == "van_der_pol":
        model = jp.VanDerPol(mu=1.0)
        cycle = jp.find_limit_cycle(model)
        return _smooth(model, cycle, 512, _grid(cycle, 5), map_n=8)
    if name == "hodgkin_huxley":
        model = jp.HodgkinHuxley()
        cycle = jp.find_limit_cycle(model, num_points=4096)
        return _smooth(model, cycle, 256, _near_cycle(cycle))
    if name == "morris_lecar":
        model = jp.MorrisLecar()
        cycle = jp.find_limit_cycle(model, num_points=4096)
        return _smooth(model, cycle, 256, _near_cycle(cycle))
    if name == "ode_lamomeg":
        model = jp.load_ode(DATA / "lamomeg.ode")
        cycle = jp.find_limit_cycle(model, num_points=1024)
        return _smooth(model, cycle, 64, _grid(cycle, 4))
    if name == "belt_smooth":
        model = jp.BeltFriction(mode="smooth", eps=1e-2)
        cycle = jp.find_limit_cycle(model, **_belt_smooth_settings())
        out = _cycle_part(cycle, 128)
        return out
    if name == "belt_event":
        model = jp.BeltFriction()
        pts = np.stack(
            np.meshgrid(np.linspace(0.5, 1.5, 4), np.linspace(-1.0, 1.0, 4), indexing="ij"), -1
        ).reshape(-1, 2)
        if old:
            cycle = jp.find_hybrid_cycle(model, num_points=1000)
            res = jp.hybrid_phase(model, cycle, pts)
            pm = jp.hybrid_phase_map(
                model, cycle, np.linspace(0.0, 2.0, 6), np.linspace(-3.0, 3.0, 6)
            )
        else:
            cycle = jp.find_limit_cycle(model, num_points=1000)
            res = jp.asymptotic_phase(model, cycle, pts)
            pm = jp.isochron_map(model, cycle, (0.0, 2.0), (-3.0, 3.0), 6, progress=False)
        out = _cycle_part(cycle, 50)
        out.update(
            stick_fraction=cycle.stick_fraction,
            monodromy=cycle.monodromy,
            prc=np.asarray(cycle.prc(_PRC_THETA)),
            **_phases(res),
            map=_map_stats(pm),
        )
        return out
    if name == "soft_impact":
        model = jp.SoftImpactOscillator()
        if old:
            cycle = jp.find_periodic_orbit(model, num_points=2048).cycle
            res = jp.forced_asymptotic_phase(model, cycle, _near_cycle(cycle, size=0.02))
        else:
            cycle = jp.find_limit_cycle(model, num_points=2048)
            res = jp.asymptotic_phase(model, cycle, _near_cycle(cycle, size=0.02))
        out = _cycle_part(cycle, 128)
        out.update(_phases(res))
        return out
    raise KeyError(name)
