"""The lean explicit Runge-Kutta loop (jaxphase/_rk.py) against diffrax and a closed form.

The loop claims diffrax's steps (same tableau, first step, controller, clipping, dense output),
so it is checked against ``diffeqsolve`` on the same problem: the same number of steps and the
same states to rounding (1e-12 absolute on states of size ~1: only the order of the stage sums
differs), on a user's model (an .ode file's) and a user's ``ODEOscillator``. Its accuracy and
its forward-mode derivatives are checked against the closed-form flow of the Hopf normal form.
"""

from __future__ import annotations

import diffrax as dfx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp
from jaxphase._rk import MAX_STEPS, SUCCESSFUL, is_lean, rk_solve

_ML1 = """# Morris-Lecar (XPPAUT's ml1.ode)
p gl=.5,gca=1,gk=2
p vk=-.7,vl=-.5,vca=1
p v1=.01,v2=.145,v3=.1,v4=.15
p i=.2,phi=.333
minf(v)=.5*(1+tanh((v-v1)/v2))
winf(v)= .5*(1+tanh((v-v3)/v4))
lamw(v)= cosh((v-v3)/(2*v4))
v'= gl*(vl-v)+gk*w*(vk-v)-icaf+i
w'= phi*lamw(v)*(winf(v)-w)
icaf=gca*minf(v)*(v-vca)
init v=.05,w=0
done
"""


def _hopf(t, y, p):
    x, v = y
    r2 = x * x + v * v
    return jnp.stack([x - p["w"] * v - r2 * x, p["w"] * x + v - r2 * v])


def _hopf_exact(y0, t, w=2.0):
    """The Hopf normal form's flow in closed form: r' = r - r^3, theta' = w."""
    r0 = jnp.hypot(y0[0], y0[1])
    th0 = jnp.arctan2(y0[1], y0[0])
    e = jnp.exp(2 * t)
    r = r0 * jnp.sqrt(e) / jnp.sqrt(1 + r0**2 * (e - 1))
    th = th0 + w * t
    return jnp.stack([r * jnp.cos(th), r * jnp.sin(th)])


@pytest.fixture(scope="module")
def ml1(tmp_path_factory):
    path = tmp_path_factory.mktemp("rk") / "ml1.ode"
    path.write_text(_ML1)
    return jp.load_ode(str(path))


def _both(model, y0, T, ts, solver, tol, max_steps=100_000, t0=0.0):
    @jax.jit
    def run(y0, T, ts):
        sol = dfx.diffeqsolve(
            dfx.ODETerm(model.vector_field),
            solver,
            t0,
            T,
            None,
            y0,
            args=None,
            saveat=dfx.SaveAt(subs=[dfx.SubSaveAt(ts=ts), dfx.SubSaveAt(t1=True)]),
            stepsize_controller=dfx.PIDController(rtol=tol, atol=tol),
            max_steps=max_steps,
            throw=False,
        )
        field = lambda t, y: model.vector_field(t, y, None)
        lean = rk_solve(
            field, y0, t0, T, solver=solver, rtol=tol, atol=tol, max_steps=max_steps, ts=ts
        )
        ref = (sol.ys[1][-1], sol.ys[0], sol.result, sol.stats["num_steps"])
        return ref, lean

    return run(y0, T, ts)


@pytest.mark.parametrize("solver", [dfx.Dopri8(), dfx.Tsit5()], ids=["Dopri8", "Tsit5"])
def test_same_steps_as_diffrax_on_an_ode_file(ml1, solver):
    # One period of ml1.ode's cycle and 64 dense samples; 1e-10 so that a step count that
    # differed by one would show.
    ts = jnp.linspace(0.0, 8.98, 64)
    (end, ys, res, steps), (l_end, l_ys, l_res, l_steps) = _both(
        ml1, jnp.array([0.05, 0.0]), 8.98, ts, solver, 1e-10
    )
    assert res == dfx.RESULTS.successful and int(l_res) == SUCCESSFUL
    assert int(l_steps) == int(steps)
    np.testing.assert_allclose(l_end, end, rtol=0, atol=1e-12)
    np.testing.assert_allclose(l_ys, ys, rtol=0, atol=1e-12)


