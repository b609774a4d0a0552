"""The same model in other units gives the same statuses and phases (issue 25, section 2).

Hodgkin-Huxley written by a user as a plain function (parameters in a dict, the rate
functions' removable singularity handled with ``expm1``), in mV/ms and rescaled: time by
``a`` (``t' = a t``; 1e-3 is seconds) and each state by its own factor (``y' = s y``; 1e-3 on V
is volts), with no period hint (the ODEOscillator's default hint comes from the Jacobian at
y0 and scales with the units). Truth: the mV/ms run; the phase is dimensionless, so each
phase must agree to 1e-7 rad (2 pi x 1.6e-8) and every status must be the same.
"""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp

_P = dict(I=10.0, C=1.0, gNa=120.0, gK=36.0, gL=0.3, ENa=50.0, EK=-77.0, EL=-54.387)
_Y0 = np.array([-65.0, 0.05, 0.6, 0.32])


def _rate(u):
    """``u / (1 - exp(-u))`` through its removable singularity, as a user writes it."""
    small = jnp.abs(u) < 1e-8
    safe = jnp.where(small, 1.0, u)
    return jnp.where(small, 1.0 + u / 2, safe / -jnp.expm1(-safe))


def _hh(y, p):  # mV, ms
    V, m, h, n = y[0], y[1], y[2], y[3]
    am, bm = _rate((V + 40.0) / 10.0), 4.0 * jnp.exp(-(V + 65.0) / 18.0)
    ah, bh = 0.07 * jnp.exp(-(V + 65.0) / 20.0), 1.0 / (1.0 + jnp.exp(-(V + 35.0) / 10.0))
    an, bn = 0.1 * _rate((V + 55.0) / 10.0), 0.125 * jnp.exp(-(V + 65.0) / 80.0)
    i_ion = p["gNa"] * m**3 * h * (V - p["ENa"]) + p["gK"] * n**4 * (V - p["EK"])
    i_ion = i_ion + p["gL"] * (V - p["EL"])
    return jnp.stack(
        [
            (p["I"] - i_ion) / p["C"],
            am * (1 - m) - bm * m,
            ah * (1 - h) - bh * h,
            an * (1 - n) - bn * n,
        ]
    )


def _model(a, s):
    """HH with time scaled by ``a`` and states by ``s`` (4,)."""
    s = np.asarray(s, dtype=float)

    def field(t, y, p):
        return s * _hh(y / s, p) / a

    return jp.ODEOscillator(field, _P, y0=_Y0 * s, names=("V", "m", "h", "n"))


def _verbs(a, s, n_phase, with_map=False):
    """Cycle, phases of on-cycle and perturbed states, PRC: in dimensionless form."""
    s = np.asarray(s, dtype=float)
    model = _model(a, s)
    cycle = jp.find_limit_cycle(model, throw=False)
    out = {"status": int(cycle.status), "period": float(cycle.period) / a}
    if out["status"] != 0:
        return out
    th = np.linspace(0, 2 * np.pi, n_phase, endpoint=False)
    on = np.asarray(cycle.state(th))
    # On the cycle and 5 % off it (every component), in the model's own units.
    pts = np.concatenate([on, on * 1.05])
    res = jp.asymptotic_phase(model, cycle, pts)
    out["phase"], out["phase_status"] = np.asarray(res.phase), np.asarray(res.status)
    out["error"] = np.asarray(res.error)
    prc = jp.phase_response(model, cycle, num_points=16)
    # Z in rad per unit state: back to rad per mV (or per unit gate) by the state scale.
    out["Z"] = np.asarray(prc.Z) * s
    out["prc_status"] = np.asarray(prc.status)
    out["on"] = on / s
    if with_map:
        # A 4 x 4 map in the (V, n) plane through phase zero, in the model's units.
        mp = jp.isochron_map(
            model,
            cycle,
            (-75.0 * s[0], 20.0 * s[0]),
            (0.35 * s[3], 0.7 * s[3]),
            4,
            axes=(0, 3),
            base_state=np.asarray(cycle.y0),
            progress=False,
        )
        out["map"] = (np.asarray(mp.phase), np.asarray(mp.status))
    return out


def _compare(ref, other):
    assert other["status"] == ref["status"] == 0
    assert abs(other["period"] - ref["period"]) <= 1e-9 * ref["period"]
    np.testing.assert_array_equal(other["phase_status"], ref["phase_status"])
    assert np.all(ref["phase_status"] == jp.PhaseStatus.CONVERGED)
    d = np.angle(np.exp(1j * (other["phase"] - ref["phase"])))
    assert np.max(np.abs(d)) <= 1e-7
    assert np.all(np.isfinite(other["error"]))
    np.testing.assert_array_equal(other["prc_status"], ref["prc_status"])
    # Z agrees relative to its size in each component (dimensionless: rad per unit of the
    # mV/ms state); the same cycle sampled in other units.
    zs = np.max(np.abs(ref["Z"]), axis=0)
    assert np.max(np.abs(other["Z"] - ref["Z"]) / zs) <= 1e-6
    if "map" in ref and "map" in other:
        np.testing.assert_array_equal(other["map"][1], ref["map"][1])
        ok = ref["map"][1] == jp.PhaseStatus.CONVERGED
        d = np.angle(np.exp(1j * (other["map"][0] - ref["map"][0])))[ok]
        assert np.max(np.abs(d), initial=0.0) <= 1e-7


@pytest.fixture(scope="module")
def reference():
    return _verbs(1.0, np.ones(4), 8)


@pytest.mark.slow  # (default-suite time: run with -m slow)
def test_si_units_same_as_mv_ms(reference):
    """t in s, V in V (period 0.0146 s): before, the user model had the absolute default hint
    2 pi s (8600 periods of transient) and ended MAX_STEPS."""
    si = _verbs(1e-3, [1e-3, 1, 1, 1], 8)
    _compare(reference, si)
    assert abs(reference["period"] - 14.6362) < 1e-3


@pytest.fixture(scope="module")
def reference_with_map():
    return _verbs(1.0, np.ones(4), 8, with_map=True)


@pytest.mark.slow
@pytest.mark.parametrize(
    "a, s",
    [
        (1e3, [1.0, 1.0, 1.0, 1.0]),
        (1e-3, [1e3, 1e-3, 1e2, 1e-2]),
        (1e3, [1e-3, 1e3, 1e-3, 1e3]),
    ],
)
def test_time_and_state_scalings(reference_with_map, a, s):
    """Cycle, phases, PRC and an isochron map with time scaled by 1e-3 and 1e3 and each state
    by its own factor in 1e-3..1e3."""
    _compare(reference_with_map, _verbs(a, s, 8, with_map=True))
