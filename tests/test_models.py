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


def test_default_period_hint_is_one_compiled_jacobian(monkeypatch):
    """ODEOscillator's default hint is 2 pi / |lambda| of the slowest eigenvalue of the
    Jacobian at y0 (here by hand), computed by one compiled program: evaluated op by op the
    user's function cost a dozen small XLA compilations (0.6-0.9 s of every process)."""
    from jax._src import compiler

    compiled = []
    orig = compiler.backend_compile_and_load

    def spy(backend, module, *a, **k):
        compiled.append(str(module.operation.attributes["sym_name"]))
        return orig(backend, module, *a, **k)

    monkeypatch.setattr(compiler, "backend_compile_and_load", spy)

    def hopf(t, y, p):
        x, v = y
        r2 = x * x + v * v
        return jnp.stack([x - p["w"] * v - r2 * x, p["w"] * x + v - r2 * v])

    m = jp.ODEOscillator(hopf, {"w": 2.0}, y0=[0.5, 0.25])
    assert len(compiled) <= 1, compiled
    x, v, w = 0.5, 0.25, 2.0
    jac = np.array(
        [[1 - 3 * x * x - v * v, -w - 2 * x * v], [w - 2 * x * v, 1 - x * x - 3 * v * v]]
    )
    lam = np.abs(np.linalg.eigvals(jac))
    slow = max(lam[lam > 0].min(), 1e-3 * lam.max())
    assert float(m.period_hint) == pytest.approx(2 * np.pi / slow, rel=1e-12)
