"""The kinds' hooks take the verbs' options as ``**options`` (jaxphase/_models/options.py):
what a kind cannot honour is refused with one ValueError line naming the option and the kind,
before any computation (so no cycle is needed here: ``None`` stands for it)."""

from __future__ import annotations

import inspect
import re

import diffrax as dfx
import equinox as eqx
import jax.numpy as jnp
import pytest

import jaxphase as jp
from jaxphase._models.options import VERB_OPTIONS, kind_options


class Logistic(jp.AbstractMap):
    r: jnp.ndarray = eqx.field(converter=jp.param, default=3.2)
    state_names = ("x",)

    @property
    def default_y0(self):
        return jnp.array([0.3])

    def next_state(self, t, y, args):
        return self.r * y * (1 - y)


class Hutchinson(jp.AbstractDelayOscillator):
    a: jnp.ndarray = eqx.field(converter=jp.param, default=2.0)
    tau: jnp.ndarray = eqx.field(converter=jp.param, default=1.0)
    state_names = ("x",)

    def delays(self):
        return jnp.stack([self.tau])

    def delay_field(self, t, y, y_lagged, args):
        return self.a * y * (1 - y_lagged[0])

    @property
    def default_y0(self):
        return jnp.array([0.5])


@pytest.mark.parametrize("verb", sorted(VERB_OPTIONS))
def test_table_is_the_verbs_signature(verb):
    # the defaults the hooks compare with are the verbs' own
    params = inspect.signature(getattr(jp, verb)).parameters
    table = dict(VERB_OPTIONS[verb])
    if verb == "isochron_map":  # its **phase_kwargs are asymptotic_phase's
        phase = VERB_OPTIONS["asymptotic_phase"]
        assert {k: table.pop(k) for k in phase} == phase
    for name, default in table.items():
        assert name in params, (verb, name)
        assert params[name].kind is not inspect.Parameter.VAR_KEYWORD, (verb, name)
        assert params[name].default == default, (verb, name, params[name].default, default)
    keyword = {n for n, p in params.items() if p.kind is inspect.Parameter.KEYWORD_ONLY}
    hooked = set(table)
    # every keyword the verb hands to the hook is in the table (grid, t0, num_samples: the
    # verb's own, not passed on)
    assert keyword - hooked <= {"grid", "t0", "num_samples"}, keyword - hooked


@pytest.mark.parametrize(
    "model, call, match",
    [
        (Logistic(), lambda m: jp.find_limit_cycle(m, solver=dfx.Tsit5()), "solver does not apply to Logistic (a map)"),
        (Hutchinson(), lambda m: jp.find_limit_cycle(m, solver=dfx.Tsit5()), "solver does not apply to Hutchinson (a delay model)"),
        (Hutchinson(), lambda m: jp.simulate(m, m.default_y0, 1.0, solver=dfx.Tsit5()), "simulate: solver does not apply to Hutchinson"),
        (jp.LeakyIntegrateAndFire(), lambda m: jp.asymptotic_phase(m, None, jnp.zeros((1, 1)), capture_radius=0.1), "option 'capture_radius' is not supported by LeakyIntegrateAndFire"),
        (jp.LeakyIntegrateAndFire(), lambda m: jp.find_limit_cycle(m, args=1.0), "args does not apply to LeakyIntegrateAndFire (a reset model)"),
        (jp.BeltFriction(), lambda m: jp.find_limit_cycle(m, solver=dfx.Kvaerno5()), "solver does not apply to BeltFriction in event mode"),
        (jp.BeltFriction(), lambda m: jp.asymptotic_phase(m, None, jnp.zeros((1, 2)), t0=1.0), "option 't0' is not supported by BeltFriction in event mode"),
    ],
)  # fmt: skip
def test_one_refusal_per_kind(model, call, match):
    with pytest.raises(ValueError, match=re.escape(match)) as e:
        call(model)
    assert "\n" not in str(e.value)


def test_kind_options_semantics():
    m = Logistic()
    # used options come back (the verb's default where missing), ignored ones are dropped,
    # the kind's own settings pass where given
    o = kind_options(
        m,
        "asymptotic_phase",
        {"rtol": 1e-7, "solver": dfx.Dopri8(), "t_max": 3.0, "devices": "all"},
        uses=("rtol", "atol"),
        ignores=("devices",),
        extra=("t_max", "method"),
    )
    assert o == {"rtol": 1e-7, "atol": 1e-9, "t_max": 3.0}
    # an option at the verb's default is no request: accepted (axes as a list too)
    kind_options(m, "isochron_map", {"axes": [0, 1], "gradient": False})
    with pytest.raises(ValueError, match=r"^isochron_map: axes does not apply to Logistic \(a map"):
        kind_options(m, "isochron_map", {"axes": (1, 0)})
    # a value that cannot be compared with the default (an array) counts as given
    with pytest.raises(ValueError, match="rtol does not apply"):
        kind_options(m, "asymptotic_phase", {"rtol": jnp.array([1e-9, 1e-9])})
    with pytest.raises(ValueError, match="solver does not apply to Logistic .*: why not"):
        kind_options(m, "asymptotic_phase", {"solver": dfx.Tsit5()}, why={"solver": "why not"})
