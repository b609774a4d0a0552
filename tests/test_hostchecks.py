"""No host callbacks in the hot kernels (jaxphase/_hostchecks.py), so that JAX's persistent
compilation cache can store them (it refuses any kernel with a host callback).

The detector lowers a kernel (traced and converted to StableHLO, not compiled: a few seconds)
and searches the module for host-callback custom calls (``xla_ffi_python_cpu_callback`` and
the like): the module is what XLA compiles and what the cache would store, so callbacks that a
primitive adds only when it is lowered (lineax's checks) are seen too, which a walk of the
jaxpr misses. The negative controls show that the detector fires on ``eqx.error_if`` and on a
diffrax solve with traced save times outside `no_host_checks`.
"""

import re

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp
from jaxphase._hostchecks import no_host_checks


def host_callbacks(fn, *args):
    """The host-callback custom calls in ``fn``'s lowered module (jitted with equinox)."""
    text = eqx.filter_jit(fn).lower(*args).as_text()
    return re.findall(r"custom_call @(\w*callback\w*)", text)


# -- negative controls: the detector must fire ----------------------------------------------


def test_detector_finds_error_if():
    assert host_callbacks(lambda x: eqx.error_if(x, x < 0, "negative"), jnp.ones(3))


_ADAPTIVE = dict(stepsize_controller=dfx.PIDController(rtol=1e-8, atol=1e-8), throw=False)


def test_detector_finds_diffrax_save_time_check_outside_no_host_checks():
    def solve(T):
        term = dfx.ODETerm(lambda t, y, a: -y)
        ts = jnp.linspace(0.0, T, 5)
        return dfx.diffeqsolve(
            term, dfx.Tsit5(), 0.0, T, None, 1.0, saveat=dfx.SaveAt(ts=ts), **_ADAPTIVE
        ).ys

    assert host_callbacks(solve, 1.0)  # diffrax checks traced save times on the host
    assert not host_callbacks(no_host_checks(solve), 1.0)
    # ... and in the decorator's nan mode a violated check still shows: no finite output.
    good = jax.jit(no_host_checks(solve))(1.0)
    np.testing.assert_allclose(good, np.exp(-np.linspace(0, 1, 5)), rtol=1e-6)

    def decreasing(T):
        term = dfx.ODETerm(lambda t, y, a: -y)
        ts = jnp.linspace(T, 0.0, 5)  # violates "increasing"
        return dfx.diffeqsolve(
            term, dfx.Tsit5(), 0.0, T, None, 1.0, saveat=dfx.SaveAt(ts=ts), **_ADAPTIVE
        ).ys

    assert not np.any(np.isfinite(jax.jit(no_host_checks(decreasing))(1.0)))


# -- the kernels ------------------------------------------------------------------------------

THETA = jnp.linspace(0.0, 2 * jnp.pi, 33)[:-1]


def _max_zx(mu):
    # Notebook 02's gradient query (small sizes: tracing only).
    m = jp.VanDerPol(mu)
    c = jp.find_limit_cycle(m, num_points=64, throw=False)
    return jnp.max(jp.phase_response(m, c, num_points=16).evaluate(THETA)[:, 0])


def test_limit_cycle_and_adjoint_prc_have_no_host_callback():
    # find_limit_cycle (initial guess + Newton shooting with optimistix/lineax + adjoint iPRC)
    # and the adjoint PRC.
    assert host_callbacks(_max_zx, 1.0) == []


@pytest.mark.slow
def test_prc_gradient_has_no_host_callback():
    # Reverse mode (notebook 02's query). optimistix's implicit derivative of the Newton solve
    # called lineax's linear_solve with throw=True in its transpose (a host callback traced by
    # the caller's grad); find_limit_cycle now takes the derivative of (y, T) by its own
    # frozen-Jacobian Newton correction (jnp.linalg.solve), so nothing differentiates through
    # optimistix.
    assert host_callbacks(jax.value_and_grad(_max_zx), 1.0) == []


@pytest.mark.parametrize("method", [jp.AutodiffPRC(), jp.DirectPRC()], ids=lambda m: m.name)
def test_prc_methods_have_no_host_callback(method):
    def f(mu):
        m = jp.VanDerPol(mu)
        c = jp.find_limit_cycle(m, num_points=64, throw=False)
        return jp.phase_response(m, c, num_points=8, method=method).Z

    assert host_callbacks(f, 1.0) == []


def test_belt_friction_event_cycle_has_no_host_callback():
    from jaxphase._nonsmooth import cycle as hc

    model = jp.BeltFriction(mode="event")
    assert host_callbacks(lambda m: hc._build(m, 0.0, 64, 1e-10, 1e-10, 4096), model) == []