def test_same_steps_and_max_steps_on_an_odeoscillator():
    m = jp.ODEOscillator(_hopf, {"w": 2.0}, y0=[0.5, 0.0])
    ts = jnp.linspace(0.0, 3.0, 16)
    (end, ys, _, steps), (l_end, l_ys, _, l_steps) = _both(
        m, jnp.array([0.5, 0.0]), 3.0, ts, dfx.Dopri8(), 1e-12
    )
    assert int(l_steps) == int(steps)
    np.testing.assert_allclose(l_end, end, rtol=0, atol=1e-12)
    np.testing.assert_allclose(l_ys, ys, rtol=0, atol=1e-12)
    # Backward (the adjoint PRC's direction), saving at decreasing times.
    (end, ys, _, steps), (l_end, l_ys, _, l_steps) = _both(
        m, jnp.array([0.5, 0.0]), 0.0, ts[::-1], dfx.Dopri8(), 1e-12, t0=3.0
    )
    assert int(l_steps) == int(steps)
    np.testing.assert_allclose(l_end, end, rtol=0, atol=1e-12)
    np.testing.assert_allclose(l_ys, ys, rtol=0, atol=1e-12)
    # Out of steps: MAX_STEPS, at the same state as diffrax's, the samples not reached inf.
    (end, ys, res, _), (l_end, l_ys, l_res, l_steps) = _both(
        m, jnp.array([0.5, 0.0]), 3.0, ts, dfx.Dopri8(), 1e-12, max_steps=5
    )
    assert res == dfx.RESULTS.max_steps_reached and int(l_res) == MAX_STEPS
    assert int(l_steps) == 5
    np.testing.assert_allclose(l_end, end, rtol=0, atol=1e-12)
    assert np.array_equal(np.isinf(l_ys), np.isinf(ys)) and np.isinf(l_ys[-1]).all()


def test_closed_form_and_forward_derivatives():
    """Against the exact flow: the end state to 1e-10 at rtol = atol = 1e-12 (a global error a
    few times the tolerance per unit time), d y(T) / d y0 to 1e-8 (the derivative of the
    Runge-Kutta map over fixed steps: as accurate as the states), and d y(T) / d T = F(y(T))."""
    field = lambda t, y: _hopf(t, y, {"w": 2.0})

    def end(y0, T):
        y, _, code, _ = rk_solve(
            field, y0, 0.0, T, solver=dfx.Dopri8(), rtol=1e-12, atol=1e-12, max_steps=10_000
        )
        return y, code

    y0, T = jnp.array([0.3, -0.2]), jnp.asarray(2.5)
    y, code = jax.jit(end)(y0, T)
    assert int(code) == SUCCESSFUL
    np.testing.assert_allclose(y, _hopf_exact(y0, T), rtol=0, atol=1e-10)
    jac = jax.jit(jax.jacfwd(lambda y0: end(y0, T)[0]))(y0)
    np.testing.assert_allclose(jac, jax.jacfwd(_hopf_exact)(y0, T), rtol=0, atol=1e-8)
    dT = jax.jit(jax.jacfwd(lambda T: end(y0, T)[0]))(T)
    np.testing.assert_allclose(dT, field(T, y), rtol=0, atol=1e-8)


def test_only_the_reproduced_solvers_are_lean():
    assert is_lean(dfx.Dopri8()) and is_lean(dfx.Tsit5()) and is_lean(dfx.Dopri5())
    assert not is_lean(dfx.Kvaerno5()) and not is_lean(dfx.Euler())

    class MyDopri8(dfx.Dopri8):
        pass

    assert not is_lean(MyDopri8())


def test_derivative_in_the_start_time_of_a_time_dependent_field():
    """y' = cos t: y(t1) = y0 + sin t1 - sin t0, so d y / d t0 = -cos t0 and d y / d t1 = cos t1,
    forward and backward (the adjoint PRC integrates a field of t from T back to 0, and T moves
    with the parameters)."""

    def end(t0, t1):
        field = lambda t, y: jnp.cos(t) * jnp.ones_like(y)
        y, _, _, _ = rk_solve(
            field,
            jnp.zeros(1),
            t0,
            t1,
            solver=dfx.Dopri8(),
            rtol=1e-12,
            atol=1e-12,
            max_steps=10_000,
        )
        return y[0]

    for t0, t1 in ((0.3, 2.0), (2.0, 0.3)):
        np.testing.assert_allclose(end(t0, t1), np.sin(t1) - np.sin(t0), rtol=0, atol=1e-11)
        g0, g1 = jax.jacfwd(end, argnums=(0, 1))(t0, t1)
        np.testing.assert_allclose([g0, g1], [-np.cos(t0), np.cos(t1)], rtol=0, atol=1e-10)
