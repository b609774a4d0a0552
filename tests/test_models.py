import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: jp.VanDerPol(mu=0.0), "mu must be > 0"),
        (lambda: jp.VanDerPol(mu=-1.0), "got -1.0"),
        (lambda: jp.VanDerPol(mu=float("nan")), "mu must be finite"),
        (lambda: jp.StuartLandau(omega=1.0, c=2.0), "omega - c must be > 0"),
        (lambda: jp.FitzHughNagumo(eps=0.0), "eps must be > 0"),
    ],
)
def test_bad_parameters_name_the_value(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_vector_fields():
    y = jnp.array([0.3, -0.7])
    f = jp.VanDerPol(mu=2.0).vector_field(0.0, y, None)
    np.testing.assert_allclose(f, [-0.7, 2.0 * (1 - 0.09) * -0.7 - 0.3])
    sl = jp.StuartLandau(omega=2.0, c=0.5)
    z = 0.3 - 0.7j
    dz = (1 + 2.0j) * z - (1 + 0.5j) * abs(z) ** 2 * z
    np.testing.assert_allclose(sl.vector_field(0.0, y, None), [dz.real, dz.imag], rtol=1e-14)


def test_parameters_are_arrays_so_sweeps_do_not_recompile():
    m = jp.VanDerPol(mu=1.5)
    assert isinstance(m.mu, jnp.ndarray) and m.mu.dtype == jnp.float64
    assert m.parameters() == {"mu": 1.5}


def test_ode_oscillator_validation():
    fn = lambda t, y, p: jnp.stack([y[1], -p["k"] * y[0]])
    with pytest.raises(ValueError, match="must return an array of shape"):
        jp.ODEOscillator(lambda t, y, p: y[:1], {"k": 1.0}, y0=[1.0, 0.0])
    with pytest.raises(ValueError, match="y0 must be a 1-D state"):
        jp.ODEOscillator(fn, {"k": 1.0}, y0=[1.0])
    with pytest.raises(ValueError, match="period_hint must be > 0"):
        jp.ODEOscillator(fn, {"k": 1.0}, y0=[1.0, 0.0], period_hint=-1.0)
    with pytest.raises(ValueError, match="names has 3 entries"):
        jp.ODEOscillator(fn, {"k": 1.0}, y0=[1.0, 0.0], names=("a", "b", "c"))
    m = jp.ODEOscillator(fn, {"k": 1.0}, y0=[1.0, 0.0], names=("q", "p"))
    assert m.n == 2 and m.state_names == ("q", "p")


def test_make_model_errors():
    with pytest.raises(ValueError, match="unknown model 'nope'"):
        jp.make_model("nope")
    with pytest.raises(ValueError, match="bad parameters for model 'van-der-pol'"):
        jp.make_model("van-der-pol", alpha=1.0)
    with pytest.raises(
        ValueError, match=r"no parameter 'hnt'; its parameters are I \(default 45\)"
    ):
        jp.make_model("morris-lecar-type-i", hnt=1.0)
    assert float(jp.make_model("morris-lecar-type-i", hint=90.0).hint) == 90.0
