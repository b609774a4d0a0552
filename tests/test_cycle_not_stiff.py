"""The stiff fallback is taken only for stiff models (issue 25: conservative XPPAUT files ran
past the corpus benchmark's limit).

`find_limit_cycle` with the default solver retries a failed explicit shooting with Kvaerno5. On
a model with no isolated cycle (a conservative system: every trajectory its own torus) the
explicit Newton fails as it should, and the implicit shooting is then the slowest way to fail
again: XPPAUT's elaspen.ode ran 436 s in it to MAX_STEPS (and on at looser tolerances), lorenz.ode
197 s to NO_OSCILLATION. Stiff means the implicit solver needs fewer steps than the explicit one
over the same windows; both first guesses count their steps, and where the implicit one needs as
many or more the explicit failure stands (elaspen: 38 455 explicit, 103 720 implicit steps; Van
der Pol mu = 134: the explicit guess hits max_steps, Kvaerno5 takes 15 834, and the fallback is
taken as before: tests/test_cycle_relaxation.py).

Truth: the Henon-Heiles system at energy 1/6 from a chaotic start has no periodic orbit through
its start to find (its chaotic sea is the textbook example of a conservative system without
isolated cycles); NEWTON_FAILED is the right answer and SUCCESS would be wrong.
"""

import jax.numpy as jnp
import pytest

import jaxphase as jp


def _henon_heiles(t, y, args):
    x, yy, px, py = y
    return jnp.stack([px, py, -x - 2 * x * yy, -yy - x**2 + yy**2])


@pytest.mark.slow  # ~60 s (two shooting programs compiled) on the 2-core machine
def test_conservative_chaos_fails_without_the_implicit_shooting(shooting_solvers):
    calls = shooting_solvers()
    model = jp.ODEOscillator(_henon_heiles, None, y0=[0.0, -0.1, 0.45, 0.0], period_hint=6.0)
    cycle = jp.find_limit_cycle(model, throw=False)
    assert int(cycle.status) == jp.CycleStatus.NEWTON_FAILED
    assert jnp.isnan(cycle.period)
    assert calls == ["Dopri8"], calls


@pytest.mark.slow  # ~50 s; before the step count it ran past 400 s
def test_xppaut_elastic_pendulum_is_a_prompt_failure(shooting_solvers, xpplab_example):
    calls = shooting_solvers()
    model = jp.load_ode(xpplab_example("elaspen.ode"))
    cycle = jp.find_limit_cycle(model, throw=False)
    assert int(cycle.status) != jp.CycleStatus.SUCCESS
    assert calls == ["Dopri8"], calls
